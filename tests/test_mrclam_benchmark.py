"""``experiments/mrclam_benchmark.py``: its cases can be computed apart (two processes or
machines share the whole-recording benchmark) and are read back, not recomputed, by the
call that writes the whole report."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "mrclam_benchmark.py"


@pytest.fixture(scope="module")
def benchmark():
    spec = importlib.util.spec_from_file_location("mrclam_benchmark", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_cases_computed_apart_are_read_back_into_one_report(benchmark, tmp_path, mrclam_root):
    common = ["--root", str(mrclam_root), "--runs", "1", "--duration", "20",
              "--estimators", "solo,central-ekf", "--out", str(tmp_path)]  # fmt: skip
    report = tmp_path / "mrclam7.md"
    assert benchmark.main_benchmark([*common, "--cases", "one_anchor"]) == 0
    first = report.read_text()
    assert "## one anchor" in first and "## two anchors" not in first
    assert not (tmp_path / "mrclam7" / "two_anchors").exists()
    assert benchmark.main_benchmark([*common, "--cases", "two_anchors"]) == 0
    made = {c: (tmp_path / "mrclam7" / c / "SECONDS").stat().st_mtime_ns
            for c in ("one_anchor", "two_anchors")}  # fmt: skip
    assert benchmark.main_benchmark(common) == 0
    whole = report.read_text()
    assert "## one anchor" in whole and "## two anchors" in whole
    assert "--cases" not in whole  # the report names the command of the whole benchmark
    assert made == {c: (tmp_path / "mrclam7" / c / "SECONDS").stat().st_mtime_ns
                    for c in made}, "a case computed apart was recomputed"  # fmt: skip


def test_an_unknown_case_is_one_line_and_status_2(benchmark, mrclam_root, capsys):
    assert benchmark.main_benchmark(["--root", str(mrclam_root), "--cases", "three"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "three" in err[0] and "one_anchor" in err[0]
