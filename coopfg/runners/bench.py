"""``coopfg bench``: throughput of every estimator, measured side by side in one process.

Machines here are shared and noisy, so what counts are the ratios within one run:
batched ``ut-sci`` against the per-run filterpy reference loop, the iSAM2 estimator against
a bare GTSAM loop over the same graphs, two local workers against one on the same sweep;
for teams, the decentralized filters' cost per agent-range-update against the pair's, and
team iSAM2 (8 agents, all-to-all) against a bare GTSAM loop; on a recording, iSAM2's time
per epoch in the second half against the first (constant cost: ratio 1), beside a bare
GTSAM chain of as many poses.
"""

from __future__ import annotations

import os
import platform
import time

import gtsam
import numpy as np

from coopfg.config import FilterConfig
from coopfg.estimators.base import make_estimator
from coopfg.estimators.reference import ut_sci_reference
from coopfg.runners.montecarlo import run_monte_carlo
from coopfg.runners.paper import pool_config
from coopfg.simulation.scenario import generate

BATCHED = (
    "ut-sci",
    "ut-sci-radial",
    "ut-ci",
    "naive-ut-kf",
    "naive-ekf",
    "central-ekf",
    "a2-only",
)


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def bench_batched(runs: int, epochs: int, motion: str = "cv") -> dict:
    """Steps/s of every batched estimator with the motion model ``motion``."""
    sc = generate(pool_config(epochs=epochs), 0, range(runs))
    out = {}
    for name in BATCHED:
        est = make_estimator(name, FilterConfig(motion=motion))
        est.estimate(sc.subset([0]))  # warm up: load the compiled kernel before timing
        _, dt = _timed(est.estimate, sc)
        out[name] = {
            "steps_per_s": runs * epochs / dt,
            "runs": runs,
            "epochs": epochs,
            "seconds": dt,
        }
    return out


def bench_reference(runs: int, epochs: int) -> dict:
    sc = generate(pool_config(epochs=epochs), 0, range(runs))
    t0 = time.perf_counter()
    for r in range(runs):
        ut_sci_reference(sc, r)
    dt = time.perf_counter() - t0
    return {
        "filterpy_loop_ut_sci": {"steps_per_s": runs * epochs / dt, "runs": runs, "epochs": epochs}
    }


def bench_isam2(runs: int, epochs: int, repeats: int = 3) -> dict:
    """The estimator (graph building, updates, causal marginals) against bare GTSAM loops
    over the same factors and initial values, prebuilt: updates and the newest A2 estimate
    only, and the same plus the per-epoch marginal the estimator needs for NEES. Each is
    timed ``repeats`` times per run, interleaved, and the fastest kept (noise only adds)."""
    from coopfg.baselines.isam2 import ISAM2Settings, solve_run

    sc = generate(pool_config(epochs=epochs), 0, range(runs))
    settings = ISAM2Settings()
    best = {"estimator": 0.0, "bare": 0.0, "bare_marginals": 0.0}

    def bare(graphs, with_marginals: bool) -> None:
        bare_isam2_loop(graphs, settings, with_marginals)

    for r in range(runs):
        graphs = isam2_epoch_graphs(sc, r, settings)
        times = {n: [] for n in best}
        for _ in range(repeats):
            times["estimator"].append(_timed(solve_run, sc, r, settings, False, False)[1])
            times["bare"].append(_timed(bare, graphs, False)[1])
            times["bare_marginals"].append(_timed(bare, graphs, True)[1])
        for n in best:
            best[n] += min(times[n])
    return {
        "runs_per_s": runs / best["estimator"],
        "bare_gtsam_loop_runs_per_s": runs / best["bare"],
        "bare_gtsam_loop_with_marginals_runs_per_s": runs / best["bare_marginals"],
        "estimator_over_bare": best["estimator"] / best["bare"],
        "estimator_over_bare_with_marginals": best["estimator"] / best["bare_marginals"],
        "runs": runs,
        "epochs": epochs,
        "repeats": repeats,
    }


