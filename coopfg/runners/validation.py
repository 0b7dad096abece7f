"""Checks of a request before any work starts: output folders, scheduler addresses, and the
memory and work a request implies. Each failure is one line naming the option, raised as
:class:`RequestError` (the command line prints it and exits with status 2).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from coopfg.limits import BYTES_PER_RUN_EPOCH, RequestError, physical_memory

#: A sweep larger than this many run-epochs is refused: the paper's pool is 1.6e7, and at
#: the batched filters' ~1e6 steps/s a sweep of 1e10 already takes hours per estimator.
MAX_RUN_EPOCHS = 10_000_000_000
#: Local worker processes at most (and never more than there are chunks).
MAX_WORKERS = 256
SCHEMES = ("tcp", "tls")


@dataclass
class OutputDir:
    """An output folder checked to be writable, created if needed; :meth:`discard` removes
    what the check created (for a request that fails before writing anything),
    :meth:`discard_new` what the request wrote there (for one that failed while working)."""

    path: Path
    created: list[Path] = field(default_factory=list)
    #: what the folder held when it was claimed (paths relative to it)
    found: frozenset[str] = frozenset()

    def discard(self) -> None:
        for p in reversed(self.created):
            try:
                p.rmdir()  # only if still empty
            except OSError:
                break

    def discard_new(self) -> int:
        """Remove every file the request added to the folder (its chunks, its manifest, its
        tables), keeping what was there before (a resumable sweep's finished chunks, say),
        then the folders it created if they are left empty; the number of files removed."""
        if not self.path.is_dir():
            return 0
        removed = 0
        for p in sorted(_walk(self.path), reverse=True):  # files before their folders
            if str(p.relative_to(self.path)) in self.found:
                continue
            try:
                if p.is_dir() and not p.is_symlink():
                    p.rmdir()
                else:
                    p.unlink()
                    removed += 1
            except OSError:  # a folder that holds something found there
                pass
        self.discard()
        return removed


#: how deep a command's results go in its folder (``estimators/NAME/table.csv``)
RESULT_DEPTH = 3


def _walk(path: Path, depth: int = RESULT_DEPTH):
    """The paths under ``path`` down to ``depth`` levels (never following a link)."""
    for p in path.iterdir():
        yield p
        if depth > 1 and p.is_dir() and not p.is_symlink():
            yield from _walk(p, depth - 1)


def _contents(path: Path) -> frozenset[str]:
    """The paths under ``path`` (:func:`_walk`), relative to it; none if it does not exist."""
    if not path.is_dir():
        return frozenset()
    return frozenset(str(p.relative_to(path)) for p in _walk(path))


def output_dir(path: Path | str, option: str = "--out") -> OutputDir:
    """Check that ``path`` can be an output folder, and create it: not empty, not a file, not
    under a file, writable (a probe file is created and removed)."""
    text = str(path)
    if not text.strip():
        raise RequestError(f"{option}: must name a directory (got {text!r})")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise RequestError(f"{option}: {p} exists and is not a directory")
    ancestor = p
    missing = []
    while not ancestor.exists():
        missing.append(ancestor)
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise RequestError(f"{option}: {ancestor} is a file, so {p} cannot be a directory")
    out = OutputDir(p, found=_contents(p))
    try:
        for d in reversed(missing):
            d.mkdir()
            out.created.append(d)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".coopfg-probe-"):
            pass
    except OSError as err:
        out.discard()
        reason = err.strerror or type(err).__name__
        raise RequestError(f"{option}: cannot write in {p} ({reason})") from None
    return out


def output_file(path: Path | str, option: str = "--out") -> Path:
    """Check that ``path`` can be written as a file (its folder is checked as above)."""
    p = Path(path)
    if not str(path).strip():
        raise RequestError(f"{option}: must name a file (got {str(path)!r})")
    if p.is_dir():
        raise RequestError(f"{option}: {p} is a directory, not a file")
    output_dir(p.parent if str(p.parent) else Path("."), option)
    return p


def scheduler_address(address: str, option: str = "--scheduler") -> str:
    """``address`` if it has the form tcp://HOST:PORT or tls://HOST:PORT."""
    form = "an address tcp://HOST:PORT or tls://HOST:PORT"
    scheme, sep, rest = address.strip().partition("://")
    if not sep or not rest:
        raise RequestError(f"{option}: must be {form} (got {address!r})")
    if scheme not in SCHEMES:
        raise RequestError(
            f"{option}: must be {form}; the scheme {scheme!r} is not one of "
            f"{', '.join(SCHEMES)} (got {address!r})"
        )
    host, colon, port = rest.rpartition(":")
    if not colon or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise RequestError(f"{option}: must be {form}, PORT 1 to 65535 (got {address!r})")
    return address.strip()


def reach_scheduler(address: str, timeout: float = 10.0, option: str = "--scheduler") -> None:
    """Connect to the dask scheduler at ``address`` and disconnect; one line if nobody
    answers. TLS settings (certificates) come from dask's configuration
    (``distributed.comm.tls.*``, e.g. ``DASK_DISTRIBUTED__COMM__TLS__CA_FILE``)."""
    from dask.distributed import Client

    try:
        with Client(address, timeout=timeout):
            pass
    except TypeError as err:  # dask's way of saying the TLS settings are missing
        raise RequestError(
            f"{option}: {address} needs TLS settings in dask's configuration "
            "(distributed.comm.tls.ca-file, distributed.comm.tls.client.cert and .key) "
            f"({str(err).splitlines()[0]})"
        ) from None
    except (OSError, TimeoutError, ValueError) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise RequestError(
            f"{option}: no dask scheduler answers at {address} within {timeout:g} s ({reason})"
        ) from None


def sweep_size(runs: int, epochs: int, chunk_size: int, workers: int) -> None:
    """Refuse a sweep whose chunks would not fit in memory or whose work is beyond reach."""
    if runs * epochs > MAX_RUN_EPOCHS:
        raise RequestError(
            f"--runs: {runs} runs of {epochs} epochs are {runs * epochs:.3g} run-epochs, more "
            f"than the {MAX_RUN_EPOCHS:.0e} this tool takes on in one sweep"
        )
    chunk = min(chunk_size, runs)
    parallel = max(1, min(workers, -(-runs // chunk)))
    need = chunk * epochs * BYTES_PER_RUN_EPOCH * parallel
    have = physical_memory()
    if need > 0.8 * have:
        raise RequestError(
            f"--chunk-size: {parallel} chunk(s) of {chunk} runs x {epochs} epochs in memory at "
            f"once need about {need / 2**30:.1f} GiB, more than this machine's "
            f"{have / 2**30:.1f} GiB allows; use a smaller --chunk-size (or fewer --workers)"
        )
