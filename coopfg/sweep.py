"""Resumable sweeps: a list of chunk jobs whose results are kept in a directory.

Each finished chunk is written atomically (temporary file, then rename) to
``DIR/chunks/NNNNN.pkl`` as soon as it arrives, by the process that drives the sweep (so
remote Dask workers need no access to DIR). Running the same sweep again computes only the
chunks that are missing. ``DIR/sweep.json`` records what the chunks are a sweep *of* (its
fingerprint); a directory holding a different sweep is refused rather than mixed.

Because a chunk's result depends only on its job (common random numbers, deterministic
numerics) and results are reduced in job order, the final results are the same whether the
sweep ran at once, was interrupted and resumed, or ran on any number of workers.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .montecarlo import map_jobs

MANIFEST = "sweep.json"


def _coopfg_version() -> str:
    from . import __version__

    return __version__


def _code() -> str:
    from .provenance import code_digest

    return code_digest()


class SweepMismatch(ValueError):
    """The output directory already holds chunks of a different sweep."""


def fingerprint(spec: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()


def write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class Sweep:
    """Jobs run by ``fn`` whose results persist in ``directory``; see module docstring."""

    def __init__(self, directory: Path, spec: dict[str, Any], jobs: Sequence, fn: Callable):
        self.dir = Path(directory)
        self.spec = spec
        self.jobs = list(jobs)
        self.fn = fn
        # the code itself (a digest of the installed sources, not just the version) is part
        # of what the chunks are a sweep of: after any edit, chunks of the old code are not
        # silently mixed with (or taken for) the new code's
        self.fingerprint = fingerprint(
            {"spec": spec, "jobs": len(self.jobs), "coopfg": _coopfg_version(), "code": _code()}
        )
        self._check_manifest()

    def _check_manifest(self) -> None:
        path = self.dir / MANIFEST
        has_chunks = any((self.dir / "chunks").glob("*.pkl"))
        if path.exists() and has_chunks:
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError) as err:
                raise SweepMismatch(f"{path}: unreadable sweep manifest ({err})") from None
            if old.get("fingerprint") != self.fingerprint:
                raise SweepMismatch(
                    f"{self.dir} holds chunks of a different sweep (other configuration, seed, "
                    "runs, estimators, or code: coopfg changed since they were computed); "
                    "choose another --out or delete it"
                )
        else:
            payload = {
                "fingerprint": self.fingerprint,
                "jobs": len(self.jobs),
                "code_sha256": _code(),
                "spec": self.spec,
            }
            write_atomic(path, json.dumps(payload, indent=2, default=str).encode())

    def chunk_path(self, i: int) -> Path:
        return self.dir / "chunks" / f"{i:05d}.pkl"

    def done(self) -> list[int]:
        return [i for i in range(len(self.jobs)) if self.chunk_path(i).exists()]

    def run(
        self,
        workers: int = 1,
        scheduler: str | None = None,
        progress: bool = True,
        weight: Callable[[Any], int] = lambda job: 1,
        desc: str = "runs",
    ) -> list:
        """All results in job order: loaded where present, computed where missing."""
        todo = [i for i in range(len(self.jobs)) if not self.chunk_path(i).exists()]

        def store(k: int, result: Any) -> None:
            write_atomic(self.chunk_path(todo[k]), pickle.dumps(result, protocol=4))

        if todo:
            map_jobs(
                self.fn,
                [self.jobs[i] for i in todo],
                workers,
                scheduler,
                progress,
                desc,
                weight=weight,
                on_result=store,
                keep=False,
            )
        return [pickle.loads(self.chunk_path(i).read_bytes()) for i in range(len(self.jobs))]