def isam2_epoch_graphs(sc, r: int, settings) -> list:
    """Run ``r``'s per-epoch (factors, initial values), exactly as the estimator adds them
    (its own initial guesses), prebuilt for the bare loop."""
    from coopfg.baselines.isam2 import RunGraph, key, solve_run

    _, used, _ = solve_run(sc, r, settings, want_smoothed=False)
    g = RunGraph(sc, r, settings)

    def guess(k: int, v=used.initial) -> dict[int, np.ndarray]:
        return {
            a: np.concatenate([v.atPoint2(key(p, k)), v.atPoint2(key(q, k))])
            for a, (p, q) in ((1, ("a", "b")), (2, ("c", "d")))
        }

    return [g.epoch(k, guess(k)) for k in range(sc.epochs + 1)]


def bare_isam2_loop(graphs: list, settings, with_marginals: bool) -> np.ndarray:
    """Plain GTSAM: one ``ISAM2.update`` per epoch, then A2's newest position and velocity
    (and, ``with_marginals``, their joint marginal covariance). Returns the (K+1, 4)
    estimates, so that a test can check it does the estimator's work."""
    from coopfg.baselines.isam2 import key

    isam = gtsam.ISAM2(settings.params())
    out = np.empty((len(graphs), 4))
    for k, (graph, values) in enumerate(graphs):
        isam.update(graph, values)
        out[k, :2] = isam.calculateEstimatePoint2(key("c", k))
        out[k, 2:] = isam.calculateEstimatePoint2(key("d", k))
        if with_marginals:
            isam.jointMarginalCovariance([key("c", k), key("d", k)])
    return out


def bare_chain_epoch_seconds(epochs: int, fix_every: int = 50) -> np.ndarray:
    """GTSAM alone: one ISAM2.update per epoch on a Pose2 odometry chain with a position fix
    every ``fix_every`` epochs (the partial relinearization check), and the newest pose read
    back; each epoch's seconds. Whatever grows here is GTSAM's own per-update cost."""
    p = gtsam.ISAM2Params()
    p.setRelinearizeThreshold(0.01)
    p.relinearizeSkip = 1
    p.enablePartialRelinearizationCheck = True
    isam = gtsam.ISAM2(p)
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1, 0.1, 0.05]))
    fix_noise = gtsam.noiseModel.Isotropic.Sigma(2, 0.5)
    out = np.empty(epochs)
    for k in range(epochs):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if k == 0:
            graph.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), noise))
        else:
            graph.add(gtsam.BetweenFactorPose2(k - 1, k, gtsam.Pose2(1.0, 0.0, 0.01), noise))
        if k and k % fix_every == 0:
            graph.add(gtsam.PoseTranslationPrior2D(k, gtsam.Point2(0.99 * k, 3.0), fix_noise))
        values.insert(k, gtsam.Pose2(float(k), 0.0, 0.0))
        t0 = time.perf_counter()
        isam.update(graph, values)
        isam.calculateEstimatePose2(k)
        out[k] = time.perf_counter() - t0
    return out


def _halves(seconds: np.ndarray) -> dict:
    h = seconds.size // 2
    first, second = float(seconds[1:h].mean()), float(seconds[h:].mean())
    return {"first_half_ms_per_epoch": 1e3 * first, "second_half_ms_per_epoch": 1e3 * second,
            "second_over_first": second / first}  # fmt: skip


