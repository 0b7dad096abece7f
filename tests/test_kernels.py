"""The compiled UT filters against the numpy reference path, to 1e-9."""

import numba  # noqa: F401  (a dependency: its absence fails this module, never skips it)
import numpy as np
import pytest

from coopfg.config import FilterConfig, ScenarioConfig
from coopfg.estimators.agent1 import a1_track
from coopfg.estimators.base import make_estimator
from coopfg.runners.paper import pool_config
from coopfg.simulation.scenario import generate

CASES = {
    "default": ScenarioConfig(epochs=150),
    "pool": pool_config(epochs=150),
    "donut-random-fixes": ScenarioConfig(epochs=150, path="donut", a2_fix_schedule="random"),
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", ["ut-sci", "ut-ci"])
@pytest.mark.parametrize("fuse", [False, True], ids=["paper", "fuse-range-with-fix"])
def test_kernel_equals_numpy_path(case, name, fuse):
    sc = generate(CASES[case], 8, range(40))
    sc.ranges = sc.ranges.copy()
    sc.ranges[0, 5], sc.ranges[1, 7] = np.nan, -1.0  # skipped by both
    a = make_estimator(name, FilterConfig(engine="numba", fuse_range_with_fix=fuse)).estimate(sc)
    b = make_estimator(name, FilterConfig(engine="numpy", fuse_range_with_fix=fuse)).estimate(sc)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a.nis, b.nis, rtol=1e-9, atol=1e-9)
    assert a.skipped == b.skipped


def test_a1_kernel_equals_a1_track():
    from coopfg.estimators.kernels import a1_filter

    sc = generate(ScenarioConfig(epochs=100), 1, range(10))
    x_ref, P_ref = a1_track(sc)
    F, Q = sc.transitions()
    x, P = np.empty_like(x_ref), np.empty_like(P_ref)
    a1_filter(
        sc.x1_0,
        sc.P1_0,
        np.nan_to_num(sc.fix1),
        sc.usable_fix1(),
        sc.model_fix1_std**2,
        F,
        Q,
        x,
        P,
    )
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P, P_ref, rtol=1e-9, atol=1e-12)


def test_coincident_agents_in_the_kernel():
    sc = generate(ScenarioConfig(epochs=20), 0, range(2))
    sc.x2_0 = sc.x2_0.copy()
    sc.x2_0[:, :2] = sc.x1_0[:, :2]
    sc.ranges = sc.ranges.copy()
    sc.ranges[:, 1] = 0.0
    est = make_estimator("ut-sci", FilterConfig(engine="numba")).estimate(sc)
    assert np.all(np.isfinite(est.x)) and np.all(np.isfinite(est.P))


@pytest.mark.parametrize("name", ["ut-sci", "ut-ci"])
@pytest.mark.parametrize("fuse", [False, True])
def test_team_kernel_equals_the_numpy_agents_loop(name, fuse):
    """The compiled team filter against filter_agents (the numpy path): every agent's x, P
    and the NIS of every range it fused, on a team with one-way and mutual links, lost
    broadcasts, anchors fixed every epoch and sporadic fixes."""
    from coopfg.estimators.team import make_team_estimator
    from coopfg.simulation.team import AgentSpec, LinkSpec, TeamSpec, generate_team

    cfg = ScenarioConfig(epochs=80, truth_motion="cv", range_std=2.0)
    agents = (AgentSpec("a", "a1-rectangle", "every", fix_std=0.5),
              AgentSpec("b", "circle", "random", fix_probability=0.1),
              AgentSpec("c", "donut", "periodic", fix_period=7),
              AgentSpec("d", "cv", "never"))  # fmt: skip
    links = (LinkSpec(1, 0), LinkSpec(2, 1, mutual=False), LinkSpec(3, 2, drop=0.3),
             LinkSpec(3, 0, every=2), LinkSpec(2, 0))  # fmt: skip
    team = generate_team(TeamSpec(agents, links, comm_drop=0.25), cfg, 5, range(12))
    numpy = make_team_estimator(name, FilterConfig(engine="numpy", fuse_range_with_fix=fuse))
    compiled = make_team_estimator(name, FilterConfig(engine="numba", fuse_range_with_fix=fuse))
    a, b = numpy.estimate(team), compiled.estimate(team)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(b.P, a.P, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(b.nis_count, a.nis_count)
    assert a.nis_count.sum() > 100
    np.testing.assert_allclose(b.nis_sum, a.nis_sum, rtol=1e-9, atol=1e-9)
