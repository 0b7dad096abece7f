"""The one outlier policy of every estimator: a chi-square gate on each range's innovation.

A range r between agents at predicted positions p_a, p_b (covariances P_a, P_b, cross
covariance P_ab where the estimator holds one) has the linearised innovation and variance

    nu = r - ||p_b - p_a||,   S = h (P_a + P_b - P_ab - P_ab') h' + var_r,
    h = (p_b - p_a)' / ||p_b - p_a||,

and NIS = nu^2 / S ~ chi-square(1) when the models hold. With ``FilterConfig.range_gate``
= p > 0 a range whose NIS exceeds the chi-square(1) quantile of p is rejected, counted
(``summary.csv``: ``ranges_rejected``) and not fused: by the decentralized filters (each
against its own prediction, :mod:`coopfg.estimators.decentralized` and the compiled
kernels), by ``central-ekf`` (against the joint prediction) and by the graph (against
iSAM2's estimate and joint marginal of the two poses before the range is added,
:mod:`coopfg.baselines.isam2`). The same test at the same probability for every estimator,
each on what it knows: Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to
Tracking and Navigation* (2001), section 5.4 (validation gate).

p = 0 (the default, and what every simulation runs unless asked) leaves every result as it
was: the threshold is infinite and nothing is rejected.
"""

from __future__ import annotations

import math

import numpy as np


def nis_threshold(probability: float) -> float:
    """The chi-square(1) quantile of ``probability``; infinite (no gate) for 0."""
    from scipy.stats import chi2  # here: scipy.stats costs ~0.8 s, and `import coopfg` needs it not

    return math.inf if probability <= 0 else float(chi2.ppf(probability, 1))


def without_rejected(mask, passed):
    """``mask`` (the runs a range was offered to) with those whose range failed the gate
    (``passed`` False, one entry per True of ``mask``) cleared; a new array."""
    out = mask.copy()
    out[np.flatnonzero(mask)[~passed]] = False
    return out


def rejected_entry(threshold: float, count) -> dict[str, int]:
    """The ``skipped`` entry of an estimator's result: the ranges its gate rejected, present
    only with the gate on (so a result without the gate is what it was before it)."""
    return {"ranges_rejected": int(count)} if math.isfinite(threshold) else {}
