"""Monte Carlo over teams: the sweep and the summary per group of agents.

A team's chunks are the pair's (:class:`coopfg.runners.montecarlo.Job` with its team,
:func:`coopfg.runners.montecarlo.run_chunk`): every estimator runs on the same runs of a
chunk (common random numbers), its rows kept per group of agents (each agent, ``anchors``
and ``others``, ``team``: :mod:`coopfg.runners.rows`), and each group is reduced as the
pair is (:class:`coopfg.runners.montecarlo.MonteCarloResult`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from coopfg.config import FilterConfig, ScenarioConfig
from coopfg.runners.chunks import ChunkResult, chunk_indices
from coopfg.runners.montecarlo import BOUNDS, Job, MonteCarloResult, run_chunk, run_jobs
from coopfg.runners.rows import TEAM_GROUP, group_chunk
from coopfg.simulation.team import TeamSpec

#: the groups of several agents (:func:`coopfg.runners.rows.groups`); the rest are agents
AGGREGATES = ("anchors", "others", TEAM_GROUP)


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
        by_group = {g: MonteCarloResult.merge(estimators, [group_chunk(c, g) for c in chunks],
                                              recording, segments)
                    for g in group_names}  # fmt: skip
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
        """:meth:`MonteCarloResult.timings` of the team (one group's: every group shares
        the estimators' seconds), per agent-update over its agents."""
        agents = sum(g not in AGGREGATES for g in self.by_group)
        return next(iter(self.by_group.values())).timings(agents)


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
    jobs = [Job(scenario, filters, seed, idx, tuple(estimators), pcrlb, team)
            for idx in chunk_indices(runs, chunk_size)]  # fmt: skip
    spec = {"kind": "team-compare", "team": team.to_dict(), "scenario": scenario.to_dict(),
            "filters": filters.to_dict(), "seed": seed, "runs": runs, "pcrlb": pcrlb,
            "chunk_size": chunk_size, "estimators": list(estimators)}  # fmt: skip
    chunks = run_jobs(run_chunk, jobs, spec, directory, workers, scheduler, progress)
    return TeamResult.merge(estimators, chunks)
