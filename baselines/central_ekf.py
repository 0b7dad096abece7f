"""``central-ekf``: one EKF over both agents' joint state with every raw measurement.

State X = [x1, x2] (A1 then A2, each in the motion model's coordinates: [p, v] for CV,
[p, heading] for the unicycle); block-diagonal motion model; each epoch: predict, A1's
fix, A2's fix, then the range r = ||p2 - p1|| + u linearised at the updated prediction,
H = [-u', 0, u', 0]. Because it holds the cross-covariance between the agents it has no
information-reuse problem: the causal centralized reference. With the CV model and no
ranges it is an exact Kalman filter (tested equal to iSAM2).
"""

from __future__ import annotations

import numpy as np

from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.fusion import ekf_update, kf_update
from coopfg.estimators.ranging import joint_range_jacobian
from coopfg.simulation.motion import joint_position_maps, motion_model
from coopfg.simulation.scenario import Scenario


class CentralEKF(Estimator):
    name = "central-ekf"
    summary = "EKF over both agents' joint state with all raw measurements (causal reference)"

    def estimate(self, scenario: Scenario) -> Estimates:
        sc = scenario
        model = motion_model(sc, self.filter_config.motion)
        n = model.dim
        H1, H2 = joint_position_maps(n)
        R1 = (sc.model_fix1_std**2)[:, None, None] * np.eye(2)
        R2 = (sc.model_fix2_std**2)[:, None, None] * np.eye(2)
        var_r = sc.model_range_std**2
        fix1, fix2, rng_ok = sc.usable_fix1(), sc.usable_fix2(), sc.usable_ranges()
        R, K = sc.runs, sc.epochs
        X, P = model.joint_initial()
        xs = np.empty((R, K + 1, n))
        Ps = np.empty((R, K + 1, n, n))
        nis = np.full((R, K + 1), np.nan)
        xs[:, 0], Ps[:, 0] = X[:, n:], P[:, n:, n:]
        for k in range(1, K + 1):
            X, F, Q = model.joint_transition(X, k)
            P = F @ P @ np.swapaxes(F, -1, -2) + Q
            for ok, z, Rm, H in ((fix1[:, k], sc.fix1, R1, H1), (fix2[:, k], sc.fix2, R2, H2)):
                if ok.any():
                    X[ok], P[ok], _ = kf_update(X[ok], P[ok], z[ok, k], Rm[ok], H)
            g = rng_ok[:, k]
            if g.any():
                d, H = joint_range_jacobian(X[g], n)
                S = np.einsum("bi,bij,bj->b", H[:, 0], P[g], H[:, 0]) + var_r[g]
                innov = sc.ranges[g, k] - d
                nis[g, k] = innov**2 / S
                X[g], P[g], _ = ekf_update(X[g], P[g], innov[:, None], H, var_r[g][:, None, None])
            xs[:, k], Ps[:, k] = X[:, n:], P[:, n:, n:]
        return Estimates(self.name, xs, Ps, sc.skipped_counts(), nis, motion=model.name)
