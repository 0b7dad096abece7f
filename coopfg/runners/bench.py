"""``coopfg bench``: throughput of every estimator, measured side by side in one process.

Machines here are shared and noisy, so what counts are the ratios within one run:
batched ``ut-sci`` against the per-run filterpy reference loop, the iSAM2 estimator against
a bare GTSAM loop over the same graphs, two local workers against one on the same sweep;
for teams, the decentralized filters' cost per agent-range-update against the pair's, and
team iSAM2 (8 agents, all-to-all) against a bare GTSAM loop; on a recording, iSAM2's time
per epoch in the second half against the first (constant cost: ratio 1), beside a bare
GTSAM chain of as many poses. ``targets`` puts each of issue #12's targets beside the figure
measured for it (:data:`TARGETS`), so that one run says which are met.
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import gtsam
import numpy as np

from coopfg.config import FilterConfig
from coopfg.estimators.reference import ut_sci_reference
from coopfg.estimators.registry import make_pair_estimator
from coopfg.runners.montecarlo import run_monte_carlo
from coopfg.runners.paper import pool_config
from coopfg.simulation.pair import generate

BATCHED = (
    "ut-sci",
    "ut-sci-radial",
    "ut-ci",
    "naive-ut-kf",
    "naive-ekf",
    "central-ekf",
    "central-ekf-matched",
    "a2-only",
    "ut-ici",
    "dci",
    "bda",
    "dmv",
    "gs-ci",
)


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def bench_batched(runs: int, epochs: int, motions=("cv", "unicycle"), repeats: int = 3) -> dict:
    """Steps/s of every batched estimator with each motion model of ``motions`` ({motion:
    {estimator: figures}}), and the peak memory numpy allocated while it ran (tracemalloc
    sees numpy's buffers). Each figure is the fastest of ``repeats`` full batches, the
    motion models' batches interleaved, so that their ratio is measured within one stretch
    of this shared machine (measured minutes apart, the unicycle came out at 0.59x the CV
    rate; interleaved, 1.41x)."""
    import tracemalloc

    sc = generate(pool_config(epochs=epochs), 0, range(runs))
    out: dict[str, dict] = {m: {} for m in motions}
    for name in BATCHED:
        ests = {m: make_pair_estimator(name, FilterConfig(motion=m)) for m in motions}
        for est in ests.values():
            est.estimate(sc.subset([0]))  # warm up: load the compiled kernel before timing
        best = dict.fromkeys(motions, float("inf"))
        for _ in range(repeats):
            for m, est in ests.items():
                best[m] = min(best[m], _timed(est.estimate, sc)[1])
        for m, est in ests.items():
            tracemalloc.start()
            est.estimate(sc)
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            out[m][name] = {
                "steps_per_s": runs * epochs / best[m],
                "runs": runs,
                "epochs": epochs,
                "seconds": best[m],
                "repeats": repeats,
                "peak_mib": peak / 2**20,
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


def bench_pf(runs: int, epochs: int, particles: int | None = None) -> dict:
    """``pf`` on the default pair, both motion models, its default particle count: steps
    (run-epochs) per second and particle-steps per second, its kernel loaded before it is
    timed (issue #31)."""
    from coopfg.config import ScenarioConfig
    from coopfg.estimators.registry import make_estimator

    sc = generate(ScenarioConfig(epochs=epochs), 0, range(runs))
    out = {}
    for motion in ("cv", "unicycle"):
        fc = FilterConfig(motion=motion) if particles is None else FilterConfig(
            motion=motion, pf_particles=particles)  # fmt: skip
        pf = make_estimator("pf", fc)
        pf.estimate(sc.subset([0]))  # the kernel loaded (a whole run: the same types)
        _, dt = _timed(pf.estimate, sc)
        out[motion] = {"steps_per_s": runs * epochs / dt, "particles": fc.pf_particles,
                       "particle_steps_per_s": runs * epochs * fc.pf_particles / dt,
                       "runs": runs, "epochs": epochs, "seconds": dt}  # fmt: skip
    return out


def bench_isam2(runs: int, epochs: int, repeats: int = 3) -> dict:
    """The estimator (graph building, updates, causal marginals) against bare GTSAM loops
    over the same factors and initial values, prebuilt: updates and the newest A2 estimate
    only, and the same plus the per-epoch marginal the estimator needs for NEES. Each is
    timed ``repeats`` times per run, interleaved, and the fastest kept (noise only adds)."""
    from coopfg.baselines.isam2 import ISAM2Settings, solve_pair_run

    sc = generate(pool_config(epochs=epochs), 0, range(runs))
    settings = ISAM2Settings()
    best = {"estimator": 0.0, "bare": 0.0, "bare_marginals": 0.0}

    def bare(graphs, with_marginals: bool) -> None:
        bare_isam2_loop(graphs, settings, with_marginals)

    for r in range(runs):
        graphs = isam2_epoch_graphs(sc, r, settings)
        times = {n: [] for n in best}
        for _ in range(repeats):
            times["estimator"].append(_timed(solve_pair_run, sc, r, settings, False, False)[1])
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
    from coopfg.baselines.isam2 import solve_pair_run
    from coopfg.baselines.isam2_graph import RunGraph

    _, used, _ = solve_pair_run(sc, r, settings, want_smoothed=False)
    g = RunGraph(sc, r, settings)
    m = g.model
    return [g.epoch(k, [m.state(used.initial, a, k) for a in (0, 1)])
            for k in range(sc.epochs + 1)]  # fmt: skip


def bare_isam2_loop(graphs: list, settings, with_marginals: bool) -> np.ndarray:
    """Plain GTSAM: one ``ISAM2.update`` per epoch, then A2's newest position and velocity
    (and, ``with_marginals``, their joint marginal covariance). Returns the (K+1, 4)
    estimates, so that a test can check it does the estimator's work."""
    from coopfg.baselines.isam2_graph import CVGraph

    isam = gtsam.ISAM2(settings.params(variables=CVGraph.variables))
    out = np.empty((len(graphs), 4))
    # A2's keys: agent 1 of the pair's team, x/v at index (K+1) + k (CVGraph.pos, .vel)
    x0, v0 = gtsam.symbol("x", len(graphs)), gtsam.symbol("v", len(graphs))
    for k, (graph, values) in enumerate(graphs):
        isam.update(graph, values)
        out[k, :2] = isam.calculateEstimatePoint2(x0 + k)
        out[k, 2:] = isam.calculateEstimatePoint2(v0 + k)
        if with_marginals:
            isam.jointMarginalCovariance([x0 + k, v0 + k])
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


def recording_isam2(**changes):
    """iSAM2's settings as ``coopfg dataset`` runs it (the unicycle model and
    :data:`~coopfg.datasets.scenario.RECORDING_FILTERS`), with ``changes``."""
    from dataclasses import replace

    from coopfg.baselines.isam2 import settings_from
    from coopfg.datasets.scenario import RECORDING_FILTERS

    return replace(settings_from(FilterConfig(motion="unicycle", **RECORDING_FILTERS)),
                   **changes)  # fmt: skip


def bench_isam2_recording(duration: float | None) -> dict:
    """Causal iSAM2's cost per epoch on a recording (Plaza1, in the gtsam wheel: the robot
    and its busiest beacon, the unicycle model, measured sensor models, every range in the graph):
    the second half's time per epoch over the first half's, with the partial relinearization
    check (the recording default) and the full check, then with the fix check and as
    ``coopfg dataset`` runs it, with the descent check too
    (:mod:`coopfg.baselines.isam2_restart`), and
    a bare GTSAM chain of as many poses (GTSAM's own growth, the floor of what the estimator
    can reach)."""
    import warnings

    from coopfg.baselines.isam2 import solve_pair_run
    from coopfg.datasets.calibration import calibrate
    from coopfg.datasets.plaza import load_plaza
    from coopfg.datasets.recorded_team import recorded_scenario
    from coopfg.datasets.scenario import FixPlan

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_plaza("Plaza1")
    plan = FixPlan(sensors=calibrate(rec, ["beacon0", "robot"]))
    sc = recorded_scenario(rec, "beacon0", "robot", 1, 0, plan, duration=duration)
    out = {"recording": rec.name, "epochs": sc.epochs, "window_s": float(sc.t[-1] - sc.t[0])}
    plain = {"restart_check": 0.0, "descent_check": 0.0}
    variants = (
        ("partial_relinearization_check", plain),
        ("full_relinearization_check", {**plain, "partial_relinearization_check": False}),
        # the fix check alone, then both checks, as coopfg dataset runs it
        ("with_fix_check", {"descent_check": 0.0}),
        ("with_fix_and_descent_checks", {}),
    )  # fmt: skip
    for name, changes in variants:
        s = recording_isam2(**changes)
        _, g, _ = solve_pair_run(sc, 0, s, want_smoothed=False, keep_history=False)
        seconds = g.epoch_seconds
        out[name] = {**_halves(seconds), "seconds": float(seconds.sum()), "restarts": g.restarts}
    out["bare_gtsam_chain"] = _halves(bare_chain_epoch_seconds(2 * (sc.epochs + 1)))
    # issue #31's target: the checks coopfg dataset runs, over iSAM2 without them
    out["checks_over_plain"] = (out["with_fix_and_descent_checks"]["seconds"]
                                / out["partial_relinearization_check"]["seconds"])  # fmt: skip
    return out


#: the events example the repository ships (absent from an installed wheel: then skipped)
EVENTS_EXAMPLE = Path(__file__).resolve().parents[2] / "tests" / "data" / "events_example"


def _recorded_cases(mrclam_root: Path | None, quick: bool) -> list[tuple[str, object]]:
    """(name, scenario) of the recordings whose check cost ``coopfg bench`` measures beside
    Plaza1: the events example (three robots and a post, 90 s) and, given MR.CLAM dataset
    7's folder, its hardest pair for the checks (4 -> 3, the whole recording; 300 s
    ``quick``) and its five robots as a team (the first 120 s). Sensor models measured on
    each recording, the pair's fixes and starts, one run."""
    import warnings

    from coopfg.datasets.calibration import align_headings, calibrate
    from coopfg.datasets.events import default_anchors, read_events
    from coopfg.datasets.mrclam import load_mrclam, load_mrclam_team
    from coopfg.datasets.recorded_team import recorded_scenario, recorded_team
    from coopfg.datasets.scenario import FixPlan

    def models(rec, agents):
        rec, _, _ = align_headings(rec, agents)
        return rec, FixPlan(sensors=calibrate(rec, agents))

    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if EVENTS_EXAMPLE.is_dir():
            rec = read_events(EVENTS_EXAMPLE)
            names = list(rec.tracks)
            rec, plan = models(rec, names)
            anchors = default_anchors(rec, names, FixPlan().a1_period)
            out.append(("events example", recorded_team(rec, names, anchors, 1, 0, plan)))
        if mrclam_root is not None:
            rec, plan = models(load_mrclam(mrclam_root, 4, 3), ["robot4", "robot3"])
            out.append(("MR.CLAM 4 -> 3", recorded_scenario(
                rec, "robot4", "robot3", 1, 0, plan, duration=300.0 if quick else None)))
            rec = load_mrclam_team(mrclam_root)
            names = list(rec.tracks)
            rec, plan = models(rec, names)
            out.append(("MR.CLAM five robots, 120 s",
                        recorded_team(rec, names, names[:1], 1, 0, plan, duration=120.0)))
    return out  # fmt: skip


def bench_isam2_checks(mrclam_root: Path | None, quick: bool = False) -> dict:
    """Issue #31's check cost on each recording of :func:`_recorded_cases`: causal iSAM2 as
    ``coopfg dataset`` runs it (the fix and descent checks) over the same without them, in
    seconds of iSAM2's epochs, with each pass's restarts."""
    from coopfg.baselines.isam2 import solve_pair_run, solve_run

    out = {}
    for name, sc in _recorded_cases(mrclam_root, quick):
        row = {"epochs": sc.epochs, "agents": sc.agents}
        for label, s in (("plain", recording_isam2(restart_check=0.0, descent_check=0.0)),
                         ("checks", recording_isam2())):  # fmt: skip
            solve = solve_pair_run if sc.pair else solve_run
            _, g, _ = solve(sc, 0, s, want_smoothed=False, keep_history=False)
            row[label] = {"seconds": float(g.epoch_seconds.sum()), "restarts": g.restarts}
        row["checks_over_plain"] = row["checks"]["seconds"] / row["plain"]["seconds"]
        out[name] = row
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
    from coopfg.estimators.registry import make_estimator

    team = _team(agents, epochs, runs)
    pair = generate(pool_config(epochs=epochs), 0, range(runs))
    pair_updates = int((pair.usable_ranges()[:, 0] & ~pair.usable_fix()[:, 1]).sum())
    out = {"agents": agents, "runs": runs, "epochs": epochs}
    for name in ("ut-sci", "ut-ci", "naive-ekf"):
        te = make_estimator(name, FilterConfig())
        te.estimate(team.subset([0]))  # compiled (or loaded from numba's cache) before timing
        est, dt = _timed(te.estimate, team)
        per_team = dt / int(est.nis_count.sum())
        row = {"team_us_per_update": 1e6 * per_team}
        for engine in ("numpy", "auto"):
            pe = make_pair_estimator(name, FilterConfig(engine=engine))
            pe.estimate(pair.subset([0]))
            _, dp = _timed(pe.estimate, pair)
            row[f"pair_{engine}_us_per_update"] = 1e6 * dp / pair_updates
            row[f"team_over_pair_{engine}"] = per_team / (dp / pair_updates)
        out[name] = row
    return out


def bench_team_curve(epochs: int, updates: int = 400_000,
                     sizes: tuple[int, ...] = (2, 4, 8, 16), repeats: int = 3) -> dict:  # fmt: skip
    """Issue #12 target 2: a decentralized filter's seconds per agent-range-update on teams of
    2 to 16 agents (one anchor, mutual all-to-all ranging: N (N - 1) updates an epoch)
    against the pair's seconds per step, both on the default engine; runs chosen so that
    every size does about ``updates`` updates. For each size the pair and the team are
    timed in turn, ``repeats`` times, and the fastest of each kept, so that each ratio is
    measured within one stretch of this shared machine."""
    from coopfg.estimators.registry import make_estimator

    pair_runs = max(2, updates // epochs)
    pair = generate(pool_config(epochs=epochs), 0, range(pair_runs))
    out = {"epochs": epochs, "sizes": list(sizes), "repeats": repeats}
    for name in ("ut-sci", "naive-ekf"):
        pe = make_pair_estimator(name, FilterConfig())
        pe.estimate(pair.subset([0]))
        row = {"pair_us_per_step": [], "team_us_per_update": [], "team_over_pair": [],
               "runs": [], "updates": []}  # fmt: skip
        for n in sizes:
            runs = max(2, updates // (epochs * n * (n - 1)))
            team = _team(n, epochs, runs)
            te = make_estimator(name, FilterConfig())
            te.estimate(team.subset([0]))
            dp = dt = float("inf")
            for _ in range(repeats):
                dp = min(dp, _timed(pe.estimate, pair)[1])
                est, t = _timed(te.estimate, team)
                dt = min(dt, t)
            per_step = dp / (pair_runs * epochs)
            done = int(est.nis_count.sum())
            per_update = dt / max(1, done)
            row["runs"].append(runs)
            row["updates"].append(done)
            row["pair_us_per_step"].append(1e6 * per_step)
            row["team_us_per_update"].append(1e6 * per_update)
            row["team_over_pair"].append(per_update / per_step)
        out[name] = row
    return out


def bench_algorithms(epochs: int, runs: int = 20,
                     sizes: tuple[int, ...] = (2, 4, 8, 16), repeats: int = 2) -> dict:  # fmt: skip
    """What every decentralized estimator costs to run, on ring teams of 2 to 16 agents
    (one anchor, mutual ranges, CV truth; the same ``runs`` batched at every size, so that
    numpy's per-call overhead is shared alike): compute per agent-update (one agent's
    epoch: its prediction, its fix, its fusions) and per fused range, on the default engine
    (the fastest of ``repeats``), and the numbers its messages carried per agent and epoch
    (``Estimates.sent``)."""
    from coopfg.estimators.registry import DECENTRALIZED, make_estimator

    out: dict = {"epochs": epochs, "runs": runs, "sizes": list(sizes), "topology": "ring",
                 "repeats": repeats}  # fmt: skip
    from coopfg.config import ScenarioConfig
    from coopfg.simulation.team import generate_team, team_from_options

    cfg = ScenarioConfig(epochs=epochs, truth_motion="cv", range_std=2.0)
    teams = {}
    for n in sizes:
        spec = team_from_options(cfg, n, 1, "ring" if n > 2 else "all", True)
        teams[n] = generate_team(spec, cfg, 0, range(runs))
    for name in DECENTRALIZED:
        row = {"us_per_agent_update": [], "us_per_range": [], "numbers_sent": []}
        est = make_estimator(name, FilterConfig())
        for n, team in teams.items():
            est.estimate(team.subset([0]))  # load a compiled kernel before timing
            best = float("inf")
            for _ in range(repeats):
                result, dt = _timed(est.estimate, team)
                best = min(best, dt)
            ranges = int(result.nis_count.sum()) if result.nis_count is not None else 0
            row["us_per_agent_update"].append(1e6 * best / (team.runs * n * epochs))
            row["us_per_range"].append(1e6 * best / ranges if ranges else None)
            row["numbers_sent"].append(float(result.sent.mean() / epochs))
        out[name] = row
    return out


def bench_smoother(runs: int, epochs: int, repeats: int = 3) -> dict:
    """Issue #12 target 3b: what ``isam2-smoother`` adds to ``isam2`` in the one solve both
    share: per run, the causal pass (its updates and causal reads) and then the smoothing of
    its final graph, ``repeats`` times in turn, the fastest of each kept (noise only adds;
    measured minutes apart the two moved by 2x with the machine's other tenant)."""
    from coopfg.baselines.isam2 import ISAM2Settings, solve_pair_run

    sc = generate(pool_config(epochs=epochs), 0, range(runs))
    settings = ISAM2Settings()
    causal = smoothing = 0.0
    for r in range(runs):
        times = {"causal": [], "smoothing": []}
        for _ in range(repeats):
            (_, _, finish, _, t_update, t_causal, _), _, _ = solve_pair_run(
                sc, r, settings, want_smoothed="later", keep_history=False)
            times["causal"].append(t_update + t_causal)
            times["smoothing"].append(finish()[2])
        causal += min(times["causal"])
        smoothing += min(times["smoothing"])
    return {"runs": runs, "epochs": epochs, "repeats": repeats,
            "causal_s_per_run": causal / runs, "smoothing_s_per_run": smoothing / runs,
            "both_over_isam2": (causal + smoothing) / causal}  # fmt: skip


def bench_import(repeats: int = 3) -> dict:
    """Issue #12 target 5: ``import coopfg`` in a fresh interpreter, less the interpreter's
    own start (fastest of ``repeats``)."""
    import subprocess
    import sys

    def best(code: str) -> float:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], check=True)
            times.append(time.perf_counter() - t0)
        return min(times)

    bare, full = best("pass"), best("import coopfg")
    return {"import_coopfg_s": full - bare, "interpreter_start_s": bare}


def bench_main_job(runs: int = 300) -> dict:
    """Issue #12 target 4: the README's main job (``coopfg compare --runs 300``) in a fresh
    process, first with an empty numba cache (as after a fresh install: every kernel
    compiles) and then warm (the kernels load from the cache just written)."""
    import subprocess
    import sys
    import tempfile

    out = {"runs": runs}
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": os.path.join(tmp, "numba")}
        for run in ("first_run_s", "warm_s"):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "coopfg.cli", "compare", "--runs", str(runs),
                            "--no-progress", "--out", os.path.join(tmp, run)],
                           check=True, env=env, stdout=subprocess.DEVNULL)  # fmt: skip
            out[run] = time.perf_counter() - t0
    out["first_minus_warm_s"] = out["first_run_s"] - out["warm_s"]
    return out


