"""``isam2`` and ``isam2-smoother`` on a team: one GTSAM factor graph over every agent's
variables and every range, solved incrementally by iSAM2 (Kaess et al., IJRR 2012).

The graph of one run: per agent a, a prior on its initial state, its motion factors
(the exact constant-velocity factor of :mod:`coopfg.baselines.isam2`, or
``BetweenFactorPose2`` odometry for the unicycle, :mod:`coopfg.baselines.isam2_pose2`) and
its fixes; per link e = (s, t) and epoch k with a usable range, one ``RangeFactor2``
(``RangeFactorPose2``) between p_s,k and p_t,k — added once, whichever ends fuse it in the
decentralized filters (they share one measurement; the graph may count it only once).
Centralized, it sees every measurement whatever the communication graph delivered.

Each epoch's ``ISAM2.update`` gets a fresh graph with only that epoch's new factors and
values (a factor offered twice raises :class:`~coopfg.baselines.isam2.DuplicateFactorError`).
``isam2`` reports each agent's newest state and marginal after every update;
``isam2-smoother`` finishes like the pair's (Levenberg-Marquardt then Gauss-Newton on
iSAM2's graph from its estimate, :func:`coopfg.baselines.isam2.smoothed`), so it equals
batch Levenberg-Marquardt on the full graph (tested, states and marginals).
"""

from __future__ import annotations

import time
from dataclasses import replace

import gtsam
import numpy as np
from coopfg.baselines.isam2 import (
    CVBlocks,
    DuplicateFactorError,
    ISAM2Settings,
    ISAM2Solution,
    cached_solve,
    cv_factor,
    cv_information,
    gaussian_prior,
    graph_checks,
    predicted_range_nis,
    settings_from,
    smoothing_outputs,
)
from coopfg.baselines.isam2_pose2 import anchored_start, as_pose, as_vector, body_to_world
from coopfg.baselines.isam2_restart import DescentCheck, FixCheck, epoch_checks, restarts_entry

from coopfg.estimators.gate import nis_threshold, rejected_entry
from coopfg.estimators.team import TeamEstimates, TeamEstimator
from coopfg.simulation import se2
from coopfg.simulation.motion import motion_model
from coopfg.simulation.team import TeamScenario


class TeamCVGraph:
    """Point2 position and velocity variables of every agent (states [px, py, vx, vy])."""

    dim = 4
    #: as the pair's :attr:`coopfg.baselines.isam2.CVGraph.variables`
    variables = {"x": (2, True), "v": (2, False)}

    def __init__(self, team: TeamScenario, run: int):
        self.team, self.r, self.K1 = team, run, team.epochs + 1
        self.F, Q = team.transitions()
        dt = np.r_[0.0, np.diff(team.t)]
        cache: dict[float, CVBlocks] = {}
        self.blocks_at = [None]
        for k in range(1, len(dt)):
            if float(dt[k]) not in cache:
                cache[float(dt[k])] = CVBlocks(cv_information(float(dt[k]), Q[k]))
            self.blocks_at.append(cache[float(dt[k])])

    def pos(self, a: int, k: int) -> int:
        return gtsam.symbol("x", a * self.K1 + k)

    def vel(self, a: int, k: int) -> int:
        return gtsam.symbol("v", a * self.K1 + k)

    position_key = pos

    def initial(self, a: int) -> tuple[np.ndarray, np.ndarray]:
        return self.team.x0[self.r, a], self.team.P0[self.r, a]

    def insert(self, values: gtsam.Values, a: int, k: int, x: np.ndarray) -> None:
        values.insert(self.pos(a, k), np.asarray(x[:2], float))
        values.insert(self.vel(a, k), np.asarray(x[2:], float))

    def prior(self, a: int):
        return gaussian_prior(self.pos(a, 0), self.vel(a, 0), *self.initial(a))

    def fix(self, a: int, k: int, z: np.ndarray, noise):
        return gtsam.PriorFactorPoint2(self.pos(a, k), z, noise)

    def transitions(self, k: int) -> list[tuple[tuple, object]]:
        quads = [(self.pos(a, k - 1), self.vel(a, k - 1), self.pos(a, k), self.vel(a, k))
                 for a in range(self.team.agents)]  # fmt: skip
        return [(("cv", k), cv_factor(quads, self.blocks_at[k]))]

    def range(self, k: int, s: int, t: int, r: float, noise):
        return gtsam.RangeFactor2(self.pos(s, k), self.pos(t, k), r, noise)

    def predict(self, x: np.ndarray, k: int, a: int) -> np.ndarray:
        return self.F[k] @ x

    def newest(self, isam: gtsam.ISAM2, a: int, k: int) -> np.ndarray:
        return np.concatenate([isam.calculateEstimatePoint2(self.pos(a, k)),
                               isam.calculateEstimatePoint2(self.vel(a, k))])  # fmt: skip

    def state(self, est: gtsam.Values, a: int, k: int) -> np.ndarray:
        return np.concatenate([est.atPoint2(self.pos(a, k)), est.atPoint2(self.vel(a, k))])

    def covariance(self, solver, a: int, k: int, x: np.ndarray) -> np.ndarray:
        return solver.jointMarginalCovariance([self.pos(a, k), self.vel(a, k)]).fullMatrix()

    def restart_candidates(self, fixes, fix_ok, a: int, k: int) -> list:
        """None beyond iSAM2's own estimate (as the pair's CV graph)."""
        return []


