"""Configuration of scenarios and filters, validated in one place.

Every field carries its own documentation and allowed range in ``metadata``; the
command-line interface is generated from the same metadata, so a bad value gets the
same one-line message (naming the option and its allowed values) whether it comes from
Python or from the shell.

The values where the paper (Olawoye, Kilic, Gross) is silent are *choices*; they are
documented here, in the choices table of docs/estimators.md, and nowhere else.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

PATHS = ("circle", "rectangle", "donut")
PATH_CHOICES = (*PATHS, "random")


class ConfigError(ValueError):
    """An invalid configuration value: names the field, the allowed values and the value."""

    def __init__(self, name: str, allowed: str, value: Any):
        self.name = name
        self.allowed = allowed
        self.value = value
        super().__init__(f"{name}: {allowed} (got {value!r})")

    def with_name(self, name: str) -> ConfigError:
        """The same error, reported under another name (e.g. the CLI flag)."""
        return ConfigError(name, self.allowed, self.value)


def _spec(
    help: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    choices: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    return {"help": help, "lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices}


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:g}"


def describe_allowed(meta: dict[str, Any]) -> str:
    """Human-readable allowed range of a field, e.g. 'must be > 0' or 'one of a, b'."""
    if meta["choices"] is not None:
        return "must be one of " + ", ".join(meta["choices"])
    lo, hi = meta["lo"], meta["hi"]
    lo_txt = None if lo is None else (f"> {_num(lo)}" if meta["lo_open"] else f">= {_num(lo)}")
    if lo_txt and hi is not None:
        return f"must be {lo_txt} and <= {_num(hi)}"
    if lo_txt:
        return f"must be {lo_txt}"
    if hi is not None:
        return f"must be <= {_num(hi)}"
    return "any value"


def _check_field(f: dataclasses.Field, value: Any) -> None:
    meta = f.metadata
    allowed = describe_allowed(meta)
    if meta["choices"] is not None:
        if value not in meta["choices"]:
            raise ConfigError(f.name, allowed, value)
        return
    if f.type == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f.name, "must be True or False", value)
        return
    if isinstance(value, bool):  # True/False are ints to Python, never a number here
        raise ConfigError(f.name, "must be a number, not a boolean; " + allowed, value)
    if f.type in ("int",) and not isinstance(value, (int, np.integer)):
        raise ConfigError(f.name, "must be a whole number; " + allowed, value)
    if not isinstance(value, (int, float, np.integer, np.floating)) or not math.isfinite(value):
        raise ConfigError(f.name, "must be a finite number; " + allowed, value)
    lo, hi = meta["lo"], meta["hi"]
    if lo is not None and (value <= lo if meta["lo_open"] else value < lo):
        raise ConfigError(f.name, allowed, value)
    if hi is not None and value > hi:
        raise ConfigError(f.name, allowed, value)


class _Validated:
    """Mixin: validate every field against its metadata after construction."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            _check_field(f, getattr(self, f.name))
        self._check_relations()

    def _check_relations(self) -> None:  # pragma: no cover - overridden
        pass

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]


