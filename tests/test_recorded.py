"""Recorded data through the estimators: 60-second slices of MR.CLAM and Plaza1, the
conversion of events to epochs, and the ``coopfg dataset`` command."""

import json
import subprocess
import sys

import numpy as np
import pytest
from coopfg.baselines.isam2 import ISAM2Settings, solve_pair_run

from coopfg.config import ConfigError, FilterConfig
from coopfg.datasets.calibration import calibrate
from coopfg.datasets.defaults import DATASET_DEFAULTS
from coopfg.datasets.io import Odometry, RangeEvents, Recording, Track
from coopfg.datasets.mrclam import load_mrclam
from coopfg.datasets.plaza import load_plaza
from coopfg.datasets.recorded_team import recorded_scenario
from coopfg.datasets.scenario import FixPlan
from coopfg.estimators.registry import make_pair_estimator
from coopfg.evaluation.metrics import evaluate
from coopfg.simulation import se2


def _slice_check(sc, motion):
    fc = FilterConfig(motion=motion)
    ut = evaluate(make_pair_estimator("ut-sci", fc).estimate(sc), sc)
    alone = evaluate(make_pair_estimator("a2-only", fc).estimate(sc), sc)
    assert ut.rmse.mean() < alone.rmse.mean()
    assert np.all(np.isfinite(ut.nees_pos_sum)) and np.all(np.isfinite(ut.nees_full_sum))


@pytest.mark.parametrize("motion", ["cv", "unicycle"])
def test_mrclam_60_second_slice(motion, mrclam_root):
    rec = load_mrclam(mrclam_root, 1, 2)
    plan = FixPlan(**DATASET_DEFAULTS["mrclam"])
    sc = recorded_scenario(rec, "robot1", "robot2", 10, 0, plan, start=100.0, duration=60.0)
    assert sc.range_mask[0].sum() > 10
    _slice_check(sc, motion)


@pytest.mark.parametrize("motion", ["cv", "unicycle"])
def test_plaza1_60_second_slice(motion):
    """A minute where the robot drives (from 500 s). Not the first minute: the robot starts
    at rest there, and a2-only's CV start (velocity zero, no A2 fix in the minute) sits
    where the robot mostly is (2.8 m), which range-only CV filters, told the velocity prior
    of 2.5 m/s a start has, do not beat (ut-sci 12 m; measured)."""
    rec = load_plaza("Plaza1")
    plan = FixPlan(q=0.05, **DATASET_DEFAULTS["plaza"])
    sc = recorded_scenario(rec, "beacon0", "robot", runs=10, seed=0, plan=plan, start=500.0,
                           duration=60.0)  # fmt: skip
    assert sc.range_mask[0].sum() > 10
    assert sc.static_agents == (0,) and not sc.odom[:, 0].any()  # A1, the beacon
    _slice_check(sc, motion)


def test_recorded_odometry_is_the_dead_reckoned_increments():
    rec = load_plaza("Plaza1")
    sc = recorded_scenario(rec, "beacon0", "robot", runs=2, seed=0, duration=120.0)
    o = rec.odometry["robot"]
    dr = se2.dead_reckon(o.t, o.v, o.w, sc.t)
    # composing the epochs' increments gives the dead-reckoned pose relative to the start
    np.testing.assert_allclose(se2.accumulate(sc.odom[0, 1]), se2.between(dr[0], dr), atol=1e-9)
    # the robot's dead reckoning stays within a few metres of the truth over 2 minutes
    start = np.r_[sc.truth[0, 1, 0, :2], sc.heading[0, 1, 0]]
    path = se2.compose(np.broadcast_to(start, dr.shape), se2.accumulate(sc.odom[0, 1]))
    assert np.linalg.norm(path[:, :2] - sc.truth[0, 1, :, :2], axis=1).max() < 5.0


def test_pose_smoother_converges_where_gauss_newton_cycles(converged_lm):
    # on this Plaza1 prefix plain Gauss-Newton repeats steps of 2-5 m every four iterations
    plan = FixPlan(**DATASET_DEFAULTS["plaza"])
    rec = load_plaza("Plaza1")
    sc = recorded_scenario(rec, "beacon0", "robot", 1, 0, plan, duration=200.0)
    sc = sc.at_epochs(np.arange(144))
    (_, _, sx, *_), graph, _ = solve_pair_run(sc, 0, ISAM2Settings(motion="unicycle"))
    lm = converged_lm(graph.full_graph, graph.initial)
    last = lm.atPose2(graph.model.key(1, 143))  # A2, agent 1 of the pair's team
    np.testing.assert_allclose(sx[143, :2], [last.x(), last.y()], atol=1e-3)


