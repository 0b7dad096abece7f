"""``central-ekf``: one EKF over both agents' joint state with every raw measurement.

State X = [x1, x2] (A1 then A2, each in the motion model's coordinates: [p, v] for CV,
[p, heading] for the unicycle); block-diagonal motion model; each epoch: predict, A1's
fix, A2's fix, then the range r = ||p2 - p1|| + u linearised at the updated prediction,
H = [-u', 0, u', 0]. Because it holds the cross-covariance between the agents it has no
information-reuse problem: the causal centralized reference. With the CV model and no
ranges it is an exact Kalman filter (tested equal to iSAM2).
"""

from __future__ import annotations

from coopfg.estimators.base import Estimates, Estimator
from coopfg.simulation.scenario import Scenario


class CentralEKF(Estimator):
    name = "central-ekf"
    consistency_caveat = (
        "an EKF: linearizes each range once, at the prediction, and is optimistic where that is"
        " far from the truth"
    )
    summary = "EKF over both agents' joint state with all raw measurements (causal reference)"

    def estimate(self, scenario: Scenario) -> Estimates:
        """The team's EKF (:mod:`coopfg.baselines.team_central_ekf`) on the pair run as a
        team of two; A2's part of it (:class:`~coopfg.estimators.team.PairFromTeam`)."""
        from coopfg.baselines.team_central_ekf import TeamCentralEKF

        from coopfg.estimators.team import PairFromTeam

        est = PairFromTeam(TeamCentralEKF(self.filter_config)).estimate(scenario)
        est.name, est.seconds = self.name, None
        return est

    def kernel(self) -> str | None:
        from coopfg.estimators.engine import CENTRAL_KERNEL, use_kernel

        return CENTRAL_KERNEL if use_kernel(self.filter_config.engine) else None


class CentralEKFMatched(CentralEKF):
    """``central-ekf`` on the decentralized filters' measurement set: no range in an epoch
    with an A2 fix (unless ``fuse_range_with_fix``), as ``isam2-matched``. Against
    ``isam2-matched`` its gap is the cost of filtering alone (one linearization at the
    prediction, never revisited, against a relinearizing causal MAP on the same data); a
    decentralized filter's gap to it is the cost of decentralization alone (the
    cost-of-reuse sentence of ``summary.md`` splits the three)."""

    name = "central-ekf-matched"
    summary = "central-ekf on the decentralized filters' measurements"

    def estimate(self, scenario: Scenario) -> Estimates:
        matched = scenario.decentralized_measurements(self.filter_config.fuse_range_with_fix)
        return super().estimate(matched)
