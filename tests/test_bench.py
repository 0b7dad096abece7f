"""coopfg bench's pieces on tiny inputs: every ratio compares like with like. (Speed itself
is measured by ``coopfg bench``, never asserted in a test.)"""

import numpy as np
from coopfg.baselines.isam2 import ISAM2Settings

from coopfg.estimators.reference import ut_sci_reference
from coopfg.estimators.registry import make_pair_estimator, pair_estimators
from coopfg.runners import bench
from coopfg.runners.paper import pool_config
from coopfg.simulation.pair import generate


def test_bench_times_every_batched_estimator():
    centralized = {"isam2", "isam2-smoother", "isam2-matched"}
    assert set(bench.BATCHED) == set(pair_estimators()) - centralized  # the built-ins
    both = bench.bench_batched(4, 20, repeats=2)
    assert set(both) == {"cv", "unicycle"}
    for batched in both.values():
        assert set(batched) == set(bench.BATCHED)
        assert all(v["runs"] == 4 and v["epochs"] == 20 and v["repeats"] == 2
                   and v["steps_per_s"] == 80 / v["seconds"] for v in batched.values())  # fmt: skip


def test_bare_gtsam_loop_does_the_estimators_work():
    # the estimator-over-bare ratio means something only if both compute the same estimates
    sc = generate(pool_config(epochs=30), 0, range(2))
    est = make_pair_estimator("isam2").estimate(sc)
    for r in range(sc.runs):
        graphs = bench.isam2_epoch_graphs(sc, r, ISAM2Settings())
        for marginals in (False, True):
            x = bench.bare_isam2_loop(graphs, ISAM2Settings(), marginals)
            np.testing.assert_allclose(x, est.x[r], rtol=0, atol=1e-9)


def test_reference_loop_in_bench_is_the_tested_reference():
    # bench times ut_sci_reference on the pool; it must agree with the batched filter there
    sc = generate(pool_config(epochs=60), 0, range(2))
    est = make_pair_estimator("ut-sci").estimate(sc)
    for r in range(sc.runs):
        xs, _ = ut_sci_reference(sc, r)
        np.testing.assert_allclose(est.x[r], xs, rtol=0, atol=1e-5)
    assert bench.bench_reference(1, 20)["filterpy_loop_ut_sci"]["epochs"] == 20


def test_targets_sit_beside_their_figures_and_can_fail():
    """Every issue #12 target is judged against its goal in the right direction: a result
    with each figure on the good side meets all, one bad figure fails exactly its target."""
    names = bench.FILTER_TARGETS

    def result(cv_rate, uni_ratio, team_ratio, isam2, smoother, warm, first, imp, checks=1.5):
        cv = {n: {"steps_per_s": cv_rate, "runs": 1000, "peak_mib": 100.0} for n in names}
        uni = {n: {"steps_per_s": cv_rate * uni_ratio} for n in names}
        curve = {"sizes": [2, 16], "ut-sci": {"team_over_pair": [team_ratio] * 2},
                 "naive-ekf": {"team_over_pair": [1.0, 1.0]}}  # fmt: skip
        return {"estimators": cv, "estimators_unicycle": uni, "teams": {"curve": curve},
                "isam2": {"estimator_over_bare_with_marginals": isam2},
                "smoother": {"both_over_isam2": smoother},
                "main_job": {"warm_s": warm, "first_minus_warm_s": first},
                "import": {"import_coopfg_s": imp},
                "isam2_recording": {"recording": "Plaza1", "checks_over_plain": checks},
                "ratios": {"pool_40000x400_batched_seconds_estimate": 30.0}}  # fmt: skip

    good = bench.targets(result(2e6, 0.8, 1.1, 1.2, 1.2, 30.0, 10.0, 0.2))
    assert all(row["met"] for row in good) and len(good) == 2 * len(names) + 4 + 7
    # the lead's decisions: the main job's 40 s withdrawn (no target, however slow), the
    # smoother's marginals at ~1.6x of the causal pass accepted
    slow_job = bench.targets(result(2e6, 0.8, 1.1, 1.2, 1.55, 90.0, 10.0, 0.2))
    assert all(row["met"] for row in slow_job)
    assert not any("main job, warm" in row["target"] for row in slow_job)
    heavy = bench.targets(result(2e6, 0.8, 1.1, 1.2, 1.7, 30.0, 10.0, 0.2))
    assert [r["target"] for r in heavy if not r["met"]] == [
        "isam2 + isam2-smoother / isam2 alone (one pass)"]
    bad = bench.targets(result(2e6, 0.8, 1.5, 1.2, 1.2, 30.0, 10.0, 0.2))
    failed = [row["target"] for row in bad if not row["met"]]
    assert failed == ["ut-sci: team per agent-range-update / pair per step, 2 agents",
                      "ut-sci: team per agent-range-update / pair per step, 16 agents"]
    # issue #31: iSAM2's recording checks at most twice plain iSAM2's time
    costly = bench.targets(result(2e6, 0.8, 1.1, 1.2, 1.2, 30.0, 10.0, 0.2, checks=2.5))
    assert [r["target"] for r in costly if not r["met"]] == [
        "isam2 with the fix and descent checks / without, Plaza1"]
    slow = bench.targets(result(9e5, 0.8, 1.1, 1.2, 1.2, 30.0, 10.0, 0.2))
    assert sum(not row["met"] for row in slow) == len(names)


