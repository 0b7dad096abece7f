"""The ``coopfg`` entry point: the parser of every command, and how a request ends (one
line and exit status 2 for bad input, never a traceback)."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence

from coopfg.cli import main_bench, main_compare, main_dataset, main_paper, main_run
from coopfg.cli.options import EXIT_USAGE, UsageError, _Parser
from coopfg.limits import RequestError
from coopfg.runners.sweep import SweepMismatch


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command: each command's module adds its own."""
    p = _Parser(
        prog="coopfg", description="Cooperative localization with only inter-vehicle ranging."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in (main_run, main_compare, main_paper, main_dataset, main_bench):
        command.add_parser(sub)
    return p


COMMANDS = {
    "run": main_run.cmd_run,
    "compare": main_compare.cmd_compare,
    "paper": main_paper.cmd_paper,
    "dataset": main_dataset.cmd_dataset,
    "bench": main_bench.cmd_bench,
}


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
