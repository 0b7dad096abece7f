"""Motion models behind one interface, chosen by ``FilterConfig.motion``.

Every estimator propagates an agent's state through :meth:`MotionModel.transition`, which
returns the predicted state and the Jacobian and process noise of the step, so the fusion
math is the same whichever model runs:

* ``cv``: state [px, py, vx, vy], linear constant-velocity model (:mod:`coopfg.simulation.models`);
* ``unicycle``: state [px, py, theta], driven by odometry. The odometry of the step
  k-1 -> k is the body-frame pose increment u_k = [dx, dy, dtheta] (from forward speed
  and turn rate, :func:`coopfg.simulation.se2.dead_reckon`), and

      x_k = x_{k-1} * u_k * Exp(n_k),   n_k ~ N(0, dt_k diag(q_fwd, q_lat, q_turn)),

  the noise in the body frame at the new pose: exactly GTSAM's ``BetweenFactorPose2``
  (error Log(u_k^-1 x_{k-1}^-1 x_k)), so the filters and the factor graph share one model.
  Linearised, with R the rotation of the angle and u_xy rotated into the world frame,
  w = R(theta_{k-1}) u_xy:

      F = [[1, 0, -w_y], [0, 1, w_x], [0, 0, 1]],  Q = G Sigma G',  G = blockdiag(R(theta_k), 1).

Both agents' position is the first two components, so a position fix is z = [I2 0] x.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from functools import cached_property

import numpy as np

from coopfg.config import ConfigError
from coopfg.simulation import se2
from coopfg.simulation.scenario import Scenario

MOTION_MODELS = ("cv", "unicycle")

#: Noise density [m^2/s, m^2/s, rad^2/s] of an agent the scenario marks static (a beacon):
#: it does not move, but the covariance must stay positive definite.
STATIC_DENSITY = 1e-6


def position_map(dim: int) -> np.ndarray:
    """H = [I2 0] (2, dim): the position of any model's state."""
    return np.eye(2, dim)


