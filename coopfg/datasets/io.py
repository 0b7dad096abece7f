"""Reading whitespace-separated numeric tables, with errors that name the file and line,
and the time-stamped structures every loader returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class DatasetError(ValueError):
    """A missing or malformed recording: the message names the file (and line)."""


def read_table(path: Path, columns: int, what: str) -> np.ndarray:
    """The numeric rows of ``path`` (``#`` lines and blank lines skipped), shape (n, columns).

    Every data line must hold exactly ``columns`` finite numbers; the first line that does
    not raises DatasetError("<file>:<line>: ...").
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file ({what})") from None
    except OSError as err:
        raise DatasetError(f"{path}: cannot read ({err.strerror})") from None
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        if len(parts) != columns:
            raise DatasetError(
                f"{path}:{lineno}: expected {columns} columns ({what}), "
                f"found {len(parts)}: {s[:60]!r}"
            )
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise DatasetError(f"{path}:{lineno}: not a number in {s[:60]!r} ({what})") from None
        if not all(np.isfinite(vals)):
            raise DatasetError(f"{path}:{lineno}: NaN or infinite value in {s[:60]!r} ({what})")
        rows.append(vals)
    if not rows:
        raise DatasetError(f"{path}: no data lines ({what})")
    return np.asarray(rows, dtype=float)


@dataclass
class Track:
    """Ground truth of one agent: times (n,), positions (n, 2), headings (n,) [rad]."""

    t: np.ndarray
    xy: np.ndarray
    heading: np.ndarray

    def at(self, times: np.ndarray) -> np.ndarray:
        """Position and velocity [x, y, vx, vy] at ``times``, linearly interpolated; the
        velocity is the finite difference of the track (smoothed over ~0.5 s)."""
        x = np.interp(times, self.t, self.xy[:, 0])
        y = np.interp(times, self.t, self.xy[:, 1])
        h = 0.25
        vx = (
            np.interp(times + h, self.t, self.xy[:, 0])
            - np.interp(times - h, self.t, self.xy[:, 0])
        ) / (2 * h)
        vy = (
            np.interp(times + h, self.t, self.xy[:, 1])
            - np.interp(times - h, self.t, self.xy[:, 1])
        ) / (2 * h)
        return np.stack([x, y, vx, vy], axis=-1)

    def heading_at(self, times: np.ndarray) -> np.ndarray:
        """Heading [rad] at ``times``, interpolated on the unwrapped (continuous) angle."""
        return np.interp(times, self.t, np.unwrap(self.heading))

    @classmethod
    def static(cls, xy: np.ndarray, t0: float, t1: float) -> Track:
        """A beacon: an agent whose position is known and never changes."""
        xy = np.asarray(xy, float)
        return cls(np.array([t0, t1]), np.stack([xy, xy]), np.zeros(2))


@dataclass
class Odometry:
    """Forward speed [m/s] and turn rate [rad/s] commands/measurements over time."""

    t: np.ndarray
    v: np.ndarray
    w: np.ndarray


@dataclass
class RangeEvents:
    """Time-stamped ranges between two agents, sorted by time."""

    t: np.ndarray
    r: np.ndarray
    source: np.ndarray  # which agent measured it (name), for the record


@dataclass
class Recording:
    """What a loader returns: truth tracks, odometry and the ranges between a pair."""

    name: str
    tracks: dict[str, Track]
    odometry: dict[str, Odometry] = field(default_factory=dict)
    ranges: dict[tuple[str, str], RangeEvents] = field(default_factory=dict)
    static: set[str] = field(default_factory=set)
    notes: list[str] = field(default_factory=list)

    def pair_ranges(self, a: str, b: str) -> RangeEvents:
        """The ranges between agents ``a`` and ``b``, stored under either order."""
        for key in ((a, b), (b, a)):
            if key in self.ranges:
                return self.ranges[key]
        raise DatasetError(f"{self.name}: no ranges between {a} and {b}")

    @property
    def t0(self) -> float:
        return max(tr.t[0] for n, tr in self.tracks.items() if n not in self.static)

    @property
    def t1(self) -> float:
        return min(tr.t[-1] for n, tr in self.tracks.items() if n not in self.static)
