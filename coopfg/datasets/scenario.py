"""How a recording becomes runs: the epochs are the time-stamped events (ranges, synthesised
fixes), not a fixed grid, and the parts shared by the pair and every team (the fix plan,
the window and its segments, the fix schedules, the start). One builder makes every
recorded scenario, :func:`coopfg.datasets.recorded_team.recorded_team`; the pair is its
team of two (:func:`~coopfg.datasets.recorded_team.recorded_scenario`).

Indoors there is no GNSS, so fixes are synthesised from the ground truth plus Gaussian
noise, and said so: A1 gets one every ``a1_period`` seconds, A2 sporadically, with gaps
drawn uniformly in ``a2_gap`` (one schedule per seed, the same for every run), none inside
the ``a2_outages`` windows (GNSS outages; with a short gap this is "regular fixes with
outages" rather than sporadic ones). The ranges
are the recorded ones, real noise and all. Runs differ only in the synthetic fix noise and
the initial estimates (common random numbers: one SeedSequence per run index), so a batch
of runs averages over what the recording does not fix.

**Segments.** A window may run as several :class:`Segment` s (``coopfg dataset``'s
cross-fitting runs each half of the window with models measured on the rest of the
recording, :mod:`coopfg.runners.recording`): each is a scenario of its own, its epochs from
its own events (those in (start, end]) and its own start. The fix schedules and the fix
noise belong to the whole window (drawn per fix time over the window), so a segment has
exactly the window's fixes inside it, whatever the segmentation.

**The start: what a robot would have.** No sensor of these recordings gives a heading, and
the filters must start from something a robot could know, drawn from the prior they are
told (so the NEES is fair):

* position: a synthetic fix at the segment's start, the truth plus noise of the agent's
  fix std: A1 (the anchor) its ``a1_std``; A2 ``a2_std``, i.e. A2 is switched on where it
  was last fixed;
* velocity (the CV model only; the unicycle model has none): zero, with std
  ``init_vel_std`` (each family's in ``DATASET_DEFAULTS``, at or above the fastest speed
  its truth shows: MR.CLAM's robots start at rest, but a segment may start while they
  drive);
* heading (the unicycle model): the assumption that the robot knows its initial heading to
  within ``init_heading_std`` (``RECORDING_INIT_HEADING_STD`` = 0.3 rad, one std: set down
  by hand facing a marked direction, within +-0.6 rad, 34 degrees, at two std), the truth
  plus an error drawn from N(0, 0.3^2). A uniform ignorance of the heading is no Gaussian,
  and a wider prior breaks the linearised filters where a segment starts while the robot
  drives (measured, a2-only, ut-sci-radial and ut-sci, 5 runs, cross-fitted: Plaza1's
  ANEES 0.74-1.10 at 0.1 rad, 1.42-1.79 at 0.3, 6.14-6.86 at 0.5; Plaza2's 0.66-0.94,
  1.87-4.17, 4.75-6.43; on MR.CLAM 1 -> 2, at 0.06 m/s, a2-only's 1.61, 1.74, 2.03; at 1 rad
  on MR.CLAM 1 -> 2 in sample, with the earlier start, a2-only 4.0 and ut-sci 22.8).

Each segment starts so, from its own draws (``SeedSequence(seed, spawn_key=(i, 4, s))``
for segment s of run i).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from coopfg.config import ConfigError, ScenarioConfig
from coopfg.datasets.calibration import POOLED, SensorModels
from coopfg.datasets.io import RANGE_MARGIN, RANGE_SLACK, Recording, RecordingWarning
from coopfg.limits import batch_size

#: [s] events closer than this share an epoch (at the first one's time): a gap of a few
#: microseconds would make the CV information (~1/dt^3) singular for the smoothers, and
#: the robots move millimetres in it.
SAME_EPOCH = 0.02


#: [rad] the heading prior at a start on a recording (module docstring)
RECORDING_INIT_HEADING_STD = 0.3


@dataclass(frozen=True, kw_only=True)
class FixPlan:
    """Synthetic GNSS-like fixes and the filters' noise models on a recording."""

    a1_period: float = 1.0  # [s] between A1 fixes
    a1_std: float = 0.05  # [m]
    a2_gap: tuple[float, float] = (60.0, 120.0)  # [s] between A2 fixes, uniform
    #: windows (start, end) [s after the window's start] in which A2 gets no fix
    a2_outages: tuple[tuple[float, float], ...] = ()
    a2_std: float = 0.5  # [m]
    range_std: float = 0.1  # [m] the range noise the filters are told
    q: float = 0.01  # [m^2/s^3] CV density of the filters
    #: [m/s] the velocity prior at a start: zero with this std (module docstring)
    init_vel_std: float = 0.1
    # the unicycle model's odometry noise densities (DATASET_DEFAULTS has each dataset's)
    odom_q_forward: float = 4e-3  # [m^2/s]
    odom_q_lateral: float = 2e-4  # [m^2/s]
    odom_q_turn: float = 3e-3  # [rad^2/s]
    #: [rad] the heading prior at a start: the truth plus an error drawn with this std
    init_heading_std: float = RECORDING_INIT_HEADING_STD
    #: the recorded ranges are divided by this before any estimator sees them (calibration)
    range_scale: float = 1.0
    #: the sensor models per pair and agent (:mod:`coopfg.datasets.calibration`); None: the
    #: fields above for every pair and agent
    sensors: SensorModels | None = None

    def to_dict(self) -> dict:
        """The plan as plain values (for run_info.json)."""
        d = {k: v for k, v in self.__dict__.items() if k != "sensors"}
        d["sensors"] = None if self.sensors is None else self.sensors.to_dict()
        return d

    def sensor_models(self) -> SensorModels:
        """The models the filters are told: ``sensors``, or one built from the fields."""
        if self.sensors is not None:
            return self.sensors
        return SensorModels.uniform(
            self.range_std, self.range_scale,
            (self.odom_q_forward, self.odom_q_lateral, self.odom_q_turn), "FixPlan",
        )  # fmt: skip

    def validate(self) -> None:
        for name in (
            "a1_period",
            "a1_std",
            "a2_std",
            "range_std",
            "q",
            "init_vel_std",
            "odom_q_forward",
            "odom_q_lateral",
            "odom_q_turn",
            "init_heading_std",
            "range_scale",
        ):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ConfigError(name, "must be > 0", v)
        lo, hi = self.a2_gap
        if not (0 < lo <= hi):
            raise ConfigError("a2_gap", "must be MIN,MAX with 0 < MIN <= MAX", self.a2_gap)
        for start, end in self.a2_outages:
            if not (0 <= start < end):
                raise ConfigError(
                    "a2_outages", "must be START-END windows with 0 <= START < END", self.a2_outages
                )


