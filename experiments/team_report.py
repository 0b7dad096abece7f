"""Teams through every team estimator, simulated and recorded, into ``reports/teams.md`` and
``reports/teams/<case>/``.

    python experiments/team_report.py [--runs 40] [--recorded-runs 10] [--force]

Simulated: teams of 2, 4 and 8 agents, all-to-all and ring, one and two anchors, on the
geometric paths and with CV-model truth (mutual ranging, the default scenario otherwise).
Recorded: MR.CLAM dataset 7 with all five robots (robot 1 the anchor, then robots 1 and 2)
and Plaza1 with its four beacons as static anchors. Each case is one ``coopfg`` command,
listed in the report; a case whose ``summary.csv`` exists is read back (``--force`` reruns).
Each case is also run with the split rule before issue #28 (``--split-rule legacy``, the
two estimators it changes, into ``<case>_legacy_split``): what the sound split costs or
saves.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import pandas as pd

from coopfg.cli import main
from coopfg.evaluation.metrics import (
    CONSERVATIVE,
    CONSISTENT,
    MIXED,
    OPTIMISTIC,
    TOO_FEW,
    TOO_SHORT,
    paired_ratio_ci,
)

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "mrclam7"
OUT = ROOT / "reports" / "teams"
REPORT = ROOT / "reports" / "teams.md"
#: MR.CLAM's window: iSAM2 over five robots ranging to each other costs ~37 s per run of
#: 300 s (1542 event epochs, measured), growing faster than the window
MRCLAM_WINDOW = ("--start", "0", "--duration", "300")
#: the estimators in the order the tables show them
ORDER = ("ut-sci", "ut-sci-radial", "ut-ci", "naive-ut-kf", "naive-ekf", "solo",
         "central-ekf", "isam2", "isam2-smoother", "pcrlb", "pcrlb-smoother")  # fmt: skip
#: the files of a case kept in reports/teams/<case>/ (epochs.csv and the sweep's chunks are
#: megabytes each; the command remakes them)
KEEP = {"summary.csv", "summary.md", "runs.csv", "timings.csv", "run_info.json", "nees.png",
        "rmse.png", "trajectory_ut-sci.png", "SECONDS"}  # fmt: skip
#: a mark for every verdict nees_test gives, in the order the counts list them
MARK = {OPTIMISTIC: "↑", MIXED: "↕", CONSISTENT: "✓", CONSERVATIVE: "↓", TOO_FEW: "?",
        TOO_SHORT: "?"}  # fmt: skip
#: the estimators the split between agents changes (issue #28), rerun with the rule before
#: it into reports/teams/<case>_legacy_split/
SPLIT = ("ut-sci", "ut-sci-radial")
LEGACY = ["--estimators", ",".join(SPLIT), "--split-rule", "legacy"]


def simulated_cases(runs: int) -> list[tuple[str, list[str]]]:
    cases = []
    for n in (2, 4, 8):
        for topology in ("all", "ring"):
            if n == 2 and topology == "ring":
                continue  # the ring of two is its one link
            for anchors in (1, 2):
                if n == 2 and anchors == 2:
                    continue  # two anchors of two leave no agent to localize
                for truth in ("paths", "cv"):
                    argv = ["compare", "--agents", str(n), "--topology", topology, "--mutual",
                            "--anchors", str(anchors), "--runs", str(runs),
                            "--chunk-size", str(max(1, runs // 4))]  # fmt: skip
                    if truth == "cv":
                        argv += ["--truth-motion", "cv"]
                    cases.append((f"n{n}_{topology}_a{anchors}_{truth}", argv))
    return cases


def recorded_cases(runs: int) -> list[tuple[str, list[str]]]:
    mr = ["dataset", "mrclam", "--root", str(DATA), "--agents", "1,2,3,4,5", *MRCLAM_WINDOW]
    return [
        ("mrclam_5robots_1anchor", [*mr, "--anchors", "1", "--runs", str(runs)]),
        ("mrclam_5robots_2anchors", [*mr, "--anchors", "1,2", "--runs", str(runs)]),
        ("plaza1_4beacons", ["dataset", "plaza", "--name", "Plaza1", "--beacons", "all",
                             "--runs", str(runs)]),  # fmt: skip
    ]


def run_case(name: str, argv: list[str], force: bool) -> dict:
    out = OUT / name
    if force or not (out / "summary.csv").exists():
        t0 = time.perf_counter()
        if main([*argv, "--out", str(out), "--no-progress"]) != 0:
            raise SystemExit(f"{name} failed")
        (out / "SECONDS").write_text(f"{time.perf_counter() - t0:.0f}\n")
        for path in out.iterdir():  # what is committed: the summary, the runs, the figures
            if path.name not in KEEP:
                shutil.rmtree(path) if path.is_dir() else path.unlink()
    shown = " ".join("../shared/data/mrclam7" if c == str(DATA) else c for c in argv)
    return {
        "summary": pd.read_csv(out / "summary.csv"),
        "timings": pd.read_csv(out / "timings.csv").set_index("estimator"),
        "runs": pd.read_csv(out / "runs.csv"),
        "info": json.loads((out / "run_info.json").read_text()),
        "line": f"- `{name}` ({float((out / 'SECONDS').read_text()):.0f} s): "
        f"`coopfg {shown} --out reports/teams/{name}`",
    }


def group_table(done: dict, group: str, column: str, fmt: str = ".3f") -> pd.DataFrame:
    """One value per case (rows) and estimator (columns) for one group of agents."""
    rows = {}
    for name, d in done.items():
        s = d["summary"]
        s = s[s["agent"] == group].set_index("estimator")
        if s.empty:
            continue
        rows[name] = {e: f"{s.loc[e, column]:{fmt}}" for e in ORDER if e in s.index}
    return pd.DataFrame(rows).T


def anees_table(done: dict, group: str) -> pd.DataFrame:
    rows = {}
    for name, d in done.items():
        s = d["summary"]
        s = s[s["agent"] == group].set_index("estimator").dropna(subset=["anees_pos"])
        rows[name] = {
            e: f"{s.loc[e, 'anees_pos']:.3g} [{s.loc[e, 'anees_pos_ci_lo']:.3g}, "
            f"{s.loc[e, 'anees_pos_ci_hi']:.3g}] {MARK[s.loc[e, 'verdict']]}"
            for e in ORDER if e in s.index
        }
    return pd.DataFrame(rows).T


def seconds_table(done: dict) -> pd.DataFrame:
    return pd.DataFrame({
        name: {e: f"{d['timings'].loc[e, 'seconds_per_run']:.3g}" for e in ORDER
               if e in d["timings"].index}
        for name, d in done.items()
    }).T  # fmt: skip


def cell(d: dict, estimator: str, group: str, column: str):
    s = d["summary"]
    return s[(s["estimator"] == estimator) & (s["agent"] == group)][column].iloc[0]


def value(d: dict, estimator: str, group: str, column: str) -> float:
    return float(cell(d, estimator, group, column))


def verdict_counts(done: dict, estimator: str, group: str = "others") -> str:
    """'optimistic in 3, consistent in 10, ... of 18' over the cases, in words."""
    counts: dict[str, int] = {}
    for d in done.values():
        v = cell(d, estimator, group, "verdict")
        counts[v] = counts.get(v, 0) + 1
    return ", ".join(f"{v} in {counts[v]}" for v in MARK if v in counts) + f" of {len(done)}"


def why_not_consistent(done: dict, estimators) -> list[str]:
    """For each case where a centralized estimator's verdict is mixed or optimistic: the
    per-run ANEES of the non-anchors behind it (median, the worst runs), from runs.csv."""
    out = []
    for name, d in done.items():
        for e in estimators:
            verdict = cell(d, e, "others", "verdict")
            if verdict not in (MIXED, OPTIMISTIC):
                continue
            runs = d["runs"]
            v = runs[(runs["estimator"] == e) & (runs["agent"] == "others")]["anees_pos_run"]
            worst = v.sort_values(ascending=False).head(3)
            out.append(f"  - `{name}`, `{e}` {verdict}: per-run ANEES median {v.median():.2f}, "
                       f"{int((v > 2).sum())} of {v.size} runs above 2, the worst "
                       + ", ".join(f"{x:.3g}" for x in worst) + ".")  # fmt: skip
    return out


def split_ratio(d: dict, old: dict, estimator: str) -> tuple[float, float, float]:
    """The non-anchors' mean per-run RMSE of ``estimator`` in case ``d`` over that under the
    legacy split (``old``), paired on the same runs: (ratio, lo, hi)."""
    def rmse(done):
        r = done["runs"]
        r = r[(r["estimator"] == estimator) & (r["agent"] == "others")].sort_values("run")
        return r["rmse"].to_numpy()

    return paired_ratio_ci(rmse(d), rmse(old))


def split_table(done: dict, legacy: dict) -> pd.DataFrame:
    """Per case: the non-anchors' RMSE and ANEES of the estimators the split changes, under
    the rule before issue #28 and under the split, and the paired RMSE ratio."""
    rows = {}
    for name, d in done.items():
        old, row = legacy[name], {}
        for e in SPLIT:
            ratio, lo, hi = split_ratio(d, old, e)
            row[f"{e} RMSE"] = (f"{value(old, e, 'others', 'rmse_mean'):.3f} → "
                                f"{value(d, e, 'others', 'rmse_mean'):.3f} "
                                f"({ratio:.3f} [{lo:.3f}, {hi:.3f}])")  # fmt: skip
            row[f"{e} ANEES"] = " → ".join(
                f"{value(x, e, 'others', 'anees_pos'):.3g} {MARK[cell(x, e, 'others', 'verdict')]}"
                for x in (old, d))
        rows[name] = row
    return pd.DataFrame(rows).T


