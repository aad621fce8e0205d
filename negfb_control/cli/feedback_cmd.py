"""``negfb feedback``: trials of the negative-feedback loop, success tabulated per cycle.

    negfb feedback --task planar_simple --method poe --selection mask --threshold 50 \
                   --n-demos 2 --cycles 5 --trials 100 --out runs/simple

The policy's settings come from :class:`negfb_control.policies.PolicyConfig`'s defaults,
then the scene's ``[policy]`` table, then the options given.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from negfb_control.cli.checks import check_grid_budget
from negfb_control.cli.help import DefaultsHelpFormatter
from negfb_control.cli.wiring import EXECUTORS, GENERATORS, JUDGES, TASKS
from negfb_control.errors import InputError
from negfb_control.gmr import READOUTS
from negfb_control.masks import SELECTIONS
from negfb_control.policies import METHODS, PolicyConfig
from negfb_control.sampling import SampleConfig
from negfb_control.scene import Scene

__all__ = ["register", "SELECTION_CHOICES"]

#: ``--selection``: every selection but ``manual``, whose phase range a person names when
#: judging a run (``--judge human``), not an option.
SELECTION_CHOICES: tuple[str, ...] = tuple(s for s in SELECTIONS if s != "manual")


def _add_task_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("task")
    g.add_argument("--task", choices=TASKS,
                   help="a bundled task (scene and demonstration generator); give --task or --scene")
    g.add_argument("--scene", metavar="FILE", help="a scene TOML file instead of --task")
    g.add_argument("--demos", metavar="FILE", help="demonstrations (CSV or NPZ); default: the bundled generator's pool")


def add_policy_options(p: argparse.ArgumentParser) -> None:
    """Add the policy options (shared by ``feedback`` and ``benchmark scenes``) to ``p``."""
    d = PolicyConfig()
    g = p.add_argument_group("policy")
    g.add_argument("--method", choices=METHODS, default="poe",
                   help="how failures enter: product of experts (the paper), mixture of experts, "
                        "negative weighting, or no feedback (default: %(default)s)")
    g.add_argument("--selection", choices=SELECTION_CHOICES, default=d.selection,
                   help="which part of a failure is learned from (default: %(default)s)")
    g.add_argument("--threshold", type=float, default=d.threshold, metavar="PERCENT",
                   help="mask: protect cells crossed by more than this percent of demonstrations (default: %(default)s)")
    g.add_argument("--mask-cells", type=int, default=d.mask_cells, metavar="N",
                   help="mask cells per axis (default: %(default)s)")
    g.add_argument("--cells", type=int, default=None, metavar="N",
                   help="density grid cells per axis (default: 64 in 2-D, 24 in 3-D)")
    g.add_argument("--components", type=int, default=d.n_components, metavar="K",
                   help="components of the positive GMM (default: %(default)s)")
    g.add_argument("--readout", choices=READOUTS, default=d.readout,
                   help="GMR readout of the positive expert (default: %(default)s, the paper's)")
    g.add_argument("--beta", type=float, default=d.beta, help="avoidance strength in (0, 1] (default: %(default)s)")
    g.add_argument("--avoid-reach", type=float, default=None, metavar="RHO",
                   help="avoidance expert's reach across the path, in standard deviations of the "
                        f"demonstrations at that phase (unset: the scene's [policy] avoid_reach, else {d.avoid_reach})")
    g.add_argument("--avoid-components", type=int, default=None, metavar="K",
                   help="components of each avoidance expert along its failed path "
                        f"(unset: the scene's [policy] avoid_components, else {d.avoid_components})")
    g.add_argument("--avoid-floor", type=float, default=None, metavar="W",
                   help="avoidance expert's reach along every axis, in the demonstrations' overall standard "
                        f"deviations (unset: the scene's [policy] avoid_floor, else {d.avoid_floor})")


def add_sample_options(p: argparse.ArgumentParser) -> None:
    """Add the ``sample`` generator's options (shared by ``feedback`` and ``benchmark scenes``)."""
    d = SampleConfig()
    g = p.add_argument_group("sample generator")
    g.add_argument("--sample-step", type=float, default=d.step_sigma, metavar="CELLS",
                   help="random-walk width of a drawn path, in grid cells per phase step")
    g.add_argument("--sample-smooth", type=float, default=d.smooth_steps, metavar="PHASES",
                   help="time smoothing of a drawn path, in phases (0: none)")


def sample_config_from_args(args: argparse.Namespace) -> SampleConfig:
    """SampleConfig from the ``--sample-*`` options."""
    try:
        return SampleConfig(step_sigma=args.sample_step, smooth_steps=args.sample_smooth)
    except ValueError as exc:
        raise InputError("--sample-step/--sample-smooth", None, str(exc)) from None