class TeamPoseGraph:
    """Pose2 variables of every agent (states [px, py, theta]), odometry-driven."""

    dim = 3
    #: every pose is in a nonlinear factor: one threshold for all (:meth:`ISAM2Settings.params`)
    variables = None

    def __init__(self, team: TeamScenario, run: int):
        self.team, self.r, self.K1 = team, run, team.epochs + 1
        self.motion = motion_model(team.subset([run]), "unicycle")
        self._initial = {a: tuple(m[0] for m in self.motion.initial(a)) for a in range(team.agents)}

    def key(self, a: int, k: int) -> int:
        return gtsam.symbol("y", a * self.K1 + k)

    position_key = key

    def initial(self, a: int) -> tuple[np.ndarray, np.ndarray]:
        return self._initial[a]

    def insert(self, values: gtsam.Values, a: int, k: int, x: np.ndarray) -> None:
        values.insert(self.key(a, k), as_pose(x))

    def prior(self, a: int):
        x0, P0 = self.initial(a)
        T = body_to_world(x0[2])
        noise = gtsam.noiseModel.Gaussian.Covariance(T.T @ P0 @ T)
        return gtsam.PriorFactorPose2(self.key(a, 0), as_pose(x0), noise)

    def fix(self, a: int, k: int, z: np.ndarray, noise):
        return gtsam.PoseTranslationPrior2D(self.key(a, k), gtsam.Point2(*z), noise)

    def transitions(self, k: int) -> list[tuple[tuple, object]]:
        odom = self.team.odom[self.r]
        return [
            (("odometry", a, k), gtsam.BetweenFactorPose2(
                self.key(a, k - 1), self.key(a, k), as_pose(odom[a, k]),
                gtsam.noiseModel.Gaussian.Covariance(self.motion.noise(k, a))))
            for a in range(self.team.agents)
        ]  # fmt: skip

    def range(self, k: int, s: int, t: int, r: float, noise):
        return gtsam.RangeFactorPose2(self.key(s, k), self.key(t, k), r, noise)

    def predict(self, x: np.ndarray, k: int, a: int) -> np.ndarray:
        return se2.compose(x, self.team.odom[self.r, a, k])

    def newest(self, isam: gtsam.ISAM2, a: int, k: int) -> np.ndarray:
        return as_vector(isam.calculateEstimatePose2(self.key(a, k)))

    def state(self, est: gtsam.Values, a: int, k: int) -> np.ndarray:
        return as_vector(est.atPose2(self.key(a, k)))

    def covariance(self, solver, a: int, k: int, x: np.ndarray) -> np.ndarray:
        T = body_to_world(x[2])
        return T @ solver.marginalCovariance(self.key(a, k)) @ T.T

    def restart_candidates(self, fixes, fix_ok, a: int, k: int) -> list:
        """Agent a's fix-anchored dead reckoning
        (:func:`coopfg.baselines.isam2_pose2.anchored_start`)."""
        keys = [self.key(a, j) for j in range(k + 1)]
        return [anchored_start(keys, self.initial(a)[0], self.team.odom[self.r, a], fixes[a],
                               fix_ok[a])]  # fmt: skip