@dataclass(frozen=True)
class ScenarioConfig(_Validated):
    """The simulated world: geometry, motion, sensors and their noise (DESIGN section 4).

    Paper Table I fixes the area (200 x 200), range noise std (5), positioning noise std (3),
    initial velocity offset std (1), position offset (0..10), the three A2 paths, 400 epochs.
    Everything else below is a documented choice.
    """

    epochs: int = field(default=400, metadata=_spec("filter epochs per run", lo=1, hi=1_000_000))
    dt: float = field(default=1.0, metadata=_spec("epoch length [s]", lo=0, lo_open=True, hi=60))
    q: float = field(
        default=0.1,
        metadata=_spec(
            # the filters' model; also the truth's when truth_motion=cv
            "CV model's acceleration noise density [m^2/s^3] (truth's too with cv truth)",
            lo=0,
            lo_open=True,
            hi=100,
        ),
    )
    area: float = field(
        default=200.0, metadata=_spec("side of the square area [m]", lo=1, hi=100_000)
    )
    path: str = field(
        default="circle",
        metadata=_spec("A2's path; 'random' draws one per run", choices=PATH_CHOICES),
    )
    truth_motion: str = field(
        default="path",
        metadata=_spec(
            "truth: path (the geometric paths) or cv (drawn from the CV model)",
            choices=("path", "cv"),
        ),
    )
    # --- geometry and speeds (paper silent) ---
    a1_rect_width: float = field(
        default=120.0, metadata=_spec("A1 rectangle width [m]", lo=0, lo_open=True)
    )
    a1_rect_height: float = field(
        default=80.0, metadata=_spec("A1 rectangle height [m]", lo=0, lo_open=True)
    )
    a1_speed: float = field(default=2.0, metadata=_spec("A1 speed [m/s]", lo=0, hi=100))
    a2_speed: float = field(
        default=2.0, metadata=_spec("A2 speed along its path [m/s]", lo=0, hi=100)
    )
    circle_radius: float = field(
        default=40.0, metadata=_spec("A2 circle radius [m]", lo=0, lo_open=True)
    )
    a2_rect_width: float = field(
        default=100.0, metadata=_spec("A2 rectangle width [m]", lo=0, lo_open=True)
    )
    a2_rect_height: float = field(
        default=60.0, metadata=_spec("A2 rectangle height [m]", lo=0, lo_open=True)
    )
    donut_radius: float = field(
        default=40.0, metadata=_spec("donut base-circle radius [m]", lo=0, lo_open=True)
    )
    donut_ripple: float = field(
        default=6.0, metadata=_spec("donut ripple amplitude [m]", lo=0, hi=100_000)
    )
    donut_lobes: int = field(default=5, metadata=_spec("donut ripples per lap", lo=1, hi=100))
    # --- sensors ---
    range_std: float = field(
        default=5.0, metadata=_spec("range noise std [m] (paper: 5)", lo=0, hi=1000)
    )
    a2_fix_std: float = field(
        default=3.0, metadata=_spec("A2 positioning noise std [m] (paper: 3)", lo=0, hi=1000)
    )
    a1_fix_std: float = field(
        default=0.5, metadata=_spec("A1 positioning noise std [m]", lo=0, lo_open=True, hi=1000)
    )
    a2_fix_interval: int = field(
        default=10, metadata=_spec("epochs between A2 fixes (mean)", lo=1, hi=1_000_000)
    )
    a2_fix_schedule: str = field(
        default="periodic",
        metadata=_spec(
            # periodic: every a2_fix_interval epochs from a random phase; random: each epoch
            # with probability 1/a2_fix_interval
            "A2's fixes: periodic (random phase) or random (probability 1/interval)",
            choices=("periodic", "random"),
        ),
    )
    # --- initial conditions ---
    vel_offset_std: float = field(
        default=1.0, metadata=_spec("initial velocity offset std [m/s] (paper: 1)", lo=0, hi=100)
    )
    pos_offset_max: int = field(
        default=10,
        metadata=_spec("initial position offset, uniform 0..max [m] (paper: 10)", lo=0, hi=1000),
    )
    noise_levels: str = field(
        default="nominal",
        metadata=_spec(
            # nominal: every run has the stds above; pool: each run scales the range and A2
            # positioning stds by |z|, z ~ N(0,1) (the paper's randomized pool)
            "nominal (the stds above) or pool (scaled by |z|, z ~ N(0,1): the paper's)",
            choices=("nominal", "pool"),
        ),
    )
    # --- odometry (the unicycle motion model) ---
    odom_q_forward: float = field(
        default=0.01,
        metadata=_spec(
            # the unicycle model's, and the simulated odometry's
            "odometry noise density along the body [m^2/s] (unicycle model)",
            lo=0,
            lo_open=True,
            hi=100,
        ),
    )
    odom_q_lateral: float = field(
        default=0.001,
        metadata=_spec(
            "odometry noise density across the body [m^2/s]", lo=0, lo_open=True, hi=100
        ),
    )
    odom_q_turn: float = field(
        default=1e-4,
        metadata=_spec("odometry heading noise density [rad^2/s]", lo=0, lo_open=True, hi=10),
    )
    init_heading_std: float = field(
        default=0.1,
        metadata=_spec(
            "std of the initial heading error [rad] (unicycle model)", lo=0, lo_open=True, hi=3.2
        ),
    )
    model_std_floor: float = field(
        default=0.05,
        metadata=_spec(
            # keeps a 0-sigma pool run well-posed
            "smallest noise std a filter is told [m]",
            lo=0,
            lo_open=True,
            hi=100,
        ),
    )

    def _check_relations(self) -> None:
        if self.donut_ripple >= self.donut_radius:
            raise ConfigError(
                "donut_ripple", f"must be < donut_radius ({self.donut_radius:g} m)",
                self.donut_ripple,
            )  # fmt: skip
        for names, size in self.path_sizes().items():
            if size > self.area:
                name = next((n for n in names if self._given(n)), names[0])
                raise ConfigError(
                    name,
                    f"must keep the path within the {self.area:g} m area (the path is "
                    f"{size:g} m across)",
                    getattr(self, name),
                )

    def _given(self, name: str) -> bool:
        """Whether field ``name`` differs from its default (the one a user set)."""
        f = next(f for f in dataclasses.fields(self) if f.name == name)
        return getattr(self, name) != f.default

    def path_sizes(self) -> dict[tuple[str, ...], float]:
        """The extent [m] of each path along one axis, keyed by the fields that set it."""
        return {
            ("a1_rect_width",): self.a1_rect_width,
            ("a1_rect_height",): self.a1_rect_height,
            ("circle_radius",): 2 * self.circle_radius,
            ("a2_rect_width",): self.a2_rect_width,
            ("a2_rect_height",): self.a2_rect_height,
            ("donut_radius", "donut_ripple"): 2 * (self.donut_radius + self.donut_ripple),
        }

    def path_extents(self) -> dict[str, tuple[float, float]]:
        """Bounding-box size (width, height) of each path, keyed by its leading field."""
        d = 2 * (self.donut_radius + self.donut_ripple)
        c = 2 * self.circle_radius
        return {
            "a1_rect_width": (self.a1_rect_width, self.a1_rect_height),
            "circle_radius": (c, c),
            "a2_rect_width": (self.a2_rect_width, self.a2_rect_height),
            "donut_radius": (d, d),
        }

    @property
    def init_pos_var(self) -> float:
        """Per-axis variance of A2's initial position offset.

        The offset has magnitude k ~ U{0..max} in a uniform direction, so
        E[e e'] = E[k^2]/2 I: the filters start with exactly that covariance.
        """
        m = self.pos_offset_max
        return sum(k * k for k in range(m + 1)) / (m + 1) / 2 if m > 0 else self.model_std_floor**2

    @property
    def init_vel_var(self) -> float:
        """Per-axis variance of A2's initial velocity offset (std*|z| in a uniform direction)."""
        return max(self.vel_offset_std**2 / 2, self.model_std_floor**2)


