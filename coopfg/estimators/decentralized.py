"""The decentralized filter loop shared by every estimator that runs on each agent alone:
:func:`filter_agents` runs every agent of a team (:mod:`coopfg.estimators.split_schedule`
writes the bookkeeping out), and the pair's A2 is agent 1 of the pair run as a team of two.

For A2, each epoch (DESIGN section 2, the paper's Fig. "Architecture of the proposed method"):

1. predict through the motion model (:mod:`coopfg.simulation.motion`, ``FilterConfig.motion``):
   x = f(x); P = F P F' + Q; Pi = F Pi F' + Q (fresh process noise is independent
   information), Pd = P - Pi;
2. an A2 fix: Joseph-form Kalman update of P *and* Pi with the same gain;
3. otherwise (or also, with ``fuse_range_with_fix``) a usable range: the estimator's
   range update, given A1's broadcast;
4. publish x, P (and the split).

Estimators differ only in the range update (``DecentralizedFilter.range_update``). Between
agents the split is kept as :mod:`coopfg.estimators.split_schedule` writes out, with why
it is sound: what an agent broadcasts as independent (``AgentState.Pi_sent``) and what of its
independent part survives a broadcast a partner may have fused (``AgentState.Pi_kept``,
:func:`unrevealed`), when (:func:`~coopfg.estimators.split_schedule.split_schedule`, from
what each agent can know) and what of a fusion stays its own (:meth:`Broadcast.kept`).
The compiled kernel takes the same schedule, computed once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.engine import AGENTS_KERNEL, compiled_agents, use_kernel
from coopfg.estimators.fusion import Fused, inv_small, joseph, kf_update, symmetrize
from coopfg.estimators.gate import nis_threshold, rejected_entry, without_rejected
from coopfg.estimators.messages import sent_broadcasts, symmetric
from coopfg.estimators.ranging import range_and_direction
from coopfg.estimators.split_schedule import split_schedule
from coopfg.simulation.motion import MotionModel, motion_model, position_map
from coopfg.simulation.team import TeamScenario


@dataclass
class AgentState:
    """An agent's estimate and the split of its covariance, P = Pd + Pi, batched.

    In the agents' loop (:func:`filter_agents`) also the split's bookkeeping
    (:mod:`coopfg.estimators.split_schedule`): ``Pi_sent``, the independent part the agent
    broadcasts, and, during an epoch's fusions, ``Pi_kept``, the part of Pi that stays
    independent after them. None where not tracked.
    """

    x: np.ndarray
    P: np.ndarray
    Pi: np.ndarray
    Pi_sent: np.ndarray | None = None
    Pi_kept: np.ndarray | None = None

    @property
    def Pd(self) -> np.ndarray:
        return self.P - self.Pi

    def take(self, m: np.ndarray) -> AgentState:
        def rows(A):
            return None if A is None else A[m]

        return AgentState(self.x[m], self.P[m], self.Pi[m], rows(self.Pi_sent), rows(self.Pi_kept))

    def put(self, m: np.ndarray, other: AgentState) -> None:
        self.x[m], self.P[m], self.Pi[m] = other.x, other.P, other.Pi
        for mine, theirs in ((self.Pi_sent, other.Pi_sent), (self.Pi_kept, other.Pi_kept)):
            if mine is not None:
                mine[m] = theirs

    def fused(self, fused: Fused, H: np.ndarray, R_kept: np.ndarray) -> AgentState:
        """The state after a fusion: x, P and Pi as SCI gave them (``fused``, whose gain K
        observes through H), the bookkeeping carried by the same gain,
        (I - K H) A (I - K H)' + K R_kept K' for A = Pi_sent, Pi_kept, where R_kept is the
        part of the observation's independent noise that stays the receiver's own
        (:meth:`Broadcast.kept`)."""

        def carry(A):
            return None if A is None else joseph(A, fused.K, H, R_kept)

        return AgentState(fused.x, fused.P, fused.Pi, carry(self.Pi_sent), carry(self.Pi_kept))


@dataclass
class Broadcast:
    """What a partner sends and the range both measure, for the runs being updated."""

    p1: np.ndarray  # (B, 2) the partner's position estimate
    P1: np.ndarray  # (B, 2, 2) its covariance
    r: np.ndarray  # (B,) the range
    var_r: np.ndarray  # (B,) the range variance the filter is told
    #: (B, 2, 2) the part of P1 independent of the receiver's estimate (the partner's
    #: ``Pi_sent``); None: all of P1
    P1_independent: np.ndarray | None = None
    #: what of the observation's independent part stays the receiver's own after this
    #: epoch (:mod:`coopfg.estimators.split_schedule`): 'range', the range noise (a range
    #: the partner does not fuse); 'none' (a mutual range, which the partner fuses too);
    #: 'all', all of it (``FilterConfig.split_rule`` 'legacy', and outside the agents' loop)
    keep: str = "all"

    @property
    def P1i(self) -> np.ndarray:
        return self.P1 if self.P1_independent is None else self.P1_independent

    def kept(self, Ri: np.ndarray) -> np.ndarray:
        """The part of an observation's independent noise Ri (B, m, m) that stays the
        receiver's own (``keep``): Ri, none of it, or its range noise, min(Ri, var_r)
        (for a scalar Ri; a zero Ri stays zero)."""
        if self.keep == "all":
            return Ri
        if self.keep == "range":
            return np.minimum(Ri, self.var_r[:, None, None])
        return np.zeros_like(Ri)


def predict(st: AgentState, x_pred: np.ndarray, F: np.ndarray, Q: np.ndarray) -> AgentState:
    """x = f(x) (given); P = F P F' + Q; Pi = F Pi F' + Q (fresh process noise is
    independent)."""
    Ft = np.swapaxes(F, -1, -2)

    def step(A):
        return None if A is None else F @ A @ Ft + Q

    return AgentState(x_pred, step(st.P), step(st.Pi), step(st.Pi_sent), step(st.Pi_kept))


def fix_update(st: AgentState, z: np.ndarray, R: np.ndarray) -> AgentState:
    """Joseph-form position-fix update of P and, with the same gain, of Pi.

    The fix is independent of everything A2 has fused, so its gain is the Kalman gain of
    the total P; the dependent part only shrinks, Pd <- (I - K H) Pd (I - K H)'.
    (The paper prints P_iE inside the update of P_E; a typo, DESIGN section 2.)
    """
    H = position_map(st.x.shape[-1])
    x, P, G = kf_update(st.x, st.P, z, R, H)

    def fix(A):
        return None if A is None else joseph(A, G, H, R)

    return AgentState(x, P, fix(st.Pi), fix(st.Pi_sent), fix(st.Pi_kept))


class DecentralizedFilter(Estimator):
    """Every agent's own filter with a pluggable range update, ``range_update`` (a *range
    rule*: it fuses one range with the partner's broadcast); ``uses_ranges`` False is each
    agent alone. The steps and the split's bookkeeping: :mod:`coopfg.estimators.split_schedule`."""

    #: the compiled engine's form of ``range_update`` (:mod:`coopfg.estimators.engine`:
    #: 'sci', 'ci', 'ut-kf', 'ekf', 'sci-radial', 'dci', 'ici'); None: the numpy loop
    #: only. An estimator without ranges always has one. It stands for the class whose own
    #: body names it (or says ``uses_ranges = False``): a subclass inherits the methods,
    #: never the kernel, so whatever it changes (a method, ``split``, ``motion``) runs; one
    #: that computes exactly what a kernel does may name it again in its own body.
    kernel_rule: ClassVar[str | None] = None
    #: whether ``range_update`` reads the partner's independent part (``Broadcast.P1i``),
    #: which its broadcast then carries: what it costs in numbers sent
    #: (:meth:`broadcast_size`)
    reads_independent_part: ClassVar[bool] = False

    def kernel_weight(self) -> float:
        """The compiled rule's one parameter (``dci``'s own CI weight; 0 for the others)."""
        return 0.0

    def broadcast_size(self) -> int:
        """The numbers of one broadcast: the position (2) and its covariance (3), and the
        covariance's independent part (3) where ``range_update`` reads it."""
        return (2 + symmetric(2)) + (symmetric(2) if self.reads_independent_part else 0)

    def range_update(self, state: AgentState, msg: Broadcast) -> AgentState:
        """Fuse one range into an agent's state (the runs of ``msg``)."""
        raise NotImplementedError

    def estimate(self, team: TeamScenario) -> Estimates:
        """Every agent's estimates, through the one agents' loop :meth:`run_agents`."""
        return self._estimates(team, None)

    def estimate_pair(self, team: TeamScenario) -> Estimates:
        """A2's: every agent is filtered where ranges need the partners' broadcasts; A2
        alone where the rule fuses none."""
        if not self.estimate_is_own(DecentralizedFilter):
            return super().estimate_pair(team)
        return self._estimates(team, [1])

    def _estimates(self, team: TeamScenario, agents: list[int] | None) -> Estimates:
        fc = self.filter_config
        model = self.motion(team)
        xs, Ps, nis_sum, nis_count, rejected = self.run_agents(team, model, agents)
        skipped = team.skipped_counts()
        if not self.uses_ranges:
            skipped.pop("ranges")
            nis_sum = nis_count = None
        else:
            skipped.update(rejected_entry(nis_threshold(fc.range_gate), rejected.sum()))
        sent = (sent_broadcasts(team, self.broadcast_size()) if self.uses_ranges
                else np.zeros((team.runs, team.agents)))  # fmt: skip
        return Estimates(self.name, xs, Ps, skipped, nis_sum, nis_count, motion=model.name,
                         sent=sent)  # fmt: skip

    def kernel(self) -> str | None:
        """The agents' kernel where a compiled form of the range rule exists (or there are
        no ranges) and ``FilterConfig.engine`` allows it."""
        has_kernel = (self.kernel_rule is not None or not self.uses_ranges) and \
            self._kernel_is_own()  # fmt: skip
        return AGENTS_KERNEL if has_kernel and use_kernel(self.filter_config.engine) else None

    def _kernel_is_own(self) -> bool:
        """Whether the compiled rule is this class's (``kernel_rule``): its own body names
        it, or says it fuses no range. A user's subclass of ``NaiveEKFFilter`` with its own
        range noise, of ``UTSCIFilter`` with ``split = False`` or its own ``motion`` runs
        what it wrote, never the inherited kernel."""
        own = type(self).__dict__
        return "kernel_rule" in own or own.get("uses_ranges", True) is False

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
            return compiled_agents(team, model, self.kernel_rule if rule else None, fc, agents,
                                   self.kernel_weight())  # fmt: skip
        return filter_agents(team, model, rule, fc.fuse_range_with_fix, agents,
                             nis_threshold(fc.range_gate), fc.split_rule)  # fmt: skip

    def motion(self, scenario) -> MotionModel:
        """The motion model the configuration chooses, bound to ``scenario``."""
        return motion_model(scenario, self.filter_config.motion)


