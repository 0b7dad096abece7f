"""Metrics against closed forms."""

import numpy as np
import pytest
from scipy import stats

from coopfg.evaluation.metrics import (
    anees_bounds,
    consistency,
    mean_ci,
    nees,
    nees_test,
    paired_ratio_ci,
)


def test_nees_closed_form(rng):
    P = np.array([[4.0, 1.0], [1.0, 2.0]])
    e = np.array([1.0, -2.0])
    assert np.isclose(nees(e[None], P[None])[0], e @ np.linalg.inv(P) @ e)


def test_anees_bounds_match_chi_square():
    lo, hi = anees_bounds(2, 100)
    assert np.isclose(lo, stats.chi2.ppf(0.025, 200) / 100)
    assert np.isclose(hi, stats.chi2.ppf(0.975, 200) / 100)
    assert lo < 2 < hi


def test_gaussian_errors_with_true_covariance_are_consistent(rng):
    runs, K = 300, 50
    e = rng.standard_normal((runs, K + 1, 2)) * [2.0, 0.5]
    P = np.broadcast_to(np.diag([4.0, 0.25]), (runs, K + 1, 2, 2))
    v = nees(e, P)
    c = consistency(v.sum(axis=0), v[:, 1:].mean(axis=1), 2)
    assert c["verdict"] == "consistent" and c["consistent"] and c["epochs_in_bounds"] >= 0.85
    v = nees(e, P / 2)
    c_bad = consistency(v.sum(axis=0), v[:, 1:].mean(axis=1), 2)
    assert c_bad["verdict"] == "optimistic" and c_bad["ci_lo"] > 2 and c_bad["anees"] > c_bad["hi"]


def _ar1_nees(rng, trials, runs, K, rho, scale=1.0):
    """Per-run time-averaged NEES of AR(1) position errors e_k = rho e_{k-1} + sqrt(1 -
    rho^2) w_k, w_k ~ N(0, P), stationary with covariance P, judged against ``scale`` P:
    each NEES_k is chi2(2) / scale, strongly correlated across epochs."""
    P = np.array([[4.0, 1.0], [1.0, 2.0]])
    L = np.linalg.cholesky(P)
    w = rng.standard_normal((trials, runs, K, 2)) @ L.T
    e = np.empty_like(w)
    e[:, :, 0] = w[:, :, 0]
    for k in range(1, K):
        e[:, :, k] = rho * e[:, :, k - 1] + np.sqrt(1 - rho**2) * w[:, :, k]
    return nees(e, np.broadcast_to(scale * P, e.shape + (2,))).mean(axis=-1)


def test_verdict_is_valid_on_correlated_errors(rng):
    # rho = 0.95: about K (1 - rho) / (1 + rho) = 5 independent epochs in 200
    trials, runs, K = 300, 40, 200
    per_run = _ar1_nees(rng, trials, runs, K, 0.95)
    tests = [nees_test(a, 2) for a in per_run]
    share = np.mean([t.verdict == "consistent" for t in tests])
    assert 0.91 <= share <= 0.99  # the nominal 95%, within sampling (sd 1.3%)
    inside = np.mean([t.lo <= t.mean <= t.hi for t in tests])
    assert 0.91 <= inside <= 0.99  # the effective-dof chi-square region too
    # the effective dof recovers the correlation: far below the 2K of independent epochs
    nu = np.median([t.dof_eff for t in tests])
    assert 5 < nu < 40
    # the N*K bounds, which assume independent epochs, reject most consistent estimators
    lo, hi = anees_bounds(2, runs * K)
    assert np.mean([not (lo <= t.mean <= hi) for t in tests]) > 0.5


@pytest.mark.parametrize("scale,verdict", [(0.75, "optimistic"), (1.35, "conservative")])
def test_verdict_tells_optimistic_from_conservative(rng, scale, verdict):
    per_run = _ar1_nees(rng, 20, 100, 200, 0.95, scale)
    assert all(nees_test(a, 2).verdict == verdict for a in per_run)


def test_verdict_edge_cases():
    assert nees_test(np.array([2.0]), 2).verdict == "not enough runs to tell"
    assert nees_test(np.array([]), 2).verdict == "not enough runs to tell"
    assert nees_test(np.array([2.0, np.inf, 1.0]), 2).verdict == "optimistic"
    t = nees_test(np.array([2.0, np.nan, 2.2, 1.8, 2.1, 1.9, 2.05]), 2)
    assert t.runs == 6 and t.verdict == "consistent"
    same = nees_test(np.full(5, 2.5), 2)
    assert same.verdict == "optimistic" and same.lo == same.hi == 2.0


@pytest.mark.parametrize("nu", [1, 2])
def test_the_skew_corrected_interval_covers_skewed_means_at_the_nominal_rate(nu):
    # means of 20 draws of chi2(nu) / nu (NEES-like, skewness 2.8 and 2): measured over 4000
    # trials, Hall's interval covers 95.5% and 94.5%, the plain t-interval 90.0% and 91.9%
    from coopfg.evaluation.metrics import skew_corrected_ci

    rng = np.random.default_rng(3)
    hits = t_hits = 0
    for _ in range(2000):
        v = rng.chisquare(nu, 20) / nu
        _, lo, hi = skew_corrected_ci(v)
        hits += lo <= 1.0 <= hi
        m, h = mean_ci(v)
        t_hits += abs(m - 1.0) <= h
    assert 0.935 <= hits / 2000 <= 0.965
    assert t_hits / 2000 < 0.93  # what the correction is for


