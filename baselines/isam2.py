"""``isam2`` and ``isam2-smoother``: the centralized optimum, a GTSAM factor graph over both
agents solved incrementally by iSAM2 (Kaess et al., "iSAM2: Incremental smoothing and
mapping using the Bayes tree", IJRR 2012).

The graph of one run, at a glance::

    A1:  prior(p1_0, v1_0) - [CV] - (p1_1, v1_1) - [CV] - ...      fix1_k -> PriorFactorPoint2
                                       |  RangeFactor2(p1_k, p2_k, r_k)
    A2:  prior(p2_0, v2_0) - [CV] - (p2_1, v2_1) - [CV] - ...      fix2_k -> PriorFactorPoint2

Variables: position and velocity of each agent at each epoch, all ``Point2``.

The constant-velocity factor of an agent couples four variables (p_k, v_k, p_{k+1}, v_{k+1}) through
r = [p_{k+1} - p_k - dt v_k; v_{k+1} - v_k] ~ N(0, Q). It is linear, so it is kept in C++
as a ``LinearContainerFactor`` around a ``HessianFactor`` with information A' Q^-1 A
(linearization point 0, so its error is exactly r' Q^-1 r / 2). The Python wrapper only
builds Gaussian factors of up to three keys, and no sum of squares of <= 3-key rows equals
the CV quadratic form, so the 4-key Hessian is assembled by summing 2- and 3-key
``HessianFactor`` blocks (individually indefinite, together exact) with
``HessianFactor(GaussianFactorGraph)``, once per epoch length; each epoch's factor is a
copy of it on the epoch's keys (:meth:`CVBlocks.factor`).

Every ``ISAM2.update`` gets a *fresh* graph and values holding only what is new at that
epoch; :class:`RunGraph` refuses any factor a second time (GTSAM's shipped
``Pose2ISAM2Example.py`` re-adds old factors, which halves the variances). Initial priors
equal the filters' initial states, so no update is ever indeterminate.

Relinearization (``ISAM2Settings``): threshold 1.0 on every variable's delta, checked at
every update (``relinearizeSkip = 1``); the range factors are the only nonlinear ones.
``isam2`` and ``isam2-smoother`` share one causal pass; the smoother then finishes the
pass's final graph with Newton steps from iSAM2's estimate (:mod:`coopfg.baselines.isam2_smoother`),
so ``isam2-smoother`` equals batch Levenberg-Marquardt on the full graph and its
covariances equal ``gtsam.Marginals`` (tested); ``isam2`` alone never smooths.

With ``motion="unicycle"`` the variables are ``Pose2`` and the motion factors
``BetweenFactorPose2`` instead (:mod:`coopfg.baselines.isam2_pose2`); everything else is shared.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, replace

import gtsam
import numpy as np
from coopfg.baselines.isam2_restart import DescentCheck, FixCheck, epoch_checks, restarts_entry
from coopfg.baselines.isam2_smoother import smoothed

from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.gate import nis_threshold, rejected_entry
from coopfg.simulation.scenario import Scenario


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
    #: On a team (:mod:`coopfg.baselines.team_isam2`): after those ``iterations``, further
    #: updates while the last one relinearized a variable, up to this many in all (1: none).
    #: Mutual range-only teams need them: with one Gauss-Newton step per epoch the causal
    #: estimate of 1 of 40 runs of a 4-agent test team diverged to 1 km while the MAP of the
    #: graph so far stayed within 10 m (measured: pooled RMSE of the non-anchors 48.9 m with
    #: one step, 3.58 m with this rule, 3.59 m with 10 fixed updates, at 1.4x and 1.6x the
    #: time of one step). The pair keeps ``iterations`` alone, its numbers unchanged.
    team_iterations: int = 20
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

    #: 'cholesky' (fast), 'qr' (robust to poor conditioning), or 'auto': Cholesky, and a run
    #: whose Cholesky meets an "indeterminate" (numerically indefinite) system is solved
    #: again with QR. Seen on MR.CLAM: 0.1 m ranges, no A2 fix yet, gaps of 0.02 s.
    factorization: str = "auto"
    #: the motion model (``FilterConfig.motion``): 'cv' or 'unicycle' (Pose2 graph)
    motion: str = "cv"
    #: the outlier gate (``FilterConfig.range_gate``, :mod:`coopfg.estimators.gate`): a
    #: range whose NIS against iSAM2's estimate and joint marginal of the two poses, before
    #: it is added, exceeds the chi-square(1) quantile of this probability stays out of the
    #: graph (0: every range goes in)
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
        p.enablePartialRelinearizationCheck = self.partial_relinearization_check
        kind = factorization or self.factorization
        p.setFactorization("QR" if kind == "qr" else "CHOLESKY")
        return p


class DuplicateFactorError(RuntimeError):
    """A factor was about to enter the graph a second time."""


def key(kind: str, k: int) -> int:
    """Keys: 'a'/'b' A1 position/velocity, 'c'/'d' A2 position/velocity at epoch k."""
    return gtsam.symbol(kind, k)


AGENT_KEYS = {1: ("a", "b"), 2: ("c", "d")}


def cv_information(dt: float, Q: np.ndarray) -> np.ndarray:
    """A' Q^-1 A (8 x 8) for r = A [p_k; v_k; p_{k+1}; v_{k+1}] of the CV model."""
    I2, Z = np.eye(2), np.zeros((2, 2))
    A = np.block([[-I2, -dt * I2, I2, Z], [Z, -I2, Z, I2]])
    return A.T @ np.linalg.solve(Q, A)


