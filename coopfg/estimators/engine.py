"""The compiled engine's Python side: a team (or the pair as its team of two) and a motion
model turned into the arrays of :func:`coopfg.estimators.kernels.agents_filter`, and its
results returned as :func:`coopfg.estimators.decentralized.filter_agents` returns them, so
that the numpy loop and the kernel are interchangeable (``FilterConfig.engine``).
"""

from __future__ import annotations

import os
import tempfile
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

import numpy as np

from coopfg.estimators.gate import nis_threshold
from coopfg.estimators.unscented import SigmaWeights
from coopfg.simulation.motion import MotionModel, agent_arrays
from coopfg.simulation.team import TeamScenario


def _default_threads() -> int:
    """NUMBA_NUM_THREADS where the environment sets it (numba's own knob, which users of
    shared machines already set), else one per core this process may run on."""
    try:
        return max(1, int(os.environ["NUMBA_NUM_THREADS"]))
    except (KeyError, ValueError):
        cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
        return len(cores) if cores else os.cpu_count() or 1


#: the threads a kernel call shares its runs among (:func:`set_kernel_threads`)
_threads = _default_threads()


def set_kernel_threads(threads: int) -> None:
    """The threads the compiled kernels share a call's runs among in this process (one per
    core the process may use by default; the Monte Carlo pool's workers use one each)."""
    global _threads
    _threads = max(1, int(threads))


#: the compiled kernels, by the name of their entry point in :mod:`coopfg.estimators.kernels`
#: (:meth:`coopfg.estimators.base.Estimator.kernel`)
AGENTS_KERNEL = "agents_filter"
CENTRAL_KERNEL = "central_ekf_filter"
BDA_KERNEL = "bda_filter"
DMV_KERNEL = "dmv_filter"
GSCI_KERNEL = "gsci_filter"


@contextmanager
def kernel_compile_lock(kernel_name: str):
    """An exclusive lock on one kernel, shared by this user's processes on this machine (a
    file lock in the temporary directory), held while that kernel is compiled or loaded
    from numba's cache: a process that needs a kernel another one is compiling waits for
    the cache instead of compiling it too, while a process after another kernel goes on
    (numba writes each cache file atomically, so two kernels may compile at once). No
    lock where the platform has no ``fcntl``."""
    try:
        import fcntl
    except ImportError:  # not POSIX: every process compiles for itself, as numba does
        yield
        return
    user = os.getuid() if hasattr(os, "getuid") else 0
    path = os.path.join(tempfile.gettempdir(), f"coopfg-kernels-{user}-{kernel_name}.lock")
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def compiled_for(kernel, args: tuple) -> None:
    """``kernel``'s specialization for ``(start, stop, *args)`` compiled, or loaded from
    numba's cache, once per process and under its :func:`kernel_compile_lock`."""
    import numba

    if not hasattr(kernel, "compile"):  # NUMBA_DISABLE_JIT: a plain Python function
        return
    signature = (numba.int64, numba.int64, *(numba.typeof(a) for a in args))
    if signature in kernel.signatures:
        return
    with kernel_compile_lock(kernel.__name__):
        if signature not in kernel.signatures:
            kernel.compile(signature)


def run_split(kernel, runs: int, args: tuple) -> None:
    """``kernel(start, stop, *args)`` over runs 0..runs-1, in contiguous shares on up to
    :func:`set_kernel_threads` threads at once (the kernels release the GIL and write
    only their own runs' rows). The threads live for the one call, so a process forked
    afterwards inherits none. The kernel is compiled first (:func:`compiled_for`)."""
    compiled_for(kernel, args)
    threads = max(1, min(_threads, runs))
    if threads == 1:
        kernel(0, runs, *args)
        return
    bounds = np.linspace(0, runs, threads + 1).astype(int)
    with ThreadPoolExecutor(threads) as pool:
        for future in [pool.submit(kernel, int(a), int(b), *args)
                       for a, b in zip(bounds[:-1], bounds[1:], strict=True)]:  # fmt: skip
            future.result()


