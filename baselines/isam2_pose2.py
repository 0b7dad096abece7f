"""The unicycle (odometry-driven) form of the iSAM2 benchmark's graph: ``Pose2`` variables.

The graph of one run::

    A1:  prior(pose1_0) - [Between] - pose1_1 - [Between] - ...   fix1_k -> PoseTranslationPrior2D
                                         |  RangeFactorPose2(pose1_k, pose2_k, r_k)
    A2:  prior(pose2_0) - [Between] - pose2_1 - [Between] - ...   fix2_k -> PoseTranslationPrior2D

``BetweenFactorPose2(x_{k-1}, x_k, u_k, Sigma_k)`` is the odometry step of
:class:`coopfg.simulation.motion.UnicycleModel` (error Log(u_k^-1 x_{k-1}^-1 x_k) ~ N(0, Sigma_k)),
so the filters and the graph share one model. A fix observes a pose's translation
(``PoseTranslationPrior2D``); the range is pose-to-pose (``RangeFactorPose2``). All are
GTSAM's own C++ factors.

GTSAM keeps a pose's uncertainty in its body frame (tangent [dx, dy, dtheta] at the pose),
the filters in the world frame ([dpx, dpy, dtheta]): with T = blockdiag(R(theta), 1),
P_world = T P_body T'. The initial priors are converted the other way.
"""

from __future__ import annotations

import gtsam
import numpy as np

from coopfg.simulation import se2
from coopfg.simulation.motion import UnicycleModel
from coopfg.simulation.scenario import Scenario

#: pose keys of A1 and A2 (the CV graph uses 'a'..'d' for Point2 variables)
POSE_KEYS = {1: "p", 2: "q"}


def pose_key(agent: int, k: int) -> int:
    return gtsam.symbol(POSE_KEYS[agent], k)


def body_to_world(theta: float) -> np.ndarray:
    """T = blockdiag(R(theta), 1): world-frame perturbation of a body-frame one."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def as_pose(x: np.ndarray) -> gtsam.Pose2:
    return gtsam.Pose2(float(x[0]), float(x[1]), float(x[2]))


def as_vector(pose: gtsam.Pose2) -> np.ndarray:
    return np.array([pose.x(), pose.y(), pose.theta()])


class PoseGraph:
    """One run's unicycle graph; states handed in and out are [px, py, theta]."""

    dim = 3

    def __init__(self, scenario: Scenario, run: int):
        self.sc, self.r = scenario, run
        self.motion = UnicycleModel(scenario.subset([run]))
        self.odom = {1: scenario.odom1[run], 2: scenario.odom2[run]}
        self._initial = {a: tuple(m[0] for m in self.motion.initial(a)) for a in (1, 2)}

    def initial(self, agent: int) -> tuple[np.ndarray, np.ndarray]:
        return self._initial[agent]

    def insert(self, values: gtsam.Values, agent: int, k: int, x: np.ndarray) -> None:
        values.insert(pose_key(agent, k), as_pose(x))

    def prior(self, agent: int) -> gtsam.NonlinearFactor:
        x0, P0 = self.initial(agent)
        T = body_to_world(x0[2])
        cov = T.T @ P0 @ T
        return gtsam.PriorFactorPose2(
            pose_key(agent, 0), as_pose(x0), gtsam.noiseModel.Gaussian.Covariance(cov)
        )

    def fix(self, agent: int, k: int, z: np.ndarray, noise) -> gtsam.NonlinearFactor:
        return gtsam.PoseTranslationPrior2D(pose_key(agent, k), gtsam.Point2(*z), noise)

    def transitions(self, k: int) -> list[tuple[tuple, gtsam.NonlinearFactor]]:
        return [
            (
                ("odometry", agent, k),
                gtsam.BetweenFactorPose2(
                    pose_key(agent, k - 1),
                    pose_key(agent, k),
                    as_pose(self.odom[agent][k]),
                    gtsam.noiseModel.Gaussian.Covariance(self.motion.noise(k, agent)),
                ),
            )
            for agent in (1, 2)
        ]

    def range(self, k: int, r: float, noise) -> gtsam.NonlinearFactor:
        return gtsam.RangeFactorPose2(pose_key(1, k), pose_key(2, k), r, noise)

    def predict(self, x: np.ndarray, k: int, agent: int) -> np.ndarray:
        return se2.compose(x, self.odom[agent][k])

    def newest(self, isam: gtsam.ISAM2, agent: int, k: int) -> np.ndarray:
        return as_vector(isam.calculateEstimatePose2(pose_key(agent, k)))

    def state(self, est: gtsam.Values, agent: int, k: int) -> np.ndarray:
        return as_vector(est.atPose2(pose_key(agent, k)))

    def position_key(self, agent: int, k: int) -> int:
        return pose_key(agent, k)

    def a2_covariance(self, solver, k: int, x2: np.ndarray) -> np.ndarray:
        T = body_to_world(x2[2])
        return T @ solver.marginalCovariance(pose_key(2, k)) @ T.T