#: The outlier gate's probability on recordings (``FilterConfig.range_gate``, the
#: ``coopfg dataset`` default; simulations run without a gate unless asked).
RECORDING_RANGE_GATE = 0.999

#: iSAM2's fix check on recordings (``FilterConfig.isam2_restart_check``, the ``coopfg
#: dataset`` default, :mod:`coopfg.baselines.isam2_restart`; simulations run without it).
RECORDING_RESTART_CHECK = 0.999


#: iSAM2's wildfire threshold on recordings (``FilterConfig.isam2_wildfire_threshold``, the
#: ``coopfg dataset`` default): every change back-substituted, so that the checks read
#: iSAM2's own solution, not a stale one (``ISAM2Settings.wildfire_threshold``).
RECORDING_WILDFIRE_THRESHOLD = 0.0

#: ``coopfg dataset``'s FilterConfig defaults beside ``--motion``, one place for the command
#: and for ``coopfg bench``'s recording passes: the filters' gate, iSAM2's partial
#: relinearization check, both checks, every change back-substituted.
RECORDING_FILTERS = {
    "range_gate": RECORDING_RANGE_GATE,
    "isam2_relinearization_check": "partial",
    "isam2_restart_check": RECORDING_RESTART_CHECK,
    "isam2_descent_check": RECORDING_RESTART_CHECK,
    "isam2_wildfire_threshold": RECORDING_WILDFIRE_THRESHOLD,
}

#: Most event epochs one recorded window may have (ScenarioConfig's epoch limit).
MAX_EPOCHS = 1_000_000


