"""Kalman (Joseph), CI and SCI fusion against independent formulas and a statistical property."""

import numpy as np
import pytest
from conftest import dominant_observed_dependence, random_spd
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from coopfg.estimators.fusion import (
    OMEGA_FLOOR,
    ci_update,
    kf_update,
    optimal_omega,
    sci_logdet,
    sci_update,
)
from coopfg.simulation.models import H_POS, ConstantVelocity

H = H_POS


def _case(rng, B=1, n=4, m=2):
    x = rng.normal(0, 10, (B, n))
    y = rng.normal(0, 10, (B, m))
    Pd = np.stack([random_spd(rng, n, 3.0) for _ in range(B)])
    Pi = np.stack([random_spd(rng, n, 2.0) for _ in range(B)])
    Rd = np.stack([random_spd(rng, m, 4.0) for _ in range(B)])
    Ri = np.stack([random_spd(rng, m, 1.0) for _ in range(B)])
    return x, y, Pd, Pi, Rd, Ri


def test_sci_with_no_dependent_parts_is_the_kalman_update(rng):
    x, y, _, Pi, _, Ri = _case(rng, B=10)
    zero4, zero2 = np.zeros_like(Pi), np.zeros_like(Ri)
    fused = sci_update(x, zero4, Pi, y, zero2, Ri, H)
    for b in range(10):
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.x, kf.P, kf.R, kf.H = x[b].copy(), Pi[b].copy(), Ri[b].copy(), H.copy()
        kf.update(y[b])
        np.testing.assert_allclose(fused.x[b], kf.x, atol=1e-10)
        np.testing.assert_allclose(fused.P[b], kf.P, atol=1e-10)
    # the independent part is the whole covariance, and nothing became dependent
    np.testing.assert_allclose(fused.Pi, fused.P, atol=1e-10)
    np.testing.assert_allclose(fused.Pd, 0.0, atol=1e-10)


def _ci_information_form(x, P, y, R, w):
    """CI of a partial observation in information form (Julier & Uhlmann 1997)."""
    Pinv = w * np.linalg.inv(P) + (1 - w) * H.T @ np.linalg.inv(R) @ H
    Pf = np.linalg.inv(Pinv)
    xf = Pf @ (w * np.linalg.inv(P) @ x + (1 - w) * H.T @ np.linalg.inv(R) @ y)
    return xf, Pf


def test_sci_with_no_independent_parts_is_ci(rng):
    x, y, Pd, _, Rd, _ = _case(rng, B=10)
    fused = ci_update(x, Pd, y, Rd, H)
    for b in range(10):
        w = fused.omega[b]
        xf, Pf = _ci_information_form(x[b], Pd[b], y[b], Rd[b], w)
        np.testing.assert_allclose(fused.x[b], xf, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fused.P[b], Pf, rtol=1e-9, atol=1e-9)

        # the weight minimises det of the information-form CI as found by scipy (independent search)
        def ci_logdet(w, b=b):
            return np.linalg.slogdet(_ci_information_form(x[b], Pd[b], y[b], Rd[b], w)[1])[1]

        res = minimize_scalar(
            ci_logdet,
            bounds=(1e-9, 1 - 1e-9),
            method="bounded",
            options={"xatol": 1e-10},
        )
        assert np.linalg.slogdet(fused.P[b])[1] <= res.fun + 1e-8


def test_chosen_omega_minimises_det_against_a_dense_grid(rng):
    x, y, Pd, Pi, Rd, Ri = _case(rng, B=25)
    w = optimal_omega(Pd, Pi, Rd, Ri, H)
    grid = np.linspace(1e-4, 1 - 1e-4, 20001)
    for b in range(25):
        on_grid = sci_logdet(
            grid, *(np.repeat(a[b : b + 1], grid.size, 0) for a in (Pd, Pi, Rd, Ri)), H
        )
        best = sci_logdet(
            w[b : b + 1], Pd[b : b + 1], Pi[b : b + 1], Rd[b : b + 1], Ri[b : b + 1], H
        )[0]
        assert best <= on_grid.min() + 1e-9
        assert abs(w[b] - grid[on_grid.argmin()]) < 1e-3


def test_first_update_with_no_dependent_prior_takes_omega_to_zero(rng):
    # Paper: at t = 0, P_d = 0, so the first update has w -> 0.
    x, y, _, Pi, Rd, _ = _case(rng, B=5)
    w = optimal_omega(np.zeros_like(Pi), Pi, Rd, np.zeros_like(Rd), H)
    assert np.all(w < 1e-6)


