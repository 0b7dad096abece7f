"""iSAM2's fix and descent checks (:mod:`coopfg.baselines.isam2_restart`): the fix NIS
against a closed form and its chi-square law, the fix-anchored dead reckoning against a
noise-free path, the restart on the recorded run where iSAM2 and the smoother sat in a wrong
basin, and a Gauss-Newton update that raises the error, caught and re-solved."""

import dataclasses
import warnings

import gtsam
import numpy as np
import pytest
from coopfg.baselines.isam2 import ISAM2Settings, smoothed, solve_pair_run, solve_run
from coopfg.baselines.isam2_pose2 import PoseGraph, anchored_dead_reckoning
from coopfg.baselines.isam2_restart import DescentCheck, FixCheck, fix_nis
from scipy import stats

from coopfg.config import FilterConfig
from coopfg.datasets.calibration import calibrate
from coopfg.datasets.mrclam import load_mrclam, load_mrclam_team
from coopfg.datasets.recorded_team import recorded_scenario
from coopfg.datasets.scenario import FixPlan
from coopfg.estimators.registry import make_pair_estimator
from coopfg.simulation import se2
from coopfg.simulation.pair import generate
from coopfg.simulation.scenario import ScenarioConfig


def converged_lm(graph, start):
    """GTSAM's batch Levenberg-Marquardt to a relative decrease of 1e-12: the reference
    optimum, a second algorithm beside the check's dogleg."""
    p = gtsam.LevenbergMarquardtParams()
    p.setRelativeErrorTol(1e-12)
    p.setAbsoluteErrorTol(0.0)
    p.setMaxIterations(1000)
    est = gtsam.LevenbergMarquardtOptimizer(graph, start, p).optimize()
    return est, float(graph.error(est))


def _random_cov(rng, n=2):
    A = rng.normal(size=(n, n))
    return A @ A.T + 0.1 * np.eye(n)


def test_fix_nis_after_the_update_is_the_innovation_nis():
    # linear-Gaussian: prior N(m, P), fix z = x + N(0, s^2 I); the posterior residual's NIS
    # equals the innovation's e'(P + s^2 I)^-1 e, written out independently here
    rng = np.random.default_rng(1)
    for _ in range(50):
        P, s = _random_cov(rng), float(rng.uniform(0.1, 2.0))
        m, z = rng.normal(size=2), rng.normal(size=2) * 3
        R = s**2 * np.eye(2)
        K = P @ np.linalg.inv(P + R)
        post, P_post = m + K @ (z - m), (np.eye(2) - K) @ P
        innovation = (z - m) @ np.linalg.solve(P + R, z - m)
        assert fix_nis(post, P_post, z, s) == pytest.approx(innovation, rel=1e-9)


def test_fix_nis_is_chi_square_2_on_consistent_fixes():
    rng = np.random.default_rng(2)
    P, s = _random_cov(rng), 0.5
    R = s**2 * np.eye(2)
    K = P @ np.linalg.inv(P + R)
    L = np.linalg.cholesky(P)
    values = []
    for _ in range(4000):
        x = L @ rng.normal(size=2)  # truth drawn from the prior N(0, P)
        z = x + s * rng.normal(size=2)
        values.append(fix_nis(K @ z, (np.eye(2) - K) @ P, z, s))
    assert stats.kstest(values, stats.chi2(2).cdf).pvalue > 1e-3
    # and an inconsistent one (the estimate 5 sigma off) fails the 0.999 check
    off = fix_nis(np.array([2.5, 0.0]), 0.01 * np.eye(2), np.zeros(2), s)
    assert off > FixCheck(0.999).nis_limit


def test_a_posterior_as_uncertain_as_the_fix_gives_no_evidence():
    assert fix_nis(np.zeros(2), np.eye(2) * 0.25, np.ones(2), 0.5) == 0.0


