"""Recorded data through every estimator: MR.CLAM Dataset 7 (two robot pairs, each robot
in both roles) and Plaza1, into ``reports/real_data.md`` and ``reports/real_data/``.

    python experiments/real_data.py [--runs 10]

Each case is one ``coopfg dataset ...`` command (listed in the report). Fixes are
synthesised from the ground truth (there is no GNSS indoors): A1 every second (0.05 m), A2
every 60-120 s (0.5 m); ranges are the recorded ones. The motion model is the CV model
(the odometry-driven model of the real-data issue is not implemented yet).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd

from coopfg.cli import main

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "mrclam7"
OUT = ROOT / "reports" / "real_data"
CASES = [
    ("mrclam_1-2", ["dataset", "mrclam", "--root", str(DATA), "--a1", "1", "--a2", "2"]),
    ("mrclam_2-1", ["dataset", "mrclam", "--root", str(DATA), "--a1", "2", "--a2", "1"]),
    ("mrclam_1-3", ["dataset", "mrclam", "--root", str(DATA), "--a1", "1", "--a2", "3"]),
    ("mrclam_3-1", ["dataset", "mrclam", "--root", str(DATA), "--a1", "3", "--a2", "1"]),
    ("plaza1", ["dataset", "plaza", "--name", "Plaza1", "--range-std", "0.3", "--q", "0.05"]),
]


def main_report() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    a = ap.parse_args()
    rows, lines = [], []
    for name, argv in CASES:
        out = OUT / name
        cmd = [*argv, "--runs", str(a.runs), "--out", str(out)]
        t0 = time.perf_counter()
        if main(cmd) != 0:
            raise SystemExit(f"{name} failed")
        seconds = time.perf_counter() - t0
        s = pd.read_csv(out / "summary.csv").set_index("estimator")
        rows.append({"case": name, **{e: s.loc[e, "rmse_mean"] for e in s.index}})
        shown = " ".join(
            c if not c.startswith(str(ROOT.parent)) else "../shared/data/mrclam7" for c in cmd
        )
        shown = shown.replace(str(OUT), "reports/real_data")
        lines.append(f"- `{name}` ({seconds:.0f} s): `coopfg {shown}`")
    table = pd.DataFrame(rows).set_index("case")
    anees = {}
    for name, _ in CASES:
        s = pd.read_csv(OUT / name / "summary.csv").set_index("estimator")
        anees[name] = s["anees_pos"].dropna()
    text = [
        "# Recorded data",
        "",
        "MR.CLAM Dataset 7 (UTIAS; K. Y. K. Leung, Y. Halpern, T. D. Barfoot and H. H. T. Liu, "
        '"The UTIAS multi-robot cooperative localization and mapping dataset", IJRR 30(8), '
        "2011): camera ranges between two robots, Vicon ground truth. Plaza1 (Djugash & "
        "Singh, CMU, shipped with gtsam): a robot ranging to UWB beacons; the beacon with the "
        "most ranges is A1, a static agent whose position is known. Fixes are synthesised from "
        "the ground truth plus noise (no GNSS indoors): A1 every 1 s with 0.05 m, A2 every "
        "60-120 s with 0.5 m; the ranges are the recorded ones (filters told 0.1 m on MR.CLAM, "
        "0.3 m on Plaza); CV model, q = 0.01 (MR.CLAM) and 0.05 m²/s³ (Plaza); A2 starts "
        "with 0.5 m and 0.2 m/s errors. Each case has "
        f"{a.runs} runs differing in the synthetic noise (seed 0).",
        "",
        "## Mean per-run RMSE of A2's position [m]",
        "",
        table.to_markdown(floatfmt=".3f"),
        "",
        "## Position ANEES (ideal 2)",
        "",
        pd.DataFrame(anees).T.to_markdown(floatfmt=".2f"),
        "",
        "Reading: on real ranges every cooperative estimator beats A2 alone; the centralized "
        "and naive estimators are far overconfident (ANEES in the hundreds): the CV model is a "
        "poor description of robots that stop and turn in a 5 x 8 m arena, and one precise "
        "range (0.1 m) per event pulls hard along a single direction. `ut-sci` and `ut-ci` "
        "stay nearest their bounds. The PCRLB rows are the CV model's bounds, not the "
        "recording's: real motion is more predictable than a random walk over 60-120 s gaps, "
        "so estimators undercut them.",
        "",
        "## Commands",
        "",
        *lines,
        "",
        "Each directory under `real_data/` holds `summary.csv`, `summary.md`, `nees.png`, "
        "`trajectory_ut-sci.png`, `trajectory_a2-only.png`, `runs.csv`, `epochs.csv` and "
        "`run_info.json` (settings, seed, versions).",
        "",
    ]
    (ROOT / "reports" / "real_data.md").write_text("\n".join(text))


if __name__ == "__main__":
    main_report()
