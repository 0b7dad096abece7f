"""``solo`` (the pair's ``a2-only``): each agent's Kalman filter with its own fixes (and
odometry), no cooperation.

The floor every cooperative estimator has to beat. On the pair it is A2 alone, the paper's
``a2-only`` (:data:`coopfg.estimators.registry.PAIR_NAMES`).
"""

from __future__ import annotations

from coopfg.estimators.decentralized import DecentralizedFilter


class SoloFilter(DecentralizedFilter):
    name = "solo"
    summary = "each agent's own Kalman filter: its fixes (and odometry) only, no ranges"
    uses_ranges = False
