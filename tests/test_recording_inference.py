"""Verdicts on one recording: time blocks, not runs, are the independent units.

Tested the way the runs-based verdict was found wrong (issue #28): on simulated recordings
whose runs share one truth (:func:`coopfg.simulation.frozen.frozen_recording`), estimators
whose model is exact (CV truth) get a wrong verdict (optimistic, conservative or mixed) on
about 5% of recordings whatever the number of runs, where a t-interval over the runs was
wrong on about half of them at 20 runs.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from coopfg.config import ScenarioConfig
from coopfg.estimators.registry import make_pair_estimator
from coopfg.evaluation.metrics import (
    evaluate,
    nees_test,
    nees_test_in_time,
    paired_ratio_in_time,
    sign_test,
)
from coopfg.evaluation.time_blocks import (
    integrated_autocorrelation_time,
    segment_bounds,
    time_blocks,
)
from coopfg.simulation.frozen import frozen_recording

WRONG = {"optimistic", "conservative", "mixed"}
#: exact-model estimators on CV truth (ANEES 2.00-2.02 over independent runs)
EXACT = ("central-ekf", "ut-sci-radial", "a2-only")


def test_integrated_autocorrelation_time_of_an_ar1_process():
    # AR(1) with rho: tau = (1 + rho) / (1 - rho), a closed form
    from scipy.signal import lfilter

    rng = np.random.default_rng(0)
    for rho in (0.5, 0.9):
        # x_k = rho x_{k-1} + sqrt(1 - rho^2) w_k; the estimate's sd is about
        # tau sqrt(2 (2 W + 1) / n) with W ~ 5 tau: 4% here
        x = lfilter([np.sqrt(1 - rho**2)], [1.0, -rho], rng.standard_normal(400_000))
        tau = integrated_autocorrelation_time(x)
        assert tau == pytest.approx((1 + rho) / (1 - rho), rel=0.12)
    white = rng.standard_normal(5000)
    assert integrated_autocorrelation_time(white) == pytest.approx(1.0, abs=0.15)
    assert np.isnan(integrated_autocorrelation_time(np.ones(100)))  # nothing varies


def test_blocks_never_straddle_a_segment_start():
    assert segment_bounds(10, (6,)) == [(0, 5), (5, 10)]
    assert segment_bounds(10, ()) == [(0, 10)]
    blocks = time_blocks(np.arange(100.0), segments=(41,), length=10)
    assert blocks.count == 4 + 6
    for idx in blocks.index:  # epochs 1-40 are indices 0-39, the second segment from 40
        assert idx.max() < 40 or idx.min() >= 40
        assert np.all(np.diff(idx) == 1)
    assert sum(i.size for i in blocks.index) == 100  # every epoch in some block


@pytest.fixture(scope="module")
def frozen_series():
    """Per exact-model estimator: the run-averaged position NEES and squared error series
    and the per-run ANEES of 150 simulated recordings of 20 runs each (400 epochs, an A2 fix
    every 10, CV truth)."""
    config = ScenarioConfig(truth_motion="cv")
    out = {name: {"nees": [], "sq": [], "per_run": []} for name in EXACT}
    estimators = {name: make_pair_estimator(name) for name in EXACT}
    for recording in range(150):
        sc = frozen_recording(config, seed=11, runs=20, recording=recording)
        for name, est in estimators.items():
            m = evaluate(est.estimate(sc), sc)
            out[name]["nees"].append(m.nees_pos_sum[1:] / sc.runs)
            out[name]["sq"].append(m.sq_error_sum[1:] / sc.runs)
            out[name]["per_run"].append(m.anees_pos_run)
    return out


def test_frozen_recordings_share_the_truth_and_redraw_only_the_synthetic_noise():
    sc = frozen_recording(ScenarioConfig(truth_motion="cv", epochs=50), seed=3, runs=4)
    for shared in (sc.truth[:, 0], sc.truth[:, 1], sc.ranges, sc.fix_mask[:, 1]):
        assert np.array_equal(shared[0], shared[3], equal_nan=True)
    fix_noise = sc.fix[:, 1, sc.fix_mask[0, 1]] - sc.truth[:, 1, sc.fix_mask[0, 1], :2]
    assert not np.allclose(fix_noise[0], fix_noise[1])  # each run's own fix noise
    assert not np.allclose(sc.x0[0, 1], sc.x0[1, 1])  # and its own initial error
    other = frozen_recording(ScenarioConfig(truth_motion="cv", epochs=50), seed=3, runs=4,
                             recording=1)  # fmt: skip
    assert not np.allclose(other.truth[0, 1], sc.truth[0, 1])


@pytest.mark.parametrize("name", EXACT)
def test_an_exact_model_estimator_gets_a_wrong_verdict_on_few_recordings(frozen_series, name):
    series = frozen_series[name]
    in_time = [nees_test_in_time(s, 2) for s in series["nees"]]
    wrong = np.mean([t.verdict in WRONG for t in in_time])
    # measured on 300 recordings each (reports/consistency.md): 5.0-7.0% at 5, 20, 100 runs
    assert wrong <= 0.09, wrong
    assert np.median([t.runs for t in in_time]) >= 10  # blocks enough to say something
    # the fault this replaced: the runs as units, wrong on about half of the recordings
    over_runs = np.mean([nees_test(a, 2).verdict in WRONG for a in series["per_run"]])
    assert over_runs >= 0.3, over_runs


@pytest.mark.parametrize("name", EXACT)
def test_a_covariance_off_by_two_is_told_on_a_recording(frozen_series, name):
    # P scaled by 0.5 doubles every NEES, by 2 halves it
    nees = frozen_series[name]["nees"]
    optimistic = np.mean([nees_test_in_time(2 * s, 2).verdict == "optimistic" for s in nees])
    conservative = np.mean([nees_test_in_time(s / 2, 2).verdict == "conservative" for s in nees])
    assert optimistic >= 0.9 and conservative >= 0.9, (optimistic, conservative)


def test_the_rmse_ratio_on_a_recording_covers_its_value(frozen_series):
    # central-ekf over a2-only: the pooled RMSE ratio of a recording of this kind; its value
    # is the ratio over all 150 recordings, each interval should cover it at about 95%
    a, b = (np.array(frozen_series[n]["sq"]) for n in ("central-ekf", "a2-only"))
    truth = np.sqrt(a.sum() / b.sum())
    hits, widths = [], []
    for x, y in zip(a, b, strict=True):
        r, lo, hi, units = paired_ratio_in_time(x, y)
        if units >= 5:
            hits.append(lo <= truth <= hi)
            widths.append(hi - lo)
    assert len(hits) >= 140
    assert np.mean(hits) >= 0.88, np.mean(hits)
    assert truth < 0.9  # cooperation helps: the ratio measures something


def test_the_sign_test_null_holds_for_an_error_persisting_along_one_axis():
    # exactly consistent: along x the error is one N(0, 1) draw for the whole run, along y
    # white; a_r = z^2 + mean_k w_k^2, P(a_r > 2) = P(z^2 > 1) = 0.317, below the 0.368 of a
    # scaled chi-square(2), with which 39% of 300-run experiments came out conservative or
    # mixed (issue #28)
    rng = np.random.default_rng(5)
    K, runs = 200, 300
    wrong = 0
    for _ in range(300):
        z = rng.standard_normal(runs) ** 2
        w = (rng.standard_normal((runs, K)) ** 2).mean(axis=1)
        per_run = z + w
        assert sign_test(per_run, 2) in ("consistent", "optimistic", "conservative")
        wrong += nees_test(per_run, 2).verdict in ("conservative", "mixed")
    assert wrong / 300 <= 0.06, wrong / 300


def test_coopfg_dataset_judges_over_time_blocks(tmp_path, mrclam_root):
    from coopfg.cli import main

    out = tmp_path / "rec"
    assert main(["dataset", "mrclam", "--root", str(mrclam_root), "--a1", "1", "--a2", "2",
                 "--duration", "300", "--runs", "3", "--estimators", "a2-only,ut-sci-radial",
                 "--out", str(out), "--no-progress"]) == 0  # fmt: skip
    s = pd.read_csv(out / "summary.csv").set_index("estimator")
    assert (s.loc[["a2-only", "ut-sci-radial"], "inference"] == "time blocks").all()
    # no interval over runs that share the recording
    assert s["rmse_ci95"].isna().all()
    units = s.loc["ut-sci-radial", "anees_pos_units"]
    assert units >= 1 and s.loc["ut-sci-radial", "anees_pos_block_epochs"] >= 1
    assert s["epochs_in_bounds_pos"].isna().all()
    md = (out / "summary.md").read_text()
    assert "Inference on a recording" in md and "are not independent" in md


def test_an_anees_beyond_one_nees_quantile_is_optimistic_however_few_the_blocks():
    from coopfg.evaluation.metrics import gross_verdict

    # a filter that diverged for the whole recording: one long excursion, too few blocks
    # for an interval, an ANEES in the millions
    diverged = np.r_[np.linspace(2, 1e6, 300), np.full(100, 1e6)]
    t = nees_test_in_time(diverged, 2)
    assert t.runs < 5 and np.isnan(t.ci_lo) and t.verdict == "optimistic"
    # its null: errors fully correlated over the whole average (a = one chi2(2) draw) is the
    # worst case, and it is called optimistic (conservative) at the nominal 2.5% each
    rng = np.random.default_rng(2)
    draws = rng.chisquare(2, 20000)
    verdicts = [gross_verdict(a, 2) for a in draws]
    assert 0.022 < np.mean([v == "optimistic" for v in verdicts]) < 0.028
    assert 0.022 < np.mean([v == "conservative" for v in verdicts]) < 0.028
    # a weight vector with many small weights is far less likely to reach it
    spread = rng.chisquare(2, (20000, 8)).mean(axis=1)
    assert np.mean([gross_verdict(a, 2) is not None for a in spread]) < 0.001


def test_what_the_blocks_leave_out_never_hides_the_anees_shown():
    """Found by a review: the verdict came from the block means, the ANEES shown from every
    epoch. A segment whose correlation time cannot be told no longer discards every block; a
    recording whose blocks hold under 90% of its epochs gets no interval; the gross check
    judges the ANEES shown."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(4)
    # a constant (diverged) recording: no correlation time at all, yet clearly optimistic
    assert nees_test_in_time(np.full(400, 1e6), 2).verdict == "optimistic"
    # a last segment too short for Sokal's window: the first one is still cut into blocks
    y = 2.0 * rng.chisquare(2, 400) / 2
    b = time_blocks(y, segments=(398,))
    assert b.count >= 5 and b.covered > 0.99
    # 1390 epochs of a consistent AR series, then 10 epochs of a filter gone wild: the ANEES
    # shown is far above one chi2(2) value, whatever the blocks that hold the first part say
    ar = lfilter([np.sqrt(1 - 0.81)], [1.0, -0.9], rng.standard_normal((2, 1390)), axis=1)
    wild = np.r_[(ar**2).sum(axis=0), 1000 * rng.chisquare(2, 10)]
    t = nees_test_in_time(wild, 2, segments=(1391,))
    assert t.mean > 7.38 and t.verdict == "optimistic"
    # blocks that hold too little of the recording give no interval: a 100-epoch segment
    # shorter than the 108-epoch blocks that a strongly correlated 600-epoch one asks for
    y2 = (lfilter([np.sqrt(1 - 0.95**2)], [1.0, -0.95],
                  np.random.default_rng(2).standard_normal((2, 700)), axis=1) ** 2).sum(axis=0)
    blocks = time_blocks(y2, segments=(601,))
    assert blocks.length > 100 and blocks.covered < 0.9 and blocks.count >= 5
    t = nees_test_in_time(y2, 2, segments=(601,))
    assert np.isnan(t.ci_lo) and t.verdict == "not enough data to tell"
    # a missing epoch costs its block nothing
    gap = y.copy()
    gap[5] = np.nan
    assert not np.isnan(time_blocks(gap, length=20).means(gap)).any()


