"""The unicycle (odometry-driven) form of the iSAM2 benchmark's graph: ``Pose2`` variables.

The graph of one run (every agent of a team; the pair is the team of two)::

    agent 0:  prior(pose_0) - [Between] - pose_1 - [Between] - ...  fix_k -> PoseTranslationPrior2D
                                            |  RangeFactorPose2(pose_s,k, pose_t,k, r_e,k)
    agent 1:  prior(pose_0) - [Between] - pose_1 - [Between] - ...  fix_k -> PoseTranslationPrior2D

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
from coopfg.simulation.motion import motion_model
from coopfg.simulation.team import TeamScenario


def body_to_world(theta: float) -> np.ndarray:
    """T = blockdiag(R(theta), 1): world-frame perturbation of a body-frame one."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def as_pose(x: np.ndarray) -> gtsam.Pose2:
    return gtsam.Pose2(float(x[0]), float(x[1]), float(x[2]))


def as_vector(pose: gtsam.Pose2) -> np.ndarray:
    return np.array([pose.x(), pose.y(), pose.theta()])


class PoseGraph:
    """One run's unicycle graph over every agent of a team (keys ``y`` with index
    a (K+1) + k); states handed in and out are [px, py, theta]."""

    dim = 3
    #: every pose is in a nonlinear factor: one threshold for all (``ISAM2Settings.params``)
    variables = None

    def __init__(self, team: TeamScenario, run: int):
        self.team, self.r, self.K1 = team, run, team.epochs + 1
        self._y0 = gtsam.symbol("y", 0)
        self.motion = motion_model(team.subset([run]), "unicycle")
        self.odom = team.odom[run]
        self._initial = {a: tuple(m[0] for m in self.motion.initial(a)) for a in range(team.agents)}

    def key(self, a: int, k: int) -> int:
        """The key of agent a's pose at epoch k."""
        return self._y0 + a * self.K1 + k

    position_key = key

    def initial(self, a: int) -> tuple[np.ndarray, np.ndarray]:
        return self._initial[a]

    def insert(self, values: gtsam.Values, a: int, k: int, x: np.ndarray) -> None:
        values.insert(self.key(a, k), as_pose(x))

    def prior(self, a: int) -> gtsam.NonlinearFactor:
        x0, P0 = self.initial(a)
        T = body_to_world(x0[2])
        noise = gtsam.noiseModel.Gaussian.Covariance(T.T @ P0 @ T)
        return gtsam.PriorFactorPose2(self.key(a, 0), as_pose(x0), noise)

    def fix(self, a: int, k: int, z: np.ndarray, noise) -> gtsam.NonlinearFactor:
        return gtsam.PoseTranslationPrior2D(self.key(a, k), gtsam.Point2(*z), noise)

    def transitions(self, k: int) -> list[tuple[tuple, gtsam.NonlinearFactor]]:
        return [
            (("odometry", a, k), gtsam.BetweenFactorPose2(
                self.key(a, k - 1), self.key(a, k), as_pose(self.odom[a, k]),
                gtsam.noiseModel.Gaussian.Covariance(self.motion.noise(k, a))))
            for a in range(self.team.agents)
        ]  # fmt: skip

    def range(self, k: int, s: int, t: int, r: float, noise) -> gtsam.NonlinearFactor:
        return gtsam.RangeFactorPose2(self.key(s, k), self.key(t, k), r, noise)

    def predict(self, x: np.ndarray, k: int, a: int) -> np.ndarray:
        return se2.compose(x, self.odom[a, k])

    def newest(self, isam: gtsam.ISAM2, a: int, k: int) -> np.ndarray:
        return as_vector(isam.calculateEstimatePose2(self.key(a, k)))

    def state(self, est: gtsam.Values, a: int, k: int) -> np.ndarray:
        return as_vector(est.atPose2(self.key(a, k)))

    def covariance(self, solver, a: int, k: int, x: np.ndarray) -> np.ndarray:
        """World-frame covariance of agent a's pose x at epoch k (ISAM2 or Marginals)."""
        T = body_to_world(x[2])
        return T @ solver.marginalCovariance(self.key(a, k)) @ T.T

    def restart_candidates(self, fixes, fix_ok, a: int, k: int) -> list:
        """Starting points for a batch re-solve at epoch k
        (:mod:`coopfg.baselines.isam2_restart`): agent a's fix-anchored dead reckoning."""
        keys = [self.key(a, j) for j in range(k + 1)]
        return [anchored_start(keys, self.initial(a)[0], self.odom[a], fixes[a], fix_ok[a])]


def anchored_start(keys: list[int], x0: np.ndarray, odometry, fixes, fix_ok):
    """A restart candidate: a function of the current estimate returning it with the poses
    ``keys`` (epochs 0..len(keys)-1 of one agent) replaced by that agent's
    :func:`anchored_dead_reckoning`."""
    n = len(keys)
    path = anchored_dead_reckoning(x0, odometry[:n], fixes[:n], fix_ok[:n])

    def start(estimate: gtsam.Values) -> gtsam.Values:
        values = gtsam.Values(estimate)
        for j, key in enumerate(keys):
            values.update(key, as_pose(path[j]))
        return values

    return start


#: segments shorter than this [m] (in dead reckoning or between fixes) keep their heading
MIN_ANCHOR_SPAN = 0.3


def anchored_dead_reckoning(
    x0: np.ndarray, odometry: np.ndarray, fixes: np.ndarray, fix_ok: np.ndarray
) -> np.ndarray:
    """Dead reckoning from pose x0 through ``odometry`` (increments, row j for (j-1, j]),
    re-anchored at every usable fix: each stretch from one anchor (x0, then each fix) to
    the next fix is rotated about its start by the angle between its dead-reckoned chord
    and the chord to the fix (headings turned with it), and the next stretch starts at the
    fix. After the last fix it is plain dead reckoning. Returns (len(odometry), 3) poses.

    A starting point for a batch solver that does not inherit a filter's heading history:
    on MR.CLAM 3 -> 5 (run 3) LM from it reached the error of LM from the truth (713.1)
    where LM from iSAM2's estimate stayed at 772.6."""
    n = len(odometry)
    out = np.empty((n, 3))
    out[0] = x0
    start = 0
    for j in range(1, n):
        out[j] = se2.compose(out[j - 1], odometry[j])
        if not fix_ok[j]:
            continue
        anchor, z = out[start, :2].copy(), np.asarray(fixes[j], float)
        chord, target = out[j, :2] - anchor, z - anchor
        if min(np.hypot(*chord), np.hypot(*target)) > MIN_ANCHOR_SPAN:
            turn = np.arctan2(target[1], target[0]) - np.arctan2(chord[1], chord[0])
            seg = out[start + 1 : j + 1]
            seg[:, :2] = anchor + se2.rotate(turn, seg[:, :2] - anchor)
            seg[:, 2] += turn
        out[j, :2] = z
        start = j
    return out
