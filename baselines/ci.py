"""``ut-ci``: the UT pseudo-measurement fused by plain covariance intersection.

The same filter as ``ut-sci`` but with both estimates treated as fully dependent at every
fusion (Pd = P, Pi = 0, P*_d = P*): the fully conservative variant (DESIGN section 2).
Julier & Uhlmann, "A non-divergent estimation algorithm in the presence of unknown
correlations", ACC 1997.
"""

from __future__ import annotations

from coopfg.ut_sci import UTSCIFilter


class UTCIFilter(UTSCIFilter):
    name = "ut-ci"
    summary = "UT range pseudo-measurement fused by plain covariance intersection"
    split = False
