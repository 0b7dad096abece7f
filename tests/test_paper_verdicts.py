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