def bench_isam2_recording(duration: float | None) -> dict:
    """Causal iSAM2's cost per epoch on a recording (Plaza1, in the gtsam wheel: the robot
    and its busiest beacon, the unicycle model, measured sensor models, the outlier gate):
    the second half's time per epoch over the first half's, with the recording default
    (partial relinearization check) and the full check, and a bare GTSAM chain of as many
    poses (GTSAM's own growth, the floor of what the estimator can reach)."""
    import warnings

    from coopfg.baselines.isam2 import ISAM2Settings, solve_run
    from coopfg.datasets.calibration import calibrate
    from coopfg.datasets.plaza import load_plaza
    from coopfg.datasets.scenario import RECORDING_RANGE_GATE, FixPlan, recorded_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_plaza("Plaza1")
    plan = FixPlan(sensors=calibrate(rec, ["beacon0", "robot"]))
    sc = recorded_scenario(rec, "beacon0", "robot", 1, 0, plan, duration=duration)
    out = {"recording": rec.name, "epochs": sc.epochs, "window_s": float(sc.t[-1] - sc.t[0])}
    for check, partial in (("partial", True), ("full", False)):
        s = ISAM2Settings(motion="unicycle", range_gate=RECORDING_RANGE_GATE,
                          partial_relinearization_check=partial)  # fmt: skip
        _, g, _ = solve_run(sc, 0, s, want_smoothed=False, keep_history=False)
        seconds = g.epoch_seconds
        out[f"{check}_relinearization_check"] = {**_halves(seconds),
                                                 "seconds": float(seconds.sum())}  # fmt: skip
    out["bare_gtsam_chain"] = _halves(bare_chain_epoch_seconds(2 * (sc.epochs + 1)))
    return out


def _team(agents: int, epochs: int, runs: int):
    from coopfg.config import ScenarioConfig
    from coopfg.simulation.team import generate_team, team_from_options

    cfg = ScenarioConfig(epochs=epochs, truth_motion="cv", range_std=2.0)
    return generate_team(team_from_options(cfg, agents, 1, "all", True), cfg, 0, range(runs))


def bench_team_filters(runs: int, epochs: int, agents: int = 4) -> dict:
    """Seconds per agent-range-update of the decentralized team filters with their default
    engine (compiled for ut-sci and ut-ci; a team of ``agents``, one anchor, mutual
    all-to-all ranging) against the pair's per update, on the pair's numpy path and on its
    default engine (the compiled kernel where there is one)."""
    from coopfg.estimators.team import make_team_estimator

    team = _team(agents, epochs, runs)
    pair = generate(pool_config(epochs=epochs), 0, range(runs))
    pair_updates = int((pair.usable_ranges() & ~pair.usable_fix2()).sum())
    out = {"agents": agents, "runs": runs, "epochs": epochs}
    for name in ("ut-sci", "ut-ci", "naive-ekf"):
        te = make_team_estimator(name, FilterConfig())
        te.estimate(team.subset([0]))  # compiled (or loaded from numba's cache) before timing
        est, dt = _timed(te.estimate, team)
        per_team = dt / int(est.nis_count.sum())
        row = {"team_us_per_update": 1e6 * per_team}
        for engine in ("numpy", "auto"):
            pe = make_estimator(name, FilterConfig(engine=engine))
            pe.estimate(pair.subset([0]))
            _, dp = _timed(pe.estimate, pair)
            row[f"pair_{engine}_us_per_update"] = 1e6 * dp / pair_updates
            row[f"team_over_pair_{engine}"] = per_team / (dp / pair_updates)
        out[name] = row
    return out