def test_units_exactly_at_n_count_for_neither_side():
    assert nees_test(np.full(12, 2.0), 2).verdict == "consistent"
    assert sign_test(np.full(12, 2.0), 2) == "consistent"


@pytest.fixture(scope="module")
def frozen_team_verdicts():
    """The recording-level verdicts (time blocks) of the non-anchors' ANEES on 40 simulated
    team recordings of 20 runs each (:func:`coopfg.simulation.frozen.frozen_team`: the runs
    share one truth and its ranges), CV truth: a mutual ring with lost
    broadcasts and a one-way chain, for the estimators that claim consistency by a CI
    bound and for naive-ekf, which reuses information."""
    from coopfg.estimators.registry import make_estimator
    from coopfg.evaluation.metrics import nees
    from coopfg.simulation.frozen import frozen_team
    from coopfg.simulation.team import team_from_options

    cfg = ScenarioConfig(epochs=300, truth_motion="cv", range_std=2.0)
    out = {}
    for n, topology, mutual, drop in ((4, "ring", True, 0.3), (5, "chain", False, 0.0)):
        spec = team_from_options(cfg, n, 1, topology, mutual, comm_drop=drop)
        verdicts = {name: [] for name in ("dci", "dmv", "naive-ekf")}
        for recording in range(40):
            team = frozen_team(spec, cfg, 5, 20, recording)
            for name in verdicts:
                e = make_estimator(name).estimate(team)
                err = e.x[:, 1:, :, :2] - team.truth[:, 1:, :, :2]
                series = nees(err, e.P[:, 1:, :, :2, :2])[..., 1:].mean(axis=(0, 1))
                verdicts[name].append(nees_test_in_time(series, 2).verdict)
        out[topology] = verdicts
    return out


