"""Resumable sweeps: a list of chunk jobs whose results are kept in a directory.

Each finished chunk is written atomically (temporary file, then rename) to
``DIR/chunks/NNNNN.npz`` as soon as it arrives, by the process that drives the sweep (so
remote Dask workers need no access to DIR), and its SHA-256 is recorded in
``DIR/sweep.json``, which also records what the chunks are a sweep *of* (its fingerprint:
configuration and the code itself); a directory holding a different sweep is refused
rather than mixed. Running the same sweep again computes only the chunks that are missing.

A chunk is reused only if its bytes match the recorded checksum, it decodes, and (for a
:class:`~coopfg.runners.chunks.ChunkResult`) it holds exactly the runs its job names;
otherwise a warning names it and it is recomputed. Chunks are NumPy ``.npz`` archives read
with ``allow_pickle=False`` (plain JSON for other results), so a results folder someone
sends you can never execute code when read: nothing in it is unpickled.

Because a chunk's result depends only on its job (common random numbers, deterministic
numerics) and results are reduced in job order, the final results are the same whether the
sweep ran at once, was interrupted and resumed, or ran on any number of workers.
"""

from __future__ import annotations

import hashlib
import io
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coopfg.runners.chunks import ChunkResult
from coopfg.runners.parallel import map_jobs
from coopfg.tools.provenance import write_atomic

MANIFEST = "sweep.json"


def _coopfg_version() -> str:
    from coopfg import __version__

    return __version__


def _code() -> str:
    from coopfg.tools.provenance import code_digest

    return code_digest()


class DamagedChunk(ValueError):
    """A chunk file that cannot be trusted: wrong checksum, undecodable, wrong runs."""


