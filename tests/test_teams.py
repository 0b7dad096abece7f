"""Teams (issue #9): the pair as the smallest team, relabelling, an agent without
partners, lost communication, information reuse under mutual ranging, the centralized
optimum against the decentralized filters and the PCRLB, team iSAM2 against batch LM."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest
from coopfg.baselines.isam2 import ISAM2Settings, solve_run
from scipy import stats

from coopfg.config import ConfigError, FilterConfig, ScenarioConfig
from coopfg.estimators.registry import (
    DECENTRALIZED,
    make_estimator,
    make_pair_estimator,
    team_estimators,
)
from coopfg.evaluation.metrics import nees, nees_test
from coopfg.evaluation.pcrlb import team_pcrlb_traces
from coopfg.simulation.pair import generate
from coopfg.simulation.team import (
    AgentSpec,
    LinkSpec,
    TeamSpec,
    generate_team,
    team_from_options,
    topology_pairs,
)

NUMPY = FilterConfig(engine="numpy")
#: decentralized estimators whose agents each hold a joint matrix over the whole team
#: (``gs-ci``'s team estimates): relabelling reorders it, so their arithmetic is the same
#: only up to round-off, and alone an agent's block is its own filter up to round-off
JOINT_STATE = ("gs-ci",)


def _same(a, b, name, err_msg=""):
    """Bit for bit, or to round-off for an estimator of :data:`JOINT_STATE`."""
    if name in JOINT_STATE:
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9, err_msg=err_msg)
    else:
        np.testing.assert_array_equal(a, b, err_msg=err_msg)


@pytest.mark.parametrize("motion", ["cv", "unicycle"])
def test_the_pair_as_a_team_gives_the_pair_estimators_results(motion):
    sc = generate(ScenarioConfig(epochs=60, path="donut"), 3, range(4))
    team = dataclasses.replace(sc, pair=False)  # the same two agents, as any team of two
    # one iSAM2 code: on the pair its update rule is 'fixed' (one update per epoch, the
    # pair's pose threshold; ISAM2Settings.update_rule), on a team it settles each epoch;
    # capped at one update and given the pair's threshold, the team's rule is the pair's
    fc = FilterConfig(engine="numpy", motion=motion, isam2_team_iterations=1,
                      isam2_team_pose_relinearize_threshold=0.01)  # the pair's threshold
    # every estimator runs the pair through the team code itself, checked against files
    # the old pair code wrote (test_pair_unchanged) and the filterpy reference loop
    # (test_reference)
    for name in ["isam2", "isam2-smoother"]:
        pair = make_pair_estimator(name, fc).estimate(sc)
        teamed = make_estimator(name, fc).estimate(team)
        exact = not name.startswith("isam2") or motion == "unicycle"
        tol = dict(rtol=0, atol=0) if exact else dict(rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(teamed.x[:, 1], pair.x, **tol, err_msg=name)
        np.testing.assert_allclose(teamed.P[:, 1], pair.P, **tol, err_msg=name)
    # and without the caps the team's rule is not the pair's: the test can tell them apart
    settled = make_estimator("isam2", FilterConfig(engine="numpy", motion=motion)).estimate(team)
    assert not np.allclose(settled.x[:, 1], make_pair_estimator("isam2", fc).estimate(sc).x,
                           rtol=0, atol=1e-10)


def _team(n=4, anchors=1, topology="all", mutual=True, epochs=50, runs=3, **kw):
    cfg = ScenarioConfig(epochs=epochs, truth_motion="cv", range_std=2.0)
    spec = team_from_options(cfg, n, anchors, topology, mutual, **kw)
    return generate_team(spec, cfg, 11, range(runs))


def test_a_run_never_depends_on_its_batch():
    cfg = ScenarioConfig(epochs=30)
    spec = team_from_options(cfg, 5, 2, "ring", True, comm_drop=0.2)
    whole = generate_team(spec, cfg, 4, range(6))
    one = generate_team(spec, cfg, 4, [3])
    for f in ("truth", "fix", "ranges", "delivered", "x0"):
        np.testing.assert_array_equal(getattr(one, f)[0], getattr(whole, f)[3], err_msg=f)


def test_topologies_are_the_documented_links():
    every_pair = [(j, i) for i in range(4) for j in range(i + 1, 4)]
    assert sorted(topology_pairs(4, "all")) == sorted(every_pair)
    assert topology_pairs(4, "ring") == [(1, 0), (2, 1), (3, 2), (3, 0)]
    assert topology_pairs(4, "star") == [(1, 0), (2, 0), (3, 0)]
    assert topology_pairs(4, "chain") == [(1, 0), (2, 1), (3, 2)]


@pytest.mark.parametrize("name", team_estimators())
def test_relabelling_the_agents_permutes_every_result(name):
    team = _team(n=4, anchors=1, topology="ring", epochs=30, runs=2, comm_drop=0.3)
    order = [2, 0, 3, 1]
    a = make_estimator(name, NUMPY).estimate(team)
    b = make_estimator(name, NUMPY).estimate(team.relabelled(order))
    # the filters do the very same arithmetic; the centralized ones reorder a joint matrix
    # (round-off), and iSAM2's elimination order follows the keys
    exact = name in DECENTRALIZED and name not in JOINT_STATE
    tol = dict(rtol=0, atol=0) if exact else dict(rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(b.x, a.x[:, order], **tol)
    np.testing.assert_allclose(b.P, a.P[:, order], **tol)


def test_an_agent_without_partners_and_a_team_without_communication_are_alone():
    team = _team(n=4, anchors=1, topology="chain", epochs=40, runs=3)
    solo = make_estimator("solo", NUMPY).estimate(team)
    # agent 0 keeps its link in the chain; drop every range of agent 3 (the chain's end)
    cut = dataclasses.replace(team, range_mask=team.range_mask.copy())
    last = [e for e, (s, t) in enumerate(team.links) if 3 in (s, t)]
    cut.range_mask[:, last] = False
    silent = dataclasses.replace(team, delivered=np.zeros_like(team.delivered))
    for name in DECENTRALIZED:
        est = make_estimator(name, NUMPY).estimate(cut)
        if name not in JOINT_STATE:  # gs-ci's agent 3 still hears its partner's team estimate
            np.testing.assert_array_equal(est.x[:, 3], solo.x[:, 3], err_msg=name)
        est = make_estimator(name, NUMPY).estimate(silent)
        _same(est.x, solo.x, name, err_msg=name)
        _same(est.P, solo.P, name, err_msg=name)
    # and some cooperation does change something (the tests above can fail)
    coop = make_estimator("ut-sci", NUMPY).estimate(team)
    assert np.abs(coop.x[:, 1:] - solo.x[:, 1:]).max() > 1e-3


@pytest.fixture(scope="module")
def mutual_team():
    """4 agents, one anchored every epoch, the others fixed with probability 0.1; mutual
    all-to-all ranges with 2 m noise; CV truth; 40 runs x 150 epochs."""
    team = _team(n=4, anchors=1, topology="all", epochs=150, runs=40)
    est = {name: make_estimator(name).estimate(team) for name in team_estimators()}
    return team, est


def _others(team, e):
    """Non-anchors' verdict, per-run MSE (R,) and pooled RMSE."""
    err = e.x[:, 1:, :, :2] - team.truth[:, 1:, :, :2]
    per_run = nees(err, e.P[:, 1:, :, :2, :2])[..., 1:].mean(axis=(1, 2))
    mse = (err[:, :, 1:] ** 2).sum(-1).mean(axis=(1, 2))
    return nees_test(per_run, 2), mse, float(np.sqrt(mse.mean()))


