"""Bad input of every kind, as a new user would give it: each ends in exit status 2 and one
line on stderr naming the option (or the file and line), no traceback, and nothing left in
the output folder. The commands run in this process (``coopfg.cli.main``), so a traceback
would fail the test, and every check must happen before any work."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from coopfg.cli import main
from coopfg.config import ConfigError, FilterConfig, ScenarioConfig

HEADER = "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n# header\n"


@pytest.fixture(autouse=True)
def _in_a_scratch_folder(tmp_path, monkeypatch):
    # a case that wrongly ran would write into the current folder: make that a scratch one
    monkeypatch.chdir(tmp_path)


def _write(path, rows):
    path.write_text(HEADER + "".join("\t".join(str(v) for v in r) + "\n" for r in rows))


@pytest.fixture
def mrclam(tmp_path):
    """A small MR.CLAM-format recording: robots 1 and 2 for 60 s, ranges every 2 s."""
    root = tmp_path / "rec"
    root.mkdir()
    _write(root / "Barcodes.dat", [(1, 5), (2, 14)])
    t = 100.0 + np.arange(0, 60.01, 0.5)
    for k in (1, 2):
        _write(root / f"Robot{k}_Groundtruth.dat",
               [(ti, k + 0.05 * (ti - 100), 2.0 * k, 0.0) for ti in t])  # fmt: skip
        _write(root / f"Robot{k}_Odometry.dat", [(ti, 0.05, 0.0) for ti in t])
    _write(root / "Robot1_Measurement.dat",
           [(ti + 0.1, 14, 2.2 + 0.01 * i, 0.0) for i, ti in enumerate(t[::4])])  # fmt: skip
    _write(root / "Robot2_Measurement.dat", [(101.3, 5, 2.2, 0.0)])
    return root


def _run(argv, capsys):
    rc = main(argv)
    err = capsys.readouterr().err
    return rc, [line for line in err.splitlines() if line.strip()]


def _assert_one_line(rc, lines, fragment, out):
    assert rc == 2, lines
    assert len(lines) == 1, lines
    assert fragment in lines[0], (fragment, lines[0])
    assert "Traceback" not in lines[0]
    assert not out.exists() or not any(out.iterdir()), sorted(p.name for p in out.iterdir())


# --- every numeric setting with values that are not numbers or not physical --------------


def _numeric_fields():
    for cls in (ScenarioConfig, FilterConfig):
        for f in dataclasses.fields(cls):
            if f.type in ("int", "float") and f.metadata["choices"] is None:
                yield f.name


BAD_NUMBERS = ["nan", "inf", "-inf", "1e308", "-1e308", "abc"]


@pytest.mark.parametrize("value", BAD_NUMBERS)
@pytest.mark.parametrize("name", list(_numeric_fields()))
def test_bad_numeric_setting(tmp_path, capsys, name, value):
    flag = "--" + name.replace("_", "-")
    out = tmp_path / "out"
    rc, lines = _run(["run", flag, value, "--out", str(out)], capsys)
    _assert_one_line(rc, lines, flag, out)


def _choice_fields():
    for cls in (ScenarioConfig, FilterConfig):
        for f in dataclasses.fields(cls):
            if f.metadata["choices"] is not None:
                yield f.name


@pytest.mark.parametrize("name", list(_choice_fields()))
def test_bad_choice(tmp_path, capsys, name):
    flag = "--" + name.replace("_", "-")
    out = tmp_path / "out"
    rc, lines = _run(["compare", flag, "hexagon", "--out", str(out)], capsys)
    _assert_one_line(rc, lines, flag, out)
    assert "must be one of" in lines[0]


@pytest.mark.parametrize(
    "args,flag",
    [
        (["--a1-rect-height", "300"], "--a1-rect-height"),
        (["--a1-rect-width", "300"], "--a1-rect-width"),
        (["--a2-rect-height", "250"], "--a2-rect-height"),
        (["--donut-ripple", "70"], "--donut-ripple"),
        (["--donut-radius", "99"], "--donut-radius"),
        (["--circle-radius", "150"], "--circle-radius"),
        (["--area", "50"], "--a1-rect-width"),  # the first path that no longer fits
        (["--epochs", "3.5"], "--epochs"),
        (["--ut-alpha", "0"], "--ut-alpha"),
    ],
)
def test_settings_that_conflict_name_the_one_given(tmp_path, capsys, args, flag):
    out = tmp_path / "out"
    rc, lines = _run(["run", *args, "--out", str(out)], capsys)
    _assert_one_line(rc, lines, flag, out)


# --- counts, sizes, seeds, estimators, output folders, schedulers -------------------------


@pytest.mark.parametrize(
    "args,fragment",
    [
        (["--runs", "0"], "--runs"),
        (["--runs", "-1"], "--runs"),
        (["--runs", "1e12"], "--runs"),
        (["--runs", "1000000000000"], "--runs"),
        (["--runs", "abc"], "--runs"),
        (["--runs", "10000000", "--epochs", "10000"], "--runs"),
        (["--runs", "100000", "--chunk-size", "100000", "--epochs", "10000"], "--chunk-size"),
        (["--workers", "0"], "--workers"),
        (["--workers", "1000000000000"], "--workers"),
        (["--workers", "1e12"], "--workers"),
        (["--workers", "257"], "--workers"),
        (["--chunk-size", "0"], "--chunk-size"),
        (["--seed", "-1"], "--seed"),
        (["--seed", str(2**64)], "--seed"),
        (["--seed", "0.5"], "--seed"),
        (["--seed", "9" * 400], "--seed"),
        (["--estimators", "bogus"], "--estimators"),
        (["--estimators", ""], "--estimators"),
        (["--estimators", "ut-sci,nope"], "--estimators"),
        (["--scheduler", ""], "--scheduler"),
        (["--scheduler", "bogus"], "--scheduler"),
        (["--scheduler", "udp://127.0.0.1:8786"], "--scheduler"),
        (["--scheduler", "tcp://127.0.0.1"], "--scheduler"),
        (["--scheduler", "tcp://127.0.0.1:0"], "--scheduler"),
        (["--scheduler", "tcp://127.0.0.1:99999"], "--scheduler"),
        (["--scheduler", "tcp://:8786"], "--scheduler"),
        (["--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"], "--scheduler"),
        (["--unknown-option", "1"], "unrecognized"),
    ],
)
def test_bad_execution_option(tmp_path, capsys, args, fragment):
    out = tmp_path / "out"
    rc, lines = _run(["compare", *args, "--out", str(out)], capsys)
    _assert_one_line(rc, lines, fragment, out)


def test_a_scheduler_nobody_listens_on(tmp_path, capsys):
    out = tmp_path / "out"
    rc, lines = _run(["compare", "--scheduler", "tcp://127.0.0.1:9", "--out", str(out)], capsys)
    _assert_one_line(rc, lines, "--scheduler: no dask scheduler answers", out)


def test_paper_isam2_runs_beyond_the_pool(tmp_path, capsys):
    out = tmp_path / "out"
    rc, lines = _run(["paper", "--runs", "10", "--isam2-runs", "20", "--out", str(out)], capsys)
    _assert_one_line(rc, lines, "--isam2-runs", out)


@pytest.mark.parametrize("command", ["run", "compare", "paper"])
@pytest.mark.parametrize("kind", ["empty", "a-file", "under-a-file", "unwritable"])
def test_bad_output_folder(tmp_path, capsys, command, kind):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder")
    out = {
        "empty": "",
        "a-file": str(blocker),
        "under-a-file": str(blocker / "sub" / "out"),
        "unwritable": "/proc/coopfg-test-out",
    }[kind]
    rc, lines = _run([command, "--epochs", "5", "--out", out], capsys)
    assert rc == 2 and len(lines) == 1 and lines[0].startswith(f"coopfg {command}: error: --out")
    assert blocker.read_text() == "a file, not a folder"


def test_bench_output_must_be_a_file(tmp_path, capsys):
    rc, lines = _run(["bench", "--quick", "--out", str(tmp_path)], capsys)
    assert rc == 2 and len(lines) == 1 and "--out" in lines[0] and "directory" in lines[0]


def test_a_folder_of_another_sweep(tmp_path, capsys):
    out = tmp_path / "out"
    common = ["compare", "--runs", "2", "--epochs", "10", "--estimators", "a2-only",
              "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(common) == 0
    capsys.readouterr()
    rc, lines = _run([*common, "--epochs", "11"], capsys)
    assert rc == 2 and len(lines) == 1 and "different sweep" in lines[0]


# --- recorded data: options, windows and files --------------------------------------------


@pytest.mark.parametrize(
    "args,fragment",
    [
        (["--start", "nan"], "--start"),
        (["--start", "inf"], "--start"),
        (["--start", "-500"], "--start"),
        (["--start", "500"], "--start"),  # after the 60 s recording
        (["--duration", "nan"], "--duration"),
        (["--duration", "0"], "--duration"),
        (["--duration", "-5"], "--duration"),
        (["--duration", "0.05", "--a1-fix-period", "5"], "--duration"),  # no event in it
        (["--a1-fix-period", "1e-9"], "--a1-fix-period"),
        (["--a1-fix-period", "0"], "--a1-fix-period"),
        (["--a1-fix-period", "nan"], "--a1-fix-period"),
        (["--a1-fix-std", "0"], "--a1-fix-std"),
        (["--a1-fix-std", "1e308"], "--a1-fix-std"),
        (["--a2-fix-std", "-1"], "--a2-fix-std"),
        (["--a2-fix-gap", "1e-7,1e-7"], "--a2-fix-gap"),
        (["--a2-fix-gap", "inf,inf"], "--a2-fix-gap"),
        (["--a2-fix-gap", "nan,5"], "--a2-fix-gap"),
        (["--a2-fix-gap", "-1,5"], "--a2-fix-gap"),
        (["--a2-fix-gap", "5,1"], "--a2-fix-gap"),
        (["--a2-fix-gap", "abc"], "--a2-fix-gap"),
        (["--a2-fix-gap", "1,2,3"], "--a2-fix-gap"),
        (["--a2-outages", "-5-10"], "--a2-outages"),
        (["--a2-outages", "10-5"], "--a2-outages"),
        (["--a2-outages", "x"], "--a2-outages"),
        (["--a2-outages", "1-inf"], "--a2-outages"),
        (["--range-std", "0"], "--range-std"),
        (["--range-scale", "0"], "--range-scale"),
        (["--range-scale", "1e308"], "--range-scale"),
        (["--q", "1e308"], "--q"),
        (["--init-heading-std", "1e308"], "--init-heading-std"),
        (["--odom-q-forward", "nan"], "--odom-q-forward"),
        (["--odom-q-lateral", "1e308"], "--odom-q-lateral"),
        (["--odom-q-turn", "-1"], "--odom-q-turn"),
        (["--runs", "0"], "--runs"),
        (["--runs", "1000001"], "--runs"),
        (["--a1", "7"], "robots are 1 to 5"),
        (["--a1", "2"], "two different robots"),
        (["--motion", "ackermann"], "--motion"),
        (["--epochs", "10"], "unrecognized"),
    ],
)
def test_bad_dataset_option(mrclam, tmp_path, capsys, args, fragment):
    out = tmp_path / "out"
    base = ["dataset", "mrclam", "--root", str(mrclam), "--a1", "1", "--a2", "2", "--runs", "2",
            "--estimators", "a2-only", "--out", str(out)]  # fmt: skip
    rc, lines = _run([*base, *args], capsys)
    _assert_one_line(rc, lines, fragment, out)


def test_dataset_errors_never_mention_options_it_lacks(mrclam, tmp_path, capsys):
    out = tmp_path / "out"
    rc, lines = _run(["dataset", "mrclam", "--root", str(mrclam), "--a1", "1", "--a2", "2",
                      "--a1-fix-period", "0.000001", "--out", str(out)], capsys)  # fmt: skip
    _assert_one_line(rc, lines, "--a1-fix-period", out)
    assert "--epochs" not in lines[0] and "--a1-period" not in lines[0]


@pytest.mark.parametrize(
    "damage,fragment",
    [
        ("random-bytes", "Robot1_Measurement.dat:"),
        ("missing", "Robot2_Odometry.dat: no such file"),
        ("text-in-number", "Robot1_Groundtruth.dat:3: not a number"),
        ("short-row", "Robot2_Groundtruth.dat:3: expected 4 columns"),
        ("nan", "Robot1_Odometry.dat:3: NaN or infinite"),
        ("empty", "Barcodes.dat: no data lines"),
        ("no-barcode", "Barcodes.dat: no barcode for subject 2"),
    ],
)
def test_a_damaged_recording_names_the_file_and_line(mrclam, tmp_path, capsys, damage, fragment):
    if damage == "random-bytes":
        (mrclam / "Robot1_Measurement.dat").write_bytes(np.random.default_rng(1).bytes(3000))
    elif damage == "missing":
        (mrclam / "Robot2_Odometry.dat").unlink()
    elif damage == "text-in-number":
        (mrclam / "Robot1_Groundtruth.dat").write_text(HEADER + "100\tabc\t1\t0\n")
    elif damage == "short-row":
        (mrclam / "Robot2_Groundtruth.dat").write_text(HEADER + "100\t1\t1\n")
    elif damage == "nan":
        (mrclam / "Robot1_Odometry.dat").write_text(HEADER + "100\tnan\t0\n")
    elif damage == "empty":
        (mrclam / "Barcodes.dat").write_text(HEADER)
    elif damage == "no-barcode":
        _write(mrclam / "Barcodes.dat", [(1, 5)])
    out = tmp_path / "out"
    rc, lines = _run(["dataset", "mrclam", "--root", str(mrclam), "--a1", "1", "--a2", "2",
                      "--out", str(out)], capsys)  # fmt: skip
    _assert_one_line(rc, lines, fragment, out)


def _dataset(mrclam, out, *extra):
    return ["dataset", "mrclam", "--root", str(mrclam), "--a1", "1", "--a2", "2", "--runs", "2",
            "--estimators", "ut-sci,a2-only,isam2", "--out", str(out), *extra]  # fmt: skip


def test_an_impossible_range_is_dropped_for_every_estimator_with_a_warning(
    mrclam, tmp_path, capsys
):
    import pandas as pd

    rows = (mrclam / "Robot1_Measurement.dat").read_text().splitlines()
    clean = tmp_path / "clean"
    assert main(_dataset(mrclam, clean)) == 0
    capsys.readouterr()
    for bad in ("1e6", "1e300"):
        fields = rows[5].split("\t")
        fields[2] = bad
        (mrclam / "Robot1_Measurement.dat").write_text("\n".join([*rows[:5], "\t".join(fields),
                                                                  *rows[6:]]) + "\n")  # fmt: skip
        out = tmp_path / bad
        assert main(_dataset(mrclam, out)) == 0
        err = capsys.readouterr().err
        assert "1 range(s) between robot1 and robot2 longer than" in err and "dropped" in err
        s = pd.read_csv(out / "summary.csv").set_index("estimator")
        assert np.isfinite(s.loc[["ut-sci", "a2-only", "isam2"], "rmse_mean"]).all()
    assert s.loc["isam2", "rmse_mean"] > 0


def test_odometry_that_ends_early_cuts_the_window_with_a_warning(mrclam, tmp_path, capsys):
    path = mrclam / "Robot2_Odometry.dat"
    kept = [line for line in path.read_text().splitlines() if line.startswith("#") or
            float(line.split()[0]) <= 130.0]  # fmt: skip
    path.write_text("\n".join(kept) + "\n")
    out = tmp_path / "out"
    assert main(_dataset(mrclam, out)) == 0
    err = capsys.readouterr().err
    assert "Robot2_Odometry.dat: the odometry of robot2 ends 30.0 s before" in err
    import json

    assert json.loads((out / "run_info.json").read_text())["window_s"] <= 30.0 + 1e-9


@pytest.mark.parametrize(
    "edit,fragment",
    [
        ("back", "row(s) earlier than the row before them (the first 40 s back); sorted"),
        ("duplicate", "row(s) repeating the row before them exactly; dropped"),
        ("conflict", "row(s) whose time stamp repeats with other values"),
    ],
)
def test_rows_out_of_order_or_repeated_are_said(mrclam, tmp_path, capsys, edit, fragment):
    path = mrclam / "Robot1_Groundtruth.dat"
    lines = path.read_text().splitlines()
    header, rows = lines[:2], lines[2:]
    if edit == "back":
        t = float(rows[100].split("\t")[0])
        rows.insert(101, "\t".join([str(t - 40.0), *rows[100].split("\t")[1:]]))
    elif edit == "duplicate":
        rows.insert(10, rows[10])
    else:
        rows.insert(10, rows[10].replace("\t2.0\t", "\t2.5\t"))
    path.write_text("\n".join(header + rows) + "\n")
    out = tmp_path / "out"
    assert main(_dataset(mrclam, out)) == 0
    err = capsys.readouterr().err
    assert "Robot1_Groundtruth.dat:" in err and fragment in err


# --- the Python API -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [{"dt": False}, {"epochs": True}, {"q": True}, {"range_std": "5"}, {"epochs": 2.0},
     {"path": 3}, {"dt": math.nan}],
)  # fmt: skip
def test_api_config_rejects_what_is_not_a_number(kwargs):
    with pytest.raises(ConfigError, match=next(iter(kwargs))):
        ScenarioConfig(**kwargs)


def test_api_filter_flag_must_be_a_boolean():
    with pytest.raises(ConfigError, match="fuse_range_with_fix: must be True or False"):
        FilterConfig(fuse_range_with_fix=1)


@pytest.mark.parametrize("indices", [[0.5], [True], ["1"], [-1], []])
def test_api_run_indices_must_be_whole_numbers(indices):
    from coopfg.simulation.pair import generate

    with pytest.raises(ValueError, match="run.ind"):
        generate(ScenarioConfig(epochs=5), 0, indices)


def test_api_a_zero_covariance_is_judged_not_raised():
    from coopfg.estimators.registry import make_pair_estimator
    from coopfg.evaluation.metrics import evaluate, nees_test
    from coopfg.simulation.pair import generate

    sc = generate(ScenarioConfig(epochs=20), 0, range(3))
    est = make_pair_estimator("a2-only").estimate(sc)
    est.P[:, 5] = 0.0  # a filter claiming to know everything at epoch 5
    m = evaluate(est, sc)
    assert np.isinf(m.anees_pos_run).all()
    assert nees_test(m.anees_pos_run, 2).verdict == "optimistic"


def test_a_tls_address_is_accepted_and_then_reached(tmp_path, capsys):
    # tls:// passes the address check and goes to dask, which wants its TLS settings
    out = tmp_path / "out"
    rc, lines = _run(["compare", "--scheduler", "tls://127.0.0.1:9", "--out", str(out)], capsys)
    _assert_one_line(rc, lines, "--scheduler: tls://127.0.0.1:9 needs TLS settings", out)


def test_json_results_carry_null_and_a_note_for_what_is_not_finite(tmp_path, capsys):
    import json

    from coopfg.tools.provenance import write_json_atomic

    write_json_atomic(tmp_path / "m.json", {"rmse": math.nan, "x": [1.0, math.inf], "ok": 2.0})
    text = (tmp_path / "m.json").read_text()
    assert json.loads(text) == {"rmse": None, "x": [1.0, None], "ok": 2.0}
    assert "NaN" not in text and "Infinity" not in text
    err = capsys.readouterr().err
    assert "m.json: rmse, x[1] not finite (NaN or infinite), written as null" in err


def test_a_dataset_folder_of_another_request_is_refused(mrclam, tmp_path, capsys):
    # as compare refuses a folder of another sweep: a team's results never land beside a
    # pair's (a stale trajectory_a2-only.png stayed there), while the same request reruns
    out = tmp_path / "out"
    pair = ["dataset", "mrclam", "--root", str(mrclam), "--a1", "1", "--a2", "2", "--runs", "2",
            "--estimators", "a2-only", "--out", str(out)]  # fmt: skip
    assert main(pair) == 0
    assert main(pair) == 0  # the same request again: written anew
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert "trajectory_a2-only.png" in before
    capsys.readouterr()
    team = ["dataset", "mrclam", "--root", str(mrclam), "--agents", "1,2", "--runs", "2",
            "--estimators", "ut-sci", "--no-progress", "--out", str(out)]  # fmt: skip
    rc, lines = _run(team, capsys)
    assert rc == 2 and len(lines) == 1, lines
    assert lines[0].startswith("coopfg dataset: error: ") and "different request" in lines[0]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing written
    rc, lines = _run([*pair[:-1], str(out), "--seed", "1"], capsys)
    assert rc == 2 and "different request" in lines[0]
    assert main([*team[:-1], str(tmp_path / "team")]) == 0
    capsys.readouterr()
    rc, lines = _run(["dataset", "export", "mrclam", "--root", str(mrclam), "--agents", "1,2",
                      "--out", str(out)], capsys)  # fmt: skip
    assert rc == 2 and "different request" in lines[0]


def test_an_identical_warning_is_printed_once(monkeypatch, capsys):
    import warnings

    import coopfg.cli as cli

    def chatty(args):
        for _ in range(5):
            warnings.warn("the same thing again", UserWarning, stacklevel=1)
            warnings.warn("a library's advice", RuntimeWarning, stacklevel=1)
        warnings.warn("something else", UserWarning, stacklevel=1)
        return 0

    monkeypatch.setitem(cli.COMMANDS, "bench", chatty)
    for _ in range(2):  # each command says each of its warnings, once
        assert main(["bench"]) == 0
        assert capsys.readouterr().err.splitlines() == [
            "coopfg: warning: the same thing again",
            "coopfg: warning: a library's advice",
            "coopfg: warning: something else",
        ]
