"""The constant-velocity motion model and the position-fix observation model (DESIGN section 1).

State of each agent: x = [px, py, vx, vy].
"""

from __future__ import annotations

import numpy as np

STATE_DIM = 4
POS_DIM = 2

#: Position-fix observation matrix, z = H x + w.
H_POS = np.hstack([np.eye(2), np.zeros((2, 2))])


def cv_transition(dt: float) -> np.ndarray:
    """F = [[I2, dt I2], [0, I2]]."""
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    return F


def cv_process_noise(dt: float, q: float) -> np.ndarray:
    """White-noise-acceleration process noise with density q [m^2/s^3]:

    Q = q [[dt^3/3 I2, dt^2/2 I2], [dt^2/2 I2, dt I2]]

    (Bar-Shalom, Li, Kirubarajan, *Estimation with Applications to Tracking and
    Navigation*, section 6.2.2, the continuous white-noise acceleration model.)
    """
    I2 = np.eye(2)
    return q * np.block([[dt**3 / 3 * I2, dt**2 / 2 * I2], [dt**2 / 2 * I2, dt * I2]])


class ConstantVelocity:
    """F and Q of the CV model for one epoch length."""

    def __init__(self, dt: float, q: float):
        self.dt = dt
        self.q = q
        self.F = cv_transition(dt)
        self.Q = cv_process_noise(dt, q)

    def predict(self, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x <- F x, P <- F P F' + Q, batched over leading axes."""
        return x @ self.F.T, self.F @ P @ self.F.T + self.Q


# --- the joint model of both agents, X = [x1, x2] (8-D), used by centralized estimators ---

#: Position of A1 / of A2 in the joint state.
H_A1_JOINT = np.hstack([np.eye(2), np.zeros((2, 6))])
H_A2_JOINT = np.hstack([np.zeros((2, 4)), np.eye(2), np.zeros((2, 2))])


def joint_cv(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of the two agents stacked: blockdiag(F, F), blockdiag(Q, Q)."""
    F, Q = cv_transition(dt), cv_process_noise(dt, q)
    Z = np.zeros((4, 4))
    return np.block([[F, Z], [Z, F]]), np.block([[Q, Z], [Z, Q]])
