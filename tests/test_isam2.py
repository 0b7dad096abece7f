"""iSAM2 on the pair (its team of two: A1 agent 0, A2 agent 1) against batch
Levenberg-Marquardt, gtsam.Marginals and the centralized EKF; the duplicate-factor guard;
bad measurements."""

import dataclasses

import gtsam
import numpy as np
import pytest
from coopfg.baselines.isam2 import ISAM2Settings, solve_pair_run
from coopfg.baselines.isam2_graph import (
    CVBlocks,
    CVGraph,
    DuplicateFactorError,
    RunGraph,
    cv_factor,
    cv_information,
)

from coopfg.config import ScenarioConfig
from coopfg.estimators.registry import make_pair_estimator
from coopfg.simulation.models import ConstantVelocity
from coopfg.simulation.pair import generate

SETTINGS = ISAM2Settings()


@pytest.fixture(scope="module")
def short_runs():
    return generate(ScenarioConfig(epochs=120), 4, range(3))


@pytest.mark.parametrize("run", [0, 1, 2])
def test_smoother_equals_batch_lm_and_marginals(short_runs, run, converged_lm):
    sc = short_runs
    (_, _, sx, sP, *_), graph, _ = solve_pair_run(sc, run, SETTINGS)
    lm = converged_lm(graph.full_graph, graph.initial)
    marginals = gtsam.Marginals(graph.full_graph, lm)
    m = graph.model
    for k in range(sc.epochs + 1):
        ref_x = np.concatenate([lm.atPoint2(m.pos(1, k)), lm.atPoint2(m.vel(1, k))])
        ref_P = marginals.jointMarginalCovariance([m.pos(1, k), m.vel(1, k)]).fullMatrix()
        np.testing.assert_allclose(sx[k], ref_x, rtol=0, atol=1e-6)
        np.testing.assert_allclose(sP[k], ref_P, rtol=1e-6, atol=1e-8)


def test_cv_factor_error_is_the_cv_quadratic_form(rng):
    m = ConstantVelocity(0.7, 0.3)
    f = cv_factor([(1, 2, 3, 4)], cv_information(0.7, m.Q))
    v = gtsam.Values()
    xs = rng.normal(0, 5, 8)
    for i in range(4):
        v.insert(i + 1, xs[2 * i : 2 * i + 2])
    r = np.concatenate([xs[4:6] - xs[0:2] - 0.7 * xs[2:4], xs[6:8] - xs[2:4]])
    assert np.isclose(f.error(v), 0.5 * r @ np.linalg.solve(m.Q, r))


@pytest.mark.parametrize("agents", [1, 2, 3])
def test_cv_factor_copies_stay_the_built_factor_on_their_own_keys(rng, agents):
    """Each epoch's CV factor is a copy of one template with its keys replaced: every copy,
    also after later copies were made, holds its own keys and exactly the information
    the blocks assemble on them, and its error is the CV quadratic form of its agents."""
    m = ConstantVelocity(0.7, 0.3)
    blocks = CVBlocks(cv_information(0.7, m.Q))
    chars = "abcdefgh"[: 2 * agents]
    key = gtsam.symbol

    def quads(k):
        return [(key(chars[2 * a], k - 1), key(chars[2 * a + 1], k - 1), key(chars[2 * a], k),
                 key(chars[2 * a + 1], k)) for a in range(agents)]  # fmt: skip

    copies = {k: cv_factor(quads(k), blocks) for k in (1, 2, 7, 400)}
    for k, f in copies.items():
        built = blocks.build(quads(k))
        assert list(f.keys()) == list(built.keys()) == list(f.factor().keys())
        assert np.array_equal(f.factor().augmentedInformation(),
                              built.factor().augmentedInformation())  # fmt: skip
        v, form = gtsam.Values(), 0.0
        for p0, v0, p1, v1 in quads(k):
            x = {q: rng.normal(0, 5, 2) for q in (p0, v0, p1, v1)}
            for q, value in x.items():
                v.insert(q, value)
            r = np.concatenate([x[p1] - x[p0] - 0.7 * x[v0], x[v1] - x[v0]])
            form += 0.5 * r @ np.linalg.solve(m.Q, r)
        assert np.isclose(f.error(v), form, rtol=1e-12)


