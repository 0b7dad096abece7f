"""Teams: N >= 2 agents ranging to each other over a lossy communication graph.

A team is described by a :class:`TeamSpec` (its agents, its ranging graph, its
communication loss) and simulated by :func:`generate_team` into a :class:`TeamScenario`,
whose arrays are indexed [run, agent, epoch, ...] (ranges: [run, link, epoch]). The pair
of the paper is the team of two with A1 anchored every epoch and one one-way link from A2
to A1 (:func:`pair_spec`), drawn as the pair always was; :mod:`coopfg.simulation.pair`
generates it (a :class:`TeamScenario` marked ``pair``).

**Ranging graph.** A link (from, to) is one range measured by ``from``; ``mutual``: both
ends fuse it (each with the other's broadcast), ``one-way``: only ``from`` does. Per link:
a range every ``every`` epochs (random phase), lost with probability ``drop``, and only
while the true distance is at most ``max_range``. Shorthands on the agents in order:
``all`` every pair, ``ring`` i - i+1 and the last with the first, ``star`` the first with
every other, ``chain`` i - i+1; each link (i, j), i < j, is measured by j.

**Communication.** Each epoch every agent broadcasts its estimate; the broadcast from j to
i is lost with probability ``comm_drop``, independently per directed link and epoch, and
i then cannot fuse the ranges it shares with j in that epoch. Centralized estimators see
every measurement (they are the reference of what the data allow).

**Common random numbers.** Run i of seed s draws agent a's numbers from
``SeedSequence(s, spawn_key=(i, 1, a))``, link e's from ``(i, 2, e)`` and the directed
broadcast j -> i from ``(i, 3, j, i)``, each in a fixed order and whatever the
configuration: a run's data depend only on (spec, config, seed, i), never on chunking,
workers or the estimators run, and adding an agent or a link leaves the others' draws as
they were.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import ClassVar

import numpy as np

from coopfg.config import PATHS, ConfigError, ScenarioConfig
from coopfg.simulation import se2
from coopfg.simulation.models import ConstantVelocity, cv_transitions
from coopfg.simulation.scenario import (
    concatenate_segments,
    cv_truth,
    epochs_from,
    geometric_path,
    run_rng,
    simulated_odometry,
    true_heading,
)

TEAM_PATHS = (*PATHS, "a1-rectangle", "random", "static", "cv")
FIX_SCHEDULES = ("every", "periodic", "random", "never")
TOPOLOGIES = ("all", "ring", "star", "chain")
DIRECTIONS = ("mutual", "one-way")
#: most agents a team may have (the joint state of the centralized estimators is 4 N wide)
MAX_AGENTS = 64

# per-agent uniforms, in this order (append only)
_U_CX, _U_CY, _U_PHASE, _U_PATH, _U_FIX_PHASE, _U_OFFSET, _U_OFFSET_DIR, _U_VEL_DIR = range(8)
_N_AGENT_UNIFORMS = 8


@dataclass(frozen=True)
class AgentSpec:
    """One agent: its path, fix schedule and fix noise.

    ``path``: 'circle', 'rectangle', 'donut' (the scenario's A2 path sizes), 'a1-rectangle'
    (the pair's A1 rectangle, ``a1_rect_*``), 'random' (one of
    the three per run), 'static' (placed uniformly at random in the area, never moving: a
    beacon) or 'cv' (truth drawn from the CV model, starting as a circle would). With
    ``ScenarioConfig.truth_motion='cv'`` every moving agent's truth is a CV draw.
    ``fix``: 'every' epoch, 'periodic' every ``fix_period`` epochs (random phase),
    'random' with probability ``fix_probability`` per epoch, or 'never'. An agent fixed
    every epoch is an *anchor*: it starts as A1 does (truth plus its fix noise), the
    others as A2 does (the scenario's position and velocity offsets).
    """

    name: str
    path: str = "circle"
    fix: str = "random"
    fix_period: int = 10
    fix_probability: float = 0.1
    fix_std: float = 5.0
    speed: float = 1.0

    def __post_init__(self) -> None:
        """The ranges the team file and the options allow (ConfigError names the field)."""
        if self.path not in TEAM_PATHS:
            raise ConfigError("path", "must be one of " + ", ".join(TEAM_PATHS), self.path)
        if self.fix not in FIX_SCHEDULES:
            raise ConfigError("fix", "must be one of " + ", ".join(FIX_SCHEDULES), self.fix)
        check_number("fix_period", self.fix_period, 1, 1_000_000, integer=True)
        check_number("fix_probability", self.fix_probability, 0, 1, lo_open=True)
        check_number("fix_std", self.fix_std, 0, 10_000)
        check_number("speed", self.speed, 0, 100)

    @property
    def anchor(self) -> bool:
        return self.fix == "every"


def check_number(name: str, v, lo: float, hi: float, integer: bool = False,
                 lo_open: bool = False, hi_open: bool = False) -> None:  # fmt: skip
    """ConfigError unless lo <= v <= hi (open where said), a whole number if ``integer``."""
    kind = "a whole number" if integer else "a number"
    allowed = (f"must be {kind} {'>' if lo_open else '>='} {lo:g} and "
               f"{'<' if hi_open else '<='} {hi:g}")  # fmt: skip
    ok = isinstance(v, (int, np.integer)) if integer else isinstance(v, (int, float, np.number))
    if isinstance(v, bool) or not ok or not (lo <= v <= hi) or (lo_open and v == lo) \
            or (hi_open and v == hi):  # fmt: skip
        raise ConfigError(name, allowed, v)


@dataclass(frozen=True)
class LinkSpec:
    """One ranging link: ``source`` measures the range to ``target`` (indices)."""

    source: int
    target: int
    mutual: bool = True
    every: int = 1
    drop: float = 0.0
    max_range: float = float("inf")

    def __post_init__(self) -> None:
        check_number("every", self.every, 1, 1_000_000, integer=True)
        check_number("drop", self.drop, 0, 1, hi_open=True)
        check_number("max_range", self.max_range, 0, float("inf"), lo_open=True)


@dataclass(frozen=True)
class TeamSpec:
    """A team: its agents, its ranging links and the broadcast loss probability."""

    agents: tuple[AgentSpec, ...]
    links: tuple[LinkSpec, ...]
    comm_drop: float = 0.0
    #: how the random numbers are drawn (:func:`generate_team`): 'team', a stream per agent,
    #: link and directed broadcast; 'paper', the pair's one stream per run in the order the
    #: paper's pair has always drawn them (:func:`pair_spec`; a team of two, the first an
    #: anchor, one lossless link that the second measures), so that the pair's numbers are
    #: those of every earlier version
    draws: str = "team"

    def __post_init__(self) -> None:
        names = [a.name for a in self.agents]
        check_number("comm_drop", self.comm_drop, 0, 1)
        if self.draws not in ("team", "paper"):
            raise ConfigError("draws", "must be 'team' or 'paper'", self.draws)
        if self.draws == "paper" and not _is_pair_shape(self):
            raise ConfigError("draws", "'paper' is the pair's: two agents, the first an "
                              "anchor, one lossless link every epoch that the second measures",
                              "paper")  # fmt: skip
        if not 2 <= len(names) <= MAX_AGENTS:
            raise ConfigError("agents", f"a team has 2 to {MAX_AGENTS} agents", len(names))
        if len(set(names)) != len(names):
            raise ConfigError("agents", "every agent needs its own name", names)
        seen = set()
        for link in self.links:
            a, b = link.source, link.target
            if a == b or not (0 <= a < len(names) and 0 <= b < len(names)):
                raise ConfigError("links", "a link joins two different agents of the team",
                                  (a, b))  # fmt: skip
            if frozenset((a, b)) in seen:
                raise ConfigError("links", "each pair of agents has at most one link",
                                  (names[a], names[b]))  # fmt: skip
            seen.add(frozenset((a, b)))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.agents)

    @property
    def anchors(self) -> np.ndarray:
        return np.array([a.anchor for a in self.agents])

    @property
    def moving_others(self) -> tuple[str, ...]:
        """The agents that move and are no anchor (whose estimates the paper's tables bin)."""
        return tuple(a.name for a in self.agents if not a.anchor and a.path != "static")

    def to_dict(self) -> dict:
        """The team as plain data (``run_info.json``, a sweep's fingerprint). A link without
        a range limit (``max_range`` infinite, the default) has ``max_range`` None, JSON's
        null: no limit, said as such rather than as an infinity JSON cannot hold."""
        out = dataclasses.asdict(self)
        for link in out["links"]:
            if link["max_range"] == float("inf"):
                link["max_range"] = None
        if out["draws"] == "team":  # the default, as every team was written before it
            del out["draws"]
        return out


def _is_pair_shape(spec: TeamSpec) -> bool:
    """Two agents, the first an anchor, one lossless link every epoch, measured by the second
    (one-way) with no range limit: the shape the paper's pair draws can fill."""
    if len(spec.agents) != 2 or len(spec.links) != 1 or spec.comm_drop != 0:
        return False
    (lk,) = spec.links
    return (spec.agents[0].anchor and not spec.agents[1].anchor and not lk.mutual
            and (lk.source, lk.target) == (1, 0) and lk.every == 1 and lk.drop == 0
            and lk.max_range == float("inf"))  # fmt: skip


def _has_pair_shape(team: TeamScenario) -> bool:
    """Whether a team's runs have the paper's pair's shape (as :func:`_is_pair_shape` says of
    a spec): two agents, agent 0 the anchor, one one-way link measured by agent 1."""
    return (team.truth.shape[1] == 2 and team.anchors.tolist() == [True, False]
            and np.asarray(team.links).tolist() == [[1, 0]]
            and not np.asarray(team.mutual).any())  # fmt: skip


def pair_spec(config: ScenarioConfig) -> TeamSpec:
    """The paper's pair as a team: A1 the anchor on its rectangle, A2 on ``config.path``
    with its sporadic fixes, one one-way link that A2 measures, drawn as the pair always was
    (``draws='paper'``)."""
    return dataclasses.replace(team_from_options(config, 2, 1, "all", mutual=False),
                               draws="paper")  # fmt: skip


def topology_pairs(n: int, topology: str) -> list[tuple[int, int]]:
    """The links (source, target) of a shorthand on n agents: each (i, j), i < j, measured
    by j (so with the anchors first, the others range to them)."""
    if topology == "all":
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    elif topology == "ring":
        pairs = [(i, i + 1) for i in range(n - 1)] + ([(0, n - 1)] if n > 2 else [])
    elif topology == "star":
        pairs = [(0, j) for j in range(1, n)]
    elif topology == "chain":
        pairs = [(i, i + 1) for i in range(n - 1)]
    else:
        raise ConfigError("topology", "must be one of " + ", ".join(TOPOLOGIES), topology)
    return [(j, i) for i, j in pairs]


def team_from_options(
    config: ScenarioConfig,
    agents: int,
    anchors: int = 1,
    topology: str = "all",
    mutual: bool = True,
    max_range: float = float("inf"),
    comm_drop: float = 0.0,
) -> TeamSpec:
    """The common team of the command line (``--agents N --anchors K ...``): agents
    A1..AN, the first K anchors fixed every epoch on A1's rectangle (``a1_*`` settings),
    the others on ``config.path`` with A2's sporadic fixes (``a2_fix_*``)."""
    if not 0 <= anchors <= agents:
        raise ConfigError("anchors", f"must be between 0 and --agents ({agents})", anchors)
    if config.a2_fix_schedule == "periodic":
        other = {"fix": "periodic", "fix_period": config.a2_fix_interval}
    else:
        other = {"fix": "random", "fix_probability": 1.0 / config.a2_fix_interval}
    specs = []
    for i in range(agents):
        if i < anchors:
            specs.append(AgentSpec(f"A{i + 1}", "a1-rectangle", "every", fix_std=config.a1_fix_std,
                                   speed=config.a1_speed))  # fmt: skip
        else:
            specs.append(AgentSpec(f"A{i + 1}", config.path, fix_std=config.a2_fix_std,
                                   speed=config.a2_speed, **other))  # fmt: skip
    links = tuple(
        LinkSpec(s, t, mutual=mutual, max_range=max_range)
        for s, t in topology_pairs(agents, topology)
    )
    return TeamSpec(tuple(specs), links, comm_drop)


@dataclass
class TeamScenario:
    """Truth and measurements of R runs of a team of N agents over K epochs.

    Arrays are [run, agent, epoch, ...]; ranges [run, link, epoch]; ``delivered[r, i, j, k]``
    says whether agent i received j's broadcast of epoch k. Masks say where a measurement
    was reported, the values hold NaN elsewhere; ``usable_*`` leave out the unusable
    (NaN, infinite, negative) ones as for the pair.
    """

    config: ScenarioConfig
    seed: int
    names: tuple[str, ...]
    anchors: np.ndarray  # (N,) bool: fixed every epoch
    static: np.ndarray  # (N,) bool: never moves
    links: np.ndarray  # (E, 2) int: source (measures), target
    mutual: np.ndarray  # (E,) bool: both ends fuse the range
    run_index: np.ndarray  # (R,)
    t: np.ndarray  # (K+1,)
    truth: np.ndarray  # (R, N, K+1, 4)
    fix: np.ndarray  # (R, N, K+1, 2)
    fix_mask: np.ndarray  # (R, N, K+1)
    fix_std: np.ndarray  # (R, N)
    ranges: np.ndarray  # (R, E, K+1)
    range_mask: np.ndarray  # (R, E, K+1)
    range_std: np.ndarray  # (R, E)
    delivered: np.ndarray  # (R, N, N, K+1) bool
    x0: np.ndarray  # (R, N, 4)
    P0: np.ndarray  # (R, N, 4, 4)
    odom: np.ndarray | None = None  # (R, N, K+1, 3) body-frame increments over (t_{k-1}, t_k]
    heading: np.ndarray | None = None  # (R, N, K+1)
    heading0: np.ndarray | None = None  # (R, N)
    #: free-text provenance of a recording (file names); empty for simulations
    source: str = ""
    spec: dict = field(default_factory=dict)
    #: each agent's odometry densities [fwd, lat, turn] measured on a recording (None:
    #: ``config.odom_q_*`` for every agent)
    odom_density: tuple[tuple[float, float, float], ...] | None = None
    #: the epoch index where each segment starts (:meth:`concatenate`; one segment: (0,))
    segments: tuple[int, ...] = (0,)
    #: the paper's randomized pool on a team (``noise_levels="pool"``; None otherwise):
    #: each run's range-noise factor (R,), and each agent's positioning-noise factor,
    #: velocity-offset factor, whole-metre position offset and path (index into
    #: ``config.PATHS``, -1 for none of them), (R, N); anchors' offsets 0
    z_range: np.ndarray | None = None
    z_pos: np.ndarray | None = None
    z_vel: np.ndarray | None = None
    pos_offset: np.ndarray | None = None
    path: np.ndarray | None = None
    #: each link's measured share of outlier ranges (R, E), from a recording's fitted sensor
    #: models (:attr:`coopfg.datasets.calibration.RangeModel.outlier_share`); None: the
    #: exact model of a simulation, no outliers
    range_outlier_share: np.ndarray | None = None
    #: the paper's pair (:func:`pair_spec`'s team of two, simulated or recorded: A1 agent 0,
    #: A2 agent 1): its reports speak of A1 and A2, and an estimator with a rule of the
    #: pair's own (iSAM2's update rule) keeps the pair's numbers on it; a team of two made
    #: any other way (``--agents 2``) is a team like any other
    pair: bool = False

    #: the per-run and per-agent fields of the pool
    POOL_FIELDS: ClassVar[tuple[str, ...]] = ("z_range", "z_pos", "z_vel", "pos_offset", "path")

    #: the fields with an epoch axis, and which axis (what :meth:`concatenate` joins)
    EPOCH_AXES: ClassVar[dict[str, int]] = {
        "truth": 2, "fix": 2, "fix_mask": 2, "ranges": 2, "range_mask": 2, "delivered": 3,
        "odom": 2, "heading": 2,
    }  # fmt: skip

    def __post_init__(self) -> None:
        if self.pair and not _has_pair_shape(self):
            raise ValueError("TeamScenario: pair=True is the paper's pair, the team of two "
                             "pair_spec makes (anchor A1 agent 0, A2 agent 1, one one-way link "
                             "A2 -> A1); this team is not it")  # fmt: skip

    @property
    def runs(self) -> int:
        return self.truth.shape[0]

    @property
    def agents(self) -> int:
        return self.truth.shape[1]

    @property
    def epochs(self) -> int:
        return self.truth.shape[2] - 1

    @property
    def static_agents(self) -> tuple[int, ...]:
        return tuple(int(i) for i in np.flatnonzero(self.static))

    @property
    def model_range_std(self) -> np.ndarray:
        return np.maximum(self.range_std, self.config.model_std_floor)

    @property
    def model_fix_std(self) -> np.ndarray:
        return np.maximum(self.fix_std, self.config.model_std_floor)

    def usable_fix(self) -> np.ndarray:
        return self.fix_mask & np.isfinite(self.fix).all(axis=-1)

    def usable_ranges(self) -> np.ndarray:
        r = self.ranges
        with np.errstate(invalid="ignore"):
            return self.range_mask & np.isfinite(r) & (r >= 0)

    def skipped_counts(self) -> dict[str, int]:
        return {
            "ranges": int((self.range_mask & ~self.usable_ranges()).sum()),
            "fixes": int((self.fix_mask & ~self.usable_fix()).sum()),
        }

    def transitions(self) -> tuple[np.ndarray, np.ndarray]:
        """F_k, Q_k (K+1, 4, 4) of the CV model between epoch times (as for the pair)."""
        return cv_transitions(self.t, self.config.q)

    def partners(self, agent: int) -> list[tuple[int, int]]:
        """(link, partner) of every link whose range ``agent`` fuses, in link order."""
        out = []
        for e, (s, t) in enumerate(self.links):
            if s == agent:
                out.append((e, int(t)))
            elif t == agent and self.mutual[e]:
                out.append((e, int(s)))
        return out

    def fused_ranges(self, fuse_range_with_fix: bool = False) -> np.ndarray:
        """(R, E, K+1) bool: the usable ranges that some end of their link fuses in the
        decentralized filters (:mod:`coopfg.estimators.split_schedule`): an end that fuses
        the link's range (:meth:`partners`), received its partner's broadcast of the epoch
        and has no usable fix of its own there (unless ``fuse_range_with_fix``). Before any
        gate."""
        fix_ok = self.usable_fix()
        out = np.zeros(self.range_mask.shape, dtype=bool)
        for a in range(self.agents):
            free = np.ones_like(fix_ok[:, a]) if fuse_range_with_fix else ~fix_ok[:, a]
            for e, j in self.partners(a):
                out[:, e] |= self.delivered[:, a, j] & free
        return out & self.usable_ranges()

    def decentralized_measurements(self, fuse_range_with_fix: bool = False) -> TeamScenario:
        """The measurement set the decentralized filters use: only the ranges some end
        fuses (:meth:`fused_ranges`); the pair's is its own (no range in an epoch where A2
        has a usable fix, unless ``fuse_range_with_fix``). Centralized estimators run on it
        to compare with those filters on the same data. The unusable ranges stay reported
        (and counted skipped), as they are. (On it the filters fuse the same ranges; a split
        filter's bookkeeping can still differ where a broadcast was lost, since its sender
        takes it that a range that exists may have been fused:
        :func:`~coopfg.estimators.split_schedule.broadcast_fused`.)"""
        mask = self.range_mask & (self.fused_ranges(fuse_range_with_fix) | ~self.usable_ranges())
        if np.array_equal(mask, self.range_mask):
            # the same runs: an estimator's pass over them is reused (iSAM2's cached solve)
            return self
        return dataclasses.replace(self, range_mask=mask)

    def subset(self, idx) -> TeamScenario:
        """The runs ``idx`` as a team scenario of their own."""
        values = {}
        per_run = {"run_index", "truth", "fix", "fix_mask", "fix_std", "ranges", "range_mask",
                   "range_std", "range_outlier_share", "delivered", "x0", "P0", "odom",
                   "heading", "heading0", *self.POOL_FIELDS}  # fmt: skip
        for f in fields(self):
            v = getattr(self, f.name)
            values[f.name] = v[idx] if f.name in per_run and v is not None else v
        return TeamScenario(**values)

    @classmethod
    def concatenate(cls, parts: Sequence[TeamScenario]) -> TeamScenario:
        """The segments ``parts`` (the same runs, one after the other in time) as one
        scenario to evaluate: the epoch arrays joined (each later part without its epoch 0,
        its prior), ``segments`` the epoch index where each part starts, everything not per
        epoch (initial estimates, noise stds, odometry densities) the first part's. It is
        for evaluating estimates made on each part apart
        (:meth:`coopfg.estimators.base.Estimates.concatenate`), not for running an
        estimator across the joins, where each part restarted."""
        return concatenate_segments(cls, parts, cls.EPOCH_AXES)

    def from_epoch(self, k: int) -> TeamScenario:
        """The team scenario from its epoch ``k`` on
        (:func:`coopfg.simulation.scenario.epochs_from`)."""
        return epochs_from(self, k, self.EPOCH_AXES)

    def at_epochs(self, idx) -> TeamScenario:
        """The same runs on the epochs ``idx`` only (epoch 0 must stay first): a grid whose
        gaps are no longer equal, as recorded events are. The odometry over a longer gap is
        the composition of the increments inside it; a segment starts at its first kept
        epoch."""
        idx = np.asarray(idx)
        if idx.size < 2 or idx[0] != 0 or np.any(np.diff(idx) <= 0):
            raise ValueError("at_epochs: indices must start at 0 and increase")
        v = {f.name: getattr(self, f.name) for f in fields(self)}
        v["t"] = self.t[idx]
        for name, axis in self.EPOCH_AXES.items():
            if v[name] is not None:
                v[name] = np.take(v[name], idx, axis=axis)
        if self.odom is not None:
            v["odom"] = se2.increments_between(se2.accumulate(self.odom)[:, :, idx])
        v["config"] = dataclasses.replace(self.config, epochs=int(idx.size - 1))
        kept = (int(np.searchsorted(idx, s)) for s in self.segments[1:])
        v["segments"] = tuple(sorted({0, *(k for k in kept if k < idx.size)}))
        return TeamScenario(**v)

    def relabelled(self, order) -> TeamScenario:
        """The same runs with agent ``order[i]`` renamed to be agent i (a permutation):
        every per-agent array is permuted, the links renumbered (their order kept)."""
        order = np.asarray(order)
        inverse = np.argsort(order)
        v = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in ("truth", "fix", "fix_mask", "fix_std", "x0", "P0", "odom", "heading",
                     "heading0", "z_pos", "z_vel", "pos_offset", "path"):  # fmt: skip
            if v[name] is not None:
                v[name] = v[name][:, order]
        v["delivered"] = self.delivered[:, order][:, :, order]
        v["names"] = tuple(self.names[i] for i in order)
        if self.odom_density is not None:
            v["odom_density"] = tuple(self.odom_density[i] for i in order)
        v["anchors"], v["static"] = self.anchors[order], self.static[order]
        v["links"] = inverse[self.links]
        v["pair"] = self.pair and bool(np.all(order == np.arange(order.size)))
        return TeamScenario(**v)


def run_streams(seed: int, run: int, n_agents: int, n_links: int):
    """The generators of one run: per agent, per link, and per directed broadcast (and
    :func:`pool_stream`, the run's own)."""
    def rng(*key):
        return _stream(seed, run, *key)

    return (
        [rng(1, a) for a in range(n_agents)],
        [rng(2, e) for e in range(n_links)],
        {(j, i): rng(3, j, i) for j in range(n_agents) for i in range(n_agents) if i != j},
    )


def _stream(seed: int, run: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(run), *key)))


def pool_stream(seed: int, run: int) -> np.random.Generator:
    """The run's own generator (for the pool's range-noise factor, shared by its links)."""
    return _stream(seed, run, 4)


def _path_index(cfg: ScenarioConfig, spec: AgentSpec, u: np.ndarray) -> np.ndarray:
    """The index into PATHS of the path an agent's run takes (:func:`_agent_path`), -1 for
    a path that is none of them."""
    name = "circle" if spec.path == "cv" else spec.path
    if name == "random":
        return np.minimum((u[:, _U_PATH] * len(PATHS)).astype(int), len(PATHS) - 1)
    return np.full(u.shape[0], PATHS.index(name) if name in PATHS else -1)


def _agent_path(cfg: ScenarioConfig, spec: AgentSpec, u: np.ndarray, t: np.ndarray):
    """Position and velocity (R, K+1, 2) of one agent's geometric path (or standing still)."""
    name = "circle" if spec.path == "cv" else spec.path
    cxy = u[:, [_U_CX, _U_CY]]
    if name == "random":  # one of the three per run
        choice = _path_index(cfg, spec, u)
        p = np.empty((u.shape[0], t.size, 2))
        v = np.empty_like(p)
        for i, pname in enumerate(PATHS):
            sel = choice == i
            if sel.any():
                p[sel], v[sel] = _agent_path(cfg, dataclasses.replace(spec, path=pname), u[sel], t)
        return p, v
    if name == "static":
        c = cxy * cfg.area
        return np.repeat(c[:, None], t.size, axis=1), np.zeros((u.shape[0], t.size, 2))
    return geometric_path(cfg, name, cxy, u[:, _U_PHASE], t, spec.speed)  # 'cv' starts as a circle


def _fix_schedule(spec: AgentSpec, u_phase: np.ndarray, u_sched: np.ndarray) -> np.ndarray:
    K1 = u_sched.shape[1]
    if spec.fix == "every":
        mask = np.ones_like(u_sched, dtype=bool)
    elif spec.fix == "periodic":
        N = spec.fix_period
        phase = np.minimum((u_phase * N).astype(np.int64), N - 1)
        mask = (np.arange(K1)[None] + phase[:, None]) % N == 0
    elif spec.fix == "random":
        mask = u_sched < spec.fix_probability
    else:
        mask = np.zeros_like(u_sched, dtype=bool)
    mask[:, 0] = False
    return mask


def _team_draws(seed: int, idx: np.ndarray, N: int, E: int, K: int, pool: bool):
    """A team's random numbers (:func:`run_streams`): per agent its uniforms, fix noise,
    initial-estimate noise, process noise, fix schedule, odometry and heading noise and
    positioning-noise factor; per link its range noise, phase and drop uniforms; per
    directed broadcast its loss uniforms; with the pool, the run's range-noise factor."""
    R = idx.size
    u = np.empty((R, N, _N_AGENT_UNIFORMS))
    n_fix = np.empty((R, N, K + 1, 2))
    n_init = np.empty((R, N, 4))
    n_proc = np.empty((R, N, K, 4))
    u_sched = np.empty((R, N, K + 1))
    n_odom = np.empty((R, N, K + 1, 3))
    n_heading = np.empty((R, N))
    n_range = np.empty((R, E, K + 1))
    u_link = np.empty((R, E, K + 2))  # phase, then one drop uniform per epoch
    u_comm = np.empty((R, N, N, K + 1))
    z_pos = np.empty((R, N))
    z_range = np.array([pool_stream(seed, i).standard_normal() for i in idx]) if pool else None
    for j, i in enumerate(idx):
        agent_rngs, link_rngs, comm_rngs = run_streams(seed, i, N, E)
        for a, g in enumerate(agent_rngs):
            u[j, a] = g.random(_N_AGENT_UNIFORMS)
            n_fix[j, a] = g.standard_normal((K + 1, 2))
            n_init[j, a] = g.standard_normal(4)
            n_proc[j, a] = g.standard_normal((K, 4))
            u_sched[j, a] = g.random(K + 1)
            n_odom[j, a] = g.standard_normal((K + 1, 3))
            n_heading[j, a] = g.standard_normal()
            z_pos[j, a] = g.standard_normal()  # appended: no earlier draw moves
        for e, g in enumerate(link_rngs):
            n_range[j, e] = g.standard_normal(K + 1)
            u_link[j, e] = g.random(K + 2)
        for (snd, rcv), g in comm_rngs.items():
            u_comm[j, rcv, snd] = g.random(K + 1)
    return (u, n_fix, n_init, n_proc, u_sched, n_odom, n_heading, z_pos, n_range, u_link,
            u_comm, z_range)  # fmt: skip


def _paper_pair_draws(seed: int, idx: np.ndarray, N: int, E: int, K: int, pool: bool):
    """The pair's random numbers (``draws='paper'``), in the order the paper's pair has
    always drawn them from one stream per run, ``SeedSequence(seed, spawn_key=(run,))``
    (append only; a continuous uniform becomes a discrete choice, so every draw is made
    whatever the configuration): the pool's factors z_r, z_p, z_v; eleven uniforms (A1's
    centre and phase, A2's centre and phase, the offset, its direction, the velocity
    offset's direction, the path, the fix phase); the range noise; A1's and A2's fix noise;
    A1's initial-estimate noise; A1's and A2's process noise; A2's fix schedule; A1's and
    A2's odometry noise; the two heading noises. Laid out as :func:`_team_draws` lays out a
    team of two: A2's velocity-offset factor is its z_v, its other initial-estimate noise
    unused; A1's schedule and positioning-noise factor unused (an anchor); the one link every
    epoch and every broadcast delivered."""
    assert N == 2 and E == 1
    R = idx.size
    z = np.empty((R, 3))
    w = np.empty((R, 11))
    n_range = np.empty((R, 1, K + 1))
    n_fix = np.empty((R, 2, K + 1, 2))
    n_init = np.zeros((R, 2, 4))
    n_proc = np.empty((R, 2, K, 4))
    u_sched = np.zeros((R, 2, K + 1))
    n_odom = np.empty((R, 2, K + 1, 3))
    n_heading = np.empty((R, 2))
    for j, i in enumerate(idx):
        rng = run_rng(seed, i)
        z[j] = rng.standard_normal(3)
        w[j] = rng.random(11)
        n_range[j, 0] = rng.standard_normal(K + 1)
        n_fix[j, 0] = rng.standard_normal((K + 1, 2))
        n_fix[j, 1] = rng.standard_normal((K + 1, 2))
        n_init[j, 0] = rng.standard_normal(4)
        n_proc[j, 0] = rng.standard_normal((K, 4))
        n_proc[j, 1] = rng.standard_normal((K, 4))
        u_sched[j, 1] = rng.random(K + 1)
        n_odom[j, 0] = rng.standard_normal((K + 1, 3))
        n_odom[j, 1] = rng.standard_normal((K + 1, 3))
        n_heading[j] = rng.standard_normal(2)
    # the paper's uniforms: A1 (cx, cy, phase), A2 (cx, cy, phase), offset, offset direction,
    # velocity direction, path, fix phase
    u = np.zeros((R, 2, _N_AGENT_UNIFORMS))
    u[:, 0, [_U_CX, _U_CY, _U_PHASE]] = w[:, 0:3]
    u[:, 1, [_U_CX, _U_CY, _U_PHASE]] = w[:, 3:6]
    u[:, 1, [_U_OFFSET, _U_OFFSET_DIR, _U_VEL_DIR, _U_PATH, _U_FIX_PHASE]] = w[:, 6:11]
    n_init[:, 1, 0] = z[:, 2]  # A2's velocity offset |z_v|
    z_pos = np.stack([np.full(R, np.nan), z[:, 1]], axis=1)
    u_link = np.ones((R, 1, K + 2))  # phase 0 of every 1 epoch; no uniform below drop 0
    u_link[:, 0, 0] = 0.0
    u_comm = np.ones((R, 2, 2, K + 1))
    return (u, n_fix, n_init, n_proc, u_sched, n_odom, n_heading, z_pos, n_range, u_link,
            u_comm, z[:, 0].copy())  # fmt: skip


def generate_team(spec: TeamSpec, config: ScenarioConfig, seed: int, run_indices) -> TeamScenario:
    """Simulate the runs ``run_indices`` of ``seed`` for the team ``spec`` (module docstring).

    Settings come from ``config`` (epochs, dt, q, area, path sizes, range noise, offsets,
    odometry noise, truth motion). The paper's randomized pool (``noise_levels="pool"``) on a
    team: each run draws one range-noise factor z_r for all its links (every link's std is
    ``range_std`` |z_r|), and each agent that is no anchor its own positioning-noise factor
    z_p (its fix std times |z_p|), as the pair's A2 does; velocity and position offsets and
    paths are drawn per agent whatever ``noise_levels`` says (the pair's pool). The factors
    are recorded (:attr:`TeamScenario.POOL_FIELDS`) so that the paper's tables can bin by them.
    """
    cfg = config
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"generate_team: seed must be a whole number >= 0 (got {seed!r})")
    idx = np.asarray(run_indices).reshape(-1)
    if idx.size == 0 or idx.dtype.kind not in "iu" or np.any(idx < 0):
        raise ValueError("generate_team: run indices must be whole numbers >= 0, at least one")
    idx = idx.astype(np.int64)
    N, E, R, K = len(spec.agents), len(spec.links), idx.size, cfg.epochs
    pool = cfg.noise_levels == "pool"
    draw = _paper_pair_draws if spec.draws == "paper" else _team_draws
    u, n_fix, n_init, n_proc, u_sched, n_odom, n_heading, z_pos, n_range, u_link, u_comm, \
        z_range = draw(seed, idx, N, E, K, pool)

    t = np.arange(K + 1) * cfg.dt
    model = ConstantVelocity(cfg.dt, cfg.q)
    truth = np.empty((R, N, K + 1, 4))
    for a, ag in enumerate(spec.agents):
        p, v = _agent_path(cfg, ag, u[:, a], t)
        truth[:, a] = np.concatenate([p, v], axis=-1)
        if ag.path == "cv" or (cfg.truth_motion == "cv" and ag.path != "static"):
            truth[:, a] = cv_truth(truth[:, a, 0], n_proc[:, a], model)

    fix_std = np.broadcast_to(np.array([ag.fix_std for ag in spec.agents]), (R, N)).copy()
    if pool:
        fix_std = np.where(spec.anchors[None], fix_std, fix_std * np.abs(z_pos))
    fix_mask = np.stack(
        [_fix_schedule(ag, u[:, a, _U_FIX_PHASE], u_sched[:, a])
         for a, ag in enumerate(spec.agents)],  # fmt: skip
        axis=1,
    )
    fix = np.where(fix_mask[..., None], truth[..., :2] + fix_std[..., None, None] * n_fix, np.nan)

    links = np.array([(lk.source, lk.target) for lk in spec.links], dtype=np.int64).reshape(E, 2)
    range_std = np.full((R, E), cfg.range_std)
    if pool:
        range_std = range_std * np.abs(z_range)[:, None]
    ranges = np.full((R, E, K + 1), np.nan)
    range_mask = np.zeros((R, E, K + 1), dtype=bool)
    k = np.arange(K + 1)
    for e, lk in enumerate(spec.links):
        d = np.linalg.norm(truth[:, lk.source, :, :2] - truth[:, lk.target, :, :2], axis=-1)
        phase = np.minimum((u_link[:, e, 0] * lk.every).astype(np.int64), lk.every - 1)
        on = ((k[None] + phase[:, None]) % lk.every == 0) & (u_link[:, e, 1:] >= lk.drop)
        on &= d <= lk.max_range
        on[:, 0] = False
        range_mask[:, e] = on
        ranges[:, e] = np.where(on, d + range_std[:, e, None] * n_range[:, e], np.nan)
    delivered = u_comm >= spec.comm_drop
    delivered[:, np.arange(N), np.arange(N)] = True

    # initial estimates: anchors as A1 (truth + its fix noise), the others as A2 (offsets)
    x0 = np.empty((R, N, 4))
    P0 = np.empty((R, N, 4, 4))
    pos_offset, z_vel = np.zeros((R, N)), np.zeros((R, N))
    for a, ag in enumerate(spec.agents):
        if ag.anchor:
            sd = np.array([ag.fix_std] * 2 + [max(ag.speed / 2, cfg.model_std_floor)] * 2)
            x0[:, a] = truth[:, a, 0] + sd * n_init[:, a]
            P0[:, a] = np.diag(sd**2)
        else:
            off = np.minimum(np.floor(u[:, a, _U_OFFSET] * (cfg.pos_offset_max + 1)),
                             cfg.pos_offset_max)  # fmt: skip
            od, vd = 2 * np.pi * u[:, a, _U_OFFSET_DIR], 2 * np.pi * u[:, a, _U_VEL_DIR]
            x0[:, a] = truth[:, a, 0]
            x0[:, a, :2] += off[:, None] * np.stack([np.cos(od), np.sin(od)], -1)
            vz = np.abs(n_init[:, a, 0])
            pos_offset[:, a], z_vel[:, a] = off, n_init[:, a, 0]
            vel_dir = np.stack([np.cos(vd), np.sin(vd)], -1)
            x0[:, a, 2:] += (cfg.vel_offset_std * vz)[:, None] * vel_dir
            P0[:, a] = np.diag([cfg.init_pos_var] * 2 + [cfg.init_vel_var] * 2)

    odo_sd = np.sqrt(np.array([cfg.odom_q_forward, cfg.odom_q_lateral, cfg.odom_q_turn]) * cfg.dt)
    heading = np.stack([true_heading(truth[:, a]) for a in range(N)], axis=1)
    odom = np.stack(
        [simulated_odometry(truth[:, a], heading[:, a], odo_sd * n_odom[:, a]) for a in range(N)],
        axis=1,
    )
    static = np.array([ag.path == "static" for ag in spec.agents])
    factors = {}
    if pool or spec.draws == "paper":
        factors = {"z_range": z_range, "z_pos": z_pos, "z_vel": z_vel, "pos_offset": pos_offset,
                   "path": np.stack([_path_index(cfg, ag, u[:, a])
                                     for a, ag in enumerate(spec.agents)], axis=1)}  # fmt: skip
    return TeamScenario(
        config=cfg, seed=int(seed), names=spec.names, anchors=spec.anchors, static=static,
        links=links, mutual=np.array([lk.mutual for lk in spec.links], dtype=bool).reshape(E),
        run_index=idx, t=t, truth=truth, fix=fix, fix_mask=fix_mask, fix_std=fix_std,
        ranges=ranges, range_mask=range_mask, range_std=range_std, delivered=delivered,
        x0=x0, P0=P0, odom=odom, heading=heading,
        heading0=heading[:, :, 0] + cfg.init_heading_std * n_heading, spec=spec.to_dict(),
        pair=spec.draws == "paper", **factors,
    )  # fmt: skip
