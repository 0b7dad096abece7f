"""The ``coopfg`` command line (DESIGN section 7). Thin: parse, validate, call the library.

Every scenario and filter setting is an option generated from its field in
:mod:`coopfg.config` (``range_std`` -> ``--range-std``), so help texts, allowed ranges and
error messages come from one place. Bad input ends in one line on stderr naming the
option and its allowed values, and exit status 2; never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

from coopfg.config import ConfigError, FilterConfig, ScenarioConfig, field_help
from coopfg.limits import RequestError
from coopfg.runners.sweep import SweepMismatch
from coopfg.runners.validation import MAX_WORKERS

EXIT_USAGE = 2


class UsageError(Exception):
    """A one-line message for the user; printed without a traceback."""


def _shown_default(action: argparse.Action) -> str | None:
    """An option's default as its help shows it; None where it has none worth showing (None,
    a flag's False, a default the command resolves)."""
    d = action.default
    if d is None or d is argparse.SUPPRESS or d == "" or action.nargs == 0:
        return None
    if isinstance(d, (list, tuple)):
        return ",".join(map(str, d))
    return str(d)


class _HelpFormatter(argparse.HelpFormatter):
    """Help a newcomer can scan: a one-line usage (the options are listed below it, each
    with its default where it has one) and options' help beside them, not under them."""

    def __init__(self, prog: str, indent_increment: int = 2, max_help_position: int = 30,
                 width: int | None = None) -> None:  # fmt: skip
        super().__init__(prog, indent_increment, max_help_position, width)

    def add_usage(self, usage, actions, groups, prefix=None):
        if usage is None:  # what must be given, then [options]
            must = []
            for a in actions:
                if not a.option_strings:
                    must.append(self._format_args(a, self._get_default_metavar_for_positional(a)))
                elif a.required:
                    metavar = self._format_args(a, self._get_default_metavar_for_optional(a))
                    must.append(f"{a.option_strings[0]} {metavar}")
            options = ["[options]"] if any(a.option_strings for a in actions) else []
            usage = " ".join(["%(prog)s", *options, *must])
        super().add_usage(usage, actions, groups, prefix)

    def _split_lines(self, text: str, width: int) -> list[str]:
        import textwrap

        # never inside a name: 'naive-ut-kf', not 'naive-ut-' and 'kf'
        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        import textwrap

        return textwrap.fill(" ".join(text.split()), width, initial_indent=indent,
                             subsequent_indent=indent, break_on_hyphens=False)  # fmt: skip

    def _get_default_metavar_for_optional(self, action: argparse.Action) -> str:
        if action.type in (Path, _out_path):
            return "DIR"
        return getattr(action.type, "metavar", None) or super()._get_default_metavar_for_optional(
            action
        )

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        shown = _shown_default(action)
        if shown is not None and "default" not in text:
            text += f" (default: {shown.replace('%', '%%')})"
        return text


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # argparse would print the usage block first
        # "argument --x: must be ..." -> "--x: must be ...", the style of every other message
        if message.startswith("argument "):
            message = message[len("argument ") :]
        raise UsageError(f"{self.prog}: error: {message}")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _bounded(kind: type, lo: float, hi: float, lo_open: bool = False, what: str = "a number"):
    """An argparse type: ``kind(text)``, finite, in [lo, hi] ((lo, hi] with ``lo_open``)."""
    fmt = (lambda v: str(v)) if kind is int else (lambda v: f"{v:g}")
    allowed = f"{what} {'>' if lo_open else '>='} {fmt(lo)} and <= {fmt(hi)}"

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {allowed} (got {text!r})") from None
        if (kind is float and not math.isfinite(v)) or v < lo or (lo_open and v == lo) or v > hi:
            raise argparse.ArgumentTypeError(f"must be {allowed} (got {text!r})")
        return v

    parse.metavar = "N" if kind is int else "X"  # as the help names the value
    return parse


def _bounded_int(lo: int, hi: int = 2**63 - 1):
    """A whole number in [lo, hi]."""
    return _bounded(int, lo, hi, what="a whole number")


def _bounded_float(lo: float, hi: float, lo_open: bool = False):
    """A finite number in [lo, hi] ((lo, hi] with ``lo_open``)."""
    return _bounded(float, lo, hi, lo_open)


#: runs of ``coopfg paper``'s pool that iSAM2 solves too, unless --isam2-runs says
PAPER_ISAM2_RUNS = 1000

#: Largest counts a request may name: runs per sweep, seeds and run indices (SeedSequence
#: entropy), worker processes.
MAX_RUNS = 10_000_000
MAX_SEED = 2**63 - 1


def _out_path(text: str) -> Path:
    """An output path: a name, never the empty string (which would mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must name a directory (got {text!r})")
    return Path(text)


#: in ``--estimators``, the command's default set (every built-in one), to add one's own to
ALL_ESTIMATORS = "all"


def _estimator_list(text: str, teams: bool = False) -> list[str]:
    """A comma-separated list of estimators: built-in names, installed ones
    (``coopfg.estimators`` entry points), ``module:Class`` for a class on the import path
    (:mod:`coopfg.estimators.registry`), and ``all`` for the command's default set (with
    ``teams``, the command checks each against the mode it runs in)."""
    from coopfg.estimators.registry import EstimatorError, resolve

    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"must be a comma-separated list of estimators "
                                         f"(got {text!r}; --help lists them)")  # fmt: skip
    out = []
    for name in names:
        try:
            out.append(name if name == ALL_ESTIMATORS else resolve(name))
        except EstimatorError as err:
            raise argparse.ArgumentTypeError(_unknown_estimator(name, err)) from None
        if not teams:
            _refuse_team_only(out[-1])
    return list(dict.fromkeys(out))


def _refuse_team_only(name: str) -> None:
    from coopfg.estimators.registry import available_estimators, team_estimators

    if name in team_estimators() and name not in available_estimators():
        raise argparse.ArgumentTypeError(f"must name the pair's estimators: {name!r} runs on "
                                         "teams only (--help lists the pair's)")  # fmt: skip


def _unknown_estimator(name: str, err: Exception) -> str:
    """The line for a word that is no estimator here (the registry's: the nearest name, a
    typo's fix, rather than every one; ``--help`` lists those), or for a class of the
    user's that is none."""
    return f"must name estimators: {err}"


def _pair_or_team_estimator_list(text: str) -> list[str]:
    return _estimator_list(text, teams=True)


def _estimator_name(text: str) -> str:
    names = _estimator_list(text)
    if len(names) != 1 or names[0] == ALL_ESTIMATORS:
        raise argparse.ArgumentTypeError(f"must name one estimator (got {text!r})")
    return names[0]


def _name_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"must be comma-separated agent names (got {text!r})")
    return names


def _robot_list(text: str) -> list[int]:
    try:
        robots = [int(n) for n in text.split(",")]
    except ValueError:
        robots = []
    if not robots or len(set(robots)) != len(robots):
        raise argparse.ArgumentTypeError(
            f"must be different robot numbers, comma-separated, e.g. 1,2,3 (got {text!r})"
        )
    return robots


#: option groups of their own within a configuration's (field name prefix: title)
_SUBGROUPS = {"odom_q_": "unicycle odometry", "init_heading": "unicycle odometry",
              "isam2_": "iSAM2 (the graph estimators)"}  # fmt: skip
#: an option's value, as its help names it
_METAVARS = {"int": "N", "float": "X"}


def _add_config_options(
    parser: argparse.ArgumentParser, cls: type, title: str, shown: dict | None = None
) -> None:
    """An option per field of ``cls``, its help showing the default the command uses: the
    parser's own (``set_defaults``), else ``shown`` (a command's base, say the paper's
    pool), else the field's."""
    groups = {title: parser.add_argument_group(title)}
    for f in dataclasses.fields(cls):
        meta = f.metadata
        sub = next((t for k, t in _SUBGROUPS.items() if f.name.startswith(k)), None)
        name = f"{title}: {sub}" if sub else title
        if name not in groups:
            groups[name] = parser.add_argument_group(name)
        group = groups[name]
        if f.type == "bool":
            group.add_argument(
                _flag(f.name),
                dest=f"cfg_{f.name}",
                action="store_true",
                default=argparse.SUPPRESS,
                help=meta["help"],
            )
            continue
        kind = {"int": int, "float": float}.get(f.type, str)
        default = parser.get_default(f"cfg_{f.name}")
        group.add_argument(
            _flag(f.name),
            dest=f"cfg_{f.name}",
            type=kind,
            default=argparse.SUPPRESS,
            metavar=_METAVARS.get(f.type, "NAME"),
            help=field_help(f, (shown or {}).get(f.name) if default is None else default),
        )