def test_frozen_teams_share_the_recording_and_redraw_only_the_synthetic_noise():
    from coopfg.simulation.frozen import frozen_team
    from coopfg.simulation.team import team_from_options

    cfg = ScenarioConfig(epochs=40, truth_motion="cv")
    spec = team_from_options(cfg, 4, 1, "ring", True, comm_drop=0.3)
    team = frozen_team(spec, cfg, 3, 4)
    for shared in (team.truth, team.ranges, team.fix_mask):
        assert np.array_equal(shared[0], shared[3], equal_nan=True)
    ok = team.fix_mask[0]
    assert ok[1:].any()  # the non-anchors have fixes to redraw
    assert not np.allclose(team.fix[0][ok], team.fix[1][ok])  # each run's own fix noise
    assert not np.allclose(team.x0[0], team.x0[1])  # and its own initial errors
    # and its own lost broadcasts, as --comm-drop draws them per run on a recording
    assert not team.delivered[0].all() and not np.array_equal(team.delivered[0],
                                                              team.delivered[1])  # fmt: skip
    # the pool's initial-error factors are each run's (the offsets they describe)
    pool = frozen_team(spec, ScenarioConfig(epochs=40, truth_motion="cv", noise_levels="pool"),
                       3, 4)  # fmt: skip
    assert not np.array_equal(pool.pos_offset[0], pool.pos_offset[1])
    assert np.array_equal(pool.z_range[0], pool.z_range[3])


@pytest.mark.parametrize("topology", ["ring", "chain"])
@pytest.mark.parametrize("name", ["dci", "dmv"])
def test_ci_bounds_are_not_optimistic_on_simulated_team_recordings(frozen_team_verdicts,
                                                                   topology, name):  # fmt: skip
    """dci and dmv claim consistency (a CI bound): on recordings, whose runs share one
    truth, their verdict is consistent or conservative but on few (measured: never in 80
    recordings; a consistent estimator is told wrongly on ~5-7%); naive-ekf on the same
    recordings is told optimistic on most (measured 74 of 80), so the test can fail."""
    verdicts = frozen_team_verdicts[topology]
    told = [v for v in verdicts[name] if v != "not enough data to tell"]
    assert len(told) >= 28, len(told)  # blocks enough to say something on most
    assert np.mean([v in ("optimistic", "mixed") for v in told]) <= 0.1
    naive = verdicts["naive-ekf"]
    assert np.mean([v == "optimistic" for v in naive]) >= 0.75
