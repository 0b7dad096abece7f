"""The validation protocol on recorded data, into ``reports/real_data.md`` and
``reports/real_data/``.

    python experiments/real_data.py [--runs 10] [--force] [--workers 2] [--report-only]

Every ordered pair of MR.CLAM dataset 7's five robots (20), each run three times: with the
sensor models cross-fitted on that recording (``--sensor-models cross-fitted``, the default:
each half of the window run with models measured on the pair's own two robots outside it),
with in-sample models (``--sensor-models in-sample``, fitted on the whole recording, the
evaluated window included: the diagnostic, cases ``_in``) and with models measured on the
other three robots only (leave-robots-out: ``--calibrate-only`` on them, then
``--sensor-models FILE``), so the report shows what a user gets on data the models were not
fitted on, and what fitting them on it hides. Plaza1 and Plaza2 each cross-fitted, in
sample and with the other's models. MR.CLAM's five robots as one team (the first 300 s)
cross-fitted and in sample. Each case is one ``coopfg dataset`` command, listed in the
report; on top, for the first run of each pair case, causal iSAM2 against batch
Levenberg-Marquardt over the graph so far at eight epochs
(:func:`coopfg.baselines.isam2.causal_optimality`; for a cross-fitted case, on its first
half).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from coopfg.estimators import registry
from coopfg.runners.montecarlo import BEST_CANDIDATES

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "mrclam7"
OUT = ROOT / "reports" / "real_data"
MODELS = OUT / "models"
ROBOTS = (1, 2, 3, 4, 5)
#: the cooperative decentralized estimators (the registry's, without the agent alone)
DECENTRALIZED = tuple(n for n in registry.DECENTRALIZED if n != "solo")
#: the causal references (issue #31's best causal reference: the better of them, as
#: ``summary.csv``'s ``best_reference`` takes it)
REFERENCES = BEST_CANDIDATES
CAUSAL = (*DECENTRALIZED, "central-ekf", "isam2", "isam2-matched", "pf", "a2-only")
ANEES_LIMIT = 5.0


def caveat(name: str) -> str | None:
    """Why ``name`` does not claim consistency (its ``consistency_caveat``), None where it
    claims it: the estimators held to ANEES <= 5 on recordings are those with none."""
    return registry.make_pair_estimator(name).consistency_caveat


#: the in-sample diagnostic runs the filters only (what the models do; no benchmark)
FILTERS = ",".join((*DECENTRALIZED, "central-ekf", "a2-only"))
#: the cross-fitted pair cases add the particle filter (opt-in) to every built-in
WITH_PF = "all,pf"


def _others(a: int, b: int) -> str:
    return ",".join(str(k) for k in ROBOTS if k not in (a, b))


def _saved(name: str) -> Path:
    return MODELS / name / "calibration.json"


def calibrations() -> list[tuple[str, list[str]]]:
    """(directory, argv) of every saved calibration the leave-out cases read."""
    out = []
    for a in ROBOTS:
        for b in ROBOTS:
            if a < b:
                argv = ["dataset", "mrclam", "--root", str(DATA), "--agents", _others(a, b),
                        "--calibrate-only"]  # fmt: skip
                out.append((f"without_{a}{b}", argv))
    for name in ("Plaza1", "Plaza2"):
        out.append((name.lower(), ["dataset", "plaza", "--name", name, "--calibrate-only"]))
    return out


#: the models of a case: cross-fitted (the default), in sample (the diagnostic), elsewhere
CROSS, IN = "cross-fitted", "in-sample"


def cases() -> list[dict]:
    """Every case: name, group, models ('cross-fitted', 'in-sample' or the saved ones), argv."""
    out = []
    for a in ROBOTS:
        for b in ROBOTS:
            if a == b:
                continue
            base = ["dataset", "mrclam", "--root", str(DATA), "--a1", str(a), "--a2", str(b)]
            lo, hi = min(a, b), max(a, b)
            out.append({"name": f"mrclam_{a}-{b}", "group": "mrclam", "models": CROSS,
                        "argv": [*base, "--estimators", WITH_PF]})  # fmt: skip
            out.append({"name": f"mrclam_{a}-{b}_in", "group": "mrclam", "models": IN,
                        "argv": [*base, "--sensor-models", IN, "--estimators", FILTERS]})
            out.append({"name": f"mrclam_{a}-{b}_lro", "group": "mrclam",
                        "models": f"robots {_others(a, b)}",
                        "argv": [*base, "--sensor-models", str(_saved(f"without_{lo}{hi}"))]})
    for name, other in (("Plaza1", "Plaza2"), ("Plaza2", "Plaza1")):
        base = ["dataset", "plaza", "--name", name]
        out.append({"name": name.lower(), "group": "plaza", "models": CROSS,
                    "argv": [*base, "--estimators", WITH_PF]})
        out.append({"name": f"{name.lower()}_in", "group": "plaza", "models": IN,
                    "argv": [*base, "--sensor-models", IN, "--estimators", FILTERS]})
        out.append({"name": f"{name.lower()}_with_{other.lower()}", "group": "plaza",
                    "models": other,
                    "argv": [*base, "--sensor-models", str(_saved(other.lower()))]})
    team = ["dataset", "mrclam", "--root", str(DATA), "--agents", "1,2,3,4,5", "--duration",
            "300", "--no-progress"]  # fmt: skip
    out.append({"name": "mrclam_team", "group": "team", "models": CROSS, "argv": team})
    out.append({"name": "mrclam_team_in", "group": "team", "models": IN,
                "argv": [*team, "--sensor-models", IN, "--estimators", FILTERS]})
    return out


def _run(argv: list[str], out: Path) -> float:
    # a case is computed whole, into a fresh folder: `coopfg dataset` refuses a folder that
    # holds another request's results (say, this case run with another --runs)
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "coopfg.cli", *argv, "--out", str(out)],
                         capture_output=True, text=True)  # fmt: skip
    if res.returncode != 0:
        raise SystemExit(f"{out.name} failed:\n{res.stderr}")
    (out / "SECONDS").write_text(f"{time.perf_counter() - t0:.0f}\n")
    return time.perf_counter() - t0


def _lm_check(case: dict) -> dict:
    """Causal iSAM2 against batch LM on run 0 of a pair case, as the command ran it."""
    import warnings

    from coopfg.baselines.isam2 import causal_optimality, settings_from

    from coopfg.config import FilterConfig
    from coopfg.datasets.calibration import SensorModels, align_headings
    from coopfg.datasets.mrclam import load_mrclam
    from coopfg.datasets.plaza import load_plaza
    from coopfg.datasets.recorded_team import recorded_scenario
    from coopfg.datasets.scenario import FixPlan, Segment

    info = json.loads((OUT / case["name"] / "run_info.json").read_text())
    warnings.simplefilter("ignore")
    if case["group"] == "mrclam":
        a, b = info["a1"], info["a2"]
        rec = load_mrclam(DATA, int(a[5:]), int(b[5:]))
    else:
        rec = load_plaza(info["dataset"].split(":")[1])
        a, b = info["a1"], info["a2"]
    # the first segment as the command ran it (a cross-fitted case: its first half, with the
    # models and the heading convention measured outside it)
    first = info["segments"][0]
    fitted = first["fitted_on_s"]
    allowed = None if fitted is None else [(rec.t0 + lo, rec.t0 + hi) for lo, hi in fitted]
    rec, _, _ = align_headings(rec, [a, b], allowed if len(info["segments"]) > 1 else None)
    plan = {k: v for k, v in info["fix_plan"].items() if k != "sensors"}
    plan["a2_gap"] = tuple(plan["a2_gap"])
    plan["a2_outages"] = tuple(tuple(w) for w in plan["a2_outages"])
    plan = FixPlan(**plan, sensors=SensorModels.from_dict(first["sensors"], "run_info"))
    segment = Segment(rec.t0 + first["start_s"], rec.t0 + first["end_s"],
                      tuple(rec.t0 + w for w in first["window_s"]), first["index"])  # fmt: skip
    sc = recorded_scenario(rec, a, b, 1, info["seed"], plan, segment=segment)
    fc = FilterConfig(**info["filters"])
    rows = causal_optimality(sc, 0, settings_from(fc), np.linspace(20, sc.epochs, 8).astype(int))
    return {"max_gap_m": max(r["a2_position_gap"] for r in rows),
            "max_error_excess": max(r["isam2_error"] - r["lm_error"] for r in rows)}  # fmt: skip


def run_all(runs: int, force: bool, workers: int) -> dict[str, dict]:
    """Every case computed (those already in ``reports/`` kept unless ``force``), then the
    LM checks, then :func:`collect`."""
    MODELS.mkdir(parents=True, exist_ok=True)
    for name, argv in calibrations():
        if force or not (MODELS / name / "calibration.json").exists():
            _run(argv, MODELS / name)
    todo = [c for c in cases() if force or not (OUT / c["name"] / "summary.csv").exists()]
    with ProcessPoolExecutor(workers) as pool:
        futures = [pool.submit(_run, [*c["argv"], "--runs", str(runs)], OUT / c["name"])
                   for c in todo]  # fmt: skip
        for i, f in enumerate(futures):
            f.result()
            print(f"[{i + 1}/{len(todo)}] {todo[i]['name']}", flush=True)
    pairs = [c for c in cases() if c["group"] != "team" and c["models"] != IN]
    with ProcessPoolExecutor(workers) as pool:
        checks = dict(zip([c["name"] for c in pairs], pool.map(_lm_check, pairs), strict=True))
    (OUT / "lm_checks.json").write_text(json.dumps(checks, indent=1) + "\n")
    return collect()


def collect() -> dict[str, dict]:
    """Every case's results as saved in ``reports/real_data/`` with the saved LM checks
    (``--report-only`` rewrites the page from them, computing nothing)."""
    missing = [c["name"] for c in cases() if not (OUT / c["name"] / "summary.csv").exists()]
    if missing or not (OUT / "lm_checks.json").exists():
        raise SystemExit("real_data: no saved results to report for "
                         f"{', '.join(missing) or 'lm_checks.json'}; run without --report-only")
    checks = json.loads((OUT / "lm_checks.json").read_text())
    done = {}
    for c in cases():
        d = OUT / c["name"]
        summary = pd.read_csv(d / "summary.csv")
        shown = [*c["argv"], "--runs", str(int(summary["runs"].iloc[0])), "--out",
                 f"reports/real_data/{c['name']}"]  # fmt: skip
        shown = " ".join(str(x).replace(str(DATA), "../shared/data/mrclam7")
                         .replace(str(ROOT) + "/", "") for x in shown)  # fmt: skip
        done[c["name"]] = {**c, "summary": summary, "line": f"- `{c['name']}` "
                           f"({float((d / 'SECONDS').read_text()):.0f} s): `coopfg {shown}`",
                           "info": json.loads((d / "run_info.json").read_text()),
                           "lm": checks.get(c["name"]),
                           "median_anees": _median_anees(d),
                           "isam2_seconds": _seconds_per_run(d, "isam2")}  # fmt: skip
    return done


def _seconds_per_run(d: Path, estimator: str) -> float:
    """An estimator's seconds per run in a case (its ``timings.csv``; NaN where it did not
    run)."""
    timings = pd.read_csv(d / "timings.csv").set_index("estimator")["seconds_per_run"]
    return float(timings.get(estimator, np.nan))


def _median_anees(d: Path) -> dict[str, float]:
    """Median over runs of the per-run position ANEES of the graph estimators and the EKF."""
    runs = pd.read_csv(d / "runs.csv")
    if "anees_pos_run" not in runs:
        return {}
    shown = ("ut-sci", "central-ekf", "isam2", "isam2-smoother")
    return runs[runs["estimator"].isin(shown)].groupby("estimator")["anees_pos_run"].median()\
        .reindex(shown).to_dict()


def _table(done: dict, column: str, group: str, agent: str | None = None) -> pd.DataFrame:
    rows = {}
    for name, d in done.items():
        if d["group"] != group:
            continue
        s = d["summary"]
        if agent is not None:
            s = s[s["agent"] == agent]
        # a column only some cases have (isam2_restarts: not in the filters-only `_in` cases)
        rows[name] = s.set_index("estimator")[column] if column in s else pd.Series(dtype=float)
    return pd.DataFrame(rows).T


#: a collapsed particle cloud: pf's position ANEES above this (all particles one point)
COLLAPSED_ANEES = 1e3
#: causal iSAM2 off the causal MAP: its newest A2 this far [m] from batch LM's (run 0)
OFF_MAP_M = 0.3


def _vs_reference(row: pd.Series, reference: str) -> tuple[float, float, float, int]:
    """An estimator's pooled RMSE over the reference's with its 95% interval from the
    recording's time blocks and the block count (``summary.csv``'s ``rmse_vs_best`` where
    the reference is its ``best_reference``, ``rmse_vs_isam2`` where it is ``isam2``)."""
    for prefix, ok in (("rmse_vs_isam2", reference == "isam2"),
                       ("rmse_vs_best", row.get("best_reference") == reference)):  # fmt: skip
        if ok and prefix in row and pd.notna(row[prefix]):
            units = row.get(f"{prefix}_units", np.nan)  # the block count, where recorded
            return (float(row[prefix]), float(row[f"{prefix}_lo"]), float(row[f"{prefix}_hi"]),
                    int(units) if pd.notna(units) else 0)  # fmt: skip
    return np.nan, np.nan, np.nan, 0


def why_not(case: dict, reference: str, best: str, gap: tuple, smoother_over: float,
            causal_best: str) -> str:
    """The stated reason where a case fails the acceptance, from what was measured in it:
    whether the best decentralized estimator's lead over the best causal reference is
    outside the recording's own 95% interval (time blocks), and where it is, what the
    reference's diagnostics show (``pf``'s cloud collapsed; causal iSAM2 off the causal MAP
    in the LM check); and the smoother's ratio where it is not below every causal
    estimator. Empty where the case passes."""
    s = case["summary"].set_index("estimator")
    r, lo, hi, blocks = gap
    over = f" over {blocks} time blocks" if blocks else ""
    out = []
    if r < 1:
        lead = f"`{best}` {1 - r:.1%} below `{reference}`"
        if not np.isfinite(hi):
            out.append(f"{lead}; too few time blocks{f' ({blocks})' if blocks else ''} for "
                       "an interval")
        elif hi >= 1:
            out.append(f"{lead}, within the recording's 95% interval ({lo:.2f}-{hi:.2f}"
                       f"{over}): no significant difference")
        else:
            seen = []
            if "pf" in s.index and s.loc["pf", "anees_pos"] > COLLAPSED_ANEES:
                seen.append(f"`pf`'s cloud collapsed (ANEES {s.loc['pf', 'anees_pos']:.3g})")
            lm = case.get("lm") or {}
            if lm.get("max_gap_m", 0.0) > OFF_MAP_M:
                seen.append(f"causal iSAM2 {lm['max_gap_m']:.2f} m off batch LM (run 0)")
            out.append(f"{lead} ({lo:.2f}-{hi:.2f}{over}, significant)"
                       + (f": {'; '.join(seen)}" if seen else ""))
    if smoother_over >= 1:
        out.append(f"`isam2-smoother` {smoother_over:.2f}x `{causal_best}`")
    return "; ".join(out)


def acceptance(done: dict, cases: list[str], est: list[str]) -> pd.DataFrame:
    """The acceptance per case (issue #31's done-when): the best causal reference (the
    better of :data:`REFERENCES` by pooled RMSE, those that ran) at or below every
    cooperative decentralized estimator, and ``isam2-smoother`` below every causal
    estimator (``ok``), with the best decentralized estimator's RMSE over the reference's
    and its interval, and where a case fails the reason measured in it (:func:`why_not`);
    ``isam2 / pf`` above 1 where the causal MAP is not the best causal estimate; the
    estimators that claim consistency (no :func:`caveat`) with position ANEES above 5."""
    out = []
    for case in cases:
        s = done[case]["summary"].set_index("estimator")
        r, a = s["rmse_pooled"].reindex(est).dropna(), s["anees_pos"].reindex(est)
        decentralized = [e for e in DECENTRALIZED if e in r]
        best = min(decentralized, key=lambda e: r[e])
        reference = min((e for e in REFERENCES if e in r), key=lambda e: r[e])
        causal = [e for e in CAUSAL if e in r]
        causal_best = min(causal, key=lambda e: r[e])
        gap = _vs_reference(s.loc[best], reference)
        smoother_over = r["isam2-smoother"] / r[causal_best]
        over = [e for e in a.index if pd.notna(a[e]) and a[e] > ANEES_LIMIT
                and caveat(e) is None]  # fmt: skip
        ok = bool(r[reference] <= r[best] and smoother_over < 1)
        out.append({
            "case": case,
            "best causal reference": reference,
            "best decentralized": best,
            "best decentralized / best causal": gap[0],
            "95% interval": "-" if not np.isfinite(gap[2]) else f"{gap[1]:.2f}-{gap[2]:.2f}",
            "isam2 / pf": r["isam2"] / r["pf"] if "pf" in r else np.nan,
            "isam2 / a2-only": r["isam2"] / r["a2-only"],
            "smoother / best causal": smoother_over,
            "ok": ok,
            "where not, why": "" if ok else why_not(done[case], reference, best, gap,
                                                    smoother_over, causal_best),
            "ANEES > 5 (claiming consistency)": ", ".join(over) or "none",
        })  # fmt: skip
    return pd.DataFrame(out).set_index("case")


#: a mark per verdict, as reports/teams.md marks them
MARK = {"optimistic": "↑", "mixed": "↕", "consistent": "✓", "conservative": "↓",
        "not enough data to tell": "?", "not enough runs to tell": "?"}  # fmt: skip


def verdict_table(done: dict, names: list[str], est: list[str]) -> pd.DataFrame:
    """ANEES [95% interval over the time blocks] and the verdict's mark, per case and
    estimator."""
    rows = {}
    for n in names:
        s = done[n]["summary"].set_index("estimator")
        cells = {}
        for e in est:
            if e not in s.index:
                continue
            x = s.loc[e]
            ci = ("" if pd.isna(x["anees_pos_ci_lo"]) else
                  f" [{x['anees_pos_ci_lo']:.2f}, {x['anees_pos_ci_hi']:.2f}]")  # fmt: skip
            cells[e] = f"{x['anees_pos']:.2f}{ci} {MARK.get(x['verdict'], x['verdict'])}"
        rows[n] = cells
    return pd.DataFrame(rows).T


def verdict_counts(done: dict, names: list[str], est: list[str]) -> pd.DataFrame:
    """How many cases got each verdict, per estimator (counts over cases, not a test: the
    cases share robots, truth and odometry)."""
    counts = {}
    for e in est:
        c: dict[str, int] = {}
        for n in names:
            s = done[n]["summary"].set_index("estimator")
            if e in s.index:
                v = s.loc[e, "verdict"]
                c[v] = c.get(v, 0) + 1
        counts[e] = c
    order = list(MARK)[:-1]
    return pd.DataFrame(counts).T.reindex(columns=[v for v in order if any(
        v in c for c in counts.values())]).fillna(0).astype(int)  # fmt: skip


def models_comparison(done: dict, group: str, est: list[str]) -> pd.DataFrame:
    """Per estimator, how far its ANEES is from 2 (median over the cases of |log(ANEES / 2)|)
    with models fitted in sample, cross-fitted and fitted elsewhere, and on how many cases
    in-sample models put it nearer 2 than cross-fitted ones: what fitting on the evaluated
    data hides (issue #28: 19 of 20 MR.CLAM pairs for a2-only against leave-robots-out)."""
    by = {CROSS: {}, IN: {}, "elsewhere": {}}
    for n, d in done.items():
        if d["group"] != group:
            continue
        kind = d["models"] if d["models"] in (CROSS, IN) else "elsewhere"
        base = n.removesuffix("_in").removesuffix("_lro").split("_with_")[0]
        by[kind][base] = d["summary"].set_index("estimator")["anees_pos"]
    rows = {}
    for e in est:
        dist = {k: {b: abs(np.log(s[e] / 2)) for b, s in v.items() if e in s.index
                    and pd.notna(s[e]) and s[e] > 0} for k, v in by.items()}  # fmt: skip
        both = [b for b in dist[IN] if b in dist[CROSS]]
        if not both:
            continue
        rows[e] = {
            "median |log(A/2)| in sample": np.median(list(dist[IN].values())),
            "cross-fitted": np.median(list(dist[CROSS].values())),
            "fitted elsewhere": (np.median(list(dist["elsewhere"].values()))
                                 if dist["elsewhere"] else np.nan),
            "in sample nearer 2 than cross-fitted": f"{sum(dist[IN][b] < dist[CROSS][b] for b in both)} of {len(both)}",  # noqa: E501
        }  # fmt: skip
    return pd.DataFrame(rows).T


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--force", action="store_true", help="recompute cases already in reports/")
    ap.add_argument("--report-only", action="store_true",
                    help="rewrite the page from the saved results, computing nothing")
    a = ap.parse_args()
    done = collect() if a.report_only else run_all(a.runs, a.force, a.workers)
    text = report(done)
    (ROOT / "reports" / "real_data.md").write_text("\n".join(text))
    print("wrote reports/real_data.md")


def _graph_gate(info: dict) -> str:
    gate = info["filters"].get("isam2_range_gate", 0.0)
    return "off" if not gate else f"p = {gate:g}"


def _outlier_share(done: dict) -> str:
    """pf's outlier share as the cross-fitted cases ran it (its run_info.json)."""
    shares = sorted({d["info"]["filters"]["pf_outlier_share"] for d in done.values()
                     if d["models"] == CROSS and d["group"] != "team"})  # fmt: skip
    return ", ".join(f"{x:g}" for x in shares)


def _commits(done: dict) -> str:
    """The code the cases were made with (each run_info.json's ``git_commit``): one commit,
    or the cases of each where they differ."""
    by: dict[str, list[str]] = {}
    for name, d in done.items():
        by.setdefault(str(d["info"].get("git_commit", "unknown"))[:7], []).append(name)
    if len(by) == 1:
        return f"Every case was made by the code of commit {next(iter(by))}."
    return "The cases come from more than one commit: " + "; ".join(
        f"{c}: {', '.join(names)}" for c, names in by.items()) + "."


def report(done: dict) -> list[str]:
    from coopfg.datasets.scenario import RECORDING_RANGE_GATE, RECORDING_RESTART_CHECK

    est = [e for e in done["mrclam_1-2"]["summary"]["estimator"] if not e.startswith("pcrlb")]
    sections = []
    for group, title in (("mrclam", "MR.CLAM dataset 7: every ordered pair"),
                         ("plaza", "Plaza1 and Plaza2")):  # fmt: skip
        names = [n for n, d in done.items() if d["group"] == group]
        bench = [n for n in names if done[n]["models"] != IN]  # the cases with every estimator
        crossed = [n for n in names if done[n]["models"] == CROSS]
        held = [n for n in bench if done[n]["models"] != CROSS]
        rmse = _table(done, "rmse_pooled", group).loc[bench, est]
        acc = acceptance(done, bench, est)
        lm = pd.DataFrame({n: done[n]["lm"] for n in bench}).T
        lm["isam2 restarts (every run)"] = _table(done, "isam2_restarts", group).loc[bench,
                                                                                     "isam2"]
        lm["isam2 s/run"] = pd.Series({n: done[n]["isam2_seconds"] for n in bench})
        median = pd.DataFrame({n: done[n]["median_anees"] for n in bench}).T
        rej = _table(done, "ranges_rejected", group).loc[bench, [e for e in est
                                                                 if e != "a2-only"]]
        sections += [
            f"## {title}", "",
            "Pooled RMSE of A2's position [m] (the root of the mean over runs and epochs of "
            "the squared error):", "",
            rmse.to_markdown(floatfmt=".3f"), "",
            "Position ANEES (ideal 2) with its 95% interval over the recording's time blocks "
            "and the verdict (↑ optimistic, ✓ consistent, ↓ conservative, ↕ mixed, ? not "
            "enough data to tell; no interval below 5 blocks). The runs share the recording "
            "and differ only in the synthetic fixes and initial errors, so time, not the run, "
            "is the independent unit (docs/verdicts.md):", "",
            verdict_table(done, bench, est).to_markdown(), "",
            "Verdicts over the cross-fitted cases (counts, not a test: the cases share robots, "
            "truth and odometry):", "",
            verdict_counts(done, crossed, est).to_markdown(), "",
            "What fitting the models on the evaluated data hides: per estimator, the median "
            "over the cases of |log(ANEES / 2)| (0 is ANEES 2) with in-sample models (`_in`: "
            "fitted on the whole recording, the evaluated window included), cross-fitted "
            "ones (the default) and models fitted elsewhere, and on how many cases the "
            "in-sample models put it nearer 2:", "",
            models_comparison(done, group, est).to_markdown(floatfmt=".2f"), "",
            "Acceptance: the best causal reference (the better of "
            f"{' and '.join(f'`{e}`' for e in REFERENCES)} by pooled RMSE, where they ran) "
            "at or below every cooperative decentralized estimator, `isam2-smoother` below "
            "every causal estimator (`ok`); `isam2 / pf` above 1 where the causal MAP is not "
            "the best causal estimate; the estimators that claim consistency "
            f"({', '.join(f'`{e}`' for e in est if caveat(e) is None)}) with ANEES above 5. "
            "Not held to it, each with its stated reason: "
            + "; ".join(f"`{e}`: {caveat(e)}" for e in est if caveat(e) is not None) + ".",
            "",
            acc.to_markdown(floatfmt=".3f"), "",
            f"Passed: {int(acc.loc[crossed, 'ok'].sum())} of {len(crossed)} cases with "
            f"cross-fitted models, {int(acc.loc[held, 'ok'].sum())} of {len(held)} with models "
            "fitted elsewhere.", "",
            "Median over runs of the per-run position ANEES: a mean ANEES far above its "
            "median is one run in a wrong basin, a median above 5 is an estimator "
            "overconfident in every run:", "",
            median.to_markdown(floatfmt=".2f"), "",
            "Causal iSAM2 against batch Levenberg-Marquardt over the graph so far (run 0, "
            "eight epochs of the first half of a cross-fitted case, of the window otherwise): "
            "the largest distance between their newest A2 positions [m] and the largest "
            "excess of iSAM2's error (negative log-likelihood) over LM's; how often the fix "
            "and descent checks restarted iSAM2 from a batch optimum in the judged epochs of "
            "every run, and causal iSAM2's seconds per run (`timings.csv`):", "",
            lm.to_markdown(floatfmt=".4f"), "",
            f"Ranges rejected by each estimator's gate (p = {RECORDING_RANGE_GATE:g}) in the "
            "judged epochs of every run:", "",
            rej.to_markdown(floatfmt=".0f"), "",
        ]  # fmt: skip
    sections += [
        "## MR.CLAM's five robots as one team (first 300 s)", "",
        "Robot 1 the anchor (a fix every second), robots 2-5 fixed every 60-120 s; every "
        "pair that ranged is a mutual link.", "",
    ]
    for case, title in (("mrclam_team", "Cross-fitted models"),
                        ("mrclam_team_in", "In-sample models (the diagnostic)")):  # fmt: skip
        team = done[case]["summary"]
        shown = team[team["agent"].isin(["anchors", "others"])]
        shown = shown[~shown["estimator"].str.startswith("pcrlb")]
        sections += [
            f"{title}:", "",
            shown[[c for c in ("estimator", "agent", "rmse_pooled", "anees_pos",
                               "anees_pos_ci_lo", "anees_pos_ci_hi", "verdict",
                               "anees_pos_units", "ranges_rejected", "isam2_restarts")
                   if c in shown]].to_markdown(index=False, floatfmt=".3f"), "",
        ]  # fmt: skip
    info = done["mrclam_1-2"]["info"]
    plan = info["fix_plan"]
    text = [
        "# Recorded data: the validation protocol", "",
        "MR.CLAM dataset 7 (UTIAS; Leung, Halpern, Barfoot & Liu, IJRR 30(8), 2011): camera "
        "ranges between five robots, Vicon truth, wheel odometry. Plaza1 and Plaza2 (Djugash "
        "& Singh, CMU, shipped with gtsam): a robot ranging to UWB beacons; the beacon with "
        "the most ranges is A1, a static agent.", "",
        "Setup (every value is in each case's `run_info.json`): fixes synthesised from the "
        f"truth: A1 every {plan['a1_period']:g} s ({plan['a1_std']:g} m), A2 every "
        f"{plan['a2_gap'][0]:g}-{plan['a2_gap'][1]:g} s ({plan['a2_std']:g} m); the ranges "
        "and odometry are the recorded ones; the unicycle model; iSAM2 with the partial "
        "relinearization check, the fix check (a batch re-solve after an A2 fix that "
        f"disagrees with it, p = {RECORDING_RESTART_CHECK:g}) and the descent check (the "
        "same after an epoch whose updates raised the graph's error, p = "
        f"{RECORDING_RESTART_CHECK:g}), full back-substitution (GTSAM's wildfire threshold "
        f"{info['filters']['isam2_wildfire_threshold']:g}) and every range in the graph "
        f"(its own gate {_graph_gate(info)}); the outlier gate at p = {RECORDING_RANGE_GATE:g} "
        "in every filter (a filter cannot revisit a range it took). `pf` (in the "
        f"cross-fitted cases, {info['filters']['pf_particles']} particles) weighs every "
        "range with a broad component whose share is the link's measured outlier share (the "
        "fitted models' outliers by the rule of succession, (outliers + 1) / (count + 2); "
        f"the least share asked for: {_outlier_share(done)}). {_commits(done)} "
        "Sensor models: the cases without "
        "a suffix are cross-fitted on the recording at hand (the pair's own robots; each half "
        "of the window is judged with models measured on the rest of the recording, the "
        "second as the run continues from the window's start; `calibration.md` in each "
        "case's folder); `_in` cases fit them on the whole recording, the evaluated window "
        "included (in sample: a diagnostic of what fitting on the evaluated data hides, not "
        "a result; the filters only); `_lro` cases use "
        "the models of the other three robots (`real_data/models/without_XY/`, pooled "
        "entries since no name matches); `plaza1_with_plaza2` uses Plaza2's models on "
        "Plaza1 and the other way round ([calibration](real_data/calibration.md) has the "
        "method's checks on held-out halves). Runs differ in the synthetic fix noise and "
        "the initial errors (seed 0), drawn from the start a robot would have: a fix, "
        "velocity zero and a heading prior of "
        f"{info['fix_plan']['init_heading_std']:g} rad.", "",
        *sections,
        "## Commands", "",
        *(d["line"] for d in done.values()), "",
        "`python experiments/real_data.py --force` reruns every case and rewrites this page "
        "(`--report-only` rewrites it from the saved results); "
        "`python experiments/calibrate_recordings.py` the calibration page.", "",
    ]  # fmt: skip
    return text


if __name__ == "__main__":
    main()
