"""The smoother behind ``isam2-smoother``: iSAM2's final graph solved to convergence in
batch, from iSAM2's own estimate, and the Bayes tree its marginals are read from.

Newton's method where the graph allows it. On the constant-velocity graph the only
nonlinear factors are the ranges, e = (||p_a - p_b|| - r) / sigma, so the Hessian of the
negative log-likelihood is Gauss-Newton's J'J plus, per range (the second-order
term of a least-squares Hessian: Nocedal & Wright, *Numerical Optimization*, 2nd ed., ch. 10),

    e * d2e = c [[M, -M], [-M, M]] on (p_a, p_b),   c = (||d|| - r) / (sigma^2 ||d||),
    M = I - u u',   u = d / ||d||,   d = p_a - p_b,

which :class:`RangeCurvature` adds to each linearization as 2-key Hessian factors. Gauss-
Newton alone converges only linearly here (measured on the paper's pool scenario: the step
shrinks by a factor 0.1-0.35 each time, 3-24 steps to 1e-10), Newton quadratically (3-4).
Newton's and Gauss-Newton's steps vanish at the same points (where J'e = 0), so the
curvature changes how fast the smoother gets there, never where: a Newton step that fails
(an indefinite Hessian far from the optimum) or raises the error is replaced by the Gauss-
Newton step, and the marginals always come from Gauss-Newton's J'J, as gtsam.Marginals'.
"""

from __future__ import annotations

import gtsam
import numpy as np

#: steps from iSAM2's estimate before :func:`smoothed` turns to Levenberg-Marquardt
GN_STEPS = 60


class RangeCurvature:
    """The second-order term of a graph's Gaussian ``RangeFactor2`` factors (module
    docstring); None from :meth:`of` where there is nothing it applies to (robust ranges,
    or variables other than ``Point2``: a ``Pose2`` graph keeps Gauss-Newton's steps)."""

    def __init__(self, keys: np.ndarray, a: np.ndarray, b: np.ndarray, r: np.ndarray,
                 sigma: np.ndarray):  # fmt: skip
        #: each range's two rows in ``keys`` (the graph's variables in ``Values`` order)
        self.a, self.b = a, b
        self.factor_keys = [(int(keys[i]), int(keys[j])) for i, j in zip(a, b, strict=True)]
        self.r, self.inv_var = r, 1.0 / sigma**2

    @classmethod
    def of(cls, graph: gtsam.NonlinearFactorGraph, est: gtsam.Values) -> RangeCurvature | None:
        factors = (graph.at(i) for i in range(graph.size()))
        ranges = [f for f in factors if isinstance(f, gtsam.RangeFactor2)]
        if not ranges or any(isinstance(f.noiseModel(), gtsam.noiseModel.Robust) for f in ranges):
            return None
        keys = np.asarray(est.keys(), dtype=np.uint64)
        if gtsam.utilities.extractPoint2(est).shape[0] != keys.size:
            return None
        pairs = np.array([list(f.keys()) for f in ranges], dtype=np.uint64)
        return cls(keys, np.searchsorted(keys, pairs[:, 0]), np.searchsorted(keys, pairs[:, 1]),
                   np.array([f.measured() for f in ranges]),
                   np.array([f.noiseModel().sigmas()[0] for f in ranges]))  # fmt: skip

    def newton_system(self, lin: gtsam.GaussianFactorGraph,
                      est: gtsam.Values) -> gtsam.GaussianFactorGraph:  # fmt: skip
        """``lin`` (the graph linearized at ``est``) with every range's curvature term at
        ``est`` added: Newton's quadratic model there."""
        p = gtsam.utilities.extractPoint2(est)
        d = p[self.a] - p[self.b]
        dist = np.hypot(d[:, 0], d[:, 1])
        ok = dist > 1e-9  # coincident ends: no direction, so no curvature term
        safe = np.where(ok, dist, 1.0)
        u = d / safe[:, None]
        c = np.where(ok, (dist - self.r) * self.inv_var / safe, 0.0)
        M = c[:, None, None] * (np.eye(2) - u[:, :, None] * u[:, None, :])
        system = gtsam.GaussianFactorGraph()
        system.push_back(lin)
        zero = np.zeros(2)
        for (ka, kb), m in zip(self.factor_keys, M, strict=True):
            system.push_back(gtsam.HessianFactor(ka, kb, m, -m, zero, m, zero, 0.0))
        return system


