"""Estimators on teams: one interface, the registry, and the decentralized team filter.

A team estimator turns a :class:`~coopfg.simulation.team.TeamScenario` into every agent's
estimate and covariance at every epoch (:class:`TeamEstimates`). The decentralized ones
run the pair's range rules (:mod:`coopfg.estimators.ut_sci`, :mod:`coopfg.baselines`)
unchanged, once per agent and partner; the centralized ones hold one joint state or graph
over the whole team (:mod:`coopfg.baselines.central_ekf`,
:mod:`coopfg.baselines.isam2`).

**Decentralized bookkeeping** (split covariance intersection, SCI: Li & Nashashibi, "Split
covariance intersection filter: theory and its application to vehicle localization", IEEE
T-ITS 2013, and for cooperative localization "Cooperative multi-vehicle localization using
split covariance intersection filter", IEEE ITS Magazine 2013; Wanasinghe, Mann & Gosine,
"Decentralized cooperative localization for heterogeneous multi-robot system using split
covariance intersection filter", CRV 2014). Every agent a keeps x_a, P_a = Pd_a + Pi_a,
and the part of Pi_a it broadcasts as independent, Ps_a (``A2State.Pi_sent``; Pk_a below
is ``A2State.Pi_kept``). Each epoch k:

1. predict: x_a = f(x_a); P_a, Pi_a, Ps_a <- F . F' + Q (fresh process noise is a's alone);
2. own fix (linear, independent of everything): Kalman gain of P_a, Joseph update of P_a
   and, with the same gain, of Pi_a and Ps_a;
3. broadcast b_a = (x_a, P_a, Ps_a) (position blocks) and, for each link whose range a
   fuses, whether it will fuse it this epoch (it has the range and no fix of its own,
   unless ``fuse_range_with_fix``);
4. what stays independent after the epoch: where a must take it that a partner may fuse
   b_a (:func:`~coopfg.estimators.split_schedule.broadcast_fused`), Ps_a <- U(Ps_a) and,
   if what a broadcasts can come back to it
   (:func:`~coopfg.estimators.split_schedule.fusion_cycles`), the part its own fusions keep,
   Pk_a = U(Pi_a) (else Pk_a = Pi_a). U keeps what a broadcast of the position does not
   reveal: the other states given the position,
   :func:`~coopfg.estimators.decentralized.unrevealed`;
5. for every link whose range a fuses (it measured it, or the link is mutual), in the
   order of the team's links: if a has no usable fix this epoch (the paper's rule, unless
   ``fuse_range_with_fix``), the range is usable and b_j of the partner j reached a, fuse
   r_aj with b_j by the estimator's rule. SCI splits the prior as (P_a - Pi_a, Pi_a) and
   the observation into its independent part (``ut-sci``: none, its pseudo-measurement is
   built from a's own prior; ``ut-sci-radial``: var_r + u' Ps_j u) and the rest; P_a and
   Pi_a are SCI's; Pk_a and Ps_a follow with the same gain, taking in only the range noise,
   and only where j does not fuse the same range (a one-way link);
6. Pi_a <- Pk_a.

``naive-ekf`` and ``naive-ut-kf`` treat b_j as independent of a's estimate, which it is not
once j has fused a range with an earlier b_a: information reuse. ``ut-ci`` ignores the
split. ``FilterConfig.split_rule`` 'legacy' is the rule before issue #28: steps 4 and 6
never give anything up and Pi_a keeps all SCI declares independent, partners' parts too.

**Why it is sound (proof sketch).** In the linearized error model every error is a linear
combination of independent zero-mean primitives: initial errors, process noise, fix noise,
range noise, each drawn once (the UT's second-order terms are products of primitives,
uncorrelated with any linear combination of them, and covariances are taken as
deterministic). SCI (Li & Nashashibi) returns P bounding the fused error's covariance if
(a) the prior error is e_d + e_i with cov(e_d) <= Pd, cov(e_i) = Pi, the observation error
v_d + v_i likewise, and (b) e_i is uncorrelated with e_d and with the whole observation
error, v_i with v_d and with the whole prior error. Then (I - K H) e_i + K v_i is
uncorrelated with the rest of the fused error, its covariance is the new Pi, and P - Pi
bounds the rest. "j holds" a primitive when j's error depends on it; j's error depends on
a's only through the broadcasts of a it fused, and on those only through their position
error H e_a (nothing else of x_a travels). The invariant, at every fusion:

(I) Pi_a is the covariance of a part of a's error uncorrelated with the error, now and
    later, of every agent a fuses from; Ps_a that of a part uncorrelated with the error,
    now and later, of every agent that fuses a's broadcast (later: the part step 4 keeps).

Each step keeps it. Predict and fix add primitives only a holds. Step 4: a partner that
fuses b_a thereby holds H e_a, and whatever it passes on (in its later broadcasts, to
anyone) is a function of the same H e_a; U keeps the residual of the independent part
after regressing it on its own position, uncorrelated with H e_i and independent of the
rest of e_a (other primitives), so uncorrelated with all of that, however many hops it
travels. Where no partner fused b_a nothing was taken; a knows this only where the
partner's own broadcast says so (a lost broadcast, the partner's gate and whether b_a
reached it are unknown to a: taken as fused), and a mutual range exists or not for both
ends. What a broadcasts reaches one of a's sources only along a cycle of the graph "j
fuses i's broadcasts"; without one, no source ever holds it and Pi_a needs to give up
nothing. Step 5: every broadcast of epoch k was taken before any fusion of epoch k, so no
partner's b_j holds what an agent learns during them, and the observation's independent
part (Ps_j: nothing a can hold, by (I) for j; the range noise: fresh) satisfies (b) for
this and every later fusion of the epoch (Pi_a takes it in). After the epoch the partner
holds its own Ps_j part (it is j's error) and, on a mutual link, the range noise too: they
go to the dependent part (Pk_a and Ps_a never took them in), while the noise of a range
only a fuses stays a's alone. Conditions (b) at a fusion of j's broadcast by a are (I)
for a's prior and for j's broadcast.

What the rule does not cover: ``ut-sci``'s pseudo-measurement is built from a's own prior,
which (b) forbids for any Pi_a != 0 (:mod:`coopfg.estimators.ut_sci`; the paper's method,
kept); a cycle longer than two hops brings information back later than the next epoch,
and is treated as if it did so at once (sound, looser). The pair: A2's broadcasts are
fused by nobody, so A2's split is as before (``ut-sci`` bit for bit); A1's broadcast
counts as fused where A2 has a range and no fix, so its independent part is what A1's fused
broadcasts have not revealed (``ut-sci-radial``: not all of P1, which A2's prior holds
earlier parts of; measured in ``tests/test_team_split.py`` with sparse A1 fixes).

Measured (``experiments/team_split_check.py``: CV truth, 100 runs per case, 38 cases:
mutual and one-way; all, ring, star, chain; 4 and 8 agents; broadcasts lost with
probability 0 and 0.5; one anchor, six cases with two): ``ut-sci-radial`` conservative in
34 and consistent in 4 (the old rule: optimistic in 27), at 1.00-1.35x the old rule's RMSE
on mutual teams and 0.95-1.00x on one-way ones (there the old rule was optimistic and no
more accurate); ``ut-sci`` at 1.00-1.25x on mutual teams, unchanged on one-way ones, and
optimistic in 9 cases (the old rule: 17), all one-way, with lost broadcasts or a chain of
non-anchors: there nothing of a's comes back to it, and the optimism is its
pseudo-measurement's echo of its own prior (removing that from Pi_a made it conservative
there, at 1.07-1.12x the RMSE, and 1.09x in the pair: not done, the paper's method). In the
pair (300 runs) ``ut-sci-radial``'s RMSE moved by at most 0.008% and its ANEES from 1.705
to 1.697 (default), 2.013 to 2.004 (CV truth), 2.013 to 1.972 (unicycle model).

Tighter readings considered and not taken: per receiver (Ps kept per partner) gains only
where a partner that may fuse b_a did not and no agent that partner fuses from did either;
on mutual topologies every source of a is a direct fuser, and what one partner takes
reaches the others within the next epoch, so it would need an age pipeline per partner for
little. Per line of sight (a partner taking only u' H e_a): the direction the partner
linearizes at is its prior after its own earlier fusions of the epoch, which a cannot
know when it broadcasts next, and ``ut-sci``'s pseudo-measurement takes the full 2-D
position (coefficient I - (r/d)(I - u u'), not u u').

Broadcasts are taken after step 2, so within an epoch the order of the agents does not
matter; the order of a's partners does (sequential fusion), and it is the order of the
links, which relabelling the agents keeps (tested: relabelling permutes every result).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from coopfg.config import FilterConfig
from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.gate import nis_threshold, rejected_entry
from coopfg.simulation.motion import motion_model
from coopfg.simulation.pair import pair_as_team
from coopfg.simulation.scenario import Scenario, add_counts, join_epochs
from coopfg.simulation.team import TeamScenario


@dataclass
class TeamEstimates:
    """Every agent's estimates: x (R, N, K+1, n), P (R, N, K+1, n, n), epoch 0 the prior.

    ``nis_sum``/``nis_count`` (R, N, K+1): the NIS of the ranges an agent fused in an epoch
    (1 degree of freedom each, against the predicted positions), summed, and their number.
    """

    name: str
    x: np.ndarray
    P: np.ndarray
    skipped: dict[str, int] = field(default_factory=dict)
    nis_sum: np.ndarray | None = None
    nis_count: np.ndarray | None = None
    seconds: float | None = None
    motion: str = "cv"

    @classmethod
    def concatenate(cls, parts: Sequence[TeamEstimates],
                    seconds: float | None = None) -> TeamEstimates:  # fmt: skip
        """One team estimator's estimates of consecutive segments joined along the epoch
        axis (each later part without its epoch 0), as
        :meth:`coopfg.estimators.base.Estimates.concatenate` does for the pair."""
        parts = list(parts)
        if len({p.name for p in parts}) != 1 or len({p.motion for p in parts}) != 1:
            raise ValueError("concatenate: the parts must be one estimator's, one motion model")
        if seconds is None and all(p.seconds is not None for p in parts):
            seconds = float(sum(p.seconds for p in parts))

        def joined(name: str) -> np.ndarray | None:
            arrays = [getattr(p, name) for p in parts]
            if all(a is None for a in arrays):
                return None
            if any(a is None for a in arrays):
                raise ValueError(f"concatenate: {name} is missing in some parts only")
            return join_epochs(arrays, axis=2)

        return cls(name=parts[0].name, x=joined("x"), P=joined("P"),
                   skipped=add_counts([p.skipped for p in parts]), nis_sum=joined("nis_sum"),
                   nis_count=joined("nis_count"), seconds=seconds, motion=parts[0].motion)


class TeamEstimator(ABC):
    """Base of every team estimator: a name, a one-line summary and :meth:`estimate`."""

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
    def estimate(self, team: TeamScenario) -> TeamEstimates:
        """Every agent's estimates for every run and epoch of ``team``."""

    def estimate_pair(self, team: TeamScenario) -> TeamEstimates:
        """The estimates on the pair, given as its team of two (A2 agent 1, whose rows
        :class:`PairFromTeam` reports): :meth:`estimate`, unless the pair has a rule of its
        own (iSAM2's update rule, which keeps the pair's numbers those pinned)."""
        return self.estimate(team)

    def kernel(self) -> str | None:
        """The compiled kernel :meth:`estimate` runs, None if none (the pair's
        :meth:`coopfg.estimators.base.Estimator.kernel`)."""
        return None

    def compiles(self) -> bool:
        """Whether :meth:`estimate` runs a compiled kernel (:meth:`kernel`)."""
        return self.kernel() is not None


