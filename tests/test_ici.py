"""Inverse covariance intersection (``coopfg.estimators.fusion.ici_update``, ``ut-ici``)
against independent computations: the paper's full-state form, the information form of
the determinant, a brute-force search of the weight, the exact error covariance under
common information, and the Kalman filter where the inputs are independent."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import others_verdict, random_spd

from coopfg.config import ScenarioConfig
from coopfg.estimators.fusion import ici_information, ici_logdet, ici_update
from coopfg.estimators.registry import make_estimator
from coopfg.simulation.team import generate_team, team_from_options


def _case(rng, n=4, m=2):
    P = random_spd(rng, n, 2.0)[None]
    R = random_spd(rng, m, 1.0)[None] * rng.uniform(0.05, 5.0)
    H = np.zeros((m, n))
    H[:, :m] = np.eye(m)
    return P, R, H


def test_with_the_whole_state_observed_it_is_the_papers_form(rng):
    P, R, _ = _case(rng, 4, 4)
    for w in (0.0, 0.3, 0.8, 1.0):
        info = ici_information(np.array([w]), P, R, np.eye(4))[0][0]
        gamma = w * P[0] + (1 - w) * R[0]
        paper = np.linalg.inv(P[0]) + np.linalg.inv(R[0]) - np.linalg.inv(gamma)
        np.testing.assert_allclose(info, paper, rtol=1e-10, atol=1e-12)
    # and the estimate is the paper's x = K x_a + L x_b, K + L = I
    x, y = rng.standard_normal((1, 4)), rng.standard_normal((1, 4))
    w = np.array([0.4])
    fused = ici_update(x, P, y, R, np.eye(4), omega=w)
    gamma = w[0] * P[0] + (1 - w[0]) * R[0]
    C = np.linalg.inv(np.linalg.inv(P[0]) + np.linalg.inv(R[0]) - np.linalg.inv(gamma))
    K = C @ (np.linalg.inv(P[0]) - w[0] * np.linalg.inv(gamma))
    L = C @ (np.linalg.inv(R[0]) - (1 - w[0]) * np.linalg.inv(gamma))
    np.testing.assert_allclose(fused.x[0], K @ x[0] + L @ y[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fused.P[0], C, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("m", [1, 2])
def test_the_determinant_in_the_observations_space_is_the_information_forms(rng, m):
    P, R, H = _case(rng, 4, m)
    w = np.linspace(0.0, 1.0, 11)
    Pb, Rb = np.repeat(P, 11, 0), np.repeat(R, 11, 0)
    sign, val = np.linalg.slogdet(ici_information(w, Pb, Rb, H)[0])
    ours = ici_logdet(w, Pb, Rb, H)
    ok = sign > 0
    np.testing.assert_allclose(ours[ok], -val[ok], rtol=0, atol=1e-9)


def test_the_weight_is_the_brute_force_minimum_of_det_c(rng):
    for _ in range(20):
        P, R, H = _case(rng)
        R = R * rng.uniform(0.05, 20.0)
        fused = ici_update(np.zeros((1, 4)), P, np.zeros((1, 2)), R, H)
        grid = np.linspace(0.0, 1.0, 100_001)
        f = ici_logdet(grid, np.repeat(P, grid.size, 0), np.repeat(R, grid.size, 0), H)
        best = grid[np.argmin(f)]
        assert abs(fused.omega[0] - best) < 2e-5 or \
            ici_logdet(fused.omega, P, R, H)[0] <= f.min() + 1e-12  # fmt: skip
        assert np.linalg.slogdet(fused.P)[1][0] <= f.min() + 1e-9


def test_the_slope_is_the_objectives_derivative(rng):
    """ici_slope against central differences of the objective, and the refined weight
    against the root of those differences (scipy's brentq; a minimiser of the objective
    itself resolves w only to ~1e-8, the objective being flat to round-off there) where
    the minimum is interior: the slope's root, not the finest grid point (which a
    round-off can move a step)."""
    from scipy.optimize import brentq

    from coopfg.estimators.fusion import _ici_shrink, ici_slope

    checked = 0
    for _ in range(80):
        P, R, H = _case(rng)
        R = R * rng.uniform(0.05, 20.0)
        A = H @ P @ H.T
        w = rng.uniform(0.05, 0.95, 1)
        h = 1e-6
        fd = (_ici_shrink(w + h, A, R) - _ici_shrink(w - h, A, R)) / (2 * h)
        np.testing.assert_allclose(ici_slope(w, A, R), fd, rtol=1e-5, atol=1e-7)
        fused = ici_update(np.zeros((1, 4)), P, np.zeros((1, 2)), R, H)

        def central(v, h=1e-5, A=A, R=R):
            return float(_ici_shrink(np.array([v + h]), A, R)[0]
                         - _ici_shrink(np.array([v - h]), A, R)[0]) / (2 * h)  # fmt: skip

        lo, hi = 1e-3, 1 - 1e-3
        if central(lo) < 0 < central(hi):
            root = brentq(central, lo, hi, xtol=1e-14)
            assert abs(fused.omega[0] - root) < 1e-8
            checked += 1
    assert checked >= 10


def _common_information(rng, n=4, m=2):
    """A prior and an observation of H x that share the information of one observation
    z_c = H x + e_c (cov G), each also holding its own: C_A^-1 = Y_A + H' G^-1 H,
    R^-1 = Rb^-1 + G^-1, cov(e_A, e_y) = C_A H' G^-1 R."""
    H = np.zeros((m, n))
    H[:, :m] = np.eye(m)
    Y_A = np.linalg.inv(random_spd(rng, n, 3.0))
    G = random_spd(rng, m, rng.uniform(0.2, 5.0))
    Rb = random_spd(rng, m, rng.uniform(0.2, 5.0))
    C_A = np.linalg.inv(Y_A + H.T @ np.linalg.inv(G) @ H)
    R = np.linalg.inv(np.linalg.inv(Rb) + np.linalg.inv(G))
    X = C_A @ H.T @ np.linalg.inv(G) @ R
    return C_A, R, H, X