def levenberg_marquardt(graph, estimate, qr: bool) -> gtsam.Values:
    """GTSAM's Levenberg-Marquardt to a relative error change of 1e-12 (at most 100
    iterations, no lower bound on lambda)."""
    p = gtsam.LevenbergMarquardtParams()
    p.setRelativeErrorTol(1e-12)
    p.setAbsoluteErrorTol(0.0)
    p.setMaxIterations(100)
    p.setlambdaLowerBound(0.0)
    if qr:
        p.setLinearSolverType("MULTIFRONTAL_QR")
    return gtsam.LevenbergMarquardtOptimizer(graph, estimate, p).optimize()


def newton_steps(graph, est, tolerance: float, steps: int, qr: bool, robust: bool = False):
    """Newton steps where :class:`RangeCurvature` applies (Cholesky only: QR needs each
    factor positive semi-definite), else Gauss-Newton steps, each kept only if it does not
    raise the error, until the largest is below ``tolerance``: (estimate, the Gauss-Newton
    Bayes tree linearized at it, converged).

    Two savings that leave the steps as they are (measured, 21 -> 15 ms a Gauss-Newton
    step on a pool run): the COLAMD ordering GTSAM would compute at every elimination is
    computed once, as the graph's structure does not change between steps; and a trial's
    error is read from its linearization, which the next step needs anyway, as the error
    of the zero update (0.5 |b|^2 for each Jacobian factor, the shifted constant of each
    Hessian one) instead of evaluating every factor again. That holds for Gaussian noise
    only: a robust kernel (``robust``, ``--isam2-huber-k``) reweights the linearization,
    so there, and wherever the first linearization's zero-update error does not match
    ``graph.error``, every trial is evaluated with ``graph.error``."""
    eliminate = {"function": gtsam.EliminateQR} if qr else {}
    lin = graph.linearize(est)
    ordering = gtsam.Ordering.ColamdGaussianFactorGraph(lin)
    error = graph.error(est)
    zero = est.zeroVectors()
    linear_error = not robust and abs(lin.error(zero) - error) <= 1e-12 * max(1.0, error)
    curvature = None if qr or robust else RangeCurvature.of(graph, est)
    converged = False
    for _ in range(steps):
        kept = None
        for newton in (True, False) if curvature is not None else (False,):
            try:
                system = curvature.newton_system(lin, est) if newton else lin
                step = system.eliminateMultifrontal(ordering, **eliminate).optimize()
            except RuntimeError as err:
                if not newton or "Indeterminate" not in str(err):
                    raise
                continue  # an indefinite Hessian: Gauss-Newton's step instead
            trial = est.retract(step)
            trial_lin = graph.linearize(trial)
            trial_error = trial_lin.error(zero) if linear_error else graph.error(trial)
            if trial_error <= error + 1e-9 * max(1.0, error):
                kept = step, trial, trial_lin, trial_error
                break
        if kept is None:  # neither step lowers the error
            break
        step, est, lin, error = kept
        if np.abs(step.vector()).max() < tolerance:
            converged = True
            break
    return est, lin.eliminateMultifrontal(ordering, **eliminate), converged


def smoothed(graph: gtsam.NonlinearFactorGraph, estimate: gtsam.Values, tolerance: float,
             qr: bool = False, robust: bool = False
             ) -> tuple[gtsam.Values, gtsam.GaussianBayesTree]:  # fmt: skip
    """The converged batch solution of ``graph`` (iSAM2's final graph) started from
    ``estimate`` (iSAM2's), and the Bayes tree its marginals are read from.

    :func:`newton_steps` until the largest step is below ``tolerance``: GTSAM's optimizers
    stop on the relative error change, which near the optimum is at round-off level while
    the step is ~1e-6. Should no step lower the error (plain Gauss-Newton can cycle on a
    nearly ambiguous range-only problem: measured on Plaza1 with one beacon, steps of 2-5 m
    repeating every four iterations), or :data:`GN_STEPS` not suffice, Levenberg-Marquardt
    from there and the steps again. The Bayes tree is Gauss-Newton's, linearized at the
    returned estimate, so its covariances are gtsam.Marginals' there (tested); reusing it
    saves the Marginals' own linearization and elimination. ``qr``: QR elimination instead
    of Cholesky (for a numerically indefinite system); ``robust``: the graph has robust
    noise models.
    """
    est, tree, converged = newton_steps(graph, estimate, tolerance, GN_STEPS, qr, robust)
    if not converged:
        est, tree, _ = newton_steps(graph, levenberg_marquardt(graph, est, qr), tolerance,
                                    20, qr, robust)  # fmt: skip
    return est, tree
