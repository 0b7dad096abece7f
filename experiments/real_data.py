"""Recorded data through every estimator: MR.CLAM Dataset 7 (two robot pairs, each robot
in both roles) and Plaza1, with the odometry-driven unicycle model and, for comparison,
the constant-velocity model, into ``reports/real_data.md`` and ``reports/real_data/``.

    python experiments/real_data.py [--runs 10] [--force]

Each case is one ``coopfg dataset ...`` command (listed in the report). Fixes are
synthesised from the ground truth (there is no GNSS indoors): A1 every second (0.05 m), A2
every 60-120 s (0.5 m); ranges are the recorded ones. The sensor models the filters are
told are measured on the recordings (``experiments/calibrate_recordings.py``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import pandas as pd

from coopfg.cli import main

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "mrclam7"
OUT = ROOT / "reports" / "real_data"
MRCLAM_PAIRS = ("1-2", "2-1", "1-3", "3-1")


def _mrclam(pair: str, *extra: str) -> list[str]:
    a1, a2 = pair.split("-")
    return ["dataset", "mrclam", "--root", str(DATA), "--a1", a1, "--a2", a2, *extra]


#: (name, motion model, command); the CV cases use the CV density of the CV-era report
CASES = [
    *((f"mrclam_{p}", "unicycle", _mrclam(p)) for p in MRCLAM_PAIRS),
    ("plaza1", "unicycle", ["dataset", "plaza", "--name", "Plaza1"]),
    *((f"mrclam_{p}_cv", "cv", _mrclam(p, "--motion", "cv", "--q", "0.01")) for p in MRCLAM_PAIRS),
    # the first 600 s of Plaza1's 1934 s: with the CV model iSAM2's cost grows about
    # quadratically here (1.3 s for 288 epochs, 6.0 s for 580, measured)
    (
        "plaza1_cv",
        "cv",
        [
            "dataset",
            "plaza",
            "--name",
            "Plaza1",
            "--motion",
            "cv",
            "--q",
            "0.05",
            "--duration",
            "600",
        ],
    ),
]


def reading(rmse: pd.DataFrame, anees: pd.DataFrame, verdicts: pd.DataFrame) -> list[str]:
    out = []
    for case in rmse.index:
        r, a = rmse.loc[case], anees.loc[case]
        better = [e for e in anees.columns if e != "a2-only" and r[e] < r["a2-only"]]
        worse = [e for e in anees.columns if e != "a2-only" and r[e] >= r["a2-only"]]
        over = [e for e in anees.columns if verdicts.loc[case, e] == "optimistic"]
        out.append(
            f"- `{case}`: `ut-sci` {r['ut-sci']:.2f} m against `a2-only` {r['a2-only']:.2f} m "
            f"({r['ut-sci'] / r['a2-only']:.2f}x), `isam2` {r['isam2']:.2f} m and "
            f"`isam2-smoother` {r['isam2-smoother']:.2f} m; below A2 alone: "
            f"{', '.join(better) or 'none'}"
            + (f"; not below: {', '.join(worse)}" if worse else "")
            + f". ANEES of `ut-sci` {a['ut-sci']:.2f}, `ut-sci-radial` {a['ut-sci-radial']:.2f}, "
            f"`ut-ci` {a['ut-ci']:.2f}; optimistic: {', '.join(over) or 'none'}."
        )
    return out


def _span(values: pd.Series, fmt: str = ".2f") -> str:
    return f"{values.min():{fmt}}-{values.max():{fmt}}"


def observations(rmse: pd.DataFrame, anees: pd.DataFrame) -> list[str]:
    """What the unicycle tables say across cases, in numbers taken from them."""
    mr = [c for c in rmse.index if c.startswith("mrclam")]
    vs_alone = rmse["ut-sci"] / rmse["a2-only"]
    vs_isam2 = rmse["ut-sci"] / rmse["isam2"]
    below = int((vs_alone < 1).sum())
    where = "in every case" if below == len(vs_alone) else f"in {below} of {len(vs_alone)} cases"
    ci_over_sci = rmse["ut-ci"] / rmse["ut-sci"]
    return [
        f"- `ut-sci` is below `a2-only` {where} ({_span(vs_alone)}x its RMSE) and "
        f"{_span(vs_isam2)}x the causal `isam2`; `ut-ci` is {_span(ci_over_sci)}x `ut-sci`.",
        f"- Consistency: `ut-sci` ANEES {_span(anees['ut-sci'])}, `ut-ci` "
        f"{_span(anees['ut-ci'])}; `naive-ut-kf`, which fuses the pseudo-measurement as if it "
        f"were independent of the prior it is built from, {_span(anees['naive-ut-kf'], '.0f')}: "
        "information reuse, on real ranges.",
        f"- On MR.CLAM the EKF-type centralized filters are overconfident (`central-ekf` ANEES "
        f"{_span(anees.loc[mr, 'central-ekf'])}, `naive-ekf` {_span(anees.loc[mr, 'naive-ekf'])}) "
        f"and `isam2` less so ({_span(anees.loc[mr, 'isam2'])}): between A2's fixes the "
        "heading is uncertain by tens of degrees (turn density 3e-3 rad²/s), and a range "
        "linearised once at a wrong heading moves the heading too far; iSAM2 relinearizes. "
        "Plaza's heading is well known and there all three agree.",
        "- A2 alone has ANEES "
        f"{_span(anees.loc[mr, 'a2-only'])} on MR.CLAM: the odometry's wheel-scale bias is "
        "not white noise (calibration), and the EKF prediction of a poorly known heading is "
        "linearised.",
    ]


ANEES_CAPTION = (
    "Position ANEES (ideal 2) and the verdict of the t-test on the per-run averages "
    "(↑ optimistic: interval above 2; ✓ consistent: covers 2; ↓ conservative: below 2). "
    "The runs share the recorded ranges and odometry and differ only in the synthetic fixes "
    "and initial errors, so each verdict is conditional on this recording's noise: it says "
    "whether the covariance covers the spread that the synthetic parts produce around it, "
    "not how the estimator would fare on other recordings."
)


def run_cases(runs: int, force: bool) -> dict[str, dict]:
    """Run (or read back) every case: its summary, wall time and the command shown."""
    done = {}
    for name, motion, argv in CASES:
        out = OUT / name
        t0 = time.perf_counter()
        if force or not (out / "summary.csv").exists():
            if main([*argv, "--runs", str(runs), "--out", str(out)]) != 0:
                raise SystemExit(f"{name} failed")
            (out / "SECONDS").write_text(f"{time.perf_counter() - t0:.0f}\n")
        summary = pd.read_csv(out / "summary.csv").set_index("estimator")
        used = int(summary["runs"].iloc[0])
        shown = [*argv, "--runs", str(used), "--out", f"reports/real_data/{name}"]
        shown = " ".join("../shared/data/mrclam7" if c == str(DATA) else c for c in shown)
        seconds = float((out / "SECONDS").read_text())
        done[name] = {
            "motion": motion,
            "summary": summary,
            "runs": used,
            "line": f"- `{name}` ({seconds:.0f} s): `coopfg {shown}`",
            "info": json.loads((out / "run_info.json").read_text()),
        }
    return done


def tables(done: dict, motion: str) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """RMSE (with the bounds), position ANEES and its verdict, one row per case of
    ``motion``."""
    rmse, anees, verdict = {}, {}, {}
    for name, d in done.items():
        if d["motion"] == motion:
            s = d["summary"]
            rmse[name] = s["rmse_mean"]
            anees[name] = s["anees_pos"].dropna()
            verdict[name] = s["verdict"].dropna()
    return pd.DataFrame(rmse).T, pd.DataFrame(anees).T, pd.DataFrame(verdict).T


#: How a verdict is marked beside its ANEES in the report's tables.
MARK = {"optimistic": "↑", "conservative": "↓", "consistent": "✓", "mixed": "↕"}


def model_tables(
    rmse: pd.DataFrame, anees: pd.DataFrame, verdicts: pd.DataFrame, anees_caption: str
) -> list[str]:
    """The RMSE and ANEES tables of one motion model, as report lines."""
    marked = anees.copy().astype(object)
    for case in anees.index:
        for e in anees.columns:
            marked.loc[case, e] = f"{anees.loc[case, e]:.2f} {MARK[verdicts.loc[case, e]]}"
    return [
        "Mean per-run RMSE of A2's position [m]:",
        "",
        rmse.to_markdown(floatfmt=".3f"),
        "",
        anees_caption,
        "",
        marked.to_markdown(),
        "",
    ]


def model_comparison(done: dict) -> pd.DataFrame:
    """ut-sci, a2-only and isam2-smoother RMSE with each motion model, per case."""
    rows = []
    for name, d in done.items():
        if d["motion"] != "unicycle" or f"{name}_cv" not in done:
            continue
        cv = done[f"{name}_cv"]["summary"]["rmse_mean"]
        uni = d["summary"]["rmse_mean"]
        row = {"case": name}
        for e in ("ut-sci", "a2-only", "central-ekf", "isam2-smoother"):
            row[f"{e} cv"] = cv[e]
            row[f"{e} unicycle"] = uni[e]
        rows.append(row)
    return pd.DataFrame(rows).set_index("case")


def main_report() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--force", action="store_true", help="recompute cases already in reports/")
    a = ap.parse_args()
    done = run_cases(a.runs, a.force)
    uni_rmse, uni_anees, uni_verdict = tables(done, "unicycle")
    cv_rmse, cv_anees, cv_verdict = tables(done, "cv")
    plan = done["mrclam_1-2"]["info"]["fix_plan"]
    plaza_plan = done["plaza1"]["info"]["fix_plan"]
    windows = {n: f"{d['info']['window_s']:.0f} s" for n, d in done.items()}
    text = [
        "# Recorded data",
        "",
        "MR.CLAM Dataset 7 (UTIAS; K. Y. K. Leung, Y. Halpern, T. D. Barfoot and H. H. T. Liu, "
        '"The UTIAS multi-robot cooperative localization and mapping dataset", IJRR 30(8), '
        "2011): camera ranges between two robots, Vicon ground truth, wheel odometry. Plaza1 "
        "(Djugash & Singh, CMU, shipped with gtsam): a robot ranging to UWB beacons, with "
        "odometry; the beacon with the most ranges is A1, a static agent whose position is "
        "known (zero odometry, fixes every second).",
        "",
        "Setup (every value is in each case's `run_info.json`): fixes synthesised from the "
        "ground truth plus noise, since there is no GNSS indoors: A1 every "
        f"{plan['a1_period']:g} s with {plan['a1_std']:g} m, A2 every "
        f"{plan['a2_gap'][0]:g}-{plan['a2_gap'][1]:g} s with {plan['a2_std']:g} m (one "
        "schedule per seed); the ranges are the recorded ones. A2 starts with "
        f"{plan['init_pos_std']:g} m position and {plan['init_heading_std']:g} rad heading "
        "errors. The sensor models the filters are told were measured on the recordings "
        "([calibration](real_data/calibration.md)): MR.CLAM ranges "
        f"{plan['range_std']:g} m; Plaza ranges divided by {plaza_plan['range_scale']:g} "
        f"(they read 7% long) and told {plaza_plan['range_std']:g} m; odometry densities "
        f"(forward, lateral, turn) MR.CLAM {plan['odom_q_forward']:g}, "
        f"{plan['odom_q_lateral']:g} m²/s, {plan['odom_q_turn']:g} rad²/s; Plaza "
        f"{plaza_plan['odom_q_forward']:g}, {plaza_plan['odom_q_lateral']:g} m²/s, "
        f"{plaza_plan['odom_q_turn']:g} rad²/s. Runs differ in the synthetic fix noise and "
        "the initial errors (seed 0); runs per case: "
        + ", ".join(f"{n} {d['runs']}" for n, d in done.items())
        + ". Windows: "
        + ", ".join(f"{n} {w}" for n, w in windows.items())
        + ".",
        "",
        "## Odometry-driven unicycle model (the `coopfg dataset` default)",
        "",
        "State [x, y, heading] per agent, driven by the dead-reckoned odometry increments; "
        "iSAM2 on `Pose2` variables with `BetweenFactorPose2`, `PoseTranslationPrior2D` fixes "
        "and `RangeFactorPose2`.",
        "",
        *model_tables(uni_rmse, uni_anees, uni_verdict, ANEES_CAPTION),
        "Reading (numbers from the tables above):",
        "",
        *reading(uni_rmse, uni_anees, uni_verdict),
        "",
        "Across cases:",
        "",
        *observations(uni_rmse, uni_anees),
        "",
        "## Constant-velocity model, for comparison (`--motion cv`)",
        "",
        *model_tables(cv_rmse, cv_anees, cv_verdict, "Position ANEES and verdict:"),
        *reading(cv_rmse, cv_anees, cv_verdict),
        "",
        "## The two models side by side (RMSE [m])",
        "",
        model_comparison(done).to_markdown(floatfmt=".3f"),
        "",
        "The CV model does not fit robots that stop, turn on the spot and run at 5 cm/s "
        "(MR.CLAM), nor, with one beacon and fixes 60-120 s apart, a robot at 1 m/s (Plaza): "
        "the odometry is what makes the cooperative estimate metre- rather than "
        "several-metre-accurate.",
        "",
        "The PCRLB rows are the bounds of the filters' model along the true trajectory, not "
        "of the recording: the real motion does not follow the model's random process, so "
        "they are not floors here, and an estimator can go below them without being wrong "
        "(each case's `summary.csv` has `rmse_pooled`, the quantity a bound bounds).",
        "",
        "## Commands",
        "",
        *(d["line"] for d in done.values()),
        "",
        "`python experiments/real_data.py --force` reruns them all and rewrites this page; "
        "`python experiments/calibrate_recordings.py` rewrites the calibration. Each "
        "directory under `real_data/` holds `summary.csv`, `summary.md`, `nees.png`, "
        "`trajectory_ut-sci.png`, `trajectory_a2-only.png`, `runs.csv`, `epochs.csv` and "
        "`run_info.json` (settings, seed, versions).",
        "",
    ]
    (ROOT / "reports" / "real_data.md").write_text("\n".join(text))


if __name__ == "__main__":
    main_report()
