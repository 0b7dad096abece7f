"""``coopfg bench``: the throughput of every estimator, as one JSON object."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from coopfg.cli.options import _out_path


def _mrclam_dir(text: str) -> Path:
    """A folder with MR.CLAM's files (checked before the bench's minutes of work)."""
    path = Path(text)
    if not (path / "Robot1_Odometry.dat").is_file():
        raise argparse.ArgumentTypeError(f"no MR.CLAM dataset in {text!r} (no Robot1_Odometry.dat)")
    return path


def add_parser(sub) -> None:
    """The ``bench`` command's options, on the command line's subparsers ``sub``."""
    ben = sub.add_parser("bench", help="throughput of every estimator, as one JSON object")
    ben.add_argument("--quick", action="store_true", help="a quarter of the work (noisier)")
    ben.add_argument("--mrclam-root", type=_mrclam_dir, default=None, metavar="DIR",
                     help="MR.CLAM dataset 7's folder: adds its recordings to iSAM2's check "
                          "cost (default: the events example and Plaza1 only)")  # fmt: skip
    ben.add_argument("--out", type=_out_path, default=None, metavar="FILE",
                     help="also write the JSON to this file")  # fmt: skip


def cmd_bench(args: argparse.Namespace) -> int:
    from coopfg.runners.bench import run_bench
    from coopfg.tools.provenance import write_json_atomic

    if args.out is not None:
        from coopfg.runners.validation import output_file

        output_file(args.out)
    result = run_bench(quick=args.quick, mrclam_root=args.mrclam_root)
    if args.out:
        write_json_atomic(args.out, result)
    print(json.dumps(result, indent=2))
    return 0
