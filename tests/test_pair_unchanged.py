"""The pair stays exact (issue #9, item 2): ``coopfg compare`` on the paper's pair gives,
bit for bit, the ``summary.csv`` and ``runs.csv`` that were committed under
``tests/data/pair_before_teams/`` *before* teams were added (6 runs x 60 epochs of the
default scenario, the randomized pool, CV-model truth and the unicycle model, every
estimator). The files were written by the code of commit 3e33da6; only verdicts were
rewritten since: naive-ut-kf's by the sign test of ``nees_test``, and three that 6 runs
could not decide (a wide interval, a sign test without power on that side) by "not enough
runs" (the commits say so).

Bit for bit until the compiled engine took over every decentralized filter on both motion
models (issue #12): its sums run in another order than numpy's, so ``naive-ekf``,
``naive-ut-kf`` and, with the unicycle model, ``ut-sci``, ``ut-ci`` and ``a2-only`` moved by
up to 6.3e-13 relative (measured), and the kernels' distances as numpy's norm sums them
(instead of math.hypot) moved every summary and run figure by at most 1e-13 relative
(measured against 4a80de4). Numbers are now compared to 1e-9 relative, every text
field (estimator, verdict, path) exactly; the engine itself is tested equal to the numpy
path in ``tests/test_kernels.py``. Then ``isam2-smoother`` came to finish the causal pass's
graph with Gauss-Newton steps from iSAM2's estimate instead of Levenberg-Marquardt first
(issue #12): its RMSE moved by up to 1.8e-9 relative (unicycle case) between two solutions
whose graph errors agree to 1e-12 relative (measured: the optimum is that flat), so its
rows are compared to 1e-7; the Newton steps that followed (``baselines/isam2_smoother.py``)
stay within that. Causal iSAM2 (``isam2``, ``isam2-matched``) too: on another host (the
same package versions as the committed reports: gtsam 4.3.0, numpy 2.4.6, scipy 1.17.1,
numba 0.68.1; there the main job's files moved by 1.2e-15 relative at most) the unicycle
case's graph estimators moved, at the code of 59615f0 (whose CI had passed) as at its
successors: ``isam2-matched``'s RMSE by 1.6e-9 relative, a run's median error by
6.0e-7, the ratios to ``isam2`` (``rmse_vs_isam2*``) by up to 3.7e-9, while every other
figure stayed within 1e-9. iSAM2 relinearizes a variable whose delta crosses a threshold,
so a last-bit change upstream can flip one such decision. The graph estimators' rows are
compared to 1e-6, the ratios to isam2 to 1e-7. The ``pcrlb`` and ``pcrlb-smoother`` rows of
the CV-truth case were rewritten by the code of issue #28 (Tichavsky's bound: the range
information's expectation over the truth inside the recursion, here the mean over the 6
runs; pooled RMSE 6.413 -> 4.530 m causal, 3.231 -> 2.526 m smoothing), every other row as
it was.

What the estimators compute is pinned; how it is judged is not: since issue #28 the ANEES
intervals are skew-corrected and ``consistent`` needs an interval inside a band around 2,
so the ANEES intervals and the verdicts (:data:`JUDGED`) are tested where the rule is
(``tests/test_metrics.py``, ``tests/test_recording_inference.py``), and summary.csv may
carry more columns than it did, and rows of estimators added since; every column it had
stays, every other figure as pinned.

``ut-sci-radial``'s rows alone were rewritten by the split of issue #28
(:mod:`coopfg.estimators.split_schedule`): its independent part of A1's broadcast is now what A1
gained since A2 last fused one, no longer all of P1, whose earlier parts A2's prior holds
(the old rule is optimistic where A1's fixes are sparse, ``tests/test_team_split.py``).
Its figures moved by up to 5.4% relative (an ANEES interval's end; a run's ANEES by 5.2%,
the RMSE means by 0.2% at most), and
the default case's 6-run verdict from 'consistent' to 'not enough runs' (ANEES 2.000 ->
1.993); every other row is as before, within the tolerances above."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from coopfg.cli import main

BEFORE = Path(__file__).parent / "data" / "pair_before_teams"
#: summary.csv columns that the consistency rule, not the estimators, decides (issue #28)
JUDGED = {"anees_pos_ci_lo", "anees_pos_ci_hi", "anees_full_ci_lo", "anees_full_ci_hi",
          "verdict", "consistent", "verdict_full"}  # fmt: skip
CASES = {
    "default": [],
    "pool": ["--path", "random", "--noise-levels", "pool"],
    "cvtruth": ["--truth-motion", "cv"],
    "unicycle": ["--motion", "unicycle"],
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_pair_reproduces_the_files_committed_before_teams(case, tmp_path):
    out = tmp_path / case
    argv = ["compare", "--runs", "6", "--epochs", "60", "--workers", "1", *CASES[case]]
    assert main([*argv, "--out", str(out)]) in (0, None)
    for name in ("summary.csv", "runs.csv"):
        now, before = pd.read_csv(out / name), pd.read_csv(BEFORE / case / name)
        # estimators added since (central-ekf-matched) are not pinned here
        now = now[now["estimator"].isin(set(before["estimator"]))].reset_index(drop=True)
        kept = [c for c in now.columns if c in set(before.columns)]
        assert kept == list(before.columns) and len(now) == len(before), name
        before = before.drop(columns=[c for c in JUDGED if c in before])
        numbers = before.select_dtypes("number").columns
        graph = before["estimator"].isin(["isam2", "isam2-smoother", "isam2-matched"]).to_numpy()
        for col in before.columns:
            if col in numbers:
                relative_to_isam2 = col.startswith("rmse_vs_isam2")
                for rows, rtol in ((~graph, 1e-7 if relative_to_isam2 else 1e-9),
                                   (graph, 1e-6)):  # fmt: skip
                    np.testing.assert_allclose(now[col][rows], before[col][rows], rtol=rtol,
                                               atol=0, err_msg=f"{name}: {col}")  # fmt: skip
            else:
                assert now[col].fillna("").astype(str).tolist() == \
                    before[col].fillna("").astype(str).tolist(), f"{name}: {col}"
