"""``pf``, the particle filter reference (:mod:`coopfg.baselines.pf`): its compiled epoch
against its numpy path on the same draws, its posterior mean against the Kalman filter on a
linear-Gaussian case within the Monte Carlo error of its particle count, its range
likelihood against scipy's mixture density, and its limit on the team."""

import dataclasses

import numpy as np
import pytest
from coopfg.baselines.pf import OUTLIER_SCALE, range_log_likelihood, unicycle_proposal
from scipy import stats

from coopfg.config import ConfigError, FilterConfig, ScenarioConfig
from coopfg.estimators.registry import make_estimator
from coopfg.simulation.pair import generate
from coopfg.simulation.team import generate_team, team_from_options


def _both(team, **config):
    out = {}
    for engine in ("numba", "numpy"):
        out[engine] = make_estimator("pf", FilterConfig(engine=engine, **config)).estimate(team)
    return out["numba"], out["numpy"]


@pytest.mark.parametrize("motion", ["cv", "unicycle"])
def test_the_compiled_epoch_is_the_numpy_path(motion):
    """Fixes of both agents, ranges, the outlier mixture: the kernel and the numpy path on
    the same draws (1e-9), with the same resampling."""
    sc = generate(ScenarioConfig(epochs=40, a2_fix_interval=7), 3, range(3))
    config = {"motion": motion, "pf_particles": 400, "pf_outlier_share": 0.05}
    compiled, numpy = _both(sc, **config)
    np.testing.assert_allclose(compiled.x, numpy.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(compiled.P, numpy.P, rtol=1e-9, atol=1e-9)
    assert compiled.skipped == numpy.skipped and numpy.skipped["pf_resamples"] > 0


def test_the_compiled_epoch_is_the_numpy_path_on_a_team_with_mutual_ranges():
    config = ScenarioConfig(epochs=30)
    team = generate_team(team_from_options(config, 3, topology="all"), config, 1, range(2))
    compiled, numpy = _both(team, pf_particles=300)
    np.testing.assert_allclose(compiled.x, numpy.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(compiled.P, numpy.P, rtol=1e-9, atol=1e-9)


def test_the_compiled_epoch_is_the_numpy_path_with_each_links_own_outlier_share():
    """A recording's measured shares differ by run and link (0 for some: the plain
    Gaussian there): the kernel reads each link's own share as the numpy path does."""
    config = ScenarioConfig(epochs=30)
    team = generate_team(team_from_options(config, 3, topology="all"), config, 1, range(2))
    shares = np.zeros(team.range_std.shape)
    shares[0, 0], shares[1, 1:] = 0.2, 0.05
    team = dataclasses.replace(team, range_outlier_share=shares)
    compiled, numpy = _both(team, pf_particles=300)
    np.testing.assert_allclose(compiled.x, numpy.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(compiled.P, numpy.P, rtol=1e-9, atol=1e-9)
    plain = make_estimator("pf", FilterConfig(pf_particles=300)).estimate(
        dataclasses.replace(team, range_outlier_share=None))
    assert np.abs(plain.x - compiled.x).max() > 1e-3  # the shares were read


def _rmse_of_a2(team, M=2000):
    est = make_estimator("pf", FilterConfig(pf_particles=M)).estimate(team)
    return float(np.sqrt(((est.x[:, 1, 1:, :2] - team.truth[:, 1, 1:, :2]) ** 2)
                         .sum(-1).mean()))  # fmt: skip


@pytest.mark.parametrize("motion", ["cv", "unicycle"])
def test_the_compiled_epoch_is_the_numpy_path_with_two_anchors_and_dropouts(motion):
    """Two marginalized anchors (their joint covariance's cross blocks, a range between
    them) and one sampled agent, every link, 40% of the fixes and 30% of the ranges lost,
    each link's own outlier share (0 on one): the kernel and the numpy path on the same
    draws (1e-9), with the same resampling."""
    config = ScenarioConfig(epochs=25)
    team = generate_team(team_from_options(config, 3, anchors=2, topology="all"), config, 4,
                         range(2))  # fmt: skip
    rng = np.random.default_rng(8)
    shares = np.full(team.range_std.shape, 0.05)
    shares[:, 0] = 0.0
    team = dataclasses.replace(
        team, fix_mask=team.fix_mask & (rng.random(team.fix_mask.shape) > 0.4),
        range_mask=team.range_mask & (rng.random(team.range_mask.shape) > 0.3),
        range_outlier_share=shares)  # fmt: skip
    assert make_estimator("pf").anchors_of(team) == (0, 1)
    compiled, numpy = _both(team, motion=motion, pf_particles=200)
    np.testing.assert_allclose(compiled.x, numpy.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(compiled.P, numpy.P, rtol=1e-9, atol=1e-9)
    assert compiled.skipped == numpy.skipped


def test_the_measured_outlier_share_keeps_gross_ranges_from_collapsing_the_cloud():
    """Planted gross ranges (5% of them, 8-20 range stds long) on the pair with CV truth:
    with the scenario's measured share (what a recording's fitted models give) the
    mixture likelihood keeps A2's RMSE near its RMSE on the clean ranges (measured 9.01
    against 8.53 m, 6 runs of 100 epochs); with the share ignored (the plain Gaussian, a
    gross range picks the few particles nearest it) it is 16.1 m."""
    config = ScenarioConfig(epochs=100, truth_motion="cv")
    clean = generate(config, 0, range(6))
    rng = np.random.default_rng(5)
    bad = clean.range_mask & (rng.random(clean.range_mask.shape) < 0.05)
    ranges = clean.ranges.copy()
    ranges[bad] += rng.uniform(8, 20, bad.sum()) * config.range_std
    dirty = dataclasses.replace(clean, ranges=ranges,
                                range_outlier_share=np.full(clean.range_std.shape, 0.05))
    base = _rmse_of_a2(clean)
    assert _rmse_of_a2(dirty) < 1.15 * base
    assert _rmse_of_a2(dataclasses.replace(dirty, range_outlier_share=None)) > 1.5 * base


def _linear(fixes_of_a1: bool, fixes_of_a2: bool):
    """The pair with CV truth and no ranges: both agents' models are linear and Gaussian,
    and the central EKF is the exact Kalman filter."""
    sc = generate(ScenarioConfig(epochs=60, truth_motion="cv"), 0, range(4))
    fix_mask = sc.fix_mask.copy()
    fix_mask[:, 0] &= fixes_of_a1
    fix_mask[:, 1] &= fixes_of_a2
    return dataclasses.replace(sc, range_mask=np.zeros_like(sc.range_mask), fix_mask=fix_mask)


def _against_kf(team, M: int):
    """(pf - kf) / sigma_kf and the variance ratio, per agent, over every state and epoch."""
    kf = make_estimator("central-ekf").estimate(team)
    pf = make_estimator("pf", FilterConfig(pf_particles=M)).estimate(team)
    var = np.diagonal(kf.P[:, :, 1:], axis1=-2, axis2=-1)
    z = (pf.x - kf.x)[:, :, 1:] / np.sqrt(var)
    return z, np.diagonal(pf.P[:, :, 1:], axis1=-2, axis2=-1) / var


def test_on_a_linear_gaussian_case_it_is_the_kalman_filter_within_its_monte_carlo_error():
    """A weighted mean of M particles is off the posterior mean by sigma / sqrt(ESS).

    Without any measurement (prediction only) the ESS is M: sigma / sqrt(M) = 0.007 sigma
    at M = 20000, the root mean square of (pf - kf) / sigma held to 4x that, 0.03 (measured
    0.005), the variances to 5% (their Monte Carlo error sqrt(2 / M) = 1%).

    With A2's fixes (std 3 m every 10 s against a prior of ~9 m) the ESS at a fix is 0.2-30%
    of M (a review's measurement), sigma / sqrt(ESS) 0.01-0.16 sigma: A2's root mean square
    held to 0.1 (measured 0.034), its variances to 10% (1.003). A1, the anchor, is
    marginalized (a Kalman filter per particle): without ranges it is the Kalman filter
    itself (:func:`test_a_marginalized_anchor_without_ranges_is_the_kalman_filter`)."""
    z, ratio = _against_kf(_linear(False, False), 20000)
    assert np.sqrt((z**2).mean()) < 0.03
    assert abs(ratio.mean() - 1.0) < 0.05
    z, ratio = _against_kf(_linear(False, True), 20000)
    assert np.sqrt((z[:, 1] ** 2).mean()) < 0.1
    assert abs(ratio[:, 1].mean() - 1.0) < 0.1


def test_its_range_likelihood_is_the_mixture_density():
    """log p(r | d) up to a constant: the differences between ranges are scipy's."""
    std, share = 0.7, 0.2
    r = np.array([0.0, 0.5, 3.0, 12.0, 40.0])
    q = (r / std) ** 2
    mine = range_log_likelihood(q, std, share)
    theirs = np.log((1 - share) * stats.norm.pdf(r, 0, std)
                    + share * stats.norm.pdf(r, 0, OUTLIER_SCALE * std))  # fmt: skip
    np.testing.assert_allclose(mine - mine[0], theirs - theirs[0], rtol=1e-12, atol=1e-12)
    gauss = range_log_likelihood(q, std, 0.0)
    np.testing.assert_allclose(gauss - gauss[0], stats.norm.logpdf(r, 0, std)
                               - stats.norm.logpdf(0, 0, std), rtol=1e-12)  # fmt: skip


def test_a_team_beyond_three_moving_agents_is_refused_in_one_line():
    config = ScenarioConfig(epochs=5)
    spec = team_from_options(config, 5, anchors=0, topology="ring")  # five moving, no anchor
    team = generate_team(spec, config, 0, range(1))
    with pytest.raises(ConfigError, match="at most 3 moving agents"):
        make_estimator("pf").estimate(team)


def test_the_unicycle_fix_proposal_is_the_posterior_of_one_step_given_the_fix():
    """One step of one pose with a fix: the proposal's weighted particles and the motion
    model's own (bootstrap) particles weighted by the fix's density estimate the same
    posterior mean E[x_k | x_{k-1}, z] and the same evidence p(z | x_{k-1}) (the proposal's
    weight N(z; p', S) with its log-determinant, less log 2 pi), each within 5 of its Monte
    Carlo standard errors (200,000 draws each)."""
    M = 200_000
    rng = np.random.default_rng(7)
    x = np.broadcast_to(np.array([1.0, -2.0, 0.4]), (1, M, 3)).copy()
    odom, sd = np.array([[0.8, 0.1, 0.2]]), np.array([0.9, 0.5, 0.35])
    z, var = np.array([[1.9, -0.9]]), np.array([0.6**2])

    def weighted(ok):
        lw = np.zeros((1, M))
        out = unicycle_proposal(x, rng.standard_normal((1, M, 3)), odom, sd, z, var,
                                np.array([ok]), lw)  # fmt: skip
        if not ok:  # the fix's density at each bootstrap particle
            d2 = ((z[:, None] - out[..., :2]) ** 2).sum(-1)
            lw = -0.5 * d2 / var[0] - np.log(var[0])  # log N(z; p, var I) + log 2 pi
        w = np.exp(lw[0])
        mean = (w[:, None] * out[0]).sum(0) / w.sum()
        spread = np.sqrt((w[:, None] ** 2 * (out[0] - mean) ** 2).sum(0)) / w.sum()
        evidence, evidence_se = w.mean() / (2 * np.pi), w.std() / np.sqrt(M) / (2 * np.pi)
        return mean, spread, evidence, evidence_se

    m1, s1, e1, se1 = weighted(True)
    m0, s0, e0, se0 = weighted(False)
    assert np.all(np.abs(m1 - m0) < 5 * np.hypot(s1, s0))
    assert abs(e1 - e0) < 5 * np.hypot(se1, se0)


def test_the_move_leaves_the_filtering_distribution_invariant():
    """The Metropolis-Hastings move (pCN in the newest noise) must keep particles that
    follow its target where they are in distribution. One CV step of the pair from a fixed
    state with a precise range (0.1 m against ~0.25 m of one step's spread): particles
    drawn from the target by resampling 400,000 prior draws by their range likelihood, then
    moved ten times. The range's residual, the direction the likelihood acts on, keeps the
    target's mean (within 15 standard errors of 20,000 independent draws: the resampled,
    moved particles are correlated; measured 1.0) and spread (5%; measured 0.5%). A move
    that tempers its target (half the log-ratio) widens it by a third and fails."""
    from coopfg.baselines.pf import ParticleFilter, move, propagate

    from coopfg.simulation.motion import motion_model

    sc = generate(ScenarioConfig(epochs=3, truth_motion="cv"), 0, range(1))
    model = motion_model(sc, "cv")
    x0 = np.concatenate([sc.truth[0, 0, 0], sc.truth[0, 1, 0]])
    d = np.hypot(*(sc.truth[0, 1, 1, :2] - sc.truth[0, 0, 1, :2]))
    meas = {"fix": np.zeros((1, 2, 2)), "fix_ok": np.zeros((1, 2), bool),
            "fix_var": np.ones((1, 2)), "ranges": np.array([[d + 0.1]]),
            "rng_ok": np.ones((1, 1), bool), "range_std": np.array([[0.1]]),
            "links": np.asarray(sc.links, dtype=np.int64).reshape(-1, 2)}  # fmt: skip
    F, Q = sc.transitions()
    motion = ParticleFilter._motion(model, 1, F, Q, np.zeros((1, 2, 2, 2)) + 0.01 * np.eye(2),
                                    meas)  # fmt: skip
    rng = np.random.default_rng(3)
    big = 400_000
    e = rng.standard_normal((1, big, 8))
    start = np.broadcast_to(x0, (1, big, 8)).copy()
    x = propagate(start, e, model, 1, motion, meas, np.zeros((1, big)))
    from coopfg.baselines.pf import measurement_log_likelihood

    lw = measurement_log_likelihood(x, model, meas, 0.0)[0]
    w = np.exp(lw - lw.max())
    w /= w.sum()

    def residual(states):  # the range's residual, the direction its likelihood acts on
        return meas["ranges"][0, 0] - np.hypot(*(states[..., 4:6] - states[..., 0:2]).T)

    res = residual(x[0])
    target = (w * res).sum()
    target_sd = np.sqrt((w * (res - target) ** 2).sum())
    M, MOVES = 20_000, 10
    pick = rng.choice(big, size=M, p=w)
    X, eps = x[:, pick], e[:, pick]
    before = start[:, :M]
    for _ in range(MOVES):
        X, _ = move(X, before, eps, np.arange(M)[None], np.array([0]), model, 1, motion, meas,
                    0.0, rng.standard_normal((1, M, 8)), rng.random((1, M)))  # fmt: skip
        # the moved particles' noise, for the next move: recovered from their positions
        eps = eps.copy()
        L = motion["Lc"][0]
        for a in range(2):
            p = X[0, :, 4 * a: 4 * a + 2] - (start[0, :M, 4 * a: 4 * a + 4] @ F[1].T)[:, :2]
            eps[0, :, 4 * a: 4 * a + 2] = np.linalg.solve(L[a], p.T).T
    moved = residual(X[0])
    se = target_sd / np.sqrt(M)
    assert abs(moved.mean() - target) < 5 * 3 * se  # resampled, moved: correlated draws
    assert abs(moved.std() / target_sd - 1) < 0.05


@pytest.mark.parametrize("names", [("pf", "isam2", "ut-sci"), ("pf", "ut-sci")])
def test_summary_rates_every_row_against_the_better_causal_reference(tmp_path, names):
    """Issue #31's ``rmse_vs_best``: every row's RMSE over the better (by pooled RMSE) of
    ``pf`` and ``isam2``, ``pf`` alone where ``isam2`` did not run (500 particles: here the
    worse of the two, so the choice is tested)."""
    import pandas as pd

    from coopfg.cli import main

    assert main(["compare", "--runs", "4", "--epochs", "40", "--estimators", ",".join(names),
                 "--pf-particles", "500", "--no-progress", "--out", str(tmp_path)]) == 0
    s = pd.read_csv(tmp_path / "summary.csv").set_index("estimator")
    pooled = s.loc[[n for n in ("pf", "isam2") if n in names], "rmse_pooled"]
    best = pooled.idxmin()
    assert (s["best_reference"] == best).all()
    assert s.loc[best, "rmse_vs_best"] == 1.0
    # on simulated runs the paired ratio is that of the mean RMSEs over the same runs
    rows = [n for n in names if n != best]
    np.testing.assert_allclose(s.loc[rows, "rmse_vs_best"],
                               s.loc[rows, "rmse_mean"] / s.loc[best, "rmse_mean"], rtol=1e-12)
    if "isam2" in names and best == "isam2":
        np.testing.assert_allclose(s["rmse_vs_best"], s["rmse_vs_isam2"], rtol=1e-12)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_a_marginalized_anchor_without_ranges_is_the_kalman_filter(engine):
    """Without ranges every particle's Gaussian of the anchor A1 is the same Kalman filter
    (CV, linear: the central EKF is exact), whatever the particles of A2: its estimate and
    covariance equal the KF's (1e-9; measured 3e-12), with and without A2's fixes."""
    for a2_fixes in (False, True):
        team = _linear(True, a2_fixes)
        kf = make_estimator("central-ekf").estimate(team)
        pf = make_estimator("pf", FilterConfig(pf_particles=300, engine=engine)).estimate(team)
        np.testing.assert_allclose(pf.x[:, 0], kf.x[:, 0], atol=1e-9, rtol=0)
        np.testing.assert_allclose(pf.P[:, 0], kf.P[:, 0], atol=1e-9, rtol=0)


@pytest.mark.parametrize("share", [0.0, 0.2])
def test_the_anchors_range_update_is_the_moments_of_the_mixture_posterior(share):
    """One range between an anchor (CV, its state Gaussian, two anchors to exercise the
    cross-covariance) and a sampled agent, linearized at the anchor's mean: the closed
    form of :func:`coopfg.baselines.pf_anchors.range_update` against each component's
    Kalman update in the (I - K H) P form, the responsibilities from scipy's normal
    density and the mixture's mean and covariance; its log-weight against the mixture's
    predictive density (up to log 2 pi / 2)."""
    from coopfg.baselines import pf_anchors

    rng = np.random.default_rng(2)
    n, M, std, scale = 4, 5, 0.3, OUTLIER_SCALE
    A = rng.standard_normal((8, 8))
    P = A @ A.T / 8 + 0.1 * np.eye(8)
    X = np.zeros((1, M, 12))
    X[0, :, 0:4] = rng.normal(size=4)  # anchor 0
    X[0, :, 4:8] = rng.normal(size=4)  # anchor 1
    X[0, :, 8:10] = rng.normal(scale=5.0, size=(M, 2)) + 6.0  # agent 2's particles
    r = np.array([7.0])
    PA = np.broadcast_to(P, (1, M, 8, 8)).copy()
    Xu, PAu, lw = X.copy(), PA.copy(), np.zeros((1, M))
    pf_anchors.range_update(Xu, PAu, (0, 1), n, 0, 2, r, np.array([True]), np.array([std]),
                            np.array([share]), scale, lw)  # fmt: skip
    for i in range(M):
        mu = X[0, i, :8]
        d = X[0, i, 0:2] - X[0, i, 8:10]
        rho = np.linalg.norm(d)
        H = np.zeros(8)
        H[0:2] = d / rho
        parts = []
        for prior, var in ((1 - share, std**2), (share, (scale * std) ** 2)):
            S = H @ P @ H + var
            K = P @ H / S
            parts.append((prior * stats.norm.pdf(r[0] - rho, scale=np.sqrt(S)),
                          mu + K * (r[0] - rho), (np.eye(8) - np.outer(K, H)) @ P))
        total = sum(p[0] for p in parts)
        mean = sum(p[0] * p[1] for p in parts) / total
        cov = sum(p[0] * (p[2] + np.outer(p[1] - mean, p[1] - mean)) for p in parts) / total
        np.testing.assert_allclose(Xu[0, i, :8], mean, atol=1e-12)
        np.testing.assert_allclose(PAu[0, i], cov, atol=1e-12)
        assert lw[0, i] == pytest.approx(np.log(total) + 0.5 * np.log(2 * np.pi), abs=1e-10)
    np.testing.assert_array_equal(Xu[0, :, 8:], X[0, :, 8:])  # the sampled agent untouched


def test_on_the_default_scenario_it_is_within_a_few_percent_of_isam2():
    """Issue #31 point 1: on the default scenario (unicycle, path truth; A1 an anchor with
    0.5 m fixes every epoch, ranges of 5 m) the posterior mean is within a few percent of
    the causal MAP, and about as consistent: 10 runs of 200 epochs at 2000 particles,
    A2's pooled RMSE 1.008x iSAM2's (ANEES 2.37 against 2.30). Sampling the anchor too
    (its precise fixes resample the joint cloud) gave 1.17x and ANEES 7.8: held to 1.03x
    and within 15% of iSAM2's ANEES."""
    from coopfg.evaluation.metrics import nees
    from coopfg.simulation.motion import motion_model

    sc = generate(ScenarioConfig(epochs=200), 7, range(10))
    model = motion_model(sc, "unicycle")
    truth = model.truth(1)[:, 1:]

    def a2(name, **config):
        est = make_estimator(name, FilterConfig(motion="unicycle", **config)).estimate(sc)
        e = model.error(est.x[:, 1, 1:], truth)[..., :2]
        return (np.sqrt((e**2).sum(-1).mean()),
                nees(e, est.P[:, 1, 1:, :2, :2]).mean())  # fmt: skip

    rmse_pf, anees_pf = a2("pf", pf_particles=2000)
    rmse_isam2, anees_isam2 = a2("isam2")
    assert rmse_pf < 1.03 * rmse_isam2
    assert abs(anees_pf / anees_isam2 - 1.0) < 0.15
