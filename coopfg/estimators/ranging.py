"""The range measurement model r = ||p1 - p2|| + u and its Jacobian, batched."""

from __future__ import annotations

import numpy as np

#: Below this predicted separation [m] the range Jacobian is undefined; +x is used.
MIN_SEPARATION = 1e-9


def range_and_direction(p1: np.ndarray, p2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predicted range ||p2 - p1|| (B,) and the unit vector u from p1 to p2 (B, 2).

    d||p2 - p1|| / dp2 = u', d/dp1 = -u'. Where the points coincide, u = +x (finite).
    """
    diff = p2 - p1
    d = np.linalg.norm(diff, axis=-1)
    ok = d > MIN_SEPARATION
    u = np.where(ok[:, None], diff / np.where(ok, d, 1.0)[:, None], np.array([1.0, 0.0]))
    return d, u


def joint_range_jacobian(X: np.ndarray, dim: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Range (B,) and its Jacobian (B, 1, 2 dim) with respect to the joint state [x1, x2]
    of two agents with ``dim`` states each, position first: H = [-u', 0, u', 0]."""
    d, u = range_and_direction(X[:, 0:2], X[:, dim : dim + 2])
    H = np.zeros((X.shape[0], 1, 2 * dim))
    H[:, 0, 0:2] = -u
    H[:, 0, dim : dim + 2] = u
    return d, H