class CVBlocks:
    """The 2 x 2 blocks of A' Q^-1 A, contiguous, computed once per epoch length; and, per
    number of agents, the CV factor built once, which :meth:`factor` copies onto new keys."""

    def __init__(self, info: np.ndarray):
        self.b = {
            (i, j): np.ascontiguousarray(info[2 * i : 2 * i + 2, 2 * j : 2 * j + 2])
            for i in range(4)
            for j in range(4)
        }
        #: per agent count: the template's Gaussian factor, its zero linearization point,
        #: and the position in the flattened key quads of each of its keys
        self._templates: dict[int, tuple[gtsam.GaussianFactor, gtsam.Values, list[int]]] = {}

    def add_parts(self, parts: gtsam.GaussianFactorGraph, keys: tuple[int, int, int, int]) -> None:
        """Three 2-/3-key Hessian blocks that sum to the 4-key CV information on ``keys``."""
        b = self.b
        z, Z = np.zeros(2), np.zeros((2, 2))
        p0, v0, p1, v1 = keys
        # (p_k, v_k, p_{k+1}): every block among them
        parts.push_back(gtsam.HessianFactor(
            p0, v0, p1, b[0, 0], b[0, 1], b[0, 2], z, b[1, 1], b[1, 2], z, b[2, 2], z, 0.0
        ))  # fmt: skip
        # (p_k, p_{k+1}, v_{k+1}): the blocks with v_{k+1} except (v_k, v_{k+1})
        parts.push_back(
            gtsam.HessianFactor(p0, p1, v1, Z, Z, b[0, 3], z, Z, b[2, 3], z, b[3, 3], z, 0.0)
        )
        # (v_k, v_{k+1})
        parts.push_back(gtsam.HessianFactor(v0, v1, Z, b[1, 3], z, Z, z, 0.0))

    def build(self, key_quads: list[tuple[int, int, int, int]]) -> gtsam.LinearContainerFactor:
        """The CV factor on ``key_quads``, assembled from its Hessian blocks."""
        parts = gtsam.GaussianFactorGraph()
        zero = gtsam.Values()
        for keys in key_quads:
            self.add_parts(parts, keys)
            for k in keys:
                zero.insert(k, np.zeros(2))
        return gtsam.LinearContainerFactor(gtsam.HessianFactor(parts), zero)

    def factor(self, key_quads: list[tuple[int, int, int, int]]) -> gtsam.NonlinearFactor:
        """:meth:`build`'s factor on ``key_quads``, as a copy of one built once with its keys
        replaced: a quarter of the time of assembling it (measured: 19 against 82 us per
        epoch of a pair).

        The template's keys 0..4n-1 are the ranks of the first call's keys, so that its
        blocks are summed in the order GTSAM sums them on real keys (by key), and a copy on
        keys in the same relative order (every epoch's: each agent's keys at k-1 sort below
        its keys at k) is bit for bit the factor :meth:`build` makes; on others it differs
        by round-off only. The copy goes through a fresh
        ``LinearContainerFactor``, which clones the Gaussian factor: ``rekey`` writes the
        new keys into the Gaussian factor it holds, and that one is shared with the factor
        it was called on."""
        flat = [k for quad in key_quads for k in quad]
        n = len(key_quads)
        if n not in self._templates:
            by_key = sorted(range(4 * n), key=flat.__getitem__)
            rank = {i: r for r, i in enumerate(by_key)}
            built = self.build([tuple(rank[4 * a + j] for j in range(4)) for a in range(n)])
            ranks = [int(k) for k in built.keys()]
            zero = gtsam.Values()
            for k in ranks:
                zero.insert(k, np.zeros(2))
            self._templates[n] = (built.factor(), zero, [by_key[r] for r in ranks])
        gaussian, zero, positions = self._templates[n]
        return gtsam.LinearContainerFactor(gaussian, zero).rekey([flat[i] for i in positions])