def test_mutual_ranging_makes_the_naive_ekf_optimistic_and_isam2_stays_consistent(mutual_team):
    team, est = mutual_team
    assert _others(team, est["naive-ekf"])[0].verdict == "optimistic"
    assert _others(team, est["isam2"])[0].verdict == "consistent"
    assert _others(team, est["solo"])[0].verdict == "consistent"


def test_no_estimator_is_significantly_below_the_team_pcrlb(mutual_team):
    # the bound is on the expected MSE: per run, d_r = MSE_r - bound_r; a one-sided paired
    # t-test at 1% (measured: central-ekf's pooled RMSE 3.54 against the bound's 1.83 on
    # these 40 runs; each run's information at its own truth, inverted and averaged, gives
    # 3.59, no floor, which the EKF's 3.54 is inside the noise of)
    team, est = mutual_team
    filtering, smoothing = team_pcrlb_traces(team)
    for name, e in est.items():
        bound = (smoothing if name == "isam2-smoother" else filtering)[:, 1:, 1:].mean(axis=(1, 2))
        d = _others(team, e)[1] - bound
        upper = d.mean() + stats.t.ppf(0.99, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size)
        assert upper >= 0, (name, d.mean())


def test_isam2_is_at_or_below_every_decentralized_estimator(mutual_team):
    # with one Gauss-Newton step per epoch the causal iSAM2 of run 19 diverged to 1 km (its
    # pooled RMSE 48.9 m); settling each epoch (ISAM2Settings.team_iterations) fixed it
    team, est = mutual_team
    rmse = {name: _others(team, e)[2] for name, e in est.items()}
    for name in DECENTRALIZED:
        assert rmse["isam2"] <= rmse[name], (name, rmse)


