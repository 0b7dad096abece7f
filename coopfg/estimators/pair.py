"""The pair's view of an estimator: A2's rows of its estimates on the pair's team of two.

The pair is the team of two that :func:`~coopfg.simulation.team.pair_spec` makes (A1 the
anchor, one one-way link that A2 measures). The pair's reports (the paper's tables,
``coopfg compare`` without ``--agents``, the recordings of one pair) speak of A2, as the
paper does; :class:`PairView` gives them A2's estimates of any estimator
(:meth:`~coopfg.estimators.base.Estimator.estimate_pair`), as :class:`PairEstimates`, from
the pair's :class:`~coopfg.simulation.scenario.Scenario` they read.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from coopfg.estimators.base import Estimator, parts_seconds
from coopfg.simulation.pair import pair_as_team
from coopfg.simulation.scenario import Scenario, add_counts, join_epochs

#: what the pair's reports call an estimator, where the paper names it otherwise: the agent
#: alone (a team's ``solo``) is the paper's ``a2-only``
PAIR_NAMES = {"solo": "a2-only"}


@dataclass
class PairEstimates:
    """A2's estimates of R runs: x (R, K+1, n), P (R, K+1, n, n), epoch 0 the prior.

    ``skipped`` counts, per kind, the reported measurements the estimator refused
    (NaN, infinite, negative range) of the pair's kinds (``fix1``, ``fix2``, ``ranges``;
    an estimator that fuses no range counts neither A1's fixes nor the ranges) and what the
    estimator adds (its gate's rejections, iSAM2's restarts). ``nis`` (R, K+1) holds the
    normalized innovation squared of each range against the predicted positions (1 degree
    of freedom; NaN where there is none).
    """

    name: str
    x: np.ndarray
    P: np.ndarray
    skipped: dict[str, int] = field(default_factory=dict)
    nis: np.ndarray | None = None
    #: the estimator's own compute time, where it knows it better than a wall clock
    seconds: float | None = None
    #: the motion model whose state x holds (``FilterConfig.motion``)
    motion: str = "cv"

    @classmethod
    def concatenate(cls, parts: Sequence[PairEstimates],
                    seconds: float | None = None) -> PairEstimates:  # fmt: skip
        """One estimator's estimates of consecutive segments joined along the epoch axis
        as :meth:`coopfg.simulation.scenario.Scenario.concatenate` joins the segments
        (each later part without its epoch 0)."""
        parts = list(parts)
        seconds = parts_seconds(parts, seconds)
        if any(p.nis is None for p in parts) and not all(p.nis is None for p in parts):
            raise ValueError("concatenate: nis is missing in some parts only")
        return cls(
            name=parts[0].name,
            x=join_epochs([p.x for p in parts]),
            P=join_epochs([p.P for p in parts]),
            skipped=add_counts([p.skipped for p in parts]),
            nis=None if parts[0].nis is None else join_epochs([p.nis for p in parts]),
            seconds=seconds,
            motion=parts[0].motion,
        )


class PairView:
    """An estimator on the pair: the pair made the team of two it is
    (:func:`~coopfg.simulation.pair.pair_as_team`), the estimator's
    :meth:`~coopfg.estimators.base.Estimator.estimate_pair` on it, A2's row as
    :class:`PairEstimates`, under the name the pair's reports call it by
    (:data:`PAIR_NAMES`; the estimator's own otherwise)."""

    def __init__(self, estimator: Estimator):
        self.estimator = estimator
        self.name = PAIR_NAMES.get(estimator.name, estimator.name)
        self.filter_config = estimator.filter_config

    @property
    def causal(self) -> bool:
        return self.estimator.causal

    @property
    def consistency_caveat(self) -> str | None:
        return self.estimator.consistency_caveat

    def kernel(self) -> str | None:
        return self.estimator.kernel()

    def compiles(self) -> bool:
        return self.estimator.compiles()

    def estimate(self, scenario: Scenario) -> PairEstimates:
        team = pair_as_team(scenario)
        est = self.estimator.estimate_pair(team)
        if est.agents != 1:
            raise ValueError(f"{self.name}: estimate_pair must return A2's estimates alone "
                             f"(one agent), not {est.agents}")  # fmt: skip
        nis = None
        if est.nis_sum is not None and est.nis_count is not None:
            nis = np.where(est.nis_count[:, 0] > 0, est.nis_sum[:, 0], np.nan)
        pair = scenario.skipped_counts()
        if not self.estimator.uses_ranges:  # A2 alone: neither the ranges nor A1's fixes
            pair = {"fix2": pair["fix2"]}
        base = team.skipped_counts()
        skipped = {**pair, **{k: v for k, v in est.skipped.items() if k not in base}}
        return PairEstimates(self.name, est.x[:, 0], est.P[:, 0], skipped, nis, est.seconds,
                             est.motion)  # fmt: skip
