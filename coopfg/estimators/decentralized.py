"""The decentralized filter loop shared by every estimator that runs on each agent alone:
:func:`filter_agents` runs every agent of a team (:mod:`coopfg.estimators.team` writes the
bookkeeping out), and the pair's A2 is agent 1 of the pair run as a team of two.

For A2, each epoch (DESIGN section 2, the paper's Fig. "Architecture of the proposed method"):

1. predict through the motion model (:mod:`coopfg.simulation.motion`, ``FilterConfig.motion``):
   x = f(x); P = F P F' + Q; Pi = F Pi F' + Q (fresh process noise is independent
   information), Pd = P - Pi;
2. an A2 fix: Joseph-form Kalman update of P *and* Pi with the same gain;
3. otherwise (or also, with ``fuse_range_with_fix``) a usable range: the estimator's
   range update, given A1's broadcast;
4. publish x, P (and the split).

Estimators differ only in the range update, a :class:`RangeUpdate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.engine import AGENTS_KERNEL, compiled_agents, use_kernel
from coopfg.estimators.fusion import joseph, kf_update
from coopfg.estimators.gate import nis_threshold, rejected_entry, without_rejected
from coopfg.estimators.ranging import range_and_direction
from coopfg.simulation.motion import MotionModel, motion_model, position_map
from coopfg.simulation.scenario import Scenario
from coopfg.simulation.team import TeamScenario, pair_as_team


@dataclass
class A2State:
    """A2's estimate and the split of its covariance, P = Pd + Pi, batched."""

    x: np.ndarray
    P: np.ndarray
    Pi: np.ndarray

    @property
    def Pd(self) -> np.ndarray:
        return self.P - self.Pi

    def take(self, m: np.ndarray) -> A2State:
        return A2State(self.x[m], self.P[m], self.Pi[m])

    def put(self, m: np.ndarray, other: A2State) -> None:
        self.x[m], self.P[m], self.Pi[m] = other.x, other.P, other.Pi


@dataclass
class Broadcast:
    """What A1 sends and the range both measure, for the runs being updated."""

    p1: np.ndarray  # (B, 2) A1's position estimate
    P1: np.ndarray  # (B, 2, 2) its covariance
    r: np.ndarray  # (B,) the range
    var_r: np.ndarray  # (B,) the range variance the filter is told
    #: (B, 2, 2) the part of P1 independent of the receiver's estimate; None: all of P1
    #: (the pair: A1 fuses only its own fixes, never anything from A2)
    P1_independent: np.ndarray | None = None

    @property
    def P1i(self) -> np.ndarray:
        return self.P1 if self.P1_independent is None else self.P1_independent


def predict(st: A2State, x_pred: np.ndarray, F: np.ndarray, Q: np.ndarray) -> A2State:
    """x = f(x) (given); P = F P F' + Q; Pi = F Pi F' + Q (fresh process noise is
    independent)."""
    Ft = np.swapaxes(F, -1, -2)
    return A2State(x_pred, F @ st.P @ Ft + Q, F @ st.Pi @ Ft + Q)


def fix_update(st: A2State, z: np.ndarray, R: np.ndarray) -> A2State:
    """Joseph-form position-fix update of P and, with the same gain, of Pi.

    The fix is independent of everything A2 has fused, so its gain is the Kalman gain of
    the total P; the dependent part only shrinks, Pd <- (I - K H) Pd (I - K H)'.
    (The paper prints P_iE inside the update of P_E; a typo, DESIGN section 2.)
    """
    H = position_map(st.x.shape[-1])
    x, P, G = kf_update(st.x, st.P, z, R, H)
    return A2State(x, P, joseph(st.Pi, G, H, R))


class DecentralizedFilter(Estimator):
    """A2's filter with a pluggable range update; ``range_update`` None is A2 alone."""

    uses_ranges: bool = True
    #: the compiled engine's form of ``range_update`` (:mod:`coopfg.estimators.engine`:
    #: 'sci', 'ci', 'ut-kf', 'ekf', 'sci-radial'); None: the numpy loop only. An estimator
    #: without ranges always has one.
    kernel_rule: ClassVar[str | None] = None

    def range_update(self, state: A2State, msg: Broadcast) -> A2State:
        """Fuse one range into A2's state (the runs of ``msg``)."""
        raise NotImplementedError

    def estimate(self, scenario: Scenario) -> Estimates:
        """A2's estimates: the pair run as the team of two it is (A1 anchored, one one-way
        link from A2), through the one agents' loop :meth:`run_agents`."""
        team = pair_as_team(scenario)
        model = self.motion(team)
        skipped = scenario.skipped_counts()
        # A2's rows; A1 is filtered too where ranges need its broadcasts
        xs, Ps, nis_sum, nis_count, rejected = self.run_agents(team, model, agents=[1])
        if not self.uses_ranges:  # A2 alone
            skipped.pop("ranges")
            skipped.pop("fix1")
            return Estimates(self.name, xs[:, 0], Ps[:, 0], skipped, None, motion=model.name)
        gate = nis_threshold(self.filter_config.range_gate)
        skipped.update(rejected_entry(gate, rejected[:, 0].sum()))
        nis = np.where(nis_count[:, 0] > 0, nis_sum[:, 0], np.nan)
        return Estimates(self.name, xs[:, 0], Ps[:, 0], skipped, nis, motion=model.name)

    def kernel(self) -> str | None:
        """The agents' kernel where a compiled form of the range rule exists (or there are
        no ranges) and ``FilterConfig.engine`` allows it."""
        has_kernel = self.kernel_rule is not None or not self.uses_ranges
        return AGENTS_KERNEL if has_kernel and use_kernel(self.filter_config.engine) else None

    def run_agents(self, team: TeamScenario, model: MotionModel,
                   agents: list[int] | None = None):  # fmt: skip
        """Every agent of ``team`` filtered with this estimator's range rule, ``agents``
        the only ones returned (and, without ranges, filtered): :func:`filter_agents`'s
        results, from the compiled engine
        where the rule has a compiled form and ``FilterConfig.engine`` allows it (tested
        equal), else from :func:`filter_agents` itself."""
        fc = self.filter_config
        rule = self if self.uses_ranges else None
        if self.compiles():
            return compiled_agents(team, model, self.kernel_rule if rule else None, fc, agents)
        return filter_agents(team, model, rule, fc.fuse_range_with_fix, agents,
                             nis_threshold(fc.range_gate))  # fmt: skip

    def motion(self, scenario) -> MotionModel:
        """The motion model the configuration chooses, bound to ``scenario``."""
        return motion_model(scenario, self.filter_config.motion)


