"""A chunk's rows: every estimator's estimates of one batch of runs turned into per-run rows
and per-epoch sums, for any team, the pair included.

Metrics are kept per *group* of agents: each agent by its name, ``anchors`` and ``others``
(the agents fixed every epoch and the rest, where the team has both) and ``team`` (every
agent); the pair reports its one group, A2 (:data:`A2_GROUP`, agent 1), as the paper does.
A group's per-run values pool its agents: RMSE = sqrt(mean over its agents and epochs of
||e||^2), ANEES = the mean over its agents and epochs of the position NEES (still 2 under
consistency), so each group's verdict is the one :func:`coopfg.evaluation.metrics.nees_test`
gives on independent per-run values. Every estimator of a chunk runs on the same runs
(common random numbers).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from coopfg.config import PATHS, FilterConfig
from coopfg.estimators.base import Estimates
from coopfg.estimators.messages import per_agent_epoch
from coopfg.estimators.registry import BOUNDS, make_estimator, make_pair_estimator
from coopfg.evaluation.metrics import RunMetrics, nees, pooled_metrics
from coopfg.runners.chunks import ChunkResult
from coopfg.simulation.motion import motion_model
from coopfg.simulation.team import TeamScenario

#: the group of every agent of a team
TEAM_GROUP = "team"
#: the pair's one group: A2, its agent 1 (what the paper reports)
A2_GROUP = "A2"
PAIR_GROUPS = {A2_GROUP: [1]}

#: per-run values of a group, a ``runs.csv`` column each
RUN_COLUMNS = [
    "rmse",
    "mean_error",
    "median_error",
    "max_error",
    "anees_pos_run",
    "anees_full_run",
    "nis_run",
]
#: per run, the numbers the estimator's messages carried per agent and epoch over the whole
#: team, whichever group the row is (:mod:`coopfg.estimators.messages`); NaN: not said
SENT_COLUMN = "numbers_sent"
#: per-epoch sums over runs of a group
EPOCH_SUMS = ["nees_pos_sum", "nees_full_sum", "sq_error_sum", "nis_sum", "nis_count"]


def groups(team: TeamScenario) -> dict[str, list[int]]:
    """The groups of agents a team reports (module docstring), in report order: anchors,
    others, team, then every agent (an agent named like a group is refused by the team's
    reader)."""
    out = {}
    anchors = [int(a) for a in np.flatnonzero(team.anchors)]
    others = [int(a) for a in np.flatnonzero(~team.anchors)]
    if anchors and others:
        out["anchors"], out["others"] = anchors, others
    out[TEAM_GROUP] = list(range(team.agents))
    out.update({name: [a] for a, name in enumerate(team.names)})
    return out


def agent_errors(est: Estimates, team: TeamScenario,
                 agents: Sequence[int] | None = None) -> dict[str, np.ndarray]:  # fmt: skip
    """The position error (R, G, K+1, 2), position and full-state NEES (R, G, K+1) of
    ``agents`` (None: every agent of the team), whose estimates are ``est``'s rows in that
    order; computed once per estimator, groups take their agents' slices."""
    agents = list(range(team.agents)) if agents is None else list(agents)
    if est.agents != len(agents):
        raise ValueError(f"{est.name}: estimates of {est.agents} agents, {len(agents)} evaluated")
    model = motion_model(team, est.motion)
    err = np.stack([model.error(est.x[:, i], model.truth(a)) for i, a in enumerate(agents)], 1)
    return {"e_pos": err[..., :2], "nees_pos": nees(err[..., :2], est.P[..., :2, :2]),
            "nees_full": nees(err, est.P)}  # fmt: skip


def group_metrics(est: Estimates, errors: dict, rows: list[int]) -> RunMetrics:
    """Per-run values (R,) and per-epoch sums (K+1,) of one group (module docstring): the
    estimates' and the errors' rows ``rows``."""
    nis = {} if est.nis_sum is None else {"nis_sum": est.nis_sum[:, rows],
                                          "nis_count": est.nis_count[:, rows]}  # fmt: skip
    return pooled_metrics(*(errors[k][:, rows] for k in ("e_pos", "nees_pos", "nees_full")),
                          **nis)  # fmt: skip