def bench_team_isam2(runs: int, epochs: int, agents: int = 8, repeats: int = 2) -> dict:
    """Team iSAM2 (graph building, updates, every agent's newest state and marginal) against
    a bare GTSAM loop over the same prebuilt graphs doing the same updates, newest states and
    marginals; fastest of ``repeats`` per run."""
    from coopfg.baselines.isam2 import ISAM2Settings, solve_run
    from coopfg.baselines.isam2_graph import RunGraph

    team = _team(agents, epochs, runs)
    settings = ISAM2Settings()
    best = {"estimator": 0.0, "bare": 0.0}
    for r in range(runs):
        _, used, _ = solve_run(team, r, settings, want_smoothed=False, keep_history=True)
        g = RunGraph(team, r, settings)
        m = g.model
        graphs = [g.epoch(k, [m.state(used.initial, a, k) for a in range(agents)])
                  for k in range(epochs + 1)]  # fmt: skip

        def bare(graphs=graphs, m=m):
            isam = gtsam.ISAM2(settings.params(team=True, variables=m.variables))
            for k, (graph, values) in enumerate(graphs):
                # the estimator's updates per epoch: more while one relinearizes anything
                result, n = isam.update(graph, values), 1
                while n < settings.team_iterations and result.getVariablesRelinearized() > 0:
                    result, n = isam.update(), n + 1
                for a in range(agents):
                    m.covariance(isam, a, k, m.newest(isam, a, k))

        times = {n: [] for n in best}
        for _ in range(repeats):
            times["estimator"].append(_timed(solve_run, team, r, settings, False)[1])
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