class DecentralizedTeamFilter(TeamEstimator):
    """Each agent's own filter, running the pair range rule ``rule_class``'s
    ``range_update`` (a :class:`~coopfg.estimators.decentralized.DecentralizedFilter`;
    one without ranges: the agent alone). Module docstring for the steps. The classes are
    made by :func:`decentralized_team_filter`."""

    #: the pair estimator whose range rule every agent runs (None: none, the agent alone)
    rule: ClassVar[str | None]
    rule_class: ClassVar[type]

    def _runner(self):
        return self.rule_class(self.filter_config)

    @property
    def consistency_caveat(self) -> str | None:  # the range rule's
        return self.rule_class.consistency_caveat

    def kernel(self) -> str | None:
        return self._runner().kernel()

    def estimate(self, team: TeamScenario) -> TeamEstimates:
        fc = self.filter_config
        model = motion_model(team, fc.motion)
        runner = self._runner()
        xs, Ps, nis_sum, nis_count, rejected = runner.run_agents(team, model)
        skipped = team.skipped_counts()
        if not runner.uses_ranges:
            skipped.pop("ranges")
            nis_sum = nis_count = None
        else:
            skipped.update(rejected_entry(nis_threshold(fc.range_gate), rejected.sum()))
        return TeamEstimates(self.name, xs, Ps, skipped, nis_sum, nis_count, motion=model.name)


