"""Metrics against closed forms."""

import numpy as np
from scipy import stats

from coopfg.metrics import anees_bounds, consistency, mean_ci, nees, paired_ratio_ci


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
    c = consistency(nees(e, P).sum(axis=0), runs, 2)
    assert c["consistent"] and c["epochs_in_bounds"] >= 0.85
    c_bad = consistency(nees(e, P / 2).sum(axis=0), runs, 2)
    assert not c_bad["consistent"] and c_bad["anees"] > c_bad["hi"]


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