def cv_factor(
    key_quads: list[tuple[int, int, int, int]], info: np.ndarray | CVBlocks
) -> gtsam.NonlinearFactor:
    """The exact CV factor of one or more agents' transitions (p_k, v_k, p_{k+1}, v_{k+1}),
    information ``info`` each (see module docstring). Both agents' transitions of an epoch
    go into one factor: a single combine of the Hessian blocks costs less than two."""
    blocks = info if isinstance(info, CVBlocks) else CVBlocks(info)
    return blocks.factor(key_quads)


def gaussian_prior(p_key: int, v_key: int, mean: np.ndarray, cov: np.ndarray):
    """Joint prior on (p, v) ~ N(mean, cov): whitened linear factor W ([p; v] - mean)."""
    W = np.linalg.inv(np.linalg.cholesky(cov))
    jf = gtsam.JacobianFactor(
        p_key, W[:, :2], v_key, W[:, 2:], W @ mean, gtsam.noiseModel.Unit.Create(4)
    )
    zero = gtsam.Values()
    zero.insert(p_key, np.zeros(2))
    zero.insert(v_key, np.zeros(2))
    return gtsam.LinearContainerFactor(jf, zero)


class CVGraph:
    """The constant-velocity graph of one run: ``Point2`` position and velocity keys
    (module docstring); every state handed in or out is [px, py, vx, vy]."""

    dim = 4
    #: each key character's dimension and whether a nonlinear factor (a range) involves it
    #: (:meth:`ISAM2Settings.params`): positions yes, velocities no
    variables = {p: (2, True) for p, _ in AGENT_KEYS.values()} | {
        v: (2, False) for _, v in AGENT_KEYS.values()}

    def __init__(self, scenario: Scenario, run: int):
        sc = scenario
        self.sc, self.r = sc, run
        # per-epoch transitions (irregular for recorded events); one set of CV blocks per
        # distinct epoch length
        self.F, Q = sc.transitions()
        #: each agent's position and velocity keys at every epoch (a Symbol's key is its
        #: character's key at index 0 plus the index), read instead of built per epoch
        epochs = range(sc.epochs + 1)
        self.p_keys = {a: [key(p, 0) + k for k in epochs] for a, (p, _) in AGENT_KEYS.items()}
        self.v_keys = {a: [key(v, 0) + k for k in epochs] for a, (_, v) in AGENT_KEYS.items()}
        dt = np.r_[0.0, np.diff(sc.t)]
        self._blocks: dict[float, CVBlocks] = {}
        self.blocks_at = []
        for k in range(len(dt)):
            if k and float(dt[k]) not in self._blocks:
                self._blocks[float(dt[k])] = CVBlocks(cv_information(float(dt[k]), Q[k]))
            self.blocks_at.append(self._blocks.get(float(dt[k])))

    def initial(self, agent: int) -> tuple[np.ndarray, np.ndarray]:
        sc, r = self.sc, self.r
        return (sc.x1_0[r], sc.P1_0[r]) if agent == 1 else (sc.x2_0[r], sc.P2_0[r])

    def insert(self, values: gtsam.Values, agent: int, k: int, x: np.ndarray) -> None:
        x = np.asarray(x, float)
        values.insert(self.p_keys[agent][k], x[:2])
        values.insert(self.v_keys[agent][k], x[2:])

    def prior(self, agent: int):
        return gaussian_prior(self.p_keys[agent][0], self.v_keys[agent][0], *self.initial(agent))

    def fix(self, agent: int, k: int, z: np.ndarray, noise) -> gtsam.NonlinearFactor:
        return gtsam.PriorFactorPoint2(self.p_keys[agent][k], z, noise)

    def transitions(self, k: int) -> list[tuple[tuple, gtsam.NonlinearFactor]]:
        p, v = self.p_keys, self.v_keys
        quads = [(p[a][k - 1], v[a][k - 1], p[a][k], v[a][k]) for a in AGENT_KEYS]
        return [(("cv", k), cv_factor(quads, self.blocks_at[k]))]

    def range(self, k: int, r: float, noise) -> gtsam.NonlinearFactor:
        return gtsam.RangeFactor2(self.p_keys[1][k], self.p_keys[2][k], r, noise)

    def predict(self, x: np.ndarray, k: int, agent: int) -> np.ndarray:
        """The state at epoch k predicted from x at k-1 (an initial value)."""
        return self.F[k] @ x

    def newest(self, isam: gtsam.ISAM2, agent: int, k: int) -> np.ndarray:
        """Current estimate of one agent's state at epoch k, without computing all of them."""
        return np.concatenate([isam.calculateEstimatePoint2(self.p_keys[agent][k]),
                               isam.calculateEstimatePoint2(self.v_keys[agent][k])])  # fmt: skip

    def state(self, est: gtsam.Values, agent: int, k: int) -> np.ndarray:
        return np.concatenate([est.atPoint2(self.p_keys[agent][k]),
                               est.atPoint2(self.v_keys[agent][k])])  # fmt: skip

    def position_key(self, agent: int, k: int) -> int:
        return self.p_keys[agent][k]

    def a2_covariance(self, solver, k: int, x2: np.ndarray) -> np.ndarray:
        """A2's covariance at epoch k from an ISAM2 or a Marginals object."""
        return solver.jointMarginalCovariance([self.p_keys[2][k], self.v_keys[2][k]]).fullMatrix()

    def covariance(self, solver, agent: int, k: int, x: np.ndarray) -> np.ndarray:
        """The covariance of ``agent``'s position at epoch k (its velocity left out)."""
        return solver.marginalCovariance(self.p_keys[agent][k])

    def restart_candidates(self, fixes: dict, fix_ok: dict, agent: int, k: int) -> list:
        """No starting point beyond iSAM2's own estimate: the CV graph's only nonlinear
        factors are the ranges (:mod:`coopfg.baselines.isam2_restart`)."""
        return []


