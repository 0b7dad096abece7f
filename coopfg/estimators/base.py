"""The one interface every estimator of the pair implements (the registry of estimators by
name is :mod:`coopfg.estimators.registry`).

An estimator turns a batch of runs (a :class:`~coopfg.simulation.scenario.Scenario`) into A2's state
estimate and covariance at every epoch. Estimators never see the truth.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from coopfg.config import FilterConfig
from coopfg.simulation.scenario import Scenario, add_counts, join_epochs


@dataclass
class Estimates:
    """A2's estimates of R runs: x (R, K+1, n), P (R, K+1, n, n), epoch 0 the prior.

    ``skipped`` counts, per kind, the reported measurements the estimator refused
    (NaN, infinite, negative range). ``nis`` (R, K+1) holds the normalized innovation
    squared of each range against the predicted positions (1 degree of freedom; NaN where
    there is none).
    """

    name: str
    x: np.ndarray
    P: np.ndarray
    skipped: dict[str, int] = field(default_factory=dict)
    nis: np.ndarray | None = None
    #: The estimator's own compute time, where it knows it better than a wall clock around
    #: ``estimate`` (iSAM2 solves once for its causal and smoothed outputs).
    seconds: float | None = None
    #: The motion model whose state x holds (``FilterConfig.motion``): 'cv' [p, v],
    #: 'unicycle' [p, heading].
    motion: str = "cv"

    @classmethod
    def concatenate(cls, parts: Sequence[Estimates], seconds: float | None = None) -> Estimates:
        """One estimator's estimates of consecutive segments, each made apart from its own
        start, joined as :meth:`coopfg.simulation.scenario.Scenario.concatenate` joins the
        segments (each later part without its epoch 0, its prior): x, P and the NIS along
        the epoch axis, the counts in ``skipped`` added up, ``seconds`` given or the parts'
        added (None if some part has none)."""
        parts = list(parts)
        if len({p.name for p in parts}) != 1 or len({p.motion for p in parts}) != 1:
            raise ValueError("concatenate: the parts must be one estimator's, one motion model")
        if any(p.nis is None for p in parts) and not all(p.nis is None for p in parts):
            raise ValueError("concatenate: nis is missing in some parts only")
        if seconds is None and all(p.seconds is not None for p in parts):
            seconds = float(sum(p.seconds for p in parts))
        return cls(
            name=parts[0].name,
            x=join_epochs([p.x for p in parts]),
            P=join_epochs([p.P for p in parts]),
            skipped=add_counts([p.skipped for p in parts]),
            nis=None if parts[0].nis is None else join_epochs([p.nis for p in parts]),
            seconds=seconds,
            motion=parts[0].motion,
        )


class Estimator(ABC):
    """Base of every estimator: a name, a one-line summary and :meth:`estimate`."""

    name: ClassVar[str]
    summary: ClassVar[str]
    #: whether its estimate at epoch k uses only the data up to k (``coopfg.testing``
    #: checks it); a smoother says False
    causal: ClassVar[bool] = True
    #: None: it claims consistency on an exact-model case (``coopfg.testing`` judges its
    #: verdict); else why it does not, in a line (its verdict is reported, not judged)
    consistency_caveat: ClassVar[str | None] = None

    def __init__(self, filter_config: FilterConfig | None = None):
        self.filter_config = filter_config or FilterConfig()

    @abstractmethod
    def estimate(self, scenario: Scenario) -> Estimates:
        """A2's estimates for every run and epoch of ``scenario``."""

    def kernel(self) -> str | None:
        """The compiled kernel :meth:`estimate` runs (its entry point's name,
        :data:`coopfg.estimators.engine.AGENTS_KERNEL` or ``CENTRAL_KERNEL``), which a
        process compiles (or loads from numba's cache) on its first call; None if it runs
        none. The Monte Carlo runner evaluates such estimators after the others of a chunk
        and compiles each kernel once, ahead of its workers and beside the other kernels
        (:func:`coopfg.runners.montecarlo.compile_chunk_kernels`)."""
        return None

    def compiles(self) -> bool:
        """Whether :meth:`estimate` runs a compiled kernel (:meth:`kernel`)."""
        return self.kernel() is not None
