"""The one outlier policy (``coopfg.estimators.gate``): every estimator and the graph reject
planted outliers, leave clean ranges alone at the rate the chi-square quantile promises,
the compiled kernels gate as the numpy path does, and with the gate off nothing changes."""

import functools

import numpy as np
import pytest
from scipy.stats import binomtest

from coopfg.config import FilterConfig, ScenarioConfig
from coopfg.estimators.gate import nis_threshold
from coopfg.estimators.registry import available_estimators, make_pair_estimator
from coopfg.runners.montecarlo import MonteCarloResult, evaluate_estimators
from coopfg.simulation.pair import generate

FUSING = [n for n in available_estimators() if n != "a2-only"]
CFG = ScenarioConfig(epochs=120)
CENTRAL = ("isam2", "isam2-smoother", "central-ekf")


def _plant(sc, share: float, seed: int = 99):
    """A ``share`` of the ranges of ``sc`` made 3-10 m long (in place); the planted mask."""
    rng = np.random.default_rng(seed)
    planted = sc.range_mask & (rng.random(sc.ranges.shape) < share)
    sc.ranges = np.where(planted, sc.ranges + rng.uniform(3.0, 10.0, sc.ranges.shape),
                         sc.ranges)  # fmt: skip
    return planted


def _with_outliers(share: float = 0.05, runs: int = 16, seed: int = 3):
    """Simulated runs (0.3 m ranges, so 3-10 m is an outlier) with planted outliers."""
    sc = generate(ScenarioConfig(epochs=120, range_std=0.3, a2_fix_std=1.0), seed, range(runs))
    return sc, _plant(sc, share)


@pytest.fixture
def mrclam_slice(mrclam_root):
    return _mrclam_slice(str(mrclam_root))


@functools.lru_cache(maxsize=1)
def _mrclam_slice(mrclam_root):
    """MR.CLAM robots 1 -> 2, the whole recording, the measured models, 5% of the ranges
    3-10 m long."""
    from coopfg.datasets.calibration import calibrate
    from coopfg.datasets.mrclam import load_mrclam
    from coopfg.datasets.recorded_team import recorded_scenario
    from coopfg.datasets.scenario import FixPlan

    rec = load_mrclam(mrclam_root, 1, 2)
    plan = FixPlan(sensors=calibrate(rec, ["robot1", "robot2"]))
    sc = recorded_scenario(rec, "robot1", "robot2", 2, 0, plan)
    return sc, _plant(sc, 0.05)


def test_the_threshold_is_the_chi_square_quantile():
    assert nis_threshold(0.99) == pytest.approx(6.634897, rel=1e-6)
    assert nis_threshold(0.0) == np.inf


#: optimistic on MR.CLAM (position ANEES ~30, reports/real_data.md): their gates reject
#: clean ranges too, up to 6% of them here (measured 5.4% naive-ekf, 2.9% central-ekf)
OPTIMISTIC = ("naive-ekf", "central-ekf")


@pytest.mark.parametrize("name", FUSING)
def test_every_estimator_rejects_planted_outliers_on_a_recording(name, mrclam_slice):
    """5% of MR.CLAM's ranges 3-10 m long: every estimator's gate (p = 0.999) rejects
    nearly all of those it is offered and few others. Against the same estimator fusing
    them, the Kalman-type updates (naive ones, central-ekf) get much better; the SCI/CI
    filters are no worse: they ignore such ranges by themselves (the UT pseudo-measurement
    of a range far longer than the predicted distance has a covariance that many times the
    prior's across the ray, and the fusion weights it out; measured equal to 1e-11)."""
    sc, planted = mrclam_slice
    fc = {"motion": "unicycle"}
    gate = {"range_gate": 0.999, "isam2_range_gate": 0.999}  # the filters' and the graph's
    on = make_pair_estimator(name, FilterConfig(**gate, **fc)).estimate(sc)
    rejected = on.skipped["ranges_rejected"]
    # the decentralized filters never fuse a range in an epoch with an A2 fix
    fused = sc.range_mask if name in CENTRAL else sc.decentralized_measurements().range_mask
    offered = int((planted & fused).sum())
    assert offered > 20
    clean_share = 0.06 if name in OPTIMISTIC else 0.02
    assert 0.8 * offered <= rejected <= offered + clean_share * int(fused.sum()), (
        rejected, offered)  # fmt: skip
    if name.startswith("isam2"):  # iSAM2 fusing the outliers takes 10x longer: checked below
        return
    off = make_pair_estimator(name, FilterConfig(**fc)).estimate(sc)
    assert "ranges_rejected" not in off.skipped
    err_on = np.linalg.norm(on.x[..., :2] - sc.truth[:, 1][..., :2], axis=-1).mean()
    err_off = np.linalg.norm(off.x[..., :2] - sc.truth[:, 1][..., :2], axis=-1).mean()
    if name.startswith(("naive", "central")):
        assert err_on < 0.7 * err_off, (name, err_on, err_off)
    else:
        assert err_on <= err_off + 1e-6, (name, err_on, err_off)


