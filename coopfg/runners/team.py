"""Monte Carlo over teams: the chunks, per-agent and per-group metrics, the summary.

Every team estimator runs on the same runs of a chunk (common random numbers). Metrics are
kept per *group* of agents: each agent by its name, ``anchors`` and ``others`` (the agents
fixed every epoch and the rest, where the team has both) and ``team`` (every agent). A
group's per-run values pool its agents: RMSE = sqrt(mean over its agents and epochs of
||e||^2), ANEES = the mean over its agents and epochs of the position NEES (still 2 under
consistency), so each group's verdict is the one :func:`coopfg.evaluation.metrics.nees_test`
gives on independent per-run values, exactly as for the pair.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from coopfg.config import PATHS, FilterConfig, ScenarioConfig
from coopfg.estimators.base import Estimates
from coopfg.estimators.registry import make_estimator
from coopfg.evaluation.metrics import RunMetrics, nees, pooled_metrics
from coopfg.evaluation.pcrlb import team_pcrlb_traces
from coopfg.runners.chunks import ChunkResult, chunk_indices
from coopfg.runners.montecarlo import (
    BOUNDS,
    EPOCH_SUMS,
    RUN_COLUMNS,
    MonteCarloResult,
    estimate_all,
    kernel_groups,
    run_jobs,
)
from coopfg.simulation.motion import motion_model
from coopfg.simulation.team import TeamScenario, TeamSpec, generate_team

TEAM_GROUP = "team"


@dataclass(frozen=True)
class TeamJob:
    """One chunk of a team sweep."""

    team: TeamSpec
    scenario: ScenarioConfig
    filters: FilterConfig
    seed: int
    run_indices: tuple[int, ...]
    estimators: tuple[str, ...]
    pcrlb: bool = True


def groups(team: TeamScenario) -> dict[str, list[int]]:
    """The groups of agents reported (module docstring), in report order: anchors, others,
    team, then every agent (an agent named like a group is refused by the team's reader)."""
    out = {}
    anchors = [int(a) for a in np.flatnonzero(team.anchors)]
    others = [int(a) for a in np.flatnonzero(~team.anchors)]
    if anchors and others:
        out["anchors"], out["others"] = anchors, others
    out[TEAM_GROUP] = list(range(team.agents))
    out.update({name: [a] for a, name in enumerate(team.names)})
    return out


def agent_errors(est: Estimates, team: TeamScenario) -> dict[str, np.ndarray]:
    """Every agent's position error (R, N, K+1, 2), position and full-state NEES
    (R, N, K+1), computed once per estimator; groups take their agents' slices."""
    model = motion_model(team, est.motion)
    err = np.stack([model.error(est.x[:, a], model.truth(a)) for a in range(team.agents)], 1)
    return {"e_pos": err[..., :2], "nees_pos": nees(err[..., :2], est.P[..., :2, :2]),
            "nees_full": nees(err, est.P)}  # fmt: skip


def group_metrics(est: Estimates, errors: dict, agents: list[int]) -> RunMetrics:
    """Per-run values (R,) and per-epoch sums (K+1,) of one group (module docstring)."""
    nis = {} if est.nis_sum is None else {"nis_sum": est.nis_sum[:, agents],
                                          "nis_count": est.nis_count[:, agents]}  # fmt: skip
    return pooled_metrics(*(errors[k][:, agents] for k in ("e_pos", "nees_pos", "nees_full")),
                          **nis)  # fmt: skip


def evaluate_team(team: TeamScenario, estimators: Sequence[str], filters: FilterConfig,
                  pcrlb: bool = True) -> ChunkResult:  # fmt: skip
    """Every team estimator on the same runs: rows per (estimator, group, run); epoch sums
    keyed 'estimator@group'."""
    # where the truth is random the expectation over it is the mean over this chunk's runs
    bound = (lambda: team_pcrlb_traces(team, motion=filters.motion)) if pcrlb else None
    made = [make_estimator(n, filters) for n in estimators]
    return team_chunk(team, *estimate_all(estimators, made, team, bound))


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


def team_chunk(
    team: TeamScenario,
    estimates: dict[str, Estimates],
    seconds: dict[str, float],
    bounds: tuple[Sequence[np.ndarray], float] | None = None,
) -> ChunkResult:
    """The rows and epoch sums of :func:`evaluate_team` from each estimator's estimates of
    ``team`` and its compute seconds; ``bounds``: the PCRLB traces (filtering, smoothing;
    (R, N, K+1) each) and the seconds they took, or None."""
    frames, sums, skipped = [], {}, {}
    seconds = dict(seconds)
    grp = groups(team)
    state_dim = 4
    for name, est in estimates.items():
        skipped[name] = est.skipped
        state_dim = est.x.shape[-1]
        errors = agent_errors(est, team)
        for g, agents in grp.items():
            m = group_metrics(est, errors, agents)
            frames.append(pd.DataFrame({"estimator": name, "agent": g, "run": team.run_index,
                                        **pool_factors(team, agents),
                                        **{c: getattr(m, c) for c in RUN_COLUMNS}}))  # fmt: skip
            sums[f"{name}@{g}"] = {s: getattr(m, s) for s in EPOCH_SUMS}
    if bounds is not None:
        traces, spent = bounds
        t = spent / len(BOUNDS)
        for name, bound in zip(BOUNDS, traces, strict=True):
            seconds[name], skipped[name] = t, {}
            for g, agents in grp.items():
                b = bound[:, agents].mean(axis=1)  # (R, K+1)
                rows = {c: np.full(team.runs, np.nan) for c in RUN_COLUMNS}
                rows["rmse"] = np.sqrt(b[:, 1:].mean(axis=1))
                frames.append(pd.DataFrame({"estimator": name, "agent": g, "run": team.run_index,
                                            **rows}))  # fmt: skip
                zeros = np.zeros(b.shape[1])
                sums[f"{name}@{g}"] = {s: zeros for s in EPOCH_SUMS} | {"sq_error_sum": b.sum(0)}
    return ChunkResult(pd.concat(frames, ignore_index=True), sums, seconds, skipped, state_dim)


def run_team_chunk(job: TeamJob) -> ChunkResult:
    team = generate_team(job.team, job.scenario, job.seed, job.run_indices)
    return evaluate_team(team, job.estimators, job.filters, job.pcrlb)


def compile_team_kernels(job: TeamJob, names: Sequence[str] | None = None) -> None:
    """:func:`coopfg.runners.montecarlo.compile_chunk_kernels` for a team job: its
    compiled estimators (those in ``names`` if given) on one run of a few epochs of the
    job's own team and scenario."""
    wanted = job.estimators if names is None else names
    names = [n for n in wanted if make_estimator(n, job.filters).compiles()]
    if names:
        scenario = replace(job.scenario, epochs=min(job.scenario.epochs, 5))
        team = generate_team(job.team, scenario, job.seed, job.run_indices[:1])
        evaluate_team(team, names, job.filters, pcrlb=False)


def team_kernel_groups(job: TeamJob) -> list[tuple[str, ...]]:
    """:func:`coopfg.runners.montecarlo.kernel_groups` of a team job's estimators."""
    return kernel_groups(job.estimators, lambda name: make_estimator(name, job.filters))


#: what :func:`coopfg.runners.parallel.map_jobs` compiles ahead for team jobs, in which groups
run_team_chunk.compile_ahead = compile_team_kernels
run_team_chunk.kernel_groups = team_kernel_groups


@dataclass
class TeamResult:
    """A team comparison: one :class:`MonteCarloResult` per group of agents."""

    estimators: tuple[str, ...]
    by_group: dict[str, MonteCarloResult]
    runs: pd.DataFrame

    @classmethod
    def merge(cls, estimators: Sequence[str], chunks: Sequence[ChunkResult],
              recording: bool = False, segments: Sequence[int] = ()) -> TeamResult:  # fmt: skip
        names = [*estimators, *(b for b in BOUNDS if b in chunks[0].seconds)]
        runs = pd.concat([c.runs for c in chunks], ignore_index=True)
        order = {n: i for i, n in enumerate(names)}
        group_names = list(dict.fromkeys(runs["agent"]))
        gorder = {g: i for i, g in enumerate(group_names)}
        runs = runs.sort_values(
            ["estimator", "agent", "run"],
            key=lambda c: c.map(order) if c.name == "estimator"
            else (c.map(gorder) if c.name == "agent" else c),
        ).reset_index(drop=True)  # fmt: skip
        # each group through the pair's own reduction, its rows and sums as the pair's
        by_group = {
            g: MonteCarloResult.merge(estimators, [
                ChunkResult(c.runs[c.runs["agent"] == g].drop(columns="agent"),
                            {n: c.epoch_sums[f"{n}@{g}"] for n in names},
                            c.seconds, c.skipped, c.state_dim)
                for c in chunks
            ], recording, segments)
            for g in group_names
        }  # fmt: skip
        return cls(tuple(names), by_group, runs)

    def summary(self) -> pd.DataFrame:
        """``summary.csv`` of a team: the pair's columns with ``agent`` after ``estimator``,
        one row per (estimator, group); the groups in report order."""
        frames = []
        for g, res in self.by_group.items():
            s = res.summary()
            s.insert(1, "agent", g)
            frames.append(s)
        df = pd.concat(frames, ignore_index=True)
        order = {n: i for i, n in enumerate(self.estimators)}
        return df.sort_values("estimator", key=lambda c: c.map(order), kind="stable").reset_index(
            drop=True
        )

    def timings(self) -> pd.DataFrame:
        return next(iter(self.by_group.values())).timings()


def run_team_monte_carlo(
    team: TeamSpec,
    scenario: ScenarioConfig,
    filters: FilterConfig,
    estimators: Sequence[str],
    runs: int,
    seed: int = 0,
    chunk_size: int = 50,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    pcrlb: bool = True,
    directory: Path | None = None,
) -> TeamResult:
    """Runs 0..runs-1 of ``seed`` of the team through every team estimator, in chunks;
    with ``directory`` the chunks are kept and a repeated call resumes (as for the pair)."""
    if runs < 1:
        raise ValueError("runs must be >= 1")
    jobs = [TeamJob(team, scenario, filters, seed, idx, tuple(estimators), pcrlb)
            for idx in chunk_indices(runs, chunk_size)]  # fmt: skip
    spec = {"kind": "team-compare", "team": team.to_dict(), "scenario": scenario.to_dict(),
            "filters": filters.to_dict(), "seed": seed, "runs": runs, "pcrlb": pcrlb,
            "chunk_size": chunk_size, "estimators": list(estimators)}  # fmt: skip
    chunks = run_jobs(run_team_chunk, jobs, spec, directory, workers, scheduler, progress)
    return TeamResult.merge(estimators, chunks)
