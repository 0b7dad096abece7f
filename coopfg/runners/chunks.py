"""What a chunk of runs returns and which runs a chunk holds: the unit of work that the
executor (:mod:`coopfg.runners.parallel`) spreads and a sweep (:mod:`coopfg.runners.sweep`)
keeps on disk."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd


@dataclass
class ChunkResult:
    runs: pd.DataFrame  # one row per (estimator, run)
    epoch_sums: dict[str, dict[str, np.ndarray]]  # estimator -> name -> (K+1,)
    seconds: dict[str, float]
    skipped: dict[str, dict[str, int]]
    state_dim: int = 4  # of the estimators' states (the full-state NEES's dof)


def chunk_indices(runs: int, chunk_size: int, start: int = 0) -> list[tuple[int, ...]]:
    return [
        tuple(range(a, min(a + chunk_size, start + runs)))
        for a in range(start, start + runs, chunk_size)
    ]
