"""The generic recording format: a folder of CSV files any user can write from their own data.

Read by :func:`read_events` (``coopfg dataset events --root DIR``), written by
:func:`write_events` (``coopfg dataset export``); the MR.CLAM and Plaza loaders build the
same in-memory :class:`~coopfg.datasets.io.Recording`, so any recording can be exported and
read back unchanged. Each file has a header line naming its columns (any order; ``#`` lines
and blank lines are skipped):

- ``truth.csv`` (required): ``time,agent,x,y[,heading]`` [s, name, m, m, rad]. Without a
  heading column the heading is the direction of motion (held while the agent stands still);
  a static agent may have a single row.
- ``ranges.csv`` (required): ``time,from,to,range`` [s, name, name, m]; ``from`` measured it.
- ``odometry.csv`` (optional): ``time,agent,v,omega`` [s, name, m/s, rad/s], each row held
  until that agent's next row.
- ``fixes.csv`` (optional): ``time,agent,x,y,std`` [s, name, m, m, m]: recorded position
  fixes; without the file, fixes are synthesised from the truth as for MR.CLAM and Plaza.
- ``agents.csv`` (optional): ``agent,static`` (1 for a beacon whose position is known,
  else 0); its order is the team's, else the order agents first appear in ``truth.csv``.

A missing file, column or value, a number that is not finite, an agent no truth row names,
or a range between an agent and itself is refused with :class:`DatasetError` naming the
file, the line and the problem; rows out of time order or repeated are repaired and said
(:class:`~coopfg.datasets.io.RecordingWarning`), as for the other loaders.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coopfg.datasets.io import (
    GROUP_NAMES,
    DatasetError,
    Fixes,
    Odometry,
    RangeEvents,
    Recording,
    Track,
    in_time_order,
)

#: file -> (required columns, optional columns); the numeric ones are every column not
#: naming an agent
FILES = {
    "truth.csv": (("time", "agent", "x", "y"), ("heading",)),
    "ranges.csv": (("time", "from", "to", "range"), ()),
    "odometry.csv": (("time", "agent", "v", "omega"), ()),
    "fixes.csv": (("time", "agent", "x", "y", "std"), ()),
    "agents.csv": (("agent", "static"), ()),
}
NAME_COLUMNS = ("agent", "from", "to")
REQUIRED_FILES = ("truth.csv", "ranges.csv")


@dataclass
class Table:
    """The rows of one CSV file: the numeric columns (n, c), the name columns and each row's
    line number, for messages."""

    path: Path
    numbers: dict[str, np.ndarray]
    names: dict[str, list[str]]
    lines: np.ndarray

    def where(self, row: int) -> str:
        return f"{self.path}:{self.lines[row]}"


def _read_csv(path: Path) -> Table:
    """One file of the format (module docstring), every value checked."""
    required, optional = FILES[path.name]
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file (needs columns {','.join(required)})") from None
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not text (undecodable bytes)") from None
    except OSError as err:
        raise DatasetError(f"{path}: cannot read ({err.strerror or err})") from None
    rows = [(n, r) for n, r in enumerate(csv.reader(io.StringIO(text)), start=1)
            if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]  # fmt: skip
    if not rows:
        raise DatasetError(f"{path}: empty (needs a header line {','.join(required)})")
    head_line, header = rows[0]
    header = [c.strip() for c in header]
    allowed = (*required, *optional)
    for c in header:
        if c not in allowed:
            raise DatasetError(f"{path}:{head_line}: unknown column {c!r} (the columns are "
                               f"{','.join(required)}" + (f"[,{','.join(optional)}]" if optional
                                                          else "") + ")")  # fmt: skip
    if len(set(header)) != len(header):
        raise DatasetError(f"{path}:{head_line}: a column is named twice in {','.join(header)}")
    for c in required:
        if c not in header:
            raise DatasetError(f"{path}:{head_line}: no column {c!r} (needs {','.join(required)})")
    body = rows[1:]
    if not body:
        raise DatasetError(f"{path}: no data lines after the header")
    numeric = [c for c in header if c not in NAME_COLUMNS]
    numbers = {c: np.empty(len(body)) for c in numeric}
    names: dict[str, list[str]] = {c: [] for c in header if c in NAME_COLUMNS}
    for i, (lineno, raw) in enumerate(body):
        if len(raw) != len(header):
            raise DatasetError(f"{path}:{lineno}: expected {len(header)} values "
                               f"({','.join(header)}), found {len(raw)}")  # fmt: skip
        for c, value in zip(header, raw, strict=True):
            value = value.strip()
            if c in NAME_COLUMNS:
                if not value:
                    raise DatasetError(f"{path}:{lineno}: empty {c} name")
                if value in GROUP_NAMES:
                    raise DatasetError(f"{path}:{lineno}: {c} {value!r}: an agent may not be "
                                       f"named {', '.join(GROUP_NAMES)} (result groups)")
                names[c].append(value)
                continue
            try:
                v = float(value)
            except ValueError:
                raise DatasetError(f"{path}:{lineno}: {c}: not a number ({value[:40]!r})") from None
            if not np.isfinite(v):
                raise DatasetError(f"{path}:{lineno}: {c}: NaN or infinite ({value!r})")
            numbers[c][i] = v
    return Table(path, numbers, names, np.array([n for n, _ in body]))


def _check_range(table: Table, column: str, ok, allowed: str) -> None:
    bad = np.flatnonzero(~ok(table.numbers[column]))
    if bad.size:
        raise DatasetError(f"{table.where(bad[0])}: {column} must be {allowed} "
                           f"(got {table.numbers[column][bad[0]]:g})")  # fmt: skip


def _check_agents(table: Table, column: str, known: dict[str, int]) -> None:
    for i, name in enumerate(table.names[column]):
        if name not in known:
            raise DatasetError(f"{table.where(i)}: {column} {name!r} has no row in truth.csv "
                               f"(agents: {', '.join(known)})")  # fmt: skip


def _per_agent(table: Table, agent: str, columns: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The rows of ``agent`` as (n, columns) with time first, in time order (repairs said)."""
    sel = np.asarray(table.names["agent"], dtype=object) == agent
    rows = np.stack([table.numbers[c][sel] for c in columns], axis=1)
    lines = table.lines[sel]
    return in_time_order(rows, lines, str(table.path)), lines


