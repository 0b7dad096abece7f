"""The one interface every estimator implements, and the registry of estimators by name.

An estimator turns a batch of runs (a :class:`~coopfg.simulation.scenario.Scenario`) into A2's state
estimate and covariance at every epoch. Estimators never see the truth.
"""

from __future__ import annotations

import importlib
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


#: name -> "module:Class"; imported on first use so that the registry costs nothing.
REGISTRY: dict[str, str] = {
    "ut-sci": "coopfg.estimators.ut_sci:UTSCIFilter",
    "ut-sci-radial": "coopfg.estimators.ut_sci_radial:UTSCIRadialFilter",
    "ut-ci": "coopfg.baselines.ci:UTCIFilter",
    "naive-ut-kf": "coopfg.baselines.naive_ut_kf:NaiveUTKFFilter",
    "naive-ekf": "coopfg.baselines.naive_ekf:NaiveEKFFilter",
    "central-ekf": "coopfg.baselines.central_ekf:CentralEKF",
    "isam2": "coopfg.baselines.isam2:ISAM2Causal",
    "isam2-smoother": "coopfg.baselines.isam2:ISAM2Smoother",
    "isam2-matched": "coopfg.baselines.isam2:ISAM2Matched",
    "central-ekf-matched": "coopfg.baselines.central_ekf:CentralEKFMatched",
    "a2-only": "coopfg.baselines.a2_only:A2OnlyFilter",
}


def available_estimators() -> list[str]:
    """The pair's built-in estimators, then those from outside coopfg that this process
    knows (:mod:`coopfg.estimators.registry`: installed entry points, registered
    ``module:Class``)."""
    from coopfg.estimators.registry import plugin_names

    return [*REGISTRY, *plugin_names()]


def make_estimator(name: str, filter_config: FilterConfig | None = None) -> Estimator:
    """The pair estimator called ``name`` (a built-in, an installed entry point, a
    registered or a ``module:Class`` one; :mod:`coopfg.estimators.registry`). A team
    estimator runs on the pair as its team of two
    (:class:`~coopfg.estimators.team.PairFromTeam`). ValueError in one line otherwise."""
    if name in REGISTRY:
        module, cls = REGISTRY[name].split(":")
        return getattr(importlib.import_module(module), cls)(filter_config)
    from coopfg.estimators import registry
    from coopfg.estimators.team import PairFromTeam, TeamEstimator, team_estimators

    if name in team_estimators():
        raise registry.EstimatorError(f"{name!r} runs on teams only (--agents N or --team FILE)")
    cls = registry.plugin_class(registry.resolve(name))
    if issubclass(cls, TeamEstimator):
        return PairFromTeam(cls(filter_config))
    return cls(filter_config)