def test_isam2_is_at_or_below_every_decentralized_estimator_on_the_median_run(mutual_team):
    team, est = mutual_team
    median = {name: np.median(np.sqrt(_others(team, e)[1])) for name, e in est.items()}
    for name in DECENTRALIZED:
        assert median["isam2"] <= median[name], (name, median)


def test_team_isam2_equals_batch_levenberg_marquardt(converged_lm):
    team = _team(n=3, anchors=1, topology="all", epochs=40, runs=1)
    (_, _, sx, sP, *_), graph, _ = solve_run(team, 0, ISAM2Settings(), keep_history=True)
    lm = converged_lm(graph.full_graph, graph.initial)
    marginals = gtsam.Marginals(graph.full_graph, lm)
    m = graph.model
    # LM stops ~1e-6 short of the optimum on this 3-agent graph (conftest); the smoother,
    # polished by Gauss-Newton to a 1e-10 step, is at least as good a minimum
    ours = gtsam.Values()
    for a in range(team.agents):
        for k in range(team.epochs + 1):
            m.insert(ours, a, k, sx[a, k])
    assert graph.full_graph.error(ours) <= graph.full_graph.error(lm) + 1e-9
    for a in range(team.agents):
        for k in range(team.epochs + 1):
            np.testing.assert_allclose(sx[a, k], m.state(lm, a, k), rtol=0, atol=1e-5)
            np.testing.assert_allclose(sP[a, k], m.covariance(marginals, a, k, sx[a, k]),
                                       rtol=1e-5, atol=1e-8)  # fmt: skip


def test_every_range_enters_the_team_graph_once():
    team = _team(n=3, anchors=1, topology="all", epochs=20, runs=1)
    _, graph, _ = solve_run(team, 0, ISAM2Settings(), keep_history=True)
    ranges = [label for label in graph.seen if label[0] == "range"]
    assert len(ranges) == int(team.usable_ranges()[0].sum())


def test_bad_teams_name_the_field():
    a = AgentSpec("a")
    with pytest.raises(ConfigError, match="agents"):
        TeamSpec((a,), ())
    with pytest.raises(ConfigError, match="own name"):
        TeamSpec((a, a), ())
    with pytest.raises(ConfigError, match="links"):
        TeamSpec((a, AgentSpec("b")), (LinkSpec(0, 0),))
    with pytest.raises(ConfigError, match="anchors"):
        team_from_options(ScenarioConfig(), 3, anchors=4)


def test_a_unicycle_team_runs_every_estimator_and_stays_finite():
    # odometry-driven: every agent's simulated odometry, the Pose2 team graph; with no
    # communication every decentralized filter is the agent alone
    team = _team(n=4, anchors=1, topology="ring", epochs=30, runs=2)
    fc = FilterConfig(engine="numpy", motion="unicycle")
    solo = make_estimator("solo", fc).estimate(team)
    silent = dataclasses.replace(team, delivered=np.zeros_like(team.delivered))
    for name in team_estimators():
        est = make_estimator(name, fc).estimate(team)
        assert est.x.shape == (2, 4, 31, 3)
        assert np.isfinite(est.x).all() and np.isfinite(est.P).all(), name
        if name in DECENTRALIZED:
            alone = make_estimator(name, fc).estimate(silent)
            _same(alone.x, solo.x, name, err_msg=name)
    f, s = team_pcrlb_traces(team, motion="unicycle")
    assert f.shape == (2, 4, 31) and np.all(s <= f + 1e-9)


