"""The Plaza range-only datasets in the gtsam wheel (Djugash & Singh, CMU): a lawn-mower
robot ranging to static UWB beacons, with ground truth.

``gtsam.utils.findExampleDataFile("<name>_.mat")`` holds ``GT`` (time, x, y, heading),
``TL`` (beacon id, x, y), ``TD`` (time, robot id, beacon id, range) and ``DR`` (time,
distance increment, heading increment; each over the interval ending at its time). Each
beacon becomes a static agent, its position known and fixed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coopfg.datasets.io import DatasetError, Odometry, RangeEvents, Recording, Track, in_time_order

ROBOT = "robot"


def beacon_name(i: int) -> str:
    return f"beacon{int(i)}"


def plaza_path(name: str) -> Path:
    import gtsam

    try:
        return Path(gtsam.utils.findExampleDataFile(f"{name}_.mat"))
    except (RuntimeError, ValueError, OSError):
        raise DatasetError(
            f"{name}: not a dataset shipped with gtsam (try Plaza1 or Plaza2)"
        ) from None


def load_plaza(name: str = "Plaza1", path: str | Path | None = None) -> Recording:
    """The robot, its beacons (static agents) and the ranges to each beacon."""
    from scipy.io import loadmat

    path = Path(path) if path is not None else plaza_path(name)
    try:
        m = loadmat(path)
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file") from None
    except (ValueError, OSError) as err:
        raise DatasetError(f"{path}: not a readable .mat file ({err})") from None
    for key, cols in (("GT", 4), ("TL", 3), ("TD", 4), ("DR", 3)):
        if key not in m:
            raise DatasetError(f"{path}: variable {key} missing")
        a = np.asarray(m[key], float)
        if a.ndim != 2 or a.shape[1] != cols:
            raise DatasetError(
                f"{path}: variable {key} should have {cols} columns, has shape {a.shape}"
            )
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            raise DatasetError(
                f"{path}: variable {key}, row {int(np.flatnonzero(bad)[0]) + 1}: NaN or infinite"
            )

    def ordered(key: str, key_columns: int = 1) -> np.ndarray:
        a = np.asarray(m[key], float)
        return in_time_order(a, np.arange(1, len(a) + 1), f"{path}[{key}]", key_columns)

    gt = ordered("GT")
    tracks = {ROBOT: Track(gt[:, 0], gt[:, 1:3], gt[:, 3])}
    static = set()
    for bid, x, y in np.asarray(m["TL"], float):
        tracks[beacon_name(bid)] = Track.static(np.array([x, y]), gt[0, 0], gt[-1, 0])
        static.add(beacon_name(bid))
    td = ordered("TD", key_columns=3)
    ranges = {}
    for bid in np.unique(td[:, 2]):
        sel = td[:, 2] == bid
        if beacon_name(bid) not in tracks:
            raise DatasetError(f"{path}: TD ranges to beacon {int(bid)}, which TL does not list")
        ranges[(beacon_name(bid), ROBOT)] = RangeEvents(
            td[sel, 0], td[sel, 3], np.full(sel.sum(), ROBOT)
        )
    dr = ordered("DR")
    # row i is the increment over (t_{i-1}, t_i]: as a rate it holds from t_{i-1}
    starts = np.r_[min(gt[0, 0], dr[0, 0]), dr[:-1, 0]]
    dt = dr[:, 0] - starts
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(dt > 0, dr[:, 1] / dt, 0.0)
        w = np.where(dt > 0, dr[:, 2] / dt, 0.0)
    return Recording(
        name=f"plaza:{name}",
        tracks=tracks,
        odometry={ROBOT: Odometry(starts, v, w, source=f"{path}[DR]")},
        ranges=ranges,
        static=static,
        notes=[f"{len(static)} beacons, {len(td)} ranges"],
    )
