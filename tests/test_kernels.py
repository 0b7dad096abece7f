"""The compiled engine against the readable numpy path, to 1e-9: every decentralized rule,
both motion models, the pair and a team."""

import numba  # noqa: F401  (a dependency: its absence fails this module, never skips it)
import numpy as np
import pytest

from coopfg.config import FilterConfig, ScenarioConfig
from coopfg.estimators.agent1 import a1_track
from coopfg.estimators.registry import make_estimator, make_pair_estimator
from coopfg.runners.paper import pool_config
from coopfg.simulation.pair import generate

CASES = {
    "default": ScenarioConfig(epochs=150),
    "pool": pool_config(epochs=150),
    "donut-random-fixes": ScenarioConfig(epochs=150, path="donut", a2_fix_schedule="random"),
}
#: precise sensors (2 mm ranges and A1 fixes): ICI's objective flat to round-off across its
#: finest grid step, where the weight's root lay outside the finest bracket (a review: the
#: engines 7e-8 m apart). Only the range rules: there the whole-team protocols' numerics
#: (bda's Schmidt factor solved through a pseudo-inverse of a near-singular factor, the
#: downdates of P along a 2 mm line of sight) put their two engines up to 1e-3 apart
#: relative (measured: bda with the unicycle model 5.8e-4 m), both at their precision
PRECISE = ScenarioConfig(epochs=150, range_std=0.002, a1_fix_std=0.002)
RANGE_RULES = ["ut-sci", "ut-ci", "ut-sci-radial", "naive-ut-kf", "naive-ekf", "dci", "ut-ici"]
#: gs-ci's team estimates are EKFs whose covariance it downdates as P - K S K' and
#: re-inverts each epoch it talks: where an agent goes long unfixed (P ~ 1000 m^2 on the
#: donut pair, a range of 1 m std then takes off nearly all of P along the line of sight)
#: the two engines' round-off grows to a relative 4e-8 in P and 4e-9 in x (7e-8 m) before
#: a fix resets it (measured; 2e-11 on the pool's pair); the others agree to 1e-9
LOOSER = {"gs-ci": {"rtol": 1e-7, "atol": 1e-8}}


#: every pair estimator with a compiled form
COMPILED = ["ut-sci", "ut-ci", "ut-sci-radial", "naive-ut-kf", "naive-ekf", "a2-only", "dci",
            "ut-ici", "bda", "dmv", "gs-ci"]


def _both_engines(name, sc, **options):
    a = make_pair_estimator(name, FilterConfig(engine="numba", **options)).estimate(sc)
    b = make_pair_estimator(name, FilterConfig(engine="numpy", **options)).estimate(sc)
    return a, b


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", COMPILED)
@pytest.mark.parametrize("motion", ["cv", "unicycle"])
@pytest.mark.parametrize("fuse", [False, True], ids=["paper", "fuse-range-with-fix"])
def test_kernel_equals_numpy_path(case, name, motion, fuse):
    _equal_engines(CASES[case], name, motion, fuse)


@pytest.mark.parametrize("name", RANGE_RULES)
@pytest.mark.parametrize("motion", ["cv", "unicycle"])
def test_the_range_rules_kernels_with_precise_sensors(name, motion):
    _equal_engines(PRECISE, name, motion, False)


def _equal_engines(config, name, motion, fuse):
    sc = generate(config, 8, range(40))
    sc.ranges = sc.ranges.copy()
    sc.ranges[0, 0, 5], sc.ranges[1, 0, 7] = np.nan, -1.0  # skipped by both
    a, b = _both_engines(name, sc, motion=motion, fuse_range_with_fix=fuse)
    assert a.x.shape == b.x.shape == (40, 151, 4 if motion == "cv" else 3)
    np.testing.assert_allclose(a.x, b.x, **LOOSER.get(name, {"rtol": 0.0, "atol": 1e-9}))
    np.testing.assert_allclose(a.P, b.P, **LOOSER.get(name, {"rtol": 1e-9, "atol": 1e-9}))
    if name == "a2-only":
        assert a.nis is None and b.nis is None
    else:
        np.testing.assert_allclose(a.nis, b.nis, **LOOSER.get(name, {"rtol": 1e-9, "atol": 1e-9}))
        # dmv fuses no range of the paper's pair: A2 is never n times less certain along
        # the line of sight than A1 and the range noise together (g <= n, its weight 1);
        # its CI and exact updates are compared on the teams below
        assert np.isfinite(b.nis).sum() > 40 * 20 or name == "dmv"
    assert a.skipped == b.skipped and a.motion == b.motion


