"""``coopfg compare`` on teams, as a user runs it: options, a team file, the summary's
agent column, resuming, and bad teams (one line naming the field, exit status 2)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
import pytest

from coopfg.cli import main
from coopfg.config import ScenarioConfig
from coopfg.simulation.teamfile import TeamFileError, read_team_file

EXAMPLE = Path(__file__).parent / "data" / "teams" / "three_robots.toml"
SMALL = ["--runs", "4", "--epochs", "40", "--workers", "1", "--no-progress"]


@pytest.fixture(autouse=True)
def _in_a_scratch_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


def test_compare_on_a_team_of_options_writes_rows_per_agent_and_group(tmp_path):
    out = tmp_path / "team"
    argv = ["compare", "--agents", "4", "--topology", "ring", "--mutual", "--comm-drop", "0.2"]
    assert main([*argv, *SMALL, "--out", str(out)]) == 0
    s = pd.read_csv(out / "summary.csv")
    assert list(s.columns[:3]) == ["estimator", "agent", "runs"]
    assert set(s["agent"]) == {"anchors", "others", "team", "A1", "A2", "A3", "A4"}
    assert {"solo", "central-ekf", "isam2", "pcrlb"} <= set(s["estimator"])
    for f in ("summary.md", "nees.png", "runs.csv", "epochs.csv", "timings.csv", "run_info.json"):
        assert (out / f).exists(), f
    # the same command again reuses every chunk and gives the same bytes
    first = (out / "summary.csv").read_bytes()
    assert main([*argv, *SMALL, "--out", str(out)]) == 0
    assert (out / "summary.csv").read_bytes() == first


def test_compare_on_a_team_file(tmp_path):
    out = tmp_path / "file"
    assert main(["compare", "--team", str(EXAMPLE), *SMALL, "--out", str(out)]) == 0
    s = pd.read_csv(out / "summary.csv")
    assert {"beacon", "rover", "scout"} <= set(s["agent"])
    team = read_team_file(EXAMPLE, ScenarioConfig())
    scout_beacon = [lk for lk in team.links if {lk.source, lk.target} == {0, 2}]
    assert len(scout_beacon) == 1 and not scout_beacon[0].mutual and scout_beacon[0].every == 2
    assert team.comm_drop == 0.1 and team.agents[0].path == "static"


BAD_FILES = {
    "agent = 3": "agent: a team has 2 to",
    '[[agent]]\nname = "a"\n[[agent]]\nname = "a"\n[ranging]\ntopology = "all"': "agent[2].name",
    '[[agent]]\nname = "a"\nfix = "often"\n[[agent]]\nname = "b"': "agent[1].fix: must be one of",
    '[[agent]]\nname = "a"\nfix_std = -1\n[[agent]]\nname = "b"': "agent[1].fix_std: must be",
    '[[agent]]\nname = "a"\ncolour = 1\n[[agent]]\nname = "b"': "agent[1].colour: unknown field",
    '[[agent]]\nname = "a"\n[[agent]]\nname = "b"': "ranging: the team has no link",
    '[[agent]]\nname = "a"\n[[agent]]\nname = "b"\n[ranging]\ntopology = "mesh"':
        "ranging.topology: must be one of all, ring, star, chain",
    '[[agent]]\nname = "a"\n[[agent]]\nname = "b"\n[[ranging.link]]\nfrom = "a"\nto = "c"':
        "ranging.link[1].to: must name an agent",
    '[[agent]]\nname = "a"\n[[agent]]\nname = "b"\n[ranging]\ntopology = "all"\ndrop = 1':
        "ranging.drop: must be a number >= 0 and < 1",
    '[[agent]]\nname = "a"\n[[agent]]\nname = "b"\n[ranging]\ntopology = "all"\n'
    "comm_drop = 2": "ranging.comm_drop: unknown field",
    "[[agent]\nname = 1": "not valid TOML",
}


@pytest.mark.parametrize("text", list(BAD_FILES), ids=range(len(BAD_FILES)))
def test_a_bad_team_file_gets_one_line_naming_the_field(text, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(TeamFileError, match=re.escape(BAD_FILES[text])):
        read_team_file(path, ScenarioConfig())
    assert main(["compare", "--team", str(path), *SMALL, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(path) in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


BAD_OPTIONS = [
    (["--agents", "1"], "--agents"),
    (["--agents", "65"], "--agents"),
    (["--agents", "3", "--anchors", "4"], "--anchors"),
    (["--anchors", "2"], "--anchors: needs --agents"),
    (["--agents", "3", "--topology", "mesh"], "--topology"),
    (["--agents", "3", "--comm-drop", "1.5"], "--comm-drop"),
    (["--agents", "3", "--max-range", "0"], "--max-range"),
    (["--agents", "3", "--mutual", "--one-way"], "--one-way"),
    (["--agents", "3", "--team", "x.toml"], "--team and --agents"),
    (["--team", "missing.toml"], "no such file"),
    (["--agents", "3", "--estimators", "isam2-matched,kalman"], "--estimators"),
    (["--agents", "3", "--noise-levels", "sometimes"], "--noise-levels"),
]


@pytest.mark.parametrize("argv,needle", BAD_OPTIONS, ids=[" ".join(a) for a, _ in BAD_OPTIONS])
def test_bad_team_options_get_one_line(argv, needle, tmp_path, capsys):
    assert main(["compare", *argv, *SMALL, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and err.count("\n") == 0 and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_the_teams_solo_is_the_pairs_a2_only_in_the_paper(tmp_path):
    """No estimator is a team's only: on the pair the team's ``solo`` is the paper's
    ``a2-only``, under that name, with a2-only's numbers."""
    common = ["paper", "--runs", "4", "--isam2-runs", "1", "--epochs", "20", "--workers", "1",
              "--no-progress"]  # fmt: skip
    for word in ("solo", "a2-only"):
        assert main([*common, "--estimators", f"ut-sci,{word}", "--out",
                     str(tmp_path / word)]) == 0  # fmt: skip
    rows = {w: pd.read_csv(tmp_path / w / "runs.csv.gz") for w in ("solo", "a2-only")}
    assert set(rows["solo"]["estimator"]) == {"ut-sci", "a2-only", "isam2"}  # isam2: the tables
    pd.testing.assert_frame_equal(rows["solo"], rows["a2-only"])