def test_without_ranges_isam2_is_the_kalman_filter(short_runs):
    sc = dataclasses.replace(short_runs)
    sc.range_mask = np.zeros_like(short_runs.range_mask)
    iso = make_pair_estimator("isam2").estimate(sc)
    ekf = make_pair_estimator("central-ekf").estimate(sc)
    np.testing.assert_allclose(iso.x, ekf.x, rtol=0, atol=1e-6)
    np.testing.assert_allclose(iso.P, ekf.P, rtol=1e-6, atol=1e-6)


def test_no_factor_enters_twice(short_runs):
    sc = short_runs
    (*_,), graph, isam = solve_pair_run(sc, 0, SETTINGS)
    # iSAM2 holds exactly the distinct factors handed out, once each
    assert isam.getFactorsUnsafe().nrFactors() == len(graph.seen) == graph.full_graph.size()
    # two priors, one CV factor per epoch (both agents), every fix and range
    expected = 2 + sc.epochs + sc.usable_fix()[0, 0].sum() + sc.usable_fix()[0, 1].sum()
    expected += sc.usable_ranges()[0].sum()
    assert len(graph.seen) == expected
    fresh = RunGraph(sc, 0, SETTINGS)
    guess = [sc.x0[0, 0], sc.x0[0, 1]]
    fresh.epoch(0, guess)
    with pytest.raises(DuplicateFactorError):
        fresh.epoch(0, guess)


def test_bad_ranges_are_skipped_and_counted(short_runs):
    sc = short_runs.subset([0])
    sc.ranges = sc.ranges.copy()
    sc.ranges[0, 0, [3, 4, 5]] = [np.nan, np.inf, -2.0]
    g = RunGraph(sc, 0, SETTINGS)
    for k in range(sc.epochs + 1):
        g.epoch(k, [sc.truth[0, 0, k], sc.truth[0, 1, k]])
    assert not {("range", 0, 3), ("range", 0, 4), ("range", 0, 5)} & g.seen
    assert ("range", 0, 6) in g.seen
    for name in ("isam2", "central-ekf", "naive-ekf"):
        est = make_pair_estimator(name).estimate(sc)
        assert est.skipped["ranges"] == 3 + short_runs.subset([0]).skipped_counts()["ranges"]
        assert np.all(np.isfinite(est.x)), name


def test_indeterminate_start_is_refused_with_a_clear_message(short_runs):
    sc = short_runs.subset([0])
    sc.P0[:, 1] = np.zeros_like(sc.P0[:, 1])
    with pytest.raises(ValueError, match="positive-definite initial covariance for A2"):
        make_pair_estimator("isam2").estimate(sc)


def _range_noise_models(graph):
    return [
        graph.at(i).noiseModel()
        for i in range(graph.size())
        if isinstance(graph.at(i), gtsam.RangeFactor2)
    ]


def test_huber_kernel_is_an_option(short_runs):
    sc = short_runs.subset([0])
    (cx, *_), g, _ = solve_pair_run(sc, 0, ISAM2Settings(huber_k=1.345))
    assert np.all(np.isfinite(cx))
    models = _range_noise_models(g.full_graph)
    assert models and all(isinstance(m, gtsam.noiseModel.Robust) for m in models)
    huber = models[0].robust()
    assert isinstance(huber, gtsam.noiseModel.mEstimator.Huber)
    # the threshold is k standard deviations of the whitened residual: weight k / |e| beyond
    assert huber.weight(1.0) == 1.0 and np.isclose(huber.weight(3 * 1.345), 1 / 3)
    np.testing.assert_allclose(models[0].noise().sigmas(), sc.model_range_std[0])
    # and without the option the ranges are plain Gaussian
    (_, *_), g, _ = solve_pair_run(sc, 0, ISAM2Settings())
    plain = _range_noise_models(g.full_graph)
    assert plain and not any(isinstance(m, gtsam.noiseModel.Robust) for m in plain)