def test_kernel_equals_numpy_path_on_ten_minutes_of_a_recording(mrclam_root, tmp_path):
    """``coopfg dataset`` on MR.CLAM 4 -> 3 (600 s, 10 runs, the unicycle model and sensor
    models measured on the recording) with each engine: the same per-run figures. Before
    the SCI weight was kept off 0 where Pd != 0 (fusion.OMEGA_FLOOR) one engine's RMSE was
    2.3x the other's in a run (measured: 132% apart; 5e-9 with the floor), from an update
    at omega ~1e-12 whose rounding the two made differently."""
    import pandas as pd

    from coopfg.cli import main

    runs = {}
    for engine in ("numpy", "numba"):
        out = tmp_path / engine
        main(["dataset", "mrclam", "--root", str(mrclam_root), "--a1", "4", "--a2", "3",
              "--duration", "600", "--runs", "10", "--estimators", "ut-sci", "--engine", engine,
              "--no-progress", "--out", str(out)])  # fmt: skip
        df = pd.read_csv(out / "runs.csv")
        runs[engine] = df[df["estimator"] == "ut-sci"]
    for col in ("rmse", "max_error", "anees_pos_run", "anees_full_run", "nis_run"):
        np.testing.assert_allclose(runs["numba"][col], runs["numpy"][col], rtol=1e-6, err_msg=col)


@pytest.mark.parametrize("name", ["ut-sci", "naive-ekf"])
def test_the_kernels_gate_on_recorded_odometry_scales(name):
    """The unicycle model with a gate and odometry densities per agent (as on recordings):
    both engines reject the same ranges and agree on the rest."""
    sc = generate(ScenarioConfig(epochs=200, range_std=0.5), 3, range(20))
    sc.ranges = sc.ranges + np.where(np.arange(sc.t.size) % 9 == 0, 6.0, 0.0)  # outliers
    sc.odom_density = ((1e-4, 1e-5, 1e-5), (4e-3, 1e-3, 4e-4))
    a, b = _both_engines(name, sc, motion="unicycle", range_gate=0.999)
    assert a.skipped == b.skipped and b.skipped["ranges_rejected"] > 20 * 10
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-9)


