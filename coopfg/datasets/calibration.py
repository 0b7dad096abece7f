"""The sensor models the filters are told on a recording, measured against its ground truth.

``coopfg dataset --sensor-models cross-fitted`` (the default) runs :func:`calibrate` twice,
once for each half of the evaluated window, on the data of the recording outside that half
(``intervals``: every measurement below is restricted to them, the recording cut into its
parts there by :meth:`~coopfg.datasets.io.Recording.between`, so nothing of the evaluated
half, neither its ranges nor its odometry nor its truth, enters its models;
:mod:`coopfg.runners.recording`). ``--sensor-models in-sample`` fits once on the whole
recording, the evaluated window included: a diagnostic only. ``--sensor-models FILE``
reuses a saved ``calibration.json`` (calibrate on one recording, run on another). What is
measured, on every part of the allowed data and pooled over the parts:

Ranges, per pair of agents (a beacon is an agent): the fit r = offset + scale d + e of the
recorded ranges r against the true distance d, by least squares trimmed of outliers (a
residual beyond ``OUTLIER_SIGMAS`` robust standard deviations, 1.4826 MAD, is left out and
counted, and the fit repeated until the inliers stop changing). The estimators see
(r - offset) / scale and are told std(e) / scale. A pair with fewer than
``MIN_RANGES`` ranges uses the pooled fit over every pair (entry ``*``).

Heading convention, per agent: the truth heading is compared with the direction the true
positions travel while the odometry drives (forward, or backward when it reverses), over
samples faster than ``MOVING_SPEED``; where their circular mean differs by more than
``HEADING_OFFSET_MIN`` (Plaza2's truth heading points backwards: pi), that offset is added
to the truth heading before anything else, so the filters start from a heading their
odometry agrees with.

Odometry, per agent: the body-frame error n = u^-1 (x_{k-1}^-1 x_k) of the dead-reckoned
increment u over successive ``SHORT_WINDOW`` windows gives the white-noise densities
q0 = var(n) / window [fwd, lat, turn] and the bias b = mean(n) / window (a turn-rate bias
is heading drift; a forward bias a wheel-scale error). White noise fitted on short windows
under-represents a bias, whose error grows with the square of the time: over a gap of T
seconds between fixes the error of a component has the second moment q0 T + b^2 T^2, so the
filters are told q = q0 + b^2 T with T the longest gap between fixes (``horizon``): the
white noise that has the same spread at the end of that gap. Then the check: the mean
position NEES of dead reckoning from the true pose over windows of T seconds under q
(:func:`dead_reckoning_nees`); where it still exceeds its 2 degrees of freedom, every
density is multiplied by that excess, the inflation (the covariance of dead reckoning from
a known pose is linear in q, so this makes the mean NEES 2 exactly). A recording without
drift keeps q0 up to the small b^2 T term.

Where the truth cannot measure a quantity it is said, and a documented default used: a
heading truth that is the odometry's own (Plaza: their increments agree to rounding) leaves
the turn density unmeasured (``FALLBACK_TURN_DENSITY``, before the inflation, which the
position truth still measures).

Where the allowed data are too short to fit an item, it falls back, and each fallback is
listed in ``SensorModels.fallbacks`` (and its notes), which the command line prints as one
warning line: a pair with fewer than ``MIN_RANGES`` ranges takes the pooled range fit; with
no range at all, the pooled range model is the ``fallback`` models' (the dataset family's
defaults); an agent with no odometry window takes the pooled odometry model, or the
fallback's where no agent has one; no dead-reckoning window of the horizon leaves the
densities unchecked (inflation 1). The horizon is shortened to half the longest part of the
allowed data where that is shorter than twice the horizon (as for a short recording).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from coopfg.datasets.defaults import DATASET_DEFAULTS
from coopfg.datasets.io import DatasetError, Recording
from coopfg.datasets.odometry import odometry_increments, true_poses
from coopfg.simulation import se2
from coopfg.simulation.motion import unicycle_step

#: the entry every pair or agent without its own falls back to
POOLED = "*"
FORMAT = "coopfg-sensor-models"
VERSION = 1
#: a range residual beyond this many robust standard deviations is an outlier of the fit
OUTLIER_SIGMAS = 4.0
#: fewer ranges than this between two agents: their pair uses the pooled fit
MIN_RANGES = 30
#: [s] windows of the white-noise odometry densities
SHORT_WINDOW = 1.0
#: [s] the step of the dead-reckoning NEES propagation
NEES_STEP = 1.0
#: [rad^2/s] the turn density where the heading truth cannot measure it (a 0.01 rad/sqrt(s)
#: random walk)
FALLBACK_TURN_DENSITY = 1e-4
#: [rad] an rms turn error below this over the short windows: the heading truth is the
#: odometry's own
UNMEASURABLE_TURN = 1e-9
#: no density below this (a component the truth shows no error in)
DENSITY_FLOOR = 1e-8
#: [m/s] samples of a track faster than this tell its direction of travel
MOVING_SPEED = 0.05
#: [rad] a truth heading further than this from the direction of travel is offset
HEADING_OFFSET_MIN = 0.5


@dataclass(frozen=True)
class RangeModel:
    """r = offset + scale d + e, e ~ N(0, std^2): the estimators see (r - offset) / scale."""

    scale: float = 1.0
    offset: float = 0.0
    std: float = 0.1
    count: int = 0
    outliers: int = 0

    def correct(self, r: np.ndarray) -> np.ndarray:
        return (np.asarray(r, float) - self.offset) / self.scale

    @property
    def told_std(self) -> float:
        """The std of the corrected ranges, what the filters are told."""
        return self.std / self.scale

    @property
    def outlier_share(self) -> float:
        """The share of ranges outside the fit's Gaussian (residual beyond
        :data:`OUTLIER_SIGMAS` robust stds), estimated by the rule of succession
        (outliers + 1) / (count + 2): the posterior mean under a uniform prior, never 0 from
        a finite fit (none of 300 ranges is not a share of none); 0 for a model that was told,
        not fitted (count 0)."""
        return 0.0 if self.count == 0 else (self.outliers + 1) / (self.count + 2)


@dataclass(frozen=True)
class OdometryModel:
    """The densities [fwd m^2/s, lat m^2/s, turn rad^2/s] the filters are told, and how."""

    density: tuple[float, float, float]
    white_density: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inflation: float = 1.0
    bias_per_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turn_measured: bool = True
    windows: int = 0
    #: [rad] added to the truth heading (its convention against the odometry's)
    heading_offset: float = 0.0
    #: the mean position NEES of dead reckoning over the horizon under q0 + b^2 T
    horizon_nees: float = 0.0


@dataclass(frozen=True)
class SensorModels:
    """Range models per pair and odometry models per agent, each with a pooled entry."""

    ranges: dict[str, RangeModel]
    odometry: dict[str, OdometryModel]
    horizon: float = 120.0
    source: str = ""
    notes: tuple[str, ...] = ()
    #: the items the data could not fit, each with what it fell back to (also in ``notes``)
    fallbacks: tuple[str, ...] = ()

    def range_model(self, a: str, b: str) -> RangeModel:
        return self.ranges.get(pair_key(a, b), self.ranges[POOLED])

    def odometry_model(self, agent: str) -> OdometryModel:
        return self.odometry.get(agent, self.odometry[POOLED])

    def density(self, agent: str) -> tuple[float, float, float]:
        return self.odometry_model(agent).density

    def heading_offset(self, agent: str) -> float:
        """[rad] to add to ``agent``'s truth heading (0 for an agent without its own entry:
        a convention is a property of a recording, not of a family)."""
        m = self.odometry.get(agent)
        return 0.0 if m is None else m.heading_offset

    @classmethod
    def uniform(cls, range_std: float, range_scale: float, density, source: str) -> SensorModels:
        """One model for every pair and agent (a dataset family's documented defaults)."""
        return cls({POOLED: RangeModel(scale=range_scale, std=range_std * range_scale)},
                   {POOLED: OdometryModel(tuple(float(q) for q in density))},
                   source=source)  # fmt: skip

    def overridden(self, range_std=None, range_scale=None, density=(None, None, None)):
        """Every entry with the values given on the command line in place of the measured
        ones (a range scale given replaces the fit: offset 0)."""

        def rng(m: RangeModel) -> RangeModel:
            scale = m.scale if range_scale is None else range_scale
            offset = m.offset if range_scale is None else 0.0
            std = m.told_std if range_std is None else range_std
            return replace(m, scale=scale, offset=offset, std=std * scale)

        def odo(m: OdometryModel) -> OdometryModel:
            q = tuple(old if new is None else float(new)
                      for old, new in zip(m.density, density, strict=True))  # fmt: skip
            return replace(m, density=q)

        return replace(self, ranges={k: rng(m) for k, m in self.ranges.items()},
                       odometry={k: odo(m) for k, m in self.odometry.items()})  # fmt: skip

    # --- files ---
    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": VERSION,
            "source": self.source,
            "horizon_s": self.horizon,
            "ranges": {k: asdict(m) for k, m in self.ranges.items()},
            "odometry": {k: asdict(m) for k, m in self.odometry.items()},
            "notes": list(self.notes),
            "fallbacks": list(self.fallbacks),
        }

    @classmethod
    def from_dict(cls, d: dict, where: str) -> SensorModels:
        """The models of :meth:`to_dict` (as saved in run_info.json); ``where`` names the
        source in errors."""
        return _parse(d, where)

    @classmethod
    def read(cls, path: Path) -> SensorModels:
        """A saved ``calibration.json``; DatasetError naming the file and line or key."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as err:
            raise DatasetError(f"{path}: cannot read ({err.strerror or err})") from None
        try:
            d = json.loads(text)
        except json.JSONDecodeError as err:
            raise DatasetError(f"{path}:{err.lineno}: not JSON ({err.msg})") from None
        return _parse(d, str(path))

    def markdown(self) -> str:
        """The models as the tables of ``calibration.md``."""
        import pandas as pd

        rng = pd.DataFrame([{"pair": k, "ranges": m.count, "outliers": m.outliers,
                             "offset [m]": m.offset, "scale": m.scale, "std [m]": m.std,
                             "told std [m]": m.told_std}
                            for k, m in self.ranges.items()])  # fmt: skip
        odo = pd.DataFrame([{"agent": k, "windows": m.windows,
                             "q0 fwd": m.white_density[0], "q0 lat": m.white_density[1],
                             "q0 turn": m.white_density[2], "inflation": m.inflation,
                             "q fwd [m²/s]": m.density[0], "q lat [m²/s]": m.density[1],
                             "q turn [rad²/s]": m.density[2],
                             "fwd bias [m/s]": m.bias_per_s[0],
                             "turn bias [rad/s]": m.bias_per_s[2],
                             "turn measured": "yes" if m.turn_measured else "no (fallback)",
                             "heading offset [rad]": m.heading_offset,
                             "DR NEES": m.horizon_nees}
                            for k, m in self.odometry.items()])  # fmt: skip
        lines = [
            f"# Sensor models of {self.source}", "",
            "Measured against the recording's ground truth by `coopfg.datasets.calibration` "
            "(its docstring has the method); `*` is the pooled entry a pair or agent without "
            "its own uses. The estimators see (r - offset) / scale and are told the last "
            "std column; the odometry densities are q = inflation x (q0 + bias² T), T = "
            f"{self.horizon:g} s the longest gap between fixes; `DR NEES` is the mean position "
            "NEES of dead reckoning over T under q0 + bias² T, the inflation what brings it "
            "to 2 where it is above.", "",
            "## Ranges: r = offset + scale d + e", "",
            rng.to_markdown(index=False, floatfmt=".4g"), "",
            "## Odometry densities", "",
            odo.to_markdown(index=False, floatfmt=".3g"), "",
        ]  # fmt: skip
        if self.notes:
            lines += ["## Notes", "", *(f"- {n}" for n in self.notes), ""]
        return "\n".join(lines)


def pair_key(a: str, b: str) -> str:
    return "-".join(sorted((a, b)))


Interval = tuple[float, float]


def outside(rec: Recording, start: float, end: float) -> tuple[Interval, ...]:
    """The parts of ``rec``'s span [t0, t1] outside the evaluated segment (start, end]
    (absolute times): [t0, start] and (end, t1], the second starting at the first time
    after ``end``, so an event at ``end`` (the segment's own) is left out. Empty parts are
    dropped."""
    after = float(np.nextafter(end, np.inf))
    parts = ((rec.t0, min(start, rec.t1)), (max(after, rec.t0), rec.t1))
    return tuple((float(a), float(b)) for a, b in parts if b > a)


def pieces(rec: Recording, intervals: Sequence[Interval] | None) -> list[Recording]:
    """``rec`` cut to each of ``intervals`` (None: ``rec`` whole), the parts where every
    moving agent keeps two or more truth samples and, if it has odometry, two or more
    odometry samples: everything a fit may read."""
    if intervals is None:
        return [rec]
    out = []
    for a, b in intervals:
        part = rec.between(a, b)
        moving = [n for n in part.tracks if n not in part.static]
        if all(part.tracks[n].t.size >= 2 for n in moving) and all(
            o.t.size >= 2 for n, o in part.odometry.items() if n not in part.static
        ) and part.t1 > part.t0:
            out.append(part)
    return out


def span_text(rec: Recording, intervals: Sequence[Interval] | None) -> str:
    """The intervals as seconds after ``rec``'s start, e.g. '0-300 s and 600-900 s'."""
    parts = [(rec.t0, rec.t1)] if intervals is None else intervals
    return " and ".join(f"{a - rec.t0:.0f}-{b - rec.t0:.0f} s" for a, b in parts) or "nothing"


# --- measurement -------------------------------------------------------------------------


def range_fit(d: np.ndarray, r: np.ndarray) -> RangeModel:
    """The trimmed least-squares fit r = offset + scale d + e (module docstring); scale is
    fixed at 1 where the distances do not vary enough to tell it from the offset."""
    d, r = np.asarray(d, float), np.asarray(r, float)
    fit_scale = d.size >= 3 and float(np.ptp(d)) >= 1.0
    inliers = np.ones(d.size, bool)
    offset, scale = 0.0, 1.0
    for _ in range(20):
        if fit_scale:
            scale, offset = np.polyfit(d[inliers], r[inliers], 1)
        else:
            offset = float(np.mean(r[inliers] - d[inliers]))
        res = r - offset - scale * d
        sigma = 1.4826 * np.median(np.abs(res - np.median(res)))
        new = np.abs(res) <= OUTLIER_SIGMAS * max(sigma, 1e-6)
        if np.array_equal(new, inliers):
            break
        inliers = new
    std = float(res[inliers].std()) if inliers.sum() > 1 else float(np.abs(res).max())
    return RangeModel(scale=float(scale), offset=float(offset), std=max(std, 1e-3),
                      count=int(d.size), outliers=int((~inliers).sum()))  # fmt: skip


def pair_distances(rec: Recording, a: str, b: str) -> tuple[np.ndarray, np.ndarray]:
    """The true distances and the recorded ranges between ``a`` and ``b``, inside the span
    every moving agent has truth, without the ranges no estimator sees (not finite,
    negative, longer than ``Recording.range_limit``)."""
    ev = rec.pair_ranges(a, b)
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(ev.r) & (ev.r >= 0) & (ev.r <= rec.range_limit()[0])
    keep &= (ev.t >= rec.t0) & (ev.t <= rec.t1)
    t, r = ev.t[keep], ev.r[keep]
    d = np.linalg.norm(rec.tracks[a].at(t)[:, :2] - rec.tracks[b].at(t)[:, :2], axis=1)
    return d, r


def odometry_error(rec: Recording, agent: str, window: float) -> np.ndarray:
    """n = u^-1 (x_{k-1}^-1 x_k) over successive ``window`` windows (n, 3)."""
    t = np.arange(rec.t0, rec.t1, window)
    u = odometry_increments(rec, agent, t)[1:]
    truth = se2.increments_between(true_poses(rec, agent, t))[1:]
    return se2.between(u, truth)


def dead_reckoning_nees(rec: Recording, agent: str, density, horizon: float,
                        stride: float | None = None) -> np.ndarray:  # fmt: skip
    """The position NEES (2 dof) of dead reckoning over windows of ``horizon`` seconds
    starting every ``stride`` (default horizon / 8): each window starts at the true pose with
    zero covariance and is propagated through the odometry in ``NEES_STEP`` steps by the
    filters' own unicycle step, Sigma = diag(density) dt."""
    stride = stride or horizon / 8
    steps = max(1, int(round(horizon / NEES_STEP)))
    step = horizon / steps
    starts = np.arange(rec.t0, rec.t1 - horizon + 1e-9, stride)
    if starts.size == 0:
        return np.zeros(0)
    grid = starts[:, None] + step * np.arange(steps + 1)  # (W, steps+1)
    u = np.stack([odometry_increments(rec, agent, g) for g in grid])  # (W, steps+1, 3)
    truth = np.stack([true_poses(rec, agent, g) for g in grid])
    x = truth[:, 0].copy()
    P = np.zeros((x.shape[0], 3, 3))
    sigma = np.diag(np.asarray(density, float) * step)
    for k in range(1, steps + 1):
        x, F, Q = unicycle_step(x, u[:, k], sigma)
        P = F @ P @ np.swapaxes(F, -1, -2) + Q
    e = truth[:, -1, :2] - x[:, :2]
    return np.einsum("wi,wij,wj->w", e, np.linalg.inv(P[:, :2, :2]), e)


def _heading_differences(rec: Recording, agent: str) -> np.ndarray:
    """Direction of travel minus truth heading over the samples of ``rec`` where both the
    truth and the odometry move (:func:`heading_offset`)."""
    track, od = rec.tracks[agent], rec.odometry[agent]
    t = np.arange(rec.t0, rec.t1, 0.5)
    xy = track.at(t)[:, :2]
    step = np.diff(xy, axis=0)
    mid = t[:-1] + 0.25
    v = np.interp(mid, od.t, od.v)
    moving = (np.linalg.norm(step, axis=1) / 0.5 > MOVING_SPEED) & (np.abs(v) > MOVING_SPEED)
    travel = np.arctan2(step[:, 1], step[:, 0]) + np.where(v < 0, np.pi, 0.0)
    return (travel - track.heading_at(mid))[moving]


def heading_offset(rec: Recording, agent: str,
                   intervals: Sequence[Interval] | None = None) -> float:  # fmt: skip
    """The offset from the truth heading to the direction the true positions travel while
    the odometry drives forward (module docstring), over ``intervals`` of ``rec`` (None:
    all of it); 0 below ``HEADING_OFFSET_MIN``."""
    parts = [_heading_differences(p, agent) for p in pieces(rec, intervals)]
    diff = np.concatenate(parts) if parts else np.zeros(0)
    if diff.size < 10:
        return 0.0
    offset = float(np.arctan2(np.sin(diff).mean(), np.cos(diff).mean()))
    return offset if abs(offset) > HEADING_OFFSET_MIN else 0.0


def with_heading_offsets(rec: Recording, offsets: dict[str, float]) -> Recording:
    """``rec`` with ``offsets[agent]`` added to those agents' truth headings."""
    tracks = dict(rec.tracks)
    for a, off in offsets.items():
        if off:
            tracks[a] = replace(tracks[a], heading=np.unwrap(tracks[a].heading) + off)
    return replace(rec, tracks=tracks)


def _offset_notes(offsets: dict[str, float]) -> list[str]:
    return [f"{a}: its truth heading is {off:+.3f} rad from the direction its odometry "
            "drives: added to the truth heading" for a, off in offsets.items() if off]  # fmt: skip


def odometry_model(rec: Recording | Sequence[Recording], agents: list[str], horizon: float,
                   offset: float = 0.0) -> tuple[OdometryModel | None, list[str]]:  # fmt: skip
    """The odometry model of ``agents`` pooled (one agent: its own), and notes; ``rec``'s
    headings already corrected by their offsets (``offset`` is recorded). ``rec`` may be
    several parts of a recording (:func:`pieces`), pooled; None where they hold no
    ``SHORT_WINDOW`` window to fit on."""
    notes = []
    who = ", ".join(agents)
    parts = [rec] if isinstance(rec, Recording) else list(rec)
    n = np.concatenate([np.zeros((0, 3))] + [odometry_error(p, a, SHORT_WINDOW)
                                             for p in parts for a in agents])  # fmt: skip
    if n.shape[0] < 2:
        return None, notes
    q0 = n.var(axis=0) / SHORT_WINDOW
    bias = n.mean(axis=0) / SHORT_WINDOW
    rms_turn = float(np.sqrt(np.mean(n[:, 2] ** 2)))
    turn_measured = rms_turn > UNMEASURABLE_TURN
    if not turn_measured:
        q0[2], bias[2] = FALLBACK_TURN_DENSITY, 0.0
        notes.append(f"{who}: the heading truth is the odometry's own (turn error "
                     f"{rms_turn:.1e} rad rms), so the turn density cannot be measured: the "
                     f"documented default {FALLBACK_TURN_DENSITY:g} rad²/s is used")  # fmt: skip
    q0 = np.maximum(q0, DENSITY_FLOOR)
    q = q0 + bias**2 * horizon
    nees = np.concatenate([np.zeros(0)] + [dead_reckoning_nees(p, a, q, horizon)
                                           for p in parts for a in agents])  # fmt: skip
    mean_nees = float(nees.mean()) if nees.size else 0.0
    inflation = max(1.0, mean_nees / 2.0)
    if nees.size == 0:
        notes.append(f"{who}: the window is shorter than the {horizon:g} s horizon, so the "
                     "densities are not checked against dead reckoning")  # fmt: skip
    elif inflation > 1.0:
        notes.append(f"{who}: dead reckoning over {horizon:g} s had mean position NEES "
                     f"{mean_nees:.2f} under q0 + b²T; every density inflated by "
                     f"{inflation:.2f}")  # fmt: skip
    return OdometryModel(
        density=tuple(float(v) for v in inflation * q),
        white_density=tuple(float(v) for v in q0), inflation=inflation,
        bias_per_s=tuple(float(b) for b in bias), turn_measured=turn_measured,
        windows=int(nees.size), heading_offset=float(offset), horizon_nees=mean_nees,
    ), notes  # fmt: skip


def align_headings(rec: Recording, agents: list[str],
                   intervals: Sequence[Interval] | None = None):  # fmt: skip
    """``rec`` with each agent's truth heading offset to its odometry's convention
    (:func:`heading_offset`, measured on ``intervals`` of ``rec``, None: all of it), the
    offsets and a note for each one applied."""
    offsets = {a: heading_offset(rec, a, intervals) for a in agents
               if a not in rec.static and a in rec.odometry}  # fmt: skip
    return with_heading_offsets(rec, offsets), offsets, _offset_notes(offsets)


def calibrate(rec: Recording, agents: list[str] | None = None, horizon: float = 120.0,
              heading_offsets: dict[str, float] | None = None,
              intervals: Sequence[Interval] | None = None,
              fallback: SensorModels | None = None) -> SensorModels:  # fmt: skip
    """The sensor models of ``agents`` (default: all) measured on ``rec`` (module docstring):
    one range model per pair with ranges, one odometry model per moving agent with odometry,
    and the pooled entries. ``heading_offsets``: those already added to ``rec``'s truth
    headings (:func:`align_headings`; None: measured and added here). ``intervals``: the
    only times of ``rec`` the fit may read (absolute; None: all of it, e.g. :func:`outside`
    an evaluated segment). ``fallback``: the models an item takes where those data cannot
    fit it (the dataset family's defaults; None: no ranges at all is an error)."""
    names = list(rec.tracks if agents is None else agents)
    notes: list[str] = []
    fallbacks: list[str] = []
    if heading_offsets is None:
        rec, heading_offsets, notes = align_headings(rec, names, intervals)
    else:
        notes = _offset_notes(heading_offsets)
    parts = pieces(rec, intervals)
    where = "" if intervals is None else f" in {span_text(rec, intervals)}"
    span = max((p.t1 - p.t0 for p in parts), default=0.0)
    if span < 2 * horizon:
        horizon = span / 2
        what = "the recording spans" if intervals is None else "the longest part of the data spans"
        notes.append(f"{what} {span:.0f} s: dead-reckoning horizon {horizon:.0f} s")
    data = {}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if (a, b) not in rec.ranges and (b, a) not in rec.ranges:
                continue
            got = [pair_distances(p, a, b) for p in parts]
            d = np.concatenate([np.zeros(0)] + [dp for dp, _ in got])
            r = np.concatenate([np.zeros(0)] + [rp for _, rp in got])
            if d.size:
                data[(a, b)] = (d, r)
    if data:
        ranges = {POOLED: range_fit(np.concatenate([d for d, _ in data.values()]),
                                    np.concatenate([r for _, r in data.values()]))}  # fmt: skip
    elif fallback is not None:
        ranges = {POOLED: fallback.ranges[POOLED]}
        fallbacks.append(f"no ranges between two of {', '.join(names)}{where}: every pair "
                         f"takes the range model of {fallback.source}")  # fmt: skip
    else:
        raise DatasetError(f"{rec.name}: no ranges between two of {', '.join(names)}{where} "
                           "to calibrate on")  # fmt: skip
    for (a, b), (d, r) in data.items():
        if d.size >= MIN_RANGES:
            ranges[pair_key(a, b)] = range_fit(d, r)
        else:
            fallbacks.append(f"{a}-{b}: {d.size} ranges{where} (< {MIN_RANGES}): the pooled "
                             "fit is used")  # fmt: skip
    moving = [a for a in names if a not in rec.static and a in rec.odometry]
    odometry: dict[str, OdometryModel] = {}
    if moving:
        pooled, said = odometry_model(parts, moving, horizon)
        if pooled is not None:
            odometry[POOLED] = pooled
            notes += said if len(moving) > 1 else []
        for a in moving:
            own, said = odometry_model(parts, [a], horizon, heading_offsets.get(a, 0.0))
            if own is None:
                fallbacks.append(f"{a}: no {SHORT_WINDOW:g} s odometry window{where}: the "
                                 "pooled odometry model is used")  # fmt: skip
                continue
            odometry[a] = own
            notes += said
            if own.windows == 0:
                fallbacks.append(f"{a}: no {horizon:g} s window of dead reckoning{where}: its "
                                 "densities are not checked (inflation 1)")  # fmt: skip
    if POOLED not in odometry:
        if moving and fallback is not None:
            odometry[POOLED] = replace(fallback.odometry[POOLED], turn_measured=False)
            fallbacks.append(f"no odometry of {', '.join(moving)} to fit on{where}: the "
                             f"odometry model of {fallback.source}")  # fmt: skip
        else:
            d = DATASET_DEFAULTS["events"]
            q = (d["odom_q_forward"], d["odom_q_lateral"], d["odom_q_turn"])
            odometry[POOLED] = OdometryModel(q, turn_measured=False)
            which = "no agent has odometry" if not moving else "no odometry to fit on" + where
            notes.append(f"{which}: the events defaults stand for the odometry model")
            if moving:
                fallbacks.append(notes[-1])
    source = f"{rec.name} ({', '.join(names)})"
    if intervals is not None:
        source += f", fitted on {span_text(rec, intervals)} of the recording"
    return SensorModels(ranges, odometry, horizon=float(horizon), source=source,
                        notes=tuple(notes + fallbacks), fallbacks=tuple(fallbacks))  # fmt: skip


# --- reading a saved calibration ---------------------------------------------------------


def _number(v, where: str, lo: float, lo_open: bool = True) -> float:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or v < lo or (lo_open and v == lo):
        raise DatasetError(f"{where}: must be a finite number {'>' if lo_open else '>='} "
                           f"{lo:g} (got {v!r})")  # fmt: skip
    return float(v)


def _parse(d, where: str) -> SensorModels:
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise DatasetError(f"{where}: not a coopfg calibration (no \"format\": \"{FORMAT}\")")
    if "segments" in d and "ranges" not in d:
        raise DatasetError(f"{where}: holds the cross-fitted models of the halves of a window "
                           "(one set per half), not one set to apply: write one with "
                           "--calibrate-only")  # fmt: skip
    if d.get("version") != VERSION:
        raise DatasetError(f"{where}: version {d.get('version')!r}; this coopfg reads {VERSION}")
    out: dict[str, dict] = {}
    for part in ("ranges", "odometry"):
        entries = d.get(part)
        if not isinstance(entries, dict) or POOLED not in entries:
            raise DatasetError(f"{where}: {part}: must be an object with a pooled {POOLED!r} entry")
        out[part] = {}
        for name, e in entries.items():
            at = f"{where}: {part}.{name}"
            if not isinstance(e, dict):
                raise DatasetError(f"{at}: must be an object")
            if part == "ranges":
                out[part][name] = RangeModel(
                    scale=_number(e.get("scale"), f"{at}.scale", 0.0),
                    offset=_number(e.get("offset"), f"{at}.offset", -math.inf, False),
                    std=_number(e.get("std"), f"{at}.std", 0.0),
                    count=int(_number(e.get("count", 0), f"{at}.count", 0, False)),
                    outliers=int(_number(e.get("outliers", 0), f"{at}.outliers", 0, False)),
                )
            else:
                q = e.get("density")
                if not isinstance(q, list) or len(q) != 3:
                    raise DatasetError(f"{at}.density: must be [forward, lateral, turn] "
                                       f"(got {q!r})")  # fmt: skip
                q = tuple(_number(v, f"{at}.density", 0.0) for v in q)
                white = e.get("white_density", [0, 0, 0])
                bias = e.get("bias_per_s", [0, 0, 0])
                for key, v in (("white_density", white), ("bias_per_s", bias)):
                    if not isinstance(v, list) or len(v) != 3:
                        raise DatasetError(f"{at}.{key}: must be three numbers (got {v!r})")
                out[part][name] = OdometryModel(
                    density=q,
                    white_density=tuple(_number(v, f"{at}.white_density", 0, False)
                                        for v in white),
                    inflation=_number(e.get("inflation", 1.0), f"{at}.inflation", 0.0),
                    bias_per_s=tuple(_number(v, f"{at}.bias_per_s", -math.inf, False)
                                     for v in bias),
                    turn_measured=bool(e.get("turn_measured", True)),
                    windows=int(_number(e.get("windows", 0), f"{at}.windows", 0, False)),
                    heading_offset=_number(e.get("heading_offset", 0.0), f"{at}.heading_offset",
                                           -math.inf, False),
                    horizon_nees=_number(e.get("horizon_nees", 0.0), f"{at}.horizon_nees", 0,
                                         False),
                )  # fmt: skip
    lists = {}
    for key in ("notes", "fallbacks"):
        v = d.get(key, [])
        if not isinstance(v, list) or not all(isinstance(n, str) for n in v):
            raise DatasetError(f"{where}: {key}: must be a list of strings")
        lists[key] = tuple(v)
    return SensorModels(out["ranges"], out["odometry"],
                        horizon=_number(d.get("horizon_s", 120.0), f"{where}: horizon_s", 0.0),
                        source=str(d.get("source", "")), **lists)  # fmt: skip

