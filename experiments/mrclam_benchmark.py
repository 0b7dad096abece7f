"""The range-only MR.CLAM benchmark: an MR.CLAM dataset's five robots as one team, with one
and with two anchors, every estimator coopfg has on the same runs, ranges only (the
recording's measurements of the other robots, no bearings), the sensor models cross-fitted
and the recording-level verdicts; into ``reports/mrclam/<dataset>.md`` and
``reports/mrclam/<dataset>/<case>/``.

    python experiments/mrclam_benchmark.py --root DIR [--runs 20] [--start S] [--duration S]
        [--workers N | --scheduler ADDR] [--chunk-size N] [--cases NAMES] [--force]

``DIR`` is any MR.CLAM dataset folder (Datasets 1-9 share the format: ``Robot<i>_*.dat``,
``Barcodes.dat``). Each case is one ``coopfg dataset mrclam`` command, listed in the
report: ``--agents 1,2,3,4,5`` with ``--anchors 1`` (robot 1 fixed every second, the others
on the sporadic fixes of the pair's A2) or ``--anchors 1,2``; mutual ranging, no lost
broadcasts (the peers' published setting). A case whose ``summary.csv`` exists is read
back unless ``--force``. ``--workers``, ``--scheduler`` and ``--chunk-size`` are passed to
every case as ``coopfg dataset`` takes them (the same tasks give the same numbers wherever
they run). ``--cases one_anchor`` (or ``two_anchors``) computes that case alone, so two
processes or machines can share the benchmark; the report lists the cases that are done,
and a last call without ``--cases`` reads every case back and writes the whole report.

Per case the non-anchors' figures (group ``others``): pooled RMSE with its interval,
RMSE over the best causal centralized reference (the better of ``isam2`` and
``central-ekf`` by pooled RMSE), ANEES with the recording-level interval and verdict (runs
of one recording share its truth and odometry, so the interval comes from time blocks, not
runs: ``inference`` in summary.csv), the numbers sent per agent and epoch and the ranges
each gate rejected; whether the verdict agrees with what the estimator claims. Figures:
RMSE and ANEES per estimator, both cases side by side.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from coopfg.cli import main  # noqa: E402
from coopfg.estimators.registry import make_estimator  # noqa: E402
from coopfg.evaluation.metrics import CONSERVATIVE, CONSISTENT, TOO_FEW, TOO_SHORT  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "reports" / "mrclam"
ROBOTS = "1,2,3,4,5"
CASES = {"one_anchor": "1", "two_anchors": "1,2"}
REFERENCES = ("isam2", "central-ekf")
GROUP = "others"  # the non-anchors: whom the ranges localize
KEEP = {"summary.csv", "summary.md", "timings.csv", "run_info.json", "calibration.json",
        "calibration.md", "nees.png", "rmse.png", "trajectory_ut-sci.png", "SECONDS",
        "REQUEST"}  # fmt: skip
#: the peers' range + bearing figures on MR.CLAM (average RMSE [m], no communication
#: failure), for context only: no published table has range-only figures
PEERS = {"LS-Cen": 0.258, "LS-BDA": 0.270, "GS-CI": 0.306, "LS-CI": 0.282, "GS-SCI": 0.447}


def dataset_name(root: Path) -> str:
    """A name for the dataset folder: ``mrclam7`` for ``.../MRCLAM_Dataset7`` or ``mrclam7``."""
    digits = re.findall(r"\d+", root.resolve().name)
    return f"mrclam{digits[-1]}" if digits else root.resolve().name.lower()


def case_argv(args, anchors: str) -> list[str]:
    argv = ["dataset", "mrclam", "--root", str(args.root), "--agents", ROBOTS, "--anchors",
            anchors, "--mutual", "--runs", str(args.runs), "--seed", str(args.seed)]  # fmt: skip
    if args.start:
        argv += ["--start", f"{args.start:g}"]
    if args.duration is not None:
        argv += ["--duration", f"{args.duration:g}"]
    if args.estimators:
        argv += ["--estimators", args.estimators]
    return argv


def execution_argv(args) -> list[str]:
    """The execution options, passed on (not part of what a case is)."""
    out = []
    for flag, value in (("--workers", args.workers), ("--scheduler", args.scheduler),
                        ("--chunk-size", args.chunk_size)):  # fmt: skip
        if value is not None:
            out += [flag, str(value)]
    return out


def holds_the_case(out: Path, args, anchors: str) -> bool:
    """Whether ``out`` holds this case's results already: its run_info.json records the
    same dataset folder, anchors, runs, seed, start, duration and estimators (else the
    case is rerun, never read back under another request's header)."""
    try:
        info = json.loads((out / "run_info.json").read_text())
        told = json.loads((out / "REQUEST").read_text())
    except (OSError, ValueError):
        return False
    return (out / "summary.csv").exists() and told == request(args, anchors) \
        and info.get("runs") == args.runs and info.get("seed") == args.seed  # fmt: skip


def request(args, anchors: str) -> dict:
    """What a case is, recorded beside its results (``REQUEST``)."""
    return {"root": str(Path(args.root).resolve()), "anchors": anchors, "runs": args.runs,
            "seed": args.seed, "start": args.start, "duration": args.duration,
            "estimators": args.estimators}  # fmt: skip


def run_case(name: str, argv: list[str], out: Path, args) -> dict:
    if args.force or not holds_the_case(out, args, CASES[name]):
        if out.exists():
            shutil.rmtree(out)
        t0 = time.perf_counter()
        if main([*argv, *execution_argv(args), "--out", str(out), "--no-progress"]) != 0:
            raise SystemExit(f"mrclam_benchmark: the case {name} failed")
        (out / "SECONDS").write_text(f"{time.perf_counter() - t0:.0f}\n")
        (out / "REQUEST").write_text(json.dumps(request(args, CASES[name])) + "\n")
        for path in out.iterdir():
            if path.name not in KEEP:
                shutil.rmtree(path) if path.is_dir() else path.unlink()
    s = pd.read_csv(out / "summary.csv")
    s = s[s["agent"] == GROUP].set_index("estimator")
    refs = [r for r in REFERENCES if r in s.index]
    best = min(refs, key=lambda r: s.loc[r, "rmse_pooled"]) if refs else None
    return {"name": name, "summary": s, "best": best, "argv": argv,
            "seconds": float((out / "SECONDS").read_text()),
            "info": json.loads((out / "run_info.json").read_text())}  # fmt: skip


def claims(name: str) -> str | None:
    """None where the estimator claims consistency, else its stated reason why not."""
    try:
        return make_estimator(name).consistency_caveat
    except ValueError:  # the bounds and a user's estimators no longer installed
        return None


def agreement(name: str, verdict: str) -> str:
    """Whether a verdict agrees with the estimator's claim (consistent or conservative
    where it claims consistency)."""
    if name.startswith("pcrlb"):
        return ""
    if claims(name) is not None:
        return "no claim (below)"
    if verdict in (CONSISTENT, CONSERVATIVE):
        return "agrees"
    if verdict in (TOO_FEW, TOO_SHORT):
        return "cannot tell"
    return f"**disagrees**: {verdict}"


def _interval(lo: float, hi: float, digits: int = 2) -> str:
    return "" if pd.isna(lo) or pd.isna(hi) else f" ({lo:.{digits}f}-{hi:.{digits}f})"


#: the centralized references and bounds, apart from the decentralized estimators
CENTRAL = ("central-ekf", "isam2", "isam2-smoother", "isam2-matched", "central-ekf-matched")


def findings(d: dict) -> str:
    """One sentence of a case: its most accurate decentralized estimator, what the
    verdicts found optimistic, and how many could not tell."""
    s = d["summary"]
    dec = [e for e in s.index if e not in CENTRAL and not e.startswith("pcrlb")]
    top = min(dec, key=lambda e: s.loc[e, "rmse_pooled"])
    ref = s.loc[d["best"], "rmse_pooled"] if d["best"] else np.nan
    told = s.loc[[e for e in s.index if not e.startswith("pcrlb")], "verdict"]
    optimistic = [e for e, v in told.items() if v == "optimistic"]
    unknown = int(told.isin([TOO_FEW, TOO_SHORT]).sum())
    return (f"Most accurate decentralized estimator: `{top}`, {s.loc[top, 'rmse_pooled']:.3f} m "
            f"({s.loc[top, 'rmse_pooled'] / ref:.2f}x the best causal reference, "
            f"{s.loc[top, 'numbers_sent']:.1f} numbers per agent and epoch). Optimistic: "
            + (", ".join(f"`{e}`" for e in optimistic) or "none")
            + f". No verdict (too few time blocks in the window) for {unknown} of {len(told)}.")


def table(d: dict) -> pd.DataFrame:
    s, best = d["summary"], d["best"]
    rows = []
    for e in s.index:
        r = s.loc[e]
        ref = s.loc[best, "rmse_pooled"] if best else np.nan
        rows.append({
            "estimator": e,
            "RMSE [m]": f"{r['rmse_pooled']:.3f}"
                        + _interval(r["rmse_pooled_ci_lo"], r["rmse_pooled_ci_hi"], 3),
            "RMSE / best": f"{r['rmse_pooled'] / ref:.2f}",
            "ANEES": "-" if pd.isna(r["anees_pos"]) else f"{r['anees_pos']:.2f}"
                     + _interval(r["anees_pos_ci_lo"], r["anees_pos_ci_hi"]),
            "region if consistent": _interval(r["anees_pos_lo"], r["anees_pos_hi"]) or "-",
            "verdict": r.get("verdict", "-") if not pd.isna(r["anees_pos"]) else "-",
            "inference": r.get("inference", "-"),
            "sent": "-" if pd.isna(r.get("numbers_sent")) else f"{r['numbers_sent']:.1f}",
            "rejected": "-" if pd.isna(r.get("ranges_rejected", np.nan)) else
                        f"{int(r['ranges_rejected'])}",
            "claim": agreement(e, str(r.get("verdict", ""))),
        })  # fmt: skip
    return pd.DataFrame(rows)


def figure(done: list[dict], path: Path, title: str) -> None:
    names = [e for e in done[0]["summary"].index if not e.startswith("pcrlb")]
    y = np.arange(len(names))
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.32 * len(names) + 1.6), sharey=True)
    h = 0.8 / len(done)
    for i, d in enumerate(done):
        s = d["summary"].reindex(names)
        off = (i - (len(done) - 1) / 2) * h
        axes[0].barh(y + off, s["rmse_pooled"], h, label=d["name"].replace("_", " "))
        axes[1].barh(y + off, s["anees_pos"], h, label=d["name"].replace("_", " "))
        lo = np.clip(s["anees_pos_ci_lo"], 1e-3, None)  # a time-block interval may reach below 0
        known = s["anees_pos_ci_hi"].notna().to_numpy()
        axes[1].errorbar(s["anees_pos"][known], (y + off)[known], fmt="none", ecolor="k",
                         lw=0.8, xerr=[(s["anees_pos"] - lo)[known],
                                       (s["anees_pos_ci_hi"] - s["anees_pos"])[known]])  # fmt: skip
    axes[0].set_yticks(y, names)
    axes[0].invert_yaxis()
    axes[0].set_xlabel("pooled RMSE of the non-anchors [m]")
    axes[0].set_xscale("log")
    axes[1].axvline(2.0, color="grey", lw=0.8)
    axes[1].set_xscale("log")
    axes[1].set_xlabel("ANEES of the non-anchors (2 ideal; bars: 95% interval)")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(data: str, done: list[dict], args, report: Path) -> None:
    info = done[0]["info"]
    lines = [f"# Range-only MR.CLAM benchmark: {data}", "",
             f"Made by `python experiments/mrclam_benchmark.py --root {args.root_shown} "
             f"--runs {args.runs}" + (f" --seed {args.seed}" if args.seed else "")
             + (f" --start {args.start:g}" if args.start else "")
             + (f" --duration {args.duration:g}" if args.duration is not None else "")
             + (f" --estimators {args.estimators}" if args.estimators else "")
             + "`. The five robots as one team with mutual ranging, no lost broadcasts; "
             "ranges only (no bearings); the window "
             f"{info['window_s']:.0f} s, {info['epochs']} event epochs, motion "
             f"{info['filters']['motion']}; the sensor models cross-fitted "
             "(`calibration.md` of each case). Figures of the non-anchors (group "
             "`others`). `RMSE / best`: over the better of `isam2` and `central-ekf` (the "
             "best causal centralized reference of the same runs). ANEES with its "
             "recording-level 95% interval (time blocks: the runs share one truth and one "
             "odometry), the region a consistent estimator's ANEES falls in, and the "
             "verdict; `claim`: whether the verdict agrees with what the estimator claims. "
             "`sent`: numbers per agent and epoch; `rejected`: ranges "
             "the gate rejected over all runs.", ""]  # fmt: skip
    for d in done:
        anchors = CASES[d["name"]]
        lines += [f"## {d['name'].replace('_', ' ')} (robot{'s' if ',' in anchors else ''} "
                  f"{anchors.replace(',', ' and ')})", "",
                  f"Best causal reference: `{d['best']}`. {d['seconds']:.0f} s "
                  f"(`coopfg {' '.join(d['argv'])}`).", "", findings(d), "",
                  table(d).to_markdown(index=False), ""]  # fmt: skip
    shown = [e for e in done[0]["summary"].index if claims(e) is not None]
    lines += ["## The estimators that claim no consistency, and why", "",
              *[f"- `{e}`: {claims(e)}." for e in shown], ""]
    png = f"{data}/benchmark.png"
    figure(done, report.parent / png, f"{data}, range-only, five robots")
    lines += [f"![RMSE and ANEES per estimator]({png})", ""]
    lines += ["## For context only", "",
              "The peers' range + bearing figures on MR.CLAM (average RMSE, no communication "
              "failure; not the same measurements, models or fixes): "
              + ", ".join(f"{k} {v:.3f} m" for k, v in PEERS.items())
              + ". No published table has range-only MR.CLAM figures.", ""]  # fmt: skip
    report.write_text("\n".join(lines))


