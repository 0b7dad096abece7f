"""What made a result: configuration, seed, package versions, command and machine."""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import platform
import secrets
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES = (
    "coopfg",
    "numpy",
    "scipy",
    "pandas",
    "matplotlib",
    "filterpy",
    "gtsam",
    "dask",
    "distributed",
    "tqdm",
    "numba",
)


def package_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def code_roots() -> list[Path]:
    """The installed source folders whose code computes results: coopfg and its baselines
    (``coopfg.baselines``, installed from the ``baselines/`` folder)."""
    import coopfg
    from coopfg import baselines

    return [Path(coopfg.__file__).resolve().parent, Path(baselines.__file__).resolve().parent]


def source_digest(roots: list[Path]) -> str:
    """SHA-256 over every ``.py`` file below ``roots``: each file's path relative to its
    root and its bytes, in sorted order. Any edit to the code changes it."""
    h = hashlib.sha256()
    for root in roots:
        for path in sorted(Path(root).rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            h.update(f"{root.name}/{path.relative_to(root).as_posix()}\0".encode())
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def coopfg_digest() -> str:
    """:func:`source_digest` of coopfg's own code (computed once per process)."""
    return source_digest(code_roots())


def code_digest() -> str:
    """The digest of the code this process's results come from: coopfg's
    (:func:`coopfg_digest`) and, where it has loaded estimators from outside coopfg, theirs
    (:func:`coopfg.estimators.registry.plugin_digest`), so that editing a user's estimator
    makes its results a different request's."""
    from coopfg.estimators.registry import plugin_digest, used_plugins

    extra = plugin_digest(used_plugins())
    if not extra:
        return coopfg_digest()
    return hashlib.sha256(f"{coopfg_digest()}\0{extra}".encode()).hexdigest()


def git_commit() -> str | None:
    """The commit of the source tree coopfg runs from, if it is a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def run_info(**fields: Any) -> dict[str, Any]:
    """Provenance record: the given fields plus versions, command line, time and machine."""
    return {
        **fields,
        "command": sys.argv,
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "versions": package_versions(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "git_commit": git_commit(),
        "code_sha256": code_digest(),
        **_estimator_code(),
    }


def _estimator_code() -> dict[str, Any]:
    """``estimator_code``: the class, files, digests and text of every estimator from
    outside coopfg this process loaded (none: nothing)."""
    from coopfg.estimators.registry import plugin_code, used_plugins

    code = plugin_code(used_plugins())
    return {"estimator_code": code} if code else {}


def finite_json(obj: Any, where: str = "") -> tuple[Any, list[str]]:
    """``obj`` with every NaN or infinite float replaced by None (JSON has no NaN), and the
    dotted names of the values replaced."""
    import numpy as np

    if isinstance(obj, dict):
        out, bad = {}, []
        for k, v in obj.items():
            out[k], b = finite_json(v, f"{where}.{k}" if where else str(k))
            bad += b
        return out, bad
    if isinstance(obj, (list, tuple)):
        items = [finite_json(v, f"{where}[{i}]") for i, v in enumerate(obj)]
        return [v for v, _ in items], [b for _, bs in items for b in bs]
    if isinstance(obj, np.ndarray):
        return finite_json(obj.tolist(), where)
    if isinstance(obj, (float, np.floating)) and not math.isfinite(float(obj)):
        return None, [where]
    return obj, []


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file beside it and a rename: never a
    half-written file. The file gets the mode every other result file gets (0666 less the
    umask; a temporary file of :mod:`tempfile` would leave it 0600)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(8)}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:  # pragma: no cover - 64 random bits taken
            continue
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON to ``path`` atomically (:func:`write_atomic`). NaN and infinite values are
    written as null, and a line on stderr names them."""
    path = Path(path)
    obj, bad = finite_json(obj)
    text = json.dumps(obj, indent=2, sort_keys=False, default=_jsonable, allow_nan=False)
    write_atomic(path, (text + "\n").encode())
    if bad:
        print(
            f"coopfg: note: {path.name}: {', '.join(bad)} not finite (NaN or infinite), "
            "written as null",
            file=sys.stderr,
        )


def _jsonable(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
