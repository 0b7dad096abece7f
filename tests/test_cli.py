"""The command line as a user runs it: outputs, and one-line errors for bad input."""

import json
import subprocess
import sys

import pandas as pd
import pytest

SUMMARY_COLUMNS = [
    "estimator",
    "runs",
    "rmse_mean",
    "rmse_ci95",
    "rmse_median",
    "rmse_pooled",
    "anees_pos",
    "anees_pos_ci_lo",
    "anees_pos_ci_hi",
    "anees_pos_lo",
    "anees_pos_hi",
    "verdict",
    "consistent",
]


def coopfg(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "coopfg.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


@pytest.mark.parametrize(
    "args,option",
    [
        (["run", "--path", "hexagon"], "--path"),
        (["run", "--range-std", "-1"], "--range-std"),
        (["run", "--a2-fix-std", "-0.5"], "--a2-fix-std"),
        (["run", "--epochs", "0"], "--epochs"),
        (["compare", "--runs", "0"], "--runs"),
        (["run", "--estimator", "kalman"], "--estimator"),
        (["compare", "--estimators", "ut-sci,nope"], "--estimators"),
        (["compare", "--workers", "0"], "--workers"),
        (["run", "--q", "nan"], "--q"),
        (["paper", "--estimators", "a2-only"], "--estimators"),
        (["paper", "--runs", "0"], "--runs"),
        (["compare", "--engine", "fortran"], "--engine"),
    ],
    ids=lambda v: " ".join(v) if isinstance(v, list) else v,
)
def test_bad_input_is_one_line_naming_the_option(args, option, tmp_path):
    res = coopfg(*args, "--out", str(tmp_path / "o"))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert option in lines[0] and "must" in lines[0]
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()


def test_path_error_lists_the_allowed_paths(tmp_path):
    res = coopfg("run", "--path", "hexagon", "--out", str(tmp_path))
    for name in ("circle", "rectangle", "donut"):
        assert name in res.stderr


def test_run_writes_metrics_and_trajectory(tmp_path):
    res = coopfg(
        "run",
        "--estimator",
        "ut-sci",
        "--path",
        "donut",
        "--seed",
        "3",
        "--epochs",
        "80",
        "--out",
        str(tmp_path),
    )
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["metrics"]["path"] == "donut" and doc["metrics"]["rmse"] > 0
    assert doc["run_info"]["seed"] == 3
    assert doc["run_info"]["scenario"]["epochs"] == 80
    assert doc["run_info"]["versions"]["numpy"]
    assert (tmp_path / "trajectory.png").stat().st_size > 10_000


def test_compare_writes_the_contract(tmp_path):
    res = coopfg(
        "compare",
        "--runs",
        "6",
        "--epochs",
        "40",
        "--chunk-size",
        "4",
        "--no-progress",
        "--out",
        str(tmp_path),
    )
    assert res.returncode == 0, res.stderr
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert list(summary.columns[: len(SUMMARY_COLUMNS)]) == SUMMARY_COLUMNS
    from coopfg.estimators.registry import pair_estimators

    # the default set: every built-in (an estimator from outside coopfg runs when named)
    assert list(summary["estimator"]) == [*pair_estimators(), "pcrlb", "pcrlb-smoother"]
    assert (summary["runs"] == 6).all()
    isam2 = summary.set_index("estimator").loc["isam2"]
    assert isam2["rmse_vs_isam2"] == 1.0
    assert {"rmse_vs_isam2_lo", "rmse_vs_isam2_hi"} <= set(summary.columns)
    assert not {"seconds", "seconds_per_run"} & set(summary.columns)  # timings.csv has them
    timings = pd.read_csv(tmp_path / "timings.csv")
    assert list(timings["estimator"]) == list(summary["estimator"])
    assert (timings["seconds_per_run"] >= 0).all()
    filters = summary[~summary["estimator"].str.startswith("pcrlb")]
    from coopfg.evaluation.metrics import VERDICTS

    assert set(filters["verdict"]) <= set(VERDICTS)
    assert (filters["consistent"] == (filters["verdict"] == "consistent")).all()
    assert (filters["anees_pos_ci_lo"] <= filters["anees_pos"]).all()
    assert (summary["rmse_pooled"] >= summary["rmse_mean"] - 1e-12).all()  # Jensen
    text = (tmp_path / "summary.md").read_text()
    assert "Cost of information reuse" in text and "isam2-matched" in text
    assert "not a floor" in text  # geometric paths: the PCRLB is no floor there
    assert (tmp_path / "nees.png").exists() and (tmp_path / "summary.md").exists()
    info = json.loads((tmp_path / "run_info.json").read_text())
    assert info["seed"] == 0 and info["runs"] == 6 and info["scenario"]["epochs"] == 40
    assert "ut-sci" in res.stdout


def test_compare_results_do_not_depend_on_workers_or_chunks(tmp_path):
    common = [
        "compare",
        "--runs",
        "6",
        "--epochs",
        "30",
        "--no-progress",
        "--estimators",
        "ut-sci,a2-only",
    ]
    a = coopfg(*common, "--chunk-size", "6", "--out", str(tmp_path / "a"))
    b = coopfg(*common, "--chunk-size", "2", "--workers", "2", "--out", str(tmp_path / "b"))
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    ra = pd.read_csv(tmp_path / "a" / "runs.csv")
    rb = pd.read_csv(tmp_path / "b" / "runs.csv")
    pd.testing.assert_frame_equal(ra, rb)


def test_the_same_inputs_give_byte_identical_result_files(tmp_path):
    # timings live in timings.csv, provenance (clock, command) in run_info.json: every
    # other file is a result and must not differ by a byte
    common = ["compare", "--runs", "4", "--epochs", "30", "--no-progress",
              "--estimators", "ut-sci,ut-sci-radial,a2-only,isam2"]  # fmt: skip
    for d in ("a", "b"):
        assert coopfg(*common, "--out", str(tmp_path / d)).returncode == 0
    results = ["summary.csv", "summary.md", "runs.csv", "epochs.csv", "nees.png", "rmse.png"]
    for name in results:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    assert (tmp_path / "a" / "timings.csv").exists()


def test_baselines_install_under_the_projects_namespace(tmp_path):
    # outside the checkout, only coopfg.baselines exists: no top-level "baselines" package
    code = (
        "import importlib.util as u; import coopfg.baselines.isam2 as m; "
        "print(u.find_spec('baselines') is None, m.ISAM2Causal.name)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, timeout=120)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["True", "isam2"]


def test_run_md_records_the_command_main_was_given_not_the_scripts(tmp_path, monkeypatch):
    """``experiments/paper_tables.py`` calls ``main([...])``: RUN.md records those arguments,
    not the script's own (empty) command line."""
    from coopfg.cli import main

    monkeypatch.setattr(sys, "argv", ["experiments/paper_tables.py"])
    out = tmp_path / "p"
    argv = ["paper", "--runs", "10", "--isam2-runs", "2", "--epochs", "20", "--workers", "1",
            "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert f"\ncoopfg paper {' '.join(argv[1:])}\n" in (out / "RUN.md").read_text()


# --- help: every default shown, and the one the command uses ----------------------------

#: each subcommand, with what it requires to parse
HELP_COMMANDS = {
    ("run",): [],
    ("compare",): [],
    ("paper",): [],
    ("dataset", "mrclam"): ["--root", "r"],
    ("dataset", "plaza"): [],
    ("dataset", "events"): ["--root", "r"],
    ("dataset", "export"): ["mrclam", "--out", "o"],
    ("bench",): [],
}


def _subparser(parser, names):
    import argparse

    for name in names:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = action.choices[name]
    return parser


def _option_blocks(text: str) -> dict[str, str]:
    """Each option's help as one line, keyed by its first option string."""
    blocks, current = {}, None
    for line in text.splitlines():
        if line.startswith("  -"):
            current = line.split()[0].rstrip(",")
            blocks[current] = line.strip()
        elif current is not None and line.startswith("      "):
            blocks[current] += " " + line.strip()
        else:
            current = None
    return blocks


def _used_defaults(names, parsed):
    """Every option's value when it is not given: as the command resolves it (the scenario
    and filter settings through the configurations the command builds)."""
    from coopfg.cli.options import _configs
    from coopfg.runners.paper import pool_config

    out = dict(vars(parsed))
    if any(k.startswith("cfg_") for k in out) or names[0] in ("run", "compare", "paper"):
        base = pool_config().to_dict() if names == ("paper",) else None
        parsed.prog = "coopfg"
        scenario, filters = _configs(parsed, base)
        out |= {f"cfg_{k}": v for k, v in {**scenario.to_dict(), **filters.to_dict()}.items()}
    return out


@pytest.mark.parametrize("names", list(HELP_COMMANDS), ids=" ".join)
def test_help_shows_every_default_the_command_uses(names, monkeypatch):
    import argparse
    import re
    from pathlib import Path

    from coopfg.cli import build_parser

    monkeypatch.setenv("COLUMNS", "80")
    parser = build_parser()
    sub = _subparser(parser, names)
    blocks = _option_blocks(sub.format_help())
    used = _used_defaults(names, parser.parse_args([*names, *HELP_COMMANDS[names]]))
    checked = 0
    for action in sub._actions:
        if not action.option_strings or action.nargs == 0 or action.required:
            continue  # positionals, flags (off unless given), --help, what must be given
        value = used[action.dest]
        if value is None or value == "":
            continue  # no default: the help says what happens instead
        if action.dest in ("estimators", "workers"):
            continue  # resolved by the command (every estimator, one worker per CPU)
        shown = ",".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)
        if isinstance(value, Path):
            shown = str(value)
        block = blocks[action.option_strings[0]]
        assert "default" in block, block
        tail = block[block.rfind("default") :]
        assert re.search(rf"(?<![\w.-]){re.escape(shown)}(?![\w.-])", tail), (shown, block)
        checked += 1
    least = {"run": 40, "compare": 40, "paper": 40, "mrclam": 25, "plaza": 25, "events": 25}
    assert checked >= least.get(names[-1], 0), checked
    assert argparse.SUPPRESS not in sub.format_help()


def test_run_help_is_short(monkeypatch):
    from coopfg.cli import build_parser

    monkeypatch.setenv("COLUMNS", "80")
    text = _subparser(build_parser(), ("run",)).format_help()
    lines = text.splitlines()
    assert lines[0] == "usage: coopfg run [options]"  # not every option over 38 lines
    # was 208 (218 with the split rule); the team group adds 8, pf's two options 4,
    # --isam2-optimizer 3, --isam2-range-gate 4, --isam2-wildfire-threshold 3
    assert len(lines) <= 149, len(lines)
    assert "naive-ut-\n" not in text  # a name is never cut at its hyphen


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_every_result_file_gets_the_mode_the_umask_gives(tmp_path, umask, capsys):
    # run_info.json, metrics.json, calibration.json, sweep.json and the chunks were written
    # 0600 (a temporary file renamed into place) beside 0644 tables and figures
    import os
    from pathlib import Path

    from coopfg.cli import main

    example = Path(__file__).parent / "data" / "events_example"
    old = os.umask(umask)
    try:
        assert main(["run", "--epochs", "5", "--out", str(tmp_path / "run")]) == 0
        compare = ["compare", "--runs", "2", "--epochs", "5", "--estimators", "a2-only",
                   "--workers", "1", "--no-progress", "--out", str(tmp_path / "cmp")]  # fmt: skip
        assert main(compare) == 0
        assert main(["dataset", "events", "--root", str(example), "--calibrate-only",
                     "--out", str(tmp_path / "cal")]) == 0  # fmt: skip
    finally:
        os.umask(old)
    capsys.readouterr()
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    names = {p.name for p in files}
    for name in ("metrics.json", "trajectory.png", "run_info.json", "summary.csv",
                 "sweep.json", "00000.npz", "calibration.json", "calibration.md"):  # fmt: skip
        assert name in names, name
    modes = {str(p.relative_to(tmp_path)): oct(p.stat().st_mode & 0o777) for p in files}
    assert set(modes.values()) == {oct(0o666 & ~umask)}, modes
    assert not [p for p in files if p.name.endswith(".tmp")]


@pytest.mark.parametrize(
    "args,bad,near",
    [
        (["run", "--estimator", "isam"], "isam", "isam2"),
        (["run", "--estimator", "kalman"], "kalman", None),
        (["compare", "--estimators", "ut-sci,ut_sci_radial"], "ut_sci_radial", "ut-sci-radial"),
        (["compare", "--estimators", "UT-SCI"], "UT-SCI", "ut-sci"),
        (["paper", "--estimators", "ut-sci,naive-ekff"], "naive-ekff", "naive-ekf"),
        (["dataset", "plaza", "--estimators", "slo"], "slo", "solo"),
    ],
)
def test_an_unknown_estimator_is_named_with_the_nearest(args, bad, near, tmp_path, capsys):
    from coopfg.cli import main
    from coopfg.estimators.registry import available_estimators

    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    line = lines[0]
    assert f"there is no {bad!r}" in line and "must" in line, line
    if near is None:
        assert "none is close" in line and "--help" in line, line
    else:
        assert f"did you mean {near!r}?" in line, line
    # the bad name and the nearest, not the whole list again
    named = [n for n in available_estimators() if f"'{n}'" in line or f" {n}," in line]
    assert len(named) <= 1, line
    assert not (tmp_path / "o").exists()


@pytest.fixture
def saved_figures(monkeypatch):
    """Every figure saved, by file name, as it was when saved."""
    import matplotlib.figure

    saved = {}
    real = matplotlib.figure.Figure.savefig

    def keep(fig, path, *args, **kwargs):
        saved[getattr(path, "name", str(path))] = fig
        return real(fig, path, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    return saved


def _check_rmse_figure(fig, estimators: list[str], panels: int) -> None:
    from matplotlib.colors import to_hex

    axes = [ax for ax in fig.axes if ax.get_lines()]
    assert len(axes) == panels
    for ax in axes:
        lines = [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]
        assert [ln.get_label() for ln in lines] == estimators  # one line per estimator
        looks = {(to_hex(ln.get_color()), str(ln.get_linestyle()), str(ln.get_marker()))
                 for ln in lines}  # fmt: skip
        assert len(looks) == len(lines)  # no two alike
        colours = [to_hex(ln.get_color()) for ln in lines if not ln.get_label().startswith("pcrlb")]
        assert len(set(colours)) == len(colours)  # and each estimator its own colour
        markers = [ln.get_marker() for ln in lines if not ln.get_label().startswith("pcrlb")]
        assert all(m not in (None, "None", "") for m in markers)
        for ln in lines:
            if ln.get_label().startswith("pcrlb"):  # the references: black, thick, no marker
                assert to_hex(ln.get_color()) == "#000000" and ln.get_linewidth() >= 2
                assert ln.get_marker() in (None, "None", "")
        assert ax.get_ylabel() in ("", "position RMSE [m]")
    # the legend outside the axes, to their right: it covers no line
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)  # the figure was closed once saved
    canvas.draw()
    renderer = canvas.get_renderer()
    assert len(fig.legends) == 1
    box = fig.legends[0].get_window_extent(renderer)
    assert box.x0 >= max(ax.get_window_extent(renderer).x1 for ax in axes)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == estimators


def test_rmse_over_time_is_drawn_beside_nees(tmp_path, saved_figures, capsys):
    from coopfg.cli import main

    out = tmp_path / "pair"
    assert main(["compare", "--runs", "3", "--epochs", "20", "--workers", "1", "--no-progress",
                 "--out", str(out)]) == 0  # fmt: skip
    assert (out / "rmse.png").stat().st_size > 0 and (out / "nees.png").exists()
    estimators = list(pd.read_csv(out / "summary.csv")["estimator"])
    assert "pcrlb" in estimators and len(estimators) >= 10
    _check_rmse_figure(saved_figures["rmse.png"], estimators, panels=1)
    assert "(rmse.png)" in (out / "summary.md").read_text()
    team = tmp_path / "team"
    assert main(["compare", "--agents", "3", "--runs", "2", "--epochs", "20", "--workers", "1",
                 "--no-progress", "--out", str(team)]) == 0  # fmt: skip
    assert (team / "rmse.png").stat().st_size > 0
    estimators = list(dict.fromkeys(pd.read_csv(team / "summary.csv")["estimator"]))
    _check_rmse_figure(saved_figures["rmse.png"], estimators, panels=2)  # anchors, others
    assert "(rmse.png)" in (team / "summary.md").read_text()


def test_paper_of_one_run_works(tmp_path, capsys):
    # issue #29: `coopfg paper --runs 1` ended in KeyError: 'σ' (pandas cannot get a group
    # of one row by its label) and left its chunks behind
    from coopfg.cli import main

    out = tmp_path / "one"
    assert main(["paper", "--runs", "1", "--epochs", "10", "--workers", "1", "--no-progress",
                 "--out", str(out)]) == 0  # fmt: skip
    assert json.loads((out / "run_info.json").read_text())["isam2_runs"] == 1  # all there is
    table = pd.read_csv(out / "table_range_noise.csv").set_index("metric")
    assert table.loc["NumRuns"].sum() == 1  # the one run, in its level
    text = (out / "paper_comparison.md").read_text()
    assert text.count("**Verdict:** not enough runs to tell") == 5
    assert "Traceback" not in capsys.readouterr().err


def test_a_request_that_fails_while_working_leaves_no_chunks(tmp_path, monkeypatch, capsys):
    import coopfg.runners.paper as paper
    from coopfg.cli import main

    def broken(*args, **kwargs):
        raise KeyError("σ")

    monkeypatch.setattr(paper, "comparison_markdown", broken)  # after the sweep, a bug
    argv = ["paper", "--runs", "4", "--isam2-runs", "0", "--epochs", "5", "--chunk-size", "2",
            "--workers", "1", "--no-progress", "--out"]  # fmt: skip
    fresh = tmp_path / "fresh" / "out"
    with pytest.raises(KeyError):
        main([*argv, str(fresh)])
    assert not fresh.exists() and not (tmp_path / "fresh").exists()  # as before the request
    assert "removed the" in capsys.readouterr().err
    # a folder that was there: what it held stays, nothing of the failed request does
    kept = tmp_path / "kept"
    (kept / "notes").mkdir(parents=True)
    (kept / "notes" / "mine.txt").write_text("mine")
    with pytest.raises(KeyError):
        main([*argv, str(kept)])
    assert sorted(str(p.relative_to(kept)) for p in kept.rglob("*")) == ["notes", "notes/mine.txt"]
    # and the same folder then takes the request, once it works
    monkeypatch.undo()
    assert main([*argv, str(kept)]) == 0
    assert len(list((kept / "chunks").glob("*.npz"))) == 2


def test_every_estimator_runs_on_the_pair_the_teams_solo_as_a2_only(tmp_path):
    from coopfg.cli import main

    for word in ("solo", "a2-only"):
        assert main(["run", "--estimator", word, "--out", str(tmp_path / word)]) == 0
    solo, alone = (json.loads((tmp_path / w / "metrics.json").read_text())["metrics"]
                   for w in ("solo", "a2-only"))  # fmt: skip
    assert solo["rmse"] == alone["rmse"] and solo["anees_pos"] == alone["anees_pos"]
    assert solo["estimator"] == alone["estimator"] == "a2-only"  # the pair's name