def use_kernel(engine: str) -> bool:
    """Whether the compiled kernel runs: 'numba' always (error if missing), 'auto' if the
    numba package imports, 'numpy' never."""
    if engine == "numpy":
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        if engine == "numba":
            raise ImportError("FilterConfig.engine='numba' needs the numba package") from None
        return False
    return True


def ut_weights(filter_config) -> SigmaWeights:
    """Sigma weights of the 5-D augmented state [p1, p2, r] from the filter configuration."""
    fc = filter_config
    return SigmaWeights(5, fc.ut_alpha, fc.ut_beta, fc.ut_kappa)


def compiled_agents(team: TeamScenario, model: MotionModel, rule: str | None, filter_config,
                    agents: list[int] | None = None, weight: float = 0.0):  # fmt: skip
    """Every agent's filter through the compiled kernel with the range rule ``rule`` ('sci',
    'ci', 'ut-kf', 'ekf', 'sci-radial', 'dci', 'ici'; None: no ranges): the results of
    :func:`~coopfg.estimators.decentralized.filter_agents` (``agents``: the only agents
    returned; without ranges, also the only ones filtered; ``weight``: the rule's one
    parameter, 'dci''s own CI weight)."""
    from coopfg.estimators import kernels as kn
    from coopfg.estimators.split_schedule import split_schedule

    fc = filter_config
    rules = {"sci": kn.RULE_SCI, "ci": kn.RULE_CI, "ut-kf": kn.RULE_UT_KF, "ekf": kn.RULE_EKF,
             "sci-radial": kn.RULE_SCI_RADIAL, "dci": kn.RULE_DCI, "ici": kn.RULE_ICI,
             None: kn.RULE_NONE}  # fmt: skip
    if rule not in rules:
        raise ValueError(f"compiled_agents: no compiled range rule {rule!r}")
    code = rules[rule]
    R, N, K, n = team.runs, team.agents, team.epochs, model.dim
    ids = list(range(N)) if agents is None else list(agents)
    slot = np.full(N, -1, dtype=np.int64)
    slot[ids] = np.arange(len(ids))
    x0 = np.empty((R, N, n))
    P0 = np.empty((R, N, n, n))
    for a in range(N):
        x0[:, a], P0[:, a] = model.initial(a)
    motion, F, Q, odom, density, dt = _motion_arrays(team, model)
    partners = [team.partners(a) for a in range(N)]
    ptr = np.cumsum([0] + [len(p) for p in partners]).astype(np.int64)
    link = np.array([e for p in partners for e, _ in p], dtype=np.int64)
    agent = np.array([j for p in partners for _, j in p], dtype=np.int64)
    if rule not in ("sci", "sci-radial"):  # the other rules never read the split
        never = np.zeros((R, N, K + 1), dtype=bool)
        reset_kept, reset_sent, keep = never, never, ["all"] * len(team.links)
    else:
        reset_kept, reset_sent, keep = split_schedule(team, fc.fuse_range_with_fix,
                                                      fc.split_rule)  # fmt: skip
    codes = {"all": kn.KEEP_ALL, "range": kn.KEEP_RANGE, "none": kn.KEEP_NONE}
    part_keep = np.array([codes[keep[e]] for e in link], dtype=np.int64)
    w = ut_weights(fc)
    M = len(ids)
    xs, Ps = np.empty((R, M, K + 1, n)), np.empty((R, M, K + 1, n, n))
    nis_sum = np.zeros((R, M, K + 1))
    nis_count = np.zeros((R, M, K + 1), dtype=np.int64)
    rejected = np.zeros((R, N), dtype=np.int64)
    args = (
        x0, P0, *_measurement_arrays(team), team.delivered, ptr, link, agent, part_keep,
        reset_kept, reset_sent, slot, motion, F, Q, odom, density, dt, code, float(weight),
        w.Wm, w.Wc, w.n + w.lam,
        fc.fuse_range_with_fix, fc.omega_iterations, nis_threshold(fc.range_gate), xs, Ps,
        nis_sum, nis_count, rejected,
    )  # fmt: skip
    run_split(kn.agents_filter, R, args)
    return xs, Ps, nis_sum, nis_count, rejected[:, ids]


