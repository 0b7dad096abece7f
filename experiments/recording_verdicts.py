"""How often is a verdict on one recording wrong, and how often does it tell a wrong
covariance? Simulated recordings whose runs share one truth (``frozen_recording``).

    python experiments/recording_verdicts.py [--recordings 300]

Part of ``reports/consistency.md`` (``experiments/consistency_report.py`` calls
:func:`section`): for estimators whose model is exact (CV truth), the share of recordings
on which the time-block verdict (``nees_test_in_time``) is wrong (optimistic, conservative
or mixed) at 5, 20 and 100 runs per recording, beside the share the runs-as-units verdict
got wrong; and on recordings shaped like MR.CLAM's and Plaza's (their length and A2 fix
count), how often a covariance scaled by 0.5 or 2 (every NEES doubled or halved) is called
optimistic or conservative.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np
import pandas as pd

from coopfg.config import ScenarioConfig
from coopfg.estimators.registry import make_pair_estimator
from coopfg.evaluation.metrics import (
    CONSERVATIVE,
    CONSISTENT,
    MIXED,
    OPTIMISTIC,
    TOO_SHORT,
    evaluate,
    nees_test,
    nees_test_in_time,
)

WRONG = {OPTIMISTIC, CONSERVATIVE, MIXED}
#: estimators whose model is exact on CV truth with an A2 fix every 10 epochs (ANEES
#: 2.00-2.02 over independent runs, reports/consistency.md)
EXACT = ("central-ekf", "ut-sci-radial", "a2-only")
#: recordings shaped like the real ones: epochs of 1 s, length and A2 fix gap as measured on
#: the real windows (reports/real_data: MR.CLAM pairs 900 s with 10 A2 fixes, Plaza1 1933 s
#: with 21, Plaza2 409 s with 4); the default scenario for comparison
SHAPES = {
    "default scenario (400 s, A2 fix every 10 s)": ScenarioConfig(truth_motion="cv"),
    "MR.CLAM pair (900 s, A2 fix every 90 s)": ScenarioConfig(
        truth_motion="cv", epochs=900, a2_fix_interval=90
    ),
    "Plaza1 (1900 s, every 90 s)": ScenarioConfig(
        truth_motion="cv", epochs=1900, a2_fix_interval=90
    ),
    "Plaza2 (400 s, every 100 s)": ScenarioConfig(
        truth_motion="cv", epochs=400, a2_fix_interval=100
    ),
}
SEED = 7


def series(config: ScenarioConfig, names: Sequence[str], recordings: int, runs: int) -> dict:
    """Per estimator: each recording's run-averaged NEES series and per-run ANEES."""
    from coopfg.simulation.frozen import frozen_recording

    out = {n: {"nees": [], "per_run": []} for n in names}
    estimators = {n: make_pair_estimator(n) for n in names}
    for r in range(recordings):
        sc = frozen_recording(config, SEED, runs, r)
        for n, est in estimators.items():
            m = evaluate(est.estimate(sc), sc)
            out[n]["nees"].append(m.nees_pos_sum[1:] / runs)
            out[n]["per_run"].append(m.anees_pos_run)
    return out


def share(verdicts: Sequence[str], which) -> float:
    return float(np.mean([v in which for v in verdicts]))


def false_verdicts(recordings: int) -> pd.DataFrame:
    """Wrong verdicts of exact-model estimators on the default shape, by runs per recording."""
    rows = []
    config = next(iter(SHAPES.values()))
    for runs in (5, 20, 100):
        data = series(config, EXACT, recordings, runs)
        for name in EXACT:
            tests = [nees_test_in_time(s, 2) for s in data[name]["nees"]]
            verdicts = [t.verdict for t in tests]
            old = [nees_test(a, 2).verdict for a in data[name]["per_run"]]
            rows.append({
                "estimator": name, "runs per recording": runs,
                "ANEES over all recordings": float(np.mean(data[name]["nees"])),
                "wrong (time blocks)": share(verdicts, WRONG),
                "consistent": share(verdicts, {CONSISTENT}),
                "not enough data to tell": share(verdicts, {TOO_SHORT}),
                "blocks (median)": float(np.median([t.runs for t in tests])),
                "block length [epochs] (median)": float(np.median([t.block_epochs
                                                                  for t in tests])),
                "wrong (runs as units)": share(old, WRONG),
            })  # fmt: skip
    return pd.DataFrame(rows)


def power(recordings: int, runs: int = 20) -> pd.DataFrame:
    """On each shape, a2-only (a linear Kalman filter: exact in every shape) with its
    covariance as it is, halved (every NEES doubled) and doubled."""
    rows = []
    for shape, config in SHAPES.items():
        nees = series(config, ["a2-only"], recordings, runs)["a2-only"]["nees"]
        as_is = [nees_test_in_time(s, 2) for s in nees]
        rows.append({
            "recording shape": shape,
            "wrong (P as it is)": share([t.verdict for t in as_is], WRONG),
            "consistent (P as it is)": share([t.verdict for t in as_is], {CONSISTENT}),
            "optimistic (P x 0.5)": share([nees_test_in_time(2 * s, 2).verdict for s in nees],
                                          {OPTIMISTIC}),
            "conservative (P x 2)": share([nees_test_in_time(s / 2, 2).verdict for s in nees],
                                          {CONSERVATIVE}),
            "blocks (median)": float(np.median([t.runs for t in as_is])),
        })  # fmt: skip
    return pd.DataFrame(rows)


def section(recordings: int = 300) -> list[str]:
    """The report's section on verdicts on one recording (markdown lines)."""
    t0 = time.perf_counter()
    wrong = false_verdicts(recordings)
    told = power(max(100, recordings * 2 // 3))
    seconds = time.perf_counter() - t0
    return [
        "## Verdicts on one recording",
        "",
        "On a recording every run shares the recorded truth, ranges and odometry, and only "
        "the synthetic fix noise and the initial errors are redrawn, so the runs are not "
        "independent. Simulated recordings of the same structure "
        "(`coopfg.simulation.frozen.frozen_recording`: one simulated run's truth, ranges and "
        f"fix schedule, shared by every run; seed {SEED}), {recordings} of them per row, CV "
        "truth, so that the model of these estimators is exact. 'wrong' is the share of "
        "recordings called optimistic, conservative or mixed; 'runs as units' is the verdict "
        "`coopfg dataset` gave before (a t-interval over the runs), 'time blocks' the one it "
        "gives now (`nees_test_in_time`: blocks of four integrated autocorrelation times of "
        "the run-averaged NEES series, a skew-corrected t-interval over the block means, "
        "`consistent` only inside [1.54, 2.6]).",
        "",
        wrong.to_markdown(index=False, floatfmt=".3g"),
        "",
        "Power on recordings shaped like the real ones: `a2-only` (a linear Kalman filter, "
        "exact in every shape), 20 runs per recording, its covariance as it is, halved and "
        f"doubled ({max(100, recordings * 2 // 3)} recordings per shape). With an A2 fix "
        "only every 90-100 s the NEES series stays correlated over about a fix interval, so "
        "a recording of MR.CLAM's or Plaza2's length holds a handful of independent blocks: "
        "a covariance off by a factor 2 is then often not told, and a claim of consistency "
        "within 30% is out of reach (`not enough data to tell`).",
        "",
        told.to_markdown(index=False, floatfmt=".3g"),
        "",
        f"(computed in {seconds:.0f} s)",
        "",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", type=int, default=300)
    a = ap.parse_args()
    print("\n".join(section(a.recordings)))


if __name__ == "__main__":
    main()
