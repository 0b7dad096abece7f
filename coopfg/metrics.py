"""Accuracy and consistency metrics (DESIGN section 5).

Per run: position error e_k = p2_hat_k - p2_k over the filter epochs k = 1..K;
RMSE = sqrt(mean_k ||e_k||^2); mean, median and max of ||e_k||.

NEES_k = e_k' P_k^-1 e_k, for position (n = 2) and the full state (n = 4 for the CV model,
3 for the unicycle, its heading error wrapped to (-pi, pi]). Over N runs
the average NEES at epoch k has the two-sided 95% bounds chi2.ppf(0.025, nN)/N and
chi2.ppf(0.975, nN)/N; averaged over N runs and K epochs, chi2.ppf(., nNK)/(NK)
(Bar-Shalom, Li, Kirubarajan, section 5.4.2). The time-averaged bounds assume errors
independent across epochs, which filter errors are not, so they are much tighter than the
sampling spread of the time average; the share of epochs inside the per-epoch bounds is
reported beside them for that reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from .estimator import Estimates
from .motion import motion_model
from .scenario import Scenario


def nees(err: np.ndarray, P: np.ndarray) -> np.ndarray:
    """e' P^-1 e, batched over leading axes (solved, not inverted)."""
    sol = np.linalg.solve(P, err[..., None])[..., 0]
    return np.einsum("...i,...i->...", err, sol)


def anees_bounds(dof: int, count: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square bounds of the mean of ``count`` NEES values of ``dof`` each."""
    a = (1.0 - level) / 2.0
    return (
        float(stats.chi2.ppf(a, dof * count) / count),
        float(stats.chi2.ppf(1.0 - a, dof * count) / count),
    )


def mean_ci(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Mean and the half-width of its Student-t confidence interval."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return (float(v.mean()) if v.size else float("nan"), float("nan"))
    half = stats.t.ppf(0.5 + level / 2, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size)
    return float(v.mean()), float(half)


def paired_ratio_ci(
    a: np.ndarray, b: np.ndarray, level: float = 0.95
) -> tuple[float, float, float]:
    """Ratio mean(a)/mean(b) of paired samples with a delta-method confidence interval.

    Returns (ratio, lo, hi). The variance of the ratio of means uses the paired
    covariance: var(r) ~ (var(a) - 2 r cov(a, b) + r^2 var(b)) / (n mean(b)^2).
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    n = a.size
    r = a.mean() / b.mean()
    if n < 2:
        return float(r), float("nan"), float("nan")
    C = np.cov(a, b, ddof=1)
    var = (C[0, 0] - 2 * r * C[0, 1] + r * r * C[1, 1]) / (n * b.mean() ** 2)
    half = stats.t.ppf(0.5 + level / 2, n - 1) * np.sqrt(max(var, 0.0))
    return float(r), float(r - half), float(r + half)


@dataclass
class RunMetrics:
    """Per-run metrics (arrays of length R) and per-epoch sums over the runs (length K+1)."""

    rmse: np.ndarray
    mean_error: np.ndarray
    median_error: np.ndarray
    max_error: np.ndarray
    anees_pos_run: np.ndarray  # each run's time-averaged position NEES
    nis_run: np.ndarray  # each run's mean range NIS (NaN if none)
    nees_pos_sum: np.ndarray  # (K+1,) sum over runs
    nees_full_sum: np.ndarray
    sq_error_sum: np.ndarray  # (K+1,) sum over runs of ||e_k||^2
    nis_sum: np.ndarray  # (K+1,)
    nis_count: np.ndarray  # (K+1,)


def evaluate(est: Estimates, scenario: Scenario) -> RunMetrics:
    """All metrics of one estimator on one batch of runs."""
    model = motion_model(scenario, est.motion)
    err = model.error(est.x, model.truth(2))  # (R, K+1, n)
    e_pos = err[..., :2]
    dist = np.linalg.norm(e_pos, axis=-1)[:, 1:]
    nees_pos = nees(e_pos, est.P[..., :2, :2])
    nees_full = nees(err, est.P)
    if est.nis is not None:
        nis = est.nis
        has = np.isfinite(nis)
        nis_sum = np.where(has, nis, 0.0).sum(axis=0)
        nis_count = has.sum(axis=0)
        with np.errstate(invalid="ignore"):
            nis_run = np.where(has, nis, 0.0).sum(axis=1) / has.sum(axis=1)
    else:
        K1 = err.shape[1]
        nis_sum, nis_count = np.zeros(K1), np.zeros(K1, dtype=int)
        nis_run = np.full(err.shape[0], np.nan)
    return RunMetrics(
        rmse=np.sqrt((dist**2).mean(axis=1)),
        mean_error=dist.mean(axis=1),
        median_error=np.median(dist, axis=1),
        max_error=dist.max(axis=1),
        anees_pos_run=nees_pos[:, 1:].mean(axis=1),
        nis_run=nis_run,
        nees_pos_sum=nees_pos.sum(axis=0),
        nees_full_sum=nees_full.sum(axis=0),
        sq_error_sum=(np.linalg.norm(e_pos, axis=-1) ** 2).sum(axis=0),
        nis_sum=nis_sum,
        nis_count=nis_count,
    )


def consistency(nees_sum: np.ndarray, runs: int, dof: int) -> dict[str, float]:
    """ANEES over runs and epochs 1..K with its bounds, and the share of epochs in bounds."""
    per_epoch = nees_sum[1:] / runs
    K = per_epoch.size
    lo_k, hi_k = anees_bounds(dof, runs)
    lo, hi = anees_bounds(dof, runs * K)
    value = float(per_epoch.mean())
    return {
        "anees": value,
        "lo": lo,
        "hi": hi,
        "consistent": bool(lo <= value <= hi),
        "epochs_in_bounds": float(np.mean((per_epoch >= lo_k) & (per_epoch <= hi_k))),
    }
