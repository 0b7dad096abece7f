"""The consistency report: does each estimator's covariance tell the truth?

    python experiments/consistency_report.py [--runs 300] [--workers 2]

Runs every estimator on the same runs of three settings: the default scenario (agents on
their geometric paths, so the filters' CV model is only an approximation), the same with
the truth drawn from the CV model (the model is right, so a consistent estimator must sit in
its bounds), and the default scenario with the odometry-driven unicycle model (the
simulated odometry is the truth's increments with exactly the model's noise, so that model
is right too), and writes ``reports/consistency.md`` with ANEES over time against the
chi-square bounds (figures), the share of epochs inside the bounds, and the cost of
information reuse: every decentralized estimator against the centralized ``isam2``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from coopfg.config import FilterConfig, ScenarioConfig
from coopfg.estimator import available_estimators
from coopfg.montecarlo import BOUNDS, run_monte_carlo
from coopfg.plotting import plot_anees

REPORTS = Path(__file__).resolve().parents[1] / "reports"
DECENTRALIZED = ("ut-sci", "ut-ci", "naive-ut-kf", "naive-ekf", "a2-only")
SCENARIOS = {
    "paths": (
        "agents on their geometric paths (the default scenario)",
        ScenarioConfig(),
        FilterConfig(),
    ),
    "cv-truth": (
        "truth drawn from the CV model (the filters' model is exact)",
        ScenarioConfig(truth_motion="cv"),
        FilterConfig(),
    ),
    "unicycle": (
        "the unicycle model driven by odometry on the default paths (exact model)",
        ScenarioConfig(),
        FilterConfig(motion="unicycle"),
    ),
}


def _table(summary: pd.DataFrame) -> str:
    s = summary[~summary["estimator"].isin(BOUNDS)]
    out = pd.DataFrame(
        {
            "estimator": s["estimator"],
            "RMSE [m]": [
                f"{m:.3f} ± {h:.3f}" for m, h in zip(s["rmse_mean"], s["rmse_ci95"], strict=True)
            ],
            "RMSE / isam2": [
                f"{r:.3f} [{lo:.3f}, {hi:.3f}]"
                for r, lo, hi in zip(
                    s["rmse_vs_isam2"], s["rmse_vs_isam2_lo"], s["rmse_vs_isam2_hi"], strict=True
                )
            ],
            "ANEES pos [bounds]": [
                f"{a:.2f} [{lo:.3f}, {hi:.3f}]"
                for a, lo, hi in zip(
                    s["anees_pos"], s["anees_pos_lo"], s["anees_pos_hi"], strict=True
                )
            ],
            "epochs in 95% bounds": s["epochs_in_bounds_pos"].map("{:.0%}".format),
            "ANEES full (ideal: state size)": s["anees_full"].map("{:.2f}".format),
            "range NIS (ideal 1)": s["anis_range"].map(lambda v: "-" if pd.isna(v) else f"{v:.2f}"),
        }
    )
    return out.to_markdown(index=False)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    out_dir = REPORTS / "consistency"
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Consistency report",
        "",
        f"Made by `python experiments/consistency_report.py --runs {a.runs}`: every estimator "
        f"on the same {a.runs} runs (seed 0, 400 epochs) of each scenario. ANEES: position "
        "NEES averaged over runs (ideal 2); the grey band is the two-sided 95% chi-square "
        f"band for {a.runs} runs at one epoch, and 'epochs in bounds' the share of epochs whose "
        "ANEES lies in it (95% for a consistent estimator, less where epochs are correlated). "
        "The bounds in brackets are those of the average over all N x K run-epochs, which "
        "assume independent epochs and are therefore far too tight to be met by any filter; "
        "they are shown because DESIGN.md section 5 asks for them. The full-state ANEES is "
        "ideally the state size: 4 for the CV model, 3 for the unicycle.",
        "",
    ]
    for key, (title, cfg, filters) in SCENARIOS.items():
        res = run_monte_carlo(
            cfg, filters, available_estimators(), a.runs, seed=0, chunk_size=25,
            workers=a.workers, progress=False, directory=out_dir / key,
        )  # fmt: skip
        # compute time recorded with the chunks, so a resumed report states it too
        seconds = float(res.summary()["seconds"].sum())
        summary = res.summary()
        summary.to_csv(out_dir / f"{key}_summary.csv", index=False)
        curves = {n: res.anees_over_time(n) for n in res.estimators if n not in BOUNDS}
        png = out_dir / f"{key}_anees.png"
        plot_anees(curves, a.runs, 2, png, f"Position ANEES over time: {title}")
        rows = summary.set_index("estimator")
        u, i = rows.loc["ut-sci"], rows.loc["isam2"]
        lines += [
            f"## {title[0].upper() + title[1:]}",
            "",
            f"![ANEES over time](consistency/{png.name})",
            "",
            _table(summary),
            "",
            "**Cost of information reuse.** "
            f"`ut-sci` RMSE {u['rmse_mean']:.3f} m against `isam2` {i['rmse_mean']:.3f} m "
            f"({100 * (u['rmse_vs_isam2'] - 1):+.1f}%, paired ratio 95% CI "
            f"{u['rmse_vs_isam2_lo']:.3f} to {u['rmse_vs_isam2_hi']:.3f}); position ANEES "
            f"{u['anees_pos']:.2f} against {i['anees_pos']:.2f}, epochs in bounds "
            f"{u['epochs_in_bounds_pos']:.0%} against {i['epochs_in_bounds_pos']:.0%}. "
            "Decentralized estimators, RMSE over `isam2` and ANEES: "
            + "; ".join(
                f"`{n}` {rows.loc[n, 'rmse_vs_isam2']:.3f}, {rows.loc[n, 'anees_pos']:.2f}"
                for n in DECENTRALIZED
            )
            + f". PCRLB (causal) {rows.loc['pcrlb', 'rmse_mean']:.3f} m. "
            f"(estimators' compute time {seconds:.0f} s)",
            "",
        ]
    (REPORTS / "consistency.md").write_text("\n".join(lines))


if __name__ == "__main__":
    main()