def _measurement_arrays(team: TeamScenario) -> tuple[np.ndarray, ...]:
    """The kernels' fixes, their use mask and variances, ranges, their use mask and
    variances (what is not usable zeroed, so no NaN enters compiled code)."""
    return (np.where(np.isfinite(team.fix), team.fix, 0.0), team.usable_fix(),
            team.model_fix_std**2, np.where(np.isfinite(team.ranges), team.ranges, 0.0),
            team.usable_ranges(), team.model_range_std**2)  # fmt: skip


def _motion_arrays(team: TeamScenario, model: MotionModel):
    """(motion code, F, Q, odom, density, dt) of the kernels for ``model`` on ``team``."""
    from coopfg.estimators import kernels as kn

    N, K, n = team.agents, team.epochs, model.dim
    if model.name == "cv":
        F, Q = team.transitions()
        return kn.MOTION_CV, F, Q, np.zeros((1, 1, 1, 3)), np.zeros((N, 3)), np.zeros(K + 1)
    odom = np.stack([agent_arrays(team, a)["odom"] for a in range(N)], axis=1)
    density = np.array([model.density[a] for a in range(N)], float)
    F = Q = np.zeros((1, n, n))
    return kn.MOTION_UNICYCLE, F, Q, odom, density, np.asarray(model.dt, float)


def compiled_central_ekf(team: TeamScenario, model: MotionModel, filter_config):
    """The team's joint EKF through :func:`coopfg.estimators.kernels.central_ekf_filter`:
    x (R, N, K+1, n), P, NIS sums and counts (R, N, K+1) and the ranges the gate rejected
    (R,), as :class:`coopfg.baselines.central_ekf.CentralEKF` computes them."""
    from coopfg.estimators import kernels as kn

    R, N, K, n = team.runs, team.agents, team.epochs, model.dim
    X0, P0 = model.joint_initial()
    motion, F, Q, odom, density, dt = _motion_arrays(team, model)
    xs, Ps = np.empty((R, N, K + 1, n)), np.empty((R, N, K + 1, n, n))
    nis_sum = np.zeros((R, N, K + 1))
    nis_count = np.zeros((R, N, K + 1), dtype=np.int64)
    rejected = np.zeros(R, dtype=np.int64)
    args = (
        np.ascontiguousarray(X0), np.ascontiguousarray(P0), *_measurement_arrays(team),
        np.ascontiguousarray(team.links, dtype=np.int64), np.arange(N, dtype=np.int64),
        motion, F, Q, odom, density, dt, nis_threshold(filter_config.range_gate), xs, Ps,
        nis_sum, nis_count, rejected,
    )  # fmt: skip
    run_split(kn.central_ekf_filter, R, args)
    return xs, Ps, nis_sum, nis_count, rejected