def test_anchored_dead_reckoning_removes_a_heading_error():
    # noise-free odometry of a curving path, the start heading 0.6 rad wrong: plain dead
    # reckoning is the truth rotated about the start; the first fix turns it back exactly,
    # and every later pose (after the last fix too) is the truth
    n = 400
    u = np.zeros((n, 3))
    u[1:, 0], u[1:, 2] = 0.05, 0.01 * np.sin(np.arange(1, n) / 30)
    truth = np.empty((n, 3))
    truth[0] = [1.0, -2.0, 0.3]
    for j in range(1, n):
        truth[j] = se2.compose(truth[j - 1], u[j])
    fix_ok = np.zeros(n, bool)
    fix_ok[[120, 250, 330]] = True
    start = truth[0] + np.array([0.0, 0.0, 0.6])
    path = anchored_dead_reckoning(start, u, truth[:, :2], fix_ok)
    np.testing.assert_allclose(path[1:, :2], truth[1:, :2], atol=1e-9)
    np.testing.assert_allclose(se2.wrap(path[1:, 2] - truth[1:, 2]), 0.0, atol=1e-9)
    # without fixes it is plain dead reckoning
    plain = anchored_dead_reckoning(start, u, truth[:, :2], np.zeros(n, bool))
    reckoned = se2.compose(np.broadcast_to(start, (n - 1, 3)), se2.accumulate(u)[1:])
    np.testing.assert_allclose(plain[1:], reckoned, atol=1e-9)
    assert np.abs(plain[-1, :2] - truth[-1, :2]).max() > 1.0


def test_simulation_is_unchanged_by_the_default():
    # the check is off unless asked; on a clean simulation with it on, causal iSAM2 either
    # stays as it was or restarts to a batch optimum
    sc = generate(ScenarioConfig(epochs=120), 2, range(4))
    assert FilterConfig().isam2_restart_check == 0.0
    off = make_pair_estimator("isam2", FilterConfig()).estimate(sc)
    assert "isam2_restarts" not in off.skipped
    on = make_pair_estimator("isam2", FilterConfig(isam2_restart_check=0.999)).estimate(sc)
    assert on.skipped["isam2_restarts"] >= 0
    if on.skipped["isam2_restarts"] == 0:
        np.testing.assert_array_equal(on.x, off.x)


def _truth_values(sc, r, K):

    v, m = gtsam.Values(), PoseGraph(sc, r)
    for a, T, H in ((0, sc.truth[r, 0], sc.heading[r, 0]), (1, sc.truth[r, 1], sc.heading[r, 1])):
        for k in range(K + 1):
            v.insert(m.key(a, k), gtsam.Pose2(T[k, 0], T[k, 1], H[k]))
    return v


def test_the_restart_leaves_a_wrong_basin_on_a_recording(mrclam_root):
    """MR.CLAM 5 -> 4 with models measured on robots 1-3 (the protocol's leave-robots-out
    case), run 14: without the check iSAM2 and the smoother end in a wrong basin (smoothed
    RMSE 1.71 m); with it, one restart at an A2 fix reaches the basin that LM started from
    the truth finds, and the smoother reaches that optimum's error (RMSE 0.34 m). (From the
    start a robot would have, runs 14, 20 and 26 of runs 0-29 end in a wrong basin without
    the check, 1.33-1.71 m, and with it at 0.25-0.34 m; the others 0.25-0.47 m either way.
    With the earlier start, truth plus 0.1 rad, run 9 went 1.45 -> 0.32 m.)"""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_mrclam(mrclam_root, 5, 4)
        models = calibrate(load_mrclam_team(mrclam_root, (1, 2, 3)), ["robot1", "robot2", "robot3"])
    sc = recorded_scenario(rec, "robot5", "robot4", 15, 0, FixPlan(sensors=models))
    r, K = 14, sc.epochs
    base = ISAM2Settings(motion="unicycle", range_gate=0.999, partial_relinearization_check=True)

    def smoothed_rmse(p):
        settings = dataclasses.replace(base, restart_check=p)
        (_, _, sx, _, *_), g, isam = solve_pair_run(sc, r, settings, keep_history=False)
        return float(np.sqrt(((sx[:, :2] - sc.truth[r, 1][:, :2]) ** 2).sum(1).mean())), g, isam

    stuck, g0, _ = smoothed_rmse(0.0)
    fixed, g1, isam = smoothed_rmse(0.999)
    assert g0.restarts == 0 and g1.restarts >= 1
    assert stuck > 1.0 and fixed < 0.4
    graph = isam.getFactorsUnsafe()
    _, best = converged_lm(graph, _truth_values(sc, r, K))
    est, _ = smoothed(graph, isam.calculateEstimate(), base.smoother_tolerance)
    assert graph.error(est) <= best + 1e-3 * best


