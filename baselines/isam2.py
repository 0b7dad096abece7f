"""``isam2``, ``isam2-smoother`` and ``isam2-matched``: the centralized optimum, one GTSAM
factor graph over every agent of a team (the pair is the team of two) solved incrementally by
iSAM2 (Kaess et al., "iSAM2: Incremental smoothing and mapping using the Bayes tree", IJRR
2012). The graph and how it is handed out epoch by epoch are in
:mod:`coopfg.baselines.isam2_graph`; this module is the loop and the estimators.

Each epoch: the epoch's new factors and values (with the gate on, without its ranges first,
then the ranges that pass it against iSAM2's estimate), ``ISAM2.update`` (the update rule
below), the checks (:mod:`coopfg.baselines.isam2_restart`), then each agent's newest state
and marginal: the causal estimate. Relinearization (``ISAM2Settings``): threshold 1.0 on
every position's delta, checked at every update (``relinearizeSkip = 1``); the range factors
are the only nonlinear ones of the CV graph.

The update rule: on a team, the epoch's updates go on while the last one relinearized a
variable (``team_iterations``), since mutual range-only teams need them; on the pair, a fixed
number per epoch (``iterations``), so that the pair's numbers stay those pinned
(``tests/test_pair_unchanged.py``), chosen by the team (:meth:`ISAM2Causal.settings`: the
pair's team of two, whoever calls), not by the method called, so that a subclass's own
``estimate`` keeps it.

``isam2`` and ``isam2-smoother`` share one causal pass; the smoother then finishes the pass's
final graph with Newton steps from iSAM2's estimate (:mod:`coopfg.baselines.isam2_smoother`),
so ``isam2-smoother`` equals batch Levenberg-Marquardt on the full graph and its covariances
equal ``gtsam.Marginals`` (tested); ``isam2`` alone never smooths.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, replace

import gtsam
import numpy as np
from coopfg.baselines.isam2_graph import RunGraph
from coopfg.baselines.isam2_restart import DescentCheck, FixCheck, epoch_checks, restarts_entry
from coopfg.baselines.isam2_smoother import smoothed

from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.gate import nis_threshold, rejected_entry
from coopfg.estimators.messages import raw_measurement_numbers
from coopfg.simulation.team import TeamScenario


@dataclass(frozen=True)
class ISAM2Settings:
    """iSAM2 relinearization and the range factors' robust kernel."""

    #: Relinearize a variable when its delta exceeds this [m, m/s]. Measured on 16 default
    #: runs: 0.01 -> 1.10 s/run, 1.0 -> 0.36 s/run, with causal RMSE equal to 0.03% and
    #: smoothed RMSE to 0.2% (the smoother is iterated to convergence at the end anyway).
    relinearize_threshold: float = 1.0
    #: the same for Pose2 variables (unicycle model): radians and metres, on robots that move
    #: centimetres per second. Measured on MR.CLAM 1->2 (3 runs, 300 s): 1.0 -> causal RMSE
    #: 0.62 m and ANEES 15 (headings kept at stale linearization points); 0.1 -> 0.30 m, 2.1;
    #: 0.01 -> 0.29 m, 1.9 at 2.3x the time of 0.1.
    pose_relinearize_threshold: float = 0.01
    #: Check for relinearization at every update (10, GTSAM's default, delays it and costs
    #: causal accuracy: +0.8% RMSE measured).
    relinearize_skip: int = 1
    #: ISAM2.update calls per epoch: one takes a single Gauss-Newton step, so on a hard
    #: range-only problem the causal estimate depends on the update count (measured: 1.5 m
    #: between a grid and the same grid without its blank epochs; 0.04 m with 3, 1e-11 with
    #: 10 iterations, which reach the MAP of the graph so far).
    iterations: int = 1
    #: On a team (``update_rule='settle'``): after those ``iterations``, further updates
    #: while the last one relinearized a variable, up to this many in all (1: none).
    #: Mutual range-only teams need them: with one Gauss-Newton step per epoch the causal
    #: estimate of 1 of 40 runs of a 4-agent test team diverged to 1 km while the MAP of the
    #: graph so far stayed within 10 m (measured: pooled RMSE of the non-anchors 48.9 m with
    #: one step, 3.58 m with this rule, 3.59 m with 10 fixed updates, at 1.4x and 1.6x the
    #: time of one step). The pair keeps ``iterations`` alone, its numbers unchanged.
    team_iterations: int = 20
    #: 'settle' (teams): the updates above; 'fixed' (the pair, its numbers pinned):
    #: ``iterations`` updates per epoch (one more to add the ranges the gate admitted) and
    #: the pair's ``pose_relinearize_threshold``
    update_rule: str = "settle"
    #: ``pose_relinearize_threshold`` on a team. Settling each epoch at 0.01 relinearized
    #: thousands of poses per epoch on MR.CLAM's five robots (measured, 200 s windows, 2 runs:
    #: 515 s against 38 s at 0.1 from 600 s, the non-anchors' RMSE 0.516 m both, ANEES
    #: 2.1-2.3 both; from 0 s 0.387 m against 0.355 m; Plaza1's team from 300 s 0.30 m both,
    #: 2.3x faster), and its cost per epoch grew 7x from the first half of the window to the
    #: second (1.9x at 0.1).
    team_pose_relinearize_threshold: float = 0.1
    #: Huber threshold (in standard deviations) for the range factors; None: plain Gaussian.
    huber_k: float | None = None
    #: iSAM2 leaves variables whose step is below the relinearization threshold at a stale
    #: linearization point, so after the last update the smoother finishes with Newton
    #: steps (:mod:`coopfg.baselines.isam2_smoother`) on iSAM2's own graph from iSAM2's
    #: estimate until the largest step is below this:
    #: ``isam2-smoother`` is then the batch optimum (:func:`smoothed`).
    smoother_tolerance: float = 1e-10
    #: GTSAM's wildfire threshold (``ISAM2GaussNewtonParams``): back-substitution stops
    #: where a clique's delta changed by less than this, so ``calculateEstimate`` returns
    #: a delta that is stale by up to it. GTSAM's default 0.001 left iSAM2's estimate
    #: far above its own linear system's solution wherever a factor is stiff (a static
    #: agent's odometry, precise fixes): on the events example (one run, 90 s) the error
    #: at iSAM2's estimate rose over 600 of 1012 epochs (median 10, up to 1500) and the
    #: descent check re-solved 600 times, 42 s a run; at 0 the same run rose 8 times,
    #: 3.8 s a run (2.1 s without the checks), the team's RMSE 0.085 m both. MR.CLAM's
    #: five robots (120 s): 166 -> 24 restarts, 46 -> 18 s; Plaza1: 145 -> 1 restarts.
    #: 0 propagates every change: iSAM2's estimate is then its linear system's solution.
    #: ``coopfg dataset`` takes 0 (``RECORDING_WILDFIRE_THRESHOLD``); simulations keep
    #: GTSAM's 0.001, where 0 cost 30-80% more time on the default scenario's pair (20 runs
    #: alone: 8.9-9.8 s against 6.8 s; the README's main job: isam2 0.38 against 0.21 s a
    #: run, 159 against 87 s in all) for a causal RMSE equal to 1e-5 m.
    wildfire_threshold: float = 0.001
    #: iSAM2's step: 'gauss-newton' (one Gauss-Newton step per update) or 'dogleg' (Powell's
    #: dogleg with an adaptive trust region: RISE, Rosen, Kaess & Leonard, IEEE T-RO 2014)
    optimizer: str = "gauss-newton"

    #: 'cholesky' (fast), 'qr' (robust to poor conditioning), or 'auto': Cholesky, and a run
    #: whose Cholesky meets an "indeterminate" (numerically indefinite) system is solved
    #: again with QR. Seen on MR.CLAM: 0.1 m ranges, no A2 fix yet, gaps of 0.02 s.
    factorization: str = "auto"
    #: the motion model (``FilterConfig.motion``): 'cv' or 'unicycle' (Pose2 graph)
    motion: str = "cv"
    #: the graph's outlier gate (``FilterConfig.isam2_range_gate``,
    #: :mod:`coopfg.estimators.gate`): a range whose NIS against iSAM2's estimate and joint
    #: marginal of the two poses, before it is added, exceeds the chi-square(1) quantile of
    #: this probability stays out of the graph (0, the default: every range goes in)
    range_gate: float = 0.0
    #: check only the top of the Bayes tree for variables to relinearize, descending only
    #: into cliques that have one (GTSAM's enablePartialRelinearizationCheck), instead of
    #: every variable at every update: the full check costs time proportional to the graph
    partial_relinearization_check: bool = False
    #: the fix check (:mod:`coopfg.baselines.isam2_restart`): after an epoch with a position
    #: fix whose NIS against iSAM2's posterior exceeds the chi-square(2) quantile of this
    #: probability, the graph so far is re-solved in batch and iSAM2 restarts from the
    #: optimum if it is clearly lower (0: never)
    restart_check: float = 0.0
    #: the descent check (same module): after an epoch whose updates raised the graph's
    #: error by more than half the chi-square(1) quantile of this probability, the same
    #: re-solve from iSAM2's estimate (0: never; coopfg dataset 0.999)
    descent_check: float = 0.0
    #: the descent check reads the whole graph's error every this many epochs
    #: (:class:`~coopfg.baselines.isam2_restart.DescentCheck`; Python only, no option).
    #: 1: at 10, on MR.CLAM 4 -> 3 (180 s, run 29) the rises that the next updates partly
    #: undid went unseen, no restart, and iSAM2 ended 1538 above LM from its own estimate;
    #: at 1 one restart brought it below a tenth of that. (With a longer period the epochs
    #: after a run's last reading go unchecked.)
    descent_period: int = 1

    def params(
        self,
        factorization: str | None = None,
        team: bool = False,
        variables: dict[str, tuple[int, bool]] | None = None,
    ) -> gtsam.ISAM2Params:
        """GTSAM's parameters; ``variables`` (a graph model's): each Symbol character's
        dimension and whether a nonlinear factor involves it. A variable in linear factors
        only (a CV graph's velocities) is then never relinearized: its linearization is
        the same at any point, so relinearizing it costs re-elimination and changes nothing
        (measured on the default scenario: 5% of the relinearized variables; 7% off the
        pair's causal pass and 9% off a 4-agent team's, estimates equal to 3e-11 m)."""
        p = gtsam.ISAM2Params()
        pose = self.team_pose_relinearize_threshold if team else self.pose_relinearize_threshold
        threshold = pose if self.motion == "unicycle" else self.relinearize_threshold
        if variables is None:
            p.setRelinearizeThreshold(threshold)
        else:
            per_character = gtsam.ISAM2ThresholdMap()
            for character, (dim, nonlinear) in variables.items():
                per_character.insert((character, np.full(dim, threshold if nonlinear else np.inf)))
            p.setRelinearizeThreshold(per_character)
        p.relinearizeSkip = self.relinearize_skip
        if self.optimizer not in ("gauss-newton", "dogleg"):
            raise ValueError(f"iSAM2's optimizer is 'gauss-newton' or 'dogleg', not "
                             f"{self.optimizer!r}")  # fmt: skip
        if self.optimizer == "dogleg":
            step = gtsam.ISAM2DoglegParams()
            step.setWildfireThreshold(self.wildfire_threshold)
        else:
            step = gtsam.ISAM2GaussNewtonParams(self.wildfire_threshold)
        p.setOptimizationParams(step)
        p.enablePartialRelinearizationCheck = self.partial_relinearization_check
        kind = factorization or self.factorization
        p.setFactorization("QR" if kind == "qr" else "CHOLESKY")
        return p


