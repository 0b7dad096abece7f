"""A1's linear Kalman filter (paper eq. (kf)): CV prediction, a position fix every epoch.

A1 broadcasts its estimate (x1, P1) each epoch; every decentralized estimator of A2 uses
this one track, so they all see the same broadcast.
"""

from __future__ import annotations

import numpy as np

from .fusion import kf_update
from .models import H_POS
from .scenario import Scenario


def a1_track(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """A1's filtered estimates x1 (R, K+1, 4) and P1 (R, K+1, 4, 4); epoch 0 the prior."""
    F, Q = scenario.transitions()
    R_fix = (scenario.model_fix1_std**2)[:, None, None] * np.eye(2)
    usable = scenario.usable_fix1()
    R, K = scenario.runs, scenario.epochs
    xs = np.empty((R, K + 1, 4))
    Ps = np.empty((R, K + 1, 4, 4))
    x, P = scenario.x1_0.copy(), scenario.P1_0.copy()
    xs[:, 0], Ps[:, 0] = x, P
    for k in range(1, K + 1):
        x, P = x @ F[k].T, F[k] @ P @ F[k].T + Q[k]
        f = usable[:, k]
        if f.any():
            x[f], P[f], _ = kf_update(x[f], P[f], scenario.fix1[f, k], R_fix[f], H_POS)
        xs[:, k], Ps[:, k] = x, P
    return xs, Ps
