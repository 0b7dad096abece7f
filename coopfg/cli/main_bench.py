"""``coopfg bench``: the throughput of every estimator, as one JSON object."""

from __future__ import annotations

import argparse
import json

from coopfg.cli.options import _out_path


def add_parser(sub) -> None:
    """The ``bench`` command's options, on the command line's subparsers ``sub``."""
    ben = sub.add_parser("bench", help="throughput of every estimator, as one JSON object")
    ben.add_argument("--quick", action="store_true", help="a quarter of the work (noisier)")
    ben.add_argument("--out", type=_out_path, default=None, metavar="FILE",
                     help="also write the JSON to this file")  # fmt: skip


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
