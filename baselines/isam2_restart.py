"""Keeping causal iSAM2 at the causal optimum: a restart from a batch re-solve when a fix
disagrees with the estimate (the fix check) or an epoch's updates raised the graph's error
(the descent check).

iSAM2 takes one Gauss-Newton step per update from a linearization point that is partly
stale, so on a range-only problem with headings it can settle in a *local* minimum of the
graph so far and stay there: measured on MR.CLAM 3 -> 5 (run 3, 899 s), iSAM2 and even the
batch smoother started from it held A2's heading ~1 rad off for 150 s and its position 3 m
off against a 0.5 m fix, at error (negative log-likelihood) 772.6, while Levenberg-Marquardt
(LM) started from the truth reached 713.1 with RMSE 0.29 m against 1.66 m.

The trigger is the fix's consistency. After the update of an epoch with a position fix z
(std sigma) of an agent, the residual e = z - p against the posterior position p (world-frame
covariance P+) is, for a linear-Gaussian model, distributed as

    e ~ N(0, sigma^2 I - P+),  NIS = e' (sigma^2 I - P+)^-1 e ~ chi-square(2),

the same statistic as the innovation test before the update (Bar-Shalom, Li & Kirubarajan,
*Estimation with Applications to Tracking and Navigation*, 2001, sec. 5.4). A NIS above the
chi-square(2) quantile of ``probability`` starts a batch re-solve of the graph so far
(:func:`batch_optimum`, GTSAM's dogleg): from iSAM2's estimate, and from each candidate the
motion model offers
(:meth:`coopfg.baselines.isam2_pose2.PoseGraph.restart_candidates`: the agent's dead
reckoning re-anchored on its fixes). The lowest error wins; if it is lower than iSAM2's by
more than half the chi-square(1) quantile of ``probability`` (a likelihood ratio that one
range could not explain), iSAM2 restarts from it: a new ISAM2 on the same factors, linearized
at the winner. Otherwise iSAM2 goes on as it was.

A second trigger, the descent check, covers what happens between the fixes. Gauss-Newton is
not a descent method: far from the optimum, with large residuals (a heading gone wrong on a
unicycle graph), its step can raise the error, and iSAM2 takes every step it computes. Once
it has, the linearization it keeps can hold it there: measured on MR.CLAM 4 -> 3 (run 0,
epoch 594), iSAM2 sat at error 11031.8 while LM from iSAM2's own estimate reached 330.6
(A2 2.26 m apart); one more update relinearized 1176 variables and raised the error to
12156.5, further updates changed nothing, a Gauss-Newton optimizer from there stopped at
12131.7, and GTSAM's dogleg reached 330.6 in 20 iterations. So after each epoch's updates
a rise of the graph's error (:class:`DescentCheck`) by more than ``error_margin`` (of the
descent check's own probability, ``--isam2-descent-check``; ``coopfg dataset`` 0.999,
simulations off) re-solves the graph so far from iSAM2's estimate and restarts iSAM2 from
the optimum if it is clearly lower. Measured on run 0 of every ordered MR.CLAM pair (dataset
7, the protocol's measured models; causal iSAM2 against LM from its estimate at eight
epochs, as ``reports/real_data.md`` checks it), without -> with it:

- the newest A2 positions more than 0.3 m apart: 8 of 20 pairs -> 1 (3 -> 1, 0.58 ->
  1.33 m: the two-mode posterior of that pair); 4 -> 3 2.26 -> 0.008 m, 5 -> 4 1.14 ->
  0.04 m, 2 -> 3 0.99 -> 0.03 m;
- an error excess above 100: 10 of 20 -> 5; 4 -> 3 10701 -> 25, 4 -> 2 6388 -> 147,
  4 -> 5 4108 -> 187, 2 -> 5 468 -> 6, 1 -> 5 403 -> 30; the excesses left (1 -> 4, 3 -> 2,
  3 -> 4, 4 -> 2, 4 -> 5: 100-290) sit in the past trajectory, the newest A2 within 8 cm;
- Plaza1 285 -> 14, Plaza2 143 -> 37;
- 0-91 restarts per MR.CLAM run and 155 on Plaza1 (fix and descent checks together);
- 2.4x the time of the 22 runs (108 -> 259 s, measured with the rise read over the
  variables whose delta changed, below: the same rises at a higher cost; 4 -> 3 faster,
  36.6 -> 24.8 s, where Gauss-Newton had wandered off and relinearized much of the graph
  at every update). ``reports/real_data.md`` has causal iSAM2's seconds per run per case.

Those figures were measured with GTSAM's default wildfire threshold (0.001), under which
iSAM2's estimate was stale by up to it wherever a factor is stiff, and much of what the
descent check saw as uphill steps was that staleness: with every change back-substituted
(``ISAM2Settings.wildfire_threshold`` 0) the events example's restarts went 600 -> 8 a run,
Plaza1's 145 -> 1, and the checks cost 1.4-1.7x plain iSAM2 on Plaza1, MR.CLAM 4 -> 3, the
five robots and the events example (``coopfg bench``, ``isam2_checks``).

How the rise is read. GTSAM evaluates it when asked (``evaluateNonlinearError``): the whole
graph's error before and after every update, two evaluations per update. That cost a median
3.6x the time per run on MR.CLAM, 3.6x even on 5 -> 2, where nothing restarts. The check
reads it once per epoch instead (:class:`DescentCheck`: one estimate and one error of the
graph, both in C++). Two cheaper readings were measured and not taken:

- the error over the factors of the newest W epochs (the descent usually goes wrong near
  the newest factors): with W = 100 it missed rises from old relinearized poses (on 4 -> 2
  at epoch 1140, 208.7 over the whole graph, -22.1 over the window), and 4 -> 1 ended at
  an excess of 4921 against 23 with the whole graph;
- the error over the factors on the variables whose delta iSAM2 changed (exact: an
  estimate theta (+) delta moves only there), with a copy of the estimate kept: iSAM2's
  wildfire moved a mean 201 variables per epoch (median 72) on MR.CLAM 2 -> 4, so reading
  them back one by one from Python cost more (5.2-6.4 s per run against 3.5-3.9 s, 2.0-2.3 s
  without the check, a loaded machine).

The whole-graph reading grows with the graph, as iSAM2's own update does
(``coopfg bench``: iSAM2's second half per epoch over its first on Plaza1).

The re-solve is GTSAM's dogleg (:func:`batch_optimum`), not LM: on the re-solves of
MR.CLAM 5 -> 1 (run 0) GTSAM's LM with its default damping took up to 42 iterations and
stopped above dogleg's optimum (481.19 against 477.53). With LM, the restarts of the 22
runs above took 3.4x the time of Gauss-Newton and left 2 -> 3 0.99 m from the optimum.

GTSAM's dogleg for iSAM2 itself (``ISAM2DoglegParams``, the trust region of Rosen, Kaess &
Leonard, RISE, IEEE T-RO 2014) was measured on the same 20 runs and not taken: 5 pairs 0.3 m
or more apart (1 -> 3 0.76 m, 4 -> 3 0.86 m), 6 excesses above 100, and a time per epoch
that grows more along a run (second half over first on 4 -> 5, one measurement each:
2.3-2.6x for its three adaptation modes, 1.2x for Gauss-Newton), since every dogleg update
evaluates the whole graph's error, often several times.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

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


def batch_optimum(
    graph: gtsam.NonlinearFactorGraph, start: gtsam.Values
) -> tuple[gtsam.Values, float]:
    """The batch re-solve of ``graph`` from ``start``: GTSAM's Powell dogleg (trust region),
    to a relative decrease of 1e-5: (estimate, error).

    Dogleg rather than Levenberg-Marquardt: on the 42 re-solves of MR.CLAM 5 -> 1 (run 0,
    the protocol's models) sampled six times, GTSAM's LM with its default damping took
    4-42 iterations and 265-1003 ms and stopped at errors up to 3.7 above dogleg's (481.19
    against 477.53), dogleg 4-10 iterations and 110-466 ms."""
    p = gtsam.DoglegParams()
    p.setRelativeErrorTol(1e-5)
    p.setAbsoluteErrorTol(0.0)
    p.setMaxIterations(100)
    est = gtsam.DoglegOptimizer(graph, start, p).optimize()
    return est, float(graph.error(est))


@dataclass(frozen=True)
class FixCheck:
    """The restart rule of one run (module docstring); ``probability`` 0 turns it off."""

    probability: float

    @property
    def on(self) -> bool:
        return self.probability > 0

    @cached_property
    def nis_limit(self) -> float:
        return float(chi2.ppf(self.probability, 2)) if self.on else np.inf

    @cached_property
    def error_margin(self) -> float:
        return float(chi2.ppf(self.probability, 1)) / 2 if self.on else np.inf

    def went_uphill(self, rise: float) -> bool:
        """Whether an epoch's updates raised the graph's error (:meth:`DescentCheck.rise`) by
        more than ``error_margin``: the descent check's trigger (module docstring)."""
        return self.on and rise > self.error_margin

    def restart(
        self, isam: gtsam.ISAM2, params: gtsam.ISAM2Params, candidates
    ) -> gtsam.ISAM2 | None:
        """A new ISAM2 at the lowest-error batch optimum of ``isam``'s graph, started from its
        estimate and from each of ``candidates`` (functions of that estimate returning
        Values, or None); None when no optimum beats iSAM2's error by ``error_margin``."""
        graph = isam.getFactorsUnsafe()
        estimate = isam.calculateEstimate()
        current = float(graph.error(estimate))
        best, best_error = batch_optimum(graph, estimate)
        for make in candidates:
            start = make(estimate)
            if start is None:
                continue
            est, err = batch_optimum(graph, start)
            if err < best_error:
                best, best_error = est, err
        if current - best_error <= self.error_margin:
            return None
        fresh = gtsam.ISAM2(params)
        fresh.update(graph, best)
        return fresh


