"""Planar poses [x, y, theta] as arrays, batched over leading axes (the group SE(2)).

The conventions are GTSAM's ``Pose2``: ``compose(a, b)`` is a * b (b expressed in a's
frame), ``between(a, b)`` is a^-1 * b, and ``expmap([vx dt, vy dt, w dt])`` is the pose
reached by driving the constant body twist (vx, vy, w) for dt, the exact unicycle arc. The
angle is kept continuous (not wrapped) by ``compose``; increments from ``between`` are
wrapped to (-pi, pi].
"""

from __future__ import annotations

import numpy as np


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angle(s) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(angle, float), 2 * np.pi)


def rotate(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(theta) v for v (..., 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a * b = [a_xy + R(a_theta) b_xy, a_theta + b_theta]."""
    xy = a[..., :2] + rotate(a[..., 2], b[..., :2])
    return np.concatenate([xy, (a[..., 2] + b[..., 2])[..., None]], axis=-1)


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a^-1 * b = [R(a_theta)' (b_xy - a_xy), wrap(b_theta - a_theta)]."""
    xy = rotate(-a[..., 2], b[..., :2] - a[..., :2])
    return np.concatenate([xy, wrap(b[..., 2] - a[..., 2])[..., None]], axis=-1)


def expmap(xi: np.ndarray) -> np.ndarray:
    """Pose2.Expmap: the pose after driving the body twist xi = [u, v, phi] for unit time.

    translation = V(phi) [u, v], V = [[sin phi, -(1 - cos phi)], [1 - cos phi, sin phi]] / phi
    (the identity as phi -> 0, taken from its series below 1e-6).
    """
    u, v, phi = xi[..., 0], xi[..., 1], xi[..., 2]
    small = np.abs(phi) < 1e-6
    safe = np.where(small, 1.0, phi)
    a = np.where(small, 1.0 - phi**2 / 6, np.sin(safe) / safe)
    b = np.where(small, phi / 2, (1.0 - np.cos(safe)) / safe)
    return np.stack([a * u - b * v, b * u + a * v, phi], axis=-1)


def accumulate(increments: np.ndarray) -> np.ndarray:
    """Poses D_k = D_{k-1} * increment_k with D_0 = increments[..., 0, :] (axis -2 is time)."""
    theta = np.cumsum(increments[..., 2], axis=-1)
    heading_before = np.concatenate([np.zeros_like(theta[..., :1]), theta[..., :-1]], axis=-1)
    steps = rotate(heading_before, increments[..., :2])
    return np.concatenate([np.cumsum(steps, axis=-2), theta[..., None]], axis=-1)


def increments_between(poses: np.ndarray) -> np.ndarray:
    """Relative poses poses_{k-1}^-1 * poses_k along axis -2 (index 0: the identity)."""
    out = np.zeros_like(poses)
    out[..., 1:, :] = between(poses[..., :-1, :], poses[..., 1:, :])
    return out


def dead_reckon(t_odo: np.ndarray, v: np.ndarray, w: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Poses at ``times`` (n, 3), in the frame of the start, from odometry samples.

    Sample i (forward speed v_i, turn rate w_i) holds from t_i until t_{i+1} (zero-order
    hold; before the first sample the robot stands still); each interval is the exact
    unicycle arc expmap([v_i dt, 0, w_i dt]), and a time inside an interval gets the part
    of its arc driven so far.
    """
    t_odo = np.asarray(t_odo, float)
    times = np.asarray(times, float)
    dt = np.diff(t_odo)
    arcs = expmap(np.stack([v[:-1] * dt, np.zeros_like(dt), w[:-1] * dt], axis=-1))
    at_samples = accumulate(np.concatenate([np.zeros((1, 3)), arcs]))  # pose at t_odo[i]
    i = np.clip(np.searchsorted(t_odo, times, side="right") - 1, 0, t_odo.size - 1)
    tau = np.where(times >= t_odo[0], times - t_odo[i], 0.0)
    partial = expmap(np.stack([v[i] * tau, np.zeros_like(tau), w[i] * tau], axis=-1))
    return compose(at_samples[i], partial)
