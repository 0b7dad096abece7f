"""The executor: jobs applied on local worker processes or a Dask scheduler, with a
progress bar, and the compiled kernels made ready ahead of the workers."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

from tqdm.auto import tqdm


def single_threaded_kernels() -> None:
    """In a worker process: the compiled kernels on one thread (the processes already fill
    the cores; threads on top would only compete)."""
    from coopfg.estimators.engine import set_kernel_threads

    set_kernel_threads(1)


def one_kernel_thread_plugin():
    """A Dask worker plugin running :func:`single_threaded_kernels` on each worker at its
    start (defined here, so that importing this module does not import distributed)."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class OneKernelThread(WorkerPlugin):
        def setup(self, worker) -> None:
            single_threaded_kernels()

    return OneKernelThread()


def _map_local(fn: Callable, jobs: Sequence, workers: int) -> Iterable[tuple[int, object]]:
    workers = min(workers, len(jobs))  # never more processes than chunks
    if workers <= 1:
        for i, job in enumerate(jobs):
            yield i, fn(job)
        return
    pool = ProcessPoolExecutor(max_workers=workers, initializer=single_threaded_kernels)
    aheads = start_compile_ahead(fn, jobs[0])
    try:
        futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        # on an interruption, drop what has not started; finished chunks are already kept.
        # A compile-ahead process still running (done before the workers as a rule: they
        # wait for its kernel) is no longer needed and is stopped; numba writes its cache
        # files atomically, so nothing half-written is read later.
        for ahead in aheads:
            if ahead.is_alive():
                ahead.terminate()
            ahead.join(timeout=10)
        pool.shutdown(wait=True, cancel_futures=True)


def start_compile_ahead(fn: Callable, job) -> list:
    """Started processes compiling ``fn.compile_ahead(job, names)`` for each group of
    ``fn.kernel_groups(job)`` (one process per kernel; ``fn.compile_ahead(job)`` in one
    process where ``fn`` has no ``kernel_groups``), or none if ``fn`` has no
    ``compile_ahead``. Each is a process of its own, not a thread of this one: a kernel
    compiles in numba under the GIL, so two threads would compile one kernel after the
    other (measured on the main job's first run: the central EKF's kernel 43-53 s, after
    the agents' 3-43 s, with both workers waiting for it). They start as the pool's
    workers do (multiprocessing's default: forked on Linux), before any submission, so
    that no thread of the pool is running when they are forked."""
    if not hasattr(fn, "compile_ahead"):
        return []
    groups = fn.kernel_groups(job) if hasattr(fn, "kernel_groups") else [None]
    context = multiprocessing.get_context()
    started = []
    for i, names in enumerate(groups):
        args = (fn.compile_ahead, job) if names is None else (fn.compile_ahead, job, names)
        process = context.Process(target=_quietly, args=args, name=f"coopfg-compile-ahead-{i}",
                                  daemon=True)  # fmt: skip
        process.start()
        started.append(process)
    return started


def _quietly(fn: Callable, *args) -> None:
    """``fn(*args)``, any error dropped: compiling ahead only saves time, and a job it
    fails on fails, with its own message, in the worker that runs it."""
    try:
        fn(*args)
    except Exception:  # noqa: BLE001
        pass


def _map_dask(fn: Callable, jobs: Sequence, address: str) -> Iterable[tuple[int, object]]:
    from dask.distributed import Client
    from dask.distributed import as_completed as dask_completed

    with Client(address) as client:
        # every worker, and any that joins later, runs the kernels on one thread, as the
        # local pool's workers do (its task threads already share the cores)
        client.register_plugin(one_kernel_thread_plugin(), name="coopfg-one-kernel-thread")
        futures = client.map(fn, list(jobs), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in dask_completed(futures):
            yield index[fut.key], fut.result()


def map_jobs(
    fn: Callable,
    jobs: Sequence,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    desc: str = "runs",
    weight: Callable[[object], int] = lambda job: 1,
    on_result: Callable[[int, object], None] | None = None,
    keep: bool = True,
) -> list:
    """Apply ``fn`` to every job on local processes or a Dask scheduler, with a progress
    bar (ETA included). ``on_result(i, result)`` is called as each job finishes; the
    results are returned in job order (``keep``), whatever the completion order."""
    results: list = [None] * len(jobs)
    it = _map_dask(fn, jobs, scheduler) if scheduler else _map_local(fn, jobs, workers)
    total = sum(weight(j) for j in jobs)
    with tqdm(total=total, desc=desc, unit="run", disable=not progress, leave=False) as bar:
        for i, res in it:
            if on_result is not None:
                on_result(i, res)
            if keep:
                results[i] = res
            bar.update(weight(jobs[i]))
    return results
