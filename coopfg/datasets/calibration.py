"""The sensor models the filters are told on a recording, measured against its ground truth.

The densities of the odometry noise and the error model of the ranges are choices that the
estimators' results depend on; measuring them here makes those choices numbers with a
source (``experiments/calibrate_recordings.py`` writes them to
``reports/real_data/calibration.md``), not taste.
"""

from __future__ import annotations

import numpy as np

from coopfg.datasets.io import Recording
from coopfg.datasets.odometry import odometry_increments, true_poses
from coopfg.simulation import se2


def odometry_noise(rec: Recording, agent: str, gap: float) -> dict[str, np.ndarray | float]:
    """The body-frame error n_k = u_k^-1 (x_{k-1}^-1 x_k) of the odometry over successive
    windows of ``gap`` seconds: its variance per second (the densities [fwd, lat, turn] of
    the model, if the error were white), its mean per second (a bias, e.g. a wheel-scale
    error) and the true mean speed."""
    t = np.arange(rec.t0, rec.t1, gap)
    u = odometry_increments(rec, agent, t)[1:]
    truth = se2.increments_between(true_poses(rec, agent, t))[1:]
    n = se2.between(u, truth)
    return {
        "density": n.var(axis=0) / gap,
        "bias_per_s": n.mean(axis=0) / gap,
        "speed": float(np.linalg.norm(truth[:, :2], axis=1).mean() / gap),
    }


def range_errors(rec: Recording, a1: str, a2: str) -> dict[str, float]:
    """The recorded ranges between ``a1`` and ``a2`` against the true distance d: a fit
    r = offset + (1 + scale_error) d + e, the std of e, and the plain mean and std of r - d."""
    ev = rec.pair_ranges(a1, a2)
    d = np.linalg.norm(rec.tracks[a1].at(ev.t)[:, :2] - rec.tracks[a2].at(ev.t)[:, :2], axis=1)
    e = ev.r - d
    slope, offset = np.polyfit(d, e, 1)
    return {
        "count": int(e.size),
        "mean": float(e.mean()),
        "std": float(e.std()),
        "offset": float(offset),
        "scale_error": float(slope),
        "fit_std": float((e - offset - slope * d).std()),
        "distance_mean": float(d.mean()),
    }
