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
    # the first 600 s of Plaza1's 1934 s: iSAM2's cost grows about quadratically here (a
    # static beacon leaves the robot's track loosely tied, so relinearization reaches far
    # back: 1.3 s for 288 epochs, 6.0 s for 580, measured)
    (
        "plaza1",
        [
            "dataset",
            "plaza",
            "--name",
            "Plaza1",
            "--range-std",
            "0.3",
            "--q",
            "0.05",
            "--duration",
            "600",
        ],
    ),
]


def reading(rmse: pd.DataFrame, anees: pd.DataFrame) -> list[str]:
    out = []
    for case in rmse.index:
        r, a = rmse.loc[case], anees.loc[case]
        better = [e for e in anees.columns if e != "a2-only" and r[e] < r["a2-only"]]
        worse = [e for e in anees.columns if e != "a2-only" and r[e] >= r["a2-only"]]
        over = [e for e in anees.columns if a[e] > 10]
        out.append(
            f"- `{case}`: `ut-sci` {r['ut-sci']:.2f} m against `a2-only` {r['a2-only']:.2f} m "
            f"({r['ut-sci'] / r['a2-only']:.2f}x) and `isam2` {r['isam2']:.2f} m; "
            f"below A2 alone: {', '.join(better) or 'none'}"
            + (f"; not below: {', '.join(worse)}" if worse else "")
            + f". ANEES of `ut-sci` {a['ut-sci']:.2f}, `ut-ci` {a['ut-ci']:.2f}; "
            f"overconfident (ANEES > 10): {', '.join(over) or 'none'}."
        )
    return out


def main_report() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--force", action="store_true", help="recompute cases already in reports/")
    a = ap.parse_args()
    rows, lines = [], []
    for name, argv in CASES:
        out = OUT / name
        cmd = [*argv, "--runs", str(a.runs), "--out", str(out)]
        t0 = time.perf_counter()
        if a.force or not (out / "summary.csv").exists():
            if main(cmd) != 0:
                raise SystemExit(f"{name} failed")
            (out / "SECONDS").write_text(f"{time.perf_counter() - t0:.0f}\n")
        seconds = (
            float((out / "SECONDS").read_text()) if (out / "SECONDS").exists() else float("nan")
        )
        s = pd.read_csv(out / "summary.csv").set_index("estimator")
        rows.append({"case": name, **{e: s.loc[e, "rmse_mean"] for e in s.index}})
        used = int(s["runs"].iloc[0])
        shown = [*argv, "--runs", str(used), "--out", f"reports/real_data/{name}"]
        shown = " ".join("../shared/data/mrclam7" if c == str(DATA) else c for c in shown)
        lines.append(f"- `{name}` ({seconds:.0f} s): `coopfg {shown}`")
    table = pd.DataFrame(rows).set_index("case")
    runs_per_case = {n: int(pd.read_csv(OUT / n / "summary.csv")["runs"].iloc[0]) for n, _ in CASES}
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
        "with 0.5 m and 0.2 m/s errors. Runs per case (they differ in the synthetic noise, "
        "seed 0): " + ", ".join(f"{n} {r}" for n, r in runs_per_case.items()) + ".",
        "",
        "## Mean per-run RMSE of A2's position [m]",
        "",
        table.to_markdown(floatfmt=".3f"),
        "",
        "## Position ANEES (ideal 2)",
        "",
        pd.DataFrame(anees).T.to_markdown(floatfmt=".2f"),
        "",
        "Reading (numbers from the tables above):",
        "",
        *reading(table, pd.DataFrame(anees).T),
        "",
        "The PCRLB rows are the CV model's bounds, not the recording's: where real motion is "
        "more predictable than a random walk over 60-120 s gaps, estimators undercut them. The "
        "odometry-driven motion model (real-data issue) is not implemented yet; every estimator "
        "here runs the CV model.",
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
