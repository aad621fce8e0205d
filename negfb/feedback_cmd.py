"""``negfb feedback``: trials of the negative-feedback loop, success tabulated per cycle.

    negfb feedback --task planar_simple --method poe --selection mask --threshold 10 \
                   --n-demos 2 --cycles 5 --trials 100 --out runs/simple

Each trial learns from ``--n-demos`` demonstrations of the pool: by default every one given
with ``--demos`` (a user's file is used whole), or of a bundled task's pool 2 for a point
robot and 3 for the Franka (:func:`negfb.wiring.run_defaults`, which also makes
``optimise`` the Franka's default generator). A subsample
is drawn balanced across the ``label`` column
(:func:`negfb_control.runs.draw.draw_demos`); where the labels cannot balance it (none,
one only, or a label with fewer demonstrations than its share) one line on stderr says so
and the draw goes ahead (:func:`negfb_control.runs.draw.balance_note`).

The policy's settings come from :class:`negfb_control.policies.PolicyConfig`'s defaults,
then the scene's ``[policy]`` table, then the options given.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from negfb.checks import check_grid_budget
from negfb.help import DefaultsHelpFormatter
from negfb.jobs import add_jobs_options, jobs_from_args
from negfb.wiring import (
    ARM_RUN_DEFAULTS,
    EXECUTORS,
    GENERATORS,
    JUDGES,
    POINT_RUN_DEFAULTS,
    ROBOTS,
    TASKS,
    run_defaults,
)
from negfb_control.data import TIME_UNITS, DemoSource
from negfb_control.errors import InputError
from negfb_control.interfaces import OPTIMISE_STARTS
from negfb_control.masks import SELECTIONS
from negfb_control.scene import Scene
from negfb_control.settings import METHODS, READOUTS, PolicyConfig, SampleConfig, SettingError

__all__ = [
    "register",
    "SELECTION_CHOICES",
    "POLICY_OPTIONS",
    "BUNDLED_N_DEMOS",
    "n_demos_from_args",
    "BUNDLED_TRIALS",
    "DEMOS_TRIALS",
    "trials_from_args",
]

#: ``--selection``: every selection but ``manual``, whose phase range a person names when
#: judging a run (``--judge human``), not an option.
SELECTION_CHOICES: tuple[str, ...] = tuple(s for s in SELECTIONS if s != "manual")


def _add_task_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("task")
    g.add_argument(
        "--task",
        choices=TASKS,
        help="a bundled task (scene and demonstration generator); give --task or --scene",
    )
    g.add_argument("--scene", metavar="FILE", help="a scene TOML file instead of --task")
    g.add_argument(
        "--demos",
        metavar="PATH",
        help="demonstrations: a CSV, NPZ or NPY file, a folder of one-demonstration CSV/NPY files, or a "
        "quoted glob of them ('recs/*.csv'); default: the bundled generator's pool",
    )
    g.add_argument(
        "--time-unit",
        metavar="UNIT",
        default=None,
        help=f"unit of the demonstrations' time column, one of {', '.join(TIME_UNITS)} (unset: the "
        "header's, as in t[ms], else s); it bounds the span only, times are normalised to phase",
    )
    g.add_argument(
        "--label",
        metavar="NAME",
        default=None,
        help="label every demonstration its file leaves unlabelled (a folder's files, say)",
    )
    g.add_argument(
        "--ignore-columns",
        metavar="A,B",
        default=None,
        help="CSV columns of --demos to drop; any other unknown column is refused",
    )


def demo_source_from_args(args: argparse.Namespace) -> DemoSource | None:
    """``--demos`` with ``--time-unit``, ``--label`` and ``--ignore-columns``; None without ``--demos``."""
    options = {
        "--time-unit": args.time_unit,
        "--label": args.label,
        "--ignore-columns": args.ignore_columns,
    }
    if args.demos is None:
        given = next((name for name, value in options.items() if value is not None), None)
        if given is not None:
            raise InputError(given, None, "sets how --demos is read, but no --demos is given")
        return None
    ignore = tuple(args.ignore_columns.split(",")) if args.ignore_columns is not None else ()
    return DemoSource(args.demos, args.time_unit, args.label, ignore)


#: ``--n-demos`` unset with a point robot's bundled pool (no ``--demos``): one demonstration per
#: behaviour of the simple task, as the paper's runs draw (the Franka's: ``ARM_RUN_DEFAULTS``).
BUNDLED_N_DEMOS: int = POINT_RUN_DEFAULTS["n_demos"]


#: ``--trials`` unset: the bundled tasks' trials each draw their own demonstrations; with ``--demos``
#: (every trial learns from the whole file unless ``--n-demos`` is given) a few fitted policies and plans.
BUNDLED_TRIALS = 100
DEMOS_TRIALS = 5


def trials_from_args(args: argparse.Namespace) -> int:
    """``--trials``, or when unset :data:`DEMOS_TRIALS` with ``--demos``, else :data:`BUNDLED_TRIALS`."""
    if args.trials is not None:
        return args.trials
    return DEMOS_TRIALS if args.demos is not None else BUNDLED_TRIALS


def n_demos_from_args(args: argparse.Namespace, pool_size: int, scene: Scene | None = None) -> int:
    """``--n-demos``, or when unset every demonstration of ``--demos``, else the scene's robot's default."""
    if args.n_demos is not None:
        return args.n_demos
    if args.demos is not None:
        return pool_size
    return run_defaults(scene)["n_demos"] if scene is not None else BUNDLED_N_DEMOS


def generator_from_args(args: argparse.Namespace, scene: Scene) -> str:
    """``--generator``, or when unset the scene's robot's default (``optimise`` for the Franka)."""
    return args.generator if args.generator is not None else run_defaults(scene)["generator"]


#: each policy option's destination and the ``PolicyConfig`` field it sets
POLICY_OPTIONS: dict[str, str] = {
    "selection": "selection",
    "threshold": "threshold",
    "mask_cells": "mask_cells",
    "cells": "n_cells",
    "components": "n_components",
    "readout": "readout",
    "beta": "beta",
    "avoid_reach": "avoid_reach",
    "avoid_components": "avoid_components",
    "avoid_floor": "avoid_floor",
    "moe_weight": "moe_weight",
    "nw_weight": "nw_weight",
    "nw_cap": "nw_cap",
    "tlfsd_push": "tlfsd_push",
    "tlfsd_bound": "tlfsd_bound",
}


def add_policy_options(p: argparse.ArgumentParser) -> None:
    """Add the policy options (shared by ``feedback`` and ``benchmark scenes``) to ``p``.

    Their defaults are None, so that an option not given leaves the scene's ``[policy]``
    setting, else ``PolicyConfig``'s default (:func:`policy_config_from_args`).
    """
    d = PolicyConfig()

    def unset(name: str, default: object) -> str:
        return f"(unset: the scene's [policy] {name}, else {default})"

    g = p.add_argument_group("policy")
    g.add_argument(
        "--method",
        choices=METHODS,
        default="poe",
        help="how failures enter: product of experts (the paper), mixture of experts, "
        "negative weighting, no feedback, or TLFSD (Hertel & Ahmadzadeh 2021) "
        "(default: %(default)s)",
    )
    g.add_argument(
        "--selection",
        choices=SELECTION_CHOICES,
        default=None,
        help=f"which part of a failure is learned from {unset('selection', d.selection)}",
    )
    g.add_argument(
        "--threshold",
        type=float,
        default=None,
        metavar="PERCENT",
        help="mask: protect cells crossed by more than this percent of demonstrations "
        f"{unset('threshold', d.threshold)}",
    )
    g.add_argument(
        "--mask-cells",
        type=int,
        default=None,
        metavar="N",
        help=f"mask cells per axis {unset('mask_cells', d.mask_cells)}",
    )
    g.add_argument(
        "--cells",
        type=int,
        default=None,
        metavar="N",
        help=f"density grid cells per axis {unset('n_cells', '64 in 2-D, 24 in 3-D')}",
    )
    g.add_argument(
        "--components",
        type=int,
        default=None,
        metavar="K",
        help=f"components of the positive GMM {unset('n_components', d.n_components)}",
    )
    g.add_argument(
        "--readout",
        choices=READOUTS,
        default=None,
        help="GMR readout of the positive expert "
        f"(unset: the scene's [policy] readout, else {d.readout}, the paper's)",
    )
    g.add_argument(
        "--beta",
        type=float,
        default=None,
        help=f"avoidance strength in (0, 1] {unset('beta', d.beta)}",
    )
    g.add_argument(
        "--avoid-reach",
        type=float,
        default=None,
        metavar="RHO",
        help="avoidance expert's reach across the path, in standard deviations of the "
        f"demonstrations at that phase {unset('avoid_reach', '0.6 in 2-D, 1.8 in 3-D')}",
    )
    g.add_argument(
        "--avoid-components",
        type=int,
        default=None,
        metavar="K",
        help="components of each avoidance expert along its failed path "
        f"{unset('avoid_components', d.avoid_components)}",
    )
    g.add_argument(
        "--avoid-floor",
        type=float,
        default=None,
        metavar="W",
        help="avoidance expert's reach along every axis, in the demonstrations' overall standard "
        f"deviations {unset('avoid_floor', d.avoid_floor)}",
    )
    g.add_argument(
        "--moe-weight",
        type=float,
        default=None,
        metavar="W",
        help=f"MoE: weight of each avoidance expert in the sum {unset('moe_weight', d.moe_weight)}",
    )
    g.add_argument(
        "--nw-weight",
        type=float,
        default=None,
        metavar="A",
        help=f"negative weighting: |weight| of a failure sample {unset('nw_weight', d.nw_weight)}",
    )
    g.add_argument(
        "--nw-cap",
        type=float,
        default=None,
        metavar="F",
        help="negative weighting: the failures' total |weight| at most this fraction of the "
        f"demonstrations' {unset('nw_cap', d.nw_cap)}",
    )
    g.add_argument(
        "--tlfsd-push",
        type=float,
        default=None,
        metavar="LAMBDA",
        help=f"TLFSD: weight of the push from the failure model {unset('tlfsd_push', d.tlfsd_push)}",
    )
    g.add_argument(
        "--tlfsd-bound",
        type=float,
        default=None,
        metavar="RHO",
        help="TLFSD: the push's curvature at most this fraction of the pull's, in (0, 1) "
        f"{unset('tlfsd_bound', d.tlfsd_bound)}",
    )


def add_sample_options(p: argparse.ArgumentParser) -> None:
    """Add the ``sample`` generator's options (shared by ``feedback`` and ``benchmark scenes``)."""
    d = SampleConfig()
    g = p.add_argument_group("sample generator")
    g.add_argument(
        "--sample-step",
        type=float,
        default=None,
        metavar="CELLS",
        help=f"random-walk width of a drawn path, in grid cells per phase step (unset: {d.step_sigma}; "
        "only with --generator sample)",
    )
    g.add_argument(
        "--sample-smooth",
        type=float,
        default=None,
        metavar="PHASES",
        help=f"time smoothing of a drawn path, in phases, 0 for none (unset: {d.smooth_steps}; "
        "only with --generator sample)",
    )


