"""The paper's method: an unscented-transform pseudo-measurement of A2's position fused by
split covariance intersection (paper section III-D, DESIGN section 2).

On each range epoch:

1. augmented mean m = [p1, p2_pred, r], covariance blockdiag(P1_pos, P2_pos, var_r);
2. y*, P* = UT of T(s) = s_A1 + s_r (s_A2 - s_A1) / ||s_A2 - s_A1||
   (:func:`coopfg.unscented.range_pseudo_measurement`);
3. SCI of A2's prior (x, Pd + Pi) with y* ~ (H x, P*), where the UT output is fully
   dependent on A2's prior: P*_d = P*, P*_i = 0 (paper: "P*_iE = 0 at any time");
   omega minimises det(P) (:func:`coopfg.fusion.sci_update`). At t = 0, Pd = 0, so the
   first update has omega -> 0, as the paper says.

Open question the toolkit measures rather than assumes: y* is built from A2's *whole*
prior, so treating Pi as independent of y* may still be optimistic; ``ut-ci`` (plain CI,
everything dependent) is the fully conservative variant.
"""

from __future__ import annotations

import numpy as np

from .decentralized import A2State, Broadcast, DecentralizedFilter
from .fusion import sci_update
from .models import H_POS
from .unscented import SigmaWeights, range_pseudo_measurement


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

    def range_update(self, state: A2State, msg: Broadcast) -> A2State:
        y, Py = ut_pseudo_measurement(state, msg, ut_weights(self.filter_config))
        zero_m = np.zeros_like(Py)
        if self.split:
            Pd, Pi = state.Pd, state.Pi
        else:
            Pd, Pi = state.P, np.zeros_like(state.P)
        fused = sci_update(
            state.x, Pd, Pi, y, Py, zero_m, H_POS, iterations=self.filter_config.omega_iterations
        )
        return A2State(fused.x, fused.P, fused.Pi)
