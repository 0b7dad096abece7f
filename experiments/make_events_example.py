"""Write ``tests/data/events_example/``: a small recording in the generic events format.

Three robots drive for 90 s around a static beacon; each robot reports odometry (forward
speed and turn rate) at 10 Hz, every pair of agents ranges about once a second, ``alpha``
has a position fix every second and the others one every ~20 s. Made from a fixed seed, so
running this again writes the same files; every file of the format is there, so the folder
doubles as its example (docs/recordings.md).

    python experiments/make_events_example.py
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from coopfg.simulation import se2

OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "events_example"
ROBOTS = {  # name: start pose [x, y, heading], forward speed [m/s], turn rate [rad/s]
    "alpha": ([0.0, -6.0, 0.0], 0.6, 0.10),
    "bravo": ([6.0, 2.0, 2.0], 0.5, -0.08),
    "charlie": ([-5.0, 3.0, -1.2], 0.7, 0.12),
}
BEACON = ("post", [1.0, 1.0])
DURATION, ODOM_RATE, TRUTH_RATE = 90.0, 10.0, 10.0
RANGE_STD, ODOM_SPEED_STD, ODOM_TURN_STD = 0.1, 0.03, 0.01


def write(name: str, header: list[str], rows: list[list]) -> None:
    with open(OUT / name, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def main() -> None:
    rng = np.random.default_rng(20261215)
    OUT.mkdir(parents=True, exist_ok=True)
    t_odo = np.arange(0.0, DURATION + 1e-9, 1 / ODOM_RATE)
    t_truth = np.arange(0.0, DURATION + 1e-9, 1 / TRUTH_RATE)
    truth_rows, odom_rows, fix_rows, poses = [], [], [], {}
    for name, (start, v0, w0) in ROBOTS.items():
        # commands that vary slowly; the truth is their exact arcs, the odometry a noisy copy
        v = v0 * (1 + 0.3 * np.sin(2 * np.pi * t_odo / 45 + rng.uniform(0, 6)))
        w = w0 * (1 + 0.5 * np.cos(2 * np.pi * t_odo / 30 + rng.uniform(0, 6)))
        rel = se2.dead_reckon(t_odo, v, w, t_truth)
        pose = se2.compose(np.broadcast_to(np.asarray(start, float), rel.shape), rel)
        poses[name] = pose
        truth_rows += [[f"{t:.2f}", name, f"{x:.4f}", f"{y:.4f}", f"{se2.wrap(h):.4f}"]
                       for t, (x, y, h) in zip(t_truth, pose, strict=True)]  # fmt: skip
        odom_rows += [[f"{t:.2f}", name, f"{a:.4f}", f"{b:.4f}"] for t, a, b in zip(
            t_odo, v + ODOM_SPEED_STD * rng.standard_normal(v.size),
            w + ODOM_TURN_STD * rng.standard_normal(w.size), strict=True)]  # fmt: skip
        period = 1.0 if name == "alpha" else 20.0
        std = 0.05 if name == "alpha" else 0.5
        phase = 0.0 if name == "alpha" else rng.uniform(0, 5)
        for t in np.arange(period, DURATION, period) + phase:
            k = int(round(t * TRUTH_RATE))
            x, y = pose[k, :2] + std * rng.standard_normal(2)
            fix_rows.append([f"{t_truth[k]:.2f}", name, f"{x:.4f}", f"{y:.4f}", f"{std:g}"])
    bx, by = BEACON[1]
    truth_rows.append(["0.00", BEACON[0], f"{bx:.4f}", f"{by:.4f}", "0.0000"])
    positions = {n: p[:, :2] for n, p in poses.items()} | {BEACON[0]: np.array([[bx, by]])}
    range_rows = []
    names = list(positions)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            measurer = a if a != BEACON[0] else b
            other = b if measurer == a else a
            times = np.arange(rng.uniform(0.2, 1.0), DURATION, 1.0)
            times = times[rng.random(times.size) > 0.1]  # about one in ten lost
            for t in times:
                k = int(round(t * TRUTH_RATE))
                pa = positions[a][min(k, len(positions[a]) - 1)]
                pb = positions[b][min(k, len(positions[b]) - 1)]
                r = np.hypot(*(pa - pb)) + RANGE_STD * rng.standard_normal()
                range_rows.append([f"{t_truth[k]:.2f}", measurer, other, f"{max(r, 0):.4f}"])
    range_rows.sort(key=lambda row: float(row[0]))
    fix_rows.sort(key=lambda row: float(row[0]))
    write("agents.csv", ["agent", "static"], [[n, 0] for n in ROBOTS] + [[BEACON[0], 1]])
    write("truth.csv", ["time", "agent", "x", "y", "heading"], truth_rows)
    write("ranges.csv", ["time", "from", "to", "range"], range_rows)
    write("odometry.csv", ["time", "agent", "v", "omega"], odom_rows)
    write("fixes.csv", ["time", "agent", "x", "y", "std"], fix_rows)
    print(f"wrote {OUT}: {len(truth_rows)} truth rows, {len(range_rows)} ranges, "
          f"{len(odom_rows)} odometry rows, {len(fix_rows)} fixes")


if __name__ == "__main__":
    main()
