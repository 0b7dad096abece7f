"""``coopfg paper``: the paper's randomized pool, its five tables and the comparison
with the paper's numbers."""

from __future__ import annotations

import argparse
import sys
import time

from coopfg.cli.options import (
    UsageError,
    _add_config_options,
    _add_execution_options,
    _add_team_options,
    _bounded_int,
    _claim_output,
    _configs,
    _estimator_list,
    _expand_all,
    _flag,
    _pair_estimators,
    _resolve_workers,
    _sweep_info,
    _team_estimators,
    _team_spec,
)
from coopfg.config import FilterConfig, ScenarioConfig


def add_parser(sub) -> None:
    """The ``paper`` command's options, on the command line's subparsers ``sub``."""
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
    _add_team_options(pap)
    _add_config_options(pap, ScenarioConfig, "scenario", pool_config().to_dict())
    _add_config_options(pap, FilterConfig, "filters")


#: runs of ``coopfg paper``'s pool that iSAM2 solves too, unless --isam2-runs says
PAPER_ISAM2_RUNS = 1000


def cmd_paper(args: argparse.Namespace) -> int:
    from coopfg.runners.paper import comparison_markdown, pool_config, run_paper
    from coopfg.tools.provenance import write_json_atomic

    scenario_cfg, filter_cfg = _configs(args, pool_config().to_dict())
    from coopfg.runners.paper import DEFAULT_ESTIMATORS

    args.estimators = _expand_all(args.estimators, list(DEFAULT_ESTIMATORS))
    team = _team_spec(args, scenario_cfg)
    if team is None:
        args.estimators = _pair_estimators(args)  # the team's solo is the pair's a2-only
    else:
        args.estimators = _team_estimators(args)  # the pair's a2-only is the team's solo
        if scenario_cfg.noise_levels != "pool":
            raise UsageError(f"{args.prog}: error: --noise-levels: the tables bin the runs by "
                             "the pool's factors: on a team 'pool' (the default here)")  # fmt: skip
        if not team.moving_others:
            raise UsageError(f"{args.prog}: error: the tables are over the agents that move "
                             "and are no anchor; this team has none")  # fmt: skip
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
    _resolve_workers(args, scenario_cfg.epochs * (1 if team is None else len(team.agents)))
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
        team,
    )
    wall = time.perf_counter() - t0
    header = [
        "# The paper's tables beside ours",
        "",
        f"{args.runs} runs of {scenario_cfg.epochs} epochs, seed {args.seed}"
        + ("" if team is None else
           f", a team of {len(team.agents)} ({', '.join(team.names)}; the tables' units are "
           "its non-anchor agents of every run, each binned by its own pool factors, and "
           "the verdicts resample whole runs)")  # fmt: skip
        + "; the tables are "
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
        **({} if team is None else {"team": team.to_dict()}),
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