def _configs(
    args: argparse.Namespace, scenario_base: dict | None = None
) -> tuple[ScenarioConfig, FilterConfig]:
    """The configurations: ``scenario_base`` (default: ScenarioConfig's defaults) with the
    options given on the command line on top."""
    given = {k[4:]: v for k, v in vars(args).items() if k.startswith("cfg_")}
    out = []
    for cls, base in ((ScenarioConfig, scenario_base or {}), (FilterConfig, {})):
        names = {f.name for f in dataclasses.fields(cls)}
        try:
            out.append(cls(**{**base, **{k: v for k, v in given.items() if k in names}}))
        except ConfigError as err:
            raise UsageError(f"{args.prog}: error: {err.with_name(_flag(err.name))}") from None
    return out[0], out[1]


def build_parser() -> argparse.ArgumentParser:
    from coopfg.datasets.scenario import (
        RECORDING_INIT_HEADING_STD,
        RECORDING_RANGE_GATE,
        RECORDING_RESTART_CHECK,
    )
    from coopfg.datasets.scenario import SAME_EPOCH as MIN_EVENT_GAP
    from coopfg.estimators.registry import available_estimators

    names = ", ".join(available_estimators())
    p = _Parser(
        prog="coopfg", description="Cooperative localization with only inter-vehicle ranging."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="one run of one estimator: metrics.json and trajectory.png")
    run.add_argument("--estimator", default="ut-sci", type=_estimator_name, metavar="NAME",
                     help=f"one of {names}")  # fmt: skip
    run.add_argument("--seed", type=_bounded_int(0, MAX_SEED), default=0, metavar="N",
                     help="seed, >= 0")  # fmt: skip
    run.add_argument("--run-index", type=_bounded_int(0, MAX_SEED), default=0, metavar="N",
                     help="run index within the seed, >= 0")  # fmt: skip
    run.add_argument("--out", type=_out_path, default=Path("out/run"), metavar="DIR",
                     help="output directory")  # fmt: skip
    _add_config_options(run, ScenarioConfig, "scenario")
    _add_config_options(run, FilterConfig, "filters")

    cmp = sub.add_parser(
        "compare", help="every estimator on the same runs: summary.csv/.md, nees.png, rmse.png"
    )
    _add_execution_options(cmp, runs_default=500, out_default="out/compare", chunk_default=50)
    _add_estimators_option(cmp, teams=True)
    _add_team_options(cmp)
    _add_config_options(cmp, ScenarioConfig, "scenario")
    _add_config_options(cmp, FilterConfig, "filters")

    from coopfg.runners.paper import CALIBRATED, DEFAULT_ESTIMATORS, pool_config

    pap = sub.add_parser(
        "paper",
        help="the paper's randomized pool: its five tables, figures, paper_comparison.md",
        description="Scenario defaults are the pool's: --noise-levels pool --path random "
        + " ".join(f"{_flag(k)} {v}" for k, v in CALIBRATED.items())
        + " (calibrated); any scenario option overrides them.",
    )
    _add_execution_options(pap, runs_default=40000, out_default="out/paper", chunk_default=1000)
    pap.add_argument(
        "--estimators",
        type=_estimator_list,
        default=list(DEFAULT_ESTIMATORS),
        help="estimators over the whole pool (must include ut-sci; default, and 'all': "
        + ",".join(DEFAULT_ESTIMATORS)
        + "; an installed one, or your own as module:Class)",
    )
    pap.add_argument(
        "--isam2-runs",
        type=_bounded_int(0),
        default=None,
        help="runs of the pool (every k-th) that iSAM2 also solves, for the cost of "
        f"information reuse per level (0: none; default: {PAPER_ISAM2_RUNS}, or every run "
        "where --runs is fewer)",
    )
    _add_config_options(pap, ScenarioConfig, "scenario", pool_config().to_dict())
    _add_config_options(pap, FilterConfig, "filters")

    ds = sub.add_parser(
        "dataset",
        help="recorded data through every estimator: summary.csv/.md, trajectory.png, nees.png, "
        "rmse.png",
    )
    dsub = ds.add_subparsers(dest="dataset", required=True, metavar="DATASET")
    mr = dsub.add_parser(
        "mrclam", help="UTIAS MR.CLAM: two of its robots (--a1, --a2) or a team (--agents)"
    )
    mr.add_argument("--root", type=Path, required=True, help="directory of an MR.CLAM dataset")
    mr.add_argument(
        "--a1", type=_bounded_int(1, 10**9), default=None, help="robot in A1's role (1-5)"
    )
    mr.add_argument(
        "--a2", type=_bounded_int(1, 10**9), default=None, help="robot in A2's role (1-5)"
    )
    mr.add_argument("--agents", type=_robot_list, default=None,
                    help="a team of these robots, e.g. 1,2,3,4,5 (instead of --a1/--a2)")
    mr.add_argument("--anchors", type=_robot_list, default=None,
                    help="with --agents: the robots that get a fix every --a1-fix-period "
                    "(default: the first; the others get A2's sporadic fixes)")
    pl = dsub.add_parser(
        "plaza", help="a Plaza range-only dataset shipped with gtsam: the pair, or the team "
        "with its beacons (--beacons)"
    )  # fmt: skip
    pl.add_argument("--name", default="Plaza1", help="dataset name (default Plaza1)")
    pl.add_argument(
        "--beacon",
        type=_bounded_int(0, 10**9),
        default=None,
        help="beacon in A1's role (default: the one with the most ranges)",
    )
    pl.add_argument("--beacons", default=None, metavar="all|ID,ID",
                    help="a team: the robot and these beacons (or all), each a static anchor")
    ev = dsub.add_parser(
        "events", help="any recording in the generic events format (README, 'Recordings')"
    )
    ev.add_argument("--root", type=Path, required=True,
                    help="directory with truth.csv, ranges.csv [odometry, fixes, agents].csv")
    ev.add_argument("--agents", type=_name_list, default=None,
                    help="these agents, comma-separated (default: all)")
    ev.add_argument("--anchors", type=_name_list, default=None,
                    help="the agents that get a fix every --a1-fix-period (default: the "
                    "static ones and those whose recorded fixes come that often, else the "
                    "first); with fixes.csv the fixes are the recorded ones")
    ex = dsub.add_parser(
        "export", help="write a recording (mrclam, plaza or events) in the events format"
    )
    ex.add_argument("source", choices=("mrclam", "plaza", "events"), help="what to export")
    ex.add_argument("--root", type=Path, default=None, help="the MR.CLAM or events directory")
    ex.add_argument("--name", default="Plaza1", help="the Plaza dataset (default Plaza1)")
    ex.add_argument("--agents", type=_robot_list, default=None,
                    help="mrclam: the robots (default: all five)")
    ex.add_argument("--out", type=_out_path, required=True, help="the directory to write")
    for d in (mr, pl, ev):
        _add_link_options(d, "a team: ")
        d.add_argument("--no-progress", action="store_true", help="no progress bar (a team)")
    for d, out in ((mr, "out/mrclam"), (pl, "out/plaza"), (ev, "out/events")):
        d.add_argument("--out", type=_out_path, default=Path(out), help="output directory")
        d.add_argument(
            "--runs",
            type=_bounded_int(1, 100_000),
            default=20,
            help="runs (synthetic fix noise, initial errors; 1 to 100000)",
        )
        d.add_argument("--seed", type=_bounded_int(0, MAX_SEED), default=0, help="seed (>= 0)")
        d.add_argument(
            "--start",
            type=_bounded_float(0, 1e7),
            default=0.0,
            help="window start, seconds after the data start (>= 0)",
        )
        d.add_argument(
            "--duration",
            type=_bounded_float(0, 1e7, lo_open=True),
            default=None,
            help="window length [s] (> 0; default: all)",
        )
        d.add_argument(
            "--a1-fix-period",
            type=_bounded_float(MIN_EVENT_GAP, 1e6),
            default=1.0,
            help=f"[s] between A1's fixes (>= {MIN_EVENT_GAP:g}: closer events share an epoch)",
        )
        d.add_argument(
            "--a1-fix-std",
            type=_bounded_float(0, 1000, True),
            default=0.05,
            help="A1 fix noise [m]",
        )
        d.add_argument(
            "--a2-fix-gap",
            default="60,120",
            help=f"MIN,MAX [s] between A2's sporadic fixes ({MIN_EVENT_GAP:g} <= MIN <= MAX)",
        )
        d.add_argument(
            "--a2-fix-std", type=_bounded_float(0, 1000, True), default=0.5, help="A2 fix noise [m]"
        )
        d.add_argument(
            "--a2-outages",
            default="",
            help="START-END[,START-END...] windows [s after the start] without A2 fixes, "
            "e.g. 100-400 (with --a2-fix-gap 1,1: fixes every second except there)",
        )
        d.add_argument(
            "--range-std",
            type=_bounded_float(0, 1000, True),
            default=None,
            help="range noise the filters are told [m] (default: measured on the dataset)",
        )
        d.add_argument(
            "--range-scale",
            type=_bounded_float(0.1, 10),
            default=None,
            help="divide the recorded ranges by this (default: measured on the dataset)",
        )
        d.add_argument(
            "--q", type=_bounded_float(0, 100, True), default=0.01, help="CV density [m^2/s^3]"
        )
        d.add_argument(
            "--init-heading-std",
            type=_bounded_float(0, 3.2, True),
            default=RECORDING_INIT_HEADING_STD,
            help="the heading prior at a start [rad]: the robot is assumed to know its initial "
            "heading to within this (one std; drawn: truth plus N(0, std^2)); default "
            f"{RECORDING_INIT_HEADING_STD:g}",
        )
        for name, unit, hi in (
            ("forward", "m^2/s", 100), ("lateral", "m^2/s", 100), ("turn", "rad^2/s", 10)
        ):  # fmt: skip
            d.add_argument(
                f"--odom-q-{name}",
                type=_bounded_float(0, hi, True),
                default=None,
                help=f"unicycle model: odometry {name} noise density [{unit}] "
                "(default: measured on the dataset, see reports/real_data.md)",
            )
        d.add_argument(
            "--sensor-models", default=None, metavar="cross-fitted|in-sample|family|FILE",
            help="the range and odometry models the filters are told (written to "
            "calibration.json/.md): cross-fitted (default: the window split at its middle, "
            "each half run with models measured against the truth on the rest of the "
            "recording), in-sample (a diagnostic: measured on the whole recording, the "
            "evaluated window included), the dataset family's fixed defaults, or a saved "
            "calibration.json (measured on another recording); --range-std, --range-scale "
            "and --odom-q-* override them",
        )  # fmt: skip
        d.add_argument("--calibrate-only", action="store_true",
                       help="measure the sensor models on the window (--start/--duration; "
                       "the whole recording by default), in sample: it evaluates nothing, so "
                       "they judge nothing; write calibration.json/.md to --out (to apply to "
                       "another recording with --sensor-models FILE) and run no "
                       "estimator")  # fmt: skip
        d.set_defaults(cfg_range_gate=RECORDING_RANGE_GATE,
                       cfg_isam2_relinearization_check="partial",
                       cfg_isam2_restart_check=RECORDING_RESTART_CHECK,
                       cfg_isam2_descent_check=RECORDING_RESTART_CHECK)
        if d is not ev:
            d.set_defaults(cfg_motion="unicycle")
        d.description = (
            "Here --motion defaults to unicycle (the recording's odometry drives every "
            "estimator; for events, where every moving agent has odometry, else cv); the "
            "sensor models the filters are told are measured on the recording at hand, "
            "cross-fitted: each half of the window is judged with models measured on the rest "
            "of the recording, the second as it continues from the window's start "
            "(--sensor-models); each run starts from a synthetic fix, velocity "
            "zero and a heading prior (--init-heading-std); the outlier gate is on "
            f"(--range-gate {RECORDING_RANGE_GATE:g}; 0 turns it off), iSAM2 checks for "
            "relinearization from the top of its tree "
            "(--isam2-relinearization-check partial) and re-solves in batch after an A2 fix "
            f"that disagrees with it (--isam2-restart-check {RECORDING_RESTART_CHECK:g}) and "
            "after an epoch whose updates raised the graph's error "
            f"(--isam2-descent-check {RECORDING_RESTART_CHECK:g})."
        )
        _add_estimators_option(d, teams=True)
        motion = {} if d is not ev else {"motion": "unicycle where every moving agent has "
                                                   "odometry, else cv"}  # fmt: skip
        _add_config_options(d, FilterConfig, "filters", motion)

    ben = sub.add_parser("bench", help="throughput of every estimator, as one JSON object")
    ben.add_argument("--quick", action="store_true", help="a quarter of the work (noisier)")
    ben.add_argument("--out", type=_out_path, default=None, metavar="FILE",
                     help="also write the JSON to this file")  # fmt: skip
    return p


