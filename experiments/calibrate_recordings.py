"""Measure the sensor models the filters are told on the recordings, against ground truth:
odometry noise densities (unicycle model) and the range error model, into
``reports/real_data/calibration.md``.

    python experiments/calibrate_recordings.py

The values in ``coopfg.datasets.scenario.DATASET_DEFAULTS`` were chosen from this table
(odometry densities of the 5 s windows, rounded up to about twice, but MR.CLAM's forward
density from the 60 s windows; Plaza's range scale).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from coopfg.datasets.calibration import odometry_noise, range_errors
from coopfg.datasets.mrclam import load_mrclam, robot_name
from coopfg.datasets.plaza import ROBOT, load_plaza
from coopfg.datasets.scenario import DATASET_DEFAULTS

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "mrclam7"
OUT = ROOT / "reports" / "real_data" / "calibration.md"
WINDOWS = (1.0, 5.0, 20.0, 60.0)


def odometry_table() -> pd.DataFrame:
    rows = []
    cases = [(load_mrclam(DATA, k, 4 if k != 4 else 1), robot_name(k)) for k in (1, 2, 3)]
    cases.append((load_plaza("Plaza1"), ROBOT))
    for rec, agent in cases:
        for gap in WINDOWS:
            o = odometry_noise(rec, agent, gap)
            rows.append(
                {
                    "recording": rec.name.split(":")[0],
                    "agent": agent,
                    "window [s]": gap,
                    "q_forward [m²/s]": o["density"][0],
                    "q_lateral [m²/s]": o["density"][1],
                    "q_turn [rad²/s]": o["density"][2],
                    "forward bias [m/s]": o["bias_per_s"][0],
                    "turn bias [rad/s]": o["bias_per_s"][2],
                    "true speed [m/s]": o["speed"],
                }
            )
    return pd.DataFrame(rows)


def range_table() -> pd.DataFrame:
    rows = []
    for a1, a2 in ((1, 2), (1, 3), (2, 3)):
        rec = load_mrclam(DATA, a1, a2)
        rows.append(
            {"pair": f"MR.CLAM {a1}-{a2}", **range_errors(rec, robot_name(a1), robot_name(a2))}
        )
    rec = load_plaza("Plaza1")
    for beacon, robot in rec.ranges:
        rows.append({"pair": f"Plaza1 {beacon}", **range_errors(rec, beacon, robot)})
    return pd.DataFrame(rows)


def main() -> None:
    odo, rng = odometry_table(), range_table()
    chosen = pd.DataFrame(DATASET_DEFAULTS).T
    text = [
        "# Sensor models on the recordings, measured against the ground truth",
        "",
        "Written by `python experiments/calibrate_recordings.py`. The filters are told the "
        "values of the last table (`coopfg.datasets.scenario.DATASET_DEFAULTS`, each "
        "overridable on the `coopfg dataset` command line).",
        "",
        "## Odometry: body-frame error of the dead-reckoned increment over each window",
        "",
        "Density = variance of the error per second of window (the unicycle model's "
        "white-noise density, if the error were white); bias = its mean per second. "
        "MR.CLAM robots 1-3 (A1/A2 of the report), Plaza1's robot.",
        "",
        odo.to_markdown(index=False, floatfmt=".3g"),
        "",
        "Reading: MR.CLAM's turn density is about the same over every window "
        "(1.2-3.5e-3 rad²/s: a random walk of the heading, 2-3.4 deg per sqrt(s)); the "
        "odometry over-reports the distance by about 0.005 m/s at speeds of 0.05 m/s (a "
        "~9% wheel-scale error), which grows the forward density with the window. The "
        "lateral density grows with the window because the heading error turns forward "
        "motion sideways; within the filters' epochs (mostly under 1 s) it is small. "
        "Plaza's heading error is zero to rounding: its ground-truth heading is the "
        "odometry's own, so its turn density cannot be measured here (1e-4 rad²/s, a "
        "0.01 rad/sqrt(s) random walk, is assumed); its distance error is larger than "
        "MR.CLAM's (a robot at 1 m/s). Chosen: the 5 s densities rounded up to about twice, except "
        "MR.CLAM's forward density, taken from the 60 s windows (the scale of the gaps "
        "between A2's fixes) so that the wheel-scale bias is covered: with 5e-4, A2's own "
        "filter on MR.CLAM 2->1 had ANEES 16, with 4e-3 4.7 (5 runs each).",
        "",
        "## Ranges: r = offset + (1 + scale error) d + e against the true distance d",
        "",
        rng.to_markdown(index=False, floatfmt=".3g"),
        "",
        "Reading: MR.CLAM's camera ranges are unbiased to a few centimetres with a std of "
        "0.09-0.11 m. Plaza1's UWB ranges read about 7% long (scale error 0.068-0.071 for "
        "every beacon, offset within 0.1 m): a 2.6-2.9 m mean error at the robot's typical "
        "distances, which no noise model should be asked to absorb; divided by 1.07 their "
        "residual std is 0.53-0.56 m.",
        "",
        "## Chosen (per dataset family)",
        "",
        chosen.to_markdown(floatfmt=".3g"),
        "",
    ]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("\n".join(text))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
