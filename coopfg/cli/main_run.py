"""``coopfg run``: one run of one estimator, its metrics.json and trajectory.png."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from coopfg.cli.options import (
    MAX_SEED,
    _add_config_options,
    _bounded_int,
    _claim_output,
    _configs,
    _estimator_name,
    _out_path,
)
from coopfg.config import FilterConfig, ScenarioConfig


def add_parser(sub) -> None:
    """The ``run`` command's options, on the command line's subparsers ``sub``."""
    from coopfg.estimators.registry import available_estimators

    names = ", ".join(available_estimators())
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
