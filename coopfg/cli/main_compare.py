"""``coopfg compare``: every estimator on the same runs of the pair or a team."""

from __future__ import annotations

import argparse
import time

from coopfg.cli.options import (
    _add_config_options,
    _add_estimators_option,
    _add_execution_options,
    _add_team_options,
    _claim_output,
    _configs,
    _pair_estimators,
    _resolve_workers,
    _sweep_info,
    _team_estimators,
    _team_spec,
)
from coopfg.config import FilterConfig, ScenarioConfig


def add_parser(sub) -> None:
    """The ``compare`` command's options, on the command line's subparsers ``sub``."""
    cmp = sub.add_parser(
        "compare", help="every estimator on the same runs: summary.csv/.md, nees.png, rmse.png"
    )
    _add_execution_options(cmp, runs_default=500, out_default="out/compare", chunk_default=50)
    _add_estimators_option(cmp)
    _add_team_options(cmp)
    _add_config_options(cmp, ScenarioConfig, "scenario")
    _add_config_options(cmp, FilterConfig, "filters")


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