def test_isam2_settings_come_from_the_filter_config(short_runs):
    from coopfg.baselines.isam2 import settings_from

    from coopfg.config import FilterConfig

    fc = FilterConfig(
        isam2_relinearize_threshold=0.05, isam2_relinearize_skip=3, isam2_huber_k=1.345
    )
    s = settings_from(fc)
    assert (s.relinearize_threshold, s.relinearize_skip, s.huber_k) == (0.05, 3, 1.345)
    assert settings_from(FilterConfig()).huber_k is None
    est = make_pair_estimator("isam2", fc).estimate(short_runs.subset([0]))
    assert np.all(np.isfinite(est.x))


def test_isam2_alone_never_smooths_and_the_smoother_finishes_its_pass(short_runs, monkeypatch):
    """``isam2`` leaves the smoothing pending; ``isam2-smoother`` on the same runs finishes
    that one causal pass (no second solve) and gets what a solve that smooths at once gets,
    whichever of the two comes first."""
    import coopfg.baselines.isam2 as isam2_module

    solves = []
    real_solve = isam2_module.solve
    monkeypatch.setattr(isam2_module, "solve", lambda *a: solves.append(1) or real_solve(*a))
    sc = short_runs
    causal = make_pair_estimator("isam2").estimate(sc)
    sol = isam2_module._cache["solution"]
    assert sol.smoothed_x is None and len(sol.pending) == sc.runs and sol.smoothed_seconds == 0
    smooth = make_pair_estimator("isam2-smoother").estimate(sc)
    assert len(solves) == 1 and sol.pending is None and sol.smoothed_seconds > 0
    assert smooth.seconds > causal.seconds
    for r in range(sc.runs):
        (cx, cP, sx, sP, *_), _, _ = solve_pair_run(sc, r, SETTINGS, keep_history=False)
        np.testing.assert_array_equal(causal.x[r], cx)
        np.testing.assert_array_equal(causal.P[r], cP)
        np.testing.assert_array_equal(smooth.x[r], sx)
        np.testing.assert_array_equal(smooth.P[r], sP)
    isam2_module._cache.clear()
    first = make_pair_estimator("isam2-smoother").estimate(sc)
    np.testing.assert_array_equal(first.x, smooth.x)
    assert len(solves) == 2


def test_the_smoothers_bayes_tree_is_linearized_where_it_stops(short_runs):
    """Stopped short (one Gauss-Newton step, or converged), the smoother's Bayes tree gives
    gtsam.Marginals' covariances at the estimate it returns."""
    from coopfg.baselines.isam2_smoother import newton_steps

    _, graph, isam = solve_pair_run(short_runs, 1, SETTINGS, want_smoothed=False)
    factors, m = isam.getFactorsUnsafe(), graph.model
    for steps, tolerance in ((1, 1e-10), (60, 1e-10)):
        est, tree, converged = newton_steps(factors, isam.calculateEstimate(), tolerance,
                                            steps, False)  # fmt: skip
        assert converged == (steps == 60)
        reference = gtsam.Marginals(factors, est)
        for k in (0, 60, short_runs.epochs):
            keys = [m.pos(1, k), m.vel(1, k)]
            np.testing.assert_allclose(tree.jointMarginalCovariance(keys).fullMatrix(),
                                       reference.jointMarginalCovariance(keys).fullMatrix(),
                                       rtol=1e-7, atol=1e-10)  # fmt: skip


def test_a_linearizations_zero_update_error_is_the_graph_error_without_robust_noise(short_runs):
    """The smoother reads each trial's error from the trial's linearization (the error of
    the zero update): on a Gaussian graph that is ``graph.error`` wherever it is linearized;
    with a Huber kernel and a range beyond its threshold it is not (the reweighted square),
    which is why a robust graph keeps ``graph.error``."""
    rng = np.random.default_rng(3)
    _, g, isam = solve_pair_run(short_runs, 0, SETTINGS, want_smoothed=False)
    factors, est, m = isam.getFactorsUnsafe(), isam.calculateEstimate(), g.model
    zero = est.zeroVectors()
    for scale in (0.0, 0.1, 3.0):
        moved = gtsam.VectorValues()
        for k in (m.pos(0, 5), m.pos(1, 50), m.vel(1, 100)):
            moved.insert(k, rng.normal(0, scale, 2))
        at = est.retract(est.zeroVectors().update(moved))
        assert np.isclose(factors.linearize(at).error(zero), factors.error(at), rtol=1e-12)
    sc = dataclasses.replace(short_runs, ranges=short_runs.ranges.copy())
    sc.ranges[0, 0, 40] += 30.0  # an outlier far beyond 0.5 standard deviations
    _, _, robust = solve_pair_run(sc, 0, ISAM2Settings(huber_k=0.5), want_smoothed=False)
    factors, est = robust.getFactorsUnsafe(), robust.calculateEstimate()
    assert not np.isclose(factors.linearize(est).error(zero), factors.error(est), rtol=1e-6)