def settle(isam: gtsam.ISAM2, graph, values, settings: ISAM2Settings) -> int:
    """One epoch's updates: the new factors and values, ``settings.iterations`` updates in
    all, then (``update_rule='settle'``) more while the last relinearized a variable, up to
    ``team_iterations``. Returns the number of updates."""
    result = isam.update(graph, values)
    n = 1
    most = settings.team_iterations if settings.update_rule == "settle" else settings.iterations
    while n < settings.iterations or (n < most and result.getVariablesRelinearized() > 0):
        result = isam.update()
        n += 1
    return n


def solve_run(team: TeamScenario, r: int, settings: ISAM2Settings, want_smoothed=True,
              keep_history: bool = False, on_epoch=None, report=None):  # fmt: skip
    """iSAM2 over run r of ``team``. Returns ((causal x, P, smoothed x, P, update seconds,
    causal seconds, smoothing seconds), the :class:`~coopfg.baselines.isam2_graph.RunGraph`,
    iSAM2): x (N, K+1, n), P (N, K+1, n, n), NaN for an agent not in ``report`` (the agents
    whose estimates are read; None: every agent). ``want_smoothed``: True smooths now, False
    leaves the smoothed x and P None, and 'later' returns, in x's place, the call that
    smooths the final graph (:func:`final_graph_smoother`). The graph's ``full_graph`` and
    ``initial`` are filled only with ``keep_history`` (then they hold the graph so far during
    the run); ``graph.epoch_seconds`` holds each epoch's time. ``on_epoch(k, isam, graph)``,
    if given, is called after each epoch (checks; :func:`causal_optimality`)."""
    if settings.factorization == "auto":
        try:
            return solve_run(team, r, replace(settings, factorization="cholesky"),
                             want_smoothed, keep_history, on_epoch, report)  # fmt: skip
        except RuntimeError as err:
            if "Indeterminate" not in str(err):
                raise
            return solve_run(team, r, replace(settings, factorization="qr"), want_smoothed,
                             keep_history, on_epoch, report)  # fmt: skip
    N, K = team.agents, team.epochs
    report = list(range(N)) if report is None else [int(a) for a in report]
    g = RunGraph(team, r, settings, keep_history)
    m = g.model
    params = settings.params(team=settings.update_rule == "settle", variables=m.variables)
    isam = gtsam.ISAM2(params)
    check = FixCheck(settings.restart_check)
    descent = DescentCheck(FixCheck(settings.descent_check), settings.descent_period)
    previous = None  # the agents' newest states after the last epoch (the descent check)
    # the sparsely fixed agents' fixes are checked: between them iSAM2 can wander into a
    # wrong basin; an anchor's (every second on recordings) cost 50% more time on MR.CLAM
    # 1 -> 2 for a marginal read per fix, with no restart
    sparse = [a for a in range(N) if not team.anchors[a]]
    anchors = team.anchors.tolist()
    cx, cP = np.full((N, K + 1, m.dim), np.nan), np.full((N, K + 1, m.dim, m.dim), np.nan)
    t_update = t_causal = 0.0
    g.epoch_seconds = np.zeros(K + 1)
    guess = [m.initial(a)[0].copy() for a in range(N)]
    for k in range(K + 1):
        t0 = time.perf_counter()
        graph, values = g.epoch(k, guess)
        descent.begin(values, previous)
        if g.gated:  # the epoch without its ranges, then those that pass the gate
            descent.add(graph)
            isam.update(graph, values)
            graph, values = g.gated_ranges(k, isam), gtsam.Values()
            if settings.update_rule == "fixed" and graph.size() == 0:
                graph = None  # the pair's rule: no update for ranges that are not there
        if graph is None:
            for _ in range(settings.iterations - 1):
                isam.update()
        else:
            descent.add(graph)
            settle(isam, graph, values, settings)
        fresh = epoch_checks(isam, m, k, sparse, g.fixes, g.fix_ok, g.fix_std, check, descent,
                             params)  # fmt: skip
        if fresh is not None:
            isam, g.restarts = fresh, g.restarts + 1
        newest = {a: m.newest(isam, a, k) for a in report}
        if descent.on:  # where the next epoch's factors enter: every agent's newest state
            previous = gtsam.Values()
            for a in range(N):
                if a not in newest:
                    newest[a] = m.newest(isam, a, k)
                m.insert(previous, a, k, newest[a])
        if k < K:
            # initial values of epoch k+1: the prediction of the newest estimate; for an
            # anchor with a fix there, the fix (the range factors see positions only),
            # which saves reading the anchor's estimate back
            for a in range(N):
                if anchors[a] and g.fix_flags[a][k + 1]:
                    guess[a] = m.predict(guess[a], k + 1, a)
                    guess[a][:2] = g.fixes[a, k + 1]
                else:
                    x = newest[a] if a in newest else m.newest(isam, a, k)
                    guess[a] = m.predict(x, k + 1, a)
        t1 = time.perf_counter()
        for a in report:
            cx[a, k] = newest[a]
            cP[a, k] = m.covariance(isam, a, k, newest[a])
        t_causal += time.perf_counter() - t1
        t_update += t1 - t0
        g.epoch_seconds[k] = time.perf_counter() - t0
        if on_epoch is not None:
            on_epoch(k, isam, g)
    sx, sP, t_smooth = smoothing_outputs(isam, settings, want_smoothed, _reader(m, N, K, report))
    return (cx, cP, sx, sP, t_update, t_causal, t_smooth), g, isam


