"""The scaled unscented transform against closed forms and against filterpy."""

import numpy as np
import pytest
from conftest import random_spd
from filterpy.kalman import MerweScaledSigmaPoints
from filterpy.kalman import unscented_transform as fp_unscented_transform

from coopfg.estimators.unscented import (
    SigmaWeights,
    augmented_prior,
    clipped_cholesky,
    psd_sqrt,
    range_pseudo_measurement,
    range_to_position,
    unscented_transform,
)

PARAMS = [(1.0, 2.0, 0.0), (0.5, 2.0, 1.0), (1e-3, 2.0, 0.0), (1.0, 0.0, -2.0)]


@pytest.mark.parametrize("alpha,beta,kappa", PARAMS, ids=lambda p: str(p))
def test_linear_map_is_exact(rng, alpha, beta, kappa):
    n, m, B = 5, 3, 20
    mean = rng.normal(0, 10, (B, n))
    cov = np.stack([random_spd(rng, n, 2.0) for _ in range(B)])
    A = rng.standard_normal((m, n))
    b = rng.standard_normal(m)
    y, Py = unscented_transform(
        mean, cov, lambda s: s @ A.T + b, SigmaWeights(n, alpha, beta, kappa)
    )
    np.testing.assert_allclose(y, mean @ A.T + b, atol=1e-9 * (1 + 1 / alpha**2))
    np.testing.assert_allclose(Py, A @ cov @ A.T, rtol=1e-7, atol=1e-7)


def _filterpy_range_ut(m, C, alpha, beta, kappa):
    pts = MerweScaledSigmaPoints(5, alpha=alpha, beta=beta, kappa=kappa)
    sig = pts.sigma_points(m, C)
    Y = range_to_position(sig[None])[0]
    return fp_unscented_transform(Y, pts.Wm, pts.Wc)


@pytest.mark.parametrize("alpha,beta,kappa", PARAMS[:2] + PARAMS[3:], ids=lambda p: str(p))
def test_range_map_equals_filterpy(rng, alpha, beta, kappa):
    B = 50
    p1 = rng.uniform(0, 200, (B, 2))
    p2 = rng.uniform(0, 200, (B, 2))
    P1 = np.stack([random_spd(rng, 2, 0.5) for _ in range(B)])
    P2 = np.stack([random_spd(rng, 2, 20.0) for _ in range(B)])
    r = np.linalg.norm(p1 - p2, axis=1) + rng.normal(0, 5, B)
    var_r = rng.uniform(1, 30, B)
    y, Py = range_pseudo_measurement(p1, P1, p2, P2, r, var_r, SigmaWeights(5, alpha, beta, kappa))
    for b in range(B):
        m = np.concatenate([p1[b], p2[b], [r[b]]])
        C = np.zeros((5, 5))
        C[:2, :2], C[2:4, 2:4], C[4, 4] = P1[b], P2[b], var_r[b]
        y_ref, P_ref = _filterpy_range_ut(m, C, alpha, beta, kappa)
        np.testing.assert_allclose(y[b], y_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Py[b], P_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(P_ref).max()))


def test_pseudo_measurement_lies_on_the_ray_for_a_certain_prior():
    # With (almost) no uncertainty, y* is A1 + r * unit(A2 - A1) and P* is the range variance
    # along the ray.
    p1 = np.array([[10.0, 20.0]])
    p2 = np.array([[40.0, 60.0]])
    tiny = 1e-10 * np.eye(2)[None]
    y, Py = range_pseudo_measurement(
        p1, tiny, p2, tiny, np.array([45.0]), np.array([4.0]), SigmaWeights(5, 1.0, 2.0, 0.0)
    )
    u = np.array([0.6, 0.8])
    np.testing.assert_allclose(y[0], p1[0] + 45.0 * u, atol=1e-6)
    np.testing.assert_allclose(Py[0], 4.0 * np.outer(u, u), atol=1e-6)


@pytest.mark.parametrize("gap", [0.0, 1e-15, 1e-10, 1e-6], ids=lambda g: f"gap={g:g}")
def test_coincident_agents_give_finite_output(gap):
    p1 = np.array([[50.0, 50.0]])
    p2 = p1 + gap
    for cov in (np.eye(2)[None] * 4.0, np.zeros((1, 2, 2))):
        y, Py = range_pseudo_measurement(
            p1, cov, p2, cov, np.array([3.0]), np.array([25.0]), SigmaWeights(5, 1.0, 2.0, 0.0)
        )
        assert np.all(np.isfinite(y)) and np.all(np.isfinite(Py))
        assert np.linalg.eigvalsh(Py[0]).min() >= -1e-9


