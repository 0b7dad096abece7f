"""Measure the sensor models on the recordings against their ground truth, with a check on
data the calibration did not see, into ``reports/real_data/calibration.md``.

    python experiments/calibrate_recordings.py

For each recording (MR.CLAM dataset 7's five robots, Plaza1, Plaza2): the models
``coopfg dataset --sensor-models measured`` tells the filters
(:func:`coopfg.datasets.calibration.calibrate` on the whole recording), then the held-out
check: calibrate on the first half, measure on the second (and the other way round) the
mean position NEES of dead reckoning over the 120 s gaps under the densities of the other
half (ideal 2) and the std of the corrected ranges against the one the filters are told
(ideal ratio 1); and the leave-robots-out check on MR.CLAM: each robot's dead reckoning under
the pooled densities of the other four.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from coopfg.datasets.calibration import (
    POOLED,
    align_headings,
    calibrate,
    dead_reckoning_nees,
    pair_distances,
)
from coopfg.datasets.mrclam import load_mrclam_team, robot_name
from coopfg.datasets.plaza import load_plaza

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "mrclam7"
OUT = ROOT / "reports" / "real_data" / "calibration.md"
HORIZON = 120.0


def recordings():
    warnings.simplefilter("ignore")
    yield "MR.CLAM 7", load_mrclam_team(DATA, [1, 2, 3, 4, 5])
    yield "Plaza1", load_plaza("Plaza1")
    yield "Plaza2", load_plaza("Plaza2")


def held_out(label: str, rec) -> list[dict]:
    """Calibrate on one half, check on the other, both ways."""
    rec, _, _ = align_headings(rec, list(rec.tracks))
    mid = 0.5 * (rec.t0 + rec.t1)
    halves = {"first": rec.between(rec.t0, mid), "second": rec.between(mid, rec.t1)}
    rows = []
    for fit, check in (("first", "second"), ("second", "first")):
        models = calibrate(halves[fit], horizon=HORIZON, heading_offsets={})
        test = halves[check]
        for agent in [a for a in test.odometry if a not in test.static]:
            nees = dead_reckoning_nees(test, agent, models.density(agent), HORIZON)
            same = calibrate(test, [a for a in test.tracks], HORIZON, {}).density(agent)
            rows.append({"recording": label, "fitted on": fit, "checked on": check,
                         "what": f"{agent} dead reckoning",
                         "held-out": float(nees.mean()),
                         "same half": float(dead_reckoning_nees(test, agent, same,
                                                                HORIZON).mean()),
                         "ideal": 2.0})  # fmt: skip
        for key in [k for k in models.ranges if k != POOLED]:
            a, b = key.split("-")
            d, r = pair_distances(test, a, b)
            m = models.range_model(a, b)
            res = m.correct(r) - d
            dev = np.abs(res - np.median(res))
            inl = dev <= 4 * 1.4826 * np.median(dev)
            rows.append({"recording": label, "fitted on": fit, "checked on": check,
                         "what": f"{key} range std / told", "held-out":
                         float(res[inl].std() / m.told_std),
                         "same half": float(calibrate(test, [a, b], HORIZON, {})
                                            .range_model(a, b).std / m.std),
                         "ideal": 1.0})  # fmt: skip
    return rows


def leave_robots_out(rec) -> list[dict]:
    """Each MR.CLAM robot's dead reckoning under the pooled densities of the other four."""
    rows = []
    robots = [robot_name(k) for k in range(1, 6)]
    for agent in robots:
        others = calibrate(rec, [r for r in robots if r != agent], HORIZON, {})
        own = calibrate(rec, [agent] + [r for r in robots if r != agent][:1], HORIZON, {})
        rows.append({
            "robot": agent,
            "NEES, models of the other four": float(dead_reckoning_nees(
                rec, agent, others.odometry[POOLED].density, HORIZON).mean()),
            "NEES, its own models": float(dead_reckoning_nees(
                rec, agent, own.density(agent), HORIZON).mean()),
        })  # fmt: skip
    return rows


def main() -> None:
    text = [
        "# Sensor models on the recordings, measured against the ground truth", "",
        "Written by `python experiments/calibrate_recordings.py`. `coopfg dataset` measures "
        "these on the recording at hand by default (`--sensor-models measured`, written to "
        "`calibration.json`/`.md` beside the results); the method is in the docstring of "
        "`coopfg.datasets.calibration`.", "",
    ]  # fmt: skip
    checks, lro = [], []
    for label, rec in recordings():
        models = calibrate(rec, horizon=HORIZON)
        body = models.markdown().split("\n", 2)[2]
        text += [f"## {label}", "", body.replace("## ", "### "), ""]
        checks += held_out(label, rec)
        if label.startswith("MR.CLAM"):
            lro = leave_robots_out(rec)
    text += [
        "## Held out: calibrated on one half, checked on the other", "",
        "Dead reckoning: mean position NEES over 120 s windows of the checked half, under the "
        "densities fitted on the other half (`held-out`) and on the checked half itself "
        "(`same half`); ideal 2. Ranges: std of the corrected ranges of the checked half "
        "(inliers) over the std the filters are told; ideal 1.", "",
        pd.DataFrame(checks).to_markdown(index=False, floatfmt=".2f"), "",
        "## Leave robots out (MR.CLAM 7)", "",
        "Each robot's dead-reckoning NEES over 120 s under the pooled densities of the other "
        "four robots, and under its own; ideal 2.", "",
        pd.DataFrame(lro).to_markdown(index=False, floatfmt=".2f"), "",
    ]  # fmt: skip
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("\n".join(text))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