def _reader(model, agents: int, epochs: int, report: list[int]):
    """The reported agents' states and covariances at every epoch from a smoothed
    (estimate, tree); NaN for the others."""

    def read(est, tree):
        x = np.full((agents, epochs + 1, model.dim), np.nan)
        P = np.full((agents, epochs + 1, model.dim, model.dim), np.nan)
        for a in report:
            for k in range(epochs + 1):
                x[a, k] = model.state(est, a, k)
                P[a, k] = model.covariance(tree, a, k, x[a, k])
        return x, P

    return read


def pair_settings(settings: ISAM2Settings) -> ISAM2Settings:
    """The pair's iSAM2: its update rule (``iterations`` updates per epoch) and its pose
    threshold, which keep the pair's numbers those pinned."""
    return replace(settings, update_rule="fixed")


def solve_pair_run(pair: TeamScenario, r: int, settings: ISAM2Settings, want_smoothed=True,
                   keep_history: bool = True, on_epoch=None):  # fmt: skip
    """:func:`solve_run` on the pair (A1 agent 0, A2 agent 1) with the pair's rule
    (:func:`pair_settings`); the estimates returned are A2's, (K+1, n)."""
    (cx, cP, sx, sP, *seconds), g, isam = solve_run(
        pair, r, pair_settings(settings), want_smoothed, keep_history, on_epoch, report=(1,))
    if want_smoothed == "later":
        sx = _a2_of(sx)
    elif want_smoothed:
        sx, sP = sx[1], sP[1]
    return (cx[1], cP[1], sx, sP, *seconds), g, isam


