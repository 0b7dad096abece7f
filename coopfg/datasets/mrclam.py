"""UTIAS MR.CLAM (Leung, Halpern, Barfoot, Liu, IJRR 30(8), 2011): any directory in its
format, any pair or team of its robots. See ``shared/data/README.md`` for the format and citation.

Inter-robot ranges are the rows of ``RobotK_Measurement.dat`` whose barcode is the other
robot's. Both directions are merged (range is symmetric), each direction first
de-duplicated: the camera pipeline repeats its last value at successive timestamps, so a
row equal to the previous row of the same observer is dropped. Where both robots report at
the same instant (within 1 ms) the first is kept, so every event has its own time.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from coopfg.datasets.io import (
    DatasetError,
    Odometry,
    RangeEvents,
    Recording,
    Track,
    in_time_order,
    read_table,
)

ROBOTS = (1, 2, 3, 4, 5)
SAME_INSTANT = 1e-3  # [s]


def robot_name(k: int) -> str:
    return f"robot{k}"


def read_barcodes(root: Path) -> dict[int, int]:
    rows = read_table(root / "Barcodes.dat", 2, "subject, barcode")
    return {int(s): int(b) for s, b in rows}


def _timed_rows(path: Path, columns: int, what: str, key_columns: int = 1) -> np.ndarray:
    rows, lines = read_table(path, columns, what, with_lines=True)
    return in_time_order(rows, lines, str(path), key_columns)


def read_track(root: Path, k: int) -> Track:
    rows = _timed_rows(root / f"Robot{k}_Groundtruth.dat", 4, "time, x, y, heading")
    return Track(rows[:, 0], rows[:, 1:3], rows[:, 3])


def read_odometry(root: Path, k: int) -> Odometry:
    path = root / f"Robot{k}_Odometry.dat"
    rows = _timed_rows(path, 3, "time, forward velocity, angular velocity")
    return Odometry(rows[:, 0], rows[:, 1], rows[:, 2], source=str(path))


def _measurements(root: Path, observer: int) -> np.ndarray:
    """Every row (time, barcode, range, bearing) of ``observer``'s measurement file."""
    path = root / f"Robot{observer}_Measurement.dat"
    return _timed_rows(path, 4, "time, barcode, range, bearing", key_columns=2)


def _ranges_seen(rows: np.ndarray, target_barcode: int) -> np.ndarray:
    """(time, range) of the rows whose barcode is ``target_barcode``, repeats dropped."""
    mine = rows[rows[:, 1] == target_barcode]
    if mine.shape[0] > 1:
        repeat = np.r_[False, mine[1:, 2] == mine[:-1, 2]]
        mine = mine[~repeat]
    return mine[:, [0, 2]]  # time, range


def merge_ranges(a: np.ndarray, b: np.ndarray, names: tuple[str, str]) -> RangeEvents:
    """Both directions (time, range) in time order; one event per instant."""
    t = np.r_[a[:, 0], b[:, 0]]
    r = np.r_[a[:, 1], b[:, 1]]
    src = np.r_[np.full(len(a), names[0]), np.full(len(b), names[1])]
    order = np.argsort(t, kind="stable")
    t, r, src = t[order], r[order], src[order]
    keep = np.r_[True, np.diff(t) > SAME_INSTANT] if t.size else np.zeros(0, bool)
    return RangeEvents(t[keep], r[keep], src[keep])


def load_mrclam(root: str | Path, a1: int, a2: int) -> Recording:
    """Truth, odometry and the merged ranges of robots ``a1`` and ``a2`` under ``root``."""
    if a1 == a2:
        raise DatasetError(f"robot {a1}: a1 and a2 must be two different robots")
    rec = load_mrclam_team(root, (a1, a2))
    rec.name = f"mrclam:{Path(root).name}:{a1}-{a2}"
    return rec


def load_mrclam_team(root: str | Path, robots: Sequence[int] = ROBOTS) -> Recording:
    """Truth, odometry and the merged ranges of every pair of ``robots`` (in that order:
    the ranges of robots i and j, i listed first, are stored under (robot i, robot j))."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such directory (an MR.CLAM dataset)")
    for k in robots:
        if k not in ROBOTS:
            raise DatasetError(f"robot {k}: MR.CLAM robots are 1 to 5")
    if len(set(robots)) != len(robots) or len(robots) < 2:
        raise DatasetError(f"robots {list(robots)}: give two or more different robots")
    barcodes = read_barcodes(root)
    for k in robots:
        if k not in barcodes:
            raise DatasetError(f"{root / 'Barcodes.dat'}: no barcode for subject {k}")
    rows = {k: _measurements(root, k) for k in robots}
    ranges, notes = {}, []
    for i, a in enumerate(robots):
        for b in robots[i + 1:]:
            na, nb = robot_name(a), robot_name(b)
            seen_by_a = _ranges_seen(rows[a], barcodes[b])
            seen_by_b = _ranges_seen(rows[b], barcodes[a])
            ranges[(na, nb)] = merge_ranges(seen_by_a, seen_by_b, (na, nb))
            notes.append(f"{len(seen_by_a)} ranges seen by {na}, {len(seen_by_b)} by {nb} after "
                         f"de-duplication; {len(ranges[(na, nb)].t)} merged events")  # fmt: skip
    return Recording(
        name=f"mrclam:{root.name}:{','.join(map(str, robots))}",
        tracks={robot_name(k): read_track(root, k) for k in robots},
        odometry={robot_name(k): read_odometry(root, k) for k in robots},
        ranges=ranges,
        notes=notes,
    )