#: issue #12's targets: (key, what, goal, "min" or "max"), as the lead's decisions left them:
#: the main job's 40 s is withdrawn (its time is bounded by its iSAM2 passes; measured and
#: reported in ``main_job``, no target), and the smoother's marginals at ~1.6x of the causal
#: pass are accepted (1.3 -> 1.6)
TARGETS = (
    ("cv_steps_per_s", "{name}: filter steps/s, CV model, 2 cores", 1e6, "min"),
    ("unicycle_over_cv", "{name}: unicycle rate / CV rate", 0.7, "min"),
    ("team_over_pair", "{name}: team per agent-range-update / pair per step, {n} agents", 1.2,
     "max"),
    ("isam2_over_bare", "isam2 / bare GTSAM loop with the same marginals", 1.3, "max"),
    ("smoother_over_isam2", "isam2 + isam2-smoother / isam2 alone (one pass)", 1.6, "max"),
    ("isam2_checks_over_plain", "isam2 with the fix and descent checks / without, {name}",
     2.0, "max"),
    ("first_minus_warm_s", "README main job, first run after install - warm [s]", 15.0, "max"),
    ("import_s", "import coopfg [s]", 0.5, "max"),
    ("pool_s", "paper pool 40,000 x 400, every batched estimator [s] (from the rates)", 60.0,
     "max"),
    ("pool_peak_gib", "paper pool peak memory [GiB] (one 1000-run chunk per worker, 2)", 2.0,
     "max"),
)  # fmt: skip


