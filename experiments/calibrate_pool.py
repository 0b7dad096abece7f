"""The calibration behind ``coopfg.runners.paper.CALIBRATED``: A2's fix interval and CV q.

The paper is silent on both. This sweep runs ``ut-sci`` on the first N runs of the pool for
each candidate pair and reports the pooled mean per-run RMSE beside the paper's 3.86 m, with
the range- and positioning-noise effects, so that the choice (the pair whose pooled mean is
closest to the paper's) is visible. The trends are not tuned: they come out of the model.

    python experiments/calibrate_pool.py [--runs 2000]

writes ``reports/paper/CALIBRATION.md`` and ``calibration.csv``.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import pandas as pd

from coopfg.config import FilterConfig
from coopfg.runners.montecarlo import run_monte_carlo
from coopfg.runners.paper import CALIBRATED, PAPER_POOLED_MEAN, TABLES, paper_table, pool_config

OUT = Path(__file__).resolve().parents[1] / "reports" / "paper"
INTERVALS = (3, 5, 8, 10)
QS = (0.05, 0.1, 0.2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2000)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    rows = []
    t0 = time.perf_counter()
    for interval, q in itertools.product(INTERVALS, QS):
        cfg = pool_config(a2_fix_interval=interval, q=q)
        res = run_monte_carlo(
            cfg, FilterConfig(), ["ut-sci"], a.runs, seed=0, chunk_size=250,
            workers=a.workers, progress=False, pcrlb=False,
        )  # fmt: skip
        runs = res.runs
        tables = {s.name: paper_table(s, runs).set_index("metric") for s in TABLES}

        def effect(name: str, tables=tables) -> float:
            m = tables[name].loc["Mean Error (m)"].dropna()
            return float(m.iloc[-1] - m.iloc[0])

        rows.append({
            "a2_fix_interval": interval, "q": q, "pooled_mean": runs["rmse"].mean(),
            "range_effect": effect("table_range_noise"),
            "positioning_effect": effect("table_positioning_noise"),
        })  # fmt: skip
        print(rows[-1], flush=True)
    df = pd.DataFrame(rows)
    df["distance_to_paper"] = (df["pooled_mean"] - PAPER_POOLED_MEAN).abs()
    OUT.mkdir(parents=True, exist_ok=True)
    df.to_csv(OUT / "calibration.csv", index=False)
    best = df.loc[df["distance_to_paper"].idxmin()]
    text = [
        "# Calibration of the pool",
        "",
        f"`python experiments/calibrate_pool.py --runs {a.runs}` "
        f"({time.perf_counter() - t0:.0f} s): "
        f"`ut-sci` on the first {a.runs} runs of the pool (seed 0, 400 epochs) for each pair of "
        "A2 fix interval [epochs] and CV density q [m²/s³], the two parameters the paper is "
        f"silent on. Target: the paper's pooled mean per-run RMSE, {PAPER_POOLED_MEAN:.2f} m. "
        "Effects are the mean error at 3σ minus at 0σ of the range- and positioning-noise "
        "tables (paper: +2.26 m and +8.37 m); they are reported, not tuned.",
        "",
        df.to_markdown(index=False, floatfmt=".3f"),
        "",
        f"Closest: a2_fix_interval = {int(best['a2_fix_interval'])}, q = {best['q']:g} "
        f"(pooled mean {best['pooled_mean']:.2f} m). In use (`coopfg.runners.paper.CALIBRATED`): "
        f"{CALIBRATED}.",
        "",
    ]
    (OUT / "CALIBRATION.md").write_text("\n".join(text))


if __name__ == "__main__":
    main()
