"""``central-ekf``: one 8-state EKF over both agents with every raw measurement.

State X = [x1, x2] (A1 then A2, each [px, py, vx, vy]); block-diagonal CV model; each
epoch: predict, A1's fix, A2's fix, then the range r = ||p2 - p1|| + u linearised at the
updated prediction, H = [-u', 0, u', 0]. Because it holds the cross-covariance between the
agents it has no information-reuse problem: the causal centralized reference. With no
ranges it is an exact Kalman filter (tested equal to iSAM2).
"""

from __future__ import annotations

import numpy as np

from coopfg.estimator import Estimates, Estimator
from coopfg.fusion import ekf_update, kf_update
from coopfg.models import H_A1_JOINT, H_A2_JOINT, joint_transitions
from coopfg.ranging import joint_range_jacobian
from coopfg.scenario import Scenario


class CentralEKF(Estimator):
    name = "central-ekf"
    summary = "8-state EKF over both agents with all raw measurements (causal reference)"

    def estimate(self, scenario: Scenario) -> Estimates:
        sc = scenario
        F8, Q8 = joint_transitions(*sc.transitions())
        R1 = (sc.model_fix1_std**2)[:, None, None] * np.eye(2)
        R2 = (sc.model_fix2_std**2)[:, None, None] * np.eye(2)
        var_r = sc.model_range_std**2
        fix1, fix2, rng_ok = sc.usable_fix1(), sc.usable_fix2(), sc.usable_ranges()
        R, K = sc.runs, sc.epochs
        X = np.concatenate([sc.x1_0, sc.x2_0], axis=1)
        P = np.zeros((R, 8, 8))
        P[:, :4, :4], P[:, 4:, 4:] = sc.P1_0, sc.P2_0
        xs = np.empty((R, K + 1, 4))
        Ps = np.empty((R, K + 1, 4, 4))
        nis = np.full((R, K + 1), np.nan)
        xs[:, 0], Ps[:, 0] = X[:, 4:], P[:, 4:, 4:]
        for k in range(1, K + 1):
            X = X @ F8[k].T
            P = F8[k] @ P @ F8[k].T + Q8[k]
            for ok, z, Rm, H in (
                (fix1[:, k], sc.fix1, R1, H_A1_JOINT),
                (fix2[:, k], sc.fix2, R2, H_A2_JOINT),
            ):
                if ok.any():
                    X[ok], P[ok], _ = kf_update(X[ok], P[ok], z[ok, k], Rm[ok], H)
            g = rng_ok[:, k]
            if g.any():
                d, H = joint_range_jacobian(X[g])
                S = np.einsum("bi,bij,bj->b", H[:, 0], P[g], H[:, 0]) + var_r[g]
                innov = sc.ranges[g, k] - d
                nis[g, k] = innov**2 / S
                X[g], P[g], _ = ekf_update(X[g], P[g], innov[:, None], H, var_r[g][:, None, None])
            xs[:, k], Ps[:, k] = X[:, 4:], P[:, 4:, 4:]
        return Estimates(self.name, xs, Ps, sc.skipped_counts(), nis)
