"""``ut-ici``: the UT pseudo-measurement fused by inverse covariance intersection in place of
split CI.

The pseudo-measurement (y*, P*) of ``ut-sci``
(:func:`coopfg.estimators.ut_sci.ut_pseudo_measurement`: the partner's broadcast, the range
and the receiver's own prior, through the unscented transform) fused with the
receiver's prior (x, P) by ICI
(:func:`coopfg.estimators.fusion.ici_update`; Noack, Sijs, Reinhardt & Hanebeck,
"Decentralized data fusion with inverse covariance intersection", Automatica 79, 2017):

    Gamma = w P_pos + (1 - w) P*,    P+^-1 = P^-1 + H' (P*^-1 - Gamma^-1) H,
    K = P+ H' (P*^-1 - (1 - w) Gamma^-1),    x+ = x + K (y* - H x),

H the position map, w in [0, 1] minimising det P+ (nested grids,
:func:`coopfg.estimators.fusion.grid_omega`).

ICI is consistent where the unknown correlation of the two inputs comes from information
they share (common information), for every w, and tighter than CI. Choices where the
sources are silent: the paper states ICI for full states; the partial form above bounds
the common information in the observation's space as the full form does in the state's
(with H = I it is the paper's form: tested); the weight minimises the determinant, as
``ut-sci``'s and ``ut-ci``'s do (the ICI authors' own code minimises the trace).

What ICI does not cover: y* carries the receiver's own prior across the line of sight
through a projection (``ut-sci``'s docstring), which is not common information in ICI's
sense; a helper's check of that case found ICI optimistic by a third. So ``ut-ici`` does
not claim consistency (its caveat), and its verdicts say what it is.

Messages: the broadcast's position and covariance (5 numbers), as ``ut-ci``.
"""

from __future__ import annotations

import dataclasses

from coopfg.estimators.decentralized import AgentState, Broadcast, DecentralizedFilter
from coopfg.estimators.engine import ut_weights
from coopfg.estimators.fusion import ici_update
from coopfg.estimators.ut_sci import ut_pseudo_measurement
from coopfg.simulation.motion import position_map


class UTICIFilter(DecentralizedFilter):
    name = "ut-ici"
    summary = "UT range pseudo-measurement fused by inverse covariance intersection"
    consistency_caveat = (
        "ICI bounds common information; the pseudo-measurement carries the receiver's own "
        "prior through a projection, which it does not bound"
    )
    kernel_rule = "ici"  # the compiled form: kernels._ici_update (tested equal)

    def range_update(self, state: AgentState, msg: Broadcast) -> AgentState:
        y, Py = ut_pseudo_measurement(state, msg, ut_weights(self.filter_config))
        fused = ici_update(state.x, state.P, y, Py, position_map(state.x.shape[-1]))
        return dataclasses.replace(state, x=fused.x, P=fused.P)