def encode_result(result: Any) -> bytes:
    """Bytes of a chunk result: an ``.npz`` archive for a ChunkResult (arrays only, no
    objects), JSON for plain data."""
    if not isinstance(result, ChunkResult):
        return json.dumps({"json": result}).encode()
    arrays: dict[str, np.ndarray] = {}
    columns = list(result.runs.columns)
    for i, c in enumerate(columns):
        v = result.runs[c].to_numpy()
        arrays[f"runs/{i}"] = v.astype(str) if v.dtype == object else v
    names = list(result.epoch_sums)
    for i, name in enumerate(names):
        for key, v in result.epoch_sums[name].items():
            arrays[f"sums/{i}/{key}"] = np.asarray(v)
    meta = {
        "columns": columns,
        "estimators": names,
        "sums": {name: list(result.epoch_sums[name]) for name in names},
        "seconds": result.seconds,
        "skipped": result.skipped,
        "state_dim": result.state_dim,
    }
    arrays["meta"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def decode_result(data: bytes) -> Any:
    """The inverse of :func:`encode_result`; never unpickles (DamagedChunk if it cannot)."""
    if data[:2] != b"PK":  # not a zip archive: JSON
        try:
            return json.loads(data.decode())["json"]
        except (ValueError, KeyError, TypeError, UnicodeDecodeError) as err:
            raise DamagedChunk(f"not a chunk ({type(err).__name__})") from None
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            runs = pd.DataFrame({c: z[f"runs/{i}"] for i, c in enumerate(meta["columns"])})
            sums = {
                name: {key: z[f"sums/{i}/{key}"] for key in meta["sums"][name]}
                for i, name in enumerate(meta["estimators"])
            }
    except (ValueError, KeyError, OSError, EOFError) as err:
        raise DamagedChunk(f"not a readable chunk ({err})") from None
    for c in runs.columns:
        if runs[c].dtype.kind == "U":
            runs[c] = runs[c].astype(object)
    return ChunkResult(runs, sums, meta["seconds"], meta["skipped"], int(meta["state_dim"]))


def holds_its_runs(job: Any, result: Any) -> bool:
    """Whether a ChunkResult holds exactly the runs of its job, for every estimator."""
    if not isinstance(result, ChunkResult) or not hasattr(job, "run_indices"):
        return True
    want = list(job.run_indices)
    keys = ["estimator", "agent"] if "agent" in result.runs.columns else "estimator"
    return all(list(group["run"]) == want for _, group in result.runs.groupby(keys, sort=False))


class SweepMismatch(ValueError):
    """The output directory already holds chunks of a different sweep."""


def fingerprint(spec: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()


#: what a folder of another request holds, as :func:`claim_folder` names it
SWEEP_CHUNKS = (
    "chunks of a different sweep (other configuration, seed, runs, estimators, or code: "
    "coopfg changed since they were computed)"
)


def claim_folder(
    directory: Path, fingerprint: str, holds_results: bool, what: str = SWEEP_CHUNKS
) -> dict | None:
    """The rule of every output folder (``compare``, ``paper``, ``dataset``): a folder whose
    manifest (``sweep.json``) records another request's fingerprint and that still holds
    that request's results is refused (:class:`SweepMismatch`), rather than mixed with this
    one's. The manifest found for this same request is returned (the caller resumes or
    rewrites); None where the folder is free (the caller writes its own manifest). A
    manifest alone, without results, binds nothing."""
    path = Path(directory) / MANIFEST
    if not (path.exists() and holds_results):
        return None
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise SweepMismatch(f"{path}: unreadable sweep manifest ({err})") from None
    if not isinstance(old, dict) or old.get("fingerprint") != fingerprint:
        raise SweepMismatch(f"{directory} holds {what}; choose another --out or delete it")
    return old


def holds_files(directory: Path) -> bool:
    """Whether ``directory`` holds anything besides its manifest."""
    d = Path(directory)
    return d.is_dir() and any(p.name != MANIFEST for p in d.iterdir())


def record_request(directory: Path, spec: dict[str, Any]) -> None:
    """The manifest of a request whose results are written whole each time (``dataset``):
    its fingerprint and what it was, for :func:`claim_folder` to check the next one."""
    payload = {"fingerprint": fingerprint(spec), "spec": spec, "chunks": {}}
    write_atomic(Path(directory) / MANIFEST, json.dumps(payload, indent=2, default=str).encode())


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
        has_chunks = any((self.dir / "chunks").glob("*.npz"))
        old = claim_folder(self.dir, self.fingerprint, has_chunks)
        self.checksums: dict[str, str] = {}
        if old is not None:
            sums = old.get("chunks", {})
            self.checksums = (
                {str(k): str(v) for k, v in sums.items()} if isinstance(sums, dict) else {}
            )
        else:
            self._write_manifest()

    def _write_manifest(self) -> None:
        payload = {
            "fingerprint": self.fingerprint,
            "jobs": len(self.jobs),
            "code_sha256": _code(),
            "spec": self.spec,
            "chunks": dict(sorted(self.checksums.items())),
        }
        write_atomic(self.dir / MANIFEST, json.dumps(payload, indent=2, default=str).encode())

    def chunk_path(self, i: int) -> Path:
        return self.dir / "chunks" / f"{i:05d}.npz"

    def _load(self, i: int) -> Any:
        """Chunk ``i`` if it can be trusted; DamagedChunk (with the reason) otherwise."""
        path = self.chunk_path(i)
        data = path.read_bytes()
        want = self.checksums.get(path.stem)
        if want is None:
            raise DamagedChunk("its checksum is not in the manifest (written, not recorded)")
        if hashlib.sha256(data).hexdigest() != want:
            raise DamagedChunk("its bytes do not match the manifest's checksum")
        result = decode_result(data)
        if not holds_its_runs(self.jobs[i], result):
            raise DamagedChunk("it does not hold the runs its name promises")
        return result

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
        """All results in job order: loaded where present and sound, computed where missing
        or damaged (with a warning naming the chunk)."""
        results: list[Any] = [None] * len(self.jobs)
        todo = []
        for i in range(len(self.jobs)):
            if not self.chunk_path(i).exists():
                todo.append(i)
                continue
            try:
                results[i] = self._load(i)
            except (DamagedChunk, OSError) as err:
                print(
                    f"coopfg: warning: {self.chunk_path(i)} is damaged ({err}); recomputing it",
                    file=sys.stderr,
                )
                todo.append(i)

        def store(k: int, result: Any) -> None:
            i = todo[k]
            data = encode_result(result)
            write_atomic(self.chunk_path(i), data)
            self.checksums[self.chunk_path(i).stem] = hashlib.sha256(data).hexdigest()
            self._write_manifest()
            # what a resumed sweep would read back, so that both give the same results
            results[i] = decode_result(data)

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
        return results