@pytest.mark.parametrize("name", ["central-ekf", "isam2", "ut-sci", "ut-ci", "a2-only"])
def test_clean_ranges_are_rejected_at_about_one_minus_p(name):
    """No outliers, the truth following the filters' CV model: at p = 0.95 the centralized
    estimators, whose predictions are consistent there, reject 5% of the ranges (binomial
    test, alpha 1e-3); the SCI/CI filters, conservative by construction, at most that."""
    sc = generate(ScenarioConfig(epochs=120, truth_motion="cv"), 4, range(24))
    est = make_pair_estimator(name, FilterConfig(range_gate=0.95, isam2_range_gate=0.95)
                              ).estimate(sc)  # fmt: skip
    if name == "a2-only":  # fuses no range, so rejects none
        assert "ranges_rejected" not in est.skipped
        return
    fused = sc.range_mask if name in CENTRAL else sc.decentralized_measurements().range_mask
    n, k = int(fused.sum()), est.skipped["ranges_rejected"]
    if name in CENTRAL:
        assert binomtest(k, n, 0.05).pvalue > 1e-3, (k, n)
    else:
        assert k / n < 0.05 + 3 * np.sqrt(0.05 * 0.95 / n), (k, n)


@pytest.mark.parametrize("name", ["ut-sci", "ut-ci"])
def test_the_kernel_gates_as_the_numpy_path(name):
    sc, _ = _with_outliers(runs=12)
    fc = {"range_gate": 0.99}
    a = make_pair_estimator(name, FilterConfig(engine="numba", **fc)).estimate(sc)
    b = make_pair_estimator(name, FilterConfig(engine="numpy", **fc)).estimate(sc)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.nis, b.nis, rtol=1e-9, atol=1e-9)
    assert a.skipped == b.skipped and a.skipped["ranges_rejected"] > 10


def test_the_team_kernel_gates_as_the_numpy_agents_loop():
    from coopfg.estimators.registry import make_estimator
    from coopfg.simulation.team import AgentSpec, LinkSpec, TeamSpec, generate_team

    agents = (AgentSpec("a", "a1-rectangle", "every", fix_std=0.5),
              AgentSpec("b", "circle", "random", fix_probability=0.1),
              AgentSpec("c", "donut", "never"))  # fmt: skip
    spec = TeamSpec(agents, (LinkSpec(1, 0), LinkSpec(2, 1), LinkSpec(2, 0, mutual=False)))
    team = generate_team(spec, ScenarioConfig(epochs=80, truth_motion="cv", range_std=2.0), 5,
                         range(10))  # fmt: skip
    team.ranges = team.ranges.copy()
    team.ranges[:, :, 10::9] += 8.0
    out = [make_estimator("ut-sci", FilterConfig(engine=e, range_gate=0.99)).estimate(team)
           for e in ("numpy", "numba")]  # fmt: skip
    np.testing.assert_allclose(out[1].x, out[0].x, rtol=0, atol=1e-8)
    # 11 of the 240 planted outliers under the split of issue #28, whose larger (sound)
    # covariances let more of them through the gate than the rule before it did (59)
    assert out[0].skipped == out[1].skipped and out[0].skipped["ranges_rejected"] > 5


def test_with_the_gate_off_a_simulation_is_unchanged():
    """range_gate 0 (the default) gives the same numbers as no gate at all: the summary of a
    comparison is byte-identical and has no ranges_rejected column."""
    sc = generate(CFG, 2, range(8))
    names = ["ut-sci", "central-ekf", "isam2", "a2-only"]
    a = MonteCarloResult.merge(names, [evaluate_estimators(sc, names, FilterConfig())])
    b = MonteCarloResult.merge(names, [evaluate_estimators(sc, names,
                                                           FilterConfig(range_gate=0.0))])
    assert a.summary().to_csv() == b.summary().to_csv()
    assert "ranges_rejected" not in a.summary()
    gated = MonteCarloResult.merge(names, [evaluate_estimators(sc, names,
                                                               FilterConfig(range_gate=0.999))])
    s = gated.summary().set_index("estimator")
    assert s.loc["a2-only", "ranges_rejected"] == 0 and s["ranges_rejected"].notna().all()


def test_the_graph_keeps_rejected_ranges_out():
    from coopfg.baselines.isam2 import ISAM2Settings, solve_pair_run

    sc, planted = _with_outliers(runs=2)
    _, graph, _ = solve_pair_run(sc, 0, ISAM2Settings(range_gate=0.999))
    kept = {int(lbl[2]) for lbl in graph.seen if lbl[0] == "range"}  # ("range", link, k)
    planted_epochs = set(np.flatnonzero(planted[0]))
    clean = set(np.flatnonzero(sc.range_mask[0, 0])) - planted_epochs
    assert len(kept & planted_epochs) <= 0.2 * len(planted_epochs)
    assert len(clean - kept) <= 0.01 * len(clean) + 2
    assert graph.rejected == len(set(np.flatnonzero(sc.range_mask[0, 0])) - kept)


def test_the_filters_gate_leaves_the_graph_whole():
    """Issue #31 point 3: ``--range-gate`` gates the filters only; the graph takes every
    range unless asked for its own gate (``--isam2-range-gate``), which then keeps the
    planted outliers out."""
    sc, planted = _with_outliers(runs=2)
    filters_only = make_pair_estimator("isam2", FilterConfig(range_gate=0.999)).estimate(sc)
    ungated = make_pair_estimator("isam2", FilterConfig()).estimate(sc)
    assert filters_only.skipped.get("ranges_rejected", 0) == 0
    np.testing.assert_array_equal(filters_only.x, ungated.x)
    both = FilterConfig(range_gate=0.999, isam2_range_gate=0.999)
    gated = make_pair_estimator("isam2", both).estimate(sc)
    assert gated.skipped["ranges_rejected"] >= 0.8 * int(planted.sum())
