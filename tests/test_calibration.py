"""Sensor models measured on a recording (``coopfg.datasets.calibration``): planted values on
a synthetic recording are recovered, dead reckoning under the measured densities stays
consistent on data the calibration did not see, saved models read back, and bad files are
refused in one line."""

import json
import subprocess
import sys

import numpy as np
import pytest

from coopfg.datasets.calibration import (
    POOLED,
    SensorModels,
    calibrate,
    dead_reckoning_nees,
    heading_offset,
    range_fit,
)
from coopfg.datasets.io import DatasetError, Odometry, RangeEvents, Recording, Track
from coopfg.datasets.recorded_team import recorded_scenario, recorded_team
from coopfg.datasets.scenario import FixPlan
from coopfg.simulation import se2

DT = 0.05


def _drive(seconds: float, seed: int):
    """A robot driving arcs whose turn rate changes every 20 s: truth poses at DT."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, DT)
    v = np.full(t.size, 0.6)
    w = np.repeat(rng.uniform(-0.15, 0.15, t.size // 400 + 1), 400)[: t.size]
    steps = se2.expmap(np.stack([v * DT, 0 * v, w * DT], axis=-1))
    steps[0] = 0.0
    poses = se2.accumulate(steps) + np.array([0.0, 0.0, 0.3])
    poses[:, :2] = se2.rotate(0.3, poses[:, :2] - poses[0, :2]) + np.array([5.0, -3.0])
    return t, v, w, poses


def _recording(seconds=1800.0, seed=0, q=(2e-3, 0.0, 1e-3), turn_bias=0.0, scale=1.0,
               offset=0.0, range_std=0.2, outliers=0.0, heading_flip=False):  # fmt: skip
    """Truth from :func:`_drive`; odometry with white noise of densities ``q`` (forward,
    turn) and a turn-rate bias; ranges to three beacons r = offset + scale d + e, a share
    ``outliers`` of them +3..+10 m long."""
    t, v, w, poses = _drive(seconds, seed)
    rng = np.random.default_rng(seed + 100)
    v_odo = v + np.sqrt(q[0] / DT) * rng.standard_normal(t.size)
    w_odo = w + turn_bias + np.sqrt(q[2] / DT) * rng.standard_normal(t.size)
    heading = poses[:, 2] + (np.pi if heading_flip else 0.0)
    tracks = {"robot": Track(t, poses[:, :2], heading)}
    ranges, static = {}, set()
    for i, xy in enumerate(([0.0, 0.0], [60.0, 10.0], [20.0, 70.0])):
        name = f"b{i}"
        tracks[name] = Track.static(np.array(xy), t[0], t[-1])
        static.add(name)
        rt = t[5::20]
        d = np.linalg.norm(tracks["robot"].at(rt)[:, :2] - np.array(xy), axis=1)
        r = offset + scale * d + range_std * rng.standard_normal(rt.size)
        bad = rng.random(rt.size) < outliers
        r[bad] += rng.uniform(3.0, 10.0, bad.sum())
        ranges[(name, "robot")] = RangeEvents(rt, r, np.full(rt.size, "robot"))
    return Recording("synthetic", tracks, {"robot": Odometry(t, v_odo, w_odo)}, ranges, static)


def test_range_fit_recovers_scale_offset_and_std_through_outliers():
    rec = _recording(scale=1.07, offset=0.3, range_std=0.25, outliers=0.05)
    m = calibrate(rec)
    for key in ("b0-robot", "b1-robot", "b2-robot", POOLED):
        r = m.ranges[key]
        assert r.scale == pytest.approx(1.07, abs=0.005)
        assert r.offset == pytest.approx(0.3, abs=0.15)
        assert r.std == pytest.approx(0.25, rel=0.1)
        assert 0.03 < r.outliers / r.count < 0.07  # the planted 5%, found
    # without the trimming the outliers would have inflated the std several-fold
    d = np.linspace(5, 80, 2000)
    r = 1.07 * d + 0.25 * np.random.default_rng(1).standard_normal(d.size)
    r[::20] += 6.0
    assert np.std(r - np.polyval(np.polyfit(d, r, 1), d)) > 4 * range_fit(d, r).std


def test_odometry_densities_and_turn_bias_are_recovered():
    q, bias = (2e-3, 0.0, 2e-4), 4e-3
    m = calibrate(_recording(q=q, turn_bias=bias)).odometry["robot"]
    assert m.white_density[0] == pytest.approx(q[0], rel=0.15)
    assert m.white_density[2] == pytest.approx(q[2], rel=0.15)
    # n = u^-1 truth: minus the bias; 3 standard errors sqrt(q / 1 s / 1800 windows)
    assert -m.bias_per_s[2] == pytest.approx(bias, abs=3 * np.sqrt(q[2] / 1800))
    assert m.turn_measured and m.heading_offset == 0.0
    # the bias enters the told turn density as b^2 T, not through inflating every density
    # (without the b^2 T term the NEES check inflates all three by 6.3: forward 0.013)
    assert m.density[2] >= q[2] + 0.5 * bias**2 * 120.0
    assert m.inflation < 1.5 and m.density[0] < 2 * q[0]


def test_measured_densities_keep_dead_reckoning_consistent_on_held_out_data():
    """Calibrate on one recording, check on another drive with the same odometry noise and
    heading drift: dead reckoning over the 120 s gaps has mean position NEES near 2 under the
    measured densities, and far above it under the white-noise densities alone (the bias
    left out), so the check can fail."""
    kw = {"q": (2e-3, 0.0, 1e-3), "turn_bias": 5e-3}
    m = calibrate(_recording(seed=0, **kw)).odometry["robot"]
    held_out = _recording(seed=7, **kw)
    nees = dead_reckoning_nees(held_out, "robot", m.density, 120.0)
    white = dead_reckoning_nees(held_out, "robot", m.white_density, 120.0)
    assert 0.8 < nees.mean() < 4.0
    assert white.mean() > 3 * nees.mean()


def test_a_recording_without_drift_keeps_about_its_white_noise():
    """No bias planted: the told densities stay within a factor 2.5 of the planted ones, the
    b^2 T term seeing only sampling noise and the inflation the linearisation of a heading
    spread of 0.35 rad after 120 s (measured over 5 seeds: inflation 1.13-1.68, densities
    1.1-2.2x the planted); with drift the turn density is many times larger."""
    q = (2e-3, 0.0, 1e-3)
    m = calibrate(_recording(q=q)).odometry["robot"]
    assert q[0] / 2 < m.density[0] < 2.5 * q[0] and q[2] / 2 < m.density[2] < 2.5 * q[2]
    drift = calibrate(_recording(q=q, turn_bias=5e-3)).odometry["robot"]
    assert drift.density[2] > m.density[2] + 0.5 * 5e-3**2 * 120.0


def test_a_truth_heading_pointing_backwards_is_found_and_turned():
    rec = _recording(heading_flip=True)
    assert abs(heading_offset(rec, "robot")) == pytest.approx(np.pi, abs=0.05)
    m = calibrate(rec).odometry["robot"]
    assert abs(m.heading_offset) == pytest.approx(np.pi, abs=0.05)
    assert m.white_density[0] < 0.01  # not the 2 x speed error of a flipped frame
    assert heading_offset(_recording(), "robot") == 0.0


def test_the_filters_are_told_the_measured_models():
    rec = _recording(scale=1.07, offset=0.3, range_std=0.25, turn_bias=3e-3)
    m = calibrate(rec)
    sc = recorded_scenario(rec, "b1", "robot", 2, 0, FixPlan(sensors=m), duration=300.0)
    model = m.range_model("b1", "robot")
    assert sc.range_std[0, 0] == pytest.approx(model.std / model.scale)
    ev = rec.pair_ranges("b1", "robot")
    got = sc.ranges[0, 0, sc.range_mask[0, 0]]
    recorded = ev.r[np.searchsorted(ev.t, sc.t[sc.range_mask[0, 0]])]
    np.testing.assert_allclose(got, model.correct(recorded))
    assert sc.odom_density[1] == m.density("robot")
    from coopfg.simulation.motion import UnicycleModel

    np.testing.assert_allclose(UnicycleModel(sc).density[1], m.density("robot"))


def test_the_scenario_carries_each_links_measured_outlier_share():
    """The planted 5% of gross ranges, counted by the fit, reach the scenario as each link's
    share by the rule of succession; a told model (no fit) and a simulation carry none."""
    rec = _recording(range_std=0.25, outliers=0.05)
    m = calibrate(rec)
    sc = recorded_team(rec, ["b0", "b1", "robot"], ["b0", "b1"], 2, 0, FixPlan(sensors=m),
                       duration=600.0)  # fmt: skip
    names = sc.names
    for e, (s, t) in enumerate(sc.links):
        model = m.range_model(names[s], names[t])
        assert model.outliers > 0
        np.testing.assert_allclose(sc.range_outlier_share[:, e],
                                   (model.outliers + 1) / (model.count + 2))  # fmt: skip
        assert 0.02 < sc.range_outlier_share[0, e] < 0.08
    told = SensorModels.uniform(0.25, 1.0, (2e-3, 1e-5, 1e-3), "told")
    sc = recorded_scenario(rec, "b1", "robot", 2, 0, FixPlan(sensors=told), duration=300.0)
    assert (sc.range_outlier_share == 0).all()


def test_saved_models_read_back_and_fall_back_to_the_pooled_entry(tmp_path):
    m = calibrate(_recording(scale=1.05))
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(m.to_dict()))
    back = SensorModels.read(path)
    assert back == m
    assert back.range_model("b9", "robot") == m.ranges[POOLED]
    assert back.density("another") == m.odometry[POOLED].density
    over = back.overridden(range_std=0.5, density=(None, None, 0.02))
    assert over.range_model("b0", "robot").told_std == pytest.approx(0.5)
    assert over.density("robot")[2] == 0.02 and over.density("robot")[0] == m.density("robot")[0]


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(format="x"), "not a coopfg calibration"),
        (lambda d: d["ranges"].pop("*"), "ranges: must be an object with a pooled"),
        (lambda d: d["ranges"]["*"].update(std=-1), "ranges.*.std: must be a finite number > 0"),
        (lambda d: d["odometry"]["robot"].update(density=[1, 2]), "odometry.robot.density"),
        (lambda d: d["odometry"]["*"].update(density=[1, "x", 1]), "odometry.*.density"),
        (lambda d: d.update(version=99), "version 99"),
    ],
)
def test_a_bad_calibration_file_is_named_with_its_key(tmp_path, edit, message):
    d = calibrate(_recording()).to_dict()
    edit(d)
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(d, indent=1))
    with pytest.raises(DatasetError, match=message.replace("*", r"\*").replace(".", r"\.")):
        SensorModels.read(path)
    path.write_text('{"format": "coopfg-sensor-models",\n "version": 1,\n oops}')
    with pytest.raises(DatasetError, match=r"calibration\.json:3: not JSON"):
        SensorModels.read(path)


def _coopfg(*args):
    return subprocess.run([sys.executable, "-m", "coopfg.cli", *args], capture_output=True,
                          text=True, timeout=600)  # fmt: skip


def test_calibrate_on_one_recording_and_run_on_another(tmp_path):
    cal = tmp_path / "cal"
    res = _coopfg("dataset", "plaza", "--name", "Plaza2", "--calibrate-only", "--out", str(cal))
    assert res.returncode == 0, res.stderr
    assert "+3.14" in (cal / "calibration.md").read_text()  # Plaza2's heading convention, noted
    models = SensorModels.read(cal / "calibration.json")
    out = tmp_path / "run"
    res = _coopfg("dataset", "plaza", "--name", "Plaza1", "--duration", "120", "--runs", "2",
                  "--estimators", "ut-sci,a2-only", "--sensor-models",
                  str(cal / "calibration.json"), "--out", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    info = json.loads((out / "run_info.json").read_text())
    told = info["fix_plan"]["sensors"]
    assert told["ranges"] == models.to_dict()["ranges"]  # Plaza2's pair, and its pooled fit
    assert "Plaza2" in told["source"]
    assert (out / "calibration.json").is_file()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--sensor-models", "nope.json"],
         "--sensor-models: must be cross-fitted, in-sample, family or a"),
        (["--sensor-models", "family", "--calibrate-only"], "--calibrate-only: measures"),
        (["--sensor-models", "cross-fitted", "--calibrate-only"], "--calibrate-only: measures"),
        # its meaning changed (in sample until cross-fitting became the default): refused
        (["--sensor-models", "measured"], "'measured' is no longer a choice"),
    ],
)
def test_bad_sensor_model_requests_get_one_line(tmp_path, args, message):
    res = _coopfg("dataset", "plaza", "--duration", "60", "--runs", "1", "--out",
                  str(tmp_path / "o"), *args)  # fmt: skip
    assert res.returncode == 2
    assert message in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