def _a2_of(smooth):
    """The pending smoothing call ``smooth``, returning A2's (x, P, seconds) only."""

    def a2():
        x, P, seconds = smooth()
        return x[1], P[1], seconds

    return a2


def causal_optimality(sc: TeamScenario, run: int, settings: ISAM2Settings, epochs,
                      agent: int = 1) -> list[dict]:  # fmt: skip
    """Causal iSAM2 against batch Levenberg-Marquardt over the graph so far, at ``epochs``
    of ``run``: per epoch the error (negative log-likelihood) of iSAM2's estimate and of
    LM's optimum started from it, and the distance between their newest positions of
    ``agent`` (the pair's A2 by default). The causal optimum is LM's; iSAM2 falls short by
    the error excess. The pair runs with the pair's rule (:func:`solve_pair_run`)."""
    epochs = set(int(k) for k in epochs)
    rows = []

    def check(k, isam, g):
        if k not in epochs:
            return
        est = isam.calculateEstimate()
        graph = g.full_graph
        p = gtsam.LevenbergMarquardtParams()
        p.setRelativeErrorTol(1e-10)
        p.setAbsoluteErrorTol(0.0)
        p.setMaxIterations(100)
        lm = gtsam.LevenbergMarquardtOptimizer(graph, est, p).optimize()
        a, b = g.model.state(est, agent, k), g.model.state(lm, agent, k)
        rows.append({"epoch": k, "isam2_error": float(graph.error(est)),
                     "lm_error": float(graph.error(lm)),
                     "a2_position_gap": float(np.hypot(*(a[:2] - b[:2])))})  # fmt: skip

    if sc.pair:
        solve_pair_run(sc, run, settings, want_smoothed=False, keep_history=True, on_epoch=check)
    else:
        solve_run(sc, run, settings, want_smoothed=False, keep_history=True, on_epoch=check)
    return rows