def _add_estimators_option(parser: argparse.ArgumentParser, teams: bool = False) -> None:
    """``--estimators``; with ``teams`` (compare) the default is resolved by the command:
    every pair estimator, or every team estimator for a team."""
    from coopfg.estimators.registry import available_estimators, team_estimators

    names = ", ".join(available_estimators())
    if teams:
        parser.add_argument(
            "--estimators",
            type=_pair_or_team_estimator_list,
            default=None,
            help=f"comma-separated estimators: of {names} (default: all), on a team of "
            + ", ".join(team_estimators())
            + "; 'all', an installed one, or your own as module:Class",
        )
        return
    parser.add_argument(
        "--estimators",
        type=_estimator_list,
        default=None,
        help=f"comma-separated estimators: of {names}, 'all' (the default), an installed "
        "one, or your own as module:Class",
    )


def _add_team_options(parser: argparse.ArgumentParser) -> None:
    from coopfg.simulation.team import MAX_AGENTS, TOPOLOGIES

    team = parser.add_argument_group("teams (README, 'Teams'); without them, the paper's pair")
    team.add_argument("--team", type=Path, default=None, metavar="FILE",
                      help="a team written in a TOML file")
    team.add_argument("--agents", type=_bounded_int(2, MAX_AGENTS), default=None,
                      help=f"a team of N agents A1..AN (2 to {MAX_AGENTS})")
    team.add_argument("--anchors", type=_bounded_int(0, MAX_AGENTS), default=None,
                      help="how many of them (the first) get a fix every epoch (default 1)")
    team.add_argument("--topology", choices=TOPOLOGIES, default=None,
                      help="which pairs range: " + ", ".join(TOPOLOGIES) + " (default all)")
    team.add_argument("--max-range", type=_bounded_float(0, 1e9, lo_open=True), default=None,
                      help="no range beyond this true distance [m] (default: any)")
    _add_link_options(team)
    parser.set_defaults(direction=None)


def _add_link_options(group, prefix: str = "") -> None:
    """--mutual | --one-way (dest ``direction``) and --comm-drop, on a parser or a group."""
    way = group.add_mutually_exclusive_group()
    way.add_argument("--mutual", dest="direction", action="store_const", const="mutual",
                     help=prefix + "both ends fuse each range (default)")
    way.add_argument("--one-way", dest="direction", action="store_const", const="one-way",
                     help=prefix + "only the agent that measured a range fuses it")
    group.add_argument("--comm-drop", type=_bounded_float(0, 1), default=None,
                       help=prefix + "probability that a broadcast is lost, per link and epoch "
                       "(default 0)")


