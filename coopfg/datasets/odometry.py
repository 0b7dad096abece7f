"""Odometry of a recording as the unicycle model's inputs, and its noise measured against
the ground truth.

The unicycle model (:mod:`coopfg.simulation.motion`) takes, per epoch, the body-frame pose increment
u_k = D(t_{k-1})^-1 D(t_k) of the dead-reckoned pose D (:func:`coopfg.simulation.se2.dead_reckon`:
forward speed and turn rate integrated along exact arcs). Its noise densities are the
filters' model, measured on the recordings by :mod:`coopfg.datasets.calibration`.
"""

from __future__ import annotations

import numpy as np

from coopfg.datasets.io import Recording
from coopfg.simulation import se2


def odometry_increments(rec: Recording, agent: str, t: np.ndarray) -> np.ndarray | None:
    """u_k (len(t), 3) between successive times ``t`` (index 0 the identity); zeros for a
    static agent; None if the recording has no odometry of ``agent``."""
    if agent in rec.static:
        return np.zeros((t.size, 3))
    if agent not in rec.odometry:
        return None
    o = rec.odometry[agent]
    return se2.increments_between(se2.dead_reckon(o.t, o.v, o.w, t))


def true_poses(rec: Recording, agent: str, t: np.ndarray) -> np.ndarray:
    """The ground-truth pose [x, y, heading] (len(t), 3) of ``agent`` at ``t``."""
    track = rec.tracks[agent]
    xy = track.at(t)[:, :2]
    return np.concatenate([xy, track.heading_at(t)[:, None]], axis=1)