def pool_factors(team: TeamScenario, agents: list[int]) -> dict[str, np.ndarray]:
    """The paper's pool factors of a group's rows (:attr:`TeamScenario.POOL_FIELDS`): the
    run's range-noise factor, and an agent's own factors where the group is one agent (the
    paper's tables bin those rows); none without the pool."""
    if team.z_range is None:
        return {}
    out = {"z_range": team.z_range}
    if len(agents) == 1:
        (a,) = agents
        names = np.asarray([*PATHS, ""])  # -1: none of the paths
        out |= {"z_pos": team.z_pos[:, a], "z_vel": team.z_vel[:, a],
                "pos_offset": team.pos_offset[:, a], "path": names[team.path[:, a]]}  # fmt: skip
    return out


def chunk_rows(
    team: TeamScenario,
    estimates: Mapping[str, Estimates],
    seconds: Mapping[str, float],
    bounds: tuple[Sequence[np.ndarray], float] | None = None,
    report: Mapping[str, list[int]] | None = None,
) -> ChunkResult:
    """Rows per (estimator, group, run) and epoch sums keyed 'estimator@group' of each
    estimator's estimates of ``team`` and its compute seconds; ``bounds``: the PCRLB traces
    (filtering, smoothing; (R, N, K+1) each) and the seconds they took, or None. Every row,
    the bounds' included, carries its group's pool factors (:func:`pool_factors`).
    ``report``: the groups (None: :func:`groups`); each estimator's estimates hold the
    agents of the groups, in increasing order (every agent, or the pair's A2 alone)."""
    grp = dict(groups(team) if report is None else report)
    agents = sorted({a for g in grp.values() for a in g})
    row = {a: i for i, a in enumerate(agents)}
    frames, sums, skipped = [], {}, {}
    seconds = dict(seconds)
    state_dim = 4
    for name, est in estimates.items():
        skipped[name] = est.skipped
        state_dim = est.x.shape[-1]
        errors = agent_errors(est, team, agents)
        sent = per_agent_epoch(est.sent, team.epochs, team.runs)
        for g, members in grp.items():
            m = group_metrics(est, errors, [row[a] for a in members])
            frames.append(pd.DataFrame({"estimator": name, "agent": g, "run": team.run_index,
                                        **pool_factors(team, members),
                                        **{c: getattr(m, c) for c in RUN_COLUMNS},
                                        SENT_COLUMN: sent}))  # fmt: skip
            sums[f"{name}@{g}"] = {s: getattr(m, s) for s in EPOCH_SUMS}
    if bounds is not None:
        traces, spent = bounds
        t = spent / len(BOUNDS)
        for name, bound in zip(BOUNDS, traces, strict=True):
            seconds[name], skipped[name] = t, {}
            for g, members in grp.items():
                b = bound[:, members].mean(axis=1)  # (R, K+1)
                rows = {c: np.full(team.runs, np.nan) for c in RUN_COLUMNS}
                rows["rmse"] = np.sqrt(b[:, 1:].mean(axis=1))
                frames.append(pd.DataFrame({"estimator": name, "agent": g, "run": team.run_index,
                                            **pool_factors(team, members), **rows}))  # fmt: skip
                zeros = np.zeros(b.shape[1])
                sums[f"{name}@{g}"] = {s: zeros for s in EPOCH_SUMS} | {"sq_error_sum": b.sum(0)}
    return ChunkResult(pd.concat(frames, ignore_index=True), sums, seconds, skipped, state_dim)


def group_chunk(chunk: ChunkResult, group: str) -> ChunkResult:
    """One group's rows and sums of ``chunk`` as a chunk of their own (no ``agent`` column,
    the sums keyed by estimator): what the pair's and each group's reduction read."""
    runs = chunk.runs[chunk.runs["agent"] == group].drop(columns="agent")
    suffix = f"@{group}"
    sums = {k[: -len(suffix)]: v for k, v in chunk.epoch_sums.items() if k.endswith(suffix)}
    return ChunkResult(runs.reset_index(drop=True), sums, chunk.seconds, chunk.skipped,
                       chunk.state_dim)  # fmt: skip