def filter_agents(team: TeamScenario, model: MotionModel, rule, fuse_range_with_fix: bool,
                  agents: list[int] | None = None, gate: float = math.inf,
                  split_rule: str = "private"):  # fmt: skip
    """Every agent's decentralized filter over the runs of ``team`` (the steps and the
    split's bookkeeping are in :mod:`coopfg.estimators.split_schedule`); ``rule.range_update(state,
    msg)`` fuses one range with the partner's broadcast (None: no ranges, every agent
    alone). ``agents`` names the only agents returned (e.g. the pair's A2); without ranges,
    also the only ones filtered (A2 alone). A range whose NIS against the agent's
    prediction exceeds ``gate`` is rejected (:mod:`coopfg.estimators.gate`).
    ``split_rule`` ('private' or 'legacy', ``FilterConfig.split_rule``): the bookkeeping
    of :func:`~coopfg.estimators.split_schedule.split_schedule`.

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
        sent = P0.copy() if rule is not None else None
        states.append(AgentState(x0.copy(), P0.copy(), P0.copy(), sent))
    if rule is not None:
        reset_kept, reset_sent, keep = split_schedule(team, fuse_range_with_fix, split_rule)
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
            sent = [(s.x[:, :2].copy(), s.P[:, :2, :2].copy(), s.Pi_sent[:, :2, :2].copy())
                    for s in states]  # fmt: skip
            for a, s in enumerate(states):  # what stays independent after this epoch
                s.Pi_kept = np.where(reset_kept[:, a, k, None, None], unrevealed(s.Pi), s.Pi)
                s.Pi_sent = np.where(reset_sent[:, a, k, None, None], unrevealed(s.Pi_sent),
                                     s.Pi_sent)  # fmt: skip
            for a in range(N):
                for e, j in partners[a]:
                    g = range_ok[:, e, k] & team.delivered[:, a, j, k]
                    if not fuse_range_with_fix:
                        g &= ~fix_ok[:, a, k]
                    if not g.any():
                        continue
                    p, P, Pi = sent[j]
                    msg = Broadcast(p[g], P[g], team.ranges[g, e, k], var_r[g, e], Pi[g], keep[e])
                    prior = states[a].take(g)
                    nis = range_nis(prior, msg)
                    passed = nis <= gate
                    if not passed.all():
                        rejected[g, a] += ~passed
                        g = without_rejected(g, passed)
                        if not g.any():
                            continue
                        prior, nis = prior.take(passed), nis[passed]
                        msg = Broadcast(p[g], P[g], team.ranges[g, e, k], var_r[g, e], Pi[g],
                                        keep[e])  # fmt: skip
                    nis_sum[g, a, k] += nis
                    nis_count[g, a, k] += 1
                    states[a].put(g, rule.range_update(prior, msg))
            for s in states:
                s.Pi, s.Pi_kept = s.Pi_kept, None
        for i in range(N):
            xs[:, i, k], Ps[:, i, k] = states[i].x, states[i].P
    if ids == returned:
        return xs, Ps, nis_sum, nis_count, rejected
    m = [ids.index(a) for a in returned]
    return xs[:, m], Ps[:, m], nis_sum[:, m], nis_count[:, m], rejected[:, m]


def unrevealed(Pi: np.ndarray) -> np.ndarray:
    """The part of an independent part Pi (B, n, n) that a broadcast of the position does
    not reveal: the covariance of what of the error is uncorrelated with its position,
    zero but for the other states' block Pi_vv - Pi_vp Pi_pp^-1 Pi_pv (the velocity, or
    the heading, given the position); 0 where Pi_pp is singular."""
    S, C = Pi[:, :2, :2], Pi[:, :2, 2:]
    det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
    ok = det > 0.0
    out = np.zeros_like(Pi)
    with np.errstate(divide="ignore", invalid="ignore"):
        rest = Pi[:, 2:, 2:] - np.swapaxes(C, -1, -2) @ inv_small(S) @ C
    out[:, 2:, 2:] = np.where(ok[:, None, None], symmetrize(rest), 0.0)
    return out


def range_nis(prior: AgentState, msg: Broadcast) -> np.ndarray:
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