def _toy_recording(scale_error: float, offset: float) -> Recording:
    t = np.arange(0.0, 200.0, 0.05)
    v, w = 0.5, 0.05
    poses = se2.expmap(np.stack([v * t, 0 * t, w * t], axis=-1)) + np.array([3.0, -2.0, 0.0])
    robot = Track(t, poses[:, :2], poses[:, 2])
    beacon = Track.static(np.array([10.0, 5.0]), t[0], t[-1])
    rt = t[::20]
    d = np.linalg.norm(robot.at(rt)[:, :2] - np.array([10.0, 5.0]), axis=1)
    return Recording(
        "toy",
        {"robot": robot, "beacon": beacon},
        {"robot": Odometry(t, np.full(t.size, v), np.full(t.size, w))},
        {("beacon", "robot"): RangeEvents(rt, offset + (1 + scale_error) * d, rt * 0)},
        {"beacon"},
    )


def test_calibration_recovers_a_known_sensor_model():
    rec = _toy_recording(0.07, 0.2)
    m = calibrate(rec)
    fit = m.range_model("beacon", "robot")
    assert fit.scale == pytest.approx(1.07, abs=1e-3)
    assert fit.offset == pytest.approx(0.2, abs=0.02)
    odo = m.odometry["robot"]
    assert np.all(np.array(odo.white_density[:2]) < 1e-7)
    assert np.all(np.abs(odo.bias_per_s) < 1e-4)


def test_events_become_epochs_in_time_order():
    rec = load_plaza("Plaza1")
    sc = recorded_scenario(rec, "beacon0", "robot", runs=2, seed=1, duration=120.0)
    ev = rec.ranges[("beacon0", "robot")]
    inside = ev.t[(ev.t > sc.t[0]) & (ev.t <= sc.t[-1])]
    assert np.all(np.diff(sc.t) > 0)
    # every range lands on the epoch at its own time (events closer than 20 ms share one)
    at = sc.t[sc.range_mask[0, 0]]
    assert at.size >= 0.9 * inside.size
    assert np.all(np.abs(at[:, None] - inside[None, :]).min(axis=1) < 0.02)
    np.testing.assert_allclose(
        sc.ranges[0, 0, sc.range_mask[0, 0]], ev.r[np.searchsorted(ev.t, at)], atol=0
    )
    # A1 (a beacon) fixes every second, A2 fixes 60-120 s apart
    assert np.allclose(np.diff(sc.t[sc.fix_mask[0, 0]]), 1.0, atol=0.03)
    gaps = np.diff(sc.t[sc.fix_mask[0, 1]])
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
    info = json.loads((tmp_path / "run_info.json").read_text())
    # recordings bring odometry: the unicycle model and the measured sensor models by default
    assert info["filters"]["motion"] == "unicycle"
    # and the gate and both iSAM2 checks, which simulations run without
    assert info["filters"]["range_gate"] == 0.999
    assert info["filters"]["isam2_restart_check"] == 0.999
    assert info["filters"]["isam2_descent_check"] == 0.999
    # the graph takes every range and back-substitutes every change (issue #31)
    assert info["filters"]["isam2_range_gate"] == 0.0
    assert info["filters"]["isam2_wildfire_threshold"] == 0.0
    # Plaza's UWB ranges read 7% long: the measured scale of every beacon, in both halves
    assert info["sensor_models"] == "cross-fitted" and info["fix_plan"]["sensors"] is None
    for half in info["segments"]:
        told = half["sensors"]["ranges"]
        assert all(m["scale"] == pytest.approx(1.07, abs=0.005) for m in told.values())
    assert (tmp_path / "calibration.json").is_file() and (tmp_path / "calibration.md").is_file()