def pair_rows(
    pair: TeamScenario,
    estimates: Mapping[str, Estimates],
    seconds: Mapping[str, float],
    bounds: tuple[Sequence[np.ndarray], float] | None = None,
) -> ChunkResult:
    """:func:`chunk_rows` of the pair's one group, A2 (each estimator's estimates A2's
    alone, ``PairView.estimate_a2``), as the pair's chunk (:func:`group_chunk`)."""
    return group_chunk(chunk_rows(pair, estimates, seconds, bounds, PAIR_GROUPS), A2_GROUP)


def evaluation_of(runs: TeamScenario, names: Sequence[str],
                  filters: FilterConfig) -> tuple[list, str, Callable]:  # fmt: skip
    """How ``runs`` are evaluated: the estimators ``names`` made for them, the method that
    estimates (for :func:`estimate_compiled_last`) and the rows of their estimates. On the
    paper's pair (``runs.pair``) each estimator's pair view, its ``estimate_a2`` and
    :func:`pair_rows` (A2, as the paper reports); on a team the estimator itself, its
    ``estimate`` and :func:`chunk_rows` (every group)."""
    if runs.pair:
        return [make_pair_estimator(n, filters) for n in names], "estimate_a2", pair_rows
    return [make_estimator(n, filters) for n in names], "estimate", chunk_rows


def estimate_compiled_last(estimators: Sequence, data,
                           method: str = "estimate") -> list[tuple[object, float]]:  # fmt: skip
    """Each estimator's estimates of ``data`` (its ``method``: ``estimate``, or a pair view's
    ``estimate_a2``) and their wall time, in the order given, computed with the estimators
    that compile kernels (``compiles()``) last: while a process waits for another to compile
    them (or compiles them itself), the others' work is already done."""
    done = {}
    for i in sorted(range(len(estimators)), key=lambda i: estimators[i].compiles()):
        _warm_up(estimators[i], data, method)
        t0 = time.perf_counter()
        done[i] = (getattr(estimators[i], method)(data), time.perf_counter() - t0)
    return [done[i] for i in range(len(estimators))]


#: the kernels this process has run once, outside any timing (:func:`_warm_up`)
_WARM: set[str] = set()


def _warm_up(estimator, data, method: str) -> None:
    """A compiled estimator's kernel loaded (from numba's cache, or compiled) before it is
    timed, by one run of the data, once per process and kernel: the seconds of
    ``timings.csv`` are then its compute alone (loading a kernel costs ~0.8 s, which made
    the first estimator of a short comparison look 200 times slower per update). The
    whole run, not a slice of its epochs: a slice's arrays are views, for which numba
    loads another specialization than the one the timed call needs."""
    kernel = estimator.kernel() if estimator.compiles() else None
    if kernel is None or kernel in _WARM:
        return
    getattr(estimator, method)(data.subset([0]))
    _WARM.add(kernel)


def estimate_all(names: Sequence[str], made: Sequence, data, bound=None,
                 method: str = "estimate") -> tuple:  # fmt: skip
    """Each estimator's estimates of ``data`` by name (:func:`estimate_compiled_last`), its
    compute seconds (its own count, else the wall time) and, where ``bound`` (a function of
    nothing) is given, the PCRLB traces it returns with their seconds, else None: the
    arguments after the data of :func:`chunk_rows` and :func:`pair_rows`."""
    done = estimate_compiled_last(made, data, method)
    estimates = {name: est for name, (est, _) in zip(names, done, strict=True)}
    seconds = {name: est.seconds if est.seconds is not None else wall
               for name, (est, wall) in zip(names, done, strict=True)}  # fmt: skip
    if bound is None:
        return estimates, seconds, None
    t0 = time.perf_counter()
    traces = bound()
    return estimates, seconds, (traces, time.perf_counter() - t0)
