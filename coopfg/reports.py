"""Tables and text of a comparison: ``summary.csv``, ``summary.md``, figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .metrics import paired_ratio_ci
from .montecarlo import BOUNDS, PCRLB, REFERENCE, MonteCarloResult
from .plotting import plot_anees

#: Columns shown in the markdown / terminal table, with their headers.
DISPLAY = {
    "estimator": "estimator",
    "runs": "runs",
    "rmse": "RMSE [m] (95% CI)",
    "rmse_median": "median RMSE [m]",
    "vs_isam2": "RMSE / isam2 (95% CI)",
    "anees": "ANEES pos (95% bounds)",
    "consistent": "consistent",
    "epochs_in_bounds_pos": "epochs in bounds",
    "anis_range": "range NIS",
    "seconds_per_run": "s/run",
}


def display_table(summary: pd.DataFrame) -> pd.DataFrame:
    """The summary as strings: RMSE with its interval, ANEES with its bounds; '-' for none."""
    s = summary

    def fmt(template: str, *cols: str) -> list[str]:
        if not all(c in s for c in cols):
            return ["-"] * len(s)
        values = zip(*(s[c] for c in cols), strict=True)
        return ["-" if pd.isna(v[0]) else template.format(*v) for v in values]

    out = pd.DataFrame(
        {
            "estimator": s["estimator"],
            "runs": s["runs"],
            "rmse": fmt("{:.3f} ± {:.3f}", "rmse_mean", "rmse_ci95"),
            "rmse_median": fmt("{:.3f}", "rmse_median"),
            "vs_isam2": fmt(
                "{:.3f} [{:.3f}, {:.3f}]", "rmse_vs_isam2", "rmse_vs_isam2_lo", "rmse_vs_isam2_hi"
            ),
            "anees": fmt("{:.3f} [{:.3f}, {:.3f}]", "anees_pos", "anees_pos_lo", "anees_pos_hi"),
            "consistent": ["-" if pd.isna(c) else ("yes" if c else "no") for c in s["consistent"]],
            "epochs_in_bounds_pos": fmt("{:.0%}", "epochs_in_bounds_pos"),
            "anis_range": fmt("{:.2f}", "anis_range"),
            "seconds_per_run": fmt("{:.4f}", "seconds_per_run"),
        }
    )
    if "rmse_vs_isam2" not in s:
        out = out.drop(columns="vs_isam2")
    return out.rename(columns=DISPLAY)


def paired_sentences(result: MonteCarloResult, reference: str = "a2-only") -> list[str]:
    """One sentence per cooperative estimator: its RMSE against ``reference`` on the same runs."""
    if reference not in result.estimators:
        return []
    ref = result.per_run(reference)["rmse"]
    lines = []
    for name in result.estimators:
        if name == reference or name in BOUNDS:
            continue
        mine = result.per_run(name)["rmse"]
        common = mine.index.intersection(ref.index)
        r, lo, hi = paired_ratio_ci(mine.loc[common].to_numpy(), ref.loc[common].to_numpy())
        lines.append(
            f"- `{name}`: RMSE {r:.3f}x that of `{reference}` on the same {len(common)} runs "
            f"(95% CI {lo:.3f} to {hi:.3f})."
        )
    return lines


def reuse_cost_sentence(summary: pd.DataFrame) -> str | None:
    """The cost of information reuse, in one sentence with numbers (needs ut-sci and isam2)."""
    rows = summary.set_index("estimator")
    if not {"ut-sci", REFERENCE} <= set(rows.index):
        return None
    u, i = rows.loc["ut-sci"], rows.loc[REFERENCE]
    text = (
        f"Cost of information reuse: on the same {int(u['runs'])} runs the decentralized "
        f"`ut-sci` has RMSE {u['rmse_mean']:.3f} m against {i['rmse_mean']:.3f} m for the "
        f"centralized `isam2`, {100 * (u['rmse_vs_isam2'] - 1):+.1f}% (paired ratio "
        f"{u['rmse_vs_isam2']:.3f}, 95% CI {u['rmse_vs_isam2_lo']:.3f} to "
        f"{u['rmse_vs_isam2_hi']:.3f}), with position ANEES {u['anees_pos']:.2f} against "
        f"{i['anees_pos']:.2f} (ideal 2)"
    )
    if "naive-ut-kf" in rows.index:
        n = rows.loc["naive-ut-kf"]
        text += (
            f"; fusing the same pseudo-measurement as if independent (`naive-ut-kf`) gives "
            f"RMSE {n['rmse_mean']:.3f} m and ANEES {n['anees_pos']:.1f}"
        )
    return text + "."


def write_comparison(result: MonteCarloResult, out: Path, info: dict) -> pd.DataFrame:
    """summary.csv, summary.md, runs.csv, epochs.csv and nees.png in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    summary = result.summary()
    summary.to_csv(out / "summary.csv", index=False)
    result.runs.to_csv(out / "runs.csv", index=False)
    epochs = pd.DataFrame(
        {"epoch": np.arange(len(next(iter(result.epoch_sums.values()))["nees_pos_sum"]))}
    )
    filters = [name for name in result.estimators if name not in BOUNDS]
    for name in result.estimators:
        if name not in BOUNDS:
            epochs[f"{name}:anees_pos"] = result.anees_over_time(name, "nees_pos_sum")
            epochs[f"{name}:anees_full"] = result.anees_over_time(name, "nees_full_sum")
        epochs[f"{name}:rmse"] = np.sqrt(result.anees_over_time(name, "sq_error_sum"))
    epochs.to_csv(out / "epochs.csv", index=False)
    n = int(summary["runs"].min())
    plot_anees(
        {name: result.anees_over_time(name) for name in filters},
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
    cost = reuse_cost_sentence(summary)
    if cost:
        lines += [cost, ""]
    if PCRLB in result.estimators:
        lines += [
            "`pcrlb` / `pcrlb-smoother`: the posterior Cramer-Rao bound on A2's position (RMSE "
            "only) from the joint 8-state CV model with every measurement, for causal estimators "
            "(measurements up to each epoch) and for smoothers (all of them). They are strict "
            "floors when the truth follows that model (`--truth-motion cv`); on geometric paths "
            "they are the floors of the filters' model, which a conservative estimator can "
            "undercut.",
            "",
        ]
    paired = paired_sentences(result)
    if paired:
        lines += ["## Paired accuracy against A2 alone", "", *paired, ""]
    lines += ["![ANEES over time](nees.png)", ""]
    return "\n".join(lines)