def reading(sim: dict, rec: dict, sim_legacy: dict) -> list[str]:
    """What the tables say about information reuse, in numbers taken from them."""
    def span(values):
        return f"{min(values):.2f}-{max(values):.2f}"

    def ratio(d, a, b, column="rmse_mean"):
        return value(d, a, "others", column) / value(d, b, "others", column)

    def anees(done, e):  # the non-anchors' ANEES over the cases
        return span([value(d, e, "others", "anees_pos") for d in done.values()])

    def cost(e, of="isam2"):  # RMSE of e over that of ``of``, over the simulated cases
        return span([ratio(d, e, of) for d in sim.values()])

    pair = {n: d for n, d in sim.items() if n.startswith("n2_")}
    teams = {n: d for n, d in sim.items() if not n.startswith("n2_")}
    by_size: dict[str, list[float]] = {}
    for n, d in teams.items():
        by_size.setdefault(n.split("_")[0][1:], []).append(value(d, "naive-ekf", "others",
                                                                 "anees_pos"))  # fmt: skip
    sizes = "; ".join(f"{k} agents {span(v)}" for k, v in sorted(by_size.items(), key=lambda
                                                                  kv: int(kv[0])))  # fmt: skip
    cv = {n: d for n, d in sim.items() if n.endswith("_cv")}
    paths = {n: d for n, d in sim.items() if n.endswith("_paths")}

    def over_bound(done):  # isam2's pooled RMSE over the bound's, the quantity it bounds
        return span([ratio(d, "isam2", "pcrlb", "rmse_pooled") for d in done.values()])
    lines = [
        "- **Information reuse is born when estimates flow both ways.** In the team of two "
        "(one anchor, one other) the anchor needs nothing from its partner, so the naive "
        "EKF's prior and the broadcast it fuses are nearly independent: its ANEES for the "
        f"non-anchor is {anees(pair, 'naive-ekf')}"
        f" ({verdict_counts(pair, 'naive-ekf')}). With mutual ranging among 4 and 8 agents "
        "the non-anchors fuse each other's estimates, which already hold what they sent: "
        f"its ANEES is {sizes} ({verdict_counts(teams, 'naive-ekf')}). `naive-ut-kf`, which "
        "also reuses its own prior inside the UT pseudo-measurement, is optimistic by orders "
        f"of magnitude ({verdict_counts(sim, 'naive-ut-kf')}).",
        f"- **Split CI pays for consistency in accuracy.** `ut-sci`: "
        f"{verdict_counts(sim, 'ut-sci')} simulated cases, at {cost('ut-sci')}x the RMSE of "
        f"the centralized `isam2` and {cost('solo', 'ut-sci')}x better than each agent alone "
        f"(`solo`); `ut-ci` (CI: all of its prior taken as dependent, which only enlarges "
        f"its covariance): {verdict_counts(sim, 'ut-ci')}, at "
        f"{cost('ut-ci')}x. The naive EKF is closer to `isam2` ({cost('naive-ekf')}x) "
        "because it claims information it does not have. `ut-sci-radial` keeps only the "
        f"line-of-sight part of the pseudo-measurement: {verdict_counts(sim, 'ut-sci-radial')}"
        ". Both take as independent only what no partner can hold yet (issue #28, "
        "`coopfg/estimators/split_schedule.py`); under the rule before it, which kept an "
        "agent's own "
        "information and its partners' independent parts independent after broadcasting "
        "them, `ut-sci-radial` was " + verdict_counts(sim_legacy, "ut-sci-radial") + " and "
        "`ut-sci` " + verdict_counts(sim_legacy, "ut-sci") + "; the sound split costs "
        "`ut-sci` " + span([split_ratio(d, sim_legacy[n], "ut-sci")[0]
                            for n, d in sim.items()]) + "x and `ut-sci-radial` "
        + span([split_ratio(d, sim_legacy[n], "ut-sci-radial")[0] for n, d in sim.items()])
        + "x its RMSE under the old rule (section 'The split between agents').",
        f"- **The centralized benchmark.** With CV truth (the filters' model) `isam2` is "
        f"{verdict_counts(cv, 'isam2')} and `central-ekf` {verdict_counts(cv, 'central-ekf')}; "
        f"on the geometric paths `isam2` is {verdict_counts(paths, 'isam2')} and "
        f"`central-ekf` {verdict_counts(paths, 'central-ekf')} (there the truth is no draw "
        "of the CV model the filters are told, so the verdict is that of the model's fit, and "
        "the bound is that of the filters' model). `isam2`'s pooled RMSE is "
        f"{over_bound(cv)}x the team PCRLB's with CV truth (Tichavsky's bound, the range "
        f"information's expectation over the truth: a floor) and {over_bound(paths)}x on "
        "the geometric paths (the bound for each run's given trajectory with the model's "
        "process noise: no floor). Where a verdict is mixed or optimistic, the per-run values "
        "behind it:",
        *why_not_consistent(sim, ("central-ekf", "isam2")),
    ]
    mr = {n: d for n, d in rec.items() if n.startswith("mrclam")}
    beacons = {n: d for n, d in rec.items() if n.startswith("plaza")}
    if mr and beacons:
        lines.append(
            "- **On the recordings.** Where the robots range to each other both ways "
            f"(MR.CLAM), the naive EKF's ANEES is {anees(mr, 'naive-ekf')} "
            f"({verdict_counts(mr, 'naive-ekf')}): information reuse on real ranges. Where "
            "the partners are static beacons that fuse nothing (Plaza1), nothing comes back "
            "twice: the naive EKF's RMSE is "
            f"{span([ratio(d, 'naive-ekf', 'isam2') for d in beacons.values()])}x `isam2`'s, "
            f"its ANEES {anees(beacons, 'naive-ekf')} ({verdict_counts(beacons, 'naive-ekf')}). "
            f"`isam2` on MR.CLAM: {verdict_counts(mr, 'isam2')} (ANEES {anees(mr, 'isam2')}; "
            "the recordings' odometry bias is not in any model, issue #11)."
        )
    for name, d in rec.items():
        lines.append(
            f"- `{name}`: non-anchors' RMSE `ut-sci` "
            f"{value(d, 'ut-sci', 'others', 'rmse_mean'):.3f} m, "
            f"`naive-ekf` {value(d, 'naive-ekf', 'others', 'rmse_mean'):.3f} m, `solo` "
            f"{value(d, 'solo', 'others', 'rmse_mean'):.3f} m, `isam2` "
            f"{value(d, 'isam2', 'others', 'rmse_mean'):.3f} m; ANEES `naive-ekf` "
            f"{value(d, 'naive-ekf', 'others', 'anees_pos'):.3g} "
            f"({cell(d, 'naive-ekf', 'others', 'verdict')}), `ut-sci` "
            f"{value(d, 'ut-sci', 'others', 'anees_pos'):.3g} "
            f"({cell(d, 'ut-sci', 'others', 'verdict')}), `isam2` "
            f"{value(d, 'isam2', 'others', 'anees_pos'):.3g} "
            f"({cell(d, 'isam2', 'others', 'verdict')})."
        )
    return lines