def decentralized_team_filter(name: str, rule_class: type,
                              summary: str) -> type[DecentralizedTeamFilter]:  # fmt: skip
    """The team filter ``name`` whose agents each run ``rule_class``'s range rule."""
    return type(
        "Team_" + name.replace("-", "_"),
        (DecentralizedTeamFilter,),
        {"name": name, "rule": rule_class.name if rule_class.uses_ranges else None,
         "rule_class": rule_class, "summary": summary, "__module__": __name__},
    )  # fmt: skip


class PairFromTeam(Estimator):
    """A team estimator on the pair: the pair is the team of two it makes
    (:func:`~coopfg.simulation.team.pair_as_team`: A1 the anchor, one one-way link that A2
    measures), and A2's rows of the team's estimates are the pair's. The skipped counts are
    the pair's own (``fix1``, ``fix2``, ``ranges``) with what the estimator adds to the
    team's (its gate's rejections, iSAM2's restarts)."""

    def __init__(self, team_estimator: TeamEstimator):
        super().__init__(team_estimator.filter_config)
        self.team_estimator = team_estimator
        self.name = team_estimator.name
        self.summary = team_estimator.summary
        self.causal = team_estimator.causal
        self.consistency_caveat = team_estimator.consistency_caveat

    def kernel(self) -> str | None:
        return self.team_estimator.kernel()

    def estimate(self, scenario: Scenario) -> Estimates:
        team = pair_as_team(scenario)
        est = self.team_estimator.estimate_pair(team)
        nis = None
        if est.nis_sum is not None and est.nis_count is not None:
            nis = np.where(est.nis_count[:, 1] > 0, est.nis_sum[:, 1], np.nan)
        base = team.skipped_counts()
        skipped = {**scenario.skipped_counts(),
                   **{k: v for k, v in est.skipped.items() if k not in base}}  # fmt: skip
        return Estimates(self.name, est.x[:, 1], est.P[:, 1], skipped, nis, est.seconds,
                         est.motion)  # fmt: skip
