"""coopfg bench's pieces on tiny inputs: the JSON it reports has every figure, all positive.
(Speed itself is measured by ``coopfg bench``, never asserted in a test.)"""

from coopfg import bench


def test_bench_pieces_report_positive_throughputs():
    batched = bench.bench_batched(8, 20)
    assert set(batched) == set(bench.BATCHED)
    unicycle = bench.bench_batched(4, 20, motion="unicycle")
    assert set(unicycle) == set(bench.BATCHED)
    assert all(v["steps_per_s"] > 0 for v in unicycle.values())
    assert all(v["steps_per_s"] > 0 for v in batched.values())
    ref = bench.bench_reference(1, 20)["filterpy_loop_ut_sci"]
    assert ref["steps_per_s"] > 0
    isam2 = bench.bench_isam2(1, 20)
    for k in ("runs_per_s", "bare_gtsam_loop_runs_per_s", "estimator_over_bare"):
        assert isam2[k] > 0
    sweep = bench.bench_workers(8, 20, 4)
    assert sweep["speedup_2_over_1"] > 0
    assert bench.machine()["cpus"] >= 1