def main_benchmark(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", type=Path, required=True, help="an MR.CLAM dataset folder")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--start", type=float, default=0.0)
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--estimators", default=None,
                   help="as coopfg dataset takes it (default: every estimator)")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--scheduler", default=None)
    p.add_argument("--chunk-size", type=int, default=None)
    p.add_argument("--out", type=Path, default=REPORTS, help="reports folder")
    p.add_argument("--force", action="store_true", help="rerun every case")
    p.add_argument("--cases", default=",".join(CASES),
                   help=f"the cases to compute (default {','.join(CASES)})")
    args = p.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [c for c in cases if c not in CASES]
    if unknown or not cases:
        print(f"mrclam_benchmark: error: --cases: {','.join(unknown) or 'none'} is not one of "
              f"{','.join(CASES)}", file=sys.stderr)
        return 2
    if not args.root.is_dir():
        print(f"mrclam_benchmark: error: --root: no folder {args.root}", file=sys.stderr)
        return 2
    try:
        args.root_shown = args.root.resolve().relative_to(ROOT.parent)
        args.root_shown = Path("..") / args.root_shown
    except ValueError:
        args.root_shown = args.root
    data = dataset_name(args.root)
    done = []
    t0 = time.perf_counter()
    for i, name in enumerate(cases, 1):
        argv_case = case_argv(args, CASES[name])
        done.append(run_case(name, argv_case, args.out / data / name, args))
        print(f"{i}/{len(cases)} {name}: {done[-1]['seconds']:.0f} s (elapsed "
              f"{(time.perf_counter() - t0) / 60:.1f} min)", flush=True)  # fmt: skip
    report = args.out / f"{data}.md"
    write_report(data, done, args, report)
    print(f"wrote {report}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_benchmark())
