"""``ut-ci``: the UT pseudo-measurement fused by plain covariance intersection.

The same filter as ``ut-sci`` but with both estimates treated as fully dependent at every
fusion (Pd = P, Pi = 0, P*_d = P*) (DESIGN section 2). Julier & Uhlmann, "A non-divergent
estimation algorithm in the presence of unknown correlations", ACC 1997. CI is consistent
for any correlation only when each input is consistent on its own; the UT's y* reports a
covariance that ignores its reuse of A2's prior, so ``ut-ci`` can still be optimistic
(measured: position ANEES above 2 with the exact unicycle model, ``reports/consistency.md``).
"""

from __future__ import annotations

from coopfg.estimators.ut_sci import UTSCIFilter


class UTCIFilter(UTSCIFilter):
    name = "ut-ci"
    consistency_caveat = (
        "CI is only as safe as its inputs: the pseudo-measurement understates its dependence on"
        " the receiver's own prior"
    )
    summary = "UT range pseudo-measurement fused by plain covariance intersection"
    split = False
    kernel_rule = "ci"