def test_with_a_huber_kernel_the_smoother_is_batch_lm(short_runs, converged_lm):
    """With robust range factors (each trial's error evaluated on the graph) the smoother
    still reaches GTSAM's batch Levenberg-Marquardt optimum."""
    sc = dataclasses.replace(short_runs, ranges=short_runs.ranges.copy())
    sc.ranges[1, 0, 30:100:7] += 8.0
    settings = ISAM2Settings(huber_k=1.345)
    (_, _, sx, _, *_), graph, _ = solve_pair_run(sc, 1, settings)
    lm = converged_lm(graph.full_graph, graph.initial)
    ref = np.stack([lm.atPoint2(graph.model.pos(1, k)) for k in range(sc.epochs + 1)])
    np.testing.assert_allclose(sx[:, :2], ref, rtol=0, atol=1e-6)


def test_the_cv_graphs_keys_are_gtsams_symbols_one_per_agent_and_epoch(short_runs):
    """The computed keys (index-0 key plus the index a (K+1) + k) are the keys gtsam.symbol
    makes, and no two agents' or epochs' coincide."""
    m = CVGraph(short_runs, 0)
    K1 = short_runs.epochs + 1
    for a in (0, 1):
        for k in (0, 1, 57, short_runs.epochs):
            assert m.pos(a, k) == gtsam.symbol("x", a * K1 + k)
            assert m.vel(a, k) == gtsam.symbol("v", a * K1 + k)
    keys = {f(a, k) for f in (m.pos, m.vel) for a in (0, 1) for k in range(K1)}
    assert len(keys) == 4 * K1


def test_velocities_are_never_relinearized_and_that_changes_no_estimate(short_runs):
    """With the CV graph's per-character thresholds (``ISAM2Settings.params``) no velocity
    ever leaves the linearization point it was added at, while positions do (the ranges
    move them), and every causal estimate and marginal equals that of the one threshold
    for all variables, which relinearizes velocities too: they are in linear factors only."""
    from coopfg.runners.bench import isam2_epoch_graphs

    m = CVGraph(short_runs, 1)
    out = {}
    for per_character in (False, True):
        graphs = isam2_epoch_graphs(short_runs, 1, SETTINGS)
        params = SETTINGS.params(variables=CVGraph.variables if per_character else None)
        isam, first = gtsam.ISAM2(params), {}
        relinearized, xs, Ps = 0, [], []
        for k, (graph, values) in enumerate(graphs):
            for j in values.keys():
                first[j] = values.atPoint2(j)
            relinearized += isam.update(graph, values).getVariablesRelinearized()
            xs.append(isam.calculateEstimatePoint2(m.pos(1, k)))
            Ps.append(isam.jointMarginalCovariance([m.pos(1, k), m.vel(1, k)]).fullMatrix())
        theta = isam.getLinearizationPoint()
        moved = {c: max(np.abs(theta.atPoint2(j) - first[j]).max() for j in first
                        if chr(gtsam.Symbol(j).chr()) == c) for c in "xv"}  # fmt: skip
        out[per_character] = relinearized, np.array(xs), np.array(Ps), moved
    (n_all, x_all, P_all, moved_all), (n_pos, x_pos, P_pos, moved_pos) = out[False], out[True]
    assert moved_pos["v"] == 0.0
    assert moved_pos["x"] > SETTINGS.relinearize_threshold
    assert moved_all["v"] > 0.0  # the one threshold relinearizes velocities
    assert n_pos < n_all
    np.testing.assert_allclose(x_pos, x_all, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P_pos, P_all, rtol=1e-8, atol=1e-12)