class TeamRunGraph:
    """The factors and initial values of one run of a team, handed out epoch by epoch;
    every factor at most once. With ``keep_history``, ``full_graph`` and ``initial``
    accumulate everything handed out (for batch solvers and checks)."""

    def __init__(self, team: TeamScenario, run: int, settings: ISAM2Settings,
                 keep_history: bool = False):  # fmt: skip
        self.team, self.r = team, run
        self.model = (TeamPoseGraph if settings.motion == "unicycle" else TeamCVGraph)(team, run)
        self.fix_ok = team.usable_fix()[run]
        self.range_ok = team.usable_ranges()[run]
        self.fix_std = [float(s) for s in team.model_fix_std[run]]
        self.fix_noise = [gtsam.noiseModel.Isotropic.Sigma(2, s) for s in self.fix_std]
        self.range_noise = []
        for s in team.model_range_std[run]:
            noise = gtsam.noiseModel.Isotropic.Sigma(1, float(s))
            if settings.huber_k is not None:
                noise = gtsam.noiseModel.Robust.Create(
                    gtsam.noiseModel.mEstimator.Huber.Create(settings.huber_k), noise)  # fmt: skip
            self.range_noise.append(noise)
        self.gate = nis_threshold(settings.range_gate)
        self.rejected = 0
        self.restarts = 0  # batch restarts by the fix check
        self.seen: set[tuple] = set()
        self.keep_history = keep_history
        self.full_graph, self.initial = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for a in range(team.agents):
            if not np.all(np.linalg.eigvalsh(self.model.initial(a)[1]) > 0):
                raise ValueError(f"iSAM2 needs a positive-definite initial covariance for "
                                 f"agent {team.names[a]}")  # fmt: skip

    def _add(self, graph, label: tuple, factor) -> None:
        if label in self.seen:
            raise DuplicateFactorError(f"factor {label} is already in the graph")
        self.seen.add(label)
        graph.add(factor)
        if self.keep_history:
            self.full_graph.add(factor)

    def epoch(self, k: int, guess: list[np.ndarray]):
        team, r, m = self.team, self.r, self.model
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for a in range(team.agents):
            m.insert(values, a, k, guess[a])
            if k == 0:
                self._add(graph, ("prior", a), m.prior(a))
            if self.fix_ok[a, k]:
                z = np.asarray(team.fix[r, a, k], float)
                self._add(graph, ("fix", a, k), m.fix(a, k, z, self.fix_noise[a]))
        if k > 0:
            for label, factor in m.transitions(k):
                self._add(graph, label, factor)
        if not np.isfinite(self.gate):
            for e in np.flatnonzero(self.range_ok[:, k]):
                self._add_range(graph, e, k)
        if self.keep_history:
            self.initial.insert(values)
        return graph, values

    def _add_range(self, graph, e: int, k: int) -> None:
        s, t = self.team.links[e]
        factor = self.model.range(k, int(s), int(t), float(self.team.ranges[self.r, e, k]),
                                  self.range_noise[e])  # fmt: skip
        self._add(graph, ("range", e, k), factor)

    def gated_ranges(self, k: int, isam: gtsam.ISAM2):
        """With the gate on: epoch k's ranges whose NIS against iSAM2's estimate (the epoch's
        other factors already in) passes the gate, as a graph (the others counted in
        ``rejected``); None with the gate off."""
        if not np.isfinite(self.gate):
            return None
        graph = gtsam.NonlinearFactorGraph()
        var_r = self.team.model_range_std[self.r] ** 2
        for e in np.flatnonzero(self.range_ok[:, k]):
            s, t = self.team.links[e]
            nis = predicted_range_nis(isam, self.model, k, int(t), int(s),
                                      float(self.team.ranges[self.r, e, k]), float(var_r[e]))
            if nis > self.gate:
                self.rejected += 1
            else:
                self._add_range(graph, e, k)
        return graph


def settle(isam: gtsam.ISAM2, graph, values, settings: ISAM2Settings) -> int:
    """One epoch's updates: the new factors and values, ``settings.iterations`` updates in
    all, then more while the last relinearized a variable, up to ``team_iterations``
    (ISAM2Settings). Returns the number of updates."""
    result = isam.update(graph, values)
    n = 1
    while n < settings.iterations or (n < settings.team_iterations
                                      and result.getVariablesRelinearized() > 0):  # fmt: skip
        result = isam.update()
        n += 1
    return n