def solve(team: TeamScenario, settings: ISAM2Settings, report=None) -> ISAM2Solution:
    """iSAM2 over every run of ``team`` (one graph per run), the smoothing left pending;
    estimates (R, N, K+1, ...), NaN for an agent not in ``report`` (None: every agent)."""
    runs = [solve_run(team, r, settings, want_smoothed="later", report=report)
            for r in range(team.runs)]  # fmt: skip
    cx, cP, pending, _, tu, tc, _ = zip(*(out for out, _, _ in runs), strict=True)
    return ISAM2Solution(
        np.stack(cx), np.stack(cP), None, None, sum(tu), sum(tc), 0.0,
        rejected=sum(g.rejected for _, g, _ in runs), restarts=sum(g.restarts for _, g, _ in runs),
        pending=list(pending),
    )


@dataclass
class ISAM2Solution:
    """Causal (after each epoch's update) and smoothed (after the last) estimates of every
    agent, (R, N, K+1, n).

    A solve leaves the smoothing to :meth:`finish_smoothing`, which ``isam2-smoother`` calls:
    ``isam2`` alone never pays for it, and the two together make one causal pass, whose
    final graphs the smoother finishes. Until then ``smoothed_x``/``smoothed_P`` are None
    and ``pending`` holds, per run, the call that smooths it."""

    causal_x: np.ndarray
    causal_P: np.ndarray
    smoothed_x: np.ndarray | None
    smoothed_P: np.ndarray | None
    update_seconds: float
    causal_seconds: float  # marginals after each update
    smoothed_seconds: float  # estimate and marginals after the last update
    #: ranges the gate kept out of the graphs (every run)
    rejected: int = 0
    #: batch restarts by the fix check (every run; :mod:`coopfg.baselines.isam2_restart`)
    restarts: int = 0
    #: per run, a call returning (smoothed x, smoothed P, seconds) from its final graph
    pending: list | None = None

    def finish_smoothing(self) -> None:
        """Smooth every run's final graph (:func:`smoothed`), once."""
        if self.pending is None:
            return
        xs, Ps, seconds = zip(*(finish() for finish in self.pending), strict=True)
        self.smoothed_x, self.smoothed_P = np.stack(xs), np.stack(Ps)
        self.smoothed_seconds = float(sum(seconds))
        self.pending = None


