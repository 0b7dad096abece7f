"""All estimators on the same runs with the truth from the CV model (so the model is right
and the PCRLB is a strict floor): consistency where it should hold, the reuse where it
should show, and every RMSE at or above the bound."""

import dataclasses

import numpy as np
import pytest

from coopfg.config import ScenarioConfig
from coopfg.estimator import available_estimators, make_estimator
from coopfg.metrics import anees_bounds, evaluate
from coopfg.pcrlb import pcrlb_position
from coopfg.scenario import generate

RUNS = 200
CV = ScenarioConfig(truth_motion="cv", epochs=100)


@pytest.fixture(scope="module")
def cv_runs():
    return generate(CV, 99, range(RUNS))


@pytest.fixture(scope="module")
def metrics(cv_runs):
    return {
        name: evaluate(make_estimator(name).estimate(cv_runs), cv_runs)
        for name in available_estimators()
    }


def _anees(m):
    return m.nees_pos_sum[1:].mean() / RUNS


def test_isam2_causal_is_consistent_within_tolerance(metrics):
    # Tolerance: +-10% of the ideal 2. With ranges the posterior is not Gaussian (the range
    # is nonlinear), and epochs are correlated, so the N*K bounds [1.98, 2.02] are too strict.
    lo, hi = anees_bounds(2, RUNS * 100)
    assert lo < 2 < hi
    assert abs(_anees(metrics["isam2"]) / 2 - 1) < 0.10


def test_central_ekf_is_consistent_with_ranges_too(metrics):
    assert abs(_anees(metrics["central-ekf"]) / 2 - 1) < 0.10


def test_naive_ut_kf_shows_information_reuse(metrics):
    lo, hi = anees_bounds(2, RUNS * 100)
    assert _anees(metrics["naive-ut-kf"]) > hi
    assert _anees(metrics["naive-ut-kf"]) > 5 * _anees(metrics["ut-sci"])


def test_every_rmse_is_at_or_above_the_pcrlb(cv_runs, metrics):
    """The bound is on the expected squared error; the runs' mean squared error estimates it
    with a standard error, so 'at or above' is tested at 3 standard errors."""
    for name, m in metrics.items():
        bound = pcrlb_position(cv_runs, smoothed=name == "isam2-smoother")[:, 1:].mean()
        mse = m.rmse**2
        se = mse.std(ddof=1) / np.sqrt(mse.size)
        assert mse.mean() >= bound - 3 * se, f"{name}: MSE {mse.mean():.3f} < PCRLB {bound:.3f}"
    # the centralized optimum sits at the bound: the bound is tight, not vacuous
    iso = metrics["isam2"].rmse ** 2
    assert iso.mean() < 1.05 * pcrlb_position(cv_runs)[:, 1:].mean()


def test_smoother_beats_causal_and_centralized_beats_decentralized(metrics):
    rmse = {n: m.rmse.mean() for n, m in metrics.items()}
    assert rmse["isam2-smoother"] < rmse["isam2"]
    assert rmse["isam2"] <= rmse["ut-sci"] < rmse["a2-only"]


@pytest.fixture(scope="module")
def linear_runs():
    sc = generate(ScenarioConfig(truth_motion="cv", epochs=150), 5, range(300))
    return dataclasses.replace(sc, range_mask=np.zeros_like(sc.range_mask))


def test_central_ekf_is_consistent_on_the_linear_problem(linear_runs):
    m = evaluate(make_estimator("central-ekf").estimate(linear_runs), linear_runs)
    per_epoch = m.nees_pos_sum[1:] / 300
    lo, hi = anees_bounds(2, 300)
    assert np.mean((per_epoch >= lo) & (per_epoch <= hi)) >= 0.85
    assert abs(per_epoch.mean() / 2 - 1) < 0.03


def test_pcrlb_is_the_kalman_covariance_on_the_linear_problem(linear_runs):
    # Linear Gaussian: the Kalman filter attains the bound, P_k = J_k^-1 exactly.
    est = make_estimator("central-ekf").estimate(linear_runs)
    bound = pcrlb_position(linear_runs)
    np.testing.assert_allclose(np.trace(est.P[..., :2, :2], axis1=-2, axis2=-1), bound, rtol=1e-8)


def test_smoothing_bound_is_the_smoother_covariance_on_the_linear_problem(linear_runs):
    # Linear Gaussian: the batch optimum (GTSAM marginals) attains the smoothing bound that
    # the RTS recursion computes.
    sc = linear_runs.subset(slice(0, 4))
    est = make_estimator("isam2-smoother").estimate(sc)
    bound = pcrlb_position(sc, smoothed=True)
    np.testing.assert_allclose(np.trace(est.P[..., :2, :2], axis1=-2, axis2=-1), bound, rtol=1e-6)