def test_the_weight_stays_at_the_floor_where_its_root_would_amplify_rounding(rng):
    """Near omega = 0, Pa = Pd / omega + Pi is huge along Pd and the update cancels it
    again, so Pd's rounding comes back multiplied by ~1 / omega (fusion's docstring).
    sci_update keeps omega at OMEGA_FLOOR where the root lies below it and Pd != 0: the
    minimiser on [floor, 1) (a grid of determinants), a rounding-level change of Pd moves
    P by < 1e-9 relative there against > 1e-4 at the root, and the posterior's Pd stays
    positive semi-definite (at the root it does not). With Pd = 0 the root is kept."""
    x, y, Pd, Pi, Rd, Ri = dominant_observed_dependence()
    root = optimal_omega(Pd, Pi, Rd, Ri, H)
    assert root[0] < 1e-6
    fused = sci_update(x, Pd, Pi, y, Rd, Ri, H)
    assert fused.omega[0] == OMEGA_FLOOR
    grid = np.linspace(OMEGA_FLOOR, 1 - 1e-4, 4001)
    many = [np.repeat(a, grid.size, axis=0) for a in (Pd, Pi, Rd, Ri)]
    values = sci_logdet(grid, *many, H)
    assert values[0] <= values.min() + 1e-12
    S = rng.standard_normal((4, 4))
    Pd_rounded = Pd + 1e-16 * np.abs(Pd).max() * (S + S.T)[None]

    def moved(omega):
        a = sci_update(x, Pd, Pi, y, Rd, Ri, H, omega=omega)
        b = sci_update(x, Pd_rounded, Pi, y, Rd, Ri, H, omega=omega)
        L = np.linalg.inv(np.linalg.cholesky(a.Pi[0]))
        return np.abs(a.P - b.P).max() / np.abs(a.P).max(), np.linalg.eigvalsh(L @ a.Pd[0] @ L.T)

    at_floor, at_root = moved(fused.omega), moved(root)
    assert at_floor[0] < 1e-9 and at_root[0] > 1e-4
    assert at_floor[1].min() > -1e-10 and at_root[1].min() < -1e-8
    no_dependence = sci_update(x, np.zeros_like(Pd), Pi, y, Rd, Ri, H)
    np.testing.assert_array_equal(no_dependence.omega,
                                  optimal_omega(np.zeros_like(Pd), Pi, Rd, Ri, H))  # fmt: skip
    assert no_dependence.omega[0] < 1e-6


def _true_fused_cov(K, Pd, Pi, Rd, Ri, C):
    """Covariance of (I-KH) e1 + K e2 when cov(a, c) = C for e1 = a + b, e2 = c + d."""
    A = np.eye(4) - K @ H
    return A @ (Pd + Pi) @ A.T + K @ (Rd + Ri) @ K.T + A @ C @ K.T + K @ C.T @ A.T


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    rho=st.floats(0.0, 1.0),
    dep_scale=st.floats(1e-3, 1e3),
    ind_scale=st.floats(1e-3, 1e3),
    use_split=st.booleans(),
)
def test_sci_and_ci_bound_the_true_error_covariance(seed, rho, dep_scale, ind_scale, use_split):
    """For any cross-correlation within the split assumptions, P_fused >= true covariance."""
    rng = np.random.default_rng(seed)
    Pd = random_spd(rng, 4, dep_scale, cond=1e3)
    Rd = random_spd(rng, 2, dep_scale, cond=1e3)
    Pi = random_spd(rng, 4, ind_scale, cond=1e3) if use_split else np.zeros((4, 4))
    Ri = random_spd(rng, 2, ind_scale, cond=1e3) if use_split else np.zeros((2, 2))
    M = rng.standard_normal((4, 2))
    M *= rho / np.linalg.norm(M, 2)  # spectral norm <= 1: a valid joint covariance of (a, c)
    C = np.linalg.cholesky(Pd) @ M @ np.linalg.cholesky(Rd).T
    x = np.zeros((1, 4))
    y = np.zeros((1, 2))
    fused = sci_update(x, Pd[None], Pi[None], y, Rd[None], Ri[None], H)
    Pa = Pd / fused.omega[0] + Pi
    Pb = Rd / (1 - fused.omega[0]) + Ri
    K = Pa @ H.T @ np.linalg.inv(H @ Pa @ H.T + Pb)
    excess = fused.P[0] - _true_fused_cov(K, Pd, Pi, Rd, Ri, C)
    scale = np.abs(fused.P[0]).max()
    assert np.linalg.eigvalsh(0.5 * (excess + excess.T)).min() >= -1e-9 * scale


