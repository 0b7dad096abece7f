"""Reading whitespace-separated numeric tables, with errors that name the file and line,
and the time-stamped structures every loader returns."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class DatasetError(ValueError):
    """A missing or malformed recording: the message names the file (and line)."""


class RecordingWarning(UserWarning):
    """Something in a recording that was repaired (sorted, de-duplicated, dropped) rather
    than refused: the message names the file, the line and the count. The command line
    prints each as one line on stderr."""


def read_table(
    path: Path, columns: int, what: str, with_lines: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The numeric rows of ``path`` (``#`` lines and blank lines skipped), shape (n, columns),
    and with ``with_lines`` the line number of each row.

    Every data line must hold exactly ``columns`` finite numbers in text; the first line
    that does not raises DatasetError("<file>:<line>: ...").
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file ({what})") from None
    except OSError as err:
        raise DatasetError(f"{path}: cannot read ({err.strerror or err})") from None
    rows, lines = [], []
    for lineno, raw in enumerate(data.splitlines(), start=1):
        try:
            line = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise DatasetError(f"{path}:{lineno}: not text (undecodable bytes) ({what})") from None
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
        lines.append(lineno)
    if not rows:
        raise DatasetError(f"{path}: no data lines ({what})")
    out = np.asarray(rows, dtype=float)
    return (out, np.asarray(lines)) if with_lines else out


def _repaired(where: str, lines: np.ndarray, what: str) -> None:
    """One RecordingWarning for the rows at ``lines`` of ``where``, if any: count, first."""
    if lines.size:
        warnings.warn(
            RecordingWarning(f"{where}:{lines[0]}: {lines.size} row(s) {what}"), stacklevel=3
        )


def in_time_order(
    rows: np.ndarray, lines: np.ndarray, where: str, key_columns: int = 1
) -> np.ndarray:
    """``rows`` (time first) sorted by time (stable), each repair said in one warning:
    rows earlier than the row before them (sorted), rows repeated exactly (dropped), and
    rows whose time (and the next ``key_columns - 1`` columns) repeats with other values
    (kept, in file order). ``lines`` are the rows' line numbers in ``where``."""
    t = rows[:, 0]
    back = np.flatnonzero(np.diff(t) < 0) + 1
    if back.size:
        gap = t[back[0] - 1] - t[back[0]]
        _repaired(where, lines[back], f"earlier than the row before them (the first {gap:.3g} "
                  "s back); sorted by time")  # fmt: skip
    order = np.argsort(t, kind="stable")
    rows, lines = rows[order], lines[order]
    same_key = np.all(rows[1:, :key_columns] == rows[:-1, :key_columns], axis=1)
    exact = same_key & np.all(rows[1:] == rows[:-1], axis=1)
    _repaired(where, lines[1:][exact], "repeating the row before them exactly; dropped")
    _repaired(where, lines[1:][same_key & ~exact], "whose time stamp repeats with other "
              "values; both rows kept in file order")  # fmt: skip
    return rows[np.r_[True, ~exact]]


#: A range longer than this factor times the diagonal of the area every agent's truth
#: covers, plus RANGE_MARGIN, cannot be a distance between two of them.
RANGE_SLACK, RANGE_MARGIN = 1.5, 10.0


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
    source: str = ""  # the file it came from, for messages


@dataclass
class RangeEvents:
    """Time-stamped ranges between two agents, sorted by time."""

    t: np.ndarray
    r: np.ndarray
    source: np.ndarray  # which agent measured it (name), for the record


@dataclass
class Fixes:
    """Recorded position fixes of one agent: times (n,), positions (n, 2), std (n,) [m]."""

    t: np.ndarray
    xy: np.ndarray
    std: np.ndarray


#: names a recording's agent may not have: the groups a team's results are reported under
GROUP_NAMES = ("anchors", "others", "team")


@dataclass
class Recording:
    """What a loader returns: every agent's truth track, the odometry of those that have it,
    the ranges between pairs of agents (keyed by the pair, each event naming who measured
    it), the static agents (beacons whose position is known) and, where recorded, fixes."""

    name: str
    tracks: dict[str, Track]
    odometry: dict[str, Odometry] = field(default_factory=dict)
    ranges: dict[tuple[str, str], RangeEvents] = field(default_factory=dict)
    static: set[str] = field(default_factory=set)
    notes: list[str] = field(default_factory=list)
    fixes: dict[str, Fixes] = field(default_factory=dict)

    def restricted(self, agents: list[str]) -> Recording:
        """The same recording with only ``agents`` (in that order) and what is theirs."""
        missing = [a for a in agents if a not in self.tracks]
        if missing:
            raise DatasetError(
                f"{self.name}: no agent {missing[0]!r} (has {', '.join(self.tracks)})"
            )
        keep = set(agents)
        return Recording(
            name=self.name,
            tracks={a: self.tracks[a] for a in agents},
            odometry={a: o for a, o in self.odometry.items() if a in keep},
            ranges={k: v for k, v in self.ranges.items() if set(k) <= keep},
            static=self.static & keep,
            notes=list(self.notes),
            fixes={a: f for a, f in self.fixes.items() if a in keep},
        )

    def between(self, t0: float, t1: float) -> Recording:
        """The same recording between times ``t0`` and ``t1`` only (the moving agents'
        truth and odometry, ranges and fixes; a static agent stays as it is): to calibrate
        on one part of a recording and check on another."""

        def cut(t):
            return (t >= t0) & (t <= t1)

        def track(name, tr):
            if name in self.static:
                return tr
            k = cut(tr.t)
            return Track(tr.t[k], tr.xy[k], tr.heading[k])

        def odo(o):
            k = cut(o.t)
            return Odometry(o.t[k], o.v[k], o.w[k], o.source)

        return Recording(
            name=f"{self.name}[{t0 - self.t0:.0f}-{t1 - self.t0:.0f} s]",
            tracks={n: track(n, tr) for n, tr in self.tracks.items()},
            odometry={n: odo(o) for n, o in self.odometry.items()},
            ranges={k: RangeEvents(e.t[cut(e.t)], e.r[cut(e.t)], e.source[cut(e.t)])
                    for k, e in self.ranges.items()},
            static=set(self.static), notes=list(self.notes),
            fixes={n: Fixes(f.t[cut(f.t)], f.xy[cut(f.t)], f.std[cut(f.t)])
                   for n, f in self.fixes.items()},
        )  # fmt: skip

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
        """The end of the span where every moving agent has truth and odometry."""
        ends = [tr.t[-1] for n, tr in self.tracks.items() if n not in self.static]
        ends += [od.t[-1] for n, od in self.odometry.items() if n not in self.static]
        return min(ends)

    def truth_end(self) -> float:
        return min(tr.t[-1] for n, tr in self.tracks.items() if n not in self.static)

    def range_limit(self) -> tuple[float, float]:
        """The longest range that can be a distance between two agents here, and the
        diagonal of the area every agent's truth covers: RANGE_SLACK x diagonal +
        RANGE_MARGIN (a corrupted value such as 1e6 m is longer)."""
        xy = np.concatenate([tr.xy for tr in self.tracks.values()])
        diagonal = float(np.hypot(*(xy.max(axis=0) - xy.min(axis=0))))
        return RANGE_SLACK * diagonal + RANGE_MARGIN, diagonal