def _add_run_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("run")
    g.add_argument("--n-demos", type=int, default=2, metavar="N", help="demonstrations per trial")
    g.add_argument("--cycles", type=int, default=5, metavar="C", help="feedback cycles per trial")
    g.add_argument("--trials", type=int, default=100, metavar="T", help="independent trials")
    g.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    g.add_argument("--generator", choices=GENERATORS, default="sample", help="how a path is drawn from the policy")
    g.add_argument("--executor", choices=EXECUTORS, default="check",
                   help="how a path is judged: the FCL check, or the Drake simulation (Franka)")
    g.add_argument("--judge", choices=JUDGES, default="auto",
                   help="who decides success: Drake's contacts, or a person shown each run's replay "
                        "(who may also name the part that failed); human needs --executor drake")
    g.add_argument("--jobs", type=int, default=1, metavar="J", help="trials run in parallel (joblib)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run the trials on this Dask distributed scheduler (tcp://host:port) instead of here (unset: --jobs on this machine)")
    g.add_argument("--out", metavar="DIR", default=None, help="write results.json, cycles.jsonl and states here (unset: print the table only, nothing is written)")
    g.add_argument("--resume", action="store_true", help="continue the run in --out from its last completed cycle")
    g.add_argument("--quiet", action="store_true", help="no progress bar")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``feedback`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser("feedback", help="run trials of the negative-feedback loop and tabulate success per cycle",
                       formatter_class=DefaultsHelpFormatter)
    _add_task_options(p)
    add_policy_options(p)
    add_sample_options(p)
    _add_run_options(p)
    p.set_defaults(func=_cmd)


def policy_config_from_args(args: argparse.Namespace, scene: Scene) -> PolicyConfig:
    """PolicyConfig from the defaults, then the scene's ``[policy]`` table, then the options given."""
    from negfb_control.cli.wiring import scene_policy_config

    base = scene_policy_config(scene)
    reach = args.avoid_reach if args.avoid_reach is not None else base.avoid_reach
    floor = args.avoid_floor if args.avoid_floor is not None else base.avoid_floor
    k_avoid = args.avoid_components if args.avoid_components is not None else base.avoid_components
    try:
        return replace(base, n_components=args.components, readout=args.readout, n_cells=args.cells,
                       selection=args.selection, threshold=args.threshold, mask_cells=args.mask_cells,
                       beta=args.beta, avoid_reach=reach, avoid_floor=floor,
                       avoid_components=k_avoid)
    except ValueError as exc:
        raise InputError("options", None, str(exc)) from None


def _cmd(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from negfb_control.cli.wiring import load_task, make_executor, make_generator
    from negfb_control.experiment import ExperimentConfig, format_table, run_experiment
    from sims.judge import check_stdin_open

    if args.resume and args.out is None:
        raise InputError("--resume", None, "needs --out DIR, the run to continue")
    if args.judge == "human":
        check_stdin_open("--judge human")
    scene, pool, task = load_task(args.task, args.scene, args.demos, args.seed)
    policy_config = policy_config_from_args(args, scene)
    check_grid_budget(policy_config.cells_for(scene.dim), policy_config.mask_cells, policy_config.n_steps, scene.dim)
    try:
        config = ExperimentConfig(method=args.method, n_demos=args.n_demos, cycles=args.cycles, trials=args.trials,
                                  seed=args.seed, task=task, generator=args.generator, executor=args.executor,
                                  policy=policy_config, sample=sample_config_from_args(args))
    except ValueError as exc:
        raise InputError("options", None, str(exc)) from None
    if args.n_demos > len(pool):
        raise InputError(args.demos or task, None, f"holds {len(pool)} demonstrations, fewer than --n-demos {args.n_demos}")
    out = Path(args.out) if args.out else None
    if args.judge == "human" and (args.jobs != 1 or args.scheduler):
        raise InputError("--judge", None, "a person judges one run at a time: use --jobs 1 and no --scheduler")
    make_gen = make_generator(args.generator, scene, config.sample)
    make_exe = make_executor(args.executor, scene, out / "recordings" if out is not None else None, args.judge)
    bar = tqdm(total=config.trials * (config.cycles + 1), desc=f"{task} {args.method}", unit="cycle",
               disable=args.quiet, file=sys.stderr)
    try:
        results = run_experiment(config, pool, make_gen, make_exe, out, resume=args.resume, n_jobs=args.jobs,
                                 progress=bar.update, scheduler=args.scheduler)
    finally:
        bar.close()
    print(f"{task}: method {args.method}, selection {args.selection}, {args.n_demos} demos, "
          f"{args.trials} trials, seed {args.seed}")
    print(format_table(results))
    if out is not None:
        print(f"results: {out / 'results.json'}")
    return 0
