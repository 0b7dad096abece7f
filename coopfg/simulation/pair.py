"""The paper's pair: the team of two that :func:`~coopfg.simulation.team.generate_team`
makes (:func:`~coopfg.simulation.team.pair_spec`: A1 the anchor, fixed every epoch on its
rectangle; A2 on its path with sporadic fixes; one one-way link that A2 measures and fuses),
shown as the pair's :class:`~coopfg.simulation.scenario.Scenario` (A1/A2 named as the paper
names them; A1 is agent 0, A2 agent 1).

Its random numbers are drawn as the pair has always drawn them (``draws='paper'``): run
``i`` of seed ``s`` draws every number, in a fixed order, from
``numpy.random.SeedSequence(s, spawn_key=(i,))``, so a run's data depend only on
``(config, seed, i)``, not on how many other runs are generated with it, their order,
chunking, worker count or which estimators are run; every draw is made whatever the
configuration (a continuous uniform is turned into a discrete choice), so switching, say,
the fix schedule changes only what it must. The order:
:func:`~coopfg.simulation.team._paper_pair_draws`.

The paper's randomized pool (``noise_levels="pool"``, ``path="random"``): per run a
range-noise factor z_r, a positioning-noise factor z_p and a velocity-offset factor z_v,
all N(0, 1); the run's range and A2 positioning stds are the nominal ones times |z_r| and
|z_p|, its velocity offset has magnitude vel_offset_std * |z_v|; the position offset is a
whole number of metres uniform in 0..pos_offset_max; the path is uniform over the three.
The factors are recorded for every run so that tables can bin by them.
"""

from __future__ import annotations

import weakref

import numpy as np

from coopfg.config import ScenarioConfig
from coopfg.simulation.scenario import Scenario
from coopfg.simulation.team import TeamScenario, generate_team, pair_spec


def generate(config: ScenarioConfig, seed: int, run_indices) -> Scenario:
    """The runs ``run_indices`` of ``seed`` (any order, any subset) of the pair: the team of
    two of :func:`~coopfg.simulation.team.pair_spec`, as the pair (:func:`team_as_pair`)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"generate: seed must be a whole number >= 0 (got {seed!r})")
    raw = np.asarray(run_indices).reshape(-1)
    if raw.size and (raw.dtype.kind not in "iu"):  # 0.5 or True is no run index
        raise ValueError(
            f"generate: run indices must be whole numbers (got dtype {raw.dtype}, e.g. {raw[0]!r})"
        )
    if raw.size == 0:
        raise ValueError("generate: run_indices is empty")
    if np.any(raw < 0):
        raise ValueError("generate: run indices must be >= 0")
    team = generate_team(pair_spec(config), config, seed, raw.astype(np.int64))
    return team_as_pair(team)


def team_as_pair(team: TeamScenario) -> Scenario:
    """A team of two made by :func:`~coopfg.simulation.team.pair_spec` as the pair: agent 0
    is A1, agent 1 A2, the one link's ranges the pair's; the pool's factors A2's."""
    if team.agents != 2 or len(team.links) != 1 or team.z_range is None:
        raise ValueError("team_as_pair: the pair is the team of two that pair_spec makes")
    return Scenario(
        config=team.config, seed=team.seed, run_index=team.run_index, t=team.t,
        truth1=team.truth[:, 0], truth2=team.truth[:, 1],
        ranges=team.ranges[:, 0], range_mask=team.range_mask[:, 0],
        range_std=team.range_std[:, 0],
        fix1=team.fix[:, 0], fix1_mask=team.fix_mask[:, 0], fix1_std=team.fix_std[:, 0],
        fix2=team.fix[:, 1], fix2_mask=team.fix_mask[:, 1], fix2_std=team.fix_std[:, 1],
        x1_0=team.x0[:, 0], P1_0=team.P0[:, 0], x2_0=team.x0[:, 1], P2_0=team.P0[:, 1],
        z_range=team.z_range, z_pos=team.z_pos[:, 1], z_vel=team.z_vel[:, 1],
        pos_offset=team.pos_offset[:, 1], path=team.path[:, 1],
        odom1=team.odom[:, 0], odom2=team.odom[:, 1],
        heading1=team.heading[:, 0], heading2=team.heading[:, 1],
        heading1_0=team.heading0[:, 0], heading2_0=team.heading0[:, 1],
        static_agents=tuple(a + 1 for a in team.static_agents),
        odom_density=team.odom_density, segments=team.segments,
    )  # fmt: skip


def pair_as_team(sc: Scenario) -> TeamScenario:
    """The pair as the team of two it is: A1 (anchor) and A2, one one-way link from A2
    (which measures and fuses the range) to A1, every broadcast delivered; a new team on
    every call. The team made remembers the pair it was made from (``made_from``, a weak
    reference; a team made any other way, a subset or a copy, has none), so that estimators
    sharing one solution on a pair (``isam2`` and ``isam2-smoother``) find it."""
    team = _pair_as_team(sc)
    team.made_from = weakref.ref(sc)
    return team


def is_pair(team: TeamScenario) -> bool:
    """Whether ``team`` is the pair's team of two as :func:`pair_as_team` made it (what an
    estimator with a rule of its own for the pair, iSAM2's update rule, looks for; a team
    of two made any other way, ``--agents 2``, is a team like any other)."""
    return getattr(team, "made_from", None) is not None


def _pair_as_team(sc: Scenario) -> TeamScenario:
    R, K1 = sc.runs, sc.t.size

    def both(a, b):
        return None if a is None else np.stack([a, b], axis=1)

    return TeamScenario(
        config=sc.config, seed=sc.seed, names=("A1", "A2"), anchors=np.array([True, False]),
        static=np.array([1 in sc.static_agents, 2 in sc.static_agents]),
        links=np.array([[1, 0]]), mutual=np.array([False]), run_index=sc.run_index, t=sc.t,
        truth=both(sc.truth1, sc.truth2), fix=both(sc.fix1, sc.fix2),
        fix_mask=both(sc.fix1_mask, sc.fix2_mask), fix_std=both(sc.fix1_std, sc.fix2_std),
        ranges=sc.ranges[:, None], range_mask=sc.range_mask[:, None],
        range_std=sc.range_std[:, None], delivered=np.ones((R, 2, 2, K1), dtype=bool),
        x0=both(sc.x1_0, sc.x2_0), P0=both(sc.P1_0, sc.P2_0), odom=both(sc.odom1, sc.odom2),
        heading=both(sc.heading1, sc.heading2), heading0=both(sc.heading1_0, sc.heading2_0),
        odom_density=sc.odom_density,
    )  # fmt: skip