def add_optimise_options(p: argparse.ArgumentParser) -> None:
    """Add the ``optimise`` generator's options (shared by ``feedback`` and ``benchmark scenes``)."""
    g = p.add_argument_group("optimise generator")
    g.add_argument(
        "--starts",
        type=int,
        default=None,
        metavar="K",
        help=f"solves per plan, each from its own draw of the policy; the converged one of lowest "
        f"cost is kept (unset: {OPTIMISE_STARTS}; only with --generator optimise)",
    )
    g.add_argument(
        "--compile",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="evaluate the optimiser's per-knot functions as code compiled by the system C "
        "compiler, the same plans in every bit: --compile compiles each structure the disk "
        "cache lacks before planning with it (about a second each), --no-compile never uses "
        "compiled code (unset: use what the cache holds, and compile what it lacks in the "
        "background for the next plans; only with --generator optimise)",
    )


def add_protocol_option(group: argparse._ActionsContainer) -> None:
    """Add ``--paper-protocol`` (shared by ``feedback`` and ``benchmark scenes``)."""
    group.add_argument(
        "--paper-protocol",
        action="store_true",
        help="draw every cycle's plan afresh, as the paper did (unset: a plan that succeeded is "
        "planned again while the policy is unchanged, so a success repeats)",
    )


