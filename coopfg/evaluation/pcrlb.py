"""Posterior Cramer-Rao lower bound on A2's position error (DESIGN section 3).

Tichavsky, Muravchik & Nehorai, "Posterior Cramer-Rao bounds for discrete-time nonlinear
filtering", IEEE T-SP 46(5), 1998. For the joint model of both agents,
X_{k+1} = f_k(X_k) + w, w ~ N(0, Q_k), the information recursion

    J_{k+1} = D22 - D21 (J_k + D11)^-1 D12 + E[H' R^-1 H]

reduces, with the Jacobians taken along the true trajectory (exact for the linear CV model;
for the unicycle, F_k and Q_k of the odometry step at the true poses), to
J_{k+1} = (Q_k + F_k J_k^-1 F_k')^-1 + sum over the epoch's measurements of H' R^-1 H, with
the range Jacobian evaluated at the *true* positions: h = [-u', 0, u', 0] / sigma_r, u the
true unit vector from A1 to A2. J_0 is the inverse of
the initial covariance. Then E||p2_hat_k - p2_k||^2 >= tr[(J_k^-1)_{p2}] for any
estimator that uses (at most) these measurements.

The bound is exact in its assumptions when the truth follows the CV model
(``truth_motion="cv"``); with geometric paths it is the bound of the filters' model, which a
conservative estimator can undercut. It uses the noise the filters are told.
"""

from __future__ import annotations

import numpy as np

from coopfg.estimators.ranging import joint_range_jacobian
from coopfg.simulation.motion import joint_position_maps, motion_model
from coopfg.simulation.scenario import Scenario


def _info(H: np.ndarray, var: np.ndarray) -> np.ndarray:
    """H' R^-1 H for isotropic R = var I, batched: H (m, 8) shared, var (B,)."""
    return (H.T @ H)[None] / var[:, None, None]


def pcrlb_position(scenario: Scenario, smoothed: bool = False, motion: str = "cv") -> np.ndarray:
    """tr of the bound on A2's position error covariance, (R, K+1); epoch 0 the prior.

    ``smoothed=False``: the filtering bound (measurements up to k), for causal estimators.
    ``smoothed=True``: the smoothing bound (every measurement of the run), for smoothers.
    """
    filtering, smoothing = pcrlb_traces(scenario, smoothed=smoothed, motion=motion)
    return smoothing if smoothed else filtering


def pcrlb_traces(
    scenario: Scenario, smoothed: bool = True, motion: str = "cv"
) -> tuple[np.ndarray, np.ndarray | None]:
    """Filtering and (if ``smoothed``) smoothing bounds on tr cov(A2 position), (R, K+1) each,
    for the motion model ``motion`` (``FilterConfig.motion``).

    The smoothing bound is made of the marginals of the inverse of the whole trajectory's
    information matrix, obtained from the filtering bound by the Rauch-Tung-Striebel
    recursion (exact for linear Gaussian dynamics):
    C^s_k = C_k + G_k (C^s_{k+1} - C^-_{k+1}) G_k',  G_k = C_k F' (C^-_{k+1})^-1.
    """
    sc = scenario
    model = motion_model(sc, motion)
    n = model.dim
    H1, H2 = joint_position_maps(n)
    truth = np.concatenate([model.truth(1), model.truth(2)], axis=-1)  # (R, K+1, 2n)
    R, K = sc.runs, sc.epochs
    fix1, fix2, rng_ok = sc.usable_fix1(), sc.usable_fix2(), sc.usable_ranges()
    v1, v2, vr = sc.model_fix1_std**2, sc.model_fix2_std**2, sc.model_range_std**2
    C = np.zeros((R, K + 1, 2 * n, 2 * n))  # filtering bound covariances J_k^-1
    C_pred = np.zeros_like(C)  # F C_{k-1} F' + Q
    F = np.zeros_like(C)  # F_k at the truth
    C[:, 0] = model.joint_initial()[1]
    for k in range(1, K + 1):
        _, F[:, k], Qk = model.joint_transition(truth[:, k - 1], k)
        C_pred[:, k] = F[:, k] @ C[:, k - 1] @ np.swapaxes(F[:, k], -1, -2) + Qk
        J = np.linalg.inv(C_pred[:, k])
        J += fix1[:, k, None, None] * _info(H1, v1)
        J += fix2[:, k, None, None] * _info(H2, v2)
        _, h = joint_range_jacobian(truth[:, k], n)
        J += (
            rng_ok[:, k, None, None] * np.einsum("bi,bj->bij", h[:, 0], h[:, 0]) / vr[:, None, None]
        )
        C[:, k] = np.linalg.inv(J)
    p2 = slice(n, n + 2)
    filtering = np.trace(C[:, :, p2, p2], axis1=-2, axis2=-1)
    if not smoothed:
        return filtering, None
    for k in range(K - 1, -1, -1):
        G = np.swapaxes(np.linalg.solve(C_pred[:, k + 1], F[:, k + 1] @ C[:, k]), -1, -2)
        C[:, k] = C[:, k] + G @ (C[:, k + 1] - C_pred[:, k + 1]) @ np.swapaxes(G, -1, -2)
    return filtering, np.trace(C[:, :, p2, p2], axis1=-2, axis2=-1)