@pytest.mark.parametrize(
    "args,fragment",
    [
        (["mrclam", "--root", "/nonexistent", "--a1", "1", "--a2", "2"], "no such directory"),
        (["mrclam", "--root", ".", "--a1", "1", "--a2", "9"], "robots are 1 to 5"),
        (["plaza", "--name", "Plaza99"], "not a dataset shipped with gtsam"),
        (["plaza", "--a2-fix-gap", "abc"], "--a2-fix-gap"),
        (["plaza", "--a2-outages", "10-x"], "--a2-outages"),
        (["plaza", "--a2-outages", "50-20"], "--a2-outages"),
        (["plaza", "--odom-q-turn", "-1"], "--odom-q-turn"),
    ],
)
def test_dataset_bad_input_is_one_line(tmp_path, args, fragment):
    res = _coopfg("dataset", *args, "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and fragment in res.stderr


def test_a2_outage_windows_hold_no_fix():
    rec = load_plaza("Plaza1")
    plan = FixPlan(a2_gap=(1.0, 1.0), a2_outages=((30.0, 90.0),))
    sc = recorded_scenario(rec, "beacon0", "robot", 1, 0, plan, duration=120.0)
    at = sc.t[sc.fix_mask[0, 1]] - sc.t[0]
    assert not np.any((at > 30.0) & (at < 90.0))
    assert np.sum(at <= 30.0) >= 28 and np.sum(at >= 90.0) >= 28
    with pytest.raises(ConfigError, match="a2_outages"):
        recorded_scenario(rec, "beacon0", "robot", 1, 0, FixPlan(a2_outages=((50.0, 20.0),)))


def test_causal_isam2_is_batch_lm_on_a_recorded_slice(mrclam_root):
    """On MR.CLAM robots 1 -> 2 (the first 300 s, measured models, the gate and the
    partial relinearization check of ``coopfg dataset``), causal iSAM2's newest A2 position
    at every 25th epoch is within 10 cm of batch Levenberg-Marquardt's optimum of the graph
    so far started from it (measured: at most 6.8 cm, at epoch 175, from the start a robot
    would have, heading prior 0.3 rad; 5.1 cm with that start and 0.1 rad; 1.5 cm over the
    whole recording with the earlier start, truth plus 0.1 rad). Not everywhere:
    on robots 1 -> 5 LM finds a lower minimum 0.4-0.6 m away late in the run, which more
    iSAM2 iterations or a finer threshold do not reach (reports/real_data.md lists the gap
    per case)."""
    from coopfg.baselines.isam2 import causal_optimality

    rec = load_mrclam(mrclam_root, 1, 2)
    plan = FixPlan(sensors=calibrate(rec, ["robot1", "robot2"]))
    sc = recorded_scenario(rec, "robot1", "robot2", 1, 0, plan, duration=300.0)
    settings = ISAM2Settings(motion="unicycle", range_gate=0.999,
                             partial_relinearization_check=True)  # fmt: skip
    rows = causal_optimality(sc, 0, settings, range(25, sc.epochs + 1, 25))
    assert len(rows) >= 10
    for r in rows:
        assert r["a2_position_gap"] < 0.10, r
        assert r["lm_error"] <= r["isam2_error"] + 1e-6  # LM's is the optimum


def test_the_partial_relinearization_check_keeps_the_estimate(mrclam_root):
    """The partial check (coopfg dataset's default) against the full one on a recorded slice:
    the causal A2 RMSE agrees to 3 mm and every position to 25 cm (measured from the start a
    robot would have, heading prior 0.3 rad: 0.5169 against 0.5178 m, 14.3 cm at most; 2.6
    cm with 0.1 rad; with the earlier start, truth plus 0.1 rad, the runs' RMSE was equal to
    1e-4 m over the whole of MR.CLAM 1-2 and Plaza1)."""
    rec = load_mrclam(mrclam_root, 1, 2)
    plan = FixPlan(sensors=calibrate(rec, ["robot1", "robot2"]))
    sc = recorded_scenario(rec, "robot1", "robot2", 1, 0, plan, duration=300.0)
    out = [solve_pair_run(sc, 0, ISAM2Settings(motion="unicycle", partial_relinearization_check=p),
                     want_smoothed=False, keep_history=False)[0][0]
           for p in (False, True)]  # fmt: skip
    assert np.abs(out[0][:, :2] - out[1][:, :2]).max() < 0.25
    rmse = [np.sqrt(np.mean(np.sum((o[1:, :2] - sc.truth[0, 1, 1:, :2]) ** 2, axis=1)))
            for o in out]  # fmt: skip
    assert abs(rmse[0] - rmse[1]) < 3e-3