def starts_from_args(args: argparse.Namespace) -> int | None:
    """``--starts``; refused unless ``--generator optimise`` (None: the optimiser's default)."""
    if args.starts is None:
        return None
    _require_optimise("--starts", args)
    if args.starts < 1:
        raise InputError("--starts", None, f"must be at least 1, got {args.starts}")
    return int(args.starts)


def compile_from_args(args: argparse.Namespace) -> bool | None:
    """``--compile`` / ``--no-compile``; refused unless ``--generator optimise`` (None: unset)."""
    if args.compile is not None:
        _require_optimise("--compile" if args.compile else "--no-compile", args)
    return args.compile


def _require_optimise(flag: str, args: argparse.Namespace) -> None:
    """Refuse ``flag``, an option of the ``optimise`` generator, under another ``--generator``."""
    if args.generator != "optimise":
        raise InputError(
            flag, None, f"sets the optimise generator, but --generator is {args.generator}"
        )


def sample_config_from_args(args: argparse.Namespace) -> SampleConfig | None:
    """SampleConfig from the ``--sample-*`` options; None unless ``--generator sample``."""
    given = {
        name: value
        for name, value in (("step_sigma", args.sample_step), ("smooth_steps", args.sample_smooth))
        if value is not None
    }
    if args.generator != "sample":
        if given:
            raise InputError(
                "--sample-step/--sample-smooth",
                None,
                f"set the sample generator, but --generator is {args.generator}",
            )
        return None
    try:
        return SampleConfig(**given)
    except ValueError as exc:
        raise InputError("--sample-step/--sample-smooth", None, str(exc)) from None


