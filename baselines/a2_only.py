"""``a2-only``: A2's Kalman filter with its own sporadic fixes, no cooperation.

The floor every cooperative estimator has to beat.
"""

from __future__ import annotations

from coopfg.estimators.decentralized import DecentralizedFilter


class A2OnlyFilter(DecentralizedFilter):
    name = "a2-only"
    summary = "A2's own Kalman filter, fixes only, no ranges"
    uses_ranges = False