def _team_spec(args: argparse.Namespace, scenario_cfg):
    """The team of ``--team FILE`` or ``--agents N ...``; None for the pair."""
    from coopfg.simulation.team import team_from_options
    from coopfg.simulation.teamfile import TeamFileError, read_team_file

    shaping = {"--anchors": args.anchors, "--topology": args.topology,
               "--max-range": args.max_range, "--mutual/--one-way": args.direction,
               "--comm-drop": args.comm_drop}  # fmt: skip
    if args.team is not None and args.agents is not None:
        raise UsageError(f"{args.prog}: error: --team and --agents: give one of them")
    if (args.team is not None or args.agents is not None) and scenario_cfg.noise_levels == "pool":
        raise UsageError(f"{args.prog}: error: --noise-levels: 'pool' is the paper's pair "
                         "experiment; a team uses 'fixed'")  # fmt: skip
    if args.team is not None:
        given = [k for k, v in shaping.items() if v is not None]
        if given:
            raise UsageError(f"{args.prog}: error: {given[0]}: the team file says it "
                             "(--team); give it there")  # fmt: skip
        try:
            return read_team_file(args.team, scenario_cfg)
        except TeamFileError as err:
            raise UsageError(f"{args.prog}: error: --team: {err}") from None
    if args.agents is None:
        given = [k for k, v in shaping.items() if v is not None]
        if given:
            raise UsageError(f"{args.prog}: error: {given[0]}: needs --agents N (or --team FILE)")
        return None
    anchors = 1 if args.anchors is None else args.anchors
    if anchors > args.agents:
        raise UsageError(f"{args.prog}: error: --anchors: must be <= --agents ({args.agents}) "
                         f"(got {anchors})")  # fmt: skip
    return team_from_options(
        scenario_cfg, args.agents, anchors, args.topology or "all",
        (args.direction or "mutual") == "mutual",
        float("inf") if args.max_range is None else args.max_range,
        0.0 if args.comm_drop is None else args.comm_drop,
    )  # fmt: skip