def _smooth_final_graph(graph, estimate, settings: ISAM2Settings, read):
    """(x, P, seconds) of ``read(estimate, tree)`` on the smoothed solution of a run's final
    graph; Cholesky first under 'auto', QR if it meets an indeterminate system."""
    t0 = time.perf_counter()
    robust = settings.huber_k is not None
    try:
        est, tree = smoothed(graph, estimate, settings.smoother_tolerance,
                             qr=settings.factorization == "qr", robust=robust)  # fmt: skip
    except RuntimeError as err:
        if "Indeterminate" not in str(err) or settings.factorization == "qr":
            raise
        est, tree = smoothed(graph, estimate, settings.smoother_tolerance, qr=True,
                             robust=robust)  # fmt: skip
    x, P = read(est, tree)
    return x, P, time.perf_counter() - t0


def final_graph_smoother(isam: gtsam.ISAM2, settings: ISAM2Settings, read):
    """The call that smooths iSAM2's final graph later (:class:`ISAM2Solution`): it keeps
    the graph and estimate, not iSAM2 (measured: about 5.5 MiB per default run either way)."""
    graph, estimate = isam.getFactorsUnsafe(), isam.calculateEstimate()
    return lambda: _smooth_final_graph(graph, estimate, settings, read)


def smoothing_outputs(isam: gtsam.ISAM2, settings: ISAM2Settings, want_smoothed, read):
    """The smoothed (x, P, seconds) of a finished causal pass, as :func:`solve_run` returns
    them: (None, None, 0) without ``want_smoothed``; with 'later', the call that smooths
    (:func:`final_graph_smoother`) in x's place; otherwise smoothed now."""
    if not want_smoothed:
        return None, None, 0.0
    smoother = final_graph_smoother(isam, settings, read)
    if want_smoothed == "later":
        return smoother, None, 0.0
    return smoother()


# One solution serves both estimators when they run on the same batch (as in a comparison):
# the graph is solved once, and each estimator reports the time it would take alone.
_cache: dict[str, object] = {}


def cached_solve(solver, runs, settings: ISAM2Settings, report=None) -> ISAM2Solution:
    """``solver(runs, settings, report)`` (:func:`solve`), reused while the same runs
    object, settings and reported agents come back."""
    ref = _cache.get("runs")
    if (ref is not None and ref() is runs and _cache.get("settings") == settings
            and _cache.get("solver") is solver and _cache.get("report") == report):  # fmt: skip
        return _cache["solution"]  # type: ignore[return-value]
    sol = solver(runs, settings, report)
    _cache.update(runs=weakref.ref(runs), settings=settings, solver=solver, report=report,
                  solution=sol)  # fmt: skip
    return sol


def graph_checks(fc) -> tuple[FixCheck, FixCheck]:
    """The fix and the descent check a FilterConfig asks for (``--isam2-restart-check``,
    ``--isam2-descent-check``)."""
    return FixCheck(fc.isam2_restart_check), FixCheck(fc.isam2_descent_check)


