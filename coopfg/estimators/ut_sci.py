"""The paper's method: an unscented-transform pseudo-measurement of A2's position fused by
split covariance intersection (paper section III-D, DESIGN section 2).

On each range epoch:

1. augmented mean m = [p1, p2_pred, r], covariance blockdiag(P1_pos, P2_pos, var_r);
2. y*, P* = UT of T(s) = s_A1 + s_r (s_A2 - s_A1) / ||s_A2 - s_A1||
   (:func:`coopfg.estimators.unscented.range_pseudo_measurement`);
3. SCI of A2's prior (x, Pd + Pi) with y* ~ (H x, P*), where the UT output is fully
   dependent on A2's prior: P*_d = P*, P*_i = 0 (paper: "P*_iE = 0 at any time");
   omega minimises det(P) (:func:`coopfg.estimators.fusion.sci_update`). At t = 0, Pd = 0, so the
   first update has omega -> 0, as the paper says.

Measured, not assumed: y* is built from A2's *whole* prior, and across the line of sight it
carries nothing but that prior's direction (its tangential error is A2's prior error, with
correlation ~0.99; ``tests/test_ut_sci_radial.py``). "P*_i = 0" does not cover it, because
A2's Pi is reused too: the first update (Pd = 0) reports a fused tangential variance of
about half the true one. Where the prior is tight (the exact unicycle model) the filter is
optimistic (``reports/consistency.md``). ``ut-sci-radial`` (:mod:`coopfg.estimators.ut_sci_radial`)
keeps only the line-of-sight component. ``ut-ci`` treats everything as dependent, but CI is
only as safe as its inputs: its input y* is itself overconfident about its independence
from the prior, so ``ut-ci`` is not guaranteed conservative either.
"""

from __future__ import annotations

import numpy as np

from coopfg.estimators.base import Estimates
from coopfg.estimators.decentralized import A2State, Broadcast, DecentralizedFilter
from coopfg.estimators.fusion import sci_update
from coopfg.estimators.gate import nis_threshold, rejected_entry
from coopfg.estimators.unscented import SigmaWeights, range_pseudo_measurement
from coopfg.simulation.motion import position_map
from coopfg.simulation.scenario import Scenario


def use_kernel(engine: str) -> bool:
    """Whether the compiled kernel runs: 'numba' always (error if missing), 'auto' if the
    numba package imports, 'numpy' never."""
    if engine == "numpy":
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        if engine == "numba":
            raise ImportError("FilterConfig.engine='numba' needs the numba package") from None
        return False
    return True


def ut_weights(filter_config) -> SigmaWeights:
    """Sigma weights of the 5-D augmented state from the filter configuration."""
    fc = filter_config
    return SigmaWeights(5, fc.ut_alpha, fc.ut_beta, fc.ut_kappa)


def ut_pseudo_measurement(state: A2State, msg: Broadcast, weights: SigmaWeights):
    """(y*, P*) of A2's position from its prior, A1's broadcast and the range."""
    return range_pseudo_measurement(
        msg.p1, msg.P1, state.x[:, :2], state.P[:, :2, :2], msg.r, msg.var_r, weights
    )