@pytest.mark.parametrize("make, field", [
    (lambda: AgentSpec("a", fix_std=-1.0), "fix_std"),
    (lambda: AgentSpec("a", path="spiral"), "path"),
    (lambda: AgentSpec("a", fix="sometimes"), "fix"),
    (lambda: AgentSpec("a", fix_period=0), "fix_period"),
    (lambda: AgentSpec("a", fix_probability=0.0), "fix_probability"),
    (lambda: AgentSpec("a", speed=float("nan")), "speed"),
    (lambda: LinkSpec(1, 0, every=2.5), "every"),
    (lambda: LinkSpec(1, 0, drop=1.0), "drop"),
    (lambda: LinkSpec(1, 0, max_range=0.0), "max_range"),
    (lambda: TeamSpec((AgentSpec("a"), AgentSpec("b")), (LinkSpec(1, 0),), comm_drop=2.0),
     "comm_drop"),
])  # fmt: skip
def test_specs_built_in_python_are_checked_as_the_team_file_is(make, field):
    with pytest.raises(ConfigError) as err:
        make()
    assert err.value.name == field


@pytest.mark.parametrize("mutual, topology, comm_drop", [
    (True, "all", 0.0), (True, "ring", 0.5), (False, "chain", 0.5), (False, "star", 0.0)])
def test_the_decentralized_measurement_set_is_what_the_filters_fuse(mutual, topology, comm_drop):
    """``decentralized_measurements`` leaves out only ranges no decentralized filter fuses:
    on it every decentralized estimator fuses the same ranges at every agent and epoch as on
    all the data, the naive EKF (no split bookkeeping) with bit for bit the same estimates,
    and leaving out one range more than it does changes them (the set is the filters', not
    a subset). (A split filter's bookkeeping can differ where a broadcast was lost: its
    sender assumes that a range that exists may have been fused.) ``isam2-matched`` and
    ``central-ekf-matched`` run on it."""
    cfg = ScenarioConfig(epochs=40, truth_motion="cv", range_std=2.0, a2_fix_interval=4)
    spec = team_from_options(cfg, 4, 1, topology, mutual, comm_drop=comm_drop)
    team = generate_team(spec, cfg, 3, range(3))
    matched = team.decentralized_measurements()
    kept, usable = matched.usable_ranges(), team.usable_ranges()
    assert kept.sum() < usable.sum() and not (kept & ~usable).any()
    for name in DECENTRALIZED:
        full = make_estimator(name, NUMPY).estimate(team)
        same = make_estimator(name, NUMPY).estimate(matched)
        if full.nis_count is not None:
            np.testing.assert_array_equal(same.nis_count, full.nis_count, err_msg=name)
        if name in ("naive-ekf", "solo") or comm_drop == 0:
            np.testing.assert_array_equal(same.x, full.x, err_msg=name)
            np.testing.assert_array_equal(same.P, full.P, err_msg=name)
    # each range kept is fused at least once (by one end of a one-way link, by one or both
    # of a mutual one): per run and epoch, the ranges kept against the fusions counted
    fusions = make_estimator("naive-ekf", NUMPY).estimate(team).nis_count.sum(axis=1)
    per_epoch = kept.sum(axis=1)
    assert (per_epoch <= fusions).all() and (fusions <= (2 if mutual else 1) * per_epoch).all()
    r, e, k = (int(i[0]) for i in np.nonzero(kept))
    fewer = dataclasses.replace(matched, range_mask=matched.range_mask.copy())
    fewer.range_mask[r, e, k] = False
    ekf = [make_estimator("naive-ekf", NUMPY).estimate(s) for s in (matched, fewer)]
    assert not np.array_equal(ekf[0].x, ekf[1].x)
    for name in ("isam2-matched", "central-ekf-matched"):
        est = make_estimator(name, NUMPY).estimate(team)
        whole = make_estimator(name.removesuffix("-matched"), NUMPY).estimate(matched)
        np.testing.assert_allclose(est.x, whole.x, rtol=0, atol=1e-9, err_msg=name)
        assert np.isfinite(est.x).all()


def test_where_the_filters_fuse_every_range_the_matched_graph_is_the_graphs_own_pass(
    monkeypatch,
):
    """A team whose every range some end fuses (mutual, no fixes to skip ranges for):
    ``decentralized_measurements`` is the same runs, so ``isam2-matched`` reuses
    ``isam2``'s pass (one solve, not two) and equals it. (Where the set differs, the test
    above checks the matched estimators against the full ones on it.)"""
    import coopfg.baselines.isam2 as isam2

    cfg = ScenarioConfig(epochs=30, truth_motion="cv", range_std=2.0, a2_fix_interval=1000)
    team = generate_team(team_from_options(cfg, 3, 1, "all", True), cfg, 3, range(2))
    assert team.decentralized_measurements() is team
    calls = []
    real = isam2.solve
    monkeypatch.setattr(isam2, "solve", lambda *a, **k: calls.append(1) or real(*a, **k))
    full = make_estimator("isam2", NUMPY).estimate(team)
    matched = make_estimator("isam2-matched", NUMPY).estimate(team)
    assert len(calls) == 1
    np.testing.assert_array_equal(matched.x, full.x)


