"""The field's decentralized algorithms beside the paper's family, the naive fusions, the
central EKF, iSAM2 and the PCRLB on the same runs, into ``reports/algorithms.md`` and
``reports/algorithms/<case>/``.

    python experiments/algorithms_report.py [--runs 20] [--epochs 200] [--quick] [--force]

Cases: teams of 4, 8 and 16 agents (one anchor, mutual ranging), all-to-all, ring, star
and chain, broadcasts lost with probability 0, 0.3, 0.6 and 0.9, with CV truth and the CV
model, and on the geometric paths with the unicycle model on simulated odometry. Each case
is one ``coopfg compare`` command, listed in the report; a case whose ``summary.csv``
exists is read back (``--force`` reruns). ``--quick`` runs teams of 4 and 8, losses 0 and
0.6 (what the committed report holds unless it says otherwise). iSAM2 runs where the team
has at most 8 agents (16 agents all-to-all: 120 ranges an epoch, hours of graph updates);
the best centralized reference of a case is the better of ``isam2`` and ``central-ekf``
by pooled RMSE.

Figures, one per topology and motion model (the figures the peers publish): the
non-anchors' ANEES and pooled RMSE over the best centralized reference against the
probability of losing a broadcast, a panel per team size.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from collections import Counter
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from coopfg.cli import main  # noqa: E402
from coopfg.evaluation.metrics import (  # noqa: E402
    CONSERVATIVE,
    CONSISTENT,
    MIXED,
    OPTIMISTIC,
    TOO_FEW,
    TOO_SHORT,
)

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "reports" / "algorithms"
REPORT = ROOT / "reports" / "algorithms.md"
#: the decentralized algorithms, then the references, in the tables' order
DECENTRALIZED = ("bda", "dmv", "dci", "gs-ci", "ut-ici", "ut-sci", "ut-sci-radial", "ut-ci",
                 "naive-ut-kf", "naive-ekf")  # fmt: skip
REFERENCES = ("central-ekf", "isam2")
SIZES, TOPOLOGIES, LOSSES = (4, 8, 16), ("all", "ring", "star", "chain"), (0.0, 0.3, 0.6, 0.9)
QUICK_SIZES, QUICK_LOSSES = (4, 8), (0.0, 0.6)
MOTIONS = {"cv": ["--truth-motion", "cv"], "unicycle": ["--motion", "unicycle"]}
#: iSAM2 runs on teams up to this size
ISAM2_AGENTS = 8
KEEP = {"summary.csv", "summary.md", "timings.csv", "run_info.json", "SECONDS"}
MARK = {OPTIMISTIC: "↑", MIXED: "↕", CONSISTENT: "✓", CONSERVATIVE: "↓", TOO_FEW: "?",
        TOO_SHORT: "?"}  # fmt: skip
GROUP = "others"  # the non-anchors: whom the cooperation localizes


def cases(quick: bool, runs: int, epochs: int) -> list[tuple[dict, list[str]]]:
    out = []
    for motion, motion_args in MOTIONS.items():
        for n in QUICK_SIZES if quick else SIZES:
            for topology in TOPOLOGIES:
                for loss in QUICK_LOSSES if quick else LOSSES:
                    names = [*DECENTRALIZED, "central-ekf"]
                    if n <= ISAM2_AGENTS:
                        names.append("isam2")
                    argv = ["compare", "--agents", str(n), "--topology", topology, "--mutual",
                            "--comm-drop", str(loss), "--runs", str(runs), "--epochs",
                            str(epochs), "--estimators", ",".join(names), *motion_args]  # fmt: skip
                    key = {"motion": motion, "agents": n, "topology": topology, "loss": loss}
                    out.append((key, argv))
    return out


def case_name(key: dict) -> str:
    return f"{key['motion']}_n{key['agents']}_{key['topology']}_loss{key['loss']:g}"


def holds_the_case(out: Path, argv: list[str]) -> bool:
    """Whether ``out`` holds this case's results: its run_info.json records the runs,
    epochs and estimators ``argv`` asks for (else the case is rerun, never read back
    under another request's header)."""
    try:
        info = json.loads((out / "run_info.json").read_text())
    except (OSError, ValueError):
        return False
    want = {argv[i]: argv[i + 1] for i in range(1, len(argv) - 1) if argv[i].startswith("--")}
    return ((out / "summary.csv").exists() and str(info.get("runs")) == want["--runs"]
            and str(info.get("scenario", {}).get("epochs")) == want["--epochs"]
            and ",".join(info.get("estimators", [])) == want["--estimators"])  # fmt: skip


def run_case(key: dict, argv: list[str], force: bool) -> dict:
    name = case_name(key)
    out = OUT / name
    if force or not holds_the_case(out, argv):
        t0 = time.perf_counter()
        if main([*argv, "--out", str(out), "--no-progress"]) != 0:
            raise SystemExit(f"{name} failed")
        (out / "SECONDS").write_text(f"{time.perf_counter() - t0:.0f}\n")
        for path in out.iterdir():
            if path.name not in KEEP:
                shutil.rmtree(path) if path.is_dir() else path.unlink()
    s = pd.read_csv(out / "summary.csv")
    s = s[s["agent"] == GROUP].set_index("estimator")
    refs = [r for r in REFERENCES if r in s.index]
    best = min(refs, key=lambda r: s.loc[r, "rmse_pooled"])
    return {"key": key, "name": name, "summary": s, "best": best,
            "seconds": float((out / "SECONDS").read_text()),
            "info": json.loads((out / "run_info.json").read_text()),
            "line": f"- `{name}` ({float((out / 'SECONDS').read_text()):.0f} s): "
                    f"`coopfg {' '.join(argv)} --out reports/algorithms/{name}`"}  # fmt: skip


def rows(done: list[dict]) -> pd.DataFrame:
    """One row per (case, estimator): the non-anchors' pooled RMSE, its ratio to the best
    centralized reference, ANEES and verdict, numbers sent per agent and epoch."""
    out = []
    for d in done:
        s, best = d["summary"], d["best"]
        for e in [*DECENTRALIZED, *REFERENCES, "pcrlb"]:
            if e not in s.index:
                continue
            out.append({**d["key"], "estimator": e, "rmse": s.loc[e, "rmse_pooled"],
                        "over_best": s.loc[e, "rmse_pooled"] / s.loc[best, "rmse_pooled"],
                        "anees": s.loc[e, "anees_pos"], "verdict": s.loc[e, "verdict"],
                        "sent": s.loc[e, "numbers_sent"], "best": best})  # fmt: skip
    return pd.DataFrame(out)


def figure(table: pd.DataFrame, motion: str, topology: str, path: Path) -> None:
    """ANEES and RMSE over the best reference against the loss, a panel per team size."""
    t = table[(table["motion"] == motion) & (table["topology"] == topology)]
    sizes = sorted(t["agents"].unique())
    fig, axes = plt.subplots(2, len(sizes), figsize=(4.2 * len(sizes), 6.4), squeeze=False,
                             sharex=True)  # fmt: skip
    styles = dict(zip([*DECENTRALIZED, "central-ekf", "isam2"],
                      ["-o", "-s", "-^", "-v", "-D", "--o", "--s", "--^", ":o", ":s", "-k",
                       "--k"], strict=True))  # fmt: skip
    for j, n in enumerate(sizes):
        tn = t[t["agents"] == n]
        for e, style in styles.items():
            te = tn[tn["estimator"] == e].sort_values("loss")
            if te.empty:
                continue
            axes[0, j].plot(te["loss"], te["anees"], style, label=e, ms=4)
            axes[1, j].plot(te["loss"], te["over_best"], style, label=e, ms=4)
        axes[0, j].axhline(2.0, color="grey", lw=0.8)
        axes[0, j].set_yscale("log")
        axes[1, j].set_yscale("log")
        axes[0, j].set_title(f"{n} agents, {topology}")
        axes[1, j].set_xlabel("P(broadcast lost)")
    axes[0, 0].set_ylabel("ANEES, non-anchors (ideal 2)")
    axes[1, 0].set_ylabel("pooled RMSE / best central")
    axes[0, -1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.suptitle(f"{motion} model, {topology} topology")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(df: pd.DataFrame) -> str:
    return df.to_markdown()


def write_report(done: list[dict], table: pd.DataFrame, args) -> None:
    lines = ["# The field's decentralized algorithms side by side", "",
             "Made by `python experiments/algorithms_report.py "
             + ("--quick " if args.quick else "") + f"--runs {args.runs} --epochs "
             f"{args.epochs}`: teams with one anchor and mutual ranging, the non-anchors' "
             "figures (group `others`). `RMSE / best`: pooled RMSE over the better of "
             "`isam2` and `central-ekf` on the same runs (iSAM2 up to 8 agents). ANEES with "
             "its verdict (↑ optimistic, ✓ consistent, ↓ conservative, ↕ mixed); `sent`: "
             "the numbers an estimator's messages carried per agent and epoch "
             "(`coopfg/estimators/messages.py`). Each case's files are in "
             "`reports/algorithms/<case>/`.", ""]  # fmt: skip
    made_at = Counter(str(d["info"].get("git_commit"))[:7] for d in done)
    lines += ["The cases were computed at " + ", ".join(f"{c} ({n} cases)" for c, n in
                                                     made_at.most_common())
              + " (each case's `run_info.json` has its commit and code digest; a case "
              "whose results exist for the same runs, epochs and estimators is read "
              "back).", ""]  # fmt: skip
    order = [*DECENTRALIZED, *REFERENCES]
    for motion in MOTIONS:
        tm = table[table["motion"] == motion]
        if tm.empty:
            continue
        lines += [f"## {motion} model", ""]
        for what, col, fmt in (("RMSE over the best centralized reference", "over_best",
                                "{:.2f}"), ("ANEES and verdict", "anees", None)):  # fmt: skip
            lines += [f"### {what}", ""]
            cells = {}
            for (n, topo, loss), g in tm.groupby(["agents", "topology", "loss"]):
                g = g.set_index("estimator")
                cells[f"{n} {topo} {loss:g}"] = {
                    e: (fmt.format(g.loc[e, col]) if fmt else
                        f"{g.loc[e, 'anees']:.2f} {MARK.get(g.loc[e, 'verdict'], '?')}")
                    for e in order if e in g.index}  # fmt: skip
            lines += [markdown(pd.DataFrame(cells).T.rename_axis("agents topology loss")), ""]
        for topology in TOPOLOGIES:
            png = f"algorithms/{motion}_{topology}.png"
            figure(table, motion, topology, ROOT / "reports" / png)
            lines += [f"![{motion}, {topology}]({png})", ""]
    sent = table.groupby(["estimator", "agents"])["sent"].mean().unstack()
    lines += ["## Numbers sent per agent and epoch (mean over the cases)", "",
              markdown(sent.reindex([e for e in order if e in sent.index]).round(1)), ""]
    lines += ["## Verdicts over the cases", ""]
    for e in order:
        v = table[table["estimator"] == e]["verdict"].value_counts()
        lines.append(f"- `{e}`: " + ", ".join(f"{k} in {c}" for k, c in v.items())
                     + f" of {int(v.sum())}")  # fmt: skip
    lines += ["", "## Commands", "", *[d["line"] for d in done], ""]
    REPORT.write_text("\n".join(lines))


def main_report() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--epochs", type=int, default=200)
    p.add_argument("--quick", action="store_true", help="teams of 4 and 8, losses 0 and 0.6")
    p.add_argument("--force", action="store_true", help="rerun every case")
    args = p.parse_args()
    todo = cases(args.quick, args.runs, args.epochs)
    done = []
    t0 = time.perf_counter()
    for i, (key, argv) in enumerate(todo, 1):
        done.append(run_case(key, argv, args.force))
        spent = time.perf_counter() - t0
        print(f"{i}/{len(todo)} {case_name(key)}: {done[-1]['seconds']:.0f} s "
              f"(elapsed {spent / 60:.1f} min)", flush=True)  # fmt: skip
    (OUT).mkdir(parents=True, exist_ok=True)
    table = rows(done)
    table.to_csv(OUT / "table.csv", index=False)
    write_report(done, table, args)
    print(f"wrote {REPORT}")


if __name__ == "__main__":
    main_report()
