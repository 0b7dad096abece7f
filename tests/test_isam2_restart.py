"""iSAM2's fix and descent checks (:mod:`coopfg.baselines.isam2_restart`): the fix NIS
against a closed form and its chi-square law, the fix-anchored dead reckoning against a
noise-free path, the restart on the recorded run where iSAM2 and the smoother sat in a wrong
basin, and a Gauss-Newton update that raises the error, caught and re-solved."""

import dataclasses
import warnings

import gtsam
import numpy as np
import pytest
from coopfg.baselines.isam2 import ISAM2Settings, smoothed, solve_run
from coopfg.baselines.isam2_pose2 import anchored_dead_reckoning, pose_key
from coopfg.baselines.isam2_restart import (
    FixCheck,
    descended,
    error_rise,
    fix_nis,
    lm_optimum,
)
from scipy import stats

from coopfg.config import FilterConfig
from coopfg.datasets.calibration import calibrate
from coopfg.datasets.mrclam import load_mrclam, load_mrclam_team
from coopfg.datasets.scenario import FixPlan, recorded_scenario
from coopfg.estimators.base import make_estimator
from coopfg.simulation import se2
from coopfg.simulation.scenario import ScenarioConfig, generate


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
    off = make_estimator("isam2", FilterConfig()).estimate(sc)
    assert "isam2_restarts" not in off.skipped
    on = make_estimator("isam2", FilterConfig(isam2_restart_check=0.999)).estimate(sc)
    assert on.skipped["isam2_restarts"] >= 0
    if on.skipped["isam2_restarts"] == 0:
        np.testing.assert_array_equal(on.x, off.x)


def _truth_values(sc, r, K):
    v = gtsam.Values()
    for a, T, H in ((1, sc.truth1[r], sc.heading1[r]), (2, sc.truth2[r], sc.heading2[r])):
        for k in range(K + 1):
            v.insert(pose_key(a, k), gtsam.Pose2(T[k, 0], T[k, 1], H[k]))
    return v


