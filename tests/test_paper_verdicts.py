"""The paper-comparison verdicts rest on bootstrap intervals: stated only where the runs
decide them, "not enough runs to tell" otherwise."""

import numpy as np
import pandas as pd
import pytest

from coopfg.runners.paper import PATH_LEVELS, verdicts


def _pool(n, seed=0, pos_slope=2.5, path_effect=(0.0, -0.4, 0.8)):
    """A synthetic per-run table: RMSE rises with |z_pos| (``pos_slope``) and, less, with
    |z_range|; offsets do nothing; paths shift it (circle, donut, rectangle)."""
    rng = np.random.default_rng(seed)
    z_r, z_p, z_v = rng.standard_normal((3, n))
    offset = rng.integers(0, 11, n)
    path = rng.integers(0, 3, n)
    rmse = (
        4.0 + pos_slope * np.abs(z_p) + 0.7 * np.abs(z_r) + np.asarray(path_effect)[path]
        + rng.normal(0, 0.8, n)
    )  # fmt: skip
    return pd.DataFrame({"z_range": z_r, "z_pos": z_p, "z_vel": z_v, "pos_offset": offset,
                         "path": np.asarray(PATH_LEVELS)[path], "rmse": rmse})  # fmt: skip


def test_a_large_pool_with_the_papers_trends_reproduces_them():
    v = verdicts(_pool(20_000), resamples=200)
    assert all(line.startswith("reproduces") for line in v.values()), v


def test_a_reversed_trend_does_not_reproduce():
    v = verdicts(_pool(20_000, pos_slope=-0.5, path_effect=(0.0, 0.8, -0.4)), resamples=200)
    assert v["table_positioning_noise"].startswith("does not reproduce")
    assert v["table_path"].startswith("does not reproduce")


@pytest.mark.parametrize("n", [4, 40])
def test_a_few_runs_are_not_enough(n):
    v = verdicts(_pool(n, seed=3), resamples=200)
    assert any("not enough runs" in line for line in v.values()), v
    assert not all(line.startswith("reproduces") for line in v.values())


def _as_team(pool: pd.DataFrame, agents: int) -> pd.DataFrame:
    """Each run's row as ``agents`` identical agent rows (a team whose agents are one)."""
    frame = pool.assign(run=np.arange(len(pool)))
    return pd.concat([frame.assign(agent=f"A{a + 2}") for a in range(agents)]).sort_values(
        ["run", "agent"], kind="stable").reset_index(drop=True)


@pytest.mark.parametrize("n", [60, 30])
def test_a_teams_verdicts_resample_whole_runs(n):
    """The agents of one run are not independent: copies of a run's row add no evidence, so
    the verdicts and their intervals on a team of identical agents are the pool's own (the
    bootstrap draws one weight per run, and a level's runs, not its rows, decide whether it
    holds enough to tell); resampling rows would narrow them by sqrt(3)."""
    from coopfg.runners.paper import trend_support

    pool = _pool(n, seed=5)
    one = trend_support(pool.assign(run=np.arange(len(pool))), resamples=300)
    three = trend_support(_as_team(pool, 3), resamples=300)
    assert one["share"] == three["share"]
    for k, (lo, hi) in one["interval"].items():
        np.testing.assert_allclose(three["interval"][k], (lo, hi), rtol=1e-12, err_msg=k)
    assert verdicts(_as_team(pool, 3), resamples=300) == verdicts(
        pool.assign(run=np.arange(len(pool))), resamples=300)


def test_a_teams_reuse_intervals_are_over_runs():
    from coopfg.runners.paper import reuse_by_level

    pool = _pool(80, seed=2).assign(anees_pos_run=lambda d: 2.0 + 0.1 * d["rmse"])
    rng = np.random.default_rng(1)
    ref = pool.assign(rmse=pool["rmse"] * rng.uniform(0.6, 0.9, len(pool)),
                      anees_pos_run=rng.uniform(1.5, 2.5, len(pool)))  # fmt: skip

    def both(frame_of):
        return pd.concat([frame_of(pool).assign(estimator="ut-sci"),
                          frame_of(ref).assign(estimator="isam2")], ignore_index=True)  # fmt: skip

    alone = reuse_by_level(both(lambda d: d.assign(run=np.arange(len(d)))))
    team = reuse_by_level(both(lambda d: _as_team(d, 2)))
    assert (team["runs"] == 2 * alone["runs"]).all()
    assert (team["independent_runs"] == alone["runs"]).all()
    cols = ["ratio", "ratio_lo", "ratio_hi", "ut-sci_anees", "ut-sci_anees_lo", "isam2_anees_hi"]
    np.testing.assert_allclose(team[cols].to_numpy(float), alone[cols].to_numpy(float),
                               rtol=1e-9, equal_nan=True)  # fmt: skip


def test_a_level_with_few_runs_is_not_enough_however_many_agents_each_has():
    pool = _pool(300, seed=4)
    rect = np.flatnonzero(pool["path"] == "rectangle")
    pool = pool.drop(index=rect[3:]).reset_index(drop=True)  # three rectangle runs
    alone = verdicts(pool.assign(run=np.arange(len(pool))), resamples=200)["table_path"]
    team = verdicts(_as_team(pool, 3), resamples=200)["table_path"]
    assert alone.startswith("not enough runs to tell (a level it compares has 3 runs")
    assert team == alone
