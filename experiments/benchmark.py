"""``coopfg bench`` into ``reports/bench.json`` (throughput ratios measured in one run).

python experiments/benchmark.py
"""

from __future__ import annotations

import sys
from pathlib import Path

from coopfg.cli import main

OUT = Path(__file__).resolve().parents[1] / "reports" / "bench.json"

if __name__ == "__main__":
    sys.exit(main(["bench", "--out", str(OUT)]))