def test_the_restart_leaves_a_wrong_basin_on_a_recording(mrclam_root):
    """MR.CLAM 5 -> 4 with models measured on robots 1-3 (the protocol's leave-robots-out
    case), run 9: without the check iSAM2 and the smoother end in a wrong basin (smoothed
    RMSE 1.45 m); with it, one restart at an A2 fix reaches the basin that LM started from
    the truth finds, and the smoother reaches that optimum's error (RMSE 0.32 m)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_mrclam(mrclam_root, 5, 4)
        models = calibrate(load_mrclam_team(mrclam_root, (1, 2, 3)), ["robot1", "robot2", "robot3"])
    sc = recorded_scenario(rec, "robot5", "robot4", 10, 0, FixPlan(sensors=models))
    r, K = 9, sc.epochs
    base = ISAM2Settings(motion="unicycle", range_gate=0.999, partial_relinearization_check=True)

    def smoothed_rmse(p):
        settings = dataclasses.replace(base, restart_check=p)
        (_, _, sx, _, *_), g, isam = solve_run(sc, r, settings, keep_history=False)
        return float(np.sqrt(((sx[:, :2] - sc.truth2[r][:, :2]) ** 2).sum(1).mean())), g, isam

    stuck, g0, _ = smoothed_rmse(0.0)
    fixed, g1, isam = smoothed_rmse(0.999)
    assert g0.restarts == 0 and g1.restarts >= 1
    assert stuck > 1.0 and fixed < 0.4
    graph = isam.getFactorsUnsafe()
    _, best = lm_optimum(graph, _truth_values(sc, r, K))
    est, _ = smoothed(graph, isam.calculateEstimate(), base.smoother_tolerance)
    assert graph.error(est) <= best + 1e-3 * best


def test_a_team_restart_lowers_the_error_of_the_graph_so_far():
    # the team's path through the check: a non-anchor's fix, the check forced to fire
    # (p tiny: every NIS exceeds its quantile, any decrease beats its margin), the fix-anchored
    # start among the candidates; the restarted iSAM2 holds the same factors at the error of
    # batch LM's optimum (a separate solve)
    from coopfg.baselines.isam2_restart import restarted
    from coopfg.baselines.team_isam2 import TeamRunGraph

    from coopfg.simulation.team import generate_team, team_from_options

    cfg = ScenarioConfig(epochs=60, range_std=0.5)
    team = generate_team(team_from_options(cfg, 3, 1, "all", True), cfg, 5, range(1))
    settings = ISAM2Settings(motion="unicycle")
    g = TeamRunGraph(team, 0, settings)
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
    _, optimum = lm_optimum(isam.getFactorsUnsafe(), isam.calculateEstimate())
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


def test_error_rise_is_what_the_update_did_to_the_graph_error():
    graph, values = _uphill_graph()
    settings = ISAM2Settings(motion="unicycle", descent_check=0.999)
    assert settings.params().evaluateNonlinearError
    isam = gtsam.ISAM2(settings.params())
    rise = error_rise(isam.update(graph, values))
    # the graph's own error at the guess and at iSAM2's estimate, evaluated apart from iSAM2
    assert rise == pytest.approx(graph.error(isam.calculateEstimate()) - graph.error(values),
                                 rel=1e-9)  # fmt: skip
    assert rise > 1e4
    # without the check iSAM2 evaluates nothing (its cost), and the rise reads 0; the fix
    # check alone does not ask for it
    assert not ISAM2Settings(motion="unicycle").params().evaluateNonlinearError
    assert not ISAM2Settings(motion="unicycle", restart_check=0.999).params().evaluateNonlinearError
    quiet = gtsam.ISAM2(ISAM2Settings(motion="unicycle").params())
    assert error_rise(quiet.update(graph, values)) == 0.0


def test_the_descent_check_restarts_an_uphill_update_at_the_batch_optimum():
    graph, values = _uphill_graph()
    settings = ISAM2Settings(motion="unicycle", descent_check=0.999)
    params = settings.params()
    isam = gtsam.ISAM2(params)
    rise = error_rise(isam.update(graph, values))
    check = FixCheck(settings.descent_check)
    assert check.went_uphill(rise) and not check.went_uphill(0.5 * check.error_margin)
    assert descended(isam, check, 0.5 * check.error_margin, params) is None
    assert descended(isam, FixCheck(0.0), rise, params) is None  # the check off
    fresh = descended(isam, check, rise, params)
    assert fresh is not None
    assert fresh.getFactorsUnsafe().size() == graph.size()
    # a second algorithm from the same start: GTSAM's batch dogleg
    p = gtsam.DoglegParams()
    p.setRelativeErrorTol(1e-12)
    p.setAbsoluteErrorTol(0.0)
    p.setMaxIterations(500)
    optimum = graph.error(gtsam.DoglegOptimizer(graph, isam.calculateEstimate(), p).optimize())
    assert graph.error(fresh.calculateEstimate()) == pytest.approx(optimum, rel=1e-4, abs=1e-6)
    assert graph.error(fresh.calculateEstimate()) < graph.error(isam.calculateEstimate()) / 100


def test_the_descent_check_is_asked_for_on_its_own_and_counted():
    from coopfg.baselines.isam2 import graph_checks, settings_from

    fc = FilterConfig(isam2_descent_check=0.99)
    assert settings_from(fc).descent_check == 0.99 and settings_from(fc).restart_check == 0.0
    assert FilterConfig().isam2_descent_check == 0.0
    fix, descent = graph_checks(fc)
    assert descent.on and not fix.on
    # the restarts column appears with either check, and only then
    sc = generate(ScenarioConfig(epochs=60), 3, range(2))
    assert "isam2_restarts" in make_estimator("isam2", fc).estimate(sc).skipped
    assert "isam2_restarts" not in make_estimator("isam2", FilterConfig()).estimate(sc).skipped


def test_the_descent_check_brings_causal_isam2_back_towards_the_optimum_on_a_recording(
    mrclam_root,
):
    """MR.CLAM 4 -> 3, the first 180 s, models measured on the pair, run 0: a Gauss-Newton
    step raises the error between A2's fixes, and without the descent check iSAM2 ends
    1937 above LM from its own estimate (measured); with it, one restart leaves 154."""
    from coopfg.datasets.calibration import align_headings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_mrclam(mrclam_root, 4, 3)
        rec, _, _ = align_headings(rec, ["robot4", "robot3"])
        models = calibrate(rec, ["robot4", "robot3"])
    sc = recorded_scenario(rec, "robot4", "robot3", 1, 0, FixPlan(sensors=models), 0.0, 180.0)
    base = ISAM2Settings(motion="unicycle", range_gate=0.999, partial_relinearization_check=True,
                         restart_check=0.999)  # fmt: skip

    def excess(settings):
        _, g, isam = solve_run(sc, 0, settings, want_smoothed=False, keep_history=False)
        graph = isam.getFactorsUnsafe()
        estimate = isam.calculateEstimate()
        _, optimum = lm_optimum(graph, estimate)
        return graph.error(estimate) - optimum, g.restarts

    without, restarts_without = excess(base)
    with_check, restarts_with = excess(dataclasses.replace(base, descent_check=0.999))
    assert without > 1000 and restarts_with > restarts_without
    assert with_check < without / 10


def test_a_team_takes_the_descent_check_after_each_epoch(monkeypatch):
    # the team loop hands every epoch's largest rise to the descent check (a spy that
    # records and declines), and each rise is that of iSAM2's own error evaluation
    import coopfg.baselines.isam2_restart as isam2_restart
    from coopfg.baselines.team_isam2 import solve_team_run

    from coopfg.simulation.team import generate_team, team_from_options

    cfg = ScenarioConfig(epochs=30, range_std=0.5)
    team = generate_team(team_from_options(cfg, 3, 1, "all", True), cfg, 5, range(1))
    seen = []

    def spy(isam, check, rise, params):
        seen.append((check.on, rise, params.evaluateNonlinearError))
        return None

    monkeypatch.setattr(isam2_restart, "descended", spy)
    solve_team_run(team, 0, ISAM2Settings(motion="unicycle", descent_check=0.999),
                   want_smoothed=False)  # fmt: skip
    assert len(seen) == team.epochs + 1
    assert all(on and evaluated for on, _, evaluated in seen)
    assert all(np.isfinite(rise) for _, rise, _ in seen)
    assert any(rise != 0.0 for _, rise, _ in seen)
