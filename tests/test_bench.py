"""coopfg bench's pieces on tiny inputs: every ratio compares like with like. (Speed itself
is measured by ``coopfg bench``, never asserted in a test.)"""

import numpy as np
from coopfg.baselines.isam2 import ISAM2Settings

from coopfg.estimators.base import available_estimators, make_estimator
from coopfg.estimators.reference import ut_sci_reference
from coopfg.runners import bench
from coopfg.runners.paper import pool_config
from coopfg.simulation.scenario import generate


def test_bench_times_every_batched_estimator():
    centralized = {"isam2", "isam2-smoother", "isam2-matched"}
    assert set(bench.BATCHED) == set(available_estimators()) - centralized
    batched = bench.bench_batched(4, 20, motion="unicycle")
    assert set(batched) == set(bench.BATCHED)
    assert all(v["runs"] == 4 and v["epochs"] == 20 for v in batched.values())


def test_bare_gtsam_loop_does_the_estimators_work():
    # the estimator-over-bare ratio means something only if both compute the same estimates
    sc = generate(pool_config(epochs=30), 0, range(2))
    est = make_estimator("isam2").estimate(sc)
    for r in range(sc.runs):
        graphs = bench.isam2_epoch_graphs(sc, r, ISAM2Settings())
        for marginals in (False, True):
            x = bench.bare_isam2_loop(graphs, ISAM2Settings(), marginals)
            np.testing.assert_allclose(x, est.x[r], rtol=0, atol=1e-9)


def test_reference_loop_in_bench_is_the_tested_reference():
    # bench times ut_sci_reference on the pool; it must agree with the batched filter there
    sc = generate(pool_config(epochs=60), 0, range(2))
    est = make_estimator("ut-sci").estimate(sc)
    for r in range(sc.runs):
        xs, _ = ut_sci_reference(sc, r)
        np.testing.assert_allclose(est.x[r], xs, rtol=0, atol=1e-5)
    assert bench.bench_reference(1, 20)["filterpy_loop_ut_sci"]["epochs"] == 20
