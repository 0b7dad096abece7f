"""Monte Carlo over runs: chunks of run indices are independent tasks.

Every estimator sees the same runs of a chunk (common random numbers): the scenario is
generated once per chunk and handed to each estimator in turn. Results are reduced in
chunk order, so they do not depend on the number of workers or on completion order.

Execution: in this process (``workers=1``), in local processes (``workers>1``), or on a
running ``dask.distributed`` scheduler (``scheduler="tcp://host:port"``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from coopfg.config import FilterConfig, ScenarioConfig
from coopfg.estimators.registry import BOUNDS, make_estimator
from coopfg.evaluation.metrics import (
    consistency,
    mean_ci,
    paired_ratio_ci,
    paired_ratio_in_time,
    pooled_rmse_ci,
)
from coopfg.evaluation.pcrlb import team_pcrlb_traces
from coopfg.evaluation.time_blocks import time_blocks
from coopfg.runners.chunks import ChunkResult, chunk_indices
from coopfg.runners.parallel import map_jobs
from coopfg.runners.rows import EPOCH_SUMS, SENT_COLUMN, estimate_all, evaluation_of
from coopfg.simulation.pair import generate
from coopfg.simulation.team import TeamScenario, TeamSpec, generate_team

#: Rows that carry the posterior Cramer-Rao bounds (RMSE only): filtering, smoothing
#: (:data:`coopfg.estimators.registry.BOUNDS`, names no estimator may take).
PCRLB = BOUNDS[0]
#: counts an estimator's result may carry in ``skipped`` (the gate's, iSAM2's fix check's):
#: a ``summary.csv`` column each, only when some estimator of the batch has it
OPTIONAL_COUNTS = ("ranges_rejected", "isam2_restarts")
#: The centralized optimum every estimator's RMSE is compared with.
REFERENCE = "isam2"
#: the causal references issue #31's ``rmse_vs_best`` takes the better of (``pf`` first:
#: the columns are there where it ran)
BEST_CANDIDATES = ("pf", "isam2")
#: The same optimum on the decentralized filters' measurement set (no range in A2-fix epochs).
MATCHED = "isam2-matched"
#: A central EKF on that measurement set: filtering against the optimum, on the same data.
FILTERED = "central-ekf-matched"

#: The leading columns of ``summary.csv``, in order (docs/commands.md); more follow.
SUMMARY_COLUMNS = [
    "estimator",
    "runs",
    "rmse_mean",
    "rmse_ci95",
    "rmse_median",
    "rmse_pooled",
    "anees_pos",
    "anees_pos_ci_lo",
    "anees_pos_ci_hi",
    "anees_pos_lo",
    "anees_pos_hi",
    "verdict",
    "consistent",
]


@dataclass(frozen=True)
class Job:
    """One chunk of work: which runs of which team, which estimators, under which
    configuration."""

    scenario: ScenarioConfig
    filters: FilterConfig
    seed: int
    run_indices: tuple[int, ...]
    estimators: tuple[str, ...]
    #: also compute the PCRLB (reported as a row ``pcrlb``, RMSE only)
    pcrlb: bool = False
    #: the team whose runs these are; None: the paper's pair
    #: (:func:`coopfg.simulation.pair.generate`)
    team: TeamSpec | None = None

    def generate(self, scenario: ScenarioConfig | None = None) -> TeamScenario:
        """The job's runs (of ``scenario`` if given, else the job's own)."""
        cfg = self.scenario if scenario is None else scenario
        if self.team is None:
            return generate(cfg, self.seed, self.run_indices)
        return generate_team(self.team, cfg, self.seed, self.run_indices)


def run_chunk(job: Job) -> ChunkResult:
    """Generate the chunk's runs once and evaluate every estimator on them."""
    return evaluate_estimators(job.generate(), job.estimators, job.filters, job.pcrlb)


