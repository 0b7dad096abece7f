"""Simulated recordings: runs that share one truth, as the runs of ``coopfg dataset`` do.

On a recording every run shares the recorded truth, ranges, odometry and fix schedule; only
the synthetic fix noise and the initial errors are redrawn (:mod:`coopfg.datasets.scenario`).
:func:`frozen_recording` makes the same structure from the simulator, where the model is
known: one simulated run (the *recording*) supplies the truth, the ranges (their noise
included), the odometry and the fix schedule; each of the ``runs`` runs keeps only its own
fix noise and initial errors, drawn exactly as the simulator draws them. A verdict on such
runs is a verdict on one recording, and its claim can be checked over many recordings
(``tests/test_recording_inference.py``, ``experiments/consistency_report.py``).
:func:`frozen_team` does the same for any team: one run's truth, ranges, odometry and fix
schedule, each run's own fix noise, initial errors and lost broadcasts.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from coopfg.config import ScenarioConfig
from coopfg.simulation.pair import generate
from coopfg.simulation.team import TeamScenario, TeamSpec, generate_team

#: run indices of the redrawn runs start here, so they never coincide with a recording's
_RUN_OFFSET = 2**40


def frozen_recording(config: ScenarioConfig, seed: int, runs: int,
                     recording: int = 0) -> TeamScenario:  # fmt: skip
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

    def shared(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.broadcast_to(a[:1], (R, *a.shape[1:])).copy()

    truth, fix_mask = shared(rec.truth), shared(rec.fix_mask)
    # each run's own noise: A1's (agent 0) from its own stream (it has a fix every epoch),
    # A2's (agent 1) at the recording's fix epochs drawn here (the run's own A2 schedule
    # differs)
    noise = np.empty_like(own.fix)
    noise[:, 0] = own.fix[:, 0] - own.truth[:, 0, :, :2]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_RUN_OFFSET, recording)))
    noise[:, 1] = rec.fix_std[0, 1] * rng.standard_normal(truth[:, 1, :, :2].shape)
    fix = np.where(fix_mask[..., None], truth[..., :2] + noise, np.nan)
    fix_std = own.fix_std.copy()
    fix_std[:, 1] = rec.fix_std[0, 1]
    x0 = truth[:, :, 0] + (own.x0 - own.truth[:, :, 0])
    return dataclasses.replace(
        own, truth=truth, ranges=shared(rec.ranges), range_mask=shared(rec.range_mask),
        range_std=shared(rec.range_std), fix=fix, fix_mask=fix_mask, fix_std=fix_std, x0=x0,
        odom=shared(rec.odom), heading=shared(rec.heading),
        heading0=rec.heading[:, :, 0] + (own.heading0 - own.heading[:, :, 0]),
        path=shared(rec.path),
    )  # fmt: skip


def frozen_team(spec: TeamSpec, config: ScenarioConfig, seed: int, runs: int,
                recording: int = 0) -> TeamScenario:  # fmt: skip
    """``runs`` runs of the team ``spec`` sharing run ``recording`` of ``seed``: its truth,
    ranges (their noise included), odometry and fix schedule, as a recorded team's runs
    share them; each run's initial errors and lost broadcasts are those of run
    ``2**40 + recording * runs + i`` of ``seed`` (drawn as the simulator draws them: on a
    recording ``--comm-drop`` is synthetic, drawn per run,
    :func:`coopfg.datasets.recorded_team.recorded_team`), its fix noise at the recording's
    fix epochs each agent's fix std times N(0, 1) from a stream of its own per recording.
    Of the pool's factors, those of the recording's noise (ranges, fixes) and paths are
    the recording's, those of the initial errors (velocity and position offsets) each
    run's."""
    if runs < 1:
        raise ValueError("frozen_team: runs must be >= 1")
    rec = generate_team(spec, config, seed, [recording])
    own = generate_team(spec, config, seed, _RUN_OFFSET + recording * runs + np.arange(runs))
    R = runs

    def shared(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.broadcast_to(a[:1], (R, *a.shape[1:])).copy()

    truth, fix_mask, fix_std = shared(rec.truth), shared(rec.fix_mask), shared(rec.fix_std)
    # the pair's stream is (_RUN_OFFSET, recording); a team's has a third key
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_RUN_OFFSET, recording,
                                                                        1)))  # fmt: skip
    noise = fix_std[:, :, None, None] * rng.standard_normal(truth[..., :2].shape)
    fix = np.where(fix_mask[..., None], truth[..., :2] + noise, np.nan)
    x0 = truth[:, :, 0] + (own.x0 - own.truth[:, :, 0])
    heading0 = None if rec.heading is None else \
        rec.heading[:, :, 0] + (own.heading0 - own.heading[:, :, 0])  # fmt: skip
    pool = {f: shared(getattr(rec, f)) for f in ("z_range", "z_pos", "path")}
    return dataclasses.replace(
        own, truth=truth, ranges=shared(rec.ranges), range_mask=shared(rec.range_mask),
        range_std=shared(rec.range_std), fix=fix,
        fix_mask=fix_mask, fix_std=fix_std, x0=x0, odom=shared(rec.odom),
        heading=shared(rec.heading), heading0=heading0, **pool,
    )  # fmt: skip

