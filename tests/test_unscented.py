"""The scaled unscented transform against closed forms and against filterpy."""

import numpy as np
import pytest
from conftest import random_spd
from filterpy.kalman import MerweScaledSigmaPoints
from filterpy.kalman import unscented_transform as fp_unscented_transform

from coopfg.unscented import (
    SigmaWeights,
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
