"""``coopfg dataset``'s execution options (--workers, --scheduler, --chunk-size): a
recording's runs cut into tasks and spread over local processes or a dask cluster give the
results of one task, run for run; bad options are one line and exit status 2, before the
recording is read."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from coopfg.cli import main
from coopfg.config import FilterConfig
from coopfg.datasets.mrclam import load_mrclam, load_mrclam_team
from coopfg.datasets.scenario import FixPlan
from coopfg.runners import recording as rc
from coopfg.runners.recording import FAMILY

TEAM = ["robot1", "robot2", "robot3"]


def _pair_parts(root, runs):
    rec = load_mrclam(root, 1, 2)
    window = (rec.t0 + 300.0, rec.t0 + 420.0)
    out, _ = rc.cross_fitted_runs(rec, ["robot1", "robot2"], window, FixPlan(), 120.0, FAMILY)
    return rc.pair_scenarios(out, "robot1", "robot2", runs, 0)


def _team_parts(root, runs):
    rec = load_mrclam_team(root, (1, 2, 3))
    window = (rec.t0 + 300.0, rec.t0 + 420.0)
    out, _ = rc.cross_fitted_runs(rec, TEAM, window, FixPlan(), 120.0, FAMILY)
    return rc.team_scenarios(out, TEAM, ["robot1"], runs, 0)


def _same(a, b) -> None:
    """Two recorded results equal run for run and epoch for epoch (wall times aside)."""
    pd.testing.assert_frame_equal(a.runs.reset_index(drop=True), b.runs.reset_index(drop=True),
                                  check_exact=True)  # fmt: skip
    assert a.epoch_sums.keys() == b.epoch_sums.keys()
    for name, sums in a.epoch_sums.items():
        for key, v in sums.items():
            np.testing.assert_array_equal(v, b.epoch_sums[name][key])
    assert a.skipped == b.skipped


def test_a_recorded_pair_cut_into_tasks_is_the_pair_in_one_task(mrclam_root):
    """Every estimator of the pair, iSAM2 with its recording checks among them, on the two
    cross-fitted halves: one run per task (run on two processes) against all runs in one
    task. The filters run their runs as one batch, so a split that changed a run's inputs
    or mixed their order would show."""
    parts = _pair_parts(mrclam_root, 5)
    fc = FilterConfig(motion="unicycle", range_gate=0.999, isam2_restart_check=0.999,
                      isam2_descent_check=0.999)  # fmt: skip
    names = ["a2-only", "ut-sci-radial", "naive-ekf", "isam2"]
    whole = rc.run_pair(parts, names, fc, chunk_size=5)
    split = rc.run_pair(parts, names, fc, workers=2, chunk_size=1)
    assert whole.scenario.usable_ranges().sum() > 0  # a window the ranges shape
    _same(whole.result, split.result)
    assert list(split.result.per_run("isam2").index) == [0, 1, 2, 3, 4]
    # compute per agent-update over the epochs each run was timed over: both halves as
    # they ran (the second from the window's start), not the judged epochs alone
    timed = sum(p.run.epochs for p in parts)
    assert timed > whole.scenario.epochs
    t = split.result.timings().set_index("estimator")
    np.testing.assert_allclose(t["us_per_agent_update"], 1e6 * t["seconds"] / (5 * 2 * timed),
                               rtol=1e-12)  # fmt: skip


def test_a_recorded_team_in_the_same_tasks_is_the_same_wherever_they_run(mrclam_root):
    """The same tasks on one process or two: the same numbers, bit for bit; other tasks:
    the same to round-off (the whole-team estimators batch their runs in numpy, whose
    batched products may sum in another order for another batch)."""
    parts = _team_parts(mrclam_root, 4)
    fc = FilterConfig(motion="unicycle")
    names = ["solo", "ut-sci-radial", "dmv", "central-ekf"]
    one = rc.run_team(parts, names, fc, progress=False, chunk_size=2)
    two = rc.run_team(parts, names, fc, workers=2, progress=False, chunk_size=2)
    whole = rc.run_team(parts, names, fc, progress=False)
    assert one.scenario.usable_ranges().sum() > 0
    for group in whole.result.by_group:
        a, b, c = (r.result.by_group[group] for r in (one, two, whole))
        _same(a, b)
        num = a.runs.select_dtypes("number").columns
        np.testing.assert_allclose(a.runs[num], c.runs[num], rtol=1e-12, atol=1e-12)
        assert list(a.runs["estimator"]) == list(c.runs["estimator"])


def _dataset(root, out, *extra):
    return main(["dataset", "mrclam", "--root", str(root), "--agents", "1,2,3", "--start",
                 "300", "--duration", "60", "--runs", "3", "--estimators", "solo,dci,bda",
                 "--no-progress", "--out", str(out), *extra])  # fmt: skip


def test_dataset_on_a_dask_cluster_writes_the_local_results(mrclam_root, tmp_path, capsys):
    """As a user with a cluster runs it: ``coopfg dataset --scheduler ADDR``; the same
    runs.csv as the local run, and run_info.json records where it ran. The same request
    with other execution options is the same request (the folder is rewritten, not
    refused)."""
    from dask import distributed

    assert _dataset(mrclam_root, tmp_path / "local", "--workers", "1") == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:  # fmt: skip
        address = cluster.scheduler_address
        assert _dataset(mrclam_root, tmp_path / "dask", "--scheduler", address) == 0
        ran = cluster.scheduler.task_prefixes.get("evaluate_segments_job")
        assert ran is not None and ran.all_durations["compute"] > 0  # computed there
    local = pd.read_csv(tmp_path / "local" / "runs.csv")
    remote = pd.read_csv(tmp_path / "dask" / "runs.csv")
    pd.testing.assert_frame_equal(local, remote)
    info = json.loads((tmp_path / "dask" / "run_info.json").read_text())
    assert info["scheduler"] == address and info["chunk_size"] == 1  # 3 runs, 8 tasks at most
    assert json.loads((tmp_path / "local" / "run_info.json").read_text())["workers"] == 1
    assert _dataset(mrclam_root, tmp_path / "local", "--workers", "2") == 0
    pd.testing.assert_frame_equal(local, pd.read_csv(tmp_path / "local" / "runs.csv"))


@pytest.mark.parametrize(
    "extra, said",
    [
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"],
         "--scheduler and --workers: give one of them"),
        (["--scheduler", "localhost"], "--scheduler: must be an address"),
        (["--chunk-size", "0"], "--chunk-size"),
        (["--workers", "0"], "--workers"),
    ],
)  # fmt: skip
def test_bad_execution_options_are_one_line_before_the_recording_is_read(tmp_path, capsys,
                                                                         extra, said):  # fmt: skip
    """No recording exists at --root: the options are refused before it is looked for."""
    code = _dataset(tmp_path / "nowhere", tmp_path / "out", *extra)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and said in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "out").exists()
