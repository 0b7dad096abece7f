"""What an estimator sends (``Estimates.sent``, ``numbers_sent``), counted by hand."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from coopfg.cli import main
from coopfg.config import FilterConfig, ScenarioConfig
from coopfg.estimators.registry import make_estimator
from coopfg.simulation.team import generate_team, team_from_options

CFG = ScenarioConfig(epochs=30, truth_motion="cv", range_std=2.0)


@pytest.fixture(scope="module")
def team():
    spec = team_from_options(CFG, 4, 1, "chain", False, comm_drop=0.3)
    spec = dataclasses.replace(spec, links=tuple(dataclasses.replace(link, drop=0.5)
                                                 for link in spec.links))  # fmt: skip
    return generate_team(spec, CFG, 2, range(3))


def _needed(team):
    """[r, j, k]: some agent fuses a link with j that has a usable range in epoch k."""
    out = np.zeros((team.runs, team.agents, team.epochs + 1), dtype=bool)
    for r in range(team.runs):
        for k in range(team.epochs + 1):
            for e, (s, t) in enumerate(team.links):
                if team.usable_ranges()[r, e, k]:
                    out[r, t, k] = True  # the source fuses it with the target's broadcast
                    if team.mutual[e]:
                        out[r, s, k] = True
    return out


@pytest.mark.parametrize("name, size", [("ut-sci", 5), ("naive-ekf", 5), ("ut-sci-radial", 8),
                                        ("dci", 5), ("ut-ici", 5), ("solo", 0)])
def test_a_range_rule_broadcasts_when_a_partner_needs_it(team, name, size):
    e = make_estimator(name, FilterConfig(engine="numpy")).estimate(team)
    np.testing.assert_array_equal(e.sent, size * _needed(team).sum(axis=-1))


@pytest.mark.parametrize("motion", ["cv", "unicycle"])
def test_a_centralized_estimator_receives_every_raw_measurement(team, motion):
    e = make_estimator("central-ekf", FilterConfig(engine="numpy", motion=motion)).estimate(team)
    fixes = team.usable_fix()[..., 1:].sum(-1)
    measured = np.zeros((team.runs, team.agents))
    for e_, (s, _) in enumerate(team.links):
        measured[:, s] += team.usable_ranges()[:, e_, 1:].sum(-1)
    odometry = 3 * team.epochs if motion == "unicycle" else 0
    np.testing.assert_array_equal(e.sent, 2 * fixes + measured + odometry)


def test_summary_and_timings_say_it_per_agent_and_epoch(tmp_path):
    out = tmp_path / "c"
    argv = ["compare", "--agents", "3", "--runs", "4", "--epochs", "20", "--workers", "1",
            "--estimators", "ut-sci,bda,central-ekf", "--no-progress", "--out", str(out)]
    assert main(argv) in (0, None)
    s = pd.read_csv(out / "summary.csv")
    t = pd.read_csv(out / "timings.csv").set_index("estimator")
    team = s[s["agent"] == "team"].set_index("estimator")
    for name in ("ut-sci", "bda", "central-ekf"):
        assert team.loc[name, "numbers_sent"] > 0
        assert t.loc[name, "numbers_sent"] == pytest.approx(team.loc[name, "numbers_sent"])
        # every group's row of an estimator carries the team's figure
        assert s[s["estimator"] == name]["numbers_sent"].nunique() == 1
    assert s[s["estimator"] == "pcrlb"]["numbers_sent"].isna().all()
    runs = pd.read_csv(out / "runs.csv")
    r = runs[(runs["estimator"] == "ut-sci") & (runs["agent"] == "team")]["numbers_sent"]
    assert team.loc["ut-sci", "numbers_sent"] == pytest.approx(r.mean())


def test_timings_say_the_compute_per_agent_update(tmp_path):
    """timings.csv's microseconds per agent-update are its seconds over runs x agents x
    epochs, counted here from the command (3 agents, 4 runs, 20 epochs; the pair: 2
    agents), as ``coopfg bench`` reports them."""
    for extra, agents in ((["--agents", "3"], 3), ([], 2)):
        out = tmp_path / f"c{agents}"
        argv = ["compare", *extra, "--runs", "4", "--epochs", "20", "--workers", "1",
                "--estimators", "ut-sci,central-ekf", "--no-progress", "--out", str(out)]
        assert main(argv) in (0, None)
        t = pd.read_csv(out / "timings.csv").set_index("estimator")
        for name in ("ut-sci", "central-ekf"):
            want = 1e6 * t.loc[name, "seconds"] / (4 * agents * 20)
            assert t.loc[name, "us_per_agent_update"] == pytest.approx(want, rel=1e-12)
            assert t.loc[name, "us_per_agent_update"] > 0


def test_a_compiled_estimator_is_timed_after_its_kernel_is_loaded(monkeypatch):
    """estimate_compiled_last runs a compiled estimator once on a small part of the data
    before it times it, once per process and kernel, so that the seconds are its compute
    and not numba's loading of the kernel (~0.8 s: the first compiled estimator of a
    short comparison showed 200 times its cost per agent-update)."""
    from coopfg.config import ScenarioConfig
    from coopfg.runners import rows
    from coopfg.simulation.pair import generate

    sc = generate(ScenarioConfig(epochs=30), 0, range(3))
    est = make_estimator("naive-ekf", FilterConfig(engine="numba"))
    calls = []
    real = type(est).estimate

    def counted(self, data):
        calls.append(data.runs)
        return real(self, data)

    monkeypatch.setattr(type(est), "estimate", counted)
    monkeypatch.setattr(rows, "_WARM", set())
    rows.estimate_compiled_last([est], sc)
    assert calls == [1, 3]  # the warm-up on one run, then the timed run
    rows.estimate_compiled_last([est], sc)
    assert calls == [1, 3, 3]  # loaded once per process
