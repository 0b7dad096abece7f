"""What every command shares: the parser and its help, the checked option types, the
options generated from the configuration fields, and the output folder's rules."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import sys
from pathlib import Path

from coopfg.config import ConfigError, FilterConfig, ScenarioConfig, field_help
from coopfg.estimators.registry import ALL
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
ALL_ESTIMATORS = ALL


def _estimator_list(text: str) -> list[str]:
    """A comma-separated list of estimators: built-in names, installed ones
    (``coopfg.estimators`` entry points), ``module:Class`` for a class on the import path
    (:mod:`coopfg.estimators.registry`), and ``all`` for the command's default set (the
    pair's or a team's, which the command picks)."""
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
    return list(dict.fromkeys(out))


def _unknown_estimator(name: str, err: Exception) -> str:
    """The line for a word that is no estimator here (the registry's: the nearest name, a
    typo's fix, rather than every one; ``--help`` lists those), or for a class of the
    user's that is none."""
    return f"must name estimators: {err}"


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


def _add_estimators_option(parser: argparse.ArgumentParser) -> None:
    """``--estimators``: every one runs on the pair and on teams; the default, every
    built-in one, is resolved by the command."""
    from coopfg.estimators.registry import available_estimators

    names = ", ".join(available_estimators())
    parser.add_argument(
        "--estimators",
        type=_estimator_list,
        default=None,
        help=f"comma-separated estimators: of {names} ('all', the default; on a team "
        "a2-only is called solo), an installed one, or your own as module:Class",
    )


def _add_team_options(parser: argparse.ArgumentParser) -> None:
    from coopfg.simulation.team import MAX_AGENTS, TOPOLOGIES

    team = parser.add_argument_group("teams (docs/teams.md); without them, the paper's pair")
    team.add_argument("--team", type=Path, default=None, metavar="FILE",
                      help="a team written in a TOML file")
    team.add_argument("--agents", type=_bounded_int(2, MAX_AGENTS), default=None,
                      help=f"a team of N agents A1..AN (2 to {MAX_AGENTS}): the anchors take "
                      "A1's settings (--a1-*), the others A2's (--a2-*, --path)")
    team.add_argument("--anchors", type=_bounded_int(0, MAX_AGENTS), default=None,
                      help="how many of them (the first) get a fix every epoch on A1's "
                      "rectangle (default 1)")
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
    _add_worker_options(parser, chunk_default)
    parser.add_argument(
        "--out", type=_out_path, default=Path(out_default), help="output directory (resumable)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_worker_options(parser, chunk_default: int | None,
                        chunk_help: str = "runs per task (>= 1)") -> None:  # fmt: skip
    """Where the runs run (``--workers``, ``--scheduler``) and in what tasks
    (``--chunk-size``): the execution options every sweeping command shares
    (:func:`_resolve_workers`)."""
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
        help=chunk_help,
    )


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


#: a recording's runs are few and each is long (iSAM2's): where ``--chunk-size`` is not
#: given they are cut into this many tasks, whatever the workers, so that the same request
#: makes the same tasks (and the same numbers) on one machine or a cluster
RECORDING_TASKS = 8


def recording_chunk_size(runs: int) -> int:
    """The runs per task of ``dataset`` where ``--chunk-size`` is not given
    (:data:`RECORDING_TASKS` tasks)."""
    return max(1, -(-runs // RECORDING_TASKS))


def _resolve_workers(args: argparse.Namespace, epochs: int, reach: bool = True) -> None:
    """--workers / --scheduler, checked before any work: a well-formed scheduler address
    that answers, local workers capped at the chunk count, chunks that fit in memory."""
    from coopfg.runners.validation import reach_scheduler, scheduler_address, sweep_size

    if args.scheduler is not None and args.workers is not None:
        raise UsageError(f"{args.prog}: error: --scheduler and --workers: give one of them")
    if args.scheduler is not None:
        args.scheduler = scheduler_address(args.scheduler)
        args.workers = 1
    elif args.workers is None:
        args.workers = os.cpu_count() or 1
    if args.chunk_size is None:  # dataset's default (RECORDING_TASKS)
        args.chunk_size = recording_chunk_size(args.runs)
    chunks = -(-args.runs // args.chunk_size)
    args.workers = min(args.workers, chunks)
    sweep_size(args.runs, epochs, args.chunk_size, args.workers)
    if args.scheduler is not None and reach:  # (dataset reached it before the recording)
        reach_scheduler(args.scheduler)


def _expand_all(names, default: list[str]) -> list[str]:
    """``names`` with ``all`` replaced by ``default`` (None: ``default``)."""
    if not names:
        return list(default)
    return list(dict.fromkeys(n for m in names for n in (default if m == ALL_ESTIMATORS
                                                         else [m])))  # fmt: skip


def _pair_estimators(args: argparse.Namespace) -> list[str]:
    """--estimators of the pair (default: every built-in estimator), by the pair's names
    (the team's ``solo`` is the pair's ``a2-only``)."""
    from coopfg.estimators.registry import PAIR_NAMES, pair_estimators

    names = _expand_all(args.estimators, pair_estimators())
    return list(dict.fromkeys(PAIR_NAMES.get(n, n) for n in names))


def _team_estimators(args: argparse.Namespace) -> list[str]:
    """--estimators of a team (default: every built-in estimator), by the team's names (the
    pair's ``a2-only`` is the team's ``solo``); one that cannot be made, in one line."""
    from coopfg.estimators.registry import TEAM_ALIASES, make_estimator, team_estimators

    names = [TEAM_ALIASES.get(n, n) for n in _expand_all(args.estimators, team_estimators())]
    for name in names:
        try:
            make_estimator(name)
        except ValueError as err:
            raise UsageError(f"{args.prog}: error: --estimators: {err}") from None
    return list(dict.fromkeys(names))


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


#: what a request's manifest leaves out: where it writes, how it shows progress and where and
#: in what tasks its runs run (the results do not depend on those)
_NOT_THE_REQUEST = ("out", "no_progress", "prog", "argv", "claimed", "request", "workers",
                    "scheduler", "chunk_size")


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