def _check_event_count(window: float, runs: int, plan: FixPlan) -> None:
    """Refuse a window whose synthetic fixes alone would make more epochs than the limit or
    than memory holds, naming the option that makes them."""
    fix1, fix2 = window / plan.a1_period, window / plan.a2_gap[0]
    name = "a1_period" if fix1 >= fix2 else "a2_gap"
    value = plan.a1_period if fix1 >= fix2 else plan.a2_gap
    epochs = fix1 + fix2
    if epochs > MAX_EPOCHS:
        raise ConfigError(
            name, f"gives {epochs:.3g} fixes in the {window:g} s window, more than the "
            f"{MAX_EPOCHS} epochs a run may have", value,
        )  # fmt: skip
    batch_size(runs, int(epochs), PLAN_FLAGS[name])


#: [s] the odometry may end this much before the ground truth without a warning.
ODOMETRY_END_SLACK = 1.0


def _warn_odometry_end(rec: Recording, t0: float, t1: float, duration: float | None) -> None:
    """Say where the window is cut short because an agent's odometry ends before its truth
    (the last sample is never held past the end of the data)."""
    truth_end = rec.truth_end()
    wanted = truth_end if duration is None else min(truth_end, t0 + duration)
    if wanted - t1 <= ODOMETRY_END_SLACK:
        return
    name, od = min(
        ((n, o) for n, o in rec.odometry.items() if n not in rec.static), key=lambda no: no[1].t[-1]
    )
    warnings.warn(
        RecordingWarning(
            f"{od.source or rec.name}: the odometry of {name} ends {wanted - t1:.1f} s before "
            f"the window asked for (at {t1 - rec.t0:.1f} s of the recording); the window ends "
            "there"
        ),
        stacklevel=3,
    )