def test_a_team_restart_lowers_the_error_of_the_graph_so_far():
    # the team's path through the check: a non-anchor's fix, the check forced to fire
    # (p tiny: every NIS exceeds its quantile, any decrease beats its margin), the fix-anchored
    # start among the candidates; the restarted iSAM2 holds the same factors at the error of
    # batch LM's optimum (a separate solve)
    from coopfg.baselines.isam2_graph import RunGraph
    from coopfg.baselines.isam2_restart import restarted

    from coopfg.simulation.team import generate_team, team_from_options

    cfg = ScenarioConfig(epochs=60, range_std=0.5)
    team = generate_team(team_from_options(cfg, 3, 1, "all", True), cfg, 5, range(1))
    settings = ISAM2Settings(motion="unicycle")
    g = RunGraph(team, 0, settings)
    m = g.model
    isam = gtsam.ISAM2(settings.params(team=True))
    guess = [m.initial(a)[0].copy() for a in range(team.agents)]
    fixed = [k for k in range(1, team.epochs + 1) if g.fix_ok[1, k]]
    assert fixed, "the non-anchor needs a fix"
    for k in range(fixed[0] + 1):
        graph, values = g.epoch(k, guess)
        isam.update(graph, values)
        if k < team.epochs:
            guess = [m.predict(m.newest(isam, a, k), k + 1, a) for a in range(team.agents)]
    before = isam.getFactorsUnsafe().error(isam.calculateEstimate())
    check = FixCheck(1e-9)
    fresh = restarted(isam, m, fixed[0], [1], team.fix[0], g.fix_ok, g.fix_std, check,
                      settings.params(team=True))  # fmt: skip
    assert fresh is not None
    after = fresh.getFactorsUnsafe()
    assert after.size() == isam.getFactorsUnsafe().size()
    _, optimum = converged_lm(isam.getFactorsUnsafe(), isam.calculateEstimate())
    assert optimum < before
    assert after.error(fresh.calculateEstimate()) == pytest.approx(optimum, rel=1e-6)


def _uphill_graph():
    """Seven poses, each odometry step turning 1 rad, a tight position fix on the last one
    and every pose guessed straight ahead: iSAM2's first Gauss-Newton step raises the error
    (measured 260012 -> 352467)."""
    from gtsam.symbol_shorthand import X

    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(0, 0, 0),
                                     gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)))  # fmt: skip
    odometry = gtsam.noiseModel.Diagonal.Sigmas([0.05, 0.05, 0.5])
    for k in range(6):
        graph.add(gtsam.BetweenFactorPose2(X(k), X(k + 1), gtsam.Pose2(1, 0, 1.0), odometry))
    for k in range(7):
        values.insert(X(k), gtsam.Pose2(k, 0, 0))
    graph.add(gtsam.PoseTranslationPrior2D(X(6), gtsam.Pose2(0, 4, 0),
                                           gtsam.noiseModel.Isotropic.Sigma(2, 0.01)))  # fmt: skip
    return graph, values


