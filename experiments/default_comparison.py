"""The main job as a committed report: every estimator on the default scenario.

    python experiments/default_comparison.py [--runs N]

writes ``reports/default_comparison/`` (summary.csv, summary.md, nees.png, runs.csv,
epochs.csv, run_info.json) through ``coopfg compare``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from coopfg.cli import main

OUT = Path(__file__).resolve().parents[1] / "reports" / "default_comparison"

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    sys.exit(
        main(["compare", "--runs", str(a.runs), "--workers", str(a.workers), "--out", str(OUT)])
    )