def test_coincident_sigma_point_takes_the_mean_direction():
    # Sigma point 1 has A2 exactly on A1; the mean (point 0) has A2 along +y.
    s = np.zeros((1, 3, 5))
    s[0, 0] = [0, 0, 0, 1, 2.0]
    s[0, 1] = [1, 1, 1, 1, 2.0]
    s[0, 2] = [0, 0, 3, 0, 2.0]
    out = range_to_position(s)
    np.testing.assert_allclose(out[0], [[0, 2], [1, 3], [2, 0]])


# --- the UT against Monte Carlo, and its square root ------------------------------------


def _ut_and_mc(separation, prior_std, rng, samples=400_000):
    """UT and Monte Carlo mean and covariance of the paper's ray map T for A1 at the origin
    (std 0.5 m), A2's prior at (separation, 0) with std ``prior_std``, range std 5 m."""
    m, C = augmented_prior(
        np.zeros((1, 2)), 0.25 * np.eye(2)[None], np.array([[separation, 0.0]]),
        prior_std**2 * np.eye(2)[None], np.array([separation]), np.array([25.0]),
    )  # fmt: skip
    y, Py = unscented_transform(m, C, range_to_position, SigmaWeights(5, 1.0, 2.0, 0.0))
    Y = range_to_position(rng.multivariate_normal(m[0], C[0], samples)[None])[0]
    return y[0], Py[0], Y.mean(axis=0), np.cov(Y.T)


def test_ut_of_the_ray_map_agrees_with_monte_carlo_at_large_separation(rng):
    # 40 m apart, prior std 3 m: the map is nearly linear over the prior
    y, Py, y_mc, P_mc = _ut_and_mc(40.0, 3.0, rng)
    np.testing.assert_allclose(y, y_mc, atol=0.05)
    assert np.linalg.norm(Py - P_mc) / np.linalg.norm(P_mc) < 0.03


def test_ut_of_the_ray_map_fails_when_separation_is_near_the_prior_std(rng):
    # Documented failure: 3 m apart with a 3 m prior the direction is barely known, the map
    # folds over A1, and the 11 sigma points misplace the mean and get the covariance badly
    # wrong (measured: tangential variance 1.5 against 13.4 m^2 by Monte Carlo).
    y, Py, y_mc, P_mc = _ut_and_mc(3.0, 3.0, rng)
    assert np.linalg.norm(Py - P_mc) / np.linalg.norm(P_mc) > 0.5
    assert Py[1, 1] < 0.5 * P_mc[1, 1]
    assert abs(y[0] - y_mc[0]) > 0.2


def test_psd_sqrt_falls_back_matrix_by_matrix(rng):
    good = np.stack([random_spd(rng, 5) for _ in range(4)])
    good = 0.5 * (good + np.swapaxes(good, -1, -2))
    singular = good[0].copy()
    singular[:, 2] = singular[2, :] = 0.0  # one zero variance: Cholesky fails
    batch = np.concatenate([good[:2], singular[None], good[2:]])
    L = psd_sqrt(batch)
    # the healthy matrices keep their own Cholesky factor: batch invariance
    np.testing.assert_array_equal(L[[0, 1, 3, 4]], np.linalg.cholesky(good))
    np.testing.assert_allclose(L[2] @ L[2].T, singular, atol=1e-12)
    assert np.allclose(L[2], np.tril(L[2]))
    np.testing.assert_allclose(clipped_cholesky(good), np.linalg.cholesky(good), atol=1e-12)


def test_ut_pseudo_measurement_is_batch_invariant_with_a_degenerate_run(rng):
    B = 6
    p1, p2 = rng.normal(0, 10, (B, 2)), rng.normal(30, 10, (B, 2))
    P1 = np.stack([random_spd(rng, 2) for _ in range(B)])
    P2 = np.stack([random_spd(rng, 2, scale=4.0) for _ in range(B)])
    P1[3] = 0.0  # A1 exactly known in run 3
    r, var_r = rng.uniform(20, 40, B), np.full(B, 25.0)
    w = SigmaWeights(5, 1.0, 2.0, 0.0)
    y, Py = range_pseudo_measurement(p1, P1, p2, P2, r, var_r, w)
    for b in range(B):
        s = slice(b, b + 1)
        yb, Pb = range_pseudo_measurement(p1[s], P1[s], p2[s], P2[s], r[s], var_r[s], w)
        np.testing.assert_array_equal(y[b], yb[0])
        np.testing.assert_array_equal(Py[b], Pb[0])
