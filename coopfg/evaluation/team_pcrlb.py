"""Posterior Cramer-Rao lower bound of a team: every agent's position error
(Tichavsky, Muravchik & Nehorai, IEEE T-SP 1998; the pair's form is
:mod:`coopfg.evaluation.pcrlb`).

On the joint state X = [x_0, ..., x_{N-1}] with Jacobians at the truth:

    J_k = (Q_k + F_k J_{k-1}^-1 F_k')^-1 + sum_a fix_a,k H_a' H_a / var_a
          + sum_e range_e,k h_e h_e' / var_e,

H_a = [0 .. I2 0 .. 0] picks agent a's position; h_e = [.., -u', .., u', ..] the range
Jacobian of link e = (s, t) at the true positions (u from p_t to p_s). Every range counts
once, whatever the communication graph delivered: the bound of any estimator of these
measurements, centralized ones included. E||p_a_hat,k - p_a,k||^2 >= tr[(J_k^-1)_{p_a}].
The smoothing bound follows from the filtering one by the Rauch-Tung-Striebel recursion,
as for the pair.
"""

from __future__ import annotations

import numpy as np

from coopfg.estimators.ranging import link_range_jacobian
from coopfg.simulation.motion import motion_model
from coopfg.simulation.team import TeamScenario


def team_pcrlb_traces(team: TeamScenario, smoothed: bool = True, motion: str = "cv"):
    """Filtering and (if ``smoothed``) smoothing bounds on tr cov(position) of every agent,
    (R, N, K+1) each; epoch 0 the prior."""
    model = motion_model(team, motion)
    n, N, R, K = model.dim, team.agents, team.runs, team.epochs
    truth = np.concatenate([model.truth(a) for a in range(N)], axis=-1)  # (R, K+1, N n)
    fix_ok, rng_ok = team.usable_fix(), team.usable_ranges()
    var_fix = team.model_fix_std**2  # (R, N)
    var_r = team.model_range_std**2  # (R, E)
    D = N * n
    C = np.zeros((R, K + 1, D, D))
    C_pred = np.zeros_like(C)
    F = np.zeros_like(C)
    C[:, 0] = model.joint_initial()[1]
    pos = [np.arange(a * n, a * n + 2) for a in range(N)]
    for k in range(1, K + 1):
        _, F[:, k], Qk = model.joint_transition(truth[:, k - 1], k)
        C_pred[:, k] = F[:, k] @ C[:, k - 1] @ np.swapaxes(F[:, k], -1, -2) + Qk
        J = np.linalg.inv(C_pred[:, k])
        for a in range(N):
            w = fix_ok[:, a, k] / var_fix[:, a]
            J[:, pos[a], pos[a]] += w[:, None]
        for e, (s, t) in enumerate(team.links):
            _, h = link_range_jacobian(truth[:, k], n, int(t), int(s))
            J += (rng_ok[:, e, k] / var_r[:, e])[:, None, None] * np.einsum(
                "bi,bj->bij", h[:, 0], h[:, 0])  # fmt: skip
        C[:, k] = np.linalg.inv(J)
    filtering = np.stack([np.trace(C[:, :, p][:, :, :, p], axis1=-2, axis2=-1) for p in pos], 1)
    if not smoothed:
        return filtering, None
    for k in range(K - 1, -1, -1):
        G = np.swapaxes(np.linalg.solve(C_pred[:, k + 1], F[:, k + 1] @ C[:, k]), -1, -2)
        C[:, k] = C[:, k] + G @ (C[:, k + 1] - C_pred[:, k + 1]) @ np.swapaxes(G, -1, -2)
    smoothing = np.stack([np.trace(C[:, :, p][:, :, :, p], axis1=-2, axis2=-1) for p in pos], 1)
    return filtering, smoothing
