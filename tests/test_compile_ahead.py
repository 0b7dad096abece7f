"""Compiling the kernels once, ahead of the workers: the machine-wide compile lock, the
chunk's evaluation order, the warm-up's argument types, and the local pool's thread."""

import os
import subprocess
import sys
import textwrap
import time

import numba
import numpy as np
import pandas as pd

import coopfg.estimators.engine as engine
import coopfg.runners.montecarlo as mc
from coopfg.config import FilterConfig, ScenarioConfig
from coopfg.estimators.base import make_estimator
from coopfg.simulation.scenario import generate


def test_the_compile_lock_keeps_another_process_waiting():
    """While this process holds the lock, a second one asking for it gets it only after
    this one lets go."""
    waiter = textwrap.dedent(
        """
        import time
        from coopfg.estimators.engine import kernel_compile_lock
        print("asking", time.time(), flush=True)
        with kernel_compile_lock():
            print("got", time.time(), flush=True)
        """
    )
    with engine.kernel_compile_lock():
        child = subprocess.Popen([sys.executable, "-c", waiter], stdout=subprocess.PIPE,
                                 text=True)  # fmt: skip
        asked = float(child.stdout.readline().split()[1])
        time.sleep(1.5)
        released = time.time()
    got = float(child.stdout.readline().split()[1])
    assert child.wait(timeout=60) == 0
    assert asked < released <= got


def test_compiled_estimators_run_last_and_are_reported_in_the_order_asked(monkeypatch):
    sc = generate(ScenarioConfig(epochs=20), 0, range(2))
    names = ("ut-sci", "isam2", "a2-only", "isam2-smoother", "central-ekf")
    order = []
    real = mc.make_estimator

    def recording(name, fc):
        est = real(name, fc)
        estimate = est.estimate
        est.estimate = lambda s: order.append(name) or estimate(s)
        return est

    monkeypatch.setattr(mc, "make_estimator", recording)
    chunk = mc.evaluate_estimators(sc, names, FilterConfig())
    assert order == ["isam2", "isam2-smoother", "ut-sci", "a2-only", "central-ekf"]
    assert list(chunk.runs["estimator"].unique()) == list(names)
    assert list(chunk.seconds) == list(names)
    for name in names:
        alone = mc.evaluate_estimators(sc, [name], FilterConfig())
        pd.testing.assert_frame_equal(chunk.runs[chunk.runs.estimator == name]
                                      .reset_index(drop=True), alone.runs)  # fmt: skip
        for s, v in alone.epoch_sums[name].items():
            np.testing.assert_array_equal(chunk.epoch_sums[name][s], v)


def test_which_estimators_compile():
    compiled = {n: make_estimator(n).compiles() for n in
                ("ut-sci", "ut-ci", "naive-ut-kf", "naive-ekf", "a2-only", "central-ekf",
                 "ut-sci-radial", "isam2", "isam2-smoother", "isam2-matched")}  # fmt: skip
    assert {n for n, c in compiled.items() if c} == {
        "ut-sci", "ut-ci", "naive-ut-kf", "naive-ekf", "a2-only", "central-ekf", "ut-sci-radial"}
    assert not make_estimator("ut-sci", FilterConfig(engine="numpy")).compiles()
    assert not make_estimator("central-ekf", FilterConfig(engine="numpy")).compiles()


_COMPILED_FOR = engine.compiled_for


def _kernel_calls(monkeypatch):
    """A set that, from now on, collects the kernels called and their argument types."""
    calls = set()

    def recording(kernel, args):
        calls.add((kernel.__name__, tuple(numba.typeof(a) for a in args)))
        _COMPILED_FOR(kernel, args)

    monkeypatch.setattr(engine, "compiled_for", recording)
    return calls


def test_the_warm_up_passes_the_kernels_the_chunks_argument_types(monkeypatch):
    """What :func:`compile_chunk_kernels` compiles is what the job's chunks call: the same
    kernels with the same argument types, on both motion models."""
    for motion in ("cv", "unicycle"):
        job = mc.Job(ScenarioConfig(epochs=40), FilterConfig(motion=motion), 2, (3, 4, 5),
                     ("ut-sci", "naive-ekf", "a2-only", "central-ekf", "isam2"))  # fmt: skip
        warm = _kernel_calls(monkeypatch)
        mc.compile_chunk_kernels(job)
        chunk = _kernel_calls(monkeypatch)
        mc.run_chunk(job)
        assert {name for name, _ in warm} == {"agents_filter", "central_ekf_filter"}
        assert warm == chunk


def test_the_warm_up_runs_nothing_without_compiled_estimators(monkeypatch):
    calls = _kernel_calls(monkeypatch)
    job = mc.Job(ScenarioConfig(epochs=40), FilterConfig(engine="numpy"), 2, (0,),
                 ("ut-sci", "isam2"))  # fmt: skip
    monkeypatch.setattr(mc, "evaluate_estimators", lambda *a: calls.add("evaluated"))
    mc.compile_chunk_kernels(job)
    assert not calls


def _square(job):
    return job * job


def _record_ahead(job):
    with open(_record_ahead.path, "a") as f:
        f.write(f"{job}\n")


def _fail_ahead(job):
    raise RuntimeError("compiling ahead failed")


def test_the_local_pool_compiles_ahead_once_in_its_own_process(tmp_path, monkeypatch):
    _record_ahead.path = tmp_path / "ahead.txt"
    monkeypatch.setattr(_square, "compile_ahead", _record_ahead, raising=False)
    assert mc.map_jobs(_square, [3, 4, 5], workers=2, progress=False) == [9, 16, 25]
    assert _record_ahead.path.read_text() == "3\n"
    # a warm-up that fails costs the job nothing
    monkeypatch.setattr(_square, "compile_ahead", _fail_ahead)
    assert mc.map_jobs(_square, [3, 4], workers=2, progress=False) == [9, 16]


def test_a_team_job_warms_the_kernels_its_chunks_call(monkeypatch):
    """The team runner's warm-up (:func:`coopfg.runners.team.compile_team_kernels`) and its
    evaluation order: the same kernels and argument types as the chunk, the centralized
    graph first, the rows in the order asked for."""
    from coopfg.runners.team import TeamJob, compile_team_kernels, run_team_chunk
    from coopfg.simulation.team import team_from_options

    names = ("ut-sci", "isam2", "central-ekf", "solo")
    config = ScenarioConfig(epochs=30)
    job = TeamJob(team_from_options(config, 3), config, FilterConfig(), 1, (2, 3), names)
    warm = _kernel_calls(monkeypatch)
    compile_team_kernels(job)
    chunk = _kernel_calls(monkeypatch)
    result = run_team_chunk(job)
    assert {name for name, _ in warm} == {"agents_filter", "central_ekf_filter"}
    assert warm == chunk
    assert list(result.runs["estimator"].unique())[: len(names)] == list(names)
    assert run_team_chunk.compile_ahead is compile_team_kernels


def test_with_numba_jit_disabled_the_kernels_run_as_python():
    """NUMBA_DISABLE_JIT (numba's debugging switch) leaves plain functions, which nothing
    compiles: the estimators still run."""
    code = textwrap.dedent(
        """
        from coopfg.config import ScenarioConfig
        from coopfg.estimators.base import make_estimator
        from coopfg.simulation.scenario import generate
        sc = generate(ScenarioConfig(epochs=4), 0, range(1))
        for name in ("ut-sci", "central-ekf"):
            assert make_estimator(name).estimate(sc).x.shape == (1, 5, 4)
        """
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