def filter_agents(team: TeamScenario, model: MotionModel, rule, fuse_range_with_fix: bool,
                  agents: list[int] | None = None, gate: float = math.inf):  # fmt: skip
    """Every agent's decentralized filter over the runs of ``team`` (the steps are in
    :mod:`coopfg.estimators.team`); ``rule.range_update(state, msg)`` fuses one range with
    the partner's broadcast (None: no ranges, every agent alone). ``agents`` names the only
    agents returned (e.g. the pair's A2); without ranges, also the only ones filtered (A2
    alone). A range whose NIS against the agent's prediction exceeds ``gate`` is rejected
    (:mod:`coopfg.estimators.gate`).

    Returns x (R, M, K+1, n), P (R, M, K+1, n, n), per agent and epoch the sum of the NIS
    of the ranges it fused and their number (R, M, K+1), and per run and agent the ranges
    the gate rejected (R, M); M the agents returned.
    """
    returned = list(range(team.agents)) if agents is None else list(agents)
    # with ranges every agent is filtered, since every broadcast is needed
    ids = list(range(team.agents)) if rule is not None else returned
    R, N, K, n = team.runs, len(ids), team.epochs, model.dim
    fix_ok, range_ok = team.usable_fix(), team.usable_ranges()
    R_fix = (team.model_fix_std**2)[..., None, None] * np.eye(2)  # (R, N, 2, 2)
    var_r = team.model_range_std**2  # (R, E)
    partners = [team.partners(a) for a in ids]
    states = []
    for a in ids:
        x0, P0 = model.initial(a)
        states.append(A2State(x0.copy(), P0.copy(), P0.copy()))
    xs = np.empty((R, N, K + 1, n))
    Ps = np.empty((R, N, K + 1, n, n))
    nis_sum = np.zeros((R, N, K + 1))
    nis_count = np.zeros((R, N, K + 1), dtype=np.int64)
    rejected = np.zeros((R, N), dtype=np.int64)
    for i in range(N):
        xs[:, i, 0], Ps[:, i, 0] = states[i].x, states[i].P
    for k in range(1, K + 1):
        for i, a in enumerate(ids):
            st = predict(states[i], *model.transition(states[i].x, k, a))
            f = fix_ok[:, a, k]
            if f.any():
                st.put(f, fix_update(st.take(f), team.fix[f, a, k], R_fix[f, a]))
            states[i] = st
        if rule is not None:  # every agent is filtered: i == a
            sent = [(s.x[:, :2].copy(), s.P[:, :2, :2].copy(), s.Pi[:, :2, :2].copy())
                    for s in states]  # fmt: skip
            for a in range(N):
                for e, j in partners[a]:
                    g = range_ok[:, e, k] & team.delivered[:, a, j, k]
                    if not fuse_range_with_fix:
                        g &= ~fix_ok[:, a, k]
                    if not g.any():
                        continue
                    p, P, Pi = sent[j]
                    msg = Broadcast(p[g], P[g], team.ranges[g, e, k], var_r[g, e], Pi[g])
                    prior = states[a].take(g)
                    nis = range_nis(prior, msg)
                    passed = nis <= gate
                    if not passed.all():
                        rejected[g, a] += ~passed
                        g = without_rejected(g, passed)
                        if not g.any():
                            continue
                        prior, nis = prior.take(passed), nis[passed]
                        msg = Broadcast(p[g], P[g], team.ranges[g, e, k], var_r[g, e], Pi[g])
                    nis_sum[g, a, k] += nis
                    nis_count[g, a, k] += 1
                    states[a].put(g, rule.range_update(prior, msg))
        for i in range(N):
            xs[:, i, k], Ps[:, i, k] = states[i].x, states[i].P
    if ids == returned:
        return xs, Ps, nis_sum, nis_count, rejected
    m = [ids.index(a) for a in returned]
    return xs[:, m], Ps[:, m], nis_sum[:, m], nis_count[:, m], rejected[:, m]


def range_nis(prior: A2State, msg: Broadcast) -> np.ndarray:
    """NIS of the range against the predicted positions, linearised (1 degree of freedom):

    nu = r - ||p2 - p1||,  S = h P2 h' + h P1 h' + var_r,  h = (p2 - p1)' / ||p2 - p1||.
    It tests the predicted covariance whatever the estimator does with the range.
    """
    d, h = range_and_direction(msg.p1, prior.x[:, :2])
    S = (
        np.einsum("bi,bij,bj->b", h, prior.P[:, :2, :2], h)
        + np.einsum("bi,bij,bj->b", h, msg.P1, h)
        + msg.var_r
    )
    return (msg.r - d) ** 2 / S