def test_a_default_team_run_says_nothing_it_need_not(tmp_path, capsys):
    # issue #29: a team's epochs.csv, built column by column, had pandas warn 61 times that
    # the frame was fragmented (each one printed as a coopfg warning)
    out = tmp_path / "quiet"
    assert main(["compare", "--agents", "4", "--runs", "2", "--epochs", "20", "--workers", "1",
                 "--no-progress", "--out", str(out)]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "fragmented" not in err and "warning" not in err, err
    assert len(pd.read_csv(out / "epochs.csv").columns) > 100  # enough to fragment a frame
    # nor that the links' max_range (no limit by default) was written as null: no limit is
    # null by design, not an infinity turned into null
    assert "note" not in err and "not finite" not in err, err
    links = json.loads((out / "run_info.json").read_text())["team"]["links"]
    assert len(links) == 6 and all(lk["max_range"] is None for lk in links)
    limited = tmp_path / "limited"
    assert main(["compare", "--agents", "2", "--max-range", "150", "--runs", "1", "--epochs",
                 "5", "--workers", "1", "--no-progress", "--out", str(limited)]) == 0  # fmt: skip
    links = json.loads((limited / "run_info.json").read_text())["team"]["links"]
    assert [lk["max_range"] for lk in links] == [150.0]


@pytest.mark.parametrize("argv", [["--agents", "3", "--one-way", "--topology", "chain"],
                                  ["--team", str(EXAMPLE)]])
def test_run_on_a_team_reports_every_agent_of_that_run(tmp_path, argv):
    """``coopfg run`` on a team: one run (seed, run index) of one estimator, each moving
    agent's metrics and the team's pooled, as the estimator gives them on that run made
    apart from the command line."""
    import numpy as np

    from coopfg.cli.options import _team_spec
    from coopfg.config import FilterConfig
    from coopfg.estimators.registry import make_estimator
    from coopfg.simulation.team import generate_team

    out = tmp_path / "one"
    assert main(["run", *argv, "--estimator", "central-ekf", "--seed", "4", "--run-index", "2",
                 "--epochs", "60", "--out", str(out)]) == 0  # fmt: skip
    got = json.loads((out / "metrics.json").read_text())
    assert (out / "trajectory.png").stat().st_size > 10_000
    m = got["metrics"]
    cfg = ScenarioConfig(epochs=60)
    ns = type("Args", (), {"team": None, "agents": None, "anchors": None, "topology": None,
                           "max_range": None, "direction": None, "comm_drop": None,
                           "prog": "test"})()  # fmt: skip
    if argv[0] == "--team":
        ns.team = EXAMPLE
    else:
        ns.agents, ns.direction, ns.topology = 3, "one-way", "chain"
    team = generate_team(_team_spec(ns, cfg), cfg, 4, [2])
    est = make_estimator("central-ekf", FilterConfig()).estimate(team)
    moving = [a for a in range(team.agents) if not team.static[a]]
    assert sorted(m["agents"]) == sorted(team.names[a] for a in moving)
    d = np.linalg.norm(est.x[0, :, 1:, :2] - team.truth[0, :, 1:, :2], axis=-1)
    for a in moving:
        assert np.isclose(m["agents"][team.names[a]]["rmse"], np.sqrt((d[a] ** 2).mean()))
    assert np.isclose(m["team"]["rmse"], np.sqrt((d[moving] ** 2).mean()))
    assert got["run_info"]["team"]["agents"][0]["name"] == team.names[0]


def test_run_on_a_team_refuses_a_class_that_is_no_estimator_with_one_line(tmp_path, capsys,
                                                                         monkeypatch):  # fmt: skip
    (tmp_path / "not_one.py").write_text(
        "class Mine:\n"
        "    name = 'mine'\n"
        "    summary = 'no subclass of Estimator'\n\n"
        "    def estimate(self, team):\n"
        "        return None\n")  # fmt: skip
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("COOPFG_ESTIMATORS", raising=False)
    out = tmp_path / "no"
    assert main(["run", "--agents", "3", "--estimator", "not_one:Mine", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--estimator" in err and "no subclass" in err and err.count("\n") == 0, err
    assert not out.exists()


def test_paper_on_a_team_bins_each_non_anchor_of_every_run_by_its_own_factors(tmp_path):
    """``coopfg paper --agents 3``: the pool drawn per run and agent, the five tables over
    the two non-anchors of every run, each level's figures those of its rows in runs.csv.gz
    (whose factors are the generator's), and iSAM2 on the documented subset."""
    import numpy as np

    from coopfg.runners.paper import TABLES, level_of, paper_table, pool_config
    from coopfg.simulation.team import generate_team, team_from_options

    out = tmp_path / "paper"
    assert main(["paper", "--agents", "3", "--topology", "chain", "--runs", "30",
                 "--isam2-runs", "3", "--epochs", "40", "--workers", "1", "--no-progress",
                 "--out", str(out)]) == 0  # fmt: skip
    runs = pd.read_csv(out / "runs.csv.gz")
    ut = runs[runs["estimator"] == "ut-sci"]
    assert sorted(set(ut["agent"])) == ["A2", "A3"] and len(ut) == 60
    assert set(runs["estimator"]) == {"ut-sci", "ut-ci", "naive-ut-kf", "naive-ekf",
                                      "central-ekf", "solo", "isam2"}  # fmt: skip
    assert sorted(set(runs.loc[runs["estimator"] == "isam2", "run"])) == [0, 10, 20]
    cfg = pool_config(epochs=40)
    team = generate_team(team_from_options(cfg, 3, 1, "chain", True), cfg, 0, range(30))
    a3 = ut[ut["agent"] == "A3"].sort_values("run")
    np.testing.assert_allclose(a3["z_pos"], team.z_pos[:, 2])
    np.testing.assert_allclose(a3["z_range"], team.z_range)
    np.testing.assert_allclose(a3["pos_offset"], team.pos_offset[:, 2])
    for spec in TABLES:
        table = pd.read_csv(out / f"{spec.name}.csv")
        assert table.iloc[0, 1:].sum() == 60, spec.name  # NumRuns: every agent-run once
        pd.testing.assert_frame_equal(table, paper_table(spec, ut), check_dtype=False)
        assert set(level_of(spec, ut)) <= set(spec.levels)
    text = (out / "paper_comparison.md").read_text()
    assert "a team of 3" in text and "resample whole runs" in text
    info = json.loads((out / "run_info.json").read_text())
    assert [a["name"] for a in info["team"]["agents"]] == ["A1", "A2", "A3"]


def test_a_teams_cost_of_decentralization_is_three_factors_that_multiply(tmp_path):
    """summary.md splits each decentralized filter's gap to isam2 at isam2-matched (the
    measurement set) and central-ekf-matched (filtering); the factors it prints multiply to
    the gap it prints (to their rounding)."""
    import re

    out = tmp_path / "cost"
    assert main(["compare", "--agents", "3", "--estimators",
                 "ut-sci,isam2,isam2-matched,central-ekf-matched", *SMALL,
                 "--out", str(out)]) == 0  # fmt: skip
    text = (out / "summary.md").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("- `others`"))
    pct = r"([+-]\d+\.\d)%"
    measured = float(re.search(r"measurement set, `isam2-matched`: " + pct, line).group(1))
    filtering = float(re.search(r"filtering, `central-ekf-matched`: " + pct, line).group(1))
    total, decentral = (float(v) for v in re.search(
        r"`ut-sci` " + pct + r" .*?of which decentralization " + pct, line).groups())
    product = (1 + measured / 100) * (1 + filtering / 100) * (1 + decentral / 100)
    assert abs(100 * (product - 1) - total) < 0.2, line


def _still_team(tmp_path) -> Path:
    path = tmp_path / "still.toml"
    path.write_text('[[agent]]\nname = "b1"\npath = "static"\nfix = "every"\n\n'
                    '[[agent]]\nname = "b2"\npath = "static"\nfix = "never"\n\n'
                    '[ranging]\ntopology = "all"\n')  # fmt: skip
    return path


@pytest.mark.parametrize("argv, needle", [
    (["paper", "--agents", "3", "--noise-levels", "fixed"], "--noise-levels"),
    (["paper", "--agents", "3", "--anchors", "3"], "no anchor"),
    (["paper", "--team", "STILL"], "no anchor"),
    (["run", "--team", "STILL"], "no agent of the team moves"),
])  # fmt: skip
def test_a_team_with_nothing_to_tabulate_or_estimate_gets_one_line(argv, needle, tmp_path,
                                                                    capsys):  # fmt: skip
    argv = [str(_still_team(tmp_path)) if a == "STILL" else a for a in argv]
    out = tmp_path / "o"
    small = ["--runs", "4", "--epochs", "20", "--workers", "1"] if argv[0] == "paper" else []
    assert main([*argv, *small, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and err.count("\n") == 0 and "Traceback" not in err, err
    assert not out.exists()


def test_paper_runs_isam2_once_where_it_is_also_an_estimator(tmp_path):
    out = tmp_path / "twice"
    assert main(["paper", "--agents", "3", "--runs", "8", "--isam2-runs", "4", "--estimators",
                 "ut-sci,isam2", "--epochs", "20", "--workers", "1", "--no-progress",
                 "--out", str(out)]) == 0  # fmt: skip
    runs = pd.read_csv(out / "runs.csv.gz")
    isam2 = runs[runs["estimator"] == "isam2"]
    assert len(isam2) == 16 and not isam2.duplicated(["run", "agent"]).any()
    reuse = pd.read_csv(out / "reuse_by_level.csv")
    assert (reuse["independent_runs"] <= 8).all() and (reuse["runs"] <= 16).all()