def _heading_of_motion(xy: np.ndarray) -> np.ndarray:
    """The direction of motion at each row (the step to the next row; the last row and any
    standing-still step hold the heading before them, the first such steps the first one)."""
    step = np.diff(xy, axis=0)
    moving = np.hypot(step[:, 0], step[:, 1]) > 1e-9
    heading = np.zeros(len(xy))
    if not moving.any():
        return heading
    angles = np.arctan2(step[:, 1], step[:, 0])
    idx = np.maximum.accumulate(np.where(moving, np.arange(len(step)), -1))
    idx = np.where(idx < 0, np.flatnonzero(moving)[0], idx)
    heading[:-1] = angles[idx]
    heading[-1] = heading[-2]
    return heading


def _agents_table(root: Path) -> dict[str, bool] | None:
    path = root / "agents.csv"
    if not path.exists():
        return None
    table = _read_csv(path)
    _check_range(table, "static", lambda v: (v == 0) | (v == 1), "0 or 1")
    out: dict[str, bool] = {}
    for i, name in enumerate(table.names["agent"]):
        if name in out:
            raise DatasetError(f"{table.where(i)}: agent {name!r} listed twice")
        out[name] = bool(table.numbers["static"][i])
    return out


def read_events(root: str | Path) -> Recording:
    """The recording in the folder ``root`` (module docstring)."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such directory (a recording in the events format)")
    listed = _agents_table(root)
    truth = _read_csv(root / "truth.csv")
    order = list(dict.fromkeys(listed or [])) + list(dict.fromkeys(truth.names["agent"]))
    order = list(dict.fromkeys(order))
    known = {a: i for i, a in enumerate(order)}
    static = {a for a, s in (listed or {}).items() if s}
    seen = set(truth.names["agent"])
    for a in order:
        if a not in seen:
            raise DatasetError(f"{root / 'agents.csv'}: agent {a!r} has no row in truth.csv")
    has_heading = "heading" in truth.numbers
    tracks: dict[str, Track] = {}
    for a in order:
        cols = ("time", "x", "y", "heading") if has_heading else ("time", "x", "y")
        rows, lines = _per_agent(truth, a, cols)
        if a in static:
            if np.ptp(rows[:, 1:3], axis=0).max() > 0:
                moved = lines[np.flatnonzero(np.any(rows[:, 1:3] != rows[0, 1:3], axis=1))[0]]
                raise DatasetError(f"{truth.path}:{moved}: agent {a!r} is static (agents.csv) "
                                   "but its position changes here")  # fmt: skip
            continue
        if len(rows) < 2:
            raise DatasetError(f"{truth.path}:{lines[0]}: agent {a!r} has one truth row; a "
                               "moving agent needs two or more (or static 1 in agents.csv)")
        heading = rows[:, 3] if has_heading else _heading_of_motion(rows[:, 1:3])
        tracks[a] = Track(rows[:, 0], rows[:, 1:3], heading)
    moving = [tr for tr in tracks.values()]
    if not moving:
        raise DatasetError(f"{truth.path}: every agent is static; a recording needs one that moves")
    t_first = min(tr.t[0] for tr in moving)
    t_last = max(tr.t[-1] for tr in moving)
    for a in order:
        if a in static:
            rows, _ = _per_agent(truth, a, ("time", "x", "y"))
            tracks[a] = Track.static(rows[0, 1:3], t_first, t_last)
    tracks = {a: tracks[a] for a in order}

    ranges_table = _read_csv(root / "ranges.csv")
    for c in ("from", "to"):
        _check_agents(ranges_table, c, known)
    _check_range(ranges_table, "range", lambda v: v >= 0, ">= 0 m")
    src, dst = ranges_table.names["from"], ranges_table.names["to"]
    for i, (a, b) in enumerate(zip(src, dst, strict=True)):
        if a == b:
            raise DatasetError(f"{ranges_table.where(i)}: a range from {a!r} to itself")
    i = np.array([known[a] for a in src], dtype=np.int64)
    j = np.array([known[b] for b in dst], dtype=np.int64)
    first, second = np.minimum(i, j), np.maximum(i, j)  # the pair, in the team's order
    pair_id = first * len(order) + second
    ranges: dict[tuple[str, str], RangeEvents] = {}
    for pid in np.unique(pair_id):  # ascending: pairs in the team's order
        sel = pair_id == pid
        pair = (order[pid // len(order)], order[pid % len(order)])
        rows = np.stack([ranges_table.numbers["time"][sel], ranges_table.numbers["range"][sel],
                         (i[sel] == first[sel]).astype(float)], axis=1)  # fmt: skip
        rows = in_time_order(rows, ranges_table.lines[sel], str(ranges_table.path))
        source = np.where(rows[:, 2] == 1, pair[0], pair[1])
        ranges[pair] = RangeEvents(rows[:, 0], rows[:, 1], source)

    odometry: dict[str, Odometry] = {}
    path = root / "odometry.csv"
    if path.exists():
        table = _read_csv(path)
        _check_agents(table, "agent", known)
        for a in dict.fromkeys(table.names["agent"]):
            if a in static:
                continue
            rows, _ = _per_agent(table, a, ("time", "v", "omega"))
            odometry[a] = Odometry(rows[:, 0], rows[:, 1], rows[:, 2], source=str(path))

    fixes: dict[str, Fixes] = {}
    path = root / "fixes.csv"
    if path.exists():
        table = _read_csv(path)
        _check_agents(table, "agent", known)
        _check_range(table, "std", lambda v: v > 0, "> 0 m")
        for a in dict.fromkeys(table.names["agent"]):
            rows, _ = _per_agent(table, a, ("time", "x", "y", "std"))
            fixes[a] = Fixes(rows[:, 0], rows[:, 1:3], rows[:, 3])

    counts = ", ".join(f"{a}-{b} {len(ev.t)}" for (a, b), ev in ranges.items())
    notes = [f"{len(order)} agents ({len(static)} static), ranges per pair: {counts}",
             "odometry of " + (", ".join(odometry) or "no agent"),
             "recorded fixes of " + ", ".join(fixes) if fixes else "no fixes.csv: fixes are "
             "synthesised from the truth"]  # fmt: skip
    return Recording(name=f"events:{root.name}", tracks=tracks, odometry=odometry,
                     ranges=ranges, static=static, notes=notes, fixes=fixes)  # fmt: skip


def default_anchors(rec: Recording, agents: list[str], period: float) -> list[str]:
    """The anchors ``coopfg dataset events`` takes without ``--anchors``: the static agents
    and those whose recorded fixes come, on median, at least once a ``period`` [s]; the
    first agent where none is."""

    def fixed_often(a: str) -> bool:
        f = rec.fixes.get(a)
        return f is not None and f.t.size > 1 and np.median(np.diff(f.t)) <= period

    return [a for a in agents if a in rec.static or fixed_often(a)] or agents[:1]


def _number(v: float) -> str:
    """The shortest text that reads back as exactly ``v``."""
    return repr(float(v))


def write_events(rec: Recording, root: str | Path) -> list[Path]:
    """``rec`` as a folder in the format (module docstring); the files written. Numbers are
    written in full precision, so :func:`read_events` gives back the same recording."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    written = []

    def table(name: str, header: tuple[str, ...], rows) -> None:
        path = root / name
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(header)
            w.writerows(rows)
        written.append(path)

    table("agents.csv", ("agent", "static"),
          ((a, int(a in rec.static)) for a in rec.tracks))  # fmt: skip
    table("truth.csv", ("time", "agent", "x", "y", "heading"), (
        (_number(t), a, _number(x), _number(y), _number(h))
        for a, tr in rec.tracks.items()
        for t, (x, y), h in zip(tr.t[:1] if a in rec.static else tr.t, tr.xy, tr.heading,
                                strict=False)
    ))  # fmt: skip
    events = []
    for (a, b), ev in rec.ranges.items():
        for t, r, s in zip(ev.t, ev.r, ev.source, strict=True):
            events.append((float(t), s, b if s == a else a, float(r)))
    events.sort(key=lambda e: e[0])
    table("ranges.csv", ("time", "from", "to", "range"),
          ((_number(t), s, o, _number(r)) for t, s, o, r in events))  # fmt: skip
    if rec.odometry:
        table("odometry.csv", ("time", "agent", "v", "omega"), (
            (_number(t), a, _number(v), _number(w))
            for a, od in rec.odometry.items() for t, v, w in zip(od.t, od.v, od.w, strict=True)
        ))  # fmt: skip
    if rec.fixes:
        table("fixes.csv", ("time", "agent", "x", "y", "std"), (
            (_number(t), a, _number(x), _number(y), _number(s))
            for a, f in rec.fixes.items() for t, (x, y), s in zip(f.t, f.xy, f.std, strict=True)
        ))  # fmt: skip
    return written