def evaluate_estimators(
    runs: TeamScenario, estimators: Sequence[str], filters: FilterConfig, pcrlb: bool = False
) -> ChunkResult:
    """Every estimator on the same ``runs`` (simulated or recorded): per-run rows, per-epoch
    sums, timings and skipped measurements. On the paper's pair (``runs.pair``) A2's, as the
    paper reports them (:func:`coopfg.runners.rows.pair_rows`, each estimator through its
    pair view); on a team per group of agents, the sums keyed 'estimator@group'
    (:func:`coopfg.runners.rows.chunk_rows`)."""
    # where the truth is random (CV truth, CV model) the bound's expectation over it is the
    # mean over this chunk's runs, a Monte Carlo estimate (coopfg.evaluation.pcrlb)
    bound = (lambda: team_pcrlb_traces(runs, motion=filters.motion)) if pcrlb else None
    made, method, rows = evaluation_of(runs, estimators, filters)
    return rows(runs, *estimate_all(estimators, made, runs, bound, method))


def kernel_groups(names: Sequence[str], make: Callable) -> list[tuple[str, ...]]:
    """The estimators of ``names`` (each built by ``make(name)``) that run compiled
    kernels, grouped by kernel (:meth:`coopfg.estimators.base.Estimator.kernel`), in the
    order the kernels first appear: what :func:`map_jobs` compiles ahead, one process per
    group."""
    groups: dict[str, list[str]] = {}
    for name in names:
        kernel = make(name).kernel()
        if kernel is not None:
            groups.setdefault(kernel, []).append(name)
    return [tuple(group) for group in groups.values()]


def compile_chunk_kernels(job: Job, names: Sequence[str] | None = None) -> None:
    """Compile (or load from numba's cache) the kernels of ``job``'s estimators (of those
    in ``names`` if given) in this process: they run on one run of a few epochs of the
    job's own configuration and team, so the kernels get the argument types the chunks will
    pass. :func:`map_jobs` calls it for :func:`run_chunk`, in a process of its own per
    kernel (:func:`chunk_kernel_groups`), while the local workers start on the estimators
    without kernels; a worker meeting a kernel being compiled waits for numba's cache
    (:func:`coopfg.estimators.engine.kernel_compile_lock`) instead of compiling it again."""
    wanted = job.estimators if names is None else names
    names = [n for n in wanted if make_estimator(n, job.filters).compiles()]
    if names:
        small = replace(job, run_indices=job.run_indices[:1])
        scenario = replace(job.scenario, epochs=min(job.scenario.epochs, 5))
        evaluate_estimators(small.generate(scenario), names, job.filters)


def chunk_kernel_groups(job: Job) -> list[tuple[str, ...]]:
    """:func:`kernel_groups` of ``job``'s estimators."""
    return kernel_groups(job.estimators, lambda name: make_estimator(name, job.filters))


#: what :func:`map_jobs` compiles ahead for :func:`run_chunk`'s jobs, and in which groups
run_chunk.compile_ahead = compile_chunk_kernels
run_chunk.kernel_groups = chunk_kernel_groups