def settings_from(fc) -> ISAM2Settings:
    """The iSAM2 settings of a FilterConfig (``--isam2-*`` on the command line)."""
    return ISAM2Settings(
        relinearize_threshold=fc.isam2_relinearize_threshold,
        pose_relinearize_threshold=fc.isam2_pose_relinearize_threshold,
        relinearize_skip=fc.isam2_relinearize_skip,
        iterations=fc.isam2_iterations,
        team_iterations=max(fc.isam2_team_iterations, fc.isam2_iterations),
        team_pose_relinearize_threshold=fc.isam2_team_pose_relinearize_threshold,
        huber_k=fc.isam2_huber_k or None,
        motion=fc.motion,
        range_gate=fc.isam2_range_gate,
        partial_relinearization_check=fc.isam2_relinearization_check == "partial",
        restart_check=fc.isam2_restart_check,
        descent_check=fc.isam2_descent_check,
        optimizer=fc.isam2_optimizer,
        wildfire_threshold=fc.isam2_wildfire_threshold,
    )


class ISAM2Causal(Estimator):
    """Causal iSAM2 over every agent: each agent's newest state and marginal after each
    epoch's updates. :meth:`estimate_pair` is the pair's form (its update rule, A2 read)."""

    name = "isam2"
    summary = "GTSAM iSAM2 over every agent: each newest state after each update (causal optimum)"
    #: 'causal' or 'smoothed': which fields of :class:`ISAM2Solution` this estimator is
    part = "causal"

    def measurements(self, team: TeamScenario) -> TeamScenario:
        """The runs as this estimator sees them: every measurement (centralized)."""
        return team

    def settings(self, team: TeamScenario) -> ISAM2Settings:
        """The settings of ``team``: the pair's update rule (:func:`pair_settings`) on the
        pair (``team.pair``), whoever calls, so that the pair's numbers stay those pinned;
        the team's otherwise."""
        settings = settings_from(self.filter_config)
        return pair_settings(settings) if team.pair else settings

    def estimate(self, team: TeamScenario) -> Estimates:
        return self._estimate(team, None)

    def estimate_pair(self, team: TeamScenario) -> Estimates:
        """The pair (its team of two): only A2's marginals read and returned."""
        if not self.estimate_is_own(ISAM2Causal):
            return super().estimate_pair(team)
        return self._estimate(team, [1])

    def _estimate(self, team: TeamScenario, agents: list[int] | None) -> Estimates:
        """The estimates of ``agents`` (None: every agent), copied out of the solution,
        which the estimators of the same pass share (:func:`cached_solve`)."""
        seen = self.measurements(team)
        report = None if agents is None else tuple(agents)
        sol = cached_solve(solve, seen, self.settings(team), report)
        if self.part == "smoothed":
            sol.finish_smoothing()
        fc = self.filter_config
        rows = slice(None) if agents is None else list(agents)
        return Estimates(
            self.name, getattr(sol, f"{self.part}_x")[:, rows].copy(),
            getattr(sol, f"{self.part}_P")[:, rows].copy(),
            {**team.skipped_counts(),
             **rejected_entry(nis_threshold(fc.isam2_range_gate), sol.rejected),
             **restarts_entry(graph_checks(fc), sol.restarts)},
            seconds=sol.update_seconds + getattr(sol, f"{self.part}_seconds"), motion=fc.motion,
            sent=raw_measurement_numbers(seen, fc.motion),
        )  # fmt: skip


class ISAM2Smoother(ISAM2Causal):
    name = "isam2-smoother"
    causal = False
    summary = "GTSAM iSAM2 over every agent: every state after the last update (smoothed)"
    part = "smoothed"


class ISAM2Matched(ISAM2Causal):
    """Causal iSAM2 on the decentralized filters' measurement set
    (:meth:`~coopfg.simulation.team.TeamScenario.decentralized_measurements`: no range that
    no end fuses, an end fusing none in an epoch with its own fix unless
    ``fuse_range_with_fix``; the pair: no range in an epoch with an A2 fix). Against it, a
    decentralized filter's gap is the cost of decentralization alone; ``isam2``'s edge over
    it is what the skipped ranges are worth (the cost-of-reuse sentence of ``summary.md``
    splits the two)."""

    name = "isam2-matched"
    summary = "GTSAM iSAM2, causal, on the decentralized filters' measurements"

    def measurements(self, team: TeamScenario) -> TeamScenario:
        return team.decentralized_measurements(self.filter_config.fuse_range_with_fix)
