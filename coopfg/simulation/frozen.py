"""Simulated recordings: runs that share one truth, as the runs of ``coopfg dataset`` do.

On a recording every run shares the recorded truth, ranges, odometry and fix schedule; only
the synthetic fix noise and the initial errors are redrawn (:mod:`coopfg.datasets.scenario`).
:func:`frozen_recording` makes the same structure from the simulator, where the model is
known: one simulated run (the *recording*) supplies the truth, the ranges (their noise
included), the odometry and the fix schedule; each of the ``runs`` runs keeps only its own
fix noise and initial errors, drawn exactly as the simulator draws them. A verdict on such
runs is a verdict on one recording, and its claim can be checked over many recordings
(``tests/test_recording_inference.py``, ``experiments/consistency_report.py``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from coopfg.config import ScenarioConfig
from coopfg.simulation.pair import generate
from coopfg.simulation.scenario import Scenario

#: run indices of the redrawn runs start here, so they never coincide with a recording's
_RUN_OFFSET = 2**40


def frozen_recording(config: ScenarioConfig, seed: int, runs: int, recording: int = 0) -> Scenario:
    """``runs`` runs sharing the truth, ranges, odometry and fix schedule of run
    ``recording`` of ``seed``; each run's fix noise and initial errors are its own.

    Run ``i`` is run ``2**40 + recording * runs + i`` of ``seed`` with its truth replaced:
    its initial estimates are the recording's initial truth plus that run's own initial
    errors, A1's fixes the recording's truth plus that run's own A1 fix noise; A2's fix
    noise at the recording's fix epochs is drawn from a stream of its own per recording.
    """
    if runs < 1:
        raise ValueError("frozen_recording: runs must be >= 1")
    rec = generate(config, seed, [recording])
    own = generate(config, seed, _RUN_OFFSET + recording * runs + np.arange(runs))
    R = runs

    def shared(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(a[:1], (R, *a.shape[1:])).copy()

    truth1, truth2 = shared(rec.truth1), shared(rec.truth2)
    fix1_mask, fix2_mask = shared(rec.fix1_mask), shared(rec.fix2_mask)
    # each run's own noise: A1's from its own stream (it has a fix every epoch), A2's at
    # the recording's fix epochs drawn here (the run's own A2 schedule differs)
    fix1_noise = own.fix1 - own.truth1[..., :2]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_RUN_OFFSET, recording)))
    fix2_noise = rec.fix2_std[0] * rng.standard_normal(truth2[..., :2].shape)
    fix1 = np.where(fix1_mask[..., None], truth1[..., :2] + fix1_noise, np.nan)
    fix2 = np.where(fix2_mask[..., None], truth2[..., :2] + fix2_noise, np.nan)
    return dataclasses.replace(
        own,
        truth1=truth1,
        truth2=truth2,
        ranges=shared(rec.ranges),
        range_mask=shared(rec.range_mask),
        range_std=shared(rec.range_std),
        fix1=fix1,
        fix1_mask=fix1_mask,
        fix2=fix2,
        fix2_mask=fix2_mask,
        fix2_std=shared(rec.fix2_std),
        x1_0=truth1[:, 0] + (own.x1_0 - own.truth1[:, 0]),
        x2_0=truth2[:, 0] + (own.x2_0 - own.truth2[:, 0]),
        odom1=None if rec.odom1 is None else shared(rec.odom1),
        odom2=None if rec.odom2 is None else shared(rec.odom2),
        heading1=None if rec.heading1 is None else shared(rec.heading1),
        heading2=None if rec.heading2 is None else shared(rec.heading2),
        heading1_0=rec.heading1[:, 0] + (own.heading1_0 - own.heading1[:, 0]),
        heading2_0=rec.heading2[:, 0] + (own.heading2_0 - own.heading2[:, 0]),
        path=shared(rec.path),
    )
