"""Accuracy and consistency metrics (DESIGN section 5).

Per run: position error e_k = p2_hat_k - p2_k over the filter epochs k = 1..K;
RMSE = sqrt(mean_k ||e_k||^2); mean, median and max of ||e_k||.

NEES_k = e_k' P_k^-1 e_k, for position (n = 2) and the full state (n = 4 for the CV model,
3 for the unicycle, its heading error wrapped to (-pi, pi]). Over N runs
the average NEES at epoch k has the two-sided 95% bounds chi2.ppf(0.025, nN)/N and
chi2.ppf(0.975, nN)/N; averaged over N runs and K epochs, chi2.ppf(., nNK)/(NK)
(Bar-Shalom, Li, Kirubarajan, section 5.4.2). Those N*K bounds assume errors independent
across epochs, which filter errors are not (a 400-epoch run carries only tens of independent
epochs), so they are far too narrow and are not used for any verdict.

The consistency verdict (:func:`nees_test`) is a test on the per-run time averages
a_r = (1/K) sum_k NEES_{r,k}, which are independent across runs (each run draws its own
random numbers) whatever the correlation across epochs:

    a_bar = (1/N) sum_r a_r,   s^2 = sample variance of the a_r,
    t-interval  a_bar -+ t_{N-1, 0.975} s / sqrt(N)

``optimistic`` when the interval lies above the NEES dimension n (the covariance is too
small), ``conservative`` when it lies below; where it covers n, a distribution-free sign
test on the count of runs above n (:func:`sign_test`) must not reject either, for
``consistent`` (a few diverging runs can make the t-interval cover anything); where the sign
test rejects towards the side opposite to the mean (most runs conservative, the mean above n
from a few that diverged), ``mixed``; with fewer than two runs, ``not enough runs``, and
also where the interval covers n but neither test could have rejected: too few runs for
the sign test to reject on the mean's side (:func:`sign_test_can_reject`) and an interval
reaching outside [n/2, 2n].
Beside it, the acceptance region of a chi-square with
effective degrees of freedom: each a_r is matched by moments to (n / nu) chi2(nu) with
nu = 2 a_bar^2 / s^2, so under consistency N nu a_bar / n ~ chi2(N nu) and
[n chi2.ppf(0.025, N nu) / (N nu), n chi2.ppf(0.975, N nu) / (N nu)] bounds a_bar
(nu = 2K for independent epochs gives back the N*K bounds above).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from coopfg.estimators.base import Estimates
from coopfg.simulation.motion import motion_model
from coopfg.simulation.scenario import Scenario


def nees(err: np.ndarray, P: np.ndarray) -> np.ndarray:
    """e' P^-1 e, batched over leading axes (solved, not inverted).

    A singular P (an estimator that claims to know part of the state exactly) gives e' P^+ e
    where e lies in P's range, and +inf where it does not: a zero variance with a nonzero
    error is infinitely overconfident, and the verdict says so.
    """
    try:
        sol = np.linalg.solve(P, err[..., None])[..., 0]
        return np.einsum("...i,...i->...", err, sol)
    except np.linalg.LinAlgError:
        pass
    flat_e = err.reshape(-1, err.shape[-1])
    flat_P = P.reshape(-1, *P.shape[-2:])
    out = np.empty(flat_e.shape[0])
    for i, (e, A) in enumerate(zip(flat_e, flat_P, strict=True)):
        try:
            out[i] = e @ np.linalg.solve(A, e)
        except np.linalg.LinAlgError:
            pinv = np.linalg.pinv(A, hermitian=True)
            in_range = np.allclose(A @ (pinv @ e), e, atol=1e-9 * (1 + np.abs(e).max()))
            out[i] = e @ pinv @ e if in_range else np.inf
    return out.reshape(err.shape[:-1])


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


#: The verdicts of :func:`nees_test`.
OPTIMISTIC, CONSISTENT, CONSERVATIVE, TOO_FEW, MIXED = (
    "optimistic",
    "consistent",
    "conservative",
    "not enough runs",
    "mixed",
)


@dataclass(frozen=True)
class NEESTest:
    """The consistency test of per-run time-averaged NEES values (module docstring)."""

    mean: float  # a_bar, the ANEES
    ci_lo: float  # its t-interval
    ci_hi: float
    dof_eff: float  # nu, the effective degrees of freedom of one run's average
    lo: float  # acceptance region of a_bar under consistency (chi-square, N nu dof)
    hi: float
    verdict: str
    runs: int


def nees_test(per_run: np.ndarray, dof: int, level: float = 0.95) -> NEESTest:
    """Is an estimator consistent? A t-test on the per-run time-averaged NEES (independent
    across runs), with the effective-dof chi-square region beside it; see module docstring.

    NaN values (no epochs) are dropped; an infinite one (a zero variance with a nonzero
    error) makes the mean infinite and the verdict ``optimistic``.
    """
    v = np.asarray(per_run, dtype=float)
    v = v[~np.isnan(v)]
    N = int(v.size)
    nan = float("nan")
    if N and np.isinf(v).any():
        inf = float("inf")
        return NEESTest(inf, inf, inf, nan, nan, nan, OPTIMISTIC, N)
    if N < 2:
        mean = float(v.mean()) if N else nan
        return NEESTest(mean, nan, nan, nan, nan, nan, TOO_FEW, N)
    mean, half = mean_ci(v, level)
    var = float(v.var(ddof=1))
    a = (1.0 - level) / 2.0
    if var > 0.0:
        nu = 2.0 * mean**2 / var
        total = N * nu
        lo = float(dof * stats.chi2.ppf(a, total) / total)
        hi = float(dof * stats.chi2.ppf(1.0 - a, total) / total)
    else:  # every run the same: no spread to allow
        nu, lo, hi = float("inf"), float(dof), float(dof)
    ci_lo, ci_hi = mean - half, mean + half
    if ci_lo > dof:
        verdict = OPTIMISTIC
    elif ci_hi < dof:
        verdict = CONSERVATIVE
    else:
        verdict = sign_test(v, dof, level)
        # most runs on one side of n, the mean on the other: a few runs the other way
        # dominate it (measured: a team's central-ekf, conservative in most runs, ANEES 4.3
        # from a few that diverged). Neither single word would be honest.
        if (verdict == CONSERVATIVE and mean > dof) or (verdict == OPTIMISTIC and mean < dof):
            verdict = MIXED
        # neither test could have said otherwise: too few runs for the sign test to reject
        # on the mean's side, and a t-interval that does not even exclude a covariance off
        # by a factor of 2 (measured: 2 runs of naive-ut-kf at ANEES 2028, interval
        # [-17871, 21927], were called consistent)
        if verdict == CONSISTENT and not sign_test_can_reject(N, dof, mean, level) and not (
            dof / 2 <= ci_lo and ci_hi <= 2 * dof
        ):
            verdict = TOO_FEW
    return NEESTest(mean, ci_lo, ci_hi, float(nu), lo, hi, verdict, N)


def sign_test_can_reject(runs: int, dof: int, mean: float, level: float = 0.95) -> bool:
    """Whether :func:`sign_test` with this many runs could reject on the side of ``mean``:
    towards ``optimistic`` only if all runs above n has probability below (1 - level)/2
    under 1/2 (6 runs at 95%), towards ``conservative`` only if none above n has it under
    P(chi2(n) > n) (9 runs for n = 2)."""
    a = (1.0 - level) / 2.0
    if mean >= dof:
        return bool(0.5**runs < a)
    return bool((1.0 - float(stats.chi2.sf(dof, dof))) ** runs < a)


def sign_test(per_run: np.ndarray, dof: int, level: float = 0.95) -> str:
    """The distribution-free check behind a t-interval that covers n.

    A few runs that diverge make the per-run averages so heavy-tailed that the t-interval
    is uninformative (measured: a team's ``naive-ut-kf`` at ANEES 30668 with an interval
    from -11420 to 72757). Whatever their tails, under consistency each a_r has mean n and,
    matched to (n / nu) chi2(nu) with nu >= n (an average of correlated chi2(n) epochs
    spreads at most as one of them does), P(a_r > n) = P(chi2(nu) > nu) lies between
    p_lo = P(chi2(n) > n) and 1/2. So the count of runs above n is tested against a
    binomial: above what 1/2 allows -> ``optimistic``, below what p_lo allows ->
    ``conservative`` (one-sided, (1 - level)/2 each), ``consistent`` otherwise.
    """
    N = per_run.size
    above = int((per_run > dof).sum())
    a = (1.0 - level) / 2.0
    if stats.binom.sf(above - 1, N, 0.5) < a:
        return OPTIMISTIC
    if stats.binom.cdf(above, N, float(stats.chi2.sf(dof, dof))) < a:
        return CONSERVATIVE
    return CONSISTENT


@dataclass
class RunMetrics:
    """Per-run metrics (arrays of length R) and per-epoch sums over the runs (length K+1)."""

    rmse: np.ndarray
    mean_error: np.ndarray
    median_error: np.ndarray
    max_error: np.ndarray
    anees_pos_run: np.ndarray  # each run's time-averaged position NEES
    anees_full_run: np.ndarray  # each run's time-averaged full-state NEES
    nis_run: np.ndarray  # each run's mean range NIS (NaN if none)
    nees_pos_sum: np.ndarray  # (K+1,) sum over runs
    nees_full_sum: np.ndarray
    sq_error_sum: np.ndarray  # (K+1,) sum over runs of ||e_k||^2
    nis_sum: np.ndarray  # (K+1,)
    nis_count: np.ndarray  # (K+1,)


def evaluate(est: Estimates, scenario: Scenario) -> RunMetrics:
    """All metrics of one estimator on one batch of runs (A2's estimates)."""
    model = motion_model(scenario, est.motion)
    err = model.error(est.x, model.truth(2))  # (R, K+1, n)
    nis_sum = nis_count = None
    if est.nis is not None:
        has = np.isfinite(est.nis)
        nis_sum, nis_count = np.where(has, est.nis, 0.0)[:, None], has[:, None]
    return pooled_metrics(
        err[:, None, :, :2],
        nees(err[..., :2], est.P[..., :2, :2])[:, None],
        nees(err, est.P)[:, None],
        nis_sum,
        nis_count,
    )


def pooled_metrics(
    e_pos: np.ndarray,
    nees_pos: np.ndarray,
    nees_full: np.ndarray,
    nis_sum: np.ndarray | None = None,
    nis_count: np.ndarray | None = None,
) -> RunMetrics:
    """The metrics of G agents pooled (G = 1: one agent, as for the pair's A2).

    ``e_pos`` (R, G, K+1, 2) position errors; ``nees_pos``, ``nees_full`` (R, G, K+1);
    ``nis_sum``, ``nis_count`` (R, G, K+1) the NIS of the ranges fused in each epoch and
    their number (None: the estimator fuses no ranges). Per run: RMSE over the agents and
    epochs 1..K, mean/median/max error, the time-averaged NEES of the agents' mean NEES
    (ideal: the dimension, whatever G); per epoch: sums over the runs of the agents' means.
    """
    dist = np.linalg.norm(e_pos, axis=-1)[:, :, 1:]  # (R, G, K)
    flat = dist.reshape(dist.shape[0], -1)
    pos = nees_pos.mean(axis=1)  # (R, K+1)
    full = nees_full.mean(axis=1)
    if nis_sum is not None:
        per_epoch, count = nis_sum.sum(axis=1), nis_count.sum(axis=1)  # (R, K+1)
        with np.errstate(invalid="ignore", divide="ignore"):
            nis_run = per_epoch.sum(axis=1) / count.sum(axis=1)
        nis_epoch, nis_n = per_epoch.sum(axis=0), count.sum(axis=0)
    else:
        nis_epoch = np.zeros(pos.shape[1])
        nis_n = np.zeros(pos.shape[1], dtype=int)
        nis_run = np.full(pos.shape[0], np.nan)
    return RunMetrics(
        rmse=np.sqrt((flat**2).mean(axis=1)),
        mean_error=flat.mean(axis=1),
        median_error=np.median(flat, axis=1),
        max_error=flat.max(axis=1),
        anees_pos_run=pos[:, 1:].mean(axis=1),
        anees_full_run=full[:, 1:].mean(axis=1),
        nis_run=nis_run,
        nees_pos_sum=pos.sum(axis=0),
        nees_full_sum=full.sum(axis=0),
        sq_error_sum=(np.linalg.norm(e_pos, axis=-1) ** 2).mean(axis=1).sum(axis=0),
        nis_sum=nis_epoch,
        nis_count=nis_n,
    )


def consistency(
    nees_sum: np.ndarray, per_run: np.ndarray, dof: int, level: float = 0.95
) -> dict[str, float | str | bool]:
    """ANEES over runs and epochs 1..K, the verdict of :func:`nees_test` on the per-run
    averages ``per_run``, and the share of epochs whose across-run ANEES lies inside the
    per-epoch chi-square bounds (``nees_sum``: the per-epoch sums over the runs)."""
    test = nees_test(per_run, dof, level)
    per_epoch = nees_sum[1:] / test.runs if test.runs else nees_sum[1:] * np.nan
    lo_k, hi_k = anees_bounds(dof, max(test.runs, 1), level)
    return {
        "anees": test.mean,
        "ci_lo": test.ci_lo,
        "ci_hi": test.ci_hi,
        "lo": test.lo,
        "hi": test.hi,
        "dof_eff": test.dof_eff,
        "verdict": test.verdict,
        "consistent": test.verdict == CONSISTENT,
        "epochs_in_bounds": float(np.mean((per_epoch >= lo_k) & (per_epoch <= hi_k))),
    }
