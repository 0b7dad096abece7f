"""A recorded window through the estimators: whole, or cross-fitted in two halves.

**Cross-fitting** (``coopfg dataset``'s default, ``--sensor-models cross-fitted``): the
evaluated window [t0, t1] (``--start``/``--duration``; the whole recording by default) is
split at its middle tm. The first half (t0, tm] is judged with sensor models measured
(:func:`coopfg.datasets.calibration.calibrate`) on everything of the recording outside it,
[rec.t0, t0] and (tm, rec.t1]; the second half (tm, t1] with models measured on everything
outside that one. Nothing of an evaluated half enters its own models: not its ranges, nor
its odometry, nor its truth (the calibration reads only the recording cut to the other
parts; the heading convention is measured there too).

Every estimator runs from the window's start, as it would on a robot: the first half as a
scenario of (t0, tm] with the first half's models; the second half *continued*, as a
scenario of the whole window (t0, t1] with the second half's models, of which only the
epochs after tm are judged (:class:`Part`). So the second half does not restart in the
middle of the window (measured, a fresh start there while Plaza1's robot drives at 1 m/s:
errors of 4.6-21 m for a minute, `ut-sci-radial`'s RMSE 0.75 -> 2.30 m); the estimate it
judges at tm has seen the first half's data through the second half's models, which were
fitted on the first half: fitted on data that is not judged. The two judged parts are then
evaluated as one window: each estimator's estimates and the scenarios are joined along the
epoch axis (:meth:`~coopfg.estimators.base.Estimates.concatenate`,
:meth:`~coopfg.simulation.team.TeamScenario.concatenate`; the second part's epoch 0 dropped),
so the per-group metrics (:mod:`coopfg.runners.rows`, the pair's A2 as a team's groups) and
every report read the window unchanged. The PCRLB rows are computed per run and joined the same way.
Counts (skipped and rejected measurements, iSAM2's restarts) are of the judged epochs: the
second half's are its run's less those of the same run stopped at tm (its lead-in, run on
its own: a causal estimator's estimates there are the run's, tested), which costs a run of
the first half more; seconds are those of the runs that made the judged estimates. The
result's ``segments`` (and ``run_info.json``'s) is the epoch index where each half starts,
so that blocks of consecutive epochs keep from straddling the join.

Where the data outside a half are too short to fit an item, it falls back (the pooled
entry, or the family's defaults), said in ``calibration.md`` and in one warning line per
half (:data:`SensorModels.fallbacks <coopfg.datasets.calibration.SensorModels>`).

**One segment**: ``in-sample`` (models fitted on the whole recording, the evaluated window
included: a diagnostic), ``family`` (the dataset family's fixed defaults) and a saved
``calibration.json`` (fitted elsewhere) run the window whole, through the same code.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from coopfg.config import FilterConfig
from coopfg.datasets.calibration import (
    FORMAT,
    HEADING_OFFSET_MIN,
    VERSION,
    Interval,
    SensorModels,
    align_headings,
    calibrate,
    outside,
)
from coopfg.datasets.io import Recording, RecordingWarning
from coopfg.datasets.recorded_team import recorded_scenario, recorded_team
from coopfg.datasets.scenario import FixPlan, Segment
from coopfg.estimators.base import Estimates
from coopfg.estimators.pair import PairEstimates
from coopfg.evaluation.pcrlb import team_pcrlb_traces
from coopfg.runners.chunks import ChunkResult, chunk_indices
from coopfg.runners.montecarlo import BOUNDS, MonteCarloResult, run_jobs
from coopfg.runners.rows import estimate_compiled_last, evaluation_of
from coopfg.runners.team import TeamResult
from coopfg.simulation import se2
from coopfg.simulation.scenario import join_epochs
from coopfg.simulation.team import TeamScenario

#: ``--sensor-models`` choices other than a file
CROSS_FITTED, IN_SAMPLE, FAMILY = "cross-fitted", "in-sample", "family"
#: what each choice means, as calibration.md, calibration.json and run_info.json say it
STATEMENTS = {
    CROSS_FITTED: "cross-fitted: each half of the evaluated window is judged with models "
    "measured on the rest of the recording (the second half as the run continues from the "
    "window's start)",
    IN_SAMPLE: "in-sample, a diagnostic only: the models are fitted on the whole recording, "
    "the evaluated window included, so they judge the data they were fitted on (the "
    "default, cross-fitted, does not)",
    FAMILY: "the dataset family's fixed defaults, fitted on no part of this recording",
    "file": "a saved calibration, fitted on another recording or other robots: out of sample",
    "calibrate-only": "in-sample models of the window, fitted on it; nothing is evaluated "
    "here, so they judge nothing: to apply to another recording (--sensor-models FILE)",
}


def statement(choice: str) -> str:
    """What ``choice`` (a ``--sensor-models`` value, a file's path, or 'calibrate-only')
    means."""
    return STATEMENTS.get(choice, STATEMENTS["file"])


@dataclass(frozen=True)
class SegmentRun:
    """One segment as it runs: its part of the window, the recording with its truth headings
    aligned to the odometry (by its models' offsets), the fix plan with its models, and the
    times (absolute) its models were fitted on (None: on no part of this recording)."""

    segment: Segment
    rec: Recording
    plan: FixPlan
    fitted_on: tuple[Interval, ...] | None
    label: str = "window"
    #: the run starts at the window's start and is judged from the segment's start on
    continued: bool = False

    def running(self) -> tuple[Segment, Segment | None]:
        """The part of the window the estimators run on and, for a continued segment, its
        lead-in (the window's start to the segment's), both with the segment's draws."""
        seg = self.segment
        if not self.continued:
            return seg, None
        w0 = seg.window[0]
        return Segment(w0, seg.end, seg.window, seg.index), Segment(w0, seg.start, seg.window,
                                                                    seg.index)  # fmt: skip

    def to_dict(self) -> dict:
        """Its times in seconds after the recording's start, and its models."""
        t0 = self.rec.t0
        return {"label": self.label, **self.segment.to_dict(t0),
                "runs_from_s": self.running()[0].start - t0,
                "fitted_on_s": None if self.fitted_on is None
                else [[a - t0, b - t0] for a, b in self.fitted_on],
                "sensors": self.plan.sensor_models().to_dict()}  # fmt: skip


def halves(t0: float, t1: float) -> list[Segment]:
    """The window [t0, t1] split at its middle: (t0, tm] and (tm, t1]."""
    tm = 0.5 * (t0 + t1)
    return [Segment(t0, tm, (t0, t1), 0), Segment(tm, t1, (t0, t1), 1)]


def cross_fitted_runs(
    rec: Recording,
    agents: Sequence[str],
    window: tuple[float, float],
    plan: FixPlan,
    horizon: float,
    fallback: SensorModels,
    overrides: dict | None = None,
) -> tuple[list[SegmentRun], list[str]]:
    """Both halves of ``window`` with the models of ``agents`` measured on the recording
    outside each (module docstring), ``overrides`` (``SensorModels.overridden``'s
    arguments: the explicit options) applied over them; and the notes to print (the
    heading conventions applied). Each half's fallbacks are one RecordingWarning."""
    runs, offsets = [], []
    for seg, label in zip(halves(*window), ("first half", "second half"), strict=True):
        allowed = outside(rec, seg.start, seg.end)
        aligned, off, _ = align_headings(rec, list(agents), allowed)
        models = calibrate(aligned, list(agents), horizon, off, intervals=allowed,
                           fallback=fallback)  # fmt: skip
        _warn_fallbacks(models, f"{label} ({_seconds(rec, seg.start, seg.end)})")
        models = models.overridden(**(overrides or {}))
        runs.append(SegmentRun(seg, aligned, replace(plan, sensors=models), allowed, label,
                               continued=seg.start > seg.window[0]))  # fmt: skip
        offsets.append(off)
    return runs, _offset_notes(rec, offsets)


def _offset_notes(rec: Recording, offsets: list[dict[str, float]]) -> list[str]:
    """One note per agent whose truth heading convention was offset (measured outside each
    half); a RecordingWarning where the halves disagree by more than the offset threshold
    (pi and -pi agree: the same convention)."""
    notes, differ = [], []
    for a in offsets[0]:
        first, second = offsets[0][a], offsets[1].get(a, 0.0)
        if abs(float(se2.wrap(first - second))) > HEADING_OFFSET_MIN:
            differ.append(f"{a} {first:+.3f} / {second:+.3f} rad")
        if first or second:
            notes.append(f"{a}: its truth heading is {first:+.3f} rad (measured outside the "
                         f"first half) and {second:+.3f} rad (outside the second) from the "
                         "direction its odometry drives: added to the truth heading")  # fmt: skip
    if differ:
        warnings.warn(RecordingWarning(f"{rec.name}: the truth heading convention measured "
                                       f"outside each half differs ({', '.join(differ)}): each "
                                       "half runs with its own"), stacklevel=3)  # fmt: skip
    return notes


def whole_run(rec: Recording, window: tuple[float, float], plan: FixPlan,
              fitted_on: tuple[Interval, ...] | None) -> list[SegmentRun]:  # fmt: skip
    """The window as one segment (``rec`` already aligned, ``plan`` with its models)."""
    return [SegmentRun(Segment.whole(*window), rec, plan, fitted_on)]


def _seconds(rec: Recording, a: float, b: float) -> str:
    return f"{a - rec.t0:.0f}-{b - rec.t0:.0f} s"


def _warn_fallbacks(models: SensorModels, where: str) -> None:
    if models.fallbacks:
        warnings.warn(RecordingWarning(f"{where}: the sensor models fall back where the data "
                                       f"cannot fit them: {'; '.join(models.fallbacks)}"),
                      stacklevel=3)  # fmt: skip


# --- documents ---------------------------------------------------------------------------


def calibration_files(choice: str, runs: Sequence[SegmentRun]) -> tuple[dict, str]:
    """``calibration.json`` and ``calibration.md`` of a run: the choice and its statement,
    then each segment's models with the window it ran on and the data they were fitted on
    (seconds after the recording's start). One segment: its models' own document (as
    ``--sensor-models FILE`` reads it) with those fields added; cross-fitted halves: one
    document per half under ``segments`` (not one set to apply: the file reader says so)."""
    said = statement(choice)
    parts = [r.to_dict() for r in runs]
    head = [f"**Sensor models: {said}.**", ""]
    for r, d in zip(runs, parts, strict=True):
        fitted = ("no part of this recording" if d["fitted_on_s"] is None else
                  " and ".join(f"{a:.0f}-{b:.0f} s" for a, b in d["fitted_on_s"]))  # fmt: skip
        ran = (f" (run from {d['runs_from_s']:.0f} s, the window's start)" if r.continued
               else "")  # fmt: skip
        head.append(f"- {r.label}: judged on {d['start_s']:.0f}-{d['end_s']:.0f} s of the "
                    f"recording{ran}; its models fitted on {fitted}")  # fmt: skip
    head.append("")
    if len(runs) == 1:
        models = runs[0].plan.sensor_models()
        doc = {**models.to_dict(), "sensor_models": choice, "statement": said,
               "window_s": [parts[0]["start_s"], parts[0]["end_s"]],
               "fitted_on_s": parts[0]["fitted_on_s"]}  # fmt: skip
        md = models.markdown().split("\n")
        return doc, "\n".join([md[0], "", *head, *md[2:]])
    doc = {"format": FORMAT, "version": VERSION, "sensor_models": choice,
           "statement": said, "segments": parts}  # fmt: skip
    lines = [f"# Sensor models of {runs[0].rec.name}, cross-fitted", "", *head]
    for r in runs:
        body = r.plan.sensor_models().markdown().split("\n")
        lines += [f"## {r.label.capitalize()}: {body[0][2:]}", "",
                  *(line.replace("## ", "### ", 1) if line.startswith("## ") else line
                    for line in body[2:])]  # fmt: skip
    return doc, "\n".join(lines)


def segments_info(choice: str, runs: Sequence[SegmentRun], starts: Sequence[int],
                  epochs: Sequence[int]) -> dict:  # fmt: skip
    """What run_info.json records of the segmentation: the choice, its statement, and per
    segment its epoch start in the joined arrays, its epoch count, times and models."""
    return {
        "sensor_models": choice,
        "sensor_models_statement": statement(choice),
        "segments": [{"start_epoch": int(k), "epochs": int(n), **r.to_dict()}
                     for r, k, n in zip(runs, starts, epochs, strict=True)],  # fmt: skip
        "segment_starts": [int(k) for k in starts],
    }


# --- parts: what the estimators run on and what is judged ----------------------------------


@dataclass(frozen=True)
class Part:
    """A segment as the estimators run it: ``run``, the scenario they run on, judged from its
    epoch ``start`` on (that epoch the judged part's epoch 0); where the run began before the
    segment (a continued half), ``lead``: the run stopped at the segment's start, the same
    start and models, run on its own for the counts (module docstring)."""

    run: TeamScenario
    start: int = 0
    lead: TeamScenario | None = None

    @classmethod
    def of(cls, run, lead=None) -> Part:
        """The part judged after ``lead`` (None: all of ``run``); the lead's epochs must be
        the run's first ones."""
        if lead is None:
            return cls(run)
        k = lead.t.size - 1
        if not np.array_equal(run.t[: k + 1], lead.t):
            raise ValueError("Part: the lead-in's epochs are not the run's first ones")
        return cls(run, k, lead)

    @property
    def judged(self) -> TeamScenario:
        """The scenario of the judged epochs (for evaluation only)."""
        return self.run.from_epoch(self.start) if self.start else self.run

    def subset(self, idx) -> Part:
        """The runs ``idx`` of every scenario of the part."""
        return Part(self.run.subset(idx), self.start,
                    None if self.lead is None else self.lead.subset(idx))  # fmt: skip


def from_epoch(est: Estimates, k: int, lead: Estimates | None = None) -> Estimates:
    """Estimates from epoch ``k`` on, epoch ``k`` their new epoch 0; ``lead``: the same
    estimator's estimates of the run stopped at epoch ``k``, whose counts are taken off
    (what the judged epochs counted)."""
    if not k:
        return est

    def cut(a):
        return None if a is None else np.take(a, np.arange(k, a.shape[2]), axis=2)

    skipped = dict(est.skipped)
    if lead is not None:
        skipped = {c: int(v) - int(lead.skipped.get(c, 0)) for c, v in skipped.items()}
    return replace(est, x=cut(est.x), P=cut(est.P), nis_sum=cut(est.nis_sum),
                   nis_count=cut(est.nis_count), skipped=skipped)  # fmt: skip


def estimate_parts(estimators: Sequence, parts: Sequence[Part],
                   method: str = "estimate") -> list[tuple[Estimates, float]]:  # fmt: skip
    """Each estimator's estimates (its ``method``: ``estimate``, or a pair view's
    ``estimate_a2``) of the judged epochs of every part joined, and the seconds of the runs
    that made them (a part's lead-in, run for its counts only, is not timed)."""
    per_part = []
    for p in parts:
        done = estimate_compiled_last(estimators, p.run, method)
        if p.lead is not None:
            leads = estimate_compiled_last(estimators, p.lead, method)
            done = [(from_epoch(e, p.start, lead), wall)
                    for (e, wall), (lead, _) in zip(done, leads, strict=True)]  # fmt: skip
        per_part.append(done)
    out = []
    for j in range(len(estimators)):
        made = [done[j] for done in per_part]
        spent = float(sum(e.seconds if e.seconds is not None else wall for e, wall in made))
        out.append((Estimates.concatenate([e for e, _ in made], seconds=spent), spent))
    return out


def _bounds_of(parts: Sequence[Part], motion: str) -> tuple[tuple, float]:
    """The PCRLB traces (filtering, smoothing; (R, N, K+1)) of every part's run under the
    motion model ``motion``, each from its judged start on, joined; and the seconds they
    took."""
    t0 = time.perf_counter()
    traces = [[np.take(tr, np.arange(p.start, tr.shape[2]), axis=2)
               for tr in team_pcrlb_traces(p.run, motion=motion)] for p in parts]  # fmt: skip
    joined = tuple(join_epochs([tr[i] for tr in traces], axis=2) for i in range(len(BOUNDS)))
    return joined, time.perf_counter() - t0


# --- the pair ----------------------------------------------------------------------------


@dataclass
class RecordedResult:
    """A recorded window's result: the merged comparison, the joined scenario it was
    evaluated on, each segment as it ran (:class:`Part`), and where each segment starts (an
    epoch index of the joined arrays)."""

    result: MonteCarloResult | TeamResult
    scenario: TeamScenario
    parts: list[Part]
    segments: tuple[int, ...]
    filters: FilterConfig

    def estimate(self, name: str, run: int = 0) -> PairEstimates | Estimates:
        """``name``'s estimates of run ``run`` made as the comparison made them (each part
        as it ran, its judged epochs joined): for a trajectory figure; on the pair A2's
        (:class:`~coopfg.estimators.pair.PairEstimates`)."""
        parts = [p.subset([run]) for p in self.parts]
        made, method, _ = evaluation_of(self.scenario, [name], self.filters)
        est = estimate_parts(made, parts, method)[0][0]
        return PairEstimates.of(est) if self.scenario.pair else est


def evaluate_segments(parts: Sequence[Part], estimators: Sequence[str], filters: FilterConfig,
                      pcrlb: bool = True) -> ChunkResult:  # fmt: skip
    """Every estimator on each part as it runs, its judged epochs joined and evaluated on
    the joined scenario (module docstring), as
    :func:`coopfg.runners.montecarlo.evaluate_estimators` evaluates runs: the pair's A2
    through each estimator's pair view, a team's groups."""
    joined = TeamScenario.concatenate([p.judged for p in parts])
    made, method, rows = evaluation_of(joined, estimators, filters)
    done = estimate_parts(made, parts, method)
    estimates = {n: e for n, (e, _) in zip(estimators, done, strict=True)}
    seconds = {n: spent for n, (_, spent) in zip(estimators, done, strict=True)}
    return rows(joined, estimates, seconds, _bounds_of(parts, filters.motion) if pcrlb else None)


def pair_scenarios(runs: Sequence[SegmentRun], a1: str, a2: str, n_runs: int, seed: int,
                   duration: float | None = None) -> list[Part]:  # fmt: skip
    """Each segment of a recorded window as the pair A1 -> A2 runs it (:class:`Part`;
    ``duration``: as asked, for the message of a segment without events)."""

    def scenario(r: SegmentRun, seg: Segment) -> TeamScenario:
        return recorded_scenario(r.rec, a1, a2, n_runs, seed, r.plan, duration=duration,
                                 segment=seg)  # fmt: skip

    return [Part.of(*(scenario(r, s) if s is not None else None for s in r.running()))
            for r in runs]  # fmt: skip


def run_pair(parts: Sequence[Part], estimators: Sequence[str], filters: FilterConfig,
             pcrlb: bool = True, workers: int = 1, scheduler: str | None = None,
             chunk_size: int | None = None, progress: bool = False) -> RecordedResult:  # fmt: skip
    """The pair's segments (:func:`pair_scenarios`) through every estimator, evaluated as
    one window; its runs in tasks (:func:`run_segments`)."""
    chunks = run_segments(parts, estimators, filters, pcrlb, workers, scheduler, chunk_size,
                          progress)  # fmt: skip
    sc = TeamScenario.concatenate([p.judged for p in parts])
    result = MonteCarloResult.merge(estimators, chunks, recording=True,
                                    segments=sc.segments[1:])  # fmt: skip
    result.epochs_timed = _timed_epochs(parts)
    return RecordedResult(result, sc, list(parts), sc.segments, filters)


def _timed_epochs(parts: Sequence[Part]) -> int:
    """The epochs a run of the parts is timed over: each part's whole run (its lead-in,
    run for the counts only, is not timed)."""
    return int(sum(p.run.epochs for p in parts))


@dataclass(frozen=True)
class SegmentsJob:
    """Some runs of a recording's segments as they run (:class:`Part`), the pair's or a
    team's."""

    parts: tuple[Part, ...]
    filters: FilterConfig
    estimators: tuple[str, ...]
    pcrlb: bool = True

    @property
    def run_indices(self) -> tuple[int, ...]:
        return tuple(int(i) for i in self.parts[0].run.run_index)


def evaluate_segments_job(job: SegmentsJob) -> ChunkResult:
    """:func:`evaluate_segments` of a job's runs of a recording's parts."""
    return evaluate_segments(job.parts, job.estimators, job.filters, job.pcrlb)


def run_segments(parts: Sequence[Part], estimators: Sequence[str], filters: FilterConfig,
                 pcrlb: bool = True, workers: int = 1, scheduler: str | None = None,
                 chunk_size: int | None = None,
                 progress: bool = False) -> list[ChunkResult]:  # fmt: skip
    """The chunk results of every estimator on a recording's parts, ``chunk_size`` runs per
    task (default: all in one) over ``workers`` local processes or the dask ``scheduler``,
    in run order. Every run is computed from its own inputs alone, so the same tasks give
    the same numbers wherever they run; other tasks change at most the round-off of the
    estimators that batch their runs in numpy (tested)."""
    n_runs = parts[0].run.runs
    size = chunk_size or n_runs
    jobs = [SegmentsJob(tuple(p.subset(np.asarray(idx)) for p in parts), filters,
                        tuple(estimators), pcrlb)
            for idx in chunk_indices(n_runs, size)]  # fmt: skip
    return run_jobs(evaluate_segments_job, jobs, {}, None, min(workers, len(jobs)), scheduler,
                    progress)  # fmt: skip


# --- teams -------------------------------------------------------------------------------


def team_scenarios(runs: Sequence[SegmentRun], agents: Sequence[str], anchors: Sequence[str],
                   n_runs: int, seed: int, mutual: bool = True, comm_drop: float = 0.0,
                   duration: float | None = None) -> list[Part]:  # fmt: skip
    """Each segment of a recorded window as the team runs it (:class:`Part`)."""

    def scenario(r: SegmentRun, seg: Segment) -> TeamScenario:
        return recorded_team(r.rec, agents, anchors, n_runs, seed, r.plan, duration=duration,
                             mutual=mutual, comm_drop=comm_drop, segment=seg)  # fmt: skip

    return [Part.of(*(scenario(r, s) if s is not None else None for s in r.running()))
            for r in runs]  # fmt: skip


def _judged_ranges(p: Part, e: int) -> int:
    """The ranges of link ``e`` in the judged epochs of a part: its run's less its lead-in's."""
    lead = 0 if p.lead is None else p.lead.spec["links"][e]["ranges"]
    return int(p.run.spec["links"][e]["ranges"] - lead)


def run_team(parts: Sequence[Part], estimators: Sequence[str], filters: FilterConfig,
             workers: int = 1, progress: bool = True, scheduler: str | None = None,
             chunk_size: int | None = None) -> RecordedResult:  # fmt: skip
    """A recorded team's segments (:func:`team_scenarios`) through every team estimator,
    evaluated as one window; its runs in tasks (:func:`run_segments`)."""
    chunks = run_segments(parts, estimators, filters, True, workers, scheduler, chunk_size,
                          progress)  # fmt: skip
    team = TeamScenario.concatenate([p.judged for p in parts])
    links = [{**lk, "ranges": sum(_judged_ranges(p, e) for p in parts)}
             for e, lk in enumerate(team.spec["links"])]  # fmt: skip
    team = replace(team, spec={**team.spec, "links": links})
    result = TeamResult.merge(estimators, chunks, recording=True, segments=team.segments[1:])
    for group in result.by_group.values():
        group.epochs_timed = _timed_epochs(parts)
    return RecordedResult(result, team, list(parts), team.segments, filters)