def test_joseph_update_keeps_covariance_symmetric_psd_over_10k_updates(rng):
    chains, steps = 100, 100
    model = ConstantVelocity(1.0, 0.05)
    x = np.zeros((chains, 4))
    P = np.stack([random_spd(rng, 4, 10.0, cond=1e6) for _ in range(chains)])
    worst = np.inf
    for _ in range(steps):
        x, P = model.predict(x, P)
        R = np.stack(
            [random_spd(rng, 2, 10 ** rng.uniform(-8, 3), cond=1e4) for _ in range(chains)]
        )
        x, P, _ = kf_update(x, P, rng.normal(0, 5, (chains, 2)), R, H)
        assert np.array_equal(P, np.swapaxes(P, -1, -2))
        eig = np.linalg.eigvalsh(P)
        worst = min(worst, (eig[:, 0] / eig[:, -1]).min())
    assert worst >= -1e-12


@pytest.mark.parametrize("prior", ["split", "all_independent"])
def test_fused_split_stays_psd(rng, prior):
    x, y, Pd, Pi, Rd, Ri = _case(rng, B=20)
    if prior == "all_independent":
        Pd = np.zeros_like(Pd)
    fused = sci_update(x, Pd, Pi, y, Rd, np.zeros_like(Ri), H)
    assert np.linalg.eigvalsh(fused.Pd).min() >= -1e-9
    assert np.linalg.eigvalsh(fused.Pi).min() >= -1e-9


@pytest.mark.parametrize("case", ["split", "ci", "no_dependent_prior", "independent_obs_part"])
def test_fast_omega_objective_equals_the_determinants(rng, case):
    from coopfg.estimators.fusion import SCIObjective

    x, y, Pd, Pi, Rd, Ri = _case(rng, B=30)
    if case == "ci":
        Pi, Ri = np.zeros_like(Pi), np.zeros_like(Ri)
    elif case == "no_dependent_prior":
        Pd, Ri = np.zeros_like(Pd), np.zeros_like(Ri)
    elif case == "split":
        Ri = np.zeros_like(Ri)
    objective = SCIObjective(Pd, Pi, Rd, Ri, H)
    assert objective.fast
    for w in (1e-6, 0.1, 0.5, 0.93, 1 - 1e-6):
        ww = np.full(30, w)
        np.testing.assert_allclose(
            objective(ww), sci_logdet(ww, Pd, Pi, Rd, Ri, H), rtol=1e-9, atol=1e-9
        )


def test_sci_equals_its_information_form(rng):
    # P^-1 = Pa^-1 + H' Pb^-1 H, x = P (Pa^-1 x + H' Pb^-1 y), Pa = Pd/w + Pi, Pb = Rd/(1-w) + Ri
    x, y, Pd, Pi, Rd, Ri = _case(rng, B=8)
    fused = sci_update(x, Pd, Pi, y, Rd, Ri, H)
    for b in range(8):
        w = fused.omega[b]
        Pa_inv = np.linalg.inv(Pd[b] / w + Pi[b])
        Pb_inv = np.linalg.inv(Rd[b] / (1 - w) + Ri[b])
        P = np.linalg.inv(Pa_inv + H.T @ Pb_inv @ H)
        np.testing.assert_allclose(fused.P[b], P, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fused.x[b], P @ (Pa_inv @ x[b] + H.T @ Pb_inv @ y[b]),
                                   rtol=1e-9, atol=1e-9)  # fmt: skip


@pytest.mark.parametrize("n,m", [(3, 2), (4, 1), (3, 1)])
def test_general_omega_derivative_and_per_run_observations(rng, n, m):
    # the general derivative (any shape) against central differences of log det P, and a
    # per-run H (B, m, n) against the same H shared
    from coopfg.estimators.fusion import sci_logdet_derivative

    x, y, Pd, Pi, Rd, Ri = _case(rng, B=6, n=n, m=m)
    Hs = rng.normal(size=(m, n))
    w = rng.uniform(0.05, 0.95, 6)
    h = 1e-6
    numeric = (sci_logdet(w + h, Pd, Pi, Rd, Ri, Hs) - sci_logdet(w - h, Pd, Pi, Rd, Ri, Hs)) / (
        2 * h
    )
    np.testing.assert_allclose(sci_logdet_derivative(w, Pd, Pi, Rd, Ri, Hs), numeric, rtol=1e-5)
    shared = sci_update(x, Pd, Pi, y, Rd, Ri, Hs)
    per_run = sci_update(x, Pd, Pi, y, Rd, Ri, np.broadcast_to(Hs, (6, m, n)).copy())
    np.testing.assert_allclose(per_run.x, shared.x, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(per_run.P, shared.P, rtol=1e-10, atol=1e-10)
    # and the weight is the minimum on a dense grid
    grid = np.linspace(1e-4, 1 - 1e-4, 2001)
    for b in range(6):
        args = [np.repeat(a[b : b + 1], grid.size, axis=0) for a in (Pd, Pi, Rd, Ri)]
        best = grid[np.argmin(sci_logdet(grid, *args, Hs))]
        assert abs(shared.omega[b] - best) < 1e-3