class DescentCheck:
    """The descent check of one run (module docstring): the rise of the graph's error over
    the updates of the last ``period`` epochs, and a batch re-solve where it exceeds the
    margin of ``check``.

    With x+_k iSAM2's estimate after epoch k's updates, x0_k the initial values of the
    variables new at k, G_k the graph after epoch k and F_k the factors new at k, the rise
    of epoch k is the change of the negative log-likelihood that its updates caused, the
    new factors counted on both sides:

        rise_k = G_k(x+_k) - [ G_{k-1}(x+_{k-1}) + F_k(x+_{k-1} u x0_k) ].

    Over the epochs j+1..k since the graph's error was last read (at j), the rises add up
    to G_k(x+_k) - [ G_j(x+_j) + sum_i F_i(x+_{i-1} u x0_i) ]: each F_i is evaluated as it
    enters, on the caller's ``previous`` (x+_{i-1} on the older variables F_i involves: the
    agents' newest states) and x0_i, a few factors; the whole graph's error, which costs
    time proportional to the graph, is read every ``period`` epochs and after a restart.
    ``period`` 1 is the rise of every epoch; it equals iSAM2's own ``errorAfter -
    errorBefore`` with ``evaluateNonlinearError`` (tested), which evaluates the whole graph
    both before and after every update, except with the graph's gate on: the ranges it
    admits enter after the epoch's first update but are scored, as the formula has them, at
    x+_{k-1} u x0_k, not where that second update starts. A longer period reads the whole
    graph that much less often (Plaza1, 5605 epochs: 46 s a run at 1, against 71 s of
    updates) and sees an uphill step up to ``period - 1`` epochs later; a rise the next
    updates undo is not counted.
    """

    def __init__(self, check: FixCheck, period: int = 1):
        if period < 1:
            raise ValueError(f"the descent check's period is at least 1 epoch, not {period}")
        self.check, self.period = check, int(period)
        #: where this epoch's new factors are evaluated: x+_{k-1} u x0_k
        self._point = gtsam.Values()
        #: the graph's error at the last reading plus the new factors' since
        self._before = 0.0
        self._epochs = 0

    @property
    def on(self) -> bool:
        return self.check.on

    def begin(self, values: gtsam.Values, previous: gtsam.Values | None = None) -> None:
        """A new epoch, whose new variables start at ``values``; ``previous`` holds iSAM2's
        estimate of the older variables the epoch's factors involve (None: none do)."""
        if self.on:
            self._point = gtsam.Values() if previous is None else gtsam.Values(previous)
            self._point.insert(values)

    def add(self, graph: gtsam.NonlinearFactorGraph) -> None:
        """Factors that enter iSAM2 in this epoch, evaluated where they enter."""
        if self.on:
            self._before += graph.error(self._point)

    def rise(self, isam: gtsam.ISAM2) -> float:
        """After the epoch's updates: on every ``period``-th epoch, the graph's error after
        the updates since the last reading minus before them (class docstring); 0 on the
        epochs between."""
        if not self.on:
            return 0.0
        self._epochs += 1
        if self._epochs < self.period:
            return 0.0
        before = self._before
        self._take(isam)
        return self._before - before

    def _take(self, isam: gtsam.ISAM2) -> None:
        # iSAM2's own graph (getFactorsUnsafe hands over a reference: 2 us on 10^4 factors)
        self._before = float(isam.getFactorsUnsafe().error(isam.calculateEstimate()))
        self._epochs = 0

    def restarted(self, isam: gtsam.ISAM2, rise: float,
                  params: gtsam.ISAM2Params) -> gtsam.ISAM2 | None:  # fmt: skip
        """A restarted ISAM2 at the batch optimum from iSAM2's estimate if ``rise`` exceeds the
        margin and the optimum is clearly lower; None otherwise."""
        if not self.check.went_uphill(rise):
            return None
        return self.check.restart(isam, params, [])

    def moved_to(self, isam: gtsam.ISAM2) -> None:
        """iSAM2 was restarted as ``isam``: the next rise starts from its estimate."""
        if self.on:
            self._take(isam)


def epoch_checks(isam: gtsam.ISAM2, model, k: int, agents, fixes, fix_ok, fix_std,
                 fix_check: FixCheck, descent: DescentCheck,
                 params: gtsam.ISAM2Params) -> gtsam.ISAM2 | None:  # fmt: skip
    """Both checks after epoch k's updates: the epoch's rise (:meth:`DescentCheck.rise`),
    then the fix check (:func:`restarted`, for the sparsely fixed ``agents``), then the
    descent check on that rise: a restarted ISAM2, or None where neither restarts."""
    rise = descent.rise(isam)
    fresh = None
    if fix_check.on:  # the fix check reads marginals: only when asked for
        fresh = restarted(isam, model, k, agents, fixes, fix_ok, fix_std, fix_check, params)
    if fresh is None:
        fresh = descent.restarted(isam, rise, params)
    if fresh is not None:
        descent.moved_to(fresh)
    return fresh


def restarts_entry(checks: tuple[FixCheck, ...], count) -> dict[str, int]:
    """The ``skipped`` entry of a graph estimator's result (``summary.csv``:
    ``isam2_restarts``, from either check): present only with a check on, so a result
    without them is what it was before."""
    return {"isam2_restarts": int(count)} if any(c.on for c in checks) else {}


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
