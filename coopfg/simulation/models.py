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


def cv_transitions(t: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray]:
    """F_k, Q_k (len(t), 4, 4) between successive times t_{k-1} -> t_k (index 0: I and 0).

    For the white-noise-acceleration model the steps compose exactly: F(a+b) = F(b) F(a)
    and Q(a+b) = F(b) Q(a) F(b)' + Q(b), so a prediction over an irregular gap equals any
    chain of shorter predictions over it.
    """
    dt = np.diff(np.asarray(t, float))
    if np.any(dt < 0):
        raise ValueError("epoch times must not decrease")
    n = dt.size + 1
    F = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    F[1:, 0, 2] = F[1:, 1, 3] = dt
    Q = np.zeros((n, 4, 4))
    for i in range(2):
        Q[1:, i, i] = q * dt**3 / 3
        Q[1:, i, i + 2] = Q[1:, i + 2, i] = q * dt**2 / 2
        Q[1:, i + 2, i + 2] = q * dt
    return F, Q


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
