"""Recorded data through the estimators: 60-second slices of MR.CLAM and Plaza1, the
conversion of events to epochs, and the ``coopfg dataset`` command."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coopfg.datasets.mrclam import load_mrclam
from coopfg.datasets.plaza import load_plaza
from coopfg.datasets.scenario import FixPlan, recorded_scenario
from coopfg.estimator import make_estimator
from coopfg.metrics import evaluate

MRCLAM = Path(__file__).resolve().parents[2] / "shared" / "data" / "mrclam7"


def _slice_check(sc):
    ut = evaluate(make_estimator("ut-sci").estimate(sc), sc)
    alone = evaluate(make_estimator("a2-only").estimate(sc), sc)
    assert ut.rmse.mean() < alone.rmse.mean()
    assert np.all(np.isfinite(ut.nees_pos_sum)) and np.all(np.isfinite(ut.nees_full_sum))


@pytest.mark.skipif(not MRCLAM.is_dir(), reason="shared/data/mrclam7 is not beside this checkout")
def test_mrclam_60_second_slice():
    rec = load_mrclam(MRCLAM, 1, 2)
    sc = recorded_scenario(rec, "robot1", "robot2", runs=10, seed=0, start=100.0, duration=60.0)
    assert sc.range_mask[0].sum() > 10
    _slice_check(sc)


def test_plaza1_60_second_slice():
    rec = load_plaza("Plaza1")
    sc = recorded_scenario(
        rec, "beacon0", "robot", runs=10, seed=0, plan=FixPlan(range_std=0.3, q=0.05), duration=60.0
    )
    assert sc.range_mask[0].sum() > 10
    _slice_check(sc)


def test_events_become_epochs_in_time_order():
    rec = load_plaza("Plaza1")
    sc = recorded_scenario(rec, "beacon0", "robot", runs=2, seed=1, duration=120.0)
    ev = rec.ranges[("beacon0", "robot")]
    inside = ev.t[(ev.t > sc.t[0]) & (ev.t <= sc.t[-1])]
    assert np.all(np.diff(sc.t) > 0)
    # every range lands on the epoch at its own time (events closer than 20 ms share one)
    at = sc.t[sc.range_mask[0]]
    assert at.size >= 0.9 * inside.size
    assert np.all(np.abs(at[:, None] - inside[None, :]).min(axis=1) < 0.02)
    np.testing.assert_allclose(
        sc.ranges[0, sc.range_mask[0]], ev.r[np.searchsorted(ev.t, at)], atol=0
    )
    # A1 (a beacon) fixes every second, A2 fixes 60-120 s apart
    assert np.allclose(np.diff(sc.t[sc.fix1_mask[0]]), 1.0, atol=0.03)
    gaps = np.diff(sc.t[sc.fix2_mask[0]])
    assert np.all((gaps >= 59.9) & (gaps <= 120.1))


def _coopfg(*args):
    return subprocess.run(
        [sys.executable, "-m", "coopfg.cli", *args], capture_output=True, text=True, timeout=600
    )


def test_dataset_command_on_plaza(tmp_path):
    res = _coopfg("dataset", "plaza", "--name", "Plaza1", "--duration", "60", "--runs", "3",
                  "--estimators", "ut-sci,a2-only,central-ekf", "--out", str(tmp_path))  # fmt: skip
    assert res.returncode == 0, res.stderr
    for f in ("summary.csv", "summary.md", "nees.png", "trajectory_ut-sci.png", "run_info.json"):
        assert (tmp_path / f).exists(), f


@pytest.mark.parametrize(
    "args,fragment",
    [
        (["mrclam", "--root", "/nonexistent", "--a1", "1", "--a2", "2"], "no such directory"),
        (["mrclam", "--root", ".", "--a1", "1", "--a2", "9"], "robots are 1 to 5"),
        (["plaza", "--name", "Plaza99"], "not a dataset shipped with gtsam"),
        (["plaza", "--a2-fix-gap", "abc"], "--a2-fix-gap"),
    ],
)
def test_dataset_bad_input_is_one_line(tmp_path, args, fragment):
    res = _coopfg("dataset", *args, "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and fragment in res.stderr