def test_the_engine_alone_is_a1_track():
    """A1's filter in the engine (the pair's agent 0, its fixes only) against
    coopfg.estimators.agent1.a1_track, the numpy path of A1's Kalman filter."""
    from coopfg.estimators.engine import compiled_agents
    from coopfg.simulation.motion import motion_model

    sc = generate(ScenarioConfig(epochs=100), 1, range(10))
    x_ref, P_ref = a1_track(sc)
    team = sc
    x, P, *_ = compiled_agents(team, motion_model(team, "cv"), None, FilterConfig(), [0])
    np.testing.assert_allclose(x[:, 0], x_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P[:, 0], P_ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_agents_returned_with_ranges_are_the_full_results_rows(engine):
    """``agents`` with ranges names the agents returned, while every agent is filtered
    (the broadcasts need them): the rows of the full result, on a team whose agent 2 has
    no partner of its own (it ranges to nobody, agent 1 ranges to it)."""
    from coopfg.simulation.motion import motion_model
    from coopfg.simulation.team import AgentSpec, LinkSpec, TeamSpec, generate_team

    agents = (AgentSpec("a", "a1-rectangle", "every", fix_std=0.5),
              AgentSpec("b", "circle", "periodic", fix_period=5),
              AgentSpec("c", "donut", "every"))  # fmt: skip
    links = (LinkSpec(1, 0), LinkSpec(1, 2, mutual=False))
    team = generate_team(TeamSpec(agents, links), ScenarioConfig(epochs=60), 2, range(6))
    for name in ("ut-sci", "ut-sci-radial", "naive-ekf"):
        est = make_estimator(name, FilterConfig(engine=engine))
        model = motion_model(team, "cv")
        full = est.run_agents(team, model)
        some = est.run_agents(team, model, agents=[2, 1])
        assert full[2].sum() > 0 and some[2].shape == (6, 2, 61)
        for whole, part in zip(full, some, strict=True):
            np.testing.assert_array_equal(part, whole[:, [2, 1]])


def test_coincident_agents_in_the_kernel():
    sc = generate(ScenarioConfig(epochs=20), 0, range(2))
    sc.x0[:, 1, :2] = sc.x0[:, 0, :2]
    sc.ranges = sc.ranges.copy()
    sc.ranges[:, 0, 1] = 0.0
    est = make_pair_estimator("ut-sci", FilterConfig(engine="numba")).estimate(sc)
    assert np.all(np.isfinite(est.x)) and np.all(np.isfinite(est.P))


@pytest.mark.parametrize(
    "name", ["ut-sci", "ut-ci", "ut-sci-radial", "naive-ut-kf", "naive-ekf", "solo", "dci",
             "ut-ici", "bda", "dmv", "gs-ci"])
@pytest.mark.parametrize("motion", ["cv", "unicycle"])
@pytest.mark.parametrize("fuse", [False, True])
def test_team_kernel_equals_the_numpy_agents_loop(name, motion, fuse):
    """The compiled team filter against filter_agents (the numpy path): every agent's x, P
    and the NIS of every range it fused, on a team with one-way and mutual links, lost
    broadcasts, anchors fixed every epoch and sporadic fixes."""
    from coopfg.estimators.registry import make_estimator
    from coopfg.simulation.team import AgentSpec, LinkSpec, TeamSpec, generate_team

    cfg = ScenarioConfig(epochs=80, truth_motion="cv" if motion == "cv" else "path",
                         range_std=2.0)  # fmt: skip
    agents = (AgentSpec("a", "a1-rectangle", "every", fix_std=0.5),
              AgentSpec("b", "circle", "random", fix_probability=0.1),
              AgentSpec("c", "donut", "periodic", fix_period=7),
              AgentSpec("d", "cv", "never"))  # fmt: skip
    links = (LinkSpec(1, 0), LinkSpec(2, 1, mutual=False), LinkSpec(3, 2, drop=0.3),
             LinkSpec(3, 0, every=2), LinkSpec(2, 0))  # fmt: skip
    team = generate_team(TeamSpec(agents, links, comm_drop=0.25), cfg, 5, range(12))
    options = dict(fuse_range_with_fix=fuse, motion=motion)
    numpy = make_estimator(name, FilterConfig(engine="numpy", **options))
    compiled = make_estimator(name, FilterConfig(engine="numba", **options))
    a, b = numpy.estimate(team), compiled.estimate(team)
    assert b.x.shape == a.x.shape == (12, 4, 81, 4 if motion == "cv" else 3)
    np.testing.assert_allclose(b.x, a.x, **LOOSER.get(name, {"rtol": 0.0, "atol": 1e-8}))
    np.testing.assert_array_equal(b.sent, a.sent)  # dmv's depends on which ranges were exact
    np.testing.assert_allclose(b.P, a.P, rtol=1e-9, atol=1e-8)  # P of a never-fixed agent ~1e4
    assert a.skipped == b.skipped
    if name == "solo":
        assert a.nis_count is None and b.nis_count is None
        return
    np.testing.assert_array_equal(b.nis_count, a.nis_count)
    assert a.nis_count.sum() > 100
    # 1e-8 as x: the kernel's omega (Brent) and the numpy path's (bisection) agree to 2^-40,
    # and the never-fixed agent's states (P ~ 1e4) carry that to 3e-9 in a NIS (measured)
    np.testing.assert_allclose(b.nis_sum, a.nis_sum, rtol=1e-9, atol=1e-8)


@pytest.mark.parametrize("rule", ["private", "legacy"])
@pytest.mark.parametrize("name", ["ut-sci", "ut-sci-radial"])
@pytest.mark.parametrize("mutual, topology", [(True, "ring"), (False, "chain")],
                         ids=["mutual-ring", "one-way-chain"])  # fmt: skip
def test_team_kernel_equals_the_numpy_agents_loop_under_either_split(mutual, topology, name,
                                                                     rule):  # fmt: skip
    """The split's bookkeeping (coopfg.estimators.split_schedule) in both engines: a mutual
    ring (every agent on a cycle: both parts given up after a fused broadcast) and a one-way
    chain (no cycle: only the broadcast part), a third of the broadcasts lost, each split
    rule."""
    from coopfg.estimators.registry import make_estimator
    from coopfg.simulation.team import generate_team, team_from_options

    cfg = ScenarioConfig(epochs=80, truth_motion="cv", range_std=2.0)
    team = generate_team(team_from_options(cfg, 5, 1, topology, mutual, comm_drop=0.3), cfg,
                         3, range(10))  # fmt: skip
    a = make_estimator(name, FilterConfig(engine="numpy", split_rule=rule)).estimate(team)
    b = make_estimator(name, FilterConfig(engine="numba", split_rule=rule)).estimate(team)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(b.P, a.P, rtol=1e-9, atol=1e-8)
    np.testing.assert_array_equal(b.nis_count, a.nis_count)
    assert a.nis_count.sum() > 300


@pytest.mark.parametrize("motion", ["cv", "unicycle"])
def test_central_ekf_kernel_equals_its_numpy_path_on_the_pair(motion):
    sc = generate(CASES["pool"], 8, range(30))
    sc.ranges = sc.ranges + np.where(np.arange(sc.t.size) % 11 == 0, 8.0, 0.0)  # outliers
    a, b = _both_engines("central-ekf", sc, motion=motion, range_gate=0.999)
    assert a.skipped == b.skipped and b.skipped["ranges_rejected"] > 30
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a.nis, b.nis, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("motion", ["cv", "unicycle"])
def test_central_ekf_kernel_equals_its_numpy_path_on_a_team(motion):
    """Five agents, mutual all-to-all ranging, two anchors: every agent's block of the
    joint state and covariance and the NIS of every range."""
    from coopfg.baselines.central_ekf import CentralEKF

    from coopfg.simulation.motion import motion_model
    from coopfg.simulation.team import generate_team, team_from_options

    cfg = ScenarioConfig(epochs=60, truth_motion="cv" if motion == "cv" else "path",
                         range_std=1.0)  # fmt: skip
    team = generate_team(team_from_options(cfg, 5, 2, "all", True), cfg, 2, range(6))
    fc = FilterConfig(engine="numba", motion=motion)
    est = CentralEKF(fc)
    a = est.estimate(team)
    b = est.estimate_numpy(team, motion_model(team, motion))
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(a.nis_count, b.nis_count)
    assert b.nis_count.sum() > 6 * 60 * 10
    np.testing.assert_allclose(a.nis_sum, b.nis_sum, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", ["ut-sci", "central-ekf"])
def test_threads_share_the_runs_without_changing_them(name):
    """One thread, three threads (shares of 7, 7 and 6 runs) and two calls at once from two
    threads (as a multi-threaded Dask worker makes them) give bit-identical results."""
    from concurrent.futures import ThreadPoolExecutor

    from coopfg.estimators import engine

    sc = generate(pool_config(epochs=120), 5, range(20))
    est = make_pair_estimator(name, FilterConfig(engine="numba"))
    before = engine._threads
    try:
        engine.set_kernel_threads(1)
        one = est.estimate(sc)
        engine.set_kernel_threads(3)
        three = est.estimate(sc)
        with ThreadPoolExecutor(2) as pool:
            both = list(pool.map(est.estimate, [sc, sc]))
    finally:
        engine.set_kernel_threads(before)
    for other in (three, *both):
        np.testing.assert_array_equal(other.x, one.x)
        np.testing.assert_array_equal(other.P, one.P)
        np.testing.assert_array_equal(other.nis, one.nis)


def _random_spds(rng, n, count, scale):
    """``count`` of conftest's random SPD matrices, each at a random scale up to ``scale``
    and conditioned about 100 (conftest's default)."""
    from conftest import random_spd

    return np.stack([random_spd(rng, n, rng.uniform(1e-4, scale)) for _ in range(count)])


@pytest.mark.parametrize("split", [True, False], ids=["sci", "ci"])
def test_the_kernels_omega_is_the_numpy_bisections_to_its_tolerance(split, rng):
    """The kernel's omega (bisection to a bracket, then Brent) on 3000 random priors and
    pseudo-measurements, with the scale of one side up to 1e4 times the other's so that
    many roots sit near 0 or 1: against the same derivative bisected (within 2^-40 but
    where rounding blurs the sign, see below) and against the numpy path's bisection
    (fusion.optimal_omega, its own derivative)."""
    from coopfg.estimators import kernels as kn
    from coopfg.estimators.fusion import optimal_omega

    count = 3000
    P = _random_spds(rng, 4, count, 100.0)
    Pi = _random_spds(rng, 4, count, 1.0) if split else np.zeros((count, 4, 4))
    Pd = P + Pi if split else P  # the dependent part, positive definite; Pi its partner
    Py = _random_spds(rng, 2, count, 100.0) * rng.choice([1e-2, 1.0, 1e2], (count, 1, 1))
    H = np.hstack([np.eye(2), np.zeros((2, 2))])
    # one case at a time: where any case of a batch is singular, optimal_omega turns to
    # golden section for the whole batch (pinned to ~4e-9 only)
    ref = [optimal_omega(Pd[b:b + 1], Pi[b:b + 1], Py[b:b + 1], np.zeros((1, 2, 2)), H[None])[0]
           for b in range(count)]  # fmt: skip
    near_edge, worst, own = 0, 0.0, []
    for b in range(count):
        if split:
            N = np.linalg.solve(Pi[b], Pd[b])
            e = [max(v, 0.0) for v in kn._char_coefficients(N, np.empty((4, 4)))]
        else:
            e = [0.0] * 4
        c = (0.0 if split else 1.0, 4.0, *e, Pd[b, 0, 0], Pd[b, 1, 1], Pd[b, 0, 1],
             Pi[b, 0, 0], Pi[b, 1, 1], Pi[b, 0, 1], Py[b, 0, 0], Py[b, 1, 1], Py[b, 0, 1])
        w = kn._omega_root(False, 40, c)
        lo, hi = 0.0, 1.0  # the kernel's own derivative, bisected
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if kn._omega_derivative(False, mid, c) > 0 else (mid, hi)
        own.append(abs(w - 0.5 * (lo + hi)))
        worst = max(worst, abs(w - ref[b]))
        near_edge += min(ref[b], 1 - ref[b]) < 1e-3
    assert near_edge > 10
    # Against the same derivative bisected: within 2^-40 but where rounding blurs the
    # derivative's sign near the root (on this set every case is, the largest gap 5.4e-13;
    # with matrices from A A' instead, 7.4e-12 at w = 0.9987 in under 1% of the cases). The
    # numpy path's derivative rounds differently (here 5.5e-13 from the kernel's omega;
    # with condition numbers of 1e4, up to 2.6e-8, a property of the two derivatives, not
    # of the search).
    own = np.array(own)
    assert (own <= 2.0**-40).mean() >= 0.99 and own.max() < 1e-10
    assert worst < 1e-8


def test_the_kernels_omega_where_the_independent_part_is_far_below_the_dependent_one():
    """A ut-sci prior whose independent part lies ~1e-7 below its dependent part in
    position (as after the fusions of an epoch that began with a broadcast made the rest
    dependent, issue #28; captured from a team run): the kernel's coefficients and omega
    are the numpy path's, and omega the root of the exact derivative (0.01220793016 in
    rational arithmetic). The cofactor expansion of det N the kernel had before gave
    e_4 = 8.05e8 against 4.356e8, and omega 0.012365."""
    from coopfg.estimators import kernels as kn
    from coopfg.estimators.fusion import char_coefficients4, optimal_omega

    Pd = np.array([
        [1.2118119780379695e+01, 1.3568247860643812e+00, 3.5865290950289752e-01,
         4.0157150283220533e-02],
        [1.3568247860643812e+00, 8.2952450713512906e+00, 4.0157150283220533e-02,
         2.4550952077570165e-01],
        [3.5865290950289752e-01, 4.0157150283220533e-02, 1.0648794569674491e-02,
         1.1885035645536478e-03],
        [4.0157150283220533e-02, 2.4550952077570165e-01, 1.1885035645536478e-03,
         7.3001674918177217e-03]])
    Pi = np.array([
        [7.4061949025663439e-07, 1.3795973082003478e-07, 6.6981428869653588e-04,
         7.4998469865744270e-05],
        [1.3795973082003478e-07, 3.5191582620716969e-07, 7.4998469865744270e-05,
         4.5850494602358958e-04],
        [6.6981428869653588e-04, 7.4998469865744270e-05, 6.4625491248269584e-01,
         4.4475410981353059e-06],
        [7.4998469865744270e-05, 4.5850494602358958e-04, 4.4475410981353059e-06,
         6.4624238146722790e-01]])
    Py = np.array([[7.4160334820297455, -1.5997349133493795],
                   [-1.5997349133493795, 5.170215058102425]])
    H = np.hstack([np.eye(2), np.zeros((2, 2))])
    ref = optimal_omega(Pd[None], Pi[None], Py[None], np.zeros((1, 2, 2)), H[None])[0]
    assert abs(ref - 0.01220793016) < 1e-9
    N = np.linalg.solve(Pi, Pd)
    e = [max(v, 0.0) for v in kn._char_coefficients(N, np.empty((4, 4)))]
    np.testing.assert_allclose(e, [float(v[0]) for v in char_coefficients4(N[None])], rtol=1e-6)
    c = (0.0, 4.0, *e, Pd[0, 0], Pd[1, 1], Pd[0, 1], Pi[0, 0], Pi[1, 1], Pi[0, 1], Py[0, 0],
         Py[1, 1], Py[0, 1])  # fmt: skip
    assert abs(kn._omega_root(False, 40, c) - ref) < 1e-9


def test_the_kernels_sci_update_keeps_the_numpy_paths_omega_floor():
    """Where the det-minimising omega lies below OMEGA_FLOOR and Pd != 0 (the dependent
    part along the observed position: conftest's case) the kernel's update fuses at the
    floor, as fusion.sci_update does, and the two posteriors agree to the engines' 1e-9
    (at the root Pd's rounding would come back amplified ~1 / omega: test_fusion). CI's
    root never comes near 0 while H leaves part of the state unobserved: det P grows
    without bound there."""
    from conftest import dominant_observed_dependence

    from coopfg.estimators import kernels as kn
    from coopfg.estimators.fusion import OMEGA_FLOOR, optimal_omega, sci_update

    x, y, Pd, Pi, Py, zero = dominant_observed_dependence(Ri=0.0)
    H = np.hstack([np.eye(2), np.zeros((2, 2))])
    assert optimal_omega(Pd, Pi, Py, zero, H)[0] < 1e-6
    ref = sci_update(x, Pd, Pi, y, Py, zero, H)
    xk, P, Pik, Pk = x[0].copy(), (Pd + Pi)[0].copy(), Pi[0].copy(), Pi[0].copy()
    K, _, _, W, _, _, _, Pb, zero2 = kn._scratch(11, 4)
    w = kn._sci_range_update(xk, P, Pik, Pk, True, y[0].copy(), Py[0].copy(), True, 40, W, K,
                             Pb, zero2)  # fmt: skip
    assert w == ref.omega[0] == OMEGA_FLOOR
    # the part kept after the epoch is carried by the same gain (nothing of y* kept: the
    # same update as Pi's)
    for kernel, numpy in ((xk, ref.x[0]), (P, ref.P[0]), (Pik, ref.Pi[0]), (Pk, ref.Pi[0])):
        np.testing.assert_allclose(kernel, numpy, rtol=1e-9, atol=1e-12)


def test_numba_num_threads_sets_the_kernels_threads():
    import os
    import subprocess
    import sys

    code = "from coopfg.estimators import engine; print(engine._threads)"
    for env, expected in (({"NUMBA_NUM_THREADS": "1"}, "1"), ({"NUMBA_NUM_THREADS": "3"}, "3")):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, env={**os.environ, **env})  # fmt: skip
        assert out.stdout.strip() == expected


def test_the_kernels_ici_gain_where_the_pseudo_measurement_is_ill_conditioned(rng):
    """The kernel's ICI update against fusion.ici_update where P* has condition numbers up
    to 1e7 (precise ranging): K = P H' (I + D A)^-1 E agrees, where the difference
    I - M A it once took lost the state to cancellation (4.5 m at 1e7 here; with the inverse
    1.1e-8 m, the numpy path's own error there, as a review's 50-digit check found)."""
    from conftest import random_spd

    from coopfg.estimators import kernels as kn
    from coopfg.estimators.fusion import ici_update
    from coopfg.simulation.motion import position_map

    for cond in (1e3, 1e5, 1e7):  # at 1e9 the numpy path's information form drifts 3e-6
        for _ in range(10):
            P = random_spd(rng, 4, 4.0)
            Q, _ = np.linalg.qr(rng.standard_normal((2, 2)))
            Py = (Q * np.array([1.0, 1.0 / cond])) @ Q.T  # one precise direction
            x, y = rng.normal(size=4), rng.normal(size=2) * 0.5
            want = ici_update(x[None], P[None], y[None], Py[None], position_map(4))
            xk, Pk = x.copy(), P.copy()
            kn._ici_update(xk, Pk, y, Py, np.empty((4, 2)), np.empty((8, 4, 4)))
            np.testing.assert_allclose(Pk, want.P[0], rtol=1e-6, atol=1e-9 * np.abs(P).max())
            np.testing.assert_allclose(xk, want.x[0], rtol=0, atol=1e-6 * (1 + np.abs(x).max()))