def test_mean_ci_covers_at_the_nominal_rate(rng):
    hits = 0
    for _ in range(400):
        m, h = mean_ci(rng.normal(3.0, 2.0, 30))
        hits += abs(m - 3.0) <= h
    assert 0.92 <= hits / 400 <= 0.98


def test_paired_ratio_ci(rng):
    b = rng.uniform(5, 10, 2000)
    a = 0.8 * b + rng.normal(0, 0.1, 2000)
    r, lo, hi = paired_ratio_ci(a, b)
    assert lo < 0.8 < hi and hi - lo < 0.01


def test_a_few_diverging_runs_cannot_make_an_optimistic_filter_consistent():
    # six runs all far above 2, one of them enormous: the t-interval covers 2 (it reaches
    # below zero), the count of runs above 2 does not allow it (team naive-ut-kf, measured)
    from coopfg.evaluation.metrics import nees_test

    per_run = np.array([93.8, 554.5, 77.9, 165.8, 17.7, 30000.0])
    t = nees_test(per_run, 2)
    assert t.ci_lo < 2 < t.ci_hi
    assert t.verdict == "optimistic"
    # twenty runs, nineteen far below 2 and one large: conservative (the mean is below 2)
    low = np.r_[np.full(19, 0.2), 20.0]
    assert nees_test(low, 2).ci_lo < 2 and nees_test(low, 2).verdict == "conservative"


@pytest.mark.parametrize("nu", [2.0, 6.0, 50.0])
def test_the_verdict_with_its_sign_test_keeps_its_level_on_consistent_runs(nu):
    # per-run averages of a consistent filter: (2 / nu) chi2(nu), nu >= 2 (nu = 2: epochs
    # fully correlated, the most skewed case); 400 trials of 40 runs. Measured over 2000
    # trials: the sign test alone rejects 0.4-1.3%; a wrong verdict (optimistic, conservative
    # or mixed) from the whole test 4.6-5.7% (the skew-corrected interval; 6.0-7.7% with the
    # plain t-interval); the rest is consistent or, where 40 runs leave the interval wider
    # than the band (94% of trials at nu = 2, 37% at nu = 6), not enough runs to tell
    from coopfg.evaluation.metrics import nees_test, sign_test

    rng = np.random.default_rng(7)
    samples = [2.0 / nu * rng.chisquare(nu, 40) for _ in range(400)]
    assert sum(sign_test(v, 2) != "consistent" for v in samples) / 400 < 0.03
    wrong = {"optimistic", "conservative", "mixed"}
    assert sum(nees_test(v, 2).verdict in wrong for v in samples) / 400 < 0.08


def test_most_runs_conservative_and_a_few_diverged_is_mixed():
    # 40 runs at ANEES 1.2 and 3 that diverged: the mean is above 2, most runs below
    from coopfg.evaluation.metrics import nees_test

    per_run = np.r_[np.full(37, 1.2), 40.0, 60.0, 30.0]
    t = nees_test(per_run, 2)
    assert t.ci_lo < 2 < t.ci_hi and t.mean > 2
    assert t.verdict == "mixed"


def test_consistent_is_shown_not_merely_not_refuted():
    # below five runs no interval at all, whatever the values
    few = nees_test(np.array([2.1, 1.9, 2.0, 2.05]), 2)
    assert few.verdict == "not enough runs to tell" and np.isnan(few.ci_lo) and np.isnan(few.ci_hi)
    # an interval that covers 2 but reaches outside [2/1.3, 2 x 1.3] shows nothing (measured:
    # a 4-agent team's central-ekf at 14.5 [-12.2, 41.2] over 20 runs was called consistent)
    wide = nees_test(np.array([0.5, 4.0, 1.0, 3.5, 0.8, 3.0, 1.2, 2.5, 1.5, 2.2]), 2)
    assert wide.ci_lo < 2 < wide.ci_hi and wide.verdict == "not enough runs to tell"
    loose = nees_test(np.array([1.2, 2.9, 1.6, 2.6, 1.4, 2.4]), 2)
    assert loose.ci_lo < 2 < loose.ci_hi and not (2 / 1.3 <= loose.ci_lo and loose.ci_hi <= 2.6)
    assert loose.verdict == "not enough runs to tell"
    # the same spread from enough runs narrows into the band: now it is shown
    many = nees_test(np.tile([1.2, 2.9, 1.6, 2.6, 1.4, 2.4], 20), 2)
    assert 2 / 1.3 <= many.ci_lo and many.ci_hi <= 2.6 and many.verdict == "consistent"
    # on a recording the units are time blocks and the words say so
    short = nees_test(np.array([2.0, 2.1]), 2, unit="block")
    assert short.verdict == "not enough data to tell"
    # with six runs the sign test can reject an optimistic estimator's runs all above 2
    assert nees_test(np.array([3900.0, 150.0, 40.0, 9.0, 30.0, 5.0]), 2).verdict == "optimistic"


def test_every_report_that_explains_the_verdict_names_each_one_it_can_print():
    """summary.md's column glossary and the per-level reuse table explain every verdict
    nees_test returns, the sign test's among them (they once said 'consistent when the
    interval covers 2', which the sign test overrules)."""
    import pandas as pd

    from coopfg.evaluation import metrics
    from coopfg.reports.comparison import COLUMN_GLOSSARY, column_glossary
    from coopfg.runners.paper import reuse_markdown

    reuse_header = reuse_markdown(pd.DataFrame({"table": []}), 40, 10).split("|")[0]
    for text in (COLUMN_GLOSSARY, column_glossary(recording=True), reuse_header):
        assert "sign test" in text
        for verdict in metrics.VERDICTS:
            assert verdict in text, verdict