def _actual(K, H, C_A, R, X):
    """The error covariance of x_A + K (y - H x_A) given the inputs' joint covariance."""
    A = np.eye(C_A.shape[0]) - K @ H
    return A @ C_A @ A.T + K @ R @ K.T + A @ X @ K.T + K @ X.T @ A.T


def test_under_common_information_the_fusion_bounds_its_error_for_every_weight(rng):
    worst = np.inf
    for _ in range(200):
        C_A, R, H, X = _common_information(rng)
        for w in np.linspace(0.0, 1.0, 21):
            f = ici_update(np.zeros((1, 4)), C_A[None], np.zeros((1, 2)), R[None], H,
                           omega=np.array([w]))  # fmt: skip
            gap = np.linalg.eigvalsh(f.P[0] - _actual(f.K[0], H, C_A, R, X)).min()
            worst = min(worst, gap / np.abs(f.P[0]).max())
    assert worst > -1e-9, worst


def test_where_the_inputs_are_independent_it_is_never_tighter_than_the_kalman_filter(rng):
    # the Kalman update is the best there: ICI at its weight stays at or above it and
    # still bounds its own error (no cross-covariance)
    for _ in range(100):
        P, R, H = _case(rng)
        f = ici_update(np.zeros((1, 4)), P, np.zeros((1, 2)), R, H)
        kf = np.linalg.inv(np.linalg.inv(P[0]) + H.T @ np.linalg.inv(R[0]) @ H)
        assert np.linalg.eigvalsh(f.P[0] - kf).min() > -1e-9
        gap = f.P[0] - _actual(f.K[0], H, P[0], R[0], np.zeros((4, 2)))
        assert np.linalg.eigvalsh(gap).min() > -1e-9 * np.abs(f.P[0]).max()
        # never looser than the prior, and tighter where the observation is the better
        # of the two (where the prior dominates, ICI, like CI, keeps the prior)
        assert np.linalg.det(f.P[0]) <= np.linalg.det(P[0]) * (1 + 1e-12)
        if np.linalg.eigvalsh(H @ P[0] @ H.T - R[0]).min() > 0:
            assert np.linalg.det(f.P[0]) < 0.999 * np.linalg.det(P[0])


def test_ut_ici_is_consistent_or_conservative_on_exact_model_teams():
    # it claims no guarantee (its caveat), but here its verdict is measured, not optimistic
    cfg = ScenarioConfig(epochs=120, truth_motion="cv", range_std=2.0)
    for n, topology, mutual, drop in ((4, "all", True, 0.0), (6, "chain", False, 0.3)):
        team = generate_team(team_from_options(cfg, n, 1, topology, mutual, comm_drop=drop),
                             cfg, 11, range(30))  # fmt: skip
        e = make_estimator("ut-ici").estimate(team)
        assert others_verdict(team, e) in ("consistent", "conservative"), (n, topology)


def test_the_weight_is_continuous_in_its_inputs(monkeypatch):
    """ICI's weight moves by round-off when its inputs do (a relative 1e-15 on H P H'),
    on every update of ut-ici on a pair with precise sensors (2 mm ranges and A1 fixes),
    where the objective is flat to round-off across the finest grid step: the grids
    alone, and the slope's root taken only in the finest bracket, left w 2.6e-6 apart on 6
    of 5400 updates (a review found the engines 7e-8 m apart there)."""
    import coopfg.estimators.fusion as fu
    from coopfg.config import FilterConfig
    from coopfg.estimators.registry import make_pair_estimator
    from coopfg.simulation.pair import generate

    seen = []
    grid_omega = fu.grid_omega

    def spy(objective, B, *args, **kwargs):
        seen.append((objective.A.copy(), objective.R.copy()))
        return grid_omega(objective, B, *args, **kwargs)

    monkeypatch.setattr(fu, "grid_omega", spy)
    sc = generate(ScenarioConfig(epochs=150, range_std=0.002, a1_fix_std=0.002), 8, range(40))
    make_pair_estimator("ut-ici", FilterConfig(engine="numpy")).estimate(sc)
    monkeypatch.setattr(fu, "grid_omega", grid_omega)
    A = np.concatenate([a for a, _ in seen])
    R = np.concatenate([r for _, r in seen])

    def weight(A):
        return fu.grid_omega(fu._ICIShrink(A, R), len(A), slope=lambda w: fu.ici_slope(w, A, R))

    w0 = weight(A)
    assert ((w0 > 1e-6) & (w0 < 1 - 1e-6)).sum() > 100  # interior weights to move
    rng = np.random.default_rng(0)
    for _ in range(6):
        moved = weight(A * (1 + 1e-15 * rng.standard_normal((len(A), 1, 1))))
        assert np.abs(moved - w0).max() < 1e-9