@dataclass(frozen=True)
class FilterConfig(_Validated):
    """Tuning of the decentralized filters (DESIGN section 2).

    UT defaults alpha=1, beta=2, kappa=0 give lambda = 0 for the 5-D augmented state:
    W0m = 0, W0c = 2, Wi = 1/10, all weights non-negative so P* is positive semi-definite
    by construction, and sigma points at +-sqrt(5) sigma. The textbook alpha=1e-3 would give
    W0m ~ -1e6 (catastrophic cancellation, P* not guaranteed PSD).
    """

    ut_alpha: float = field(
        default=1.0, metadata=_spec("UT spread alpha", lo=0, lo_open=True, hi=1)
    )
    ut_beta: float = field(
        default=2.0,
        metadata=_spec("UT prior-knowledge beta (2 is optimal for Gaussians)", lo=0, hi=100),
    )
    ut_kappa: float = field(
        default=0.0,
        metadata=_spec(
            "UT secondary scaling kappa (n + kappa must be > 0)", lo=-5, lo_open=True, hi=100
        ),
    )
    fuse_range_with_fix: bool = field(
        default=False,
        metadata=_spec("also fuse the range in an epoch with an A2 fix (paper: no)"),
    )
    motion: str = field(
        default="cv",
        metadata=_spec(
            # cv: constant velocity, state [p, v]; unicycle: odometry-driven, [p, heading]
            "every estimator's motion model: cv ([p, v]) or unicycle ([p, heading])",
            choices=("cv", "unicycle"),
        ),
    )
    engine: str = field(
        default="auto",
        metadata=_spec(
            # numpy: the reference, batched; numba: the compiled kernels, tested equal (both
            # motion models, pair and teams); auto: numba if it imports
            "how the filters and central-ekf run: numpy, numba (tested equal) or auto",
            choices=("auto", "numpy", "numba"),
        ),
    )
    isam2_relinearize_threshold: float = field(
        default=1.0,
        metadata=_spec(
            "CV model: relinearize a variable whose step exceeds this [m, m/s]",
            lo=0,
            lo_open=True,
            hi=1000,
        ),
    )
    isam2_pose_relinearize_threshold: float = field(
        default=0.01,
        metadata=_spec(
            # Pose2 variables: metres and radians
            "unicycle model: relinearize a pose whose step exceeds this",
            lo=0,
            lo_open=True,
            hi=1000,
        ),
    )
    isam2_team_pose_relinearize_threshold: float = field(
        default=0.1,
        metadata=_spec(
            # each epoch settles, so a coarser threshold than the pair's costs no accuracy
            "the same on a team (each epoch settles)",
            lo=0,
            lo_open=True,
            hi=1000,
        ),
    )
    isam2_relinearize_skip: int = field(
        default=1, metadata=_spec("check for relinearization every n updates", lo=1, hi=1000)
    )
    isam2_iterations: int = field(
        default=1,
        metadata=_spec(
            # more converge the causal estimate to the MAP of the graph so far
            "updates per epoch (1: one Gauss-Newton step)",
            lo=1,
            hi=100,
        ),
    )
    isam2_team_iterations: int = field(
        default=20,
        metadata=_spec(
            # 1: only --isam2-iterations; one step diverges on mutual range-only teams
            "on a team: updates per epoch at most, until one relinearizes nothing",
            lo=1,
            hi=100,
        ),
    )
    isam2_relinearization_check: str = field(
        default="full",
        metadata=_spec(
            # full: among all variables at every update (time growing with the graph);
            # partial: from the top of the Bayes tree down (GTSAM's partial check)
            "where to look for variables to relinearize: all, or the tree's top",
            choices=("full", "partial"),
        ),
    )
    isam2_restart_check: float = field(
        default=0.0,
        metadata=_spec(
            # after a position fix whose NIS against iSAM2's posterior exceeds the
            # chi-square(2) quantile of this probability, re-solve the graph so far by batch
            # dogleg (from iSAM2's estimate and the agent's fix-anchored dead reckoning) and
            # restart iSAM2 from the optimum if it is clearly lower
            "re-solve in batch after a fix past this chi2(2) quantile (0: off)",
            lo=0,
            hi=0.999999,
        ),
    )
    isam2_descent_check: float = field(
        default=0.0,
        metadata=_spec(
            # after an epoch whose Gauss-Newton updates raised the graph's error by more than
            # half the chi-square(1) quantile of this probability, re-solve the graph so far
            # by batch dogleg from iSAM2's estimate and restart iSAM2 from the optimum if it
            # is clearly lower
            "re-solve in batch after an epoch that raised the error (0: off)",
            lo=0,
            hi=0.999999,
        ),
    )
    isam2_wildfire_threshold: float = field(
        default=0.001,
        metadata=_spec(
            # GTSAM's default; back-substitution stops where a delta changed by less, so
            # the estimate can be stale by up to it (coopfg dataset: 0, every change)
            "iSAM2 back-substitutes changes above this (0: every change)",
            lo=0,
            hi=1,
        ),
    )
    isam2_optimizer: str = field(
        default="gauss-newton",
        metadata=_spec(
            # GTSAM's ISAM2GaussNewtonParams or ISAM2DoglegParams (RISE's trust region)
            "iSAM2's step: one Gauss-Newton step, or Powell's dogleg (RISE)",
            choices=("gauss-newton", "dogleg"),
        ),
    )
    isam2_range_gate: float = field(
        default=0.0,
        metadata=_spec(
            # the graph's own gate: a range whose NIS against iSAM2's estimate and joint
            # marginal exceeds the chi-square(1) quantile stays out of the graph for good;
            # off by default, since a gate that a wrong mode drives throws away the ranges
            # that would correct it (issue #31); the robust kernel bounds outliers instead
            "the graph leaves out a range past this chi2(1) quantile (0: every range in)",
            lo=0,
            hi=0.999999,
        ),
    )
    isam2_huber_k: float = field(
        default=0.0,
        metadata=_spec("Huber threshold of the range factors [sigmas] (0: Gaussian)", lo=0, hi=100),
    )
    range_gate: float = field(
        default=0.0,
        metadata=_spec(
            # every filter (the graph has its own, --isam2-range-gate): a range whose NIS
            # against the prediction exceeds the chi-square(1) quantile of this probability
            # is rejected and counted
            "a filter rejects a range past this chi2(1) quantile of its NIS (0: off)",
            lo=0,
            hi=0.999999,
        ),
    )
    omega_iterations: int = field(
        default=40,
        metadata=_spec(
            "SCI's omega search: bisection steps (bracket 2^-n)",
            lo=5,
            hi=200,
        ),
    )
    pf_particles: int = field(
        default=8000,
        metadata=_spec(
            # pf (coopfg.baselines.pf): particles per run; the default's check (pooled RMSE
            # moves < 1% when they double) is in the module's docstring
            "pf: particles per run",
            lo=100,
            hi=1_000_000,
        ),
    )
    pf_outlier_share: float = field(
        default=0.0,
        metadata=_spec(
            # pf: the least share of ranges from the broad component of its range
            # likelihood (a mixture in place of a gate); a recording's measured share
            # (its fitted sensor models) where larger; 0 and no measured share: the exact
            # model of a simulation
            "pf: least outlier share of its range likelihood (more where measured)",
            lo=0,
            hi=0.5,
        ),
    )
    split_rule: str = field(
        default="private",
        metadata=_spec(
            # between agents (a team, and the pair's A1 and A2; coopfg.estimators.split_schedule):
            # private, only what no partner can hold yet (issue #28); legacy, the rule before
            # it (an agent's own information, and what it fused of its partners' independent
            # parts, stay independent after they were broadcast; optimistic on mutual teams)
            "what SCI takes as independent: private (#28) or legacy (optimistic)",
            choices=("private", "legacy"),
        ),
    )


def brief_allowed(meta: dict[str, Any]) -> str:
    """The allowed values, briefly (for a help line): 'in (0, 60]', '> 0', 'a|b'."""
    if meta["choices"] is not None:
        return "|".join(meta["choices"])
    lo, hi = meta["lo"], meta["hi"]
    if lo is not None and hi is not None:
        return f"in {'(' if meta['lo_open'] else '['}{_num(lo)}, {_num(hi)}]"
    if lo is not None:
        return f"{'>' if meta['lo_open'] else '>='} {_num(lo)}"
    return "any value" if hi is None else f"<= {_num(hi)}"


def field_help(f: dataclasses.Field, default=None) -> str:
    """A field's 'help; allowed values; default: x' text, for the CLI and docs; ``default``
    where a command sets its own (``coopfg dataset``'s gate, say)."""
    shown = f.default if default is None else default
    return f"{f.metadata['help']}; {brief_allowed(f.metadata)}; default: {shown}"