def targets(result: dict) -> list[dict]:
    """Each of issue #12's targets beside its measured figure (``met`` False or True; a
    target whose figure this run did not measure is left out)."""
    goals = {key: (what, goal, kind) for key, what, goal, kind in TARGETS}
    rows = []

    def add(key, measured, **fmt):
        what, goal, kind = goals[key]
        met = measured >= goal if kind == "min" else measured <= goal
        rows.append({"target": what.format(**fmt), "goal": goal, "measured": float(measured),
                     "met": bool(met)})  # fmt: skip

    cv, uni = result["estimators"], result["estimators_unicycle"]
    for name in FILTER_TARGETS:
        add("cv_steps_per_s", cv[name]["steps_per_s"], name=name)
    for name in FILTER_TARGETS:
        add("unicycle_over_cv", uni[name]["steps_per_s"] / cv[name]["steps_per_s"], name=name)
    curve = result["teams"]["curve"]
    for name in ("ut-sci", "naive-ekf"):
        for n, ratio in zip(curve["sizes"], curve[name]["team_over_pair"], strict=True):
            add("team_over_pair", ratio, name=name, n=n)
    add("isam2_over_bare", result["isam2"]["estimator_over_bare_with_marginals"])
    add("smoother_over_isam2", result["smoother"]["both_over_isam2"])
    if "isam2_recording" in result:
        rec = result["isam2_recording"]
        add("isam2_checks_over_plain", rec["checks_over_plain"], name=rec["recording"])
    for name, row in result.get("isam2_checks", {}).items():
        add("isam2_checks_over_plain", row["checks_over_plain"], name=name)
    if "main_job" in result:
        add("first_minus_warm_s", result["main_job"]["first_minus_warm_s"])
    add("import_s", result["import"]["import_coopfg_s"])
    add("pool_s", result["ratios"]["pool_40000x400_batched_seconds_estimate"])
    add("pool_peak_gib", 2 * max(v["peak_mib"] for v in cv.values()) / 1024
        * 1000 / next(iter(cv.values()))["runs"])  # fmt: skip
    return rows