def _plausible_ranges(
    rec: Recording, a1: str, a2: str, t: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The ranges that can be distances inside the recorded area: longer ones (a corrupted
    value such as 1e6 m) are dropped with a warning, so every estimator sees the same set."""
    limit, diagonal = rec.range_limit()
    bad = r > limit
    if bad.any():
        warnings.warn(
            RecordingWarning(
                f"{rec.name}: {int(bad.sum())} range(s) between {a1} and {a2} longer than "
                f"{limit:.1f} m ({RANGE_SLACK:g} x the {diagonal:.1f} m diagonal of the "
                f"recorded area + {RANGE_MARGIN:g} m; the first {r[bad][0]:.4g} m at "
                f"{t[bad][0] - rec.t0:.2f} s) dropped"
            ),
            stacklevel=3,
        )
    return t[~bad], r[~bad]


def sporadic_times(
    t0: float, t1: float, gap: tuple[float, float], seed: int, stream: tuple[int, ...] = ()
) -> np.ndarray:
    """Times in (t0, t1] whose gaps are uniform in ``gap`` (A2's fixes): one schedule per
    seed (and ``stream``: a team's agent), the same for every run. Drawn in blocks: the same
    numbers, in the same order, as drawing one gap at a time until the window is passed."""
    sched = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31, *stream)))
    block = max(16, int((t1 - t0) / gap[0]) + 2)
    gaps = sched.uniform(*gap, size=block)
    while t0 + gaps.sum() <= t1:
        gaps = np.r_[gaps, sched.uniform(*gap, size=block)]
    times = t0 + np.cumsum(gaps)
    return times[times <= t1]


#: FixPlan fields whose ``coopfg dataset`` option is not the field's own name.
PLAN_FLAGS = {
    "a1_period": "--a1-fix-period",
    "a1_std": "--a1-fix-std",
    "a2_std": "--a2-fix-std",
    "a2_gap": "--a2-fix-gap",
    "a2_outages": "--a2-outages",
}


def recorded_window(
    rec: Recording, runs: int, plan: FixPlan, start: float, duration: float | None
) -> tuple[float, float]:
    """The window [t0, t1] of ``rec`` that ``start`` and ``duration`` [s] ask for, checked
    (each bad value named), with a warning where the odometry cuts it short."""
    span = rec.t1 - rec.t0
    if not (np.isfinite(start) and start >= 0):
        raise ConfigError("start", "must be a finite number of seconds >= 0", start)
    if duration is not None and not (np.isfinite(duration) and duration > 0):
        raise ConfigError("duration", "must be a finite number of seconds > 0", duration)
    if start >= span:
        raise ConfigError(
            "start", f"must be < {span:g} s, the length of the recording {rec.name}", start
        )
    t0 = rec.t0 + start
    t1 = rec.t1 if duration is None else min(rec.t1, t0 + duration)
    _warn_odometry_end(rec, t0, t1, duration)
    _check_event_count(t1 - t0, runs, plan)
    return t0, t1


def periodic_times(t0: float, t1: float, period: float) -> np.ndarray:
    """t0 + period, t0 + 2 period, ... up to t1 (an anchor's fixes)."""
    return t0 + period * np.arange(1, int((t1 - t0) / period) + 1)


def event_epochs(events: np.ndarray, duration: float | None,
                 part: str = "the window's start") -> np.ndarray:  # fmt: skip
    """The epochs of a recorded window: its events (start first) in time order, those closer
    than SAME_EPOCH to the one before sharing its epoch (at the first one's time); ``part``
    names the start in the message for a window without events."""
    events = np.sort(events)
    t = events[np.r_[True, np.diff(events) >= SAME_EPOCH]]
    if t.size - 1 > MAX_EPOCHS:
        raise ConfigError(
            "duration", f"gives {t.size - 1} event epochs, more than the {MAX_EPOCHS} a run may "
            "have: choose a shorter window", duration,
        )  # fmt: skip
    if t.size < 2:
        raise ConfigError(
            "duration", f"must hold at least one range or fix after {part}", duration
        )
    return t


def epoch_of(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The epoch each event time falls in: the last epoch starting at or before it."""
    return np.searchsorted(t, times + 1e-12, side="right") - 1


def recorded_config(plan: FixPlan, t: np.ndarray, range_stds=()) -> ScenarioConfig:
    """The scenario settings the estimators are told on a recorded window with epochs ``t``
    (the pooled sensor models; ``range_stds`` those of the links, which the std floor stays
    under)."""
    models = plan.sensor_models()
    range_std = models.ranges[POOLED].told_std
    q = models.odometry[POOLED].density
    return ScenarioConfig(
        epochs=t.size - 1,
        dt=float(min(max(np.median(np.diff(t)), 1e-3), 60.0)),
        q=plan.q,
        range_std=range_std,
        a1_fix_std=plan.a1_std,
        a2_fix_std=plan.a2_std,
        model_std_floor=min(plan.a1_std, range_std, *range_stds, 0.05),
        odom_q_forward=q[0],
        odom_q_lateral=q[1],
        odom_q_turn=q[2],
        init_heading_std=plan.init_heading_std,
    )


@dataclass(frozen=True)
class Segment:
    """The part (start, end] of the evaluated window [window[0], window[1]] (absolute times)
    that runs as a scenario of its own (module docstring); ``index`` selects its initial
    draws."""

    start: float
    end: float
    window: tuple[float, float]
    index: int = 0

    @property
    def start_name(self) -> str:
        """Its start, as a message names it."""
        whole = (self.start, self.end) == tuple(self.window)
        return "the window's start" if whole else "the start of each half of the window"

    @classmethod
    def whole(cls, t0: float, t1: float) -> Segment:
        """The window [t0, t1] as one segment."""
        return cls(float(t0), float(t1), (float(t0), float(t1)), 0)

    def to_dict(self, origin: float) -> dict:
        """Its times in seconds after ``origin`` (the recording's start), for run_info."""
        return {"index": self.index, "start_s": self.start - origin, "end_s": self.end - origin,
                "window_s": [self.window[0] - origin, self.window[1] - origin]}  # fmt: skip


def fix_schedules(plan: FixPlan, window: tuple[float, float], seed: int,
                  stream: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The anchor's periodic and the others' sporadic fix times over the whole ``window``
    (``stream``: a team agent's schedule), the sporadic ones without the outages (seconds
    after the window's start)."""
    w0, w1 = window
    periodic = periodic_times(w0, w1, plan.a1_period)
    sporadic = sporadic_times(w0, w1, plan.a2_gap, seed, stream)
    for start, end in plan.a2_outages:
        sporadic = sporadic[(sporadic < w0 + start) | (sporadic > w0 + end)]
    return periodic, sporadic


def in_segment(times: np.ndarray, segment: Segment) -> np.ndarray:
    """Whether each time belongs to ``segment``: in (start, end]."""
    return (times > segment.start) & (times <= segment.end)


def start_rng(seed: int, run: int, segment: int, *stream: int) -> np.random.Generator:
    """The generator of a segment's initial draws for run ``run`` (``stream``: a team
    agent's key)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(run), 4,
                                                                         int(segment), *stream)))