def test_the_rise_of_one_uphill_update_is_gtsams_own_error_change():
    # one epoch, the uphill graph: the detector's rise against the change that GTSAM itself
    # reports (evaluateNonlinearError, a whole-graph evaluation on an identical twin) and the
    # graph's error at the guess and at the estimate, evaluated apart from iSAM2
    graph, values = _uphill_graph()
    params = ISAM2Settings(motion="unicycle").params()
    isam, twin = gtsam.ISAM2(params), gtsam.ISAM2(params)
    twin.params().evaluateNonlinearError = True
    descent = DescentCheck(FixCheck(0.999))
    descent.begin(values)
    descent.add(graph)
    isam.update(graph, values)
    result = twin.update(graph, values)
    rise = descent.rise(isam)
    assert rise > 1e4
    assert rise == pytest.approx(result.getErrorAfter() - result.getErrorBefore(), rel=1e-9)
    assert rise == pytest.approx(graph.error(isam.calculateEstimate()) - graph.error(values),
                                 rel=1e-9)  # fmt: skip
    # the check off reads nothing
    off = DescentCheck(FixCheck(0.0))
    off.begin(values)
    off.add(graph)
    assert off.rise(isam) == 0.0


def _chain_epochs(epochs=40):
    """A pose chain epoch by epoch: odometry turning 1 rad a step, guessed straight ahead,
    and a tight position fix every 4th epoch on the true circle, so that updates move old
    poses and lower the error, or (Gauss-Newton far from the optimum) raise it. Yields
    (graph, values) per epoch."""
    from gtsam.symbol_shorthand import X

    step = gtsam.Pose2(1, 0, 1.0)
    odometry = gtsam.noiseModel.Diagonal.Sigmas([0.05, 0.05, 0.2])
    truth = [gtsam.Pose2()]
    for _ in range(epochs):
        truth.append(truth[-1].compose(step))
    for k in range(epochs + 1):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        values.insert(X(k), gtsam.Pose2(k, 0, 0))
        if k == 0:
            tight = gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)
            graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), tight))
        else:
            graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), step, odometry))
        if k and k % 4 == 0:
            graph.add(gtsam.PoseTranslationPrior2D(X(k), truth[k],
                                                   gtsam.noiseModel.Isotropic.Sigma(2, 0.01)))
        yield graph, values


