"""``dci``: the range fused by covariance intersection with fixed weights, each agent
keeping only its own state (the fully distributed, CI-based update of Zhu, Yang, Ren &
Huang).

P. Zhu, Y. Yang, W. Ren, G. Huang, "Cooperative visual-inertial odometry", ICRA 2021
(its distributed CI update, eqs. (27)-(29), weights of section 5). There the relative
measurement is a feature both robots see; here it is the range, and the partner's
broadcast takes the neighbour's place.

Agent i, prior (x_i, P_i), fuses the range r = ||p_i - p_j|| + v (variance R) with j's
broadcast (p_j, P_j,pos), linearised at the prediction (u from p_j to p_i, H_i = [u', 0],
H_j = -u'). The CI bound of the unknown joint covariance, blkdiag(P_i / w_i, P_j / w_j)
with w_i + w_j = 1, in one Kalman update:

    S    = H_i P_i H_i' / w_i + H_j P_j H_j' / w_j + R
    K    = (P_i / w_i) H_i' S^-1
    x_i <- x_i + K (r - ||p_i - p_j||)
    P_i <- P_i / w_i - K S K'            (Joseph form: (I - K H_i)(P_i / w_i)(I - K H_i)'
                                          + K (H_j P_j H_j' / w_j + R) K')

Fixed weights w_i = 0.99, w_j = 0.01 (the paper's section 5, as its peers' code has it;
:attr:`DCIFilter.own_weight`). With the weight 0.01 the partner's uncertainty enters S a
hundred times over: a range helps where the partner is far better localized than the
receiver along the line of sight (an anchor), hardly otherwise.

A choice where the sources disagree: one peer's code builds S without the receiver's term
H_i P_i H_i' / w_i (reading the paper's eq. (29) so). Then the update is no Kalman update
of any covariance and P_i can lose positive definiteness (a helper's check: -8.3 on a
diagonal); with the term it is the Kalman update of the CI-bounded joint prior, consistent
whatever the correlation (tested, and :func:`dci_update` against that joint update).

Messages: the broadcast's position and covariance (5 numbers).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from coopfg.estimators.decentralized import AgentState, Broadcast, DecentralizedFilter
from coopfg.estimators.fusion import joseph
from coopfg.estimators.ranging import range_and_direction


def dci_update(x, P, p1, P1, r, var_r, w):
    """The fixed-weight CI range update of the module docstring, batched: x (B, n), P
    (B, n, n) the receiver's prior, p1 (B, 2), P1 (B, 2, 2) the partner's broadcast, r, var_r
    (B,), w the receiver's weight (the partner's 1 - w). Returns the updated (x, P)."""
    d, u = range_and_direction(p1, x[:, :2])
    H = np.zeros((x.shape[0], 1, x.shape[-1]))
    H[:, 0, :2] = u
    Pa = P / w
    noise = np.einsum("bi,bij,bj->b", u, P1, u) / (1.0 - w) + var_r  # H_j P_j H_j' / w_j + R
    PHt = Pa @ np.swapaxes(H, -1, -2)
    S = (H @ PHt)[:, 0, 0] + noise
    K = PHt / S[:, None, None]
    return x + K[:, :, 0] * (r - d)[:, None], joseph(Pa, K, H, noise[:, None, None])


class DCIFilter(DecentralizedFilter):
    name = "dci"
    summary = "range fused by covariance intersection with fixed weights (0.99 own)"
    consistency_caveat = None  # a CI bound: consistent whatever the correlation
    #: the receiver's CI weight w_i (the partner's is 1 - w_i)
    own_weight = 0.99
    kernel_rule = "dci"  # the compiled form: kernels._dci_range_update (tested equal)

    def __init__(self, filter_config=None):
        super().__init__(filter_config)
        if not 0.0 < self.own_weight < 1.0:  # once, not on every range
            raise ValueError(f"{self.name}: own_weight must lie strictly between 0 and 1 "
                             f"(got {self.own_weight!r})")

    def kernel_weight(self) -> float:
        return self.own_weight

    def range_update(self, state: AgentState, msg: Broadcast) -> AgentState:
        x, P = dci_update(state.x, state.P, msg.p1, msg.P1, msg.r, msg.var_r, self.own_weight)
        return dataclasses.replace(state, x=x, P=P)
