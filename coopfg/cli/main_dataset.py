"""``coopfg dataset``: a recording (MR.CLAM, Plaza, the events format) through every
estimator, the pair or a team; ``dataset export`` writes one in the events format."""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

from coopfg.cli.options import (
    MAX_SEED,
    UsageError,
    _add_config_options,
    _add_estimators_option,
    _add_link_options,
    _add_worker_options,
    _bounded_float,
    _bounded_int,
    _check_folder,
    _claim_output,
    _configs,
    _name_list,
    _out_path,
    _pair_estimators,
    _plan_errors,
    _record_request,
    _resolve_workers,
    _robot_list,
    _say,
    _team_estimators,
)
from coopfg.config import FilterConfig


def add_parser(sub) -> None:
    """The ``dataset`` command's options, on the command line's subparsers ``sub``."""
    from coopfg.datasets.scenario import (
        RECORDING_FILTERS,
        RECORDING_INIT_HEADING_STD,
        RECORDING_RANGE_GATE,
        RECORDING_RESTART_CHECK,
        RECORDING_WILDFIRE_THRESHOLD,
    )
    from coopfg.datasets.scenario import SAME_EPOCH as MIN_EVENT_GAP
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
        "events", help="any recording in the generic events format (docs/recordings.md)"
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
        d.add_argument("--no-progress", action="store_true", help="no progress bar")
        _add_worker_options(d, None, "runs per task (>= 1; default: the runs in at most "
                            "eight tasks); with the same tasks the results are the same "
                            "wherever they run")  # fmt: skip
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
        d.set_defaults(**{f"cfg_{name}": v for name, v in RECORDING_FILTERS.items()})
        if d is not ev:
            d.set_defaults(cfg_motion="unicycle")
        d.description = (
            "Here --motion defaults to unicycle (the recording's odometry drives every "
            "estimator; for events, where every moving agent has odometry, else cv); the "
            "sensor models the filters are told are measured on the recording at hand, "
            "cross-fitted: each half of the window is judged with models measured on the rest "
            "of the recording, the second as it continues from the window's start "
            "(--sensor-models); each run starts from a synthetic fix, velocity "
            "zero and a heading prior (--init-heading-std); the filters gate their ranges "
            f"(--range-gate {RECORDING_RANGE_GATE:g}; 0 turns it off) and the graph takes "
            "every range (--isam2-range-gate), iSAM2 back-substitutes every change "
            f"(--isam2-wildfire-threshold {RECORDING_WILDFIRE_THRESHOLD:g}), checks for "
            "relinearization from the top of its tree "
            "(--isam2-relinearization-check partial) and re-solves in batch after an A2 fix "
            f"that disagrees with it (--isam2-restart-check {RECORDING_RESTART_CHECK:g}) and "
            "after an epoch whose updates raised the graph's error "
            f"(--isam2-descent-check {RECORDING_RESTART_CHECK:g})."
        )
        _add_estimators_option(d)
        motion = {} if d is not ev else {"motion": "unicycle where every moving agent has "
                                                   "odometry, else cv"}  # fmt: skip
        _add_config_options(d, FilterConfig, "filters", motion)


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
    from coopfg.datasets.events import default_anchors, read_events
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

    return rec, agents, default_anchors(rec, agents, args.a1_fix_period)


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
    _check_execution(args)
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
    _resolve_workers(args, _epochs(parts), reach=False)
    _say(said)
    _write_calibration(args, choice, runs)
    t0 = time.perf_counter()
    done = run_pair(parts, args.estimators, filter_cfg, workers=args.workers,
                    scheduler=args.scheduler, chunk_size=args.chunk_size,
                    progress=not args.no_progress)  # fmt: skip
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
        a2_fixes=int(sc.fix_mask[0, 1].sum()),
        fix_plan=_plan_record(runs, plan),
        filters=filter_cfg.to_dict(),
        notes=[*rec.notes, *said],
        wall_seconds=wall,
        **_execution_info(args),
        scenario={
            "epochs": sc.epochs,
            "path": name,
            "range_std": _told([float(p.run.range_std[0, 0]) for p in parts]),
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


def _check_execution(args: argparse.Namespace) -> None:
    """--workers/--scheduler before the recording is read: one of them, a well-formed
    address of a scheduler that answers."""
    from coopfg.runners.validation import reach_scheduler, scheduler_address

    if args.scheduler is not None and args.workers is not None:
        raise UsageError(f"{args.prog}: error: --scheduler and --workers: give one of them")
    if args.scheduler is not None:
        reach_scheduler(scheduler_address(args.scheduler))


def _epochs(parts) -> int:
    """The run-epochs one run of a recording's parts holds (agents x epochs, every part
    as it runs), for the memory check of the execution options."""
    return sum(p.run.agents * (p.run.epochs + 1) for p in parts)


def _execution_info(args: argparse.Namespace) -> dict:
    """Where and in what tasks the runs ran (provenance; the results do not depend on it)."""
    return {"workers": args.workers, "scheduler": args.scheduler, "chunk_size": args.chunk_size}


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
    _resolve_workers(args, _epochs(parts), reach=False)
    _say(said)
    _write_calibration(args, choice, runs)
    t0 = time.perf_counter()
    done = run_team(parts, args.estimators, filter_cfg, args.workers,
                    progress=not args.no_progress, scheduler=args.scheduler,
                    chunk_size=args.chunk_size)  # fmt: skip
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
        notes=[*runs[0].rec.notes, *said], wall_seconds=wall, **_execution_info(args),
        team=sc.spec,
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