def joint_position_maps(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """[I2 0 0 0] and [0 0 I2 0]: A1's and A2's position in the joint state (2, 2 dim)."""
    H = position_map(dim)
    Z = np.zeros_like(H)
    return np.hstack([H, Z]), np.hstack([Z, H])


class MotionModel(ABC):
    """One scenario's motion model: initial estimates, truth and steps of both agents."""

    name: str
    dim: int
    #: Index of the heading in the state (its errors are wrapped), or None.
    angle_index: int | None = None

    def __init__(self, scenario: Scenario):
        self.sc = scenario

    @property
    def H_pos(self) -> np.ndarray:
        return position_map(self.dim)

    @abstractmethod
    def initial(self, agent: int) -> tuple[np.ndarray, np.ndarray]:
        """The filters' initial estimate (R, dim) and covariance (R, dim, dim) of ``agent``."""

    @abstractmethod
    def truth(self, agent: int) -> np.ndarray:
        """The agent's true state in this model's coordinates, (R, K+1, dim)."""

    @abstractmethod
    def transition(self, x: np.ndarray, k: int, agent: int) -> tuple[np.ndarray, ...]:
        """Step k-1 -> k of every run from x (R, dim): (f(x), F, Q); F and Q (dim, dim) or
        (R, dim, dim)."""

    def error(self, estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
        """estimate - truth, the heading difference wrapped to (-pi, pi]."""
        e = estimate - truth
        if self.angle_index is not None:
            e[..., self.angle_index] = se2.wrap(e[..., self.angle_index])
        return e

    def joint_initial(self) -> tuple[np.ndarray, np.ndarray]:
        """[x1, x2] (R, 2 dim) and blockdiag(P1, P2)."""
        (x1, P1), (x2, P2) = self.initial(1), self.initial(2)
        n = self.dim
        P = np.zeros((x1.shape[0], 2 * n, 2 * n))
        P[:, :n, :n], P[:, n:, n:] = P1, P2
        return np.concatenate([x1, x2], axis=1), P

    def joint_transition(self, X: np.ndarray, k: int) -> tuple[np.ndarray, ...]:
        """Both agents' step on X = [x1, x2]: (f(X), blockdiag F, blockdiag Q), (R, ...)."""
        n, R = self.dim, X.shape[0]
        Xp = np.empty_like(X)
        F = np.zeros((R, 2 * n, 2 * n))
        Q = np.zeros_like(F)
        for agent, s in ((1, slice(0, n)), (2, slice(n, 2 * n))):
            Xp[:, s], Fa, Qa = self.transition(X[:, s], k, agent)
            F[:, s, s], Q[:, s, s] = Fa, Qa
        return Xp, F, Q


class ConstantVelocityModel(MotionModel):
    """x = [px, py, vx, vy]; F_k, Q_k from the epoch times
    (:func:`coopfg.simulation.models.cv_transitions`)."""

    name = "cv"
    dim = 4

    @cached_property
    def _FQ(self) -> tuple[np.ndarray, np.ndarray]:
        return self.sc.transitions()

    def initial(self, agent: int) -> tuple[np.ndarray, np.ndarray]:
        sc = self.sc
        return (sc.x1_0, sc.P1_0) if agent == 1 else (sc.x2_0, sc.P2_0)

    def truth(self, agent: int) -> np.ndarray:
        return self.sc.truth1 if agent == 1 else self.sc.truth2

    def transition(self, x: np.ndarray, k: int, agent: int) -> tuple[np.ndarray, ...]:
        F, Q = self._FQ
        return x @ F[k].T, F[k], Q[k]


class UnicycleModel(MotionModel):
    """x = [px, py, theta] driven by the scenario's odometry increments (module docstring)."""

    name = "unicycle"
    dim = 3
    angle_index = 2

    def __init__(self, scenario: Scenario):
        super().__init__(scenario)
        if scenario.odom1 is None or scenario.odom2 is None:
            raise ConfigError(
                "motion", "'unicycle' needs odometry, which this scenario has none of", "unicycle"
            )
        cfg = scenario.config
        density = np.array([cfg.odom_q_forward, cfg.odom_q_lateral, cfg.odom_q_turn])
        self.density = {
            a: np.full(3, STATIC_DENSITY) if a in scenario.static_agents else density
            for a in (1, 2)
        }
        self.dt = np.r_[0.0, np.diff(scenario.t)]

    def initial(self, agent: int) -> tuple[np.ndarray, np.ndarray]:
        sc = self.sc
        x, P, h = (
            (sc.x1_0, sc.P1_0, sc.heading1_0) if agent == 1 else (sc.x2_0, sc.P2_0, sc.heading2_0)
        )
        x0 = np.concatenate([x[:, :2], h[:, None]], axis=1)
        P0 = np.zeros((x.shape[0], 3, 3))
        P0[:, :2, :2] = P[:, :2, :2]
        P0[:, 2, 2] = sc.config.init_heading_std**2
        return x0, P0

    def truth(self, agent: int) -> np.ndarray:
        sc = self.sc
        tr, h = (sc.truth1, sc.heading1) if agent == 1 else (sc.truth2, sc.heading2)
        return np.concatenate([tr[..., :2], h[..., None]], axis=-1)

    def noise(self, k: int, agent: int) -> np.ndarray:
        """Sigma_k, the body-frame covariance of step k (3, 3)."""
        return np.diag(self.density[agent] * self.dt[k])

    def transition(self, x: np.ndarray, k: int, agent: int) -> tuple[np.ndarray, ...]:
        u = (self.sc.odom1 if agent == 1 else self.sc.odom2)[:, k]
        x_new = se2.compose(x, u)
        w = se2.rotate(x[:, 2], u[:, :2])
        R = x.shape[0]
        F = np.broadcast_to(np.eye(3), (R, 3, 3)).copy()
        F[:, 0, 2], F[:, 1, 2] = -w[:, 1], w[:, 0]
        G = np.zeros((R, 3, 3))
        c, s = np.cos(x_new[:, 2]), np.sin(x_new[:, 2])
        G[:, 0, 0], G[:, 0, 1], G[:, 1, 0], G[:, 1, 1], G[:, 2, 2] = c, -s, s, c, 1.0
        Q = G @ self.noise(k, agent) @ np.swapaxes(G, -1, -2)
        return x_new, F, Q


def motion_model(scenario: Scenario, name: str = "cv") -> MotionModel:
    """The model ``name`` (``FilterConfig.motion``) bound to ``scenario``."""
    if name == "cv":
        return ConstantVelocityModel(scenario)
    if name == "unicycle":
        return UnicycleModel(scenario)
    raise ConfigError("motion", "must be one of " + ", ".join(MOTION_MODELS), name)