def test_each_cv_graph_names_its_own_key_characters_and_the_ranges_as_nonlinear(short_runs):
    """``variables`` covers every character the graph's keys use (GTSAM looks each key's
    up), and marks nonlinear exactly those the range factors involve."""
    def character(j):
        return chr(gtsam.Symbol(j).chr())

    model = CVGraph(short_runs, 0)
    graph_keys = [model.pos(a, 3) for a in (0, 1)] + [model.vel(a, 3) for a in (0, 1)]
    range_keys = model.range(3, 0, 1, 10.0, None).keys()
    assert {character(j) for j in graph_keys} == set(model.variables)
    nonlinear = {c for c, (_, is_nonlinear) in model.variables.items() if is_nonlinear}
    assert {character(j) for j in range_keys} == nonlinear
    assert all(dim == 2 for dim, _ in model.variables.values())


def test_isam2s_estimate_is_the_solution_of_its_own_linear_system():
    # iSAM2's estimate is theta (+) delta with delta solved on its linearization theta. With
    # a wildfire threshold, back-substitution stops where a clique's delta changed by less
    # than it and the delta goes stale (GTSAM's default 0.001: 1.5e-3 rad here): on
    # recordings every change is propagated, so the estimate is the retraction of the
    # whole linearized graph's solution at iSAM2's own linearization point, solved apart by
    # GTSAM's batch elimination. A turning chain of poses with stiff odometry whose fixes,
    # every third pose, move the old poses a little at each update.
    from gtsam.symbol_shorthand import X

    odometry = gtsam.noiseModel.Isotropic.Sigma(3, 0.01)
    fix = gtsam.noiseModel.Isotropic.Sigma(2, 0.1)
    from coopfg.datasets.scenario import RECORDING_WILDFIRE_THRESHOLD

    settings = ISAM2Settings(motion="unicycle", wildfire_threshold=RECORDING_WILDFIRE_THRESHOLD)
    isam = gtsam.ISAM2(settings.params())
    rng = np.random.default_rng(3)
    step, truth, n = gtsam.Pose2(0.1, 0, 0.05), gtsam.Pose2(), 150
    for k in range(n):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if k == 0:
            graph.add(gtsam.PriorFactorPose2(X(0), truth, gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
        else:
            truth = truth.compose(step)
            graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), step, odometry))
        values.insert(X(k), truth.compose(gtsam.Pose2(*(0.05 * rng.standard_normal(3)))))
        if k % 3 == 0:
            z = truth.translation() + 0.1 * rng.standard_normal(2)
            graph.add(gtsam.PoseTranslationPrior2D(X(k), gtsam.Point2(*z), fix))
        isam.update(graph, values)
    theta = isam.getLinearizationPoint()
    solved = theta.retract(isam.getFactorsUnsafe().linearize(theta).optimize())
    estimate = isam.calculateEstimate()
    gap = max(np.abs(gtsam.Pose2.Logmap(solved.atPose2(X(k)).between(estimate.atPose2(X(k))))).max()
              for k in range(n))  # fmt: skip
    assert gap < 1e-9


def test_the_dogleg_optimizer_is_taken_and_refuses_the_uphill_step():
    # --isam2-optimizer dogleg: GTSAM's ISAM2DoglegParams instead of one Gauss-Newton step.
    # On a graph whose Gauss-Newton step raises the error (a heading far off, the restart
    # tests' uphill graph: 260012 -> 352467), dogleg's trust region takes a step that
    # lowers it; a name that is neither optimizer is refused
    from test_isam2_restart import _uphill_graph

    graph, values = _uphill_graph()
    after = {}
    for optimizer in ("gauss-newton", "dogleg"):
        isam = gtsam.ISAM2(ISAM2Settings(motion="unicycle", optimizer=optimizer).params())
        isam.update(graph, values)
        after[optimizer] = graph.error(isam.calculateEstimate())
    assert after["gauss-newton"] > graph.error(values) > after["dogleg"]
    with pytest.raises(ValueError, match="optimizer"):
        ISAM2Settings(optimizer="Dogleg").params()
