"""A recording as a team: a :class:`~coopfg.simulation.team.TeamScenario` whose epochs are
the recorded events, for every team estimator (``coopfg dataset mrclam --agents ...``,
``dataset plaza --beacons all``, ``dataset events``).

As for the pair (:mod:`coopfg.datasets.scenario`): the epochs are the window's events
(every recorded range between two of the agents and every fix), events closer than
``SAME_EPOCH`` sharing one; the ranges are the recorded ones (divided by the plan's
``range_scale``, implausibly long ones dropped with a warning); fixes are synthesised from
the truth unless the recording has its own (``fixes.csv``). The *anchors* get a fix every
``a1_period`` seconds with ``a1_std`` (A1's settings), the others sporadic ones with gaps
uniform in ``a2_gap`` and ``a2_std`` (A2's), none in the ``a2_outages``. Every agent starts
as the pair's agents do (:mod:`coopfg.datasets.scenario`: a synthetic fix at the start with
its own fix std, the RMS of its recorded fixes' where the recording has them; velocity zero
with ``init_vel_std``; the truth heading plus an error drawn from ``init_heading_std``), and
a window may run as :class:`~coopfg.datasets.scenario.Segment` s, each from its own start,
the fix schedules and noise the whole window's.

**Ranging links.** One link per pair of agents with recorded ranges. ``mutual`` (the
default): both ends fuse every range of the pair, whoever measured it, with the other's
broadcast. ``one-way``: the ranges each agent measured form its own link, fused by it only.
A static agent (a beacon, position known) fuses nothing: its links are one-way from the
moving agent, carrying every range of the pair; two static agents get no link. At most one
range per link and epoch is kept (the first).

**Common random numbers.** Run i's fix noise for an agent (one draw per fix time of the
window's schedule) comes from ``SeedSequence(seed, spawn_key=(i, 1, c))``, its start in
segment s (position error, heading error) from ``(i, 4, s, c)``, its sporadic fix schedule
from ``(2**31, c)``, with c = crc32 of the agent's name, and the broadcast j -> i from
``(i, 3, c_j, c_i)``: an agent's draws do not depend on which other agents are in the team.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

from coopfg.config import ConfigError
from coopfg.datasets.io import DatasetError, Recording
from coopfg.datasets.odometry import odometry_increments
from coopfg.datasets.scenario import (
    FixPlan,
    Segment,
    _plausible_ranges,
    epoch_of,
    event_epochs,
    fix_schedules,
    in_segment,
    recorded_config,
    recorded_window,
    start_rng,
)
from coopfg.simulation.scenario import run_rng
from coopfg.simulation.team import TeamScenario, check_number


def agent_key(name: str) -> int:
    """The random-stream key of an agent: the same in every team it is part of."""
    return zlib.crc32(name.encode("utf-8"))


def _links(rec: Recording, names: list[str], mutual: bool) -> list[tuple[int, int, bool, str]]:
    """(source, target, mutual, who) per link (module docstring); ``who`` selects the
    events: '' every event of the pair, else only those measured by that agent."""
    index = {a: i for i, a in enumerate(names)}
    out = []
    for (a, b), ev in rec.ranges.items():
        i, j = sorted((index[a], index[b]))
        sa, sb = names[i] in rec.static, names[j] in rec.static
        if sa and sb:
            continue
        if sa or sb:
            moving = j if sa else i
            out.append((moving, i if sa else j, False, ""))
        elif mutual:
            out.append((j, i, True, ""))
        else:
            for who, other in ((j, i), (i, j)):
                if np.any(ev.source == names[who]):
                    out.append((who, other, False, names[who]))
    return sorted(out, key=lambda lk: (min(lk[:2]), max(lk[:2]), lk[0]))


def recorded_team(
    rec: Recording,
    agents: Sequence[str] | None = None,
    anchors: Sequence[str] = (),
    runs: int = 10,
    seed: int = 0,
    plan: FixPlan | None = None,
    start: float = 0.0,
    duration: float | None = None,
    mutual: bool = True,
    comm_drop: float = 0.0,
    segment: Segment | None = None,
    draws: str = "team",
) -> TeamScenario:
    """The window [t0 + start, t0 + start + duration] of ``rec`` with ``agents`` (default:
    all, in the recording's order) as ``runs`` runs of a team (module docstring), or with
    ``segment`` that part of a window (``start`` and ``duration`` unused).

    ``draws='paper'``: the pair (:func:`~coopfg.datasets.scenario.recorded_scenario`), two
    agents, the first the anchor: one one-way link that the second fuses, with every range
    of the two whoever measured it; the fixes synthesised (a recording's own are the
    team's), their schedules and noise, and the starts, drawn as the pair has always drawn
    them: per run one stream for the fix noise (the anchor's, then the other's), per run
    and segment one for the start (the two positions, then the two headings)."""
    plan = plan or FixPlan()
    plan.validate()
    paper = draws == "paper"
    if draws not in ("team", "paper"):
        raise ValueError(f"recorded_team: draws must be 'team' or 'paper' (got {draws!r})")
    names = list(rec.tracks if agents is None else agents)
    if paper and (len(names) != 2 or list(anchors) != names[:1] or comm_drop):
        raise ValueError("recorded_team: draws='paper' is the pair's: two agents, the first "
                         "the only anchor, every broadcast delivered")  # fmt: skip
    if len(set(names)) != len(names):
        raise ConfigError("agents", "every agent at most once", ",".join(names))
    if len(names) < 2:
        raise ConfigError("agents", "a team needs two or more agents", ",".join(names))
    for a in [*names, *anchors]:
        if a not in rec.tracks:
            raise DatasetError(f"{rec.name}: no agent {a!r} (has {', '.join(rec.tracks)})")
    bad = [a for a in anchors if a not in names]
    if bad:
        raise ConfigError("anchors", "must be agents of the team", bad[0])
    check_number("comm_drop", comm_drop, 0, 1)
    rec = rec.restricted(names)
    links = [(1, 0, False, "")] if paper else _links(rec, names, mutual)
    if not links:
        raise DatasetError(f"{rec.name}: no ranges between two of the agents {', '.join(names)}")
    if segment is None:
        segment = Segment.whole(*recorded_window(rec, runs, plan, start, duration))
    N, E = len(names), len(links)
    anchor = np.array([a in anchors for a in names])
    static = np.array([a in rec.static for a in names])

    models = plan.sensor_models()
    link_models = [models.range_model(names[s], names[g]) for s, g, _, _ in links]
    link_events = []
    for (source, target, _, who), model in zip(links, link_models, strict=True):
        ends = (names[target], names[source]) if paper else (names[source], names[target])
        ev = rec.pair_ranges(*ends)
        keep = in_segment(ev.t, segment)
        if who:
            keep &= ev.source == who
        t, r = _plausible_ranges(rec, *ends, ev.t[keep], model.correct(ev.r[keep]))
        link_events.append((t, r))
    # per agent: the fix times in the segment, and which of the window's schedule they are
    fix_times, fix_std, schedule = [], np.empty(N), []
    for a, name in enumerate(names):
        if rec.fixes and not paper:
            # the recorded fixes; the filters are told one std per agent: the RMS of its rows'
            f = rec.fixes.get(name)
            sel = np.zeros(0, bool) if f is None else in_segment(f.t, segment)
            fix_times.append(f.t[sel] if sel.any() else np.zeros(0))
            fix_std[a] = np.sqrt(np.mean(f.std[sel] ** 2)) if sel.any() else (
                plan.a1_std if anchor[a] else plan.a2_std)  # fmt: skip
            schedule.append((0, sel))
            continue
        periodic, sporadic = fix_schedules(plan, segment.window, seed,
                                           () if paper else (agent_key(name),))  # fmt: skip
        every = periodic if anchor[a] else sporadic
        sel = in_segment(every, segment)
        fix_times.append(every[sel])
        fix_std[a] = plan.a1_std if anchor[a] else plan.a2_std
        schedule.append((every.size, sel))
    events = [[segment.start], *(ft for ft, _ in link_events), *fix_times]
    t = event_epochs(np.concatenate(events), duration, segment.start_name)
    K1 = t.size

    ranges = np.full((E, K1), np.nan)
    for e, (rt, rr) in enumerate(link_events):
        idx, first = np.unique(epoch_of(t, rt), return_index=True)  # the first per epoch
        ranges[e, idx] = rr[first]
    fix_mask = np.zeros((N, K1), dtype=bool)
    recorded_fix = np.full((N, K1, 2), np.nan)
    fix_epochs = []
    for a, ft in enumerate(fix_times):
        idx, first = np.unique(epoch_of(t, ft), return_index=True)  # the first per epoch
        fix_epochs.append((idx, first))
        fix_mask[a, idx] = True
        if rec.fixes and names[a] in rec.fixes and not paper:
            f = rec.fixes[names[a]]
            recorded_fix[a, idx] = f.xy[in_segment(f.t, segment)][first]
    truth = np.stack([rec.tracks[n].at(t) for n in names])
    heading = np.stack([rec.tracks[n].heading_at(t) for n in names])
    odom = [odometry_increments(rec, n, t) for n in names]
    odom = None if any(o is None for o in odom) else np.stack(odom)

    R = runs
    fix = np.full((R, N, K1, 2), np.nan)
    x0 = np.zeros((R, N, 4))
    P0 = np.empty((R, N, 4, 4))
    heading0 = np.empty((R, N))
    delivered = np.ones((R, N, N, K1), dtype=bool)
    for a in range(N):
        # the start: a fix with the agent's own fix std, velocity zero, the heading prior
        sd = np.array([fix_std[a]] * 2 + [plan.init_vel_std] * 2)
        P0[:, a] = np.diag(sd**2)
    if paper:
        _paper_starts_and_fixes(seed, R, segment, truth, heading, fix_std, plan, schedule,
                                fix_epochs, fix, x0, heading0)  # fmt: skip
    else:
        _team_starts_and_fixes(seed, R, segment, names, truth, heading, fix_std, plan,
                               schedule, fix_epochs, recorded_fix if rec.fixes else None, fix,
                               x0, heading0)  # fmt: skip
    if comm_drop > 0:
        for i in range(R):
            for j, nj in enumerate(names):
                for a, na in enumerate(names):
                    if a != j:
                        rng = np.random.default_rng(np.random.SeedSequence(
                            seed, spawn_key=(i, 3, agent_key(nj), agent_key(na))))  # fmt: skip
                        delivered[i, a, j] = rng.random(K1) >= comm_drop
    range_mask = np.isfinite(ranges)
    spec = {
        "agents": [{"name": n, "anchor": bool(anchor[a]), "static": bool(static[a]),
                    "fix": "recorded" if rec.fixes else ("every" if anchor[a] else "sporadic")}
                   for a, n in enumerate(names)],
        "links": [{"source": names[s], "target": names[g], "mutual": m,
                   "ranges": int(range_mask[e].sum())}
                  for e, (s, g, m, _) in enumerate(links)],
        "comm_drop": comm_drop,
    }  # fmt: skip

    def per_run(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.broadcast_to(a, (R, *a.shape)).copy()

    # the pair records the pool's factors (none on a recording: zero)
    factors = {} if not paper else {
        "z_range": np.zeros(R), "z_pos": np.zeros((R, N)), "z_vel": np.zeros((R, N)),
        "pos_offset": np.zeros((R, N)), "path": np.zeros((R, N), dtype=np.int64)}  # fmt: skip
    return TeamScenario(
        config=recorded_config(plan, t, [m.told_std for m in link_models]), seed=int(seed),
        names=tuple(names), anchors=anchor,
        static=static, links=np.array([lk[:2] for lk in links]).reshape(E, 2),
        mutual=np.array([lk[2] for lk in links], dtype=bool), run_index=np.arange(R), t=t,
        truth=per_run(truth), fix=fix, fix_mask=per_run(fix_mask),
        fix_std=np.broadcast_to(fix_std, (R, N)).copy(), ranges=per_run(ranges),
        range_mask=per_run(range_mask), range_std=np.broadcast_to([m.told_std for m in link_models],
                                                      (R, E)).copy(),
        range_outlier_share=np.broadcast_to([m.outlier_share for m in link_models],
                                            (R, E)).copy(),
        delivered=delivered, x0=x0, P0=P0, odom=per_run(odom), heading=per_run(heading),
        heading0=heading0, source=rec.name, spec=spec,
        odom_density=tuple(models.density(n) for n in names), pair=draws == "paper",
        **factors,
    )  # fmt: skip


def _team_starts_and_fixes(seed, runs, segment, names, truth, heading, fix_std, plan,
                           schedule, fix_epochs, recorded_fix, fix, x0,
                           heading0) -> None:  # fmt: skip
    """A team's draws (``draws='team'``), written into ``fix``, ``x0`` and ``heading0``: per
    run and agent the start from ``start_rng(seed, run, segment, agent)`` (the position
    error, then the heading error), and the agent's fixes: the recording's own
    (``recorded_fix``), or one draw per fix time of the window from the agent's own stream,
    the same whatever the team's events."""
    for a, name in enumerate(names):
        for i in range(runs):
            init = start_rng(seed, i, segment.index, agent_key(name))
            x0[i, a, :2] = truth[a, 0, :2] + fix_std[a] * init.standard_normal(2)
            heading0[i, a] = heading[a, 0] + plan.init_heading_std * init.standard_normal()
            if recorded_fix is not None:
                fix[i, a] = recorded_fix[a]
            else:
                rng = np.random.default_rng(
                    np.random.SeedSequence(seed, spawn_key=(i, 1, agent_key(name))))
                size, sel = schedule[a]
                idx, first = fix_epochs[a]
                noise = fix_std[a] * rng.standard_normal((size, 2))[sel]
                fix[i, a, idx] = truth[a, idx, :2] + noise[first]


def _paper_starts_and_fixes(seed, runs, segment, truth, heading, fix_std, plan, schedule,
                            fix_epochs, fix, x0, heading0) -> None:  # fmt: skip
    """The pair's draws (``draws='paper'``), written into ``fix``, ``x0`` and ``heading0``:
    per run, the fix noise of the whole window's schedules from ``run_rng(seed, run)``, the
    anchor's then the other's, one draw per fix time; per run and segment, the start from
    ``start_rng(seed, run, segment)``: the anchor's position error, the other's, then the
    two heading errors."""
    for i in range(runs):
        rng = run_rng(seed, i)
        for a in (0, 1):
            size, sel = schedule[a]
            idx, first = fix_epochs[a]
            noise = fix_std[a] * rng.standard_normal((size, 2))[sel]
            fix[i, a, idx] = truth[a, idx, :2] + noise[first]
        init = start_rng(seed, i, segment.index)
        for a in (0, 1):
            x0[i, a, :2] = truth[a, 0, :2] + fix_std[a] * init.standard_normal(2)
        heading0[i] = heading[:, 0] + plan.init_heading_std * init.standard_normal(2)


def recorded_scenario(
    rec: Recording,
    a1: str,
    a2: str,
    runs: int = 10,
    seed: int = 0,
    plan: FixPlan | None = None,
    start: float = 0.0,
    duration: float | None = None,
    segment: Segment | None = None,
) -> TeamScenario:
    """The recording's window [t0 + start, t0 + start + duration] as ``runs`` runs, or, with
    ``segment``, that part of a window (``start`` and ``duration`` then unused; the window
    is checked by :func:`recorded_window` once for every segment): the team of two
    ``a1`` (the anchor) and ``a2`` that :func:`~coopfg.datasets.recorded_team.recorded_team`
    makes with the pair's draws (``draws='paper'``): the pair (``pair`` set)."""
    return recorded_team(rec, [a1, a2], [a1], runs, seed, plan, start, duration, mutual=False,
                         segment=segment, draws="paper")  # fmt: skip
