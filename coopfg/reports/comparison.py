"""Tables and text of a comparison: ``summary.csv``, ``summary.md``, figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from coopfg.evaluation.metrics import VERDICT_RULE
from coopfg.runners.montecarlo import (
    BOUNDS,
    FILTERED,
    MATCHED,
    PCRLB,
    REFERENCE,
    MonteCarloResult,
)
from coopfg.tools.plotting import plot_anees, plot_rmse

#: Columns shown in the markdown / terminal table, with their headers.
DISPLAY = {
    "estimator": "estimator",
    "runs": "runs",
    "units": "independent units",
    "rmse": "RMSE [m] (95% CI)",
    "rmse_pooled": "pooled RMSE [m] (95% CI)",
    "vs_isam2": "RMSE / isam2 (95% CI)",
    "anees": "ANEES pos (95% CI)",
    "verdict": "verdict",
    "epochs_in_bounds_pos": "epochs in bounds",
    "anis_range": "range NIS",
    "seconds_per_run": "s/run",
}

#: What the intervals and the verdict mean on simulated runs and on a recording.
UNITS_RUNS = (
    "Inference: the runs are independent (each draws its own truth and noise), so each "
    "run's time-averaged NEES and MSE are the independent units of every interval and "
    "verdict, whatever the correlation across epochs; a verdict is a claim about the "
    "estimator on this scenario."
)
UNITS_RECORDING = (
    "Inference on a recording: every run shares the recorded truth, ranges and odometry "
    "(runs redraw only the synthetic fix noise and the initial errors), so the runs are not "
    "independent and are not the units of any interval: averaging more runs only removes the "
    "synthetic noise. The independent units are blocks of consecutive epochs of the "
    "run-averaged series, each three integrated autocorrelation times of that series long "
    "(`independent units`, `anees_pos_units`, `anees_pos_block_epochs` in summary.csv); the "
    "intervals of the ANEES, of the pooled RMSE and of the RMSE ratios are t-intervals over "
    "the block means. A verdict is a claim about the estimator on this recording's kind of "
    "data, as far as this one recording shows it: a short recording gives few blocks, and "
    "then `not enough data to tell`. The per-run `RMSE` column has no interval here."
)

GLOSSARY_COLUMNS = (
    "Columns. `RMSE`: the mean over runs of each run's RMS position error, with the "
    "half-width of its 95% t-interval over runs (a mean of square roots: at or below the "
    "pooled RMSE). `pooled RMSE` (`rmse_pooled`): the root of the mean over all runs and "
    "epochs of the squared position error, the quantity a Cramer-Rao bound bounds, with its "
    "95% interval (`rmse_pooled_ci_lo`, `rmse_pooled_ci_hi`). `RMSE / isam2`: the paired "
    "ratio of mean RMSEs on the same runs (on a recording: of pooled RMSEs over the same "
    "time blocks), with its 95% interval. `ANEES pos`: the position NEES averaged over runs "
    "and epochs (ideal 2) with the 95% t-interval over the independent units "
    "(`anees_pos_ci_lo`, `anees_pos_ci_hi`). "
)

GLOSSARY_TAIL = (
    "`summary.csv` also has `anees_pos_lo`/`anees_pos_hi`, the 95% region of the ANEES "
    "under consistency from a chi-square with `anees_pos_dof_eff` effective degrees of "
    "freedom per unit (2 mean^2 / variance of the unit averages), and the same for the full "
    "state (`anees_full*`, `verdict_full`, ideal the state size). `epochs in bounds`: the "
    "share of epochs whose across-run ANEES lies in the per-epoch 95% chi-square bounds "
    "(simulated runs only: on a recording those bounds assume independent runs too). "
    "`range NIS`: mean normalized innovation squared of the range against the predicted "
    "positions (ideal 1)."
)


def column_glossary(recording: bool = False) -> str:
    """What each column of summary.csv is and what its intervals and verdicts mean, for
    summary.md: on simulated runs or (``recording``) on one recording."""
    units = UNITS_RECORDING if recording else UNITS_RUNS
    return f"{units}\n\n{GLOSSARY_COLUMNS}{VERDICT_RULE} {GLOSSARY_TAIL}"


#: the glossary of simulated runs (the README points here too)
COLUMN_GLOSSARY = column_glossary()


def _with_interval(value: float, lo: float, hi: float, digits: int = 3) -> str:
    """'v [lo, hi]', or 'v' where there is no interval, '-' where there is no value."""
    if pd.isna(value):
        return "-"
    if pd.isna(lo) or pd.isna(hi):
        return f"{value:.{digits}f}"
    return f"{value:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def display_table(summary: pd.DataFrame, timings: pd.DataFrame | None = None) -> pd.DataFrame:
    """The summary as strings: RMSE with its interval, ANEES with its interval; '-' for none.
    With ``timings``, a seconds-per-run column too (the terminal's table, not summary.md).
    On a recording (``inference`` 'time blocks') a column says how many time blocks the
    intervals rest on."""
    s = summary
    if timings is not None:
        s = s.merge(timings[["estimator", "seconds_per_run"]], on="estimator", how="left")

    def fmt(template: str, *cols: str) -> list[str]:
        if not all(c in s for c in cols):
            return ["-"] * len(s)
        values = zip(*(s[c] for c in cols), strict=True)
        return ["-" if pd.isna(v[0]) else template.format(*v) for v in values]

    def interval(value: str, lo: str, hi: str) -> list[str]:
        if not all(c in s for c in (value, lo, hi)):
            return ["-"] * len(s)
        return [_with_interval(*v) for v in zip(s[value], s[lo], s[hi], strict=True)]

    def rmse(mean: float, half: float) -> str:
        if pd.isna(mean):
            return "-"
        return f"{mean:.3f}" if pd.isna(half) else f"{mean:.3f} ± {half:.3f}"

    recording = "inference" in s and (s["inference"] == "time blocks").any()
    units = []
    if recording:
        blocks = zip(s["anees_pos_units"], s["anees_pos_block_epochs"], strict=True)
        for n, L in blocks:
            units.append("-" if pd.isna(n) or pd.isna(L) or not n else f"{int(n)} x {int(L)} ep.")
    out = pd.DataFrame(
        {
            "estimator": s["estimator"],
            "runs": s["runs"],
            "units": units if recording else ["-"] * len(s),
            "rmse": [rmse(m, h) for m, h in zip(s["rmse_mean"], s["rmse_ci95"], strict=True)],
            "rmse_pooled": interval("rmse_pooled", "rmse_pooled_ci_lo", "rmse_pooled_ci_hi"),
            "vs_isam2": interval("rmse_vs_isam2", "rmse_vs_isam2_lo", "rmse_vs_isam2_hi"),
            "anees": interval("anees_pos", "anees_pos_ci_lo", "anees_pos_ci_hi"),
            "verdict": ["-" if pd.isna(v) else v for v in s["verdict"]],
            "epochs_in_bounds_pos": fmt("{:.0%}", "epochs_in_bounds_pos"),
            "anis_range": fmt("{:.2f}", "anis_range"),
            "seconds_per_run": fmt("{:.4f}", "seconds_per_run"),
        }
    )
    if not recording:
        out = out.drop(columns="units")
    else:
        out = out.drop(columns="epochs_in_bounds_pos")
    if "rmse_vs_isam2" not in s:
        out = out.drop(columns="vs_isam2")
    if timings is None:
        out = out.drop(columns="seconds_per_run")
    return out.rename(columns=DISPLAY)


def ci_text(lo: float, hi: float) -> str:
    """'95% CI 0.980 to 1.020', or 'too few for an interval'."""
    return "too few for an interval" if pd.isna(lo) or pd.isna(hi) else \
        f"95% CI {lo:.3f} to {hi:.3f}"


def ci_words(result: MonteCarloResult, lo: float, hi: float, units: int) -> str:
    """'on the same 300 runs (95% CI 0.980 to 1.020)', or on a recording 'over the same 12
    time blocks of the recording (...)'."""
    where = ("over the same " if result.recording else "on the same ") + result.units(units)
    return f"{where} ({ci_text(lo, hi)})"


def paired_sentences(result: MonteCarloResult, reference: str = "a2-only") -> list[str]:
    """One sentence per cooperative estimator: its RMSE against ``reference`` on the same runs."""
    if reference not in result.estimators:
        return []
    lines = []
    for name in result.estimators:
        if name == reference or name in BOUNDS:
            continue
        r, lo, hi, n = result.paired_ratio(name, reference)
        ci = ci_words(result, lo, hi, n)
        lines.append(f"- `{name}`: RMSE {r:.3f}x that of `{reference}` {ci}.")
    return lines


#: the steps between the centralized optimum and a decentralized filter, each an estimator
#: that changes one thing: (name, what it changes, in words)
REUSE_STEPS = (
    (MATCHED, "the measurement set: the decentralized filters do not fuse the range in an "
              "epoch with an A2 fix, and `isam2` without those ranges (`isam2-matched`)"),
    (FILTERED, "filtering: a central EKF on that measurement set (`central-ekf-matched`: one "
               "linearization, never revisited) against that causal MAP"),
)


def reuse_cost_sentence(
    result: MonteCarloResult, summary: pd.DataFrame, estimator: str = "ut-sci"
) -> str | None:
    """The cost of information reuse of ``estimator`` against the centralized ``isam2``, in
    words with numbers, split into the factors that the batch has estimators for:

        estimator/isam2 = (isam2-matched/isam2) x (central-ekf-matched/isam2-matched)
                          x (estimator/central-ekf-matched),

    the measurement set (the ranges the decentralized filters skip, those in A2-fix epochs),
    filtering (an EKF against a relinearizing causal MAP on the same measurements) and
    decentralization (the decentralized filter against the central EKF on the same
    measurements). The paired ratios multiply exactly. Where gates are on, each estimator
    rejects its own ranges, so the measurement sets differ by those: their counts follow."""
    if not {estimator, REFERENCE} <= set(result.estimators):
        return None
    rows = summary.set_index("estimator")
    u, i = rows.loc[estimator], rows.loc[REFERENCE]
    r, lo, hi, n = result.paired_ratio(estimator, REFERENCE)
    rmse = "rmse_pooled" if result.recording else "rmse_mean"  # what paired_ratio compares
    where = ("over the same " if result.recording else "on the same ") + result.units(n)
    text = (
        f"Cost of information reuse: the decentralized `{estimator}` has RMSE "
        f"{u[rmse]:.3f} m against {i[rmse]:.3f} m for the centralized `isam2`, "
        f"{100 * (r - 1):+.1f}% (paired ratio {r:.3f}, {ci_text(lo, hi)}, {where}), with "
        f"position ANEES {u['anees_pos']:.2f} ({u['verdict']}) against {i['anees_pos']:.2f} "
        f"({i['verdict']})"
    )
    chain = [REFERENCE, *(s for s, _ in REUSE_STEPS if s in result.estimators), estimator]
    words = dict(REUSE_STEPS)
    if len(chain) > 2:
        parts = []
        for before, after in zip(chain[:-1], chain[1:], strict=True):
            rs, los, his, ns = result.paired_ratio(after, before)
            what = words.get(after, f"decentralization (reuse and the filter's approximations): "
                                    f"`{estimator}` against `{before}`, the same measurements")
            parts.append(f"{what}, {100 * (rs - 1):+.1f}% (ratio {rs:.3f}, {ci_text(los, his)})")
        text += (f". The gap is the product of {len(parts)} factors: " + "; ".join(parts))
    if len(chain) < 4:
        missing = [s for s, _ in REUSE_STEPS if s not in result.estimators]
        text += (f". Add `{'`, `'.join(missing)}` to split the gap further (the ranges in "
                 "A2-fix epochs, which `isam2` fuses and the decentralized filters skip; "
                 "filtering against decentralization)")  # fmt: skip
    if "ranges_rejected" in rows:
        counts = ", ".join(f"`{c}` {int(rows.loc[c, 'ranges_rejected'])}" for c in chain
                           if pd.notna(rows.loc[c, "ranges_rejected"]))  # fmt: skip
        text += (f". The gates rejected different ranges (over every run: {counts}), so the "
                 "measurement sets differ by those too")
    if "naive-ut-kf" in rows.index:
        nk = rows.loc["naive-ut-kf"]
        text += (
            f". Fusing the same pseudo-measurement as if independent (`naive-ut-kf`) gives "
            f"RMSE {nk[rmse]:.3f} m and ANEES {nk['anees_pos']:.1f} ({nk['verdict']})"
        )
    return text + "."


#: What the PCRLB rows are (:func:`bound_kind`, :mod:`coopfg.evaluation.pcrlb`).
EXPECTED, TRAJECTORY_CRB, TRAJECTORY = "expected", "trajectory-crb", "trajectory"


def bound_kind(info: dict) -> str:
    """Which bound the PCRLB rows of these runs are (:mod:`coopfg.evaluation.pcrlb`).

    ``EXPECTED``: Tichavsky's, with the range information's expectation over a truth drawn
    from the bound's own model (CV truth with the CV model, every agent a CV draw): a floor
    for every estimator. ``TRAJECTORY_CRB``: the unicycle model on simulated odometry (the
    true increments with exactly the model's noise): each run's Cramer-Rao bound of its
    given trajectory, a floor for estimators unbiased for it. ``TRAJECTORY``: the CV model
    on a truth that is no draw of it (geometric paths, static agents) or a recording: the
    bound for the given trajectory under the model's noise, no floor."""
    if "dataset" in info:
        return TRAJECTORY
    scenario = info.get("scenario", {})
    agents = info.get("team", {}).get("agents") or [{}]
    static = any(a.get("path") == "static" for a in agents)
    if info.get("filters", {}).get("motion", "cv") == "unicycle":
        return TRAJECTORY if static else TRAJECTORY_CRB
    cv = scenario.get("truth_motion") == "cv"
    drawn = all(a.get("path") == "cv" or (cv and a.get("path") != "static") for a in agents)
    return EXPECTED if drawn else TRAJECTORY


def bounds_are_floors(info: dict) -> bool:
    """Whether the PCRLB rows are floors for every estimator on these runs: the truth is a
    random draw of the bound's model (:func:`bound_kind` ``EXPECTED``)."""
    return bound_kind(info) == EXPECTED


def bound_meaning(info: dict) -> str:
    """What the PCRLB rows are for these runs and whether they are floors, in words."""
    kind = bound_kind(info)
    if kind == EXPECTED:
        return (
            "Here the truth is a random draw of the bound's model (CV), and the bound is "
            "Tichavsky's: the range information enters the recursion as its expectation over "
            "the truth, estimated by its mean over the runs of each chunk (a Monte Carlo "
            "estimate, a little above the expectation, the more so the fewer runs a chunk "
            "has), each run with its own fix schedule. It is a floor: no estimator's pooled "
            "RMSE can lie below it beyond sampling error. It can lie well below what the best "
            "estimator attains: the expectation spreads the range information over every "
            "direction the truths take, while each run's ranges inform only its own."
        )
    if kind == TRAJECTORY_CRB:
        return (
            "Here the odometry and every measurement have exactly the model's noise, and the "
            "bound is each run's Cramer-Rao bound of its given trajectory (the inverse Fisher "
            "information of odometry, fixes, ranges and initial estimate at the true "
            "trajectory, averaged over runs): a floor for estimators unbiased for the "
            "trajectory, not for every estimator (the unicycle model has no distribution of "
            "the trajectory to take an expectation over)."
        )
    if "dataset" in info:
        return (
            "On a recording the motion and the noise are no draw of the model, and the bound "
            "is the one for the recorded trajectory (each run's Jacobians at the recorded "
            "truth) under the model's noise, so it is not a floor: an estimator can go below "
            "it without being wrong."
        )
    return (
        "Here the truth follows a given path with no process noise, and the bound is the one "
        "for that trajectory with the model's process noise: the covariance of the Kalman "
        "filter (for smoothers the RTS smoother) of the model linearised along each run's "
        "true trajectory, averaged over runs. It is not a floor: an estimator can go below "
        "it without being wrong."
    )


def bound_sentence(info: dict) -> str:
    """What the PCRLB rows mean for these runs."""
    return (
        "`pcrlb` / `pcrlb-smoother`: the posterior Cramer-Rao bound on A2's position from the "
        "joint motion model with every measurement, for causal estimators (measurements up to "
        "each epoch) and for smoothers (all of them). Compare it with `pooled RMSE`, the "
        "quantity it bounds; the mean of per-run RMSEs is at or below the pooled RMSE "
        "(Jensen's inequality), so it is not the one to hold against a bound. "
        + bound_meaning(info)
    )


def write_comparison(result: MonteCarloResult, out: Path, info: dict) -> pd.DataFrame:
    """summary.csv, summary.md, runs.csv, epochs.csv, nees.png, rmse.png (the results: the
    same inputs and code give the same bytes) and timings.csv in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    summary = result.summary()
    summary.to_csv(out / "summary.csv", index=False)
    result.timings().to_csv(out / "timings.csv", index=False)
    warn_not_finite(result, out / "summary.csv")
    result.runs.to_csv(out / "runs.csv", index=False)
    # the frame built in one go: column by column, pandas warns it is fragmented
    columns = {"epoch": np.arange(len(next(iter(result.epoch_sums.values()))["nees_pos_sum"]))}
    filters = [name for name in result.estimators if name not in BOUNDS]
    for name in result.estimators:
        if name not in BOUNDS:
            columns[f"{name}:anees_pos"] = result.anees_over_time(name, "nees_pos_sum")
            columns[f"{name}:anees_full"] = result.anees_over_time(name, "nees_full_sum")
        columns[f"{name}:rmse"] = np.sqrt(result.anees_over_time(name, "sq_error_sum"))
    pd.DataFrame(columns).to_csv(out / "epochs.csv", index=False)
    n = int(summary["runs"].min())
    plot_anees(
        {name: result.anees_over_time(name) for name in filters},
        n,
        2,
        out / "nees.png",
        f"Position ANEES over time ({n} runs)",
    )
    plot_rmse(
        {"": {name: np.sqrt(result.anees_over_time(name, "sq_error_sum"))
              for name in result.estimators}},
        out / "rmse.png",
        f"A2's position RMSE over time ({n} runs)",
        references=BOUNDS,
    )  # fmt: skip
    (out / "summary.md").write_text(summary_markdown(summary, result, info))
    return summary


def warn_not_finite(result: MonteCarloResult, path: Path) -> None:
    """One stderr line per estimator whose per-run RMSE is NaN or infinite in some runs:
    its estimates were not finite (a diverged filter), and its summary cells say so by
    being empty or infinite."""
    import sys

    for name in result.estimators:
        d = result.per_run(name)
        rmse = d["rmse"].to_numpy()
        bad = int((~np.isfinite(rmse)).sum())
        if bad:
            print(
                f"coopfg: warning: {path.name}: `{name}` has a non-finite RMSE in {bad} of "
                f"{rmse.size} runs (its estimates are NaN or infinite there); its mean RMSE "
                "and intervals are over the finite runs only, or empty",
                file=sys.stderr,
            )
        if name in BOUNDS:
            continue
        inf = int(np.isinf(d["anees_pos_run"].to_numpy()).sum())
        if inf:
            print(
                f"coopfg: warning: {path.name}: `{name}` reports a zero variance where its "
                f"error is not zero in {inf} of {rmse.size} runs: its NEES is infinite there "
                "and its verdict optimistic",
                file=sys.stderr,
            )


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
        column_glossary(result.recording),
        "",
    ]
    cost = reuse_cost_sentence(result, summary)
    if cost:
        lines += [cost, ""]
    if PCRLB in result.estimators:
        lines += [bound_sentence(info), ""]
    paired = paired_sentences(result)
    if paired:
        lines += ["## Paired accuracy against A2 alone", "", *paired, ""]
    lines += ["![ANEES over time](nees.png)", "", "![RMSE over time](rmse.png)", ""]
    return "\n".join(lines)