def test_the_rise_epoch_by_epoch_is_gtsams_own_error_change():
    # a pose chain whose fixes move old poses: the detector's rise (the factors on variables
    # whose delta changed, against a carried copy of the estimate) against GTSAM's own
    # whole-graph errorAfter - errorBefore on an identical twin, and against the whole
    # graph's error on iSAM2's estimate before and after each epoch
    params = ISAM2Settings(motion="unicycle").params()
    isam, twin = gtsam.ISAM2(params), gtsam.ISAM2(params)
    twin.params().evaluateNonlinearError = True
    descent = DescentCheck(FixCheck(0.999))
    rises, whole, gtsam_rises, moved = [], [], [], []
    for k, (graph, values) in enumerate(_chain_epochs()):
        before = isam.calculateEstimate() if isam.size() else gtsam.Values()
        descent.begin(values, _newest(isam, k - 1))
        before.insert(values)
        descent.add(graph)
        isam.update(graph, values)
        result = twin.update(graph, values)
        rises.append(descent.rise(isam))
        graph_so_far = isam.getFactorsUnsafe()
        whole.append(graph_so_far.error(isam.calculateEstimate()) - graph_so_far.error(before))
        gtsam_rises.append(result.getErrorAfter() - result.getErrorBefore())
        moved.append(sum(not isam.calculateEstimatePose2(key).equals(before.atPose2(key), 0)
                         for key in before.keys()))  # fmt: skip
    np.testing.assert_allclose(rises, gtsam_rises, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(rises, whole, rtol=1e-9, atol=1e-8)
    assert max(abs(r) for r in rises) > 1.0 and max(rises) > 0  # the error did move, both ways
    assert max(moved) > 5  # updates moved old poses, not just the newest


def _newest(isam, k):
    """iSAM2's estimate of the chain's pose k alone (the older variable that epoch k+1's
    factors involve), None before the first epoch."""
    from gtsam.symbol_shorthand import X

    if k < 0:
        return None
    values = gtsam.Values()
    values.insert(X(k), isam.calculateEstimatePose2(X(k)))
    return values


def test_a_period_of_epochs_rises_by_the_sum_of_its_epochs_rises():
    # the descent check read every 5th epoch (the whole graph's error at those epochs only,
    # the new factors evaluated where they enter): its rise on each 5th epoch against the sum
    # of GTSAM's own errorAfter - errorBefore over those 5 epochs, on an identical twin;
    # nothing in between
    params = ISAM2Settings(motion="unicycle").params()
    isam, twin = gtsam.ISAM2(params), gtsam.ISAM2(params)
    twin.params().evaluateNonlinearError = True
    descent = DescentCheck(FixCheck(0.999), period=5)
    rises, gtsam_rises = [], []
    for k, (graph, values) in enumerate(_chain_epochs(39)):
        descent.begin(values, _newest(isam, k - 1))
        descent.add(graph)
        isam.update(graph, values)
        result = twin.update(graph, values)
        rises.append(descent.rise(isam))
        gtsam_rises.append(result.getErrorAfter() - result.getErrorBefore())
    rises, gtsam_rises = np.array(rises), np.array(gtsam_rises)
    assert not rises[np.arange(40) % 5 != 4].any()
    np.testing.assert_allclose(rises[4::5], gtsam_rises.reshape(8, 5).sum(axis=1),
                               rtol=1e-9, atol=1e-8)  # fmt: skip
    assert np.abs(rises[4::5]).max() > 1.0
    with pytest.raises(ValueError, match="period"):
        DescentCheck(FixCheck(0.999), period=0)


def _uphill_epoch():
    """iSAM2 after the uphill graph's one epoch, its descent check told of the epoch."""
    graph, values = _uphill_graph()
    params = ISAM2Settings(motion="unicycle").params()
    isam = gtsam.ISAM2(params)
    descent = DescentCheck(FixCheck(0.999))
    descent.begin(values)
    descent.add(graph)
    isam.update(graph, values)
    return graph, params, isam, descent


def test_the_descent_check_restarts_an_uphill_update_at_the_batch_optimum():
    graph, params, isam, descent = _uphill_epoch()
    rise = descent.rise(isam)
    check = descent.check
    assert check.went_uphill(rise) and not check.went_uphill(0.5 * check.error_margin)
    assert descent.restarted(isam, 0.5 * check.error_margin, params) is None
    off = DescentCheck(FixCheck(0.0))
    assert off.restarted(isam, rise, params) is None
    fresh = descent.restarted(isam, rise, params)
    assert fresh is not None
    assert fresh.getFactorsUnsafe().size() == graph.size()
    # a second algorithm from the same start: GTSAM's batch Levenberg-Marquardt, converged
    _, optimum = converged_lm(graph, isam.calculateEstimate())
    assert graph.error(fresh.calculateEstimate()) == pytest.approx(optimum, rel=1e-4, abs=1e-6)
    assert graph.error(fresh.calculateEstimate()) < graph.error(isam.calculateEstimate()) / 100


def test_after_a_restart_the_next_rise_starts_from_the_restarted_estimate():
    # both checks after an epoch (epoch_checks): the descent check restarts iSAM2 on the
    # uphill graph, and the next epoch's rise is read from the restarted iSAM2's estimate and
    # error, not from the one it replaced: an epoch that adds nothing rises by nothing
    from coopfg.baselines.isam2_restart import epoch_checks

    _, params, isam, descent = _uphill_epoch()
    fresh = epoch_checks(isam, None, 0, (), {}, {}, {}, FixCheck(0.0), descent, params)
    assert fresh is not None
    descent.begin(gtsam.Values())
    assert descent.rise(fresh) == pytest.approx(0.0, abs=1e-9)


def test_the_descent_check_is_asked_for_on_its_own_and_counted():
    from coopfg.baselines.isam2 import graph_checks, settings_from

    fc = FilterConfig(isam2_descent_check=0.99)
    assert settings_from(fc).descent_check == 0.99 and settings_from(fc).restart_check == 0.0
    assert FilterConfig().isam2_descent_check == 0.0
    fix, descent = graph_checks(fc)
    assert descent.on and not fix.on
    # the restarts column appears with either check, and only then
    sc = generate(ScenarioConfig(epochs=60), 3, range(2))
    assert "isam2_restarts" in make_pair_estimator("isam2", fc).estimate(sc).skipped
    assert "isam2_restarts" not in make_pair_estimator("isam2", FilterConfig()).estimate(sc).skipped


def test_the_descent_check_brings_causal_isam2_back_towards_the_optimum_on_a_recording(
    mrclam_root,
):
    """MR.CLAM 4 -> 3, the first 180 s, models measured on the pair, run 29: a Gauss-Newton
    step raises the error between A2's fixes, and without the descent check iSAM2 ends
    1579 above LM from its own estimate (measured); with it, one restart leaves 68. (Runs
    0-39 from the start a robot would have: iSAM2 ends 380-3300 above LM in every one; the
    check restarts it in 16 and brings it below a tenth in 3, runs 15, 17 and 29. With the
    earlier start, truth plus 0.1 rad, run 0 went 1937 -> 154, of runs 0-11 the only one.)"""
    from coopfg.datasets.calibration import align_headings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_mrclam(mrclam_root, 4, 3)
        rec, _, _ = align_headings(rec, ["robot4", "robot3"])
        models = calibrate(rec, ["robot4", "robot3"])
    sc = recorded_scenario(rec, "robot4", "robot3", 30, 0, FixPlan(sensors=models), 0.0, 180.0)
    base = ISAM2Settings(motion="unicycle", range_gate=0.999, partial_relinearization_check=True,
                         restart_check=0.999)  # fmt: skip

    def excess(settings):
        _, g, isam = solve_pair_run(sc, 29, settings, want_smoothed=False, keep_history=False)
        graph = isam.getFactorsUnsafe()
        estimate = isam.calculateEstimate()
        _, optimum = converged_lm(graph, estimate)
        return graph.error(estimate) - optimum, g.restarts

    without, restarts_without = excess(base)
    with_check, restarts_with = excess(dataclasses.replace(base, descent_check=0.999))
    assert without > 1000 and restarts_with > restarts_without
    assert with_check < without / 10


def test_a_team_takes_the_descent_check_after_each_epoch(monkeypatch):
    # the team loop hands every epoch's rise to the descent check (a spy that records and
    # declines); each is the change of the whole graph's error over the epoch (20 updates at
    # most, relinearizing), evaluated here on iSAM2's whole estimate
    import coopfg.baselines.isam2 as isam2
    from coopfg.baselines.isam2_restart import DescentCheck as Real

    from coopfg.simulation.team import generate_team, team_from_options

    cfg = ScenarioConfig(epochs=30, range_std=0.5)
    team = generate_team(team_from_options(cfg, 3, 1, "all", True), cfg, 5, range(1))
    seen = []

    class Spy(Real):
        isam = None  # the previous epoch's, unchanged until this epoch's updates

        def begin(self, values, previous=None):
            super().begin(values, previous)
            self.before = self.isam.calculateEstimate() if self.isam else gtsam.Values()
            self.before.insert(values)

        def rise(self, isam):
            self.isam = isam
            rise = super().rise(isam)
            graph = isam.getFactorsUnsafe()
            seen.append((rise, graph.error(isam.calculateEstimate()) - graph.error(self.before)))
            return rise

        def restarted(self, isam, rise, params):
            assert self.on
            return None

    monkeypatch.setattr(isam2, "DescentCheck", Spy)
    solve_run(team, 0, ISAM2Settings(motion="unicycle", descent_check=0.999),
                   want_smoothed=False)  # fmt: skip
    assert len(seen) == team.epochs + 1
    np.testing.assert_allclose([r for r, _ in seen], [w for _, w in seen], rtol=1e-7, atol=1e-7)
    assert any(abs(rise) > 1e-3 for rise, _ in seen)
