"""A1's Kalman filter (paper eq. (kf)): the motion model's prediction, a position fix every
epoch (linear for either model, so with CV this is the paper's linear KF).

A1 broadcasts its estimate (x1, P1) each epoch; every decentralized estimator of A2 sees
this one track. It is agent 0 of the pair run as a team of two with no ranges
(:func:`coopfg.estimators.decentralized.filter_agents`), so the loop is written once.
"""

from __future__ import annotations

import numpy as np

from coopfg.estimators.decentralized import filter_agents
from coopfg.simulation.motion import motion_model
from coopfg.simulation.pair import pair_as_team
from coopfg.simulation.scenario import Scenario


def a1_track(scenario: Scenario, motion: str = "cv") -> tuple[np.ndarray, np.ndarray]:
    """A1's filtered estimates x1 (R, K+1, n) and P1 (R, K+1, n, n); epoch 0 the prior,
    with the motion model ``motion`` (``FilterConfig.motion``)."""
    team = pair_as_team(scenario)
    xs, Ps, *_ = filter_agents(team, motion_model(team, motion), None, False, agents=[0])
    return xs[:, 0], Ps[:, 0]
