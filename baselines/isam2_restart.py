"""Keeping causal iSAM2 at the causal optimum: a restart from batch Levenberg-Marquardt when
a fix disagrees with the estimate.

iSAM2 takes one Gauss-Newton step per update from a linearization point that is partly
stale, so on a range-only problem with headings it can settle in a *local* minimum of the
graph so far and stay there: measured on MR.CLAM 3 -> 5 (run 3, 899 s), iSAM2 and even the
batch smoother started from it held A2's heading ~1 rad off for 150 s and its position 3 m
off against a 0.5 m fix, at error (negative log-likelihood) 772.6, while LM started from the
truth reached 713.1 with RMSE 0.29 m against 1.66 m.

The trigger is the fix's consistency. After the update of an epoch with a position fix z
(std sigma) of an agent, the residual e = z - p against the posterior position p (world-frame
covariance P+) is, for a linear-Gaussian model, distributed as

    e ~ N(0, sigma^2 I - P+),  NIS = e' (sigma^2 I - P+)^-1 e ~ chi-square(2),

the same statistic as the innovation test before the update (Bar-Shalom, Li & Kirubarajan,
*Estimation with Applications to Tracking and Navigation*, 2001, sec. 5.4). A NIS above the
chi-square(2) quantile of ``probability`` starts a batch re-solve of the graph so far:
Levenberg-Marquardt from iSAM2's estimate, and from each candidate the motion model offers
(:meth:`coopfg.baselines.isam2_pose2.PoseGraph.restart_candidates`: the agent's dead
reckoning re-anchored on its fixes). The lowest error wins; if it is lower than iSAM2's by
more than half the chi-square(1) quantile of ``probability`` (a likelihood ratio that one
range could not explain), iSAM2 restarts from it: a new ISAM2 on the same factors, linearized
at the winner. Otherwise iSAM2 goes on as it was.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from scipy.stats import chi2


def fix_nis(position: np.ndarray, covariance: np.ndarray, z: np.ndarray, std: float) -> float:
    """NIS of a fused position fix z (isotropic ``std``) against the posterior ``position``
    and its world-frame ``covariance`` (2 x 2): e' (std^2 I - P+)^-1 e (module docstring).
    A posterior at least as uncertain as the fix itself (no other information) gives 0."""
    e = np.asarray(z, float) - np.asarray(position[:2], float)
    S = std**2 * np.eye(2) - np.asarray(covariance)[:2, :2]
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        return 0.0
    w = np.linalg.solve(L, e)
    return float(w @ w)


def lm_optimum(
    graph: gtsam.NonlinearFactorGraph, start: gtsam.Values
) -> tuple[gtsam.Values, float]:
    """Batch Levenberg-Marquardt on ``graph`` from ``start``: (estimate, error)."""
    p = gtsam.LevenbergMarquardtParams()
    p.setRelativeErrorTol(1e-5)
    p.setAbsoluteErrorTol(0.0)
    p.setMaxIterations(100)
    est = gtsam.LevenbergMarquardtOptimizer(graph, start, p).optimize()
    return est, float(graph.error(est))


@dataclass(frozen=True)
class FixCheck:
    """The restart rule of one run (module docstring); ``probability`` 0 turns it off."""

    probability: float

    @property
    def on(self) -> bool:
        return self.probability > 0

    @property
    def nis_limit(self) -> float:
        return float(chi2.ppf(self.probability, 2)) if self.on else np.inf

    @property
    def error_margin(self) -> float:
        return float(chi2.ppf(self.probability, 1)) / 2 if self.on else np.inf

    def restart(
        self, isam: gtsam.ISAM2, params: gtsam.ISAM2Params, candidates
    ) -> gtsam.ISAM2 | None:
        """A new ISAM2 at the lowest-error batch optimum of ``isam``'s graph, started from its
        estimate and from each of ``candidates`` (functions of that estimate returning
        Values, or None); None when no optimum beats iSAM2's error by ``error_margin``."""
        graph = isam.getFactorsUnsafe()
        estimate = isam.calculateEstimate()
        current = float(graph.error(estimate))
        best, best_error = lm_optimum(graph, estimate)
        for make in candidates:
            start = make(estimate)
            if start is None:
                continue
            est, err = lm_optimum(graph, start)
            if err < best_error:
                best, best_error = est, err
        if current - best_error <= self.error_margin:
            return None
        fresh = gtsam.ISAM2(params)
        fresh.update(graph, best)
        return fresh


def restarts_entry(check: FixCheck, count) -> dict[str, int]:
    """The ``skipped`` entry of a graph estimator's result (``summary.csv``:
    ``isam2_restarts``): present only with the check on, so a result without it is what it
    was before."""
    return {"isam2_restarts": int(count)} if check.on else {}


def restarted(isam: gtsam.ISAM2, model, k: int, agents, fixes, fix_ok, fix_std, check: FixCheck,
              params: gtsam.ISAM2Params) -> gtsam.ISAM2 | None:  # fmt: skip
    """The fix check at epoch k for the sparsely fixed ``agents``: a restarted ISAM2 if one
    of their fixes at k (``fixes[a][k]``, usable where ``fix_ok[a][k]``, std ``fix_std[a]``)
    is inconsistent with ``isam`` and a batch optimum of the graph so far is clearly better;
    None otherwise. ``model`` is the graph's motion model (``newest``, ``covariance``,
    ``restart_candidates``)."""
    for a in agents:
        if not fix_ok[a][k]:
            continue
        x = model.newest(isam, a, k)
        if fix_nis(x, model.covariance(isam, a, k, x), fixes[a][k], fix_std[a]) > check.nis_limit:
            return check.restart(isam, params, model.restart_candidates(fixes, fix_ok, a, k))
    return None