def test_the_pairs_decentralized_measurement_set_is_the_papers_rule():
    """On the pair the team's rule (the ranges some end fuses) is the paper's: no range in
    an epoch where A2 has a usable fix, unless ``fuse_range_with_fix``."""
    sc = generate(ScenarioConfig(epochs=60), 2, range(3))
    paper = sc.usable_ranges()[:, 0] & ~sc.usable_fix()[:, 1]
    assert (sc.usable_ranges()[:, 0] & sc.usable_fix()[:, 1]).any()  # some ranges to drop
    np.testing.assert_array_equal(sc.decentralized_measurements().usable_ranges()[:, 0], paper)
    np.testing.assert_array_equal(
        sc.decentralized_measurements(fuse_range_with_fix=True).usable_ranges(),
        sc.usable_ranges())


def test_the_pool_on_a_team_scales_each_agents_fixes_and_every_range_by_its_factor():
    """``noise_levels="pool"`` on a team (the paper's pool, as for the pair's A2): the same
    draws as without it (common random numbers), every non-anchor's fix errors times its
    |z_p|, every range error times the run's |z_r|, the anchors' as they were; the offsets
    and paths recorded are the ones the initial estimates and the truth have."""
    from coopfg.config import PATHS

    fixed = ScenarioConfig(epochs=40, path="random")
    pool = dataclasses.replace(fixed, noise_levels="pool")
    a = generate_team(team_from_options(fixed, 4, 1, "ring", True), fixed, 5, range(30))
    b = generate_team(team_from_options(pool, 4, 1, "ring", True), pool, 5, range(30))
    np.testing.assert_array_equal(a.truth, b.truth)
    np.testing.assert_array_equal(a.fix_mask, b.fix_mask)
    scale = np.where(b.anchors[None], 1.0, np.abs(b.z_pos))
    np.testing.assert_allclose(b.fix - b.truth[..., :2],
                               scale[:, :, None, None] * (a.fix - a.truth[..., :2]),
                               rtol=1e-12, atol=1e-12)  # fmt: skip
    d = np.linalg.norm(b.truth[:, b.links[:, 0], :, :2] - b.truth[:, b.links[:, 1], :, :2], axis=-1)
    np.testing.assert_allclose(b.ranges - d, np.abs(b.z_range)[:, None, None] * (a.ranges - d),
                               rtol=1e-10, atol=1e-10)  # fmt: skip
    others = ~b.anchors
    offset = np.linalg.norm(b.x0[:, :, :2] - b.truth[:, :, 0, :2], axis=-1)
    np.testing.assert_allclose(offset[:, others], b.pos_offset[:, others], atol=1e-9)
    speed = np.linalg.norm(b.x0[:, :, 2:] - b.truth[:, :, 0, 2:], axis=-1)
    np.testing.assert_allclose(speed[:, others], pool.vel_offset_std * np.abs(b.z_vel[:, others]),
                               atol=1e-9)  # fmt: skip
    assert set(np.unique(b.path[:, others])) <= set(range(len(PATHS)))
    assert len(np.unique(b.path[:, others])) == len(PATHS) and (b.path[:, ~others] == -1).all()
    assert a.z_pos is None and stats.kstest(b.z_pos[:, others].ravel(), "norm").pvalue > 1e-3
    sub = b.subset([3, 7])
    np.testing.assert_array_equal(sub.z_range, b.z_range[[3, 7]])
    np.testing.assert_array_equal(b.relabelled([2, 0, 1, 3]).z_pos[:, 0], b.z_pos[:, 2])