@dataclass
class MonteCarloResult:
    """Everything a comparison reports: per-run rows, per-epoch sums, timings."""

    estimators: tuple[str, ...]
    runs: pd.DataFrame
    epoch_sums: dict[str, dict[str, np.ndarray]]
    seconds: dict[str, float]
    skipped: dict[str, dict[str, int]] = field(default_factory=dict)
    state_dim: int = 4
    #: the runs share one recorded truth: every interval and verdict takes blocks of
    #: consecutive epochs as its independent units, not runs (:mod:`coopfg.evaluation.time_blocks`)
    recording: bool = False
    #: epochs (1-based) at which a new segment of the recording starts (every estimator
    #: restarts there, e.g. the second half of a cross-fitted window): no block straddles one
    segments: tuple[int, ...] = ()
    #: the epochs each run was timed over, where they are not the judged ones (a
    #: cross-fitted recording's second half runs from the window's start): the divisor of
    #: :meth:`timings`' per agent-update figure; None: the judged epochs
    epochs_timed: int | None = None

    @classmethod
    def merge(
        cls,
        estimators: Sequence[str],
        chunks: Sequence[ChunkResult],
        recording: bool = False,
        segments: Sequence[int] = (),
    ) -> MonteCarloResult:
        estimators = [*estimators, *(b for b in BOUNDS if b in chunks[0].seconds)]
        runs = pd.concat([c.runs for c in chunks], ignore_index=True)
        order = {name: i for i, name in enumerate(estimators)}
        runs = runs.sort_values(
            ["estimator", "run"], key=lambda col: col.map(order) if col.name == "estimator" else col
        ).reset_index(drop=True)
        sums, seconds, skipped = {}, {}, {}
        for name in estimators:
            sums[name] = {s: sum(c.epoch_sums[name][s] for c in chunks) for s in EPOCH_SUMS}
            seconds[name] = float(sum(c.seconds[name] for c in chunks))
            skipped[name] = {
                k: int(sum(c.skipped[name].get(k, 0) for c in chunks))
                for k in chunks[0].skipped[name]
            }
        return cls(tuple(estimators), runs, sums, seconds, skipped, chunks[0].state_dim,
                   recording, tuple(int(k) for k in segments))  # fmt: skip

    def n_runs(self, name: str) -> int:
        return int((self.runs["estimator"] == name).sum())

    def per_run(self, name: str) -> pd.DataFrame:
        return self.runs[self.runs["estimator"] == name].set_index("run").sort_index()

    def best_causal_reference(self) -> str | None:
        """Issue #31's best causal reference, where ``pf`` ran: the better by pooled RMSE of
        ``pf`` and ``isam2`` (``pf`` alone without ``isam2``); None without ``pf``, where
        ``rmse_vs_isam2`` says it (the MAP is then the only causal reference)."""
        if BEST_CANDIDATES[0] not in self.estimators:
            return None
        return min((n for n in BEST_CANDIDATES if n in self.estimators), key=self.pooled_rmse)

    def pooled_rmse(self, name: str) -> float:
        """``name``'s pooled RMSE: every run has the same epochs, so the pooled mean square
        is the mean of the runs' mean squares."""
        return float(np.sqrt(np.mean(self.per_run(name)["rmse"].to_numpy() ** 2)))

    def paired_ratio(self, a: str, b: str) -> tuple[float, float, float, int]:
        """Mean RMSE of ``a`` over that of ``b`` on their common runs, paired, with its 95%
        interval (:func:`coopfg.evaluation.metrics.paired_ratio_ci`), and the run count; on
        a recording the pooled RMSEs' ratio with its interval from time blocks
        (:func:`coopfg.evaluation.metrics.paired_ratio_in_time`) and the block count."""
        if self.recording:
            sq_a, sq_b = (self.epoch_sums[n]["sq_error_sum"][1:] / self.n_runs(n) for n in (a, b))
            return paired_ratio_in_time(sq_a, sq_b, self.segments)
        x, y = self.per_run(a)["rmse"], self.per_run(b)["rmse"]
        common = x.index.intersection(y.index)
        return (*paired_ratio_ci(x.loc[common].to_numpy(), y.loc[common].to_numpy()), len(common))

    def anees_over_time(self, name: str, which: str = "nees_pos_sum") -> np.ndarray:
        return self.epoch_sums[name][which] / self.n_runs(name)

    def units(self, count: int) -> str:
        """What ``count`` independent units are, in words: runs, or time blocks of the
        recording."""
        if self.recording:
            return f"{count} time block{'s' * (count != 1)} of the recording"
        return f"{count} run{'s' * (count != 1)}"

    def pooled_rmse_interval(self, name: str) -> tuple[float, float]:
        """95% interval of ``name``'s pooled RMSE: from the runs' mean squared errors (every
        run has the same epochs), or on a recording from time blocks of the run-averaged
        squared error."""
        if self.recording:
            sq = self.anees_over_time(name, "sq_error_sum")[1:]
            return pooled_rmse_ci(time_blocks(sq, self.segments).means(sq))
        return pooled_rmse_ci(self.per_run(name)["rmse"].to_numpy() ** 2)

    def summary(self) -> pd.DataFrame:
        """One row per estimator, the ``summary.csv`` contract (docs/commands.md, ``summary.md``);
        with the outlier gate on, ``ranges_rejected`` counts what each estimator's gate
        rejected over every run (:mod:`coopfg.estimators.gate`); with iSAM2's fix check on,
        ``isam2_restarts`` counts its batch restarts over every run
        (:mod:`coopfg.baselines.isam2_restart`; 0 for the filters, which never restart)."""
        rows = []
        counted = [c for c in OPTIONAL_COUNTS if any(c in s for s in self.skipped.values())]
        best = self.best_causal_reference()
        for name in self.estimators:
            d = self.per_run(name)
            N = len(d)
            mean, half = mean_ci(d["rmse"].to_numpy())
            if self.recording:  # the runs are not independent: no interval over them
                half = np.nan
            vs = {}
            if REFERENCE in self.estimators:
                r, lo, hi, units = self.paired_ratio(name, REFERENCE)
                vs = {"rmse_vs_isam2": r, "rmse_vs_isam2_lo": lo, "rmse_vs_isam2_hi": hi,
                      "rmse_vs_isam2_units": units}  # fmt: skip
            if best is not None:
                r, lo, hi, units = self.paired_ratio(name, best)
                vs.update({"rmse_vs_best": r, "rmse_vs_best_lo": lo, "rmse_vs_best_hi": hi,
                           "best_reference": best})  # fmt: skip
            pooled_lo, pooled_hi = (
                (np.nan, np.nan) if name in BOUNDS else self.pooled_rmse_interval(name)
            )
            row = {
                "estimator": name,
                "runs": N,
                "rmse_mean": mean,
                "rmse_ci95": half,
                "rmse_median": float(d["rmse"].median()),
                "rmse_pooled": self.pooled_rmse(name),
                "rmse_pooled_ci_lo": pooled_lo,
                "rmse_pooled_ci_hi": pooled_hi,
                "inference": "time blocks" if self.recording else "runs",
            }
            if name not in BOUNDS:
                row.update(self._consistency_columns(name))
            row.update({"skipped_ranges": self.skipped[name].get("ranges", 0), **vs})
            if name not in BOUNDS:
                row.update({c: self.skipped[name].get(c, 0) for c in counted})
                row[SENT_COLUMN] = self.numbers_sent(name)
            rows.append(row)
        df = pd.DataFrame(rows)
        for c in SUMMARY_COLUMNS:
            if c not in df:
                df[c] = np.nan
        return df[SUMMARY_COLUMNS + [c for c in df.columns if c not in SUMMARY_COLUMNS]]

    def timings(self, agents: int = 2) -> pd.DataFrame:
        """Compute time per estimator (``timings.csv``): kept apart from the results, which
        are byte-identical for the same inputs and code while timings never are. With the
        seconds per run, the microseconds per agent-update, seconds / (runs x ``agents`` x
        epochs) (the pair is a team of two, so an estimator that filters A2 alone shows half
        its cost per agent; a team passes its size; the epochs it was timed over,
        :attr:`epochs_timed`), as ``coopfg bench`` reports it; loading a compiled kernel is
        not in the seconds (:func:`coopfg.runners.rows.estimate_compiled_last`)."""
        runs = [self.n_runs(n) for n in self.estimators]
        seconds = [self.seconds[n] for n in self.estimators]
        updates = [r * agents * (self.epochs_timed or len(self.epoch_sums[n]["sq_error_sum"]) - 1)
                   for r, n in zip(runs, self.estimators, strict=True)]  # fmt: skip
        return pd.DataFrame(
            {
                "estimator": list(self.estimators),
                "runs": runs,
                "seconds": seconds,
                "seconds_per_run": [s / r for s, r in zip(seconds, runs, strict=True)],
                "us_per_agent_update": [1e6 * s / u if u else float("nan")
                                        for s, u in zip(seconds, updates, strict=True)],
                SENT_COLUMN: [self.numbers_sent(n) for n in self.estimators],
            }
        )  # fmt: skip

    def numbers_sent(self, name: str) -> float:
        """The numbers ``name``'s messages carried per agent and epoch, over the team and
        every run (:mod:`coopfg.estimators.messages`); NaN where it does not say (a bound,
        a user's estimator that sets no ``Estimates.sent``)."""
        d = self.per_run(name)
        if SENT_COLUMN not in d:
            return float("nan")
        # every group's row of a run carries the team's figure: one per run
        per_run = d[SENT_COLUMN].groupby(level=0).first()
        return float(per_run.mean()) if per_run.notna().all() else float("nan")

    def _consistency_columns(self, name: str) -> dict:
        d = self.per_run(name)
        where = {"recording": self.recording, "segments": self.segments}
        pos = consistency(self.epoch_sums[name]["nees_pos_sum"], d["anees_pos_run"], 2, **where)
        full = consistency(
            self.epoch_sums[name]["nees_full_sum"], d["anees_full_run"], self.state_dim, **where
        )
        nis_c = self.epoch_sums[name]["nis_count"].sum()
        return {
            "anees_pos": pos["anees"],
            "anees_pos_ci_lo": pos["ci_lo"],
            "anees_pos_ci_hi": pos["ci_hi"],
            "anees_pos_lo": pos["lo"],
            "anees_pos_hi": pos["hi"],
            "anees_pos_dof_eff": pos["dof_eff"],
            "anees_pos_units": pos["units"],
            "anees_pos_block_epochs": pos["block_epochs"] if self.recording else np.nan,
            "verdict": pos["verdict"],
            "consistent": pos["consistent"],
            "epochs_in_bounds_pos": pos["epochs_in_bounds"],
            "anees_full": full["anees"],
            "anees_full_ci_lo": full["ci_lo"],
            "anees_full_ci_hi": full["ci_hi"],
            "anees_full_lo": full["lo"],
            "anees_full_hi": full["hi"],
            "verdict_full": full["verdict"],
            "anees_full_units": full["units"],
            "anis_range": float(self.epoch_sums[name]["nis_sum"].sum() / nis_c)
            if nis_c
            else np.nan,
        }