class UTSCIFilter(DecentralizedFilter):
    """UT pseudo-measurement + split covariance intersection (the paper's estimator)."""

    name = "ut-sci"
    summary = "UT range pseudo-measurement fused by split CI (the paper's method)"
    #: True: fuse with the tracked split Pd/Pi (SCI); False: everything dependent (CI).
    split = True

    def estimate(self, scenario: Scenario) -> Estimates:
        # the compiled kernel is written for the 4-state CV model; others run the numpy path
        if self.filter_config.motion == "cv" and use_kernel(self.filter_config.engine):
            return self._estimate_kernel(scenario)
        return super().estimate(scenario)

    def _estimate_kernel(self, sc: Scenario) -> Estimates:
        """The same filter through :func:`coopfg.estimators.kernels.ut_filter` (compiled)."""
        from coopfg.estimators.kernels import a1_filter, ut_filter

        fc = self.filter_config
        F, Q = sc.transitions()
        w = ut_weights(fc)
        R, K = sc.runs, sc.epochs
        x1, P1 = np.empty((R, K + 1, 4)), np.empty((R, K + 1, 4, 4))
        fix1 = np.where(np.isfinite(sc.fix1), sc.fix1, 0.0)
        a1_filter(sc.x1_0, sc.P1_0, fix1, sc.usable_fix1(), sc.model_fix1_std**2, F, Q, x1, P1)
        xs, Ps = np.empty((R, K + 1, 4)), np.empty((R, K + 1, 4, 4))
        nis = np.full((R, K + 1), np.nan)
        rejected = np.zeros(R, dtype=np.int64)
        fix2 = np.where(np.isfinite(sc.fix2), sc.fix2, 0.0)
        ranges = np.where(np.isfinite(sc.ranges), sc.ranges, 0.0)
        ut_filter(
            sc.x2_0,
            sc.P2_0,
            x1,
            P1,
            fix2,
            sc.usable_fix2(),
            ranges,
            sc.usable_ranges(),
            sc.model_range_std**2,
            sc.model_fix2_std**2,
            F,
            Q,
            w.Wm,
            w.Wc,
            w.n + w.lam,
            self.split,
            fc.fuse_range_with_fix,
            fc.omega_iterations,
            nis_threshold(fc.range_gate),
            xs,
            Ps,
            nis,
            rejected,
        )
        skipped = {**sc.skipped_counts(),
                   **rejected_entry(nis_threshold(fc.range_gate), rejected.sum())}
        return Estimates(self.name, xs, Ps, skipped, nis)

    def team_kernel(self, team) -> tuple[np.ndarray, ...] | None:
        """Every agent of ``team`` through :func:`coopfg.estimators.kernels.team_ut_filter`
        (compiled): x, P, NIS sums and counts as :func:`~coopfg.estimators.decentralized.\
filter_agents` returns them; None where the numpy path runs (not the CV model, or no numba)."""
        fc = self.filter_config
        if fc.motion != "cv" or not use_kernel(fc.engine):
            return None
        from coopfg.estimators.kernels import team_ut_filter

        R, N, K = team.runs, team.agents, team.epochs
        F, Q = team.transitions()
        w = ut_weights(fc)
        partners = [team.partners(a) for a in range(N)]
        ptr = np.cumsum([0] + [len(p) for p in partners]).astype(np.int64)
        link = np.array([e for p in partners for e, _ in p], dtype=np.int64)
        agent = np.array([j for p in partners for _, j in p], dtype=np.int64)
        xs, Ps = np.empty((R, N, K + 1, 4)), np.empty((R, N, K + 1, 4, 4))
        nis_sum = np.zeros((R, N, K + 1))
        nis_count = np.zeros((R, N, K + 1), dtype=np.int64)
        rejected = np.zeros((R, N), dtype=np.int64)
        team_ut_filter(
            team.x0, team.P0, np.where(np.isfinite(team.fix), team.fix, 0.0), team.usable_fix(),
            team.model_fix_std**2, np.where(np.isfinite(team.ranges), team.ranges, 0.0),
            team.usable_ranges(), team.model_range_std**2, team.delivered, ptr, link, agent,
            F, Q, w.Wm, w.Wc, w.n + w.lam, self.split, fc.fuse_range_with_fix,
            fc.omega_iterations, nis_threshold(fc.range_gate), xs, Ps, nis_sum, nis_count,
            rejected,
        )  # fmt: skip
        return xs, Ps, nis_sum, nis_count, rejected

    def range_update(self, state: A2State, msg: Broadcast) -> A2State:
        y, Py = ut_pseudo_measurement(state, msg, ut_weights(self.filter_config))
        zero_m = np.zeros_like(Py)
        if self.split:
            Pd, Pi = state.Pd, state.Pi
        else:
            Pd, Pi = state.P, np.zeros_like(state.P)
        fused = sci_update(
            state.x,
            Pd,
            Pi,
            y,
            Py,
            zero_m,
            position_map(state.x.shape[-1]),
            iterations=self.filter_config.omega_iterations,
        )
        return A2State(fused.x, fused.P, fused.Pi)