def solve_team_run(team: TeamScenario, r: int, settings: ISAM2Settings,
                   want_smoothed: bool = True, keep_history: bool = False):  # fmt: skip
    """iSAM2 over run r of ``team``: (causal x, P, smoothed x, P, seconds...), the graph, iSAM2."""
    if settings.factorization == "auto":
        try:
            return solve_team_run(team, r, replace(settings, factorization="cholesky"),
                                  want_smoothed, keep_history)  # fmt: skip
        except RuntimeError as err:
            if "Indeterminate" not in str(err):
                raise
            return solve_team_run(team, r, replace(settings, factorization="qr"),
                                  want_smoothed, keep_history)  # fmt: skip
    N, K = team.agents, team.epochs
    g = TeamRunGraph(team, r, settings, keep_history)
    m = g.model
    params = settings.params(team=True, variables=m.variables)
    isam = gtsam.ISAM2(params)
    check = FixCheck(settings.restart_check)
    descent = DescentCheck(FixCheck(settings.descent_check))
    sparse = [a for a in range(N) if not team.anchors[a]]
    cx, cP = np.empty((N, K + 1, m.dim)), np.empty((N, K + 1, m.dim, m.dim))
    t_update = t_causal = 0.0
    guess = [m.initial(a)[0].copy() for a in range(N)]
    for k in range(K + 1):
        t0 = time.perf_counter()
        graph, values = g.epoch(k, guess)
        descent.begin(values)
        if np.isfinite(g.gate):  # the epoch without its ranges, then those that pass
            descent.add(graph)
            isam.update(graph, values)
            graph, values = g.gated_ranges(k, isam), gtsam.Values()
        descent.add(graph)
        settle(isam, graph, values, settings)
        # the sparsely fixed agents, as the pair checks A2's fixes
        fresh = epoch_checks(isam, m, k, sparse, team.fix[r], g.fix_ok, g.fix_std, check,
                             descent, params)  # fmt: skip
        if fresh is not None:
            isam, g.restarts = fresh, g.restarts + 1
        newest = [m.newest(isam, a, k) for a in range(N)]
        if k < K:
            # initial values of epoch k+1: the prediction of the newest estimate; for an
            # anchor with a fix there, the fix (as the pair does for A1)
            for a in range(N):
                if team.anchors[a] and g.fix_ok[a, k + 1]:
                    guess[a] = m.predict(guess[a], k + 1, a)
                    guess[a][:2] = team.fix[r, a, k + 1]
                else:
                    guess[a] = m.predict(newest[a], k + 1, a)
        t1 = time.perf_counter()
        for a in range(N):
            cx[a, k] = newest[a]
            cP[a, k] = m.covariance(isam, a, k, newest[a])
        t_causal += time.perf_counter() - t1
        t_update += t1 - t0
    sx, sP, t_smooth = smoothing_outputs(isam, settings, want_smoothed, _read_team(m, N, K))
    return (cx, cP, sx, sP, t_update, t_causal, t_smooth), g, isam


def _read_team(model, agents: int, epochs: int):
    """Every agent's state and covariance at every epoch from a smoothed (estimate, tree)."""

    def read(est, tree):
        x = np.stack([np.stack([model.state(est, a, k) for k in range(epochs + 1)])
                      for a in range(agents)])  # fmt: skip
        P = np.stack([np.stack([model.covariance(tree, a, k, x[a, k]) for k in range(epochs + 1)])
                      for a in range(agents)])  # fmt: skip
        return x, P

    return read


def solve_team(team: TeamScenario, settings: ISAM2Settings) -> ISAM2Solution:
    """Team iSAM2 over every run, the smoothing left pending (as :func:`solve`)."""
    runs = [solve_team_run(team, r, settings, want_smoothed="later") for r in range(team.runs)]
    cx, cP, pending, _, tu, tc, _ = zip(*(out for out, _, _ in runs), strict=True)
    return ISAM2Solution(np.stack(cx), np.stack(cP), None, None, sum(tu), sum(tc), 0.0,
                         rejected=sum(g.rejected for _, g, _ in runs),
                         restarts=sum(g.restarts for _, g, _ in runs),
                         pending=list(pending))  # fmt: skip


class _TeamISAM2(TeamEstimator):
    part: str

    def estimate(self, team: TeamScenario) -> TeamEstimates:
        sol = cached_solve(solve_team, team, settings_from(self.filter_config))
        if self.part == "smoothed":
            sol.finish_smoothing()
        return TeamEstimates(
            self.name, getattr(sol, f"{self.part}_x"), getattr(sol, f"{self.part}_P"),
            {**team.skipped_counts(),
             **rejected_entry(nis_threshold(self.filter_config.range_gate), sol.rejected),
             **restarts_entry(graph_checks(self.filter_config), sol.restarts)},
            seconds=sol.update_seconds + getattr(sol, f"{self.part}_seconds"),
            motion=self.filter_config.motion,
        )  # fmt: skip


class TeamISAM2Causal(_TeamISAM2):
    name = "isam2"
    summary = "GTSAM iSAM2 over the whole team: every agent's newest state after each update"
    part = "causal"


class TeamISAM2Smoother(_TeamISAM2):
    name = "isam2-smoother"
    causal = False
    summary = "GTSAM iSAM2 over the whole team: every state after the last update (smoothed)"
    part = "smoothed"