def _team_arrays(team: TeamScenario, model: MotionModel, filter_config) -> tuple:
    """The arrays :func:`coopfg.estimators.kernels_team`'s kernels share, in their order,
    and the outputs they fill: x0, P0, the measurements, links, mutual, delivered, the
    motion arrays, fuse_range_with_fix and the gate; xs, Ps, NIS sums and counts and the
    ranges rejected (R,)."""
    R, N, K, n = team.runs, team.agents, team.epochs, model.dim
    x0 = np.empty((R, N, n))
    P0 = np.empty((R, N, n, n))
    for a in range(N):
        x0[:, a], P0[:, a] = model.initial(a)
    inputs = (
        x0, P0, *_measurement_arrays(team), np.ascontiguousarray(team.links, dtype=np.int64),
        np.ascontiguousarray(team.mutual, dtype=np.bool_), team.delivered,
        *_motion_arrays(team, model), filter_config.fuse_range_with_fix,
        nis_threshold(filter_config.range_gate),
    )  # fmt: skip
    outputs = (np.empty((R, N, K + 1, n)), np.empty((R, N, K + 1, n, n)),
               np.zeros((R, N, K + 1)), np.zeros((R, N, K + 1), dtype=np.int64),
               np.zeros(R, dtype=np.int64))  # fmt: skip
    return inputs, outputs


def compiled_bda(team: TeamScenario, model: MotionModel, filter_config):
    """``bda`` through :func:`coopfg.estimators.kernels_team.bda_filter`: x (R, N, K+1, n),
    P, NIS sums and counts (R, N, K+1) and the ranges the gate rejected (R,), as
    :meth:`baselines.bda.BDA.estimate_numpy` computes them."""
    from coopfg.estimators import kernels_team as kt

    inputs, outputs = _team_arrays(team, model, filter_config)
    run_split(kt.bda_filter, team.runs, (*inputs, *outputs))
    return outputs


def compiled_dmv(team: TeamScenario, model: MotionModel, filter_config, small: int, full: int):
    """``dmv`` through :func:`coopfg.estimators.kernels_team.dmv_filter`: as
    :func:`compiled_bda`'s, and the numbers each agent sent (R, N) (``small`` a CI
    broadcast, ``full`` an exact exchange's estimate)."""
    from coopfg.estimators import kernels_team as kt

    inputs, outputs = _team_arrays(team, model, filter_config)
    sent = np.zeros((team.runs, team.agents))
    run_split(kt.dmv_filter, team.runs, (*inputs, small, full, *outputs, sent))
    return (*outputs, sent)


def compiled_gsci(team: TeamScenario, model: MotionModel, filter_config,
                  neighbours: list[list[int]], active: np.ndarray, own_weight: float):  # fmt: skip
    """``gs-ci`` through :func:`coopfg.estimators.kernels_team.gsci_filter`, with each
    agent's ``neighbours``, who broadcasts when (``active`` (R, N, K+1)) and the weight of
    an agent's own team estimate: as :func:`compiled_bda`'s outputs."""
    from coopfg.estimators import kernels_team as kt

    R, N, K, n = team.runs, team.agents, team.epochs, model.dim
    x0 = np.empty((R, N, n))
    P0 = np.empty((R, N, n, n))
    for a in range(N):
        x0[:, a], P0[:, a] = model.initial(a)
    partners = [team.partners(a) for a in range(N)]
    part_ptr = np.cumsum([0] + [len(p) for p in partners]).astype(np.int64)
    part_link = np.array([e for p in partners for e, _ in p], dtype=np.int64)
    part_agent = np.array([j for p in partners for _, j in p], dtype=np.int64)
    nb_ptr = np.cumsum([0] + [len(b) for b in neighbours]).astype(np.int64)
    nb_agent = np.array([j for b in neighbours for j in b], dtype=np.int64)
    outputs = (np.empty((R, N, K + 1, n)), np.empty((R, N, K + 1, n, n)),
               np.zeros((R, N, K + 1)), np.zeros((R, N, K + 1), dtype=np.int64),
               np.zeros(R, dtype=np.int64))  # fmt: skip
    args = (
        x0, P0, *_measurement_arrays(team), part_ptr, part_link, part_agent, nb_ptr, nb_agent,
        team.delivered, np.ascontiguousarray(active), *_motion_arrays(team, model),
        filter_config.fuse_range_with_fix, nis_threshold(filter_config.range_gate),
        float(own_weight), *outputs,
    )  # fmt: skip
    run_split(kt.gsci_filter, R, args)
    return outputs
