"""The consistency report: does each estimator's covariance tell the truth?

    python experiments/consistency_report.py [--runs 300] [--workers 2]

Runs every estimator on the same runs of three settings: the default scenario (agents on
their geometric paths, so the filters' CV model is only an approximation), the same with
the truth drawn from the CV model (the model is right, so a consistent estimator must sit in
its bounds), and the default scenario with the odometry-driven unicycle model (the
simulated odometry is the truth's increments with exactly the model's noise, so that model
is right too), and writes ``reports/consistency.md``: each estimator's ANEES with the
verdict of the valid test (t-interval of the per-run time averages), ANEES over time
against the per-epoch chi-square band (figures), the pooled RMSE against the PCRLB, the
cost of information reuse split into measurement set, filtering and decentralization,
``ut-sci-radial`` beside ``ut-sci`` and ``ut-ci``, and how verdicts on one recording behave
(``experiments/recording_verdicts.py``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from coopfg.config import FilterConfig, ScenarioConfig
from coopfg.estimators.registry import available_estimators
from coopfg.evaluation.metrics import VERDICT_RULE
from coopfg.reports.comparison import EXPECTED, TRAJECTORY_CRB, bound_kind, reuse_cost_sentence
from coopfg.runners.montecarlo import BOUNDS, run_monte_carlo
from coopfg.tools.plotting import plot_anees

REPORTS = Path(__file__).resolve().parents[1] / "reports"
DECENTRALIZED = ("ut-sci", "ut-sci-radial", "ut-ci", "naive-ut-kf", "naive-ekf", "a2-only")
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


def _interval(s: pd.DataFrame, mean: str, lo: str, hi: str, fmt: str = "{:.2f}") -> list[str]:
    return [
        "-" if pd.isna(m) else f"{fmt.format(m)} [{fmt.format(a)}, {fmt.format(b)}]"
        for m, a, b in zip(s[mean], s[lo], s[hi], strict=True)
    ]


def _table(summary: pd.DataFrame) -> str:
    s = summary[~summary["estimator"].isin(BOUNDS)]
    out = pd.DataFrame(
        {
            "estimator": s["estimator"],
            "RMSE [m]": [
                f"{m:.3f} ± {h:.3f}" for m, h in zip(s["rmse_mean"], s["rmse_ci95"], strict=True)
            ],
            "pooled RMSE [m]": s["rmse_pooled"].map("{:.3f}".format),
            "RMSE / isam2": _interval(
                s, "rmse_vs_isam2", "rmse_vs_isam2_lo", "rmse_vs_isam2_hi", "{:.3f}"
            ),
            "ANEES pos [95% CI]": _interval(s, "anees_pos", "anees_pos_ci_lo", "anees_pos_ci_hi"),
            "verdict": s["verdict"],
            "eff. dof per run": s["anees_pos_dof_eff"].map("{:.0f}".format),
            "epochs in 95% bounds": s["epochs_in_bounds_pos"].map("{:.0%}".format),
            "ANEES full [95% CI]": _interval(
                s, "anees_full", "anees_full_ci_lo", "anees_full_ci_hi"
            ),
            "verdict (full)": s["verdict_full"],
            "range NIS": s["anis_range"].map(lambda v: "-" if pd.isna(v) else f"{v:.2f}"),
        }
    )
    return out.to_markdown(index=False)


def _capitalized_tail(sentence: str) -> str:
    """'Title: rest' -> 'Rest'."""
    tail = sentence.split(": ", 1)[1]
    return tail[0].upper() + tail[1:]


def _bounds(rows: pd.DataFrame, kind: str) -> str:
    """Every estimator's pooled RMSE beside the bound that applies to it; ``kind`` what the
    bound is (:func:`coopfg.reports.comparison.bound_kind`)."""
    causal, smooth = rows.loc["pcrlb", "rmse_pooled"], rows.loc["pcrlb-smoother", "rmse_pooled"]
    below = [
        f"`{n}` {rows.loc[n, 'rmse_pooled']:.3f}"
        for n in rows.index
        if n not in BOUNDS
        and rows.loc[n, "rmse_pooled"] < (smooth if n == "isam2-smoother" else causal)
    ]
    text = (
        f"**Bounds.** PCRLB (causal) {causal:.3f} m and smoothing bound {smooth:.3f} m, "
        "compared with the pooled RMSE (root of the mean squared error over runs and epochs, "
        "the quantity they bound). "
    )
    if kind == EXPECTED:
        text += ("The truth is a random draw of the bound's model and the range information "
                 "enters as its expectation over the truth (Tichavsky's bound), so they are "
                 "floors: ") + (
            f"below them (sampling error only): {', '.join(below)}." if below
            else "no estimator is below them."
        )  # fmt: skip
    elif kind == TRAJECTORY_CRB:
        text += ("They are each run's Cramer-Rao bound of its given trajectory (odometry and "
                 "measurements with the model's noise), floors for estimators unbiased for "
                 "it: ") + (
            f"below them: {', '.join(below)}." if below else "no estimator is below them."
        )  # fmt: skip
    else:
        text += "The truth here has no process noise, so they are not floors" + (
            f"; below them: {', '.join(below)}." if below else "; no estimator is below."
        )
    return text


def _radial(rows: pd.DataFrame, res) -> str:
    r, lo, hi, _ = res.paired_ratio("ut-sci-radial", "ut-sci")

    def one(n: str) -> str:
        x = rows.loc[n]
        return (
            f"`{n}` ANEES {x['anees_pos']:.2f} [{x['anees_pos_ci_lo']:.2f}, "
            f"{x['anees_pos_ci_hi']:.2f}] ({x['verdict']}), RMSE {x['rmse_mean']:.3f} m"
        )

    return (
        "**The line-of-sight cure.** "
        + "; ".join(one(n) for n in ("ut-sci", "ut-ci", "ut-sci-radial"))
        + f". `ut-sci-radial` over `ut-sci` in RMSE: {r:.3f} (95% CI {lo:.3f} to {hi:.3f})."
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--recordings", type=int, default=300,
                    help="simulated recordings per row of the section on recordings")
    a = ap.parse_args()
    out_dir = REPORTS / "consistency"
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Consistency report",
        "",
        f"Made by `python experiments/consistency_report.py --runs {a.runs}`: every estimator "
        f"on the same {a.runs} runs (seed 0, 400 epochs) of each scenario.",
        "",
        "**The test.** Each run's position NEES averaged over its epochs is one number per "
        "run; the runs are independent, so the mean of those numbers (the ANEES, ideal 2) has "
        "a valid 95% t-interval whatever the correlation across epochs (skew-corrected: NEES "
        f"averages are skewed to the right). {VERDICT_RULE} 'eff. dof per run' is 2 mean^2 "
        "/ variance of the per-run averages: the degrees of freedom of a chi-square matched to "
        "one run's average (800 if its 400 epochs were independent; tens in fact), which is "
        "why the N x K chi-square bounds of earlier reports, which assume independent epochs, "
        "were far too narrow to judge anything. The grey band of the figures is the per-epoch "
        f"95% band for {a.runs} runs, and 'epochs in bounds' the share of epochs inside it. "
        "The full-state ANEES is ideally the state size: 4 for the CV model, 3 for the "
        "unicycle.",
        "",
    ]
    for key, (title, cfg, filters) in SCENARIOS.items():
        res = run_monte_carlo(
            cfg, filters, available_estimators(), a.runs, seed=0, chunk_size=25,
            workers=a.workers, progress=False, directory=out_dir / key,
        )  # fmt: skip
        # compute time recorded with the chunks, so a resumed report states it too
        seconds = float(res.timings()["seconds"].sum())
        summary = res.summary()
        summary.to_csv(out_dir / f"{key}_summary.csv", index=False)
        curves = {n: res.anees_over_time(n) for n in res.estimators if n not in BOUNDS}
        png = out_dir / f"{key}_anees.png"
        plot_anees(curves, a.runs, 2, png, f"Position ANEES over time: {title}")
        rows = summary.set_index("estimator")
        lines += [
            f"## {title[0].upper() + title[1:]}",
            "",
            f"![ANEES over time](consistency/{png.name})",
            "",
            _table(summary),
            "",
            "**Cost of information reuse.** "
            + _capitalized_tail(reuse_cost_sentence(res, summary)),
            "",
            _radial(rows, res),
            "",
            _bounds(
                rows,
                bound_kind({"scenario": cfg.to_dict(), "filters": filters.to_dict()}),
            )
            + f" (estimators' compute time {seconds:.0f} s)",
            "",
        ]
    from recording_verdicts import section

    lines += section(a.recordings)
    (REPORTS / "consistency.md").write_text("\n".join(lines))


if __name__ == "__main__":
    main()