#: the filters target 1 names (``solo`` is ``a2-only`` on the pair)
FILTER_TARGETS = ("ut-sci", "ut-ci", "naive-ut-kf", "naive-ekf", "central-ekf", "a2-only")


def _say(what: str) -> None:
    import sys

    print(f"coopfg bench: {what}", file=sys.stderr, flush=True)


def run_bench(quick: bool = False, mrclam_root: Path | None = None) -> dict:
    """Every measurement (``quick``: a quarter of the work, and not the main job), then the
    targets beside the figures; ``mrclam_root``, MR.CLAM dataset 7's folder, adds its
    recordings to iSAM2's check cost."""
    scale = 4 if quick else 1
    _say("batched estimators, CV and unicycle")
    both = bench_batched(1000 // scale, 400)
    batched, unicycle = both["cv"], both["unicycle"]
    _say("the filterpy + scipy reference loop")
    reference = bench_reference(max(1, 4 // scale), 400)
    _say("iSAM2 against a bare GTSAM loop; the smoother's share")
    isam2 = bench_isam2(max(1, 4 // scale), 400)
    smoother = bench_smoother(max(1, 4 // scale), 400)
    _say("the particle filter reference")
    pf = bench_pf(max(1, 4 // scale), 400)
    _say("teams")
    teams = {
        "decentralized": bench_team_filters(200 // scale, 400),
        "curve": bench_team_curve(400, 400_000 // scale),
        "isam2_8_agents": bench_team_isam2(max(1, 2 // scale), 400 // scale),
    }
    _say("every decentralized algorithm's cost, teams of 2 to 16")
    teams["algorithms"] = bench_algorithms(200, 20 // scale)
    _say("iSAM2 on a recording")
    recording = bench_isam2_recording(None if scale == 1 else 600.0)
    _say("iSAM2's checks against plain iSAM2 on the other recordings")
    checks = bench_isam2_checks(mrclam_root, quick)
    _say("local workers")
    # big enough that process start-up (imports, loading the compiled kernel) is amortised
    workers = bench_workers(8000 // scale, 400, 1000 // scale)
    _say("import time")
    imports = bench_import()
    ref = reference["filterpy_loop_ut_sci"]["steps_per_s"]
    ratios = {
        "ut_sci_over_filterpy_loop": batched["ut-sci"]["steps_per_s"] / ref,
        "ut_sci_unicycle_over_cv": unicycle["ut-sci"]["steps_per_s"]
        / batched["ut-sci"]["steps_per_s"],
        # as coopfg dataset runs it (both checks); the other variants are in isam2_recording
        "isam2_recording_second_over_first_half_per_epoch": recording[
            "with_fix_and_descent_checks"]["second_over_first"],
        # the in-process rates already use every core (the kernels' threads)
        "pool_40000x400_batched_seconds_estimate": sum(
            40000 * 400 / v["steps_per_s"] for v in batched.values()),
    }  # fmt: skip
    out = {
        "estimators": batched,
        "estimators_unicycle": unicycle,
        "reference": reference,
        "isam2": isam2,
        "smoother": smoother,
        "pf": pf,
        "isam2_recording": recording,
        "isam2_checks": checks,
        "teams": teams,
        "sweep": workers,
        "import": imports,
        "ratios": ratios,
    }
    if not quick:
        _say("the README's main job, first run (empty numba cache) and warm")
        out["main_job"] = bench_main_job()
    out["targets"] = targets(out)
    out["machine"] = machine()
    return out