def bench_team_isam2(runs: int, epochs: int, agents: int = 8, repeats: int = 2) -> dict:
    """Team iSAM2 (graph building, updates, every agent's newest state and marginal) against
    a bare GTSAM loop over the same prebuilt graphs doing the same updates, newest states and
    marginals; fastest of ``repeats`` per run."""
    from coopfg.baselines.isam2 import ISAM2Settings
    from coopfg.baselines.team_isam2 import TeamRunGraph, solve_team_run

    team = _team(agents, epochs, runs)
    settings = ISAM2Settings()
    best = {"estimator": 0.0, "bare": 0.0}
    for r in range(runs):
        _, used, _ = solve_team_run(team, r, settings, want_smoothed=False, keep_history=True)
        g = TeamRunGraph(team, r, settings)
        m = g.model
        graphs = [g.epoch(k, [m.state(used.initial, a, k) for a in range(agents)])
                  for k in range(epochs + 1)]  # fmt: skip

        def bare(graphs=graphs, m=m):
            isam = gtsam.ISAM2(settings.params(team=True))
            for k, (graph, values) in enumerate(graphs):
                # the estimator's updates per epoch: more while one relinearizes anything
                result, n = isam.update(graph, values), 1
                while n < settings.team_iterations and result.getVariablesRelinearized() > 0:
                    result, n = isam.update(), n + 1
                for a in range(agents):
                    m.covariance(isam, a, k, m.newest(isam, a, k))

        times = {n: [] for n in best}
        for _ in range(repeats):
            times["estimator"].append(_timed(solve_team_run, team, r, settings, False)[1])
            times["bare"].append(_timed(bare)[1])
        for n in best:
            best[n] += min(times[n])
    return {"agents": agents, "runs": runs, "epochs": epochs, "repeats": repeats,
            "estimator_s_per_run": best["estimator"] / runs,
            "bare_gtsam_loop_s_per_run": best["bare"] / runs,
            "estimator_over_bare": best["estimator"] / best["bare"]}  # fmt: skip


def bench_workers(runs: int, epochs: int, chunk: int) -> dict:
    """The same sweep (ut-sci on the pool) on one and on two local worker processes."""
    cfg = pool_config(epochs=epochs)
    out = {}
    for workers in (1, 2):
        _, dt = _timed(
            lambda w=workers: run_monte_carlo(
                cfg,
                FilterConfig(),
                ["ut-sci"],
                runs,
                chunk_size=chunk,
                workers=w,
                progress=False,
                pcrlb=False,
            )
        )
        out[f"workers_{workers}_s"] = dt
    out["speedup_2_over_1"] = out["workers_1_s"] / out["workers_2_s"]
    out.update(runs=runs, epochs=epochs, chunk_size=chunk)
    return out


def machine() -> dict:
    """The machine and the software that made the figures (versions, git commit)."""
    from coopfg.tools.provenance import git_commit, package_versions

    return {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "processor": platform.processor(),
        "python": platform.python_version(),
        "versions": package_versions(),
        "git_commit": git_commit(),
    }


def run_bench(quick: bool = False) -> dict:
    scale = 4 if quick else 1
    batched = bench_batched(1000 // scale, 400)
    unicycle = bench_batched(250 // scale, 400, motion="unicycle")
    reference = bench_reference(max(1, 4 // scale), 400)
    isam2 = bench_isam2(max(1, 4 // scale), 400)
    teams = {
        "decentralized": bench_team_filters(200 // scale, 400),
        "isam2_8_agents": bench_team_isam2(max(1, 2 // scale), 400 // scale),
    }
    recording = bench_isam2_recording(None if scale == 1 else 600.0)
    # big enough that process start-up (imports, loading the compiled kernel) is amortised
    workers = bench_workers(8000 // scale, 400, 1000 // scale)
    ref = reference["filterpy_loop_ut_sci"]["steps_per_s"]
    ratios = {
        "ut_sci_over_filterpy_loop": batched["ut-sci"]["steps_per_s"] / ref,
        "ut_sci_unicycle_over_cv": unicycle["ut-sci"]["steps_per_s"]
        / batched["ut-sci"]["steps_per_s"],
        "isam2_recording_second_over_first_half_per_epoch": recording[
            "partial_relinearization_check"]["second_over_first"],
        "pool_40000x400_ut_sci_seconds_estimate": 40000
        * 400
        / batched["ut-sci"]["steps_per_s"]
        / workers["speedup_2_over_1"],
    }
    return {
        "estimators": batched,
        "estimators_unicycle": unicycle,
        "reference": reference,
        "isam2": isam2,
        "isam2_recording": recording,
        "teams": teams,
        "sweep": workers,
        "ratios": ratios,
        "machine": machine(),
    }
