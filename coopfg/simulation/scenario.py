"""The pair's scenario: truth and measurements of A1 and A2 (DESIGN section 4), as the
pair's estimators read them, and the parts every simulation shares (paths, CV truth,
headings, odometry).

Runs are batched: every array has the run index first. Epochs are indexed k = 0..K, with
k = 0 the initial time (no measurement) and k = 1..K the filter epochs, so
``truth2[:, k]`` and ``ranges[:, k]`` belong together.

One generator makes every simulated run: :func:`coopfg.simulation.team.generate_team`; the
pair is its team of two, and :func:`coopfg.simulation.pair.generate` shows it as a
:class:`Scenario` (its random numbers, its pool: :mod:`coopfg.simulation.pair`). Recordings
are read into the same :class:`Scenario` (:mod:`coopfg.datasets.scenario`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from coopfg.config import PATHS, ScenarioConfig
from coopfg.simulation import paths, se2
from coopfg.simulation.models import ConstantVelocity, cv_transitions


@dataclass
class Scenario:
    """Truth and measurements of R runs of K epochs (arrays indexed [run, epoch, ...]).

    ``range_mask``, ``fix1_mask`` and ``fix2_mask`` say where a measurement was reported;
    ``ranges`` and ``fix*`` hold NaN elsewhere. A reported value that is NaN, infinite or
    (for a range) negative is unusable: ``usable_*`` leave it out, ``skipped_counts`` counts
    it. The ``*_std`` arrays are the true noise stds of each run; the filters are told
    ``model_*_std`` (floored at ``config.model_std_floor``).
    """

    config: ScenarioConfig
    seed: int
    run_index: np.ndarray  # (R,)
    t: np.ndarray  # (K+1,)
    truth1: np.ndarray  # (R, K+1, 4)
    truth2: np.ndarray  # (R, K+1, 4)
    ranges: np.ndarray  # (R, K+1)
    range_mask: np.ndarray  # (R, K+1) bool: a range was reported
    range_std: np.ndarray  # (R,)
    fix1: np.ndarray  # (R, K+1, 2)
    fix1_mask: np.ndarray  # (R, K+1) bool
    fix1_std: np.ndarray  # (R,)
    fix2: np.ndarray  # (R, K+1, 2)
    fix2_mask: np.ndarray  # (R, K+1) bool
    fix2_std: np.ndarray  # (R,)
    x1_0: np.ndarray  # (R, 4) A1's initial estimate
    P1_0: np.ndarray  # (R, 4, 4)
    x2_0: np.ndarray  # (R, 4) A2's initial estimate
    P2_0: np.ndarray  # (R, 4, 4)
    z_range: np.ndarray  # (R,) range-noise factor
    z_pos: np.ndarray  # (R,) positioning-noise factor
    z_vel: np.ndarray  # (R,) velocity-offset factor
    pos_offset: np.ndarray  # (R,) initial position offset [m]
    path: np.ndarray  # (R,) index into config.PATHS
    # --- odometry, for the unicycle motion model (None: the scenario has none) ---
    #: body-frame pose increments [dx, dy, dtheta] measured over (t_{k-1}, t_k], (R, K+1, 3)
    odom1: np.ndarray | None = None
    odom2: np.ndarray | None = None
    heading1: np.ndarray | None = None  # (R, K+1) true headings [rad], continuous
    heading2: np.ndarray | None = None
    heading1_0: np.ndarray | None = None  # (R,) the filters' initial heading estimates
    heading2_0: np.ndarray | None = None
    #: agents (1, 2) that never move, such as a beacon
    static_agents: tuple[int, ...] = ()
    #: the unicycle model's odometry densities [fwd, lat, turn] of A1 and A2, measured on a
    #: recording (None: ``config.odom_q_*`` for both)
    odom_density: tuple[tuple[float, float, float], ...] | None = None
    #: the epoch index where each segment starts (:meth:`concatenate`; one segment: (0,)):
    #: epochs of different segments were estimated apart, each from its own start
    segments: tuple[int, ...] = (0,)

    #: the fields indexed [run, epoch, ...] (what :meth:`concatenate` joins)
    EPOCH_FIELDS: ClassVar[tuple[str, ...]] = (
        "truth1", "truth2", "ranges", "range_mask", "fix1", "fix1_mask", "fix2", "fix2_mask",
        "odom1", "odom2", "heading1", "heading2",
    )  # fmt: skip

    @property
    def runs(self) -> int:
        return self.truth2.shape[0]

    @property
    def epochs(self) -> int:
        return self.truth2.shape[1] - 1

    @property
    def model_range_std(self) -> np.ndarray:
        return np.maximum(self.range_std, self.config.model_std_floor)

    @property
    def model_fix2_std(self) -> np.ndarray:
        return np.maximum(self.fix2_std, self.config.model_std_floor)

    @property
    def model_fix1_std(self) -> np.ndarray:
        return np.maximum(self.fix1_std, self.config.model_std_floor)

    def usable_ranges(self) -> np.ndarray:
        r = self.ranges
        with np.errstate(invalid="ignore"):
            return self.range_mask & np.isfinite(r) & (r >= 0)

    def usable_fix1(self) -> np.ndarray:
        return self.fix1_mask & np.isfinite(self.fix1).all(axis=-1)

    def usable_fix2(self) -> np.ndarray:
        return self.fix2_mask & np.isfinite(self.fix2).all(axis=-1)

    def skipped_counts(self) -> dict[str, int]:
        """Reported measurements that no estimator may fuse (NaN, infinite, negative range)."""
        return {
            "ranges": int((self.range_mask & ~self.usable_ranges()).sum()),
            "fix1": int((self.fix1_mask & ~self.usable_fix1()).sum()),
            "fix2": int((self.fix2_mask & ~self.usable_fix2()).sum()),
        }

    def transitions(self) -> tuple[np.ndarray, np.ndarray]:
        """F_k and Q_k (K+1, 4, 4) of the step from epoch k-1 to epoch k, from the epoch
        times ``t``: one matrix on a simulated grid, one per gap for recorded events, which
        are thus applied at their own timestamps (index 0 is unused: identity and zero)."""
        return cv_transitions(self.t, self.config.q)

    def path_names(self) -> np.ndarray:
        return np.asarray(PATHS)[self.path]

    def at_epochs(self, idx) -> Scenario:
        """The same runs on the epochs ``idx`` only (epoch 0 must stay first): a grid whose
        gaps are no longer equal, as recorded events are."""
        idx = np.asarray(idx)
        if idx.size < 2 or idx[0] != 0 or np.any(np.diff(idx) <= 0):
            raise ValueError("at_epochs: indices must start at 0 and increase")
        K1 = self.t.size
        values = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "t":
                v = v[idx]
            elif f.name in ("odom1", "odom2") and v is not None:
                # the increment over a longer gap is the composition of the ones inside it
                v = se2.increments_between(se2.accumulate(v)[:, idx])
            elif isinstance(v, np.ndarray) and v.ndim >= 2 and v.shape[1] == K1:
                v = v[:, idx]
            values[f.name] = v
        values["config"] = dataclasses.replace(self.config, epochs=int(idx.size - 1))
        # a segment starts at the first kept epoch at or after its own start
        kept = (int(np.searchsorted(idx, s)) for s in self.segments[1:])
        values["segments"] = tuple(sorted({0, *(k for k in kept if k < idx.size)}))
        return Scenario(**values)

    @classmethod
    def concatenate(cls, parts: Sequence[Scenario]) -> Scenario:
        """The segments ``parts`` (the same runs, one after the other in time) as one
        scenario to evaluate: the epoch arrays joined along the epoch axis, every part after
        the first without its epoch 0 (its prior, no measurement), ``segments`` the epoch
        index where each part starts (its epoch 1). Everything not per epoch (the initial
        estimates, the noise stds, the odometry densities, the config but its epoch count)
        is the first part's: the result is for evaluating estimates made on each part apart
        (:meth:`coopfg.estimators.base.Estimates.concatenate`), not for running an
        estimator across the joins, where each part restarted."""
        return concatenate_segments(cls, parts, {f: 1 for f in cls.EPOCH_FIELDS})

    def from_epoch(self, k: int) -> Scenario:
        """The scenario from its epoch ``k`` on (:func:`epochs_from`)."""
        return epochs_from(self, k, {f: 1 for f in self.EPOCH_FIELDS})

    def decentralized_measurements(self, fuse_range_with_fix: bool = False) -> Scenario:
        """The measurement set the decentralized filters use: without a range in an epoch
        where A2 has a usable fix (the paper's rule), unless ``fuse_range_with_fix``.
        Centralized estimators run on it to compare with those filters on the same data."""
        if fuse_range_with_fix:
            return self
        return dataclasses.replace(self, range_mask=self.range_mask & ~self.usable_fix2())

    def subset(self, idx) -> Scenario:
        """The runs ``idx`` (an index array or slice) as a scenario of their own."""
        values = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray) and f.name != "t":
                v = v[idx]
            values[f.name] = v
        return Scenario(**values)


def join_epochs(arrays: Sequence[np.ndarray], axis: int = 1) -> np.ndarray:
    """Arrays of consecutive segments joined along their epoch ``axis``, every one after the
    first without its epoch 0 (a segment's start, which holds no measurement)."""
    tail = [np.take(a, np.arange(1, a.shape[axis]), axis=axis) for a in arrays[1:]]
    return np.concatenate([arrays[0], *tail], axis=axis)


def add_counts(counts: Sequence[dict[str, int]]) -> dict[str, int]:
    """Counts per kind (skipped, rejected measurements, restarts) of consecutive segments,
    added up (every kind any of them has, in the order they first appear)."""
    out: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            out[k] = out.get(k, 0) + int(v)
    return out


def concatenate_segments(cls, parts, axes: dict[str, int]):
    """:meth:`Scenario.concatenate` for a pair or a team (``axes``: the epoch axis of each
    epoch field)."""
    parts = list(parts)
    if not parts:
        raise ValueError("concatenate: no parts")
    first = parts[0]
    for prev, p in zip(parts[:-1], parts[1:], strict=True):
        if not np.array_equal(p.run_index, first.run_index) or p.seed != first.seed:
            raise ValueError("concatenate: the parts must hold the same runs")
        if p.t[0] < prev.t[-1]:
            raise ValueError("concatenate: each part must start where the one before ended")
    values = {f.name: getattr(first, f.name) for f in fields(first)}
    values["t"] = np.concatenate([first.t, *(p.t[1:] for p in parts[1:])])
    for name, axis in axes.items():
        arrays = [getattr(p, name) for p in parts]
        if any(a is None for a in arrays):
            if not all(a is None for a in arrays):
                raise ValueError(f"concatenate: {name} is missing in some parts only")
            continue
        values[name] = join_epochs(arrays, axis)
    starts, k = [0], first.t.size
    for p in parts[1:]:
        starts.append(k)
        k += p.t.size - 1
    values["segments"] = tuple(starts)
    values["config"] = dataclasses.replace(first.config, epochs=int(values["t"].size - 1))
    return cls(**values)


def epochs_from(obj, k: int, axes: dict[str, int]):
    """A pair or team scenario from its epoch ``k`` on, epoch ``k`` its new epoch 0 (every
    epoch field sliced along its axis in ``axes``, the times and the epoch count with them):
    the part of a run that is evaluated where the run began before it
    (:mod:`coopfg.runners.recording`). Like a joined scenario it is for evaluating estimates
    (:meth:`coopfg.estimators.base.Estimates.from_epoch`), not for running an estimator:
    its initial estimates are still those of the run's start."""
    if not 0 <= k < obj.t.size - 1:
        raise ValueError(f"from_epoch: epoch {k} leaves no epoch of {obj.t.size - 1}")
    values = {f.name: getattr(obj, f.name) for f in fields(obj)}
    values["t"] = obj.t[k:]
    for name, axis in axes.items():
        if values[name] is not None:
            values[name] = np.take(values[name], np.arange(k, obj.t.size), axis=axis)
    values["segments"] = (0,)
    values["config"] = dataclasses.replace(obj.config, epochs=int(obj.t.size - 1 - k))
    return type(obj)(**values)


def run_rng(seed: int, run_index: int) -> np.random.Generator:
    """The generator of one run: independent of every other run and of batching."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(run_index),)))


def box_centres(u: np.ndarray, extent: tuple[float, float], area: float) -> np.ndarray:
    """Map uniforms (R, 2) to centres that keep a path of size ``extent`` inside the area."""
    half = np.asarray(extent) / 2
    return half + u * (area - 2 * half)


def geometric_path(cfg: ScenarioConfig, name: str, centre_u: np.ndarray, phase: np.ndarray,
                   t: np.ndarray, speed: float):  # fmt: skip
    """Position and velocity (R, K+1, 2) of the path ``name`` ('circle', 'rectangle',
    'donut' with A2's sizes, or 'a1-rectangle', A1's), its centre from the uniforms
    ``centre_u`` (R, 2) kept inside the area, its start from ``phase`` (R,)."""
    ext = cfg.path_extents()
    if name == "a1-rectangle":
        c = box_centres(centre_u, (cfg.a1_rect_width, cfg.a1_rect_height), cfg.area)
        return paths.rectangle(c, phase, t, cfg.a1_rect_width, cfg.a1_rect_height, speed)
    if name == "circle":
        c = box_centres(centre_u, ext["circle_radius"], cfg.area)
        return paths.circle(c, phase, t, cfg.circle_radius, speed)
    if name == "rectangle":
        c = box_centres(centre_u, ext["a2_rect_width"], cfg.area)
        return paths.rectangle(c, phase, t, cfg.a2_rect_width, cfg.a2_rect_height, speed)
    c = box_centres(centre_u, ext["donut_radius"], cfg.area)
    return paths.donut(c, phase, t, cfg.donut_radius, cfg.donut_ripple, cfg.donut_lobes, speed)


def cv_truth(x0: np.ndarray, noise: np.ndarray, model: ConstantVelocity) -> np.ndarray:
    """x_{k+1} = F x_k + w_k with w_k = chol(Q) n_k; x0 (R, 4), noise (R, K, 4)."""
    L = np.linalg.cholesky(model.Q)
    out = np.empty((x0.shape[0], noise.shape[1] + 1, 4))
    out[:, 0] = x0
    for k in range(noise.shape[1]):
        out[:, k + 1] = out[:, k] @ model.F.T + noise[:, k] @ L.T
    return out


def true_heading(truth: np.ndarray) -> np.ndarray:
    """Heading of the velocity (R, K+1), continuous; where an agent stands still (speed
    below 1 mm/s) it keeps its last heading."""
    v = truth[..., 2:4]
    moving = np.linalg.norm(v, axis=-1) > 1e-3
    h = np.arctan2(v[..., 1], v[..., 0])
    for k in range(1, h.shape[1]):
        h[:, k] = np.where(moving[:, k], h[:, k], h[:, k - 1])
    return np.unwrap(h, axis=1)


def simulated_odometry(truth: np.ndarray, heading: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """u_k = (x_{k-1}^-1 x_k) * n_k: the true pose increments with body-frame noise n_k, so
    that x_k = x_{k-1} u_k n_k^-1, the unicycle model (:mod:`coopfg.simulation.motion`) exactly."""
    poses = np.concatenate([truth[..., :2], heading[..., None]], axis=-1)
    u = se2.compose(se2.increments_between(poses), noise)
    u[:, 0] = 0.0
    return u