def graph_model(scenario: Scenario, run: int, motion: str):
    """The factor-graph form of the motion model ``motion`` for one run."""
    if motion == "unicycle":
        from coopfg.baselines.isam2_pose2 import PoseGraph

        return PoseGraph(scenario, run)
    return CVGraph(scenario, run)


def predicted_range_nis(isam: gtsam.ISAM2, model, k: int, a: int, b: int, r: float,
                        var_r: float) -> float:  # fmt: skip
    """The NIS of a range r between agents a and b at epoch k against iSAM2's current
    estimate and the joint marginal of their positions (the cross-covariance included), as
    :mod:`coopfg.estimators.gate` defines it; for Pose2 variables the body-frame marginal is
    turned into the world frame first (:mod:`coopfg.baselines.isam2_pose2`)."""
    xa, xb = model.newest(isam, a, k), model.newest(isam, b, k)
    J = isam.jointMarginalCovariance([model.position_key(a, k), model.position_key(b, k)])
    J = J.fullMatrix()
    n = J.shape[0] // 2
    if n == 3:
        from coopfg.baselines.isam2_pose2 import body_to_world

        T = np.zeros((6, 6))
        T[:3, :3], T[3:, 3:] = body_to_world(xa[2]), body_to_world(xb[2])
        J = T @ J @ T.T
    d = xb[:2] - xa[:2]
    dist = float(np.hypot(*d))
    h = d / dist if dist > 1e-9 else np.array([1.0, 0.0])
    Pa, Pb, Pab = J[:2, :2], J[n:n + 2, n:n + 2], J[:2, n:n + 2]
    S = float(h @ (Pa + Pb - Pab - Pab.T) @ h) + var_r
    return (r - dist) ** 2 / S


