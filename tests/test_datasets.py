"""Loaders of recorded data on small excerpts built in a temporary folder."""

import numpy as np
import pytest
from scipy.io import savemat

from coopfg.datasets import DatasetError
from coopfg.datasets.mrclam import load_mrclam
from coopfg.datasets.plaza import load_plaza

HEADER = "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n# header\n"


def _write(path, rows):
    path.write_text(HEADER + "".join("\t".join(str(v) for v in r) + "\n" for r in rows))


@pytest.fixture
def mrclam(tmp_path):
    _write(tmp_path / "Barcodes.dat", [(1, 5), (2, 14), (3, 41), (6, 63)])
    for k in (1, 2, 3):
        _write(
            tmp_path / f"Robot{k}_Groundtruth.dat",
            [(100.0 + i, k + 0.1 * i, 2.0, 0.0) for i in range(10)],
        )
        _write(tmp_path / f"Robot{k}_Odometry.dat", [(100.0 + i, 0.1, 0.0) for i in range(10)])
    # robot 1 sees robot 2 (barcode 14), with a repeated value; and a landmark (63)
    _write(tmp_path / "Robot1_Measurement.dat", [
        (101.0, 14, 1.50, 0.1), (101.2, 14, 1.50, 0.1), (101.4, 14, 1.48, 0.1),
        (101.4, 63, 3.0, 0.2), (103.0, 14, 1.45, 0.0),
    ])  # fmt: skip
    # robot 2 sees robot 1 (barcode 5), once at the same instant as robot 1 did
    _write(tmp_path / "Robot2_Measurement.dat", [(101.0, 5, 1.51, 3.1), (102.5, 5, 1.47, 3.1)])
    _write(tmp_path / "Robot3_Measurement.dat", [(101.0, 5, 2.0, 0.0)])
    return tmp_path


def test_mrclam_ranges_are_deduplicated_and_merged_in_time_order(mrclam):
    rec = load_mrclam(mrclam, 1, 2)
    ev = rec.ranges[("robot1", "robot2")]
    np.testing.assert_allclose(ev.t, [101.0, 101.4, 102.5, 103.0])
    np.testing.assert_allclose(ev.r, [1.50, 1.48, 1.47, 1.45])
    assert list(ev.source) == ["robot1", "robot1", "robot2", "robot1"]
    assert set(rec.tracks) == {"robot1", "robot2"}
    np.testing.assert_allclose(rec.tracks["robot2"].at(np.array([100.5]))[0, :2], [2.05, 2.0])


def test_mrclam_any_pair_either_role(mrclam):
    a = load_mrclam(mrclam, 2, 1).ranges[("robot2", "robot1")]
    b = load_mrclam(mrclam, 1, 2).ranges[("robot1", "robot2")]
    np.testing.assert_allclose(a.t, b.t)
    assert len(load_mrclam(mrclam, 1, 3).ranges[("robot1", "robot3")].t) == 1


@pytest.mark.parametrize(
    "broken,line,fragment",
    [
        ("1248446189.249\t61\tabc\t0.1\n", 3, "not a number"),
        ("1248446189.249\t61\t1.2\n", 3, "expected 4 columns"),
        ("1248446189.249\t61\tnan\t0.1\n", 3, "NaN or infinite"),
    ],
)
def test_malformed_lines_are_reported_with_file_and_line(mrclam, broken, line, fragment):
    path = mrclam / "Robot1_Measurement.dat"
    path.write_text(HEADER + broken + "101.0\t14\t1.5\t0.1\n")
    with pytest.raises(DatasetError) as err:
        load_mrclam(mrclam, 1, 2)
    assert f"Robot1_Measurement.dat:{line}:" in str(err.value) and fragment in str(err.value)


def test_missing_files_and_bad_robots_are_named(mrclam):
    (mrclam / "Robot2_Groundtruth.dat").unlink()
    with pytest.raises(DatasetError, match="Robot2_Groundtruth.dat: no such file"):
        load_mrclam(mrclam, 1, 2)
    with pytest.raises(DatasetError, match="robots are 1 to 5"):
        load_mrclam(mrclam, 1, 7)
    with pytest.raises(DatasetError, match="no such directory"):
        load_mrclam(mrclam / "nope", 1, 2)


def test_shipped_mrclam7_loads(mrclam_root):
    rec = load_mrclam(mrclam_root, 1, 2)
    ev = rec.ranges[("robot1", "robot2")]
    assert len(ev.t) > 100 and np.all(np.diff(ev.t) > 0) and np.all(ev.r > 0)


def _plaza(path, **override):
    gt = np.c_[np.arange(10.0), np.linspace(0, 9, 10), np.zeros(10), np.zeros(10)]
    data = {
        "GT": gt,
        "TL": np.array([[0, 5.0, 5.0], [1, -5.0, 5.0]]),
        "TD": np.array([[1.0, 2, 0, 6.0], [2.0, 2, 1, 7.0], [3.5, 2, 0, 5.5]]),
        "DR": np.c_[np.arange(1.0, 10.0), np.ones(9), np.zeros(9)],
        **override,
    }
    savemat(path, data)
    return path


def test_plaza_beacons_are_static_agents(tmp_path):
    rec = load_plaza(path=_plaza(tmp_path / "mini_.mat"))
    assert rec.static == {"beacon0", "beacon1"}
    np.testing.assert_allclose(
        rec.tracks["beacon0"].at(np.array([0.0, 7.0]))[:, :2], [[5, 5], [5, 5]]
    )
    np.testing.assert_allclose(rec.ranges[("beacon0", "robot")].t, [1.0, 3.5])
    np.testing.assert_allclose(rec.odometry["robot"].v, 1.0)


def test_plaza_malformed_is_named(tmp_path):
    bad = _plaza(tmp_path / "bad_.mat", TD=np.array([[1.0, 2, 0]]))
    with pytest.raises(DatasetError, match="TD should have 4 columns"):
        load_plaza(path=bad)
    with pytest.raises(DatasetError, match="not a dataset shipped with gtsam"):
        load_plaza("Plaza99")


def test_shipped_plaza1_loads():
    rec = load_plaza("Plaza1")
    assert len(rec.static) == 4 and sum(len(e.t) for e in rec.ranges.values()) == 3529
