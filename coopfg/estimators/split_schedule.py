"""When the split between agents gives up what it may no longer call independent: the
schedule of the sound split (:mod:`coopfg.estimators.team` writes out the rule and why it
is sound), computed once from what every agent can know, for the numpy loop
(:func:`coopfg.estimators.decentralized.filter_agents`) and the compiled kernel alike."""

from __future__ import annotations

import numpy as np

from coopfg.simulation.team import TeamScenario


def fusion_cycles(team: TeamScenario) -> np.ndarray:
    """(N,) bool: whether agent a lies on a cycle of the team's flow of information, the
    directed graph with an edge j -> i wherever i fuses ranges with j's broadcasts (i
    measures a link to j, or the link is mutual): whether what a broadcasts can come back
    to a in a partner's broadcast. Static (the links), so every agent can know it."""
    N = team.agents
    reach = np.zeros((N, N), dtype=bool)
    for e, (s, t) in enumerate(team.links):
        reach[t, s] = True
        if team.mutual[e]:
            reach[s, t] = True
    for m in range(N):  # Warshall's transitive closure
        reach |= reach[:, m, None] & reach[None, m, :]
    return np.diagonal(reach).copy()


def broadcast_fused(team: TeamScenario, fuse_range_with_fix: bool) -> np.ndarray:
    """(R, N, K+1) bool: whether agent a must take it that a partner may fuse its
    epoch-k broadcast, from what a knows at the end of epoch k (:mod:`coopfg.estimators.team`).

    A partner j fuses a's broadcast only over a link whose range j fuses, only if the range
    is usable and only if j has no fix of its own this epoch (unless
    ``fuse_range_with_fix``). j's own broadcast of epoch k says which of its ranges it will
    fuse this epoch (it knows its fix and its ranges when it sends; not whether a's
    broadcast reaches it, nor what its gate will do). Where that broadcast reached a, a
    knows it; where it was lost, a takes it that j fuses, except that a mutual range a
    measured too exists or not for both ends. The pair: A1 hears A2 in every epoch, so A1's
    broadcast counts as fused exactly where A2 has a usable range and no fix."""
    fix_ok, range_ok = team.usable_fix(), team.usable_ranges()
    fuses = np.ones_like(fix_ok) if fuse_range_with_fix else ~fix_ok  # (R, N, K+1)
    out = np.zeros(fix_ok.shape, dtype=bool)
    for e, (s, t) in enumerate(team.links):
        ends = ((s, t), (t, s)) if team.mutual[e] else ((s, t),)
        for fuser, sender in ends:
            said = range_ok[:, e] & fuses[:, fuser]  # in the fuser's broadcast
            unheard = range_ok[:, e] if team.mutual[e] else True
            out[:, sender] |= np.where(team.delivered[:, sender, fuser], said, unheard)
    return out


def split_schedule(team: TeamScenario, fuse_range_with_fix: bool, split_rule: str = "private"):
    """The split's bookkeeping on ``team`` (:mod:`coopfg.estimators.team`):
    ``(reset_kept, reset_sent, keep)``. After agent a's epoch-k broadcast,
    ``reset_sent[r, a, k]``: its broadcast part Pi_sent keeps only what that broadcast did
    not reveal (:func:`~coopfg.estimators.decentralized.unrevealed`; a partner may have
    fused it, :func:`broadcast_fused`);
    ``reset_kept[r, a, k]``: so does the Pi its own fusions use after this epoch (that,
    and it can come back to a, :func:`fusion_cycles`). ``keep[e]``: what of a fusion over
    link e stays the receiver's own (:attr:`~coopfg.estimators.decentralized.Broadcast.keep`:
    'range' on a one-way link, 'none' on a mutual one). 'legacy' (the rule before issue
    #28): nothing is given up and everything stays ('all')."""
    shape = team.usable_fix().shape
    if split_rule == "legacy":
        never = np.zeros(shape, dtype=bool)
        return never, never, ["all"] * len(team.links)
    if split_rule != "private":
        raise ValueError(f"split_schedule: unknown split rule {split_rule!r}")
    fused = broadcast_fused(team, fuse_range_with_fix)
    keep = ["none" if m else "range" for m in team.mutual]
    return fused & fusion_cycles(team)[None, :, None], fused, keep