class RunGraph:
    """The factors and initial values of one run, handed out epoch by epoch.

    ``epoch(k, guess)`` returns a fresh (NonlinearFactorGraph, Values) with exactly the
    factors that are new at epoch k; asking for a factor twice raises DuplicateFactorError.
    With ``keep_history``, ``full_graph`` and ``initial`` accumulate every factor and
    initial value handed out (for batch solvers and checks; the estimator does not need it).
    The motion model's variables and factors come from ``self.model`` (:class:`CVGraph`, or
    :class:`coopfg.baselines.isam2_pose2.PoseGraph` for the unicycle).
    """

    def __init__(
        self, scenario: Scenario, run: int, settings: ISAM2Settings, keep_history: bool = True
    ):
        sc = scenario
        self.sc, self.r, self.settings = sc, run, settings
        self.model = graph_model(sc, run, settings.motion)
        self.fix_ok = {1: sc.usable_fix1()[run], 2: sc.usable_fix2()[run]}
        self.fixes = {1: sc.fix1[run], 2: sc.fix2[run]}
        self.fix_std = {1: float(sc.model_fix1_std[run]), 2: float(sc.model_fix2_std[run])}
        self.fix_noise = {
            a: gtsam.noiseModel.Isotropic.Sigma(2, s) for a, s in self.fix_std.items()
        }
        self.range_ok = sc.usable_ranges()[run].tolist()
        #: plain Python values, read once per epoch
        self.fix_flags = {a: ok.tolist() for a, ok in self.fix_ok.items()}
        self.range_list = sc.ranges[run].tolist()
        noise = gtsam.noiseModel.Isotropic.Sigma(1, float(sc.model_range_std[run]))
        if settings.huber_k is not None:
            noise = gtsam.noiseModel.Robust.Create(
                gtsam.noiseModel.mEstimator.Huber.Create(settings.huber_k), noise
            )
        self.range_noise = noise
        self.gate = nis_threshold(settings.range_gate)
        self.gated = bool(np.isfinite(self.gate))
        self.rejected = 0
        #: batch restarts of iSAM2 by the fix check
        self.restarts = 0
        self.seen: set[tuple] = set()
        self.keep_history = keep_history
        self.full_graph = gtsam.NonlinearFactorGraph()
        self.initial = gtsam.Values()
        for agent in (1, 2):
            if not np.all(np.linalg.eigvalsh(self.model.initial(agent)[1]) > 0):
                raise ValueError(
                    f"iSAM2 needs a positive-definite initial covariance for A{agent} "
                    "(a range-only first update is indeterminate without it)"
                )

    def _add(self, graph: gtsam.NonlinearFactorGraph, label: tuple, factor) -> None:
        if label in self.seen:
            raise DuplicateFactorError(f"factor {label} is already in the graph")
        self.seen.add(label)
        graph.add(factor)
        if self.keep_history:
            self.full_graph.add(factor)

    def epoch(
        self, k: int, guess: dict[int, np.ndarray]
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """New factors and values of epoch k; ``guess[agent]`` is its initial state."""
        model = self.model
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for agent in (1, 2):
            model.insert(values, agent, k, guess[agent])
            if k == 0:
                self._add(graph, ("prior", agent), model.prior(agent))
            if self.fix_flags[agent][k]:
                fix = np.asarray(self.fixes[agent][k], float)
                self._add(graph, ("fix", agent, k), model.fix(agent, k, fix, self.fix_noise[agent]))
        if k > 0:
            for label, factor in model.transitions(k):
                self._add(graph, label, factor)
        if self.range_ok[k] and not self.gated:
            self._add(graph, ("range", k), model.range(k, self.range_list[k], self.range_noise))
        if self.keep_history:
            self.initial.insert(values)
        return graph, values

    def gated_range(self, k: int, isam: gtsam.ISAM2) -> gtsam.NonlinearFactorGraph | None:
        """With the gate on: epoch k's range as a graph of its own if its NIS against iSAM2's
        estimate (the epoch's other factors already in) passes the gate; None (counted in
        ``rejected`` if there was one) otherwise."""
        if not (self.gated and self.range_ok[k]):
            return None
        r = self.range_list[k]
        var_r = float(self.sc.model_range_std[self.r]) ** 2
        if predicted_range_nis(isam, self.model, k, 1, 2, r, var_r) > self.gate:
            self.rejected += 1
            return None
        graph = gtsam.NonlinearFactorGraph()
        self._add(graph, ("range", k), self.model.range(k, r, self.range_noise))
        return graph


@dataclass
class ISAM2Solution:
    """Causal (after each epoch's update) and smoothed (after the last) estimates: A2's
    (R, K+1, n) for the pair, every agent's (R, N, K+1, n) for a team.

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


def _read_a2(model, epochs: int):
    """A2's state and covariance at every epoch from a smoothed (estimate, tree)."""

    def read(est, tree):
        x = np.stack([model.state(est, 2, k) for k in range(epochs + 1)])
        P = np.stack([model.a2_covariance(tree, k, x[k]) for k in range(epochs + 1)])
        return x, P

    return read


def solve_run(
    sc: Scenario,
    r: int,
    settings: ISAM2Settings,
    want_smoothed: bool = True,
    keep_history: bool = True,
    on_epoch=None,
):
    """iSAM2 over run r: returns causal/smoothed estimates, timings and the RunGraph
    (whose ``full_graph``/``initial`` are filled only with ``keep_history``, and then hold
    the graph so far during the run), and iSAM2. ``want_smoothed``: True smooths now (the
    smoothed x and P are in the first tuple), False leaves them None, and 'later' returns,
    in their place, the call that smooths the final graph (:func:`final_graph_smoother`).
    ``on_epoch(k, isam, graph)``, if given, is called after each epoch's updates (checks;
    :func:`causal_optimality`); ``graph.epoch_seconds`` holds each epoch's update time."""
    if settings.factorization == "auto":
        try:
            return solve_run(sc, r, replace(settings, factorization="cholesky"), want_smoothed,
                             keep_history, on_epoch)  # fmt: skip
        except RuntimeError as err:
            if "Indeterminate" not in str(err):
                raise
            return solve_run(sc, r, replace(settings, factorization="qr"), want_smoothed,
                             keep_history, on_epoch)  # fmt: skip
    K = sc.epochs
    g = RunGraph(sc, r, settings, keep_history)
    m = g.model
    params = settings.params(variables=m.variables)
    isam = gtsam.ISAM2(params)
    check = FixCheck(settings.restart_check)
    descent = DescentCheck(FixCheck(settings.descent_check))
    cx, cP = np.empty((K + 1, m.dim)), np.empty((K + 1, m.dim, m.dim))
    t_update = t_causal = 0.0
    g.epoch_seconds = np.zeros(K + 1)
    guess = {1: m.initial(1)[0], 2: m.initial(2)[0]}
    for k in range(K + 1):
        t0 = time.perf_counter()
        graph, values = g.epoch(k, guess)
        descent.begin(values)
        descent.add(graph)
        isam.update(graph, values)
        held = g.gated_range(k, isam)
        if held is not None:
            descent.add(held)
            isam.update(held, gtsam.Values())
        for _ in range(settings.iterations - 1):
            isam.update()
        # A2's fixes only: they are the sparse ones, between which iSAM2 can wander into a
        # wrong basin; A1's (every second on recordings) cost 50% more time on MR.CLAM 1 -> 2
        # for a marginal read per fix, with no restart
        fresh = epoch_checks(isam, m, k, (2,), g.fixes, g.fix_ok, g.fix_std, check, descent,
                             params)  # fmt: skip
        if fresh is not None:
            isam, g.restarts = fresh, g.restarts + 1
        newest = m.newest(isam, 2, k)
        if k < K:
            # initial values of epoch k+1: the predictions of the current estimates. For
            # A1 its fix will do where it has one (the range factors see positions only),
            # which saves reading A1's estimate back.
            guess[2] = m.predict(newest, k + 1, 2)
            if g.fix_flags[1][k + 1]:
                guess[1] = m.predict(guess[1], k + 1, 1)
                guess[1][:2] = g.fixes[1][k + 1]
            else:
                guess[1] = m.predict(m.newest(isam, 1, k), k + 1, 1)
        t1 = time.perf_counter()
        cx[k] = newest
        cP[k] = m.a2_covariance(isam, k, newest)
        t_causal += time.perf_counter() - t1
        t_update += t1 - t0
        g.epoch_seconds[k] = time.perf_counter() - t0
        if on_epoch is not None:
            on_epoch(k, isam, g)
    sx, sP, t_smooth = smoothing_outputs(isam, settings, want_smoothed, _read_a2(m, K))
    return (cx, cP, sx, sP, t_update, t_causal, t_smooth), g, isam


def causal_optimality(sc: Scenario, run: int, settings: ISAM2Settings, epochs) -> list[dict]:
    """Causal iSAM2 against batch Levenberg-Marquardt over the graph so far, at ``epochs``
    of ``run``: per epoch the error (negative log-likelihood) of iSAM2's estimate and of
    LM's optimum started from it, and the distance between their newest A2 positions. The
    causal optimum is LM's; iSAM2 falls short by the error excess."""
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
        a, b = g.model.state(est, 2, k), g.model.state(lm, 2, k)
        rows.append({"epoch": k, "isam2_error": float(graph.error(est)),
                     "lm_error": float(graph.error(lm)),
                     "a2_position_gap": float(np.hypot(*(a[:2] - b[:2])))})  # fmt: skip

    solve_run(sc, run, settings, want_smoothed=False, keep_history=True, on_epoch=check)
    return rows


def solve(sc: Scenario, settings: ISAM2Settings) -> ISAM2Solution:
    """iSAM2 over every run of ``sc`` (one graph per run), the smoothing left pending."""
    runs = [solve_run(sc, r, settings, want_smoothed="later", keep_history=False)
            for r in range(sc.runs)]  # fmt: skip
    cx, cP, pending, _, tu, tc, _ = zip(*(out for out, _, _ in runs), strict=True)
    return ISAM2Solution(
        np.stack(cx), np.stack(cP), None, None, sum(tu), sum(tc), 0.0,
        rejected=sum(g.rejected for _, g, _ in runs), restarts=sum(g.restarts for _, g, _ in runs),
        pending=list(pending),
    )


# One solution serves both estimators when they run on the same batch (as in a comparison):
# the graph is solved once, and each estimator reports the time it would take alone.
_cache: dict[str, object] = {}


def cached_solve(solver, runs, settings: ISAM2Settings) -> ISAM2Solution:
    """``solver(runs, settings)`` (:func:`solve`, or the team's), reused while the same
    runs object and settings come back."""
    ref = _cache.get("runs")
    if (ref is not None and ref() is runs and _cache.get("settings") == settings
            and _cache.get("solver") is solver):  # fmt: skip
        return _cache["solution"]  # type: ignore[return-value]
    sol = solver(runs, settings)
    _cache.update(runs=weakref.ref(runs), settings=settings, solver=solver, solution=sol)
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
        range_gate=fc.range_gate,
        partial_relinearization_check=fc.isam2_relinearization_check == "partial",
        restart_check=fc.isam2_restart_check,
        descent_check=fc.isam2_descent_check,
    )