def _add_run_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("run")
    g.add_argument(
        "--n-demos",
        type=int,
        default=None,
        metavar="N",
        help=f"demonstrations per trial, drawn balanced across labels where they allow (unset: every "
        f"demonstration given with --demos, else of the bundled task's pool {BUNDLED_N_DEMOS} for a "
        f"point robot, {ARM_RUN_DEFAULTS['n_demos']} for the Franka)",
    )
    g.add_argument("--cycles", type=int, default=5, metavar="C", help="feedback cycles per trial")
    add_protocol_option(g)
    g.add_argument(
        "--trials",
        type=int,
        default=None,
        metavar="T",
        help=f"independent trials (unset: {BUNDLED_TRIALS} with a bundled task's pool, {DEMOS_TRIALS} with "
        "--demos, whose trials all learn from the same demonstrations when --n-demos is unset)",
    )
    g.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    g.add_argument(
        "--generator",
        choices=GENERATORS,
        default=None,
        help=f"how a path is drawn from the policy (unset: {POINT_RUN_DEFAULTS['generator']} for a point "
        f"robot, {ARM_RUN_DEFAULTS['generator']} for the Franka)",
    )
    g.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="check",
        help="how a path is judged: the FCL check, the Drake simulation (Franka), the same "
        "with the plant in a 1 kHz robot process on a loopback socket (hil), or the arm "
        "itself through libfranka (franka: --robot fr3 --robot-ip IP)",
    )
    g.add_argument(
        "--robot",
        choices=ROBOTS,
        default="panda",
        help="the arm of a Franka task: the Panda (every executor) or the FR3 (its limits and "
        "geometry: --executor check, or franka on the arm itself)",
    )
    g.add_argument(
        "--robot-ip",
        metavar="IP",
        default=None,
        help="the arm's address for --executor franka (libfranka, the FR3); no default: "
        "nothing moves without it",
    )
    g.add_argument(
        "--approach",
        action="store_true",
        help="--executor franka: bring the arm to each plan's start first, by the same "
        "controller along a checked path (unset: an arm away from the start is refused)",
    )
    g.add_argument(
        "--judge",
        choices=JUDGES,
        default="auto",
        help="who decides success: Drake's contacts, or a person shown each run's replay "
        "(who may also name the part that failed); human needs --executor drake",
    )
    add_jobs_options(g)
    g.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run the trials on this Dask distributed scheduler (tcp://host:port) instead of here (unset: --jobs on this machine)",
    )
    g.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="write results.json, cycles.jsonl, the states (with every generated path) and the plots "
        "success.png and trial.png here (unset: print the table only, nothing is written)",
    )
    g.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last completed cycle",
    )
    g.add_argument(
        "--no-plots",
        dest="plots",
        action="store_false",
        help="with --out, write the run but not success.png and trial.png (about a second per "
        "run; for sweeps and scripts); --resume on the finished run draws them later",
    )
    g.add_argument("--quiet", action="store_true", help="no progress bar")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``feedback`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser(
        "feedback",
        help="run trials of the negative-feedback loop and tabulate success per cycle",
        description="Run independent trials of the negative-feedback loop: each trial fits a "
        "policy to its demonstrations, then at every cycle generates a path, judges it, "
        "and learns from a failure. Prints the success rate per cycle; with --out also "
        "writes the run (resumable with --resume), every generated path, and plots.",
        formatter_class=DefaultsHelpFormatter,
    )
    _add_task_options(p)
    add_policy_options(p)
    add_sample_options(p)
    add_optimise_options(p)
    _add_run_options(p)
    p.set_defaults(func=_cmd)


def policy_config_from_args(args: argparse.Namespace, scene: Scene) -> PolicyConfig:
    """PolicyConfig from the defaults, then the scene's ``[policy]`` table, then the options given.

    A value out of its range is an ``InputError`` naming the option.
    """
    from negfb.wiring import scene_policy_config

    given = {
        name: getattr(args, dest)
        for dest, name in POLICY_OPTIONS.items()
        if getattr(args, dest) is not None
    }
    base = scene_policy_config(scene)
    try:
        return replace(base, **given)
    except SettingError as exc:
        option = next(dest for dest, name in POLICY_OPTIONS.items() if name == exc.setting)
        raise InputError(f"--{option.replace('_', '-')}", None, str(exc)) from None


def _cmd(args: argparse.Namespace) -> int:
    from negfb.progress import progress_bar
    from negfb.wiring import load_task_pool, load_task_scene, make_executor, make_generator
    from negfb_control.runs.cluster import check_scheduler_address
    from negfb_control.runs.config import ExperimentConfig, check_run_size
    from negfb_control.runs.draw import balance_note
    from negfb_control.runs.execute import run_experiment
    from negfb_control.runs.folder import RunFolder
    from negfb_control.runs.summary import execution_note, format_table
    from sims.judge import check_stdin_open

    if args.resume and args.out is None:
        raise InputError("--resume", None, "needs --out DIR, the run to continue")
    if not args.plots and args.out is None:
        raise InputError("--no-plots", None, "needs --out DIR: without it no plot is drawn anyway")
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    trials = trials_from_args(args)
    if trials >= 1 and args.cycles >= 0:  # smaller ones are named by ExperimentConfig below
        try:
            check_run_size(trials, args.cycles)
        except SettingError as exc:
            raise InputError(f"--{exc.setting}", None, str(exc)) from None
    if args.judge == "human":
        check_stdin_open("--judge human")
    scene, task = load_task_scene(args.task, args.scene)
    # every option the scene alone can refuse is checked before the pool is drawn (the
    # Franka's bundled pool takes seconds of inverse kinematics)
    args.generator = generator_from_args(args, scene)
    policy_config = policy_config_from_args(args, scene)
    check_grid_budget(
        policy_config.cells_for(scene.dim),
        policy_config.mask_cells,
        policy_config.n_steps,
        scene.dim,
    )
    sample_config, starts = sample_config_from_args(args), starts_from_args(args)
    compile_knots = compile_from_args(args)
    out = Path(args.out) if args.out else None
    folder = RunFolder(out) if out is not None else None
    jobs = jobs_from_args(args, args.scheduler)
    if args.judge == "human" and (args.jobs != 1 or args.scheduler):
        raise InputError(
            "--judge", None, "a person judges one run at a time: use --jobs 1 and no --scheduler"
        )
    make_exe = make_executor(
        args.executor,
        scene,
        folder.recordings_folder if folder is not None else None,
        args.judge,
        robot=args.robot,
        robot_ip=args.robot_ip,
        approach=args.approach,
    )
    # load_task_pool takes a DemoSource; its annotation in negfb.wiring still says a str
    pool = load_task_pool(scene, args.task, demo_source_from_args(args), args.seed)  # type: ignore[arg-type]
    n_demos = n_demos_from_args(args, len(pool), scene)
    try:
        config = ExperimentConfig(
            method=args.method,
            n_demos=n_demos,
            cycles=args.cycles,
            trials=trials,
            seed=args.seed,
            task=task,
            generator=args.generator,
            executor=args.executor,
            judge=args.judge,
            policy=policy_config,
            sample=sample_config,
            starts=starts,
            keep_success=not args.paper_protocol,
            arm=None if args.robot == "panda" else args.robot,
            robot_address=args.robot_ip if args.executor == "franka" else None,
            approach=bool(args.approach),
        )
    except SettingError as exc:  # a run size out of range, named by its option
        raise InputError(f"--{exc.setting.replace('_', '-')}", None, str(exc)) from None
    except ValueError as exc:
        raise InputError("options", None, str(exc)) from None
    if n_demos > len(pool):
        raise InputError(
            args.demos or task,
            None,
            f"holds {len(pool)} demonstrations, fewer than --n-demos {n_demos}",
        )
    note = balance_note(pool, n_demos)
    if note is not None:
        print(f"negfb: note: {note}", file=sys.stderr)
    make_gen = make_generator(args.generator, scene, config.sample, config.starts, compile_knots)
    bar = progress_bar(
        config.trials * (config.cycles + 1), f"feedback {task} {args.method}", disable=args.quiet
    )
    try:
        results = run_experiment(
            config,
            pool,
            make_gen,
            make_exe,
            folder,
            resume=args.resume,
            n_jobs=jobs,
            progress=bar.update,
            scheduler=args.scheduler,
            scene=scene,
            notes=lambda note: print(f"negfb: note: {note}", file=sys.stderr),
        )
    finally:
        bar.close()
    print(
        f"{task}: method {args.method}, selection {policy_config.selection}, {n_demos} demos, "
        f"{trials} trials, seed {args.seed}"
    )
    print(format_table(results))
    note = execution_note(results)
    if note is not None:
        print(f"negfb: note: {note}", file=sys.stderr)
    if out is not None:
        print(f"results: {RunFolder(out).results_file}")
        if args.plots:
            from negfb_control.report import plot_run

            plots = plot_run(out, config.identified(pool, scene), pool, scene, results)
            print(f"plots: {', '.join(str(p) for p in plots)}")
        else:
            print("plots: not drawn (--no-plots); --resume on this run draws them")
    return 0
