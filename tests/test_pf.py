"""``pf``, the particle filter reference (:mod:`coopfg.baselines.pf`): its compiled epoch
against its numpy path on the same draws, its posterior mean against the Kalman filter on a
linear-Gaussian case within the Monte Carlo error of its particle count, its range
likelihood against scipy's mixture density, and its limit on the team."""

import dataclasses

import numpy as np
import pytest
from coopfg.baselines.pf import OUTLIER_SCALE, range_log_likelihood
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


def test_on_a_linear_gaussian_case_it_is_the_kalman_filter_within_its_monte_carlo_error():
    """No ranges and no fixes of A1: both agents' CV models are linear and Gaussian, and the
    central EKF is the exact Kalman filter. A weighted mean of M particles is off the
    posterior mean by sigma / sqrt(ESS); A2's fixes (std 3 m against a prior of ~9 m) keep
    the ESS above ~2% of M (measured), so sigma / sqrt(0.02 M) = 0.05 sigma at M = 20000:
    the root mean square of (pf - kf) / sigma over every state, epoch and run is held to 4x
    that, 0.2 (measured 0.085), and the mean variance ratio to 10% (measured 0.974)."""
    sc = generate(ScenarioConfig(epochs=60, truth_motion="cv"), 0, range(4))
    fix_mask = sc.fix_mask.copy()
    fix_mask[:, 0] = False
    linear = dataclasses.replace(sc, range_mask=np.zeros_like(sc.range_mask), fix_mask=fix_mask)
    kf = make_estimator("central-ekf").estimate(linear)
    pf = make_estimator("pf", FilterConfig(pf_particles=20000)).estimate(linear)
    var = np.diagonal(kf.P[:, :, 1:], axis1=-2, axis2=-1)
    z = (pf.x - kf.x)[:, :, 1:] / np.sqrt(var)
    assert np.sqrt((z**2).mean()) < 0.2
    ratio = np.diagonal(pf.P[:, :, 1:], axis1=-2, axis2=-1) / var
    assert abs(ratio.mean() - 1.0) < 0.1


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
    spec = team_from_options(config, 5, topology="ring")  # one anchor, four moving others
    team = generate_team(spec, config, 0, range(1))
    with pytest.raises(ConfigError, match="at most 3 moving agents"):
        make_estimator("pf").estimate(team)
