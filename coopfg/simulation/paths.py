"""Geometric paths of the agents, batched over runs.

Each function takes per-run centres ``c`` (R, 2) and start phases ``u0`` (R,) in [0, 1),
and the epoch times ``t`` (T,), and returns position and velocity, each (R, T, 2).
All paths are traversed counter-clockwise.

- rectangle: constant speed along a w x h rectangle, starting at its lower-left corner
  when u0 = 0; velocity jumps by 90 degrees at each corner.
- circle: constant speed on a circle of radius R.
- donut: a circle of radius R whose radius ripples, r(theta) = R + a sin(k theta), so the
  path sweeps the annulus R - a .. R + a (a "donut") with continuously varying heading;
  the angular rate is v / R, so the speed varies mildly around v.
"""

from __future__ import annotations

import numpy as np


def _unit(theta: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def _unit_perp(theta: np.ndarray) -> np.ndarray:
    return np.stack([-np.sin(theta), np.cos(theta)], axis=-1)


def rectangle(c, u0, t, width: float, height: float, speed: float):
    perimeter = 2.0 * (width + height)
    s = np.mod(u0[:, None] * perimeter + speed * t[None, :], perimeter)
    # Edge boundaries along the perimeter, counter-clockwise from the lower-left corner.
    b1, b2, b3 = width, width + height, 2 * width + height
    e0, e1, e2, e3 = s < b1, (s >= b1) & (s < b2), (s >= b2) & (s < b3), s >= b3
    x = np.select([e0, e1, e2, e3], [s, width, width - (s - b2), 0.0])
    y = np.select([e0, e1, e2, e3], [0.0, s - b1, height, height - (s - b3)])
    vx = np.select([e0, e1, e2, e3], [speed, 0.0, -speed, 0.0])
    vy = np.select([e0, e1, e2, e3], [0.0, speed, 0.0, -speed])
    corner = c - np.array([width / 2, height / 2])
    pos = np.stack([x, y], axis=-1) + corner[:, None, :]
    vel = np.stack([vx, vy], axis=-1)
    return pos, vel


def circle(c, u0, t, radius: float, speed: float):
    omega = speed / radius
    theta = 2 * np.pi * u0[:, None] + omega * t[None, :]
    pos = c[:, None, :] + radius * _unit(theta)
    vel = speed * _unit_perp(theta)
    return pos, vel


def donut(c, u0, t, radius: float, ripple: float, lobes: int, speed: float):
    omega = speed / radius
    theta = 2 * np.pi * u0[:, None] + omega * t[None, :]
    r = radius + ripple * np.sin(lobes * theta)
    dr = ripple * lobes * np.cos(lobes * theta) * omega
    pos = c[:, None, :] + r[..., None] * _unit(theta)
    vel = dr[..., None] * _unit(theta) + (r * omega)[..., None] * _unit_perp(theta)
    return pos, vel