def _add_execution_options(parser, runs_default: int, out_default: str, chunk_default: int) -> None:
    parser.add_argument(
        "--runs",
        type=_bounded_int(1, MAX_RUNS),
        default=runs_default,
        help=f"number of runs (1 to {MAX_RUNS})",
    )
    parser.add_argument("--seed", type=_bounded_int(0, MAX_SEED), default=0, help="seed (>= 0)")
    parser.add_argument(
        "--workers",
        type=_bounded_int(1, MAX_WORKERS),
        default=None,
        help=f"local worker processes (1 to {MAX_WORKERS}, never more than the chunks; "
        "default: one per CPU)",
    )
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDR",
        help="address of a running dask.distributed scheduler (instead of --workers)",
    )
    parser.add_argument(
        "--chunk-size",
        type=_bounded_int(1, MAX_RUNS),
        default=chunk_default,
        help="runs per task (>= 1)",
    )
    parser.add_argument(
        "--out", type=_out_path, default=Path(out_default), help="output directory (resumable)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _sweep_info(args, scenario_cfg, filter_cfg, wall: float, **extra) -> dict:
    """Provenance of a sweep: its settings, configuration, seed, versions, run time."""
    from coopfg.tools.provenance import run_info

    return run_info(
        seed=args.seed,
        runs=args.runs,
        estimators=list(args.estimators),
        workers=args.workers,
        scheduler=args.scheduler,
        chunk_size=args.chunk_size,
        wall_seconds=wall,
        scenario=scenario_cfg.to_dict(),
        filters=filter_cfg.to_dict(),
        **extra,
    )


def _resolve_workers(args: argparse.Namespace, epochs: int) -> None:
    """--workers / --scheduler, checked before any work: a well-formed scheduler address
    that answers, local workers capped at the chunk count, chunks that fit in memory."""
    from coopfg.runners.validation import reach_scheduler, scheduler_address, sweep_size

    if args.scheduler is not None and args.workers is not None:
        raise UsageError(f"{args.prog}: error: --scheduler and --workers: give one of them")
    chunks = -(-args.runs // args.chunk_size)
    if args.scheduler is not None:
        args.scheduler = scheduler_address(args.scheduler)
        args.workers = 1
    elif args.workers is None:
        args.workers = os.cpu_count() or 1
    args.workers = min(args.workers, chunks)
    sweep_size(args.runs, epochs, args.chunk_size, args.workers)
    if args.scheduler is not None:
        reach_scheduler(args.scheduler)


def cmd_run(args: argparse.Namespace) -> int:
    import numpy as np

    from coopfg.estimators.registry import make_estimator
    from coopfg.evaluation.metrics import evaluate
    from coopfg.simulation.scenario import generate
    from coopfg.tools.plotting import plot_run
    from coopfg.tools.provenance import run_info, write_json_atomic

    scenario_cfg, filter_cfg = _configs(args)
    _claim_output(args)
    sc = generate(scenario_cfg, args.seed, [args.run_index])
    t0 = time.perf_counter()
    est = make_estimator(args.estimator, filter_cfg).estimate(sc)
    seconds = time.perf_counter() - t0
    m = evaluate(est, sc)
    K = sc.epochs
    metrics = {
        "estimator": args.estimator,
        "path": str(sc.path_names()[0]),
        "rmse": float(m.rmse[0]),
        "mean_error": float(m.mean_error[0]),
        "median_error": float(m.median_error[0]),
        "max_error": float(m.max_error[0]),
        "anees_pos": float(m.nees_pos_sum[1:].sum() / K),
        "anees_full": float(m.nees_full_sum[1:].sum() / K),
        "anis_range": float(m.nis_run[0]) if np.isfinite(m.nis_run[0]) else None,
        "skipped": est.skipped,
        "seconds": seconds,
    }
    info = run_info(
        seed=args.seed,
        run_index=args.run_index,
        estimator=args.estimator,
        scenario=scenario_cfg.to_dict(),
        filters=filter_cfg.to_dict(),
    )
    write_json_atomic(args.out / "metrics.json", {"metrics": metrics, "run_info": info})
    plot_run(
        sc,
        est,
        0,
        args.out / "trajectory.png",
        f"{args.estimator} on {metrics['path']}: RMSE {metrics['rmse']:.2f} m",
    )
    print(json.dumps(metrics, indent=2))
    print(f"wrote {args.out / 'metrics.json'} and {args.out / 'trajectory.png'}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from coopfg.reports.comparison import display_table, write_comparison
    from coopfg.runners.montecarlo import run_monte_carlo
    from coopfg.tools.provenance import write_json_atomic

    scenario_cfg, filter_cfg = _configs(args)
    team = _team_spec(args, scenario_cfg)
    if team is not None:
        return _compare_team(args, team, scenario_cfg, filter_cfg)
    args.estimators = _pair_estimators(args)
    _resolve_workers(args, scenario_cfg.epochs)
    _claim_output(args)
    t0 = time.perf_counter()
    result = run_monte_carlo(
        scenario_cfg,
        filter_cfg,
        args.estimators,
        args.runs,
        seed=args.seed,
        chunk_size=args.chunk_size,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
        directory=args.out,
    )
    wall = time.perf_counter() - t0
    info = _sweep_info(args, scenario_cfg, filter_cfg, wall)
    summary = write_comparison(result, args.out, info)
    write_json_atomic(args.out / "run_info.json", info)
    print(display_table(summary, result.timings()).to_markdown(index=False))
    print(f"\n{args.runs} runs in {wall:.1f} s; wrote {args.out}/summary.csv, summary.md, "
          "nees.png, rmse.png")  # fmt: skip
    return 0


def _compare_team(args, team, scenario_cfg, filter_cfg) -> int:
    """``coopfg compare`` on a team: every team estimator on the same runs."""
    from coopfg.reports.comparison import display_table
    from coopfg.reports.team_comparison import write_team_comparison
    from coopfg.runners.team import run_team_monte_carlo
    from coopfg.tools.provenance import write_json_atomic

    args.estimators = _team_estimators(args)
    _resolve_workers(args, scenario_cfg.epochs * len(team.agents))
    _claim_output(args)
    t0 = time.perf_counter()
    result = run_team_monte_carlo(
        team, scenario_cfg, filter_cfg, args.estimators, args.runs, seed=args.seed,
        chunk_size=args.chunk_size, workers=args.workers, scheduler=args.scheduler,
        progress=not args.no_progress, directory=args.out,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    info = _sweep_info(args, scenario_cfg, filter_cfg, wall, team=team.to_dict())
    summary = write_team_comparison(result, args.out, info)
    write_json_atomic(args.out / "run_info.json", info)
    shown = summary[summary["agent"].isin(["anchors", "others", "team"])]
    table = display_table(shown.drop(columns="agent"), result.timings())
    table.insert(1, "agent", shown["agent"].to_numpy())
    print(table.to_markdown(index=False))
    print(f"\n{args.runs} runs of a team of {len(team.agents)} in {wall:.1f} s; wrote "
          f"{args.out}/summary.csv (one row per estimator and agent), summary.md, nees.png, "
          "rmse.png")  # fmt: skip
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
    from coopfg.runners.paper import comparison_markdown, pool_config, run_paper
    from coopfg.tools.provenance import write_json_atomic

    scenario_cfg, filter_cfg = _configs(args, pool_config().to_dict())
    from coopfg.runners.paper import DEFAULT_ESTIMATORS

    args.estimators = _expand_all(args.estimators, list(DEFAULT_ESTIMATORS))
    if "ut-sci" not in args.estimators:
        raise UsageError(
            f"{args.prog}: error: --estimators: must include ut-sci (the paper's tables)"
        )
    if args.isam2_runs is None:
        args.isam2_runs = min(PAPER_ISAM2_RUNS, args.runs)
    if args.isam2_runs > args.runs:
        raise UsageError(
            f"{args.prog}: error: --isam2-runs: must be <= --runs ({args.runs}) "
            f"(got {args.isam2_runs})"
        )
    _resolve_workers(args, scenario_cfg.epochs)
    _claim_output(args)
    t0 = time.perf_counter()
    res = run_paper(
        args.out,
        scenario_cfg,
        filter_cfg,
        args.seed,
        args.runs,
        tuple(args.estimators),
        args.isam2_runs,
        args.chunk_size,
        args.workers,
        args.scheduler,
        not args.no_progress,
    )
    wall = time.perf_counter() - t0
    header = [
        "# The paper's tables beside ours",
        "",
        f"{args.runs} runs of {scenario_cfg.epochs} epochs, seed {args.seed}; the tables are "
        "`ut-sci`'s (those of the other estimators are in `estimators/`). Scenario: "
        + ", ".join(f"{k}={v}" for k, v in scenario_cfg.to_dict().items())
        + ". The command and its run time are in `RUN.md`.",
    ]
    (args.out / "paper_comparison.md").write_text(
        comparison_markdown(res["ours"], res["pooled_mean"], header, res["ut_sci_runs"])
    )
    info = _sweep_info(
        args,
        scenario_cfg,
        filter_cfg,
        wall,
        isam2_runs=args.isam2_runs,
        estimator_seconds=res["seconds"],
    )
    write_json_atomic(args.out / "run_info.json", info)
    per_estimator = ", ".join(f"{k} {v:.1f} s" for k, v in res["seconds"].items())
    (args.out / "RUN.md").write_text(
        f"# How this was made\n\n```\ncoopfg paper {' '.join(_paper_argv(args))}\n```\n\n"
        f"Wall time {wall:.1f} s on {_where(args)} (a resumed sweep counts only its last "
        f"part). Compute time per estimator, summed over chunks: {per_estimator}. "
        "Configuration, seed and package versions: `run_info.json`.\n"
    )
    print((args.out / "paper_comparison.md").read_text().split("## ")[0])
    print(f"{args.runs} runs in {wall:.1f} s; wrote {args.out}")
    return 0


def _where(args: argparse.Namespace) -> str:
    return f"scheduler {args.scheduler}" if args.scheduler else f"{args.workers} local workers"


def _paper_argv(args: argparse.Namespace) -> list[str]:
    """The command's own arguments, for the record (those :func:`main` parsed)."""
    argv = list(getattr(args, "argv", sys.argv[1:]))
    return argv[1:] if argv[:1] == ["paper"] else argv


def _fix_gap(args: argparse.Namespace) -> tuple[float, float]:
    """--a2-fix-gap MIN,MAX: finite seconds, a minimum gap between events <= MIN <= MAX."""
    from coopfg.datasets.scenario import SAME_EPOCH

    allowed = f"must be MIN,MAX seconds with {SAME_EPOCH:g} <= MIN <= MAX <= 1000000"
    try:
        lo, hi = (float(v) for v in args.a2_fix_gap.split(","))
    except ValueError:
        raise UsageError(
            f"{args.prog}: error: --a2-fix-gap: {allowed} (got {args.a2_fix_gap!r})"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and SAME_EPOCH <= lo <= hi <= 1e6):
        raise UsageError(f"{args.prog}: error: --a2-fix-gap: {allowed} (got {args.a2_fix_gap!r})")
    return lo, hi


def _outages(args: argparse.Namespace) -> tuple[tuple[float, float], ...]:
    """--a2-outages START-END,...: finite windows, 0 <= START < END."""
    allowed = "must be START-END[,START-END...] seconds with 0 <= START < END"
    try:
        out = tuple(
            tuple(float(v) for v in w.split("-", 1)) for w in args.a2_outages.split(",") if w
        )
    except ValueError:
        out = ((math.nan,),)
    if any(len(w) != 2 or not all(map(math.isfinite, w)) or not 0 <= w[0] < w[1] for w in out):
        raise UsageError(f"{args.prog}: error: --a2-outages: {allowed} (got {args.a2_outages!r})")
    return out  # type: ignore[return-value]


def _team_mode(args: argparse.Namespace) -> bool:
    """Whether ``coopfg dataset`` runs a team (--agents, --beacons, events) or the pair."""
    team = args.dataset == "events" or getattr(args, "agents", None) is not None \
        or getattr(args, "beacons", None) is not None  # fmt: skip
    if args.dataset == "mrclam":
        if team and (args.a1 is not None or args.a2 is not None):
            raise UsageError(f"{args.prog}: error: --agents and --a1/--a2: give one of them")
        if not team and (args.a1 is None or args.a2 is None):
            raise UsageError(f"{args.prog}: error: --a1 and --a2 (a pair) or --agents (a team) "
                             "are required")  # fmt: skip
        if not team and args.anchors is not None:
            raise UsageError(f"{args.prog}: error: --anchors: needs --agents (a team)")
    if args.dataset == "plaza" and team and args.beacon is not None:
        raise UsageError(f"{args.prog}: error: --beacon and --beacons: give one of them")
    if not team:
        for flag, value in (("--mutual/--one-way", args.direction),
                            ("--comm-drop", args.comm_drop)):  # fmt: skip
            if value is not None:
                raise UsageError(f"{args.prog}: error: {flag}: for a team (--agents, --beacons)")
    return team


def _recording(args: argparse.Namespace):
    """The recording ``coopfg dataset`` asks for, and the team's agents and anchors (None for
    the pair: then the pair's A1 and A2 names)."""
    from coopfg.datasets.events import read_events
    from coopfg.datasets.mrclam import load_mrclam, load_mrclam_team, robot_name
    from coopfg.datasets.plaza import ROBOT, beacon_name, load_plaza

    if args.dataset == "mrclam":
        if args.agents is None:
            rec = load_mrclam(args.root, args.a1, args.a2)
            return rec, robot_name(args.a1), robot_name(args.a2)
        anchors = args.anchors if args.anchors is not None else args.agents[:1]
        extra = [k for k in anchors if k not in args.agents]
        if extra:
            raise UsageError(f"{args.prog}: error: --anchors: robot {extra[0]} is not one of "
                             f"--agents {','.join(map(str, args.agents))}")  # fmt: skip
        rec = load_mrclam_team(args.root, args.agents)
        return rec, [robot_name(k) for k in args.agents], [robot_name(k) for k in anchors]
    if args.dataset == "plaza":
        rec = load_plaza(args.name)
        if args.beacons is None:
            counts = {k[0]: len(v.t) for k, v in rec.ranges.items()}
            best = max(counts, key=counts.get)
            return rec, beacon_name(args.beacon) if args.beacon is not None else best, ROBOT
        beacons = sorted(rec.static, key=lambda b: int(b[len("beacon"):]))
        if args.beacons != "all":
            try:
                chosen = [beacon_name(int(b)) for b in args.beacons.split(",")]
            except ValueError:
                chosen = [""]
            bad = [b for b in chosen if b not in rec.static]
            if bad or len(set(chosen)) != len(chosen):
                raise UsageError(f"{args.prog}: error: --beacons: must be all or different "
                                 f"beacon ids of {', '.join(b[6:] for b in beacons)} "
                                 f"(got {args.beacons!r})")  # fmt: skip
            beacons = chosen
        return rec, [ROBOT, *beacons], beacons
    rec = read_events(args.root)
    agents = args.agents if args.agents is not None else list(rec.tracks)
    if args.anchors is not None:
        return rec, agents, args.anchors

    import numpy as np

    def fixed_often(a: str) -> bool:  # recorded fixes, on median at least one a period
        f = rec.fixes.get(a)
        return f is not None and f.t.size > 1 and np.median(np.diff(f.t)) <= args.a1_fix_period
    anchors = [a for a in agents if a in rec.static or fixed_often(a)]
    return rec, agents, anchors or agents[:1]


def _dataset_motion(args: argparse.Namespace, rec, agents) -> list[str]:
    """Events: --motion unicycle where every moving agent has odometry, else cv (said)."""
    if args.dataset != "events":
        return []
    lacking = [a for a in agents if a not in rec.static and a not in rec.odometry]
    if getattr(args, "cfg_motion", None) == "unicycle" and lacking:
        raise UsageError(f"{args.prog}: error: --motion: 'unicycle' needs odometry.csv rows "
                         f"for every moving agent; {lacking[0]} has none")  # fmt: skip
    if not hasattr(args, "cfg_motion"):
        args.cfg_motion = "cv" if lacking else "unicycle"
    if args.cfg_motion == "cv":
        why = f"no odometry of {', '.join(lacking)}" if lacking else "--motion cv"
        return [f"the CV model runs ({why}): --motion cv"]
    return []


def cmd_dataset(args: argparse.Namespace) -> int:
    from coopfg.datasets import DatasetError
    from coopfg.datasets.defaults import DATASET_DEFAULTS
    from coopfg.datasets.scenario import FixPlan

    if args.dataset == "export":
        return _dataset_export(args)
    team = _team_mode(args)
    _configs(args)  # every option checked before the recording is read
    lo, hi = _fix_gap(args)
    outages = _outages(args)
    choice = _check_sensor_models(args)
    _check_folder(args)
    try:
        rec, a1, a2 = _recording(args)
    except DatasetError as err:
        raise UsageError(f"{args.prog}: error: {err}") from None
    said = _dataset_motion(args, rec, a1 if team else [])
    _, filter_cfg = _configs(args)
    plan = FixPlan(
        a1_period=args.a1_fix_period,
        a1_std=args.a1_fix_std,
        a2_gap=(lo, hi),
        a2_std=args.a2_fix_std,
        q=args.q,
        init_vel_std=DATASET_DEFAULTS[args.dataset]["init_vel_std"],
        init_heading_std=args.init_heading_std,
        a2_outages=outages,
    )
    with _plan_errors(args):
        plan.validate()
        window = _window(args, rec, plan)
    runs, model_notes = _segment_runs(args, choice, rec, a1 if team else [a1, a2], window, plan)
    said += model_notes
    _claim_output(args)
    if args.calibrate_only:
        _write_calibration(args, "calibrate-only", runs)
        return 0
    if team:
        return _dataset_team(args, runs, a1, a2, filter_cfg, said, choice)
    from coopfg.reports.comparison import display_table, write_comparison
    from coopfg.runners.recording import pair_scenarios, run_pair, segments_info
    from coopfg.tools.plotting import plot_run
    from coopfg.tools.provenance import run_info, write_json_atomic

    args.estimators = _pair_estimators(args)
    with _plan_errors(args):
        parts = pair_scenarios(runs, a1, a2, args.runs, args.seed, args.duration)
    _say(said)
    _write_calibration(args, choice, runs)
    t0 = time.perf_counter()
    done = run_pair(parts, args.estimators, filter_cfg)
    result, sc = done.result, done.scenario
    wall = time.perf_counter() - t0
    name = runs[0].rec.name
    info = run_info(
        dataset=name,
        a1=a1,
        a2=a2,
        runs=args.runs,
        seed=args.seed,
        start=args.start,
        duration=args.duration,
        epochs=sc.epochs,
        window_s=float(sc.t[-1] - sc.t[0]),
        ranges=int(sc.range_mask[0].sum()),
        a2_fixes=int(sc.fix2_mask[0].sum()),
        fix_plan=_plan_record(runs, plan),
        filters=filter_cfg.to_dict(),
        notes=[*rec.notes, *said],
        wall_seconds=wall,
        scenario={
            "epochs": sc.epochs,
            "path": name,
            "range_std": _told([float(p.run.range_std[0]) for p in parts]),
            "a2_fix_std": plan.a2_std,
            "a2_fix_interval": f"{lo:g}-{hi:g} s",
        },
        **segments_info(choice, runs, done.segments, [p.judged.epochs for p in parts]),
    )
    summary = write_comparison(result, args.out, info)
    write_json_atomic(args.out / "run_info.json", info)
    timings = result.timings()
    for est_name in ("ut-sci", "a2-only"):
        if est_name in args.estimators:
            plot_run(
                sc,
                done.estimate(est_name, 0),
                0,
                args.out / f"trajectory_{est_name}.png",
                f"{est_name} on {name} ({a1} -> {a2}), run 0",
                ellipse_every=max(1, sc.epochs // 25),
            )
    print(display_table(summary, timings).to_markdown(index=False))
    print(
        f"\n{name}: {a1} as A1, {a2} as A2, {sc.epochs} event epochs over "
        f"{sc.t[-1] - sc.t[0]:.0f} s{_in_halves(runs)}, {args.runs} runs in {wall:.1f} s; "
        f"wrote {args.out}"
    )
    return 0


def _say(lines: list[str]) -> None:
    """``coopfg dataset:`` notes, once the request has been checked whole."""
    for line in lines:
        print(f"coopfg dataset: {line}", file=sys.stderr)


@contextlib.contextmanager
def _plan_errors(args: argparse.Namespace):
    """A recording's or a fix plan's error as the one line naming the option."""
    from coopfg.datasets import DatasetError
    from coopfg.datasets.scenario import PLAN_FLAGS

    try:
        yield
    except DatasetError as err:
        raise UsageError(f"{args.prog}: error: {err}") from None
    except ConfigError as err:
        flag = PLAN_FLAGS.get(err.name, _flag(err.name.replace("comm_drop", "comm-drop")))
        raise UsageError(f"{args.prog}: error: {err.with_name(flag)}") from None


def _window(args: argparse.Namespace, rec, plan) -> tuple[float, float]:
    """The window --start/--duration ask for (absolute times), checked."""
    from coopfg.datasets.scenario import recorded_window

    return recorded_window(rec, args.runs, plan, args.start, args.duration)


def _told(values: list[float]) -> float | str:
    """The range std told, one number, or each segment's."""
    if len(values) == 1:
        return values[0]
    return " and ".join(f"{v:.4g}" for v in values) + " (first and second half)"


def _in_halves(runs) -> str:
    return (" cross-fitted in two halves (the second judged as it continues from the window's "
            "start)") if len(runs) > 1 else ""


def _plan_record(runs, plan) -> dict:
    """The fix plan for run_info.json: with the one segment's models, or without models
    where each half has its own (under ``segments``)."""
    return runs[0].plan.to_dict() if len(runs) == 1 else plan.to_dict()


def _segment_runs(args: argparse.Namespace, choice: str, rec, agents: list[str], window, plan):
    """The window's segments as ``--sensor-models`` asks (each with its recording, truth
    headings aligned to the odometry, and its models, the explicit options applied over
    them), and notes to print."""
    from coopfg.datasets import DatasetError
    from coopfg.datasets.calibration import SensorModels, align_headings, calibrate
    from coopfg.datasets.defaults import DATASET_DEFAULTS
    from coopfg.runners import recording as rc

    d = DATASET_DEFAULTS[args.dataset]
    family = SensorModels.uniform(
        d["range_std"], d["range_scale"],
        (d["odom_q_forward"], d["odom_q_lateral"], d["odom_q_turn"]),
        f"the {args.dataset} family's defaults",
    )  # fmt: skip
    overrides = {"range_std": args.range_std, "range_scale": args.range_scale,
                 "density": (args.odom_q_forward, args.odom_q_lateral, args.odom_q_turn)}
    horizon = plan.a2_gap[1]
    try:
        if choice == rc.CROSS_FITTED:
            runs, notes = rc.cross_fitted_runs(rec, agents, window, plan, horizon, family,
                                               overrides)  # fmt: skip
            first, second = (r.to_dict() for r in runs)

            def on(d):
                return " and ".join(f"{a:.0f}-{b:.0f} s" for a, b in d["fitted_on_s"])

            notes.append(f"cross-fitted sensor models: the first half ({first['start_s']:.0f}-"
                         f"{first['end_s']:.0f} s) is judged with models measured on "
                         f"{on(first)}, the second ({second['start_s']:.0f}-"
                         f"{second['end_s']:.0f} s, run from the window's start) with models "
                         f"measured on {on(second)}")  # fmt: skip
            return runs, notes
        whole = window == (rec.t0, rec.t1)
        intervals = None if whole or choice != "calibrate-only" else (window,)
        aligned, offsets, notes = align_headings(rec, agents, intervals)
        if choice in (rc.IN_SAMPLE, "calibrate-only"):
            models = calibrate(aligned, agents, horizon, offsets, intervals, family)
            where = "the window" if choice == "calibrate-only" else "the whole recording"
            rc._warn_fallbacks(models, where)
            fitted_on = intervals or ((rec.t0, rec.t1),)
            if choice == rc.IN_SAMPLE:
                notes.append("--sensor-models in-sample is a diagnostic: the models are "
                             "fitted on the whole recording, the evaluated window included, "
                             "so the results judge the data the models were fitted on (the "
                             "default, cross-fitted, keeps them apart)")  # fmt: skip
        elif choice == rc.FAMILY:
            models, fitted_on = family, None
        else:
            path = Path(choice)
            models, fitted_on = SensorModels.read(path), None
            notes.append(f"sensor models from {path} ({models.source})")
    except DatasetError as err:
        raise UsageError(f"{args.prog}: error: {err}") from None
    models = models.overridden(**overrides)
    plan = dataclasses.replace(plan, sensors=models)
    return rc.whole_run(aligned, window, plan, fitted_on), notes


#: what --sensor-models measured meant until its default became cross-fitted
_MEASURED_GONE = (
    "--sensor-models: 'measured' is no longer a choice (it meant models fitted on the whole "
    "recording, the evaluated window included): use cross-fitted (the default: each half of "
    "the window is judged with models measured on the rest of the recording), in-sample (that "
    "old fit, a diagnostic), family, or a calibration.json file"
)


def _check_sensor_models(args: argparse.Namespace) -> str:
    """--sensor-models and --calibrate-only, before the recording is read: the choice
    (cross-fitted, in-sample, family, a file's path; 'calibrate-only' with that option)."""
    from coopfg.runners.recording import CROSS_FITTED, FAMILY, IN_SAMPLE

    choice = args.sensor_models
    if choice == "measured":
        raise UsageError(f"{args.prog}: error: {_MEASURED_GONE}")
    if args.calibrate_only:
        if choice not in (None, IN_SAMPLE):
            raise UsageError(f"{args.prog}: error: --calibrate-only: measures the window's "
                             f"models in sample; not with --sensor-models {choice}")  # fmt: skip
        return "calibrate-only"
    choice = choice or CROSS_FITTED
    if choice not in (CROSS_FITTED, IN_SAMPLE, FAMILY) and not Path(choice).is_file():
        raise UsageError(f"{args.prog}: error: --sensor-models: must be cross-fitted, "
                         f"in-sample, family or a calibration.json file (no file {choice})")
    return choice


def _write_calibration(args: argparse.Namespace, choice: str, runs) -> None:
    """calibration.json and calibration.md into the output folder: the choice, each
    segment's models and the data they were fitted on (one segment: as ``--sensor-models
    FILE`` reads them); with --calibrate-only also run_info.json."""
    from coopfg.runners.recording import calibration_files
    from coopfg.tools.provenance import run_info, write_json_atomic

    doc, md = calibration_files(choice, runs)
    _record_request(args)
    write_json_atomic(args.out / "calibration.json", doc)
    (args.out / "calibration.md").write_text(md)
    if args.calibrate_only:
        models = runs[0].plan.sensor_models()
        info = run_info(dataset=args.dataset, sensor_models=models.to_dict(),
                        horizon_s=models.horizon, window_s=doc["window_s"],
                        statement=doc["statement"])  # fmt: skip
        write_json_atomic(args.out / "run_info.json", info)
        pooled = models.ranges["*"]
        print(f"{models.source}: ranges told {pooled.told_std:.3g} m (pooled; "
              f"{len(models.ranges) - 1} pairs of their own), odometry densities of "
              f"{len(models.odometry) - 1} agents, fitted on {doc['window_s'][0]:.0f}-"
              f"{doc['window_s'][1]:.0f} s; wrote {args.out / 'calibration.json'} and "
              "calibration.md")  # fmt: skip


def _expand_all(names, default: list[str]) -> list[str]:
    """``names`` with ``all`` replaced by ``default`` (None: ``default``)."""
    if not names:
        return list(default)
    return list(dict.fromkeys(n for m in names for n in (default if m == ALL_ESTIMATORS
                                                         else [m])))  # fmt: skip


def _pair_estimators(args: argparse.Namespace) -> list[str]:
    """--estimators of the pair (default: every built-in pair estimator), team-only names
    refused; a team estimator from outside coopfg runs on the pair as its team of two."""
    from coopfg.estimators.registry import REGISTRY, team_estimators

    names = _expand_all(args.estimators, list(REGISTRY))
    bad = [n for n in names if n in team_estimators() and n not in REGISTRY]
    if bad:
        raise UsageError(f"{args.prog}: error: --estimators: {bad[0]!r} runs on teams only "
                         "(--agents N or --team FILE); the pair's are "
                         + ", ".join(REGISTRY))  # fmt: skip
    return names


def _team_estimators(args: argparse.Namespace) -> list[str]:
    """--estimators of a team (default: every built-in team estimator), pair-only names
    refused in one line."""
    from coopfg.estimators.registry import TEAM_ALIASES, make_team_estimator, team_estimators

    names = [TEAM_ALIASES.get(n, n) for n in _expand_all(args.estimators, team_estimators())]
    for name in names:
        try:
            make_team_estimator(name)
        except ValueError as err:
            raise UsageError(f"{args.prog}: error: --estimators: {err}") from None
    return list(dict.fromkeys(names))


def _dataset_team(args, runs, agents, anchors, filter_cfg, said, choice) -> int:
    """``coopfg dataset`` on a team of a recording: every team estimator on the same runs."""
    from coopfg.reports.comparison import display_table
    from coopfg.reports.team_comparison import write_team_comparison
    from coopfg.runners.recording import run_team, segments_info, team_scenarios
    from coopfg.tools.plotting import plot_team_run
    from coopfg.tools.provenance import run_info, write_json_atomic

    args.estimators = _team_estimators(args)
    with _plan_errors(args):
        parts = team_scenarios(runs, agents, anchors, args.runs, args.seed,
                               (args.direction or "mutual") == "mutual", args.comm_drop or 0.0,
                               args.duration)  # fmt: skip
    _say(said)
    _write_calibration(args, choice, runs)
    workers = min(os.cpu_count() or 1, args.runs)
    t0 = time.perf_counter()
    done = run_team(parts, args.estimators, filter_cfg, workers, progress=not args.no_progress)
    result, sc = done.result, done.scenario
    wall = time.perf_counter() - t0
    plan = runs[0].plan
    name = runs[0].rec.name
    info = run_info(
        dataset=name, agents=list(sc.names), anchors=list(anchors), runs=args.runs,
        seed=args.seed, start=args.start, duration=args.duration, epochs=sc.epochs,
        window_s=float(sc.t[-1] - sc.t[0]), fixes={n: int(sc.fix_mask[0, a].sum())
                                                   for a, n in enumerate(sc.names)},
        fix_plan=_plan_record(runs, plan), filters=filter_cfg.to_dict(),
        notes=[*runs[0].rec.notes, *said], wall_seconds=wall, team=sc.spec,
        scenario={"epochs": sc.epochs, "path": name,
                  "range_std": _told([r.plan.sensor_models().ranges["*"].told_std
                                      for r in runs]),
                  "a2_fix_std": plan.a2_std, "a2_fix_interval": f"{plan.a2_gap[0]:g}-"
                  f"{plan.a2_gap[1]:g} s", "truth_motion": "recorded"},
        **segments_info(choice, runs, done.segments, [p.judged.epochs for p in parts]),
    )  # fmt: skip
    summary = write_team_comparison(result, args.out, info)
    write_json_atomic(args.out / "run_info.json", info)
    if "ut-sci" in args.estimators:
        plot_team_run(sc.subset([0]), done.estimate("ut-sci", 0), 0,
                      args.out / "trajectory_ut-sci.png", f"ut-sci on {name}, run 0",
                      ellipse_every=max(1, sc.epochs // 25))  # fmt: skip
    shown = summary[summary["agent"].isin(["anchors", "others", "team"])]
    table = display_table(shown.drop(columns="agent"), result.timings())
    table.insert(1, "agent", shown["agent"].to_numpy())
    print(table.to_markdown(index=False))
    links = ", ".join(f"{lk['source']}-{lk['target']}" + ("" if lk["mutual"] else " (one-way)")
                      for lk in sc.spec["links"])  # fmt: skip
    print(f"\n{name}: a team of {sc.agents} ({', '.join(sc.names)}; anchors "
          f"{', '.join(anchors) or 'none'}), links {links}; {sc.epochs} event epochs over "
          f"{sc.t[-1] - sc.t[0]:.0f} s{_in_halves(runs)}, motion {filter_cfg.motion}, "
          f"{args.runs} runs in {wall:.1f} s; wrote {args.out}")  # fmt: skip
    return 0


def _dataset_export(args: argparse.Namespace) -> int:
    """``coopfg dataset export``: a recording written in the events format."""
    from coopfg.datasets import DatasetError
    from coopfg.datasets.events import read_events, write_events
    from coopfg.datasets.mrclam import ROBOTS, load_mrclam_team
    from coopfg.datasets.plaza import load_plaza

    if args.source in ("mrclam", "events") and args.root is None:
        raise UsageError(f"{args.prog}: error: --root: the {args.source} directory is required")
    if args.source != "mrclam" and args.agents is not None:
        raise UsageError(f"{args.prog}: error: --agents: for mrclam only")
    _check_folder(args)
    _claim_output(args)
    try:
        if args.source == "mrclam":
            rec = load_mrclam_team(args.root, args.agents or ROBOTS)
        elif args.source == "plaza":
            rec = load_plaza(args.name)
        else:
            rec = read_events(args.root)
    except DatasetError as err:
        raise UsageError(f"{args.prog}: error: {err}") from None
    _record_request(args)
    files = write_events(rec, args.out)
    print(f"{rec.name}: {len(rec.tracks)} agents, "
          f"{sum(len(e.t) for e in rec.ranges.values())} ranges; wrote "
          + ", ".join(str(f) for f in files))  # fmt: skip
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from coopfg.runners.bench import run_bench
    from coopfg.tools.provenance import write_json_atomic

    if args.out is not None:
        from coopfg.runners.validation import output_file

        output_file(args.out)
    result = run_bench(quick=args.quick)
    if args.out:
        write_json_atomic(args.out, result)
    print(json.dumps(result, indent=2))
    return 0


COMMANDS = {
    "run": cmd_run,
    "compare": cmd_compare,
    "paper": cmd_paper,
    "dataset": cmd_dataset,
    "bench": cmd_bench,
}


def _claim_output(args: argparse.Namespace) -> None:
    """Check (and create) the output folder before any work; remembered on ``args`` so
    that a request failing later removes what was created for it."""
    from coopfg.runners.validation import output_dir

    args.claimed = output_dir(args.out)


def _check_folder(args: argparse.Namespace) -> None:
    """For a command that writes its results whole each time (``dataset``), before any
    work: its output folder checked as ``compare`` checks its own
    (:func:`coopfg.runners.sweep.claim_folder`), so that one holding the results of another
    request is refused rather than mixed with this one's; the same request again rewrites
    them. :func:`_record_request` writes this request's manifest once nothing can fail any
    more before results are written."""
    from coopfg.runners.sweep import claim_folder, fingerprint, holds_files

    args.request = _request(args)
    claim_folder(args.out, fingerprint(args.request), holds_files(args.out),
                 "the results of a different request (other recording, agents, options, seed "
                 "or runs)")  # fmt: skip


#: what a request's manifest leaves out: where it writes and how it shows progress
_NOT_THE_REQUEST = ("out", "no_progress", "prog", "argv", "claimed", "request")


def _request(args: argparse.Namespace) -> dict:
    """What a ``dataset`` request is, for its output folder's manifest: every option but
    those of :data:`_NOT_THE_REQUEST` (paths made absolute, so that the same recording
    named from elsewhere is the same request)."""
    return {k: str(v.resolve()) if isinstance(v, Path) else v
            for k, v in sorted(vars(args).items()) if k not in _NOT_THE_REQUEST}  # fmt: skip


def _record_request(args: argparse.Namespace) -> None:
    """The manifest of the request :func:`_check_folder` checked, as its first file."""
    from coopfg.runners.sweep import record_request

    record_request(args.out, args.request)


def _value_options(parser: argparse.ArgumentParser) -> set[str]:
    """Every option string of ``parser`` and its subcommands that takes a value."""
    out: set[str] = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out |= _value_options(sub)
        elif action.option_strings and action.nargs != 0:
            out.update(action.option_strings)
    return out


def _attach_dash_values(argv: list[str], options: set[str]) -> list[str]:
    """``--opt -1,5`` as ``--opt=-1,5``: argparse takes a value that starts with '-' for an
    option unless it is a plain negative number, so ``--a2-fix-gap -1,5`` would end in
    'expected one argument' instead of the option's own message."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if tok in options and nxt is not None and nxt[:1] == "-" and nxt[1:2] in "0123456789.":
            out.append(f"{tok}={nxt}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


class _OneLineWarnings:
    """Warnings as the one line they mean, on stderr (no source line, no traceback), each
    line once per command: a warning raised again with the same text (say, by a library in
    a loop) adds nothing the first one did not say."""

    def __init__(self) -> None:
        self.said: set[str] = set()

    def __call__(self, message, category, filename, lineno, file=None, line=None) -> None:
        text = f"coopfg: warning: {message}"
        if text not in self.said:
            self.said.add(text)
            print(text, file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    with warnings.catch_warnings():
        warnings.showwarning = _OneLineWarnings()
        warnings.simplefilter("always", UserWarning)
        return _main(argv)


def _main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = None
    try:
        args = parser.parse_args(_attach_dash_values(argv, _value_options(parser)))
        args.prog = f"coopfg {args.command}"
        args.argv = argv  # as given: sys.argv is a script's own where one calls main(argv)
        return COMMANDS[args.command](args)
    except (UsageError, RequestError, SweepMismatch) as err:
        if args is not None and getattr(args, "claimed", None) is not None:
            args.claimed.discard()
        text = str(err)
        if not text.startswith("coopfg"):
            text = f"{getattr(args, 'prog', 'coopfg')}: error: {text}"
        print(text, file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(
            "coopfg: interrupted; finished chunks are kept in the output directory, "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    except Exception as err:  # a failure, not bad input: the traceback is for a bug report
        claimed = getattr(args, "claimed", None)
        if claimed is not None and not _interruption(err):
            # its chunks would only block the folder (another code, another sweep)
            n = claimed.discard_new()
            print(f"coopfg: {type(err).__name__} while working; removed the {n} files this "
                  f"request wrote in {claimed.path} (what was there before is kept)",
                  file=sys.stderr)  # fmt: skip
        raise


def _interruption(err: Exception) -> bool:
    """Whether ``err`` is the machine or a worker giving way (a killed worker, no memory, a
    full disk) rather than a failure of the request: the finished chunks are then kept, for
    the same command to resume."""
    from concurrent.futures.process import BrokenProcessPool

    if isinstance(err, (BrokenProcessPool, MemoryError, OSError)):
        return True
    try:
        from distributed import KilledWorker
    except ImportError:  # pragma: no cover - a dependency
        return False
    return isinstance(err, KilledWorker)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