def test_every_estimator_runs_on_teams_and_on_the_pair_as_its_team_of_two():
    """One interface: every built-in estimator runs on a team, and on the pair its A2 is
    agent 1 of the pair's team of two. Where the pair has no rule of its own (all but the
    iSAM2 family, whose pair rule tests/test_pair_unchanged.py pins), the pair's shortcut
    (``estimate_pair``: A2 alone where no range is fused) equals agent 1 of the whole
    team's estimate, and the pair view reports it."""
    from coopfg.estimators.registry import REGISTRY

    team = _team(n=3, epochs=12, runs=2)
    sc = generate(ScenarioConfig(epochs=12, a2_fix_interval=3), 1, range(2))
    for name in REGISTRY:
        est = make_estimator(name, NUMPY)
        assert est.name == name
        assert np.isfinite(est.estimate(team).x).all(), name
        pair = make_pair_estimator(name, NUMPY).estimate(sc)
        assert pair.x.shape == (2, 13, 4), name
        if name.startswith("isam2"):
            continue
        whole = est.estimate(sc)
        np.testing.assert_allclose(pair.x, whole.x[:, 1], rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(pair.P, whole.P[:, 1], rtol=0, atol=1e-12, err_msg=name)
        assert not np.allclose(pair.x, whole.x[:, 0]), name  # A2's row, not A1's
    assert make_pair_estimator("solo").name == "a2-only" == make_pair_estimator("a2-only").name
    assert make_estimator("a2-only").name == "solo"


def test_a_pair_changed_in_place_is_estimated_anew():
    """A filter reads the pair as it is at every estimate: it sees a fix moved in place."""
    sc = generate(ScenarioConfig(epochs=40), 2, range(3))
    est = make_pair_estimator("ut-sci", NUMPY)
    before = est.estimate(sc).x.copy()
    sc.fix[:, 1, 10:20] += 30.0
    after = est.estimate(sc).x
    fresh = make_pair_estimator("ut-sci", NUMPY).estimate(dataclasses.replace(sc)).x
    assert not np.allclose(before, after)
    np.testing.assert_array_equal(after, fresh)


def test_the_pair_view_reads_the_pair_only():
    """A2's view of an estimator and A2's metrics are the paper's pair's: a team (even of
    two) is refused in one line instead of being read as if agent 1 were A2."""
    from coopfg.evaluation.metrics import evaluate
    from coopfg.testing import team_case

    sc = generate(ScenarioConfig(epochs=20), 0, range(2))
    est = make_pair_estimator("ut-sci", NUMPY).estimate(sc)
    for other in (team_case(runs=2, epochs=20), dataclasses.replace(sc, pair=False)):
        with pytest.raises(ValueError, match="pair"):
            make_pair_estimator("ut-sci", NUMPY).estimate(other)
        with pytest.raises(ValueError, match="pair"):
            evaluate(est, other)


def test_the_pair_mark_stays_only_where_the_runs_are_the_pairs():
    """``pair`` survives what keeps the pair's agents and link (a subset of runs, fewer
    epochs, a join) and goes where the agents are reordered; a pair whose link is changed
    is refused."""
    sc = generate(ScenarioConfig(epochs=20), 0, range(3))
    assert sc.pair and sc.subset([0, 2]).pair and sc.at_epochs([0, 3, 7]).pair
    assert sc.relabelled([0, 1]).pair and not sc.relabelled([1, 0]).pair
    with pytest.raises(ValueError, match="pair=True"):
        dataclasses.replace(sc, mutual=np.array([True]))
    with pytest.raises(ValueError, match="pair=True"):
        dataclasses.replace(sc, anchors=np.array([True, True]))


def test_every_row_of_a_pool_team_carries_its_groups_pool_factors():
    """The PCRLB rows of a team on the paper's pool carry the factors the estimators' rows
    carry: the run's range-noise factor in every group, an agent's own factors in its
    one-agent group (what the paper's tables bin by)."""
    from coopfg.runners.montecarlo import evaluate_estimators

    cfg = ScenarioConfig(epochs=20, noise_levels="pool", path="random")
    team = generate_team(team_from_options(cfg, 3, 1, "all", True), cfg, 4, range(5))
    runs = evaluate_estimators(team, ["naive-ekf"], NUMPY, pcrlb=True).runs
    bound = runs[runs["estimator"] == "pcrlb"]
    assert set(bound["agent"]) == {"anchors", "others", "team", "A1", "A2", "A3"}
    for g, rows in bound.groupby("agent"):
        np.testing.assert_array_equal(rows["z_range"], team.z_range, err_msg=g)
    for a, name in enumerate(team.names):
        rows = bound[bound["agent"] == name]
        np.testing.assert_array_equal(rows["z_pos"], team.z_pos[:, a])
        np.testing.assert_array_equal(rows["pos_offset"], team.pos_offset[:, a])
    assert bound[bound["agent"] == "team"]["z_pos"].isna().all()
