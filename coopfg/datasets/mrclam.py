"""UTIAS MR.CLAM (Leung, Halpern, Barfoot, Liu, IJRR 30(8), 2011): any directory in its
format, any pair of its robots. See ``shared/data/README.md`` for the format and citation.

Inter-robot ranges are the rows of ``RobotK_Measurement.dat`` whose barcode is the other
robot's. Both directions are merged (range is symmetric), each direction first
de-duplicated: the camera pipeline repeats its last value at successive timestamps, so a
row equal to the previous row of the same observer is dropped. Where both robots report at
the same instant (within 1 ms) the first is kept, so every event has its own time.
"""

from __future__ import annotations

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


def _ranges_seen(root: Path, observer: int, target_barcode: int) -> np.ndarray:
    path = root / f"Robot{observer}_Measurement.dat"
    rows = _timed_rows(path, 4, "time, barcode, range, bearing", key_columns=2)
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
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such directory (an MR.CLAM dataset)")
    for k in (a1, a2):
        if k not in ROBOTS:
            raise DatasetError(f"robot {k}: MR.CLAM robots are 1 to 5")
    if a1 == a2:
        raise DatasetError(f"robot {a1}: a1 and a2 must be two different robots")
    barcodes = read_barcodes(root)
    for k in (a1, a2):
        if k not in barcodes:
            raise DatasetError(f"{root / 'Barcodes.dat'}: no barcode for subject {k}")
    n1, n2 = robot_name(a1), robot_name(a2)
    seen_by_1 = _ranges_seen(root, a1, barcodes[a2])
    seen_by_2 = _ranges_seen(root, a2, barcodes[a1])
    ranges = merge_ranges(seen_by_1, seen_by_2, (n1, n2))
    return Recording(
        name=f"mrclam:{root.name}:{a1}-{a2}",
        tracks={n1: read_track(root, a1), n2: read_track(root, a2)},
        odometry={n1: read_odometry(root, a1), n2: read_odometry(root, a2)},
        ranges={(n1, n2): ranges},
        notes=[
            f"{len(seen_by_1)} ranges seen by {n1}, {len(seen_by_2)} by {n2} after de-duplication; "
            f"{len(ranges.t)} merged events"
        ],
    )
