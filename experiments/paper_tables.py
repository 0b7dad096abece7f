"""The paper's five tables from its 40,000-run randomized pool, into ``reports/paper/``.

    python experiments/paper_tables.py [--runs 40000] [--workers 2]

is ``coopfg paper --runs N --workers W --out reports/paper`` (resumable: an interrupted run
computes only the missing chunks when started again). The calibration behind the pool's
two free parameters is ``experiments/calibrate_pool.py``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from coopfg.cli import main

OUT = Path(__file__).resolve().parents[1] / "reports" / "paper"

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40000)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    sys.exit(main(["paper", "--runs", str(a.runs), "--workers", str(a.workers), "--out", str(OUT)]))
