"""Tables and text of a comparison: ``summary.csv``, ``summary.md``, figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .metrics import paired_ratio_ci
from .montecarlo import MonteCarloResult
from .plotting import plot_anees

#: Columns shown in the markdown / terminal table, with their headers.
DISPLAY = {
    "estimator": "estimator",
    "runs": "runs",
    "rmse": "RMSE [m] (95% CI)",
    "rmse_median": "median RMSE [m]",
    "anees": "ANEES pos (95% bounds)",
    "consistent": "consistent",
    "epochs_in_bounds_pos": "epochs in bounds",
    "anis_range": "range NIS",
    "seconds_per_run": "s/run",
}


def display_table(summary: pd.DataFrame) -> pd.DataFrame:
    """The summary as strings: RMSE with its interval, ANEES with its bounds."""
    s = summary
    out = pd.DataFrame(
        {
            "estimator": s["estimator"],
            "runs": s["runs"],
            "rmse": [
                f"{m:.3f} ± {h:.3f}" for m, h in zip(s["rmse_mean"], s["rmse_ci95"], strict=True)
            ],
            "rmse_median": s["rmse_median"].map("{:.3f}".format),
            "anees": [
                f"{a:.3f} [{lo:.3f}, {hi:.3f}]"
                for a, lo, hi in zip(
                    s["anees_pos"], s["anees_pos_lo"], s["anees_pos_hi"], strict=True
                )
            ],
            "consistent": s["consistent"].map({True: "yes", False: "no"}),
            "epochs_in_bounds_pos": s["epochs_in_bounds_pos"].map("{:.0%}".format),
            "anis_range": s["anis_range"].map(lambda v: "-" if not np.isfinite(v) else f"{v:.2f}"),
            "seconds_per_run": s["seconds_per_run"].map("{:.4f}".format),
        }
    )
    return out.rename(columns=DISPLAY)


def paired_sentences(result: MonteCarloResult, reference: str = "a2-only") -> list[str]:
    """One sentence per cooperative estimator: its RMSE against ``reference`` on the same runs."""
    if reference not in result.estimators:
        return []
    ref = result.per_run(reference)["rmse"]
    lines = []
    for name in result.estimators:
        if name == reference:
            continue
        mine = result.per_run(name)["rmse"]
        common = mine.index.intersection(ref.index)
        r, lo, hi = paired_ratio_ci(mine.loc[common].to_numpy(), ref.loc[common].to_numpy())
        lines.append(
            f"- `{name}`: RMSE {r:.3f}x that of `{reference}` on the same {len(common)} runs "
            f"(95% CI {lo:.3f} to {hi:.3f})."
        )
    return lines


def write_comparison(result: MonteCarloResult, out: Path, info: dict) -> pd.DataFrame:
    """summary.csv, summary.md, runs.csv, epochs.csv and nees.png in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    summary = result.summary()
    summary.to_csv(out / "summary.csv", index=False)
    result.runs.to_csv(out / "runs.csv", index=False)
    epochs = pd.DataFrame(
        {"epoch": np.arange(len(next(iter(result.epoch_sums.values()))["nees_pos_sum"]))}
    )
    for name in result.estimators:
        epochs[f"{name}:anees_pos"] = result.anees_over_time(name, "nees_pos_sum")
        epochs[f"{name}:anees_full"] = result.anees_over_time(name, "nees_full_sum")
        epochs[f"{name}:rmse"] = np.sqrt(result.anees_over_time(name, "sq_error_sum"))
    epochs.to_csv(out / "epochs.csv", index=False)
    n = int(summary["runs"].min())
    plot_anees(
        {name: result.anees_over_time(name) for name in result.estimators},
        n,
        2,
        out / "nees.png",
        f"Position ANEES over time ({n} runs)",
    )
    (out / "summary.md").write_text(summary_markdown(summary, result, info))
    return summary


def summary_markdown(summary: pd.DataFrame, result: MonteCarloResult, info: dict) -> str:
    sc = info.get("scenario", {})
    lines = [
        "# coopfg comparison",
        "",
        f"{int(summary['runs'].max())} runs of {sc.get('epochs')} epochs, path `{sc.get('path')}`, "
        f"range std {sc.get('range_std')} m, A2 fix std {sc.get('a2_fix_std')} m every "
        f"{sc.get('a2_fix_interval')} epochs, seed {info.get('seed')}. "
        "Every estimator ran on the same runs.",
        "",
        display_table(summary).to_markdown(index=False),
        "",
        "RMSE: mean over runs of each run's RMS position error, with the half-width of its 95% "
        "t-interval. ANEES: position NEES averaged over runs and epochs (ideal 2) with the 95% "
        "chi-square bounds for N*K samples; `consistent` means inside them. Those bounds treat "
        "epochs as independent, so `epochs in bounds` (share of epochs whose across-run ANEES "
        "lies in the per-epoch 95% bounds) is the fairer reading. Range NIS: mean normalized "
        "innovation of the range against the predicted positions (ideal 1).",
        "",
    ]
    paired = paired_sentences(result)
    if paired:
        lines += ["## Paired accuracy", "", *paired, ""]
    lines += ["![ANEES over time](nees.png)", ""]
    return "\n".join(lines)
