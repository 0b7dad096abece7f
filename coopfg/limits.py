"""What one request may ask of this machine: the memory a run-epoch takes, the check that
one batch fits, and the error of a request that cannot run as given (one line, exit
status 2 at the command line). Below every layer that refuses work (datasets, runners)."""

from __future__ import annotations

import os

#: Bytes one run-epoch takes at the peak of a chunk (the scenario's arrays, A1's track, one
#: estimator's estimates and covariances, the metrics' temporaries; the joint 8-state filter
#: is the largest). Measured with tracemalloc on 100 runs x 400 epochs through every batched
#: estimator and the PCRLB: 1970 bytes with the CV model, 1212 with the unicycle.
BYTES_PER_RUN_EPOCH = 2048


class RequestError(ValueError):
    """A request that cannot run as given: the message is one line naming the option."""


def physical_memory() -> int:
    """Bytes of physical memory (a large number if the platform does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 1 << 40


def batch_size(runs: int, epochs: int, option: str) -> None:
    """Refuse one batch (all runs at once, as ``coopfg dataset`` holds them) that would not
    fit in memory; ``option`` is the option that sets the number of epochs."""
    need = runs * epochs * BYTES_PER_RUN_EPOCH
    have = physical_memory()
    if need > 0.8 * have:
        raise RequestError(
            f"{option}: {runs} runs x {epochs} epochs need about {need / 2**30:.1f} GiB, more "
            f"than this machine's {have / 2**30:.1f} GiB allows"
        )
