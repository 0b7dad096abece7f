"""A1's Kalman filter (paper eq. (kf)): the motion model's prediction, a position fix every
epoch (linear for either model, so with CV this is the paper's linear KF).

A1 broadcasts its estimate (x1, P1) each epoch; every decentralized estimator of A2 uses
this one track, so they all see the same broadcast.
"""

from __future__ import annotations

import numpy as np

from coopfg.estimators.fusion import kf_update
from coopfg.simulation.motion import MotionModel, motion_model
from coopfg.simulation.scenario import Scenario


def a1_track(scenario: Scenario, model: MotionModel | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A1's filtered estimates x1 (R, K+1, n) and P1 (R, K+1, n, n); epoch 0 the prior.
    ``model`` defaults to the constant-velocity model."""
    model = model or motion_model(scenario, "cv")
    H = model.H_pos
    R_fix = (scenario.model_fix1_std**2)[:, None, None] * np.eye(2)
    usable = scenario.usable_fix1()
    R, K, n = scenario.runs, scenario.epochs, model.dim
    xs = np.empty((R, K + 1, n))
    Ps = np.empty((R, K + 1, n, n))
    x, P = (a.copy() for a in model.initial(1))
    xs[:, 0], Ps[:, 0] = x, P
    for k in range(1, K + 1):
        x, F, Q = model.transition(x, k, 1)
        P = F @ P @ np.swapaxes(F, -1, -2) + Q
        f = usable[:, k]
        if f.any():
            x[f], P[f], _ = kf_update(x[f], P[f], scenario.fix1[f, k], R_fix[f], H)
        xs[:, k], Ps[:, k] = x, P
    return xs, Ps