class _ISAM2Estimator(Estimator):
    """Both iSAM2 estimators: one (cached) solution, each reports its own half of it."""

    #: 'causal' or 'smoothed': which fields of :class:`ISAM2Solution` this estimator is
    part: str

    def measurements(self, scenario: Scenario) -> Scenario:
        """The runs as this estimator sees them: every measurement (centralized)."""
        return scenario

    def estimate(self, scenario: Scenario) -> Estimates:
        sol = cached_solve(solve, self.measurements(scenario), settings_from(self.filter_config))
        if self.part == "smoothed":
            sol.finish_smoothing()
        return Estimates(
            self.name,
            getattr(sol, f"{self.part}_x"),
            getattr(sol, f"{self.part}_P"),
            {**scenario.skipped_counts(),
             **rejected_entry(nis_threshold(self.filter_config.range_gate), sol.rejected),
             **restarts_entry(graph_checks(self.filter_config), sol.restarts)},
            seconds=sol.update_seconds + getattr(sol, f"{self.part}_seconds"),
            motion=self.filter_config.motion,
        )


class ISAM2Causal(_ISAM2Estimator):
    name = "isam2"
    summary = "GTSAM iSAM2 over both agents: newest A2 state after each update (causal optimum)"
    part = "causal"


class ISAM2Smoother(_ISAM2Estimator):
    name = "isam2-smoother"
    causal = False
    summary = "GTSAM iSAM2 over both agents: every A2 state after the last update (smoothed)"
    part = "smoothed"


class ISAM2Matched(ISAM2Causal):
    """Causal iSAM2 on the decentralized filters' measurement set: no range in an epoch
    with an A2 fix (unless ``fuse_range_with_fix``). Against it, a decentralized filter's
    gap is the cost of decentralization alone; ``isam2``'s edge over it is what the
    skipped ranges are worth (the cost-of-reuse sentence of ``summary.md`` splits the two).
    """

    name = "isam2-matched"
    summary = "GTSAM iSAM2, causal, on the decentralized filters' measurements"

    def measurements(self, scenario: Scenario) -> Scenario:
        return scenario.decentralized_measurements(self.filter_config.fuse_range_with_fix)