CAPTION = (
    "Position ANEES of the group (ideal 2) [95% CI] and the verdict (↑ optimistic, "
    "✓ consistent, ↓ conservative, ↕ mixed: the sign test on the per-run values disagrees "
    "with the mean, ? not enough runs (on a recording: data) to tell: the interval covers 2 "
    "but reaches outside [1.54, 2.6], or fewer than 5 units; docs/verdicts.md)."
)


def section(title: str, done: dict, note: str) -> list[str]:
    lines = [f"## {title}", "", note, ""]
    for group, what in (("others", "the non-anchors"), ("anchors", "the anchors")):
        lines += [f"Mean per-run RMSE of {what} [m]:", "",
                  group_table(done, group, "rmse_mean").to_markdown(), ""]  # fmt: skip
    lines += [f"Non-anchors: {CAPTION}", "", anees_table(done, "others").to_markdown(), "",
              "Seconds per run (a team's run, all agents):", "",
              seconds_table(done).to_markdown(), ""]  # fmt: skip
    return lines


def main_report() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40, help="runs per simulated case")
    ap.add_argument("--recorded-runs", type=int, default=10, help="runs per recorded case")
    ap.add_argument("--force", action="store_true", help="rerun cases already there")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    sim = {n: run_case(n, a, args.force) for n, a in simulated_cases(args.runs)}
    rec = {n: run_case(n, a, args.force) for n, a in recorded_cases(args.recorded_runs)}
    sim_legacy = {n: run_case(f"{n}_legacy_split", [*a, *LEGACY], args.force)
                  for n, a in simulated_cases(args.runs)}  # fmt: skip
    rec_legacy = {n: run_case(f"{n}_legacy_split", [*a, *LEGACY], args.force)
                  for n, a in recorded_cases(args.recorded_runs)}  # fmt: skip
    info = next(iter(sim.values()))["info"]
    lines = [
        "# Teams: the cost of decentralization and of information reuse",
        "",
        "Written by `experiments/team_report.py`; every case below is one `coopfg` command "
        "(listed at the end) whose full output is in `reports/teams/<case>/`. Cases are named "
        "`n<agents>_<topology>_a<anchors>_<truth>`: `paths` the geometric paths (anchors on "
        "A1's rectangle, the others on the scenario's path), `cv` truth drawn from the CV "
        "model; every range mutual (both ends fuse it), anchors fixed every epoch, the others "
        "the pair's sporadic fixes. Versions: " + ", ".join(
            f"{k} {v}" for k, v in info.get("versions", {}).items()) + ".",
        "",
        "## What the numbers show",
        "",
        *reading(sim, rec, sim_legacy),
        "",
        *section("Simulated teams", sim, f"{args.runs} runs per case, "
                 f"{info['scenario']['epochs']} epochs, range std "
                 f"{info['scenario']['range_std']} m."),
        *section("Recorded teams", rec, "MR.CLAM dataset 7, all five robots, the first "
                 f"{MRCLAM_WINDOW[-1]} s (one anchor, then two), and Plaza1 with its robot and "
                 "four beacons (static anchors; they fuse nothing, so nothing flows back to "
                 f"the robot twice): recorded ranges, synthesised fixes, {args.recorded_runs} "
                 "runs differing in the fix noise and initial errors, unicycle model."),
        "## The split between agents",
        "",
        "The non-anchors of every case above under the split rule before issue #28 "
        "(`--split-rule legacy`: an agent's own information, and what it fused of its "
        "partners' independent parts, stay independent after they were broadcast) → under "
        "the sound split (only what no partner can hold yet; "
        "`coopfg/estimators/split_schedule.py`): "
        "mean per-run RMSE [m] (its ratio, paired on the same runs, with a 95% interval) "
        "and position ANEES with its verdict. The other estimators do not depend on the "
        "split.",
        "",
        split_table({**sim, **rec}, {**sim_legacy, **rec_legacy}).to_markdown(),
        "",
        "## Commands",
        "",
        *(d["line"] for done in (sim, rec, sim_legacy, rec_legacy) for d in done.values()),
        "",
    ]  # fmt: skip
    REPORT.write_text("\n".join(lines))
    print(f"wrote {REPORT}")


if __name__ == "__main__":
    main_report()