def run_monte_carlo(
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
) -> MonteCarloResult:
    """Runs 0..runs-1 of ``seed`` through every estimator, in chunks of ``chunk_size``.

    With ``directory``, finished chunks are kept there and a repeated call resumes
    (:class:`coopfg.runners.sweep.Sweep`).
    """
    if runs < 1:
        raise ValueError("runs must be >= 1")
    jobs = [
        Job(scenario, filters, seed, idx, tuple(estimators), pcrlb)
        for idx in chunk_indices(runs, chunk_size)
    ]
    spec = {
        "kind": "compare",
        "scenario": scenario.to_dict(),
        "filters": filters.to_dict(),
        "seed": seed,
        "runs": runs,
        "chunk_size": chunk_size,
        "estimators": list(estimators),
        "pcrlb": pcrlb,
    }
    chunks = run_jobs(run_chunk, jobs, spec, directory, workers, scheduler, progress)
    return MonteCarloResult.merge(estimators, chunks)


def run_jobs(fn: Callable, jobs: Sequence, spec: dict, directory: Path | None, workers: int,
             scheduler: str | None, progress: bool) -> list:  # fmt: skip
    """``fn`` over the chunk jobs (each with ``run_indices``): in memory, or, with
    ``directory``, as a resumable :class:`coopfg.runners.sweep.Sweep` described by ``spec``."""
    weight = lambda j: len(j.run_indices)  # noqa: E731
    if directory is None:
        return map_jobs(fn, jobs, workers, scheduler, progress, weight=weight)
    from coopfg.runners.sweep import Sweep

    return Sweep(directory, spec, jobs, fn).run(workers, scheduler, progress, weight)