def _fused_ranges(team) -> int:
    """The agent-range-updates a decentralized team filter makes, counted from the scenario:
    each end of a mutual link fuses a usable range whose partner's broadcast reached it,
    in an epoch without its own usable fix (the paper's rule)."""
    ok, fix = team.usable_ranges(), team.usable_fix()
    count = 0
    for e, (s, t) in enumerate(team.links):
        for a, b in ((s, t), (t, s)):
            count += int((ok[:, e] & team.delivered[:, a, b] & ~fix[:, a]).sum())
    return count


def test_team_curve_and_smoother_share_measure_like_with_like():
    curve = bench.bench_team_curve(20, updates=2000, sizes=(2, 3))
    for name in ("ut-sci", "naive-ekf"):
        row = curve[name]
        # the time is divided by the updates the team really made
        assert row["updates"] == [_fused_ranges(bench._team(n, 20, runs))
                                  for n, runs in zip((2, 3), row["runs"], strict=True)]
        assert row["updates"][1] > row["updates"][0] > 0
        assert len(row["team_over_pair"]) == 2 and all(r > 0 for r in row["team_over_pair"])
        np.testing.assert_allclose(
            np.array(row["team_us_per_update"]) / np.array(row["pair_us_per_step"]),
            row["team_over_pair"])
    share = bench.bench_smoother(1, 20)
    assert share["both_over_isam2"] > 1 and share["smoothing_s_per_run"] > 0


def test_import_coopfg_leaves_the_heavy_libraries_for_later():
    """``import coopfg`` (bench target: under 0.5 s) loads none of the libraries that cost
    most to import; each is loaded where it is used (measured: scipy.stats alone took
    0.84 s of a 1.0 s import when the registry's import of the gate pulled it in)."""
    import subprocess
    import sys

    heavy = ("scipy.stats", "gtsam", "matplotlib", "pandas", "numba", "dask")
    code = f"import sys, coopfg; print([m for m in {heavy!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()  # fmt: skip
    assert out == "[]", out


def test_isam2_check_cost_compares_the_checked_pass_with_the_plain_one():
    """Issue #31's figure: iSAM2 as coopfg dataset runs it (fix and descent checks) over the
    same pass without them, on one short window of Plaza1; the plain pass never restarts
    (the checked one has no cause to there since the graph takes every range: the events
    example's test below has restarts)."""
    rec = bench.bench_isam2_recording(60.0)
    plain, checked = rec["partial_relinearization_check"], rec["with_fix_and_descent_checks"]
    assert plain["restarts"] == 0
    assert rec["checks_over_plain"] == checked["seconds"] / plain["seconds"]


def test_isam2_check_cost_on_the_events_example_is_a_target():
    """The same figure on the events example (a team: three robots and a post): the plain
    pass never restarts, the checked one does; the ratio is the checked pass's seconds over
    the plain one's, and it is judged as a target of its own."""
    row = bench.bench_isam2_checks(None)["events example"]
    assert row["agents"] == 4 and row["plain"]["restarts"] == 0 < row["checks"]["restarts"]
    assert row["checks_over_plain"] == row["checks"]["seconds"] / row["plain"]["seconds"]
    result = {"isam2_checks": {"events example": {"checks_over_plain": 2.5}}}
    rows = [r for r in bench.targets(_minimal_result(result))
            if r["target"].endswith("events example")]  # fmt: skip
    assert [(r["measured"], r["met"]) for r in rows] == [(2.5, False)]


def _minimal_result(extra: dict) -> dict:
    """A bench result with every figure :func:`bench.targets` reads, plus ``extra``."""
    names = bench.FILTER_TARGETS
    cv = {n: {"steps_per_s": 2e6, "runs": 1000, "peak_mib": 100.0} for n in names}
    return {"estimators": cv, "estimators_unicycle": cv,
            "teams": {"curve": {"sizes": [2], "ut-sci": {"team_over_pair": [1.0]},
                                "naive-ekf": {"team_over_pair": [1.0]}}},
            "isam2": {"estimator_over_bare_with_marginals": 1.0},
            "smoother": {"both_over_isam2": 1.0}, "import": {"import_coopfg_s": 0.1},
            "ratios": {"pool_40000x400_batched_seconds_estimate": 30.0}, **extra}  # fmt: skip


def test_pf_rate_counts_the_run_epochs_and_particles_it_timed():
    out = bench.bench_pf(2, 30, particles=200)
    for motion in ("cv", "unicycle"):
        row = out[motion]
        assert row["steps_per_s"] == 2 * 30 / row["seconds"]
        assert row["particle_steps_per_s"] == 2 * 30 * 200 / row["seconds"]
