"""``negfb plan``: fit a policy on demonstrations, learn from failures, write one planned path.

    negfb plan --task planar_simple --demos demos.csv --failures failed.csv --out plan.csv
    negfb plan --task planar_simple --demos demos.csv --failures runs/simple --trial 0 --out plan.csv

The policy is fitted on every demonstration of ``--demos`` with the seed ``--seed`` and the
settings the ``feedback`` command takes (defaults, then the scene's ``[policy]`` table,
then the options given). Each ``--failures`` then teaches it, in the order given, with
``add_failure`` as a feedback cycle does:

- a CSV of one failed path, header ``t,x,y`` (``z`` in 3-D), ``t`` a phase or a time
  stamp (``t_s`` is read as ``t``; time stamps are normalised to phase as the
  demonstrations' are, and other columns are ignored): what this command and
  ``negfb export`` write, so a plan that failed on the robot can be given back; a CSV in
  the demonstrations' long form (with a ``demo`` column) gives one failure per ``demo``;
- a run folder (``negfb feedback --out``): the paths of trial ``--trial`` whose outcome
  teaches (:attr:`negfb_control.interfaces.Outcome.teaches`), every cycle's, from its state
  file (read as ``negfb export`` reads it). A part of a path a person named under
  ``--judge human`` is not kept by a run, so the whole path goes to the selection.

One plan is then generated with ``--generator`` (default ``optimise`` for every scene: on
the test family of generated scenes it succeeds as often as ``sample`` or more at every
kind, 88 against 76 % in 3-D after five cycles (README), and its path is smooth with the
start and goal exact, where a draw of ``sample`` is a random walk; it takes about 0.5 s
per plan on the plane and 7 s on the Franka), from ``numpy.random.default_rng([seed, 1])``,
checked with the scene's check executor (``--no-check`` skips it), and written atomically
to ``--out``:

- point robots: ``t,x,y(,z)``, ``t`` the phase in [0, 1] (the time in seconds if the
  generator timed the plan);
- the Franka: ``t_s,x,y,z,q1..q7``, the tool (cube) path in m and the joint path in rad at
  its times in s from 0: the optimiser's joint path and timing
  (:func:`models.franka.timing.time_joint_path`) when the plan has one, else the joint
  path the check executor itself makes by IK (:meth:`models.franka.plan.JointPlanner.joint_path`,
  timed by phase times the task's duration).

Exit status: 0 when the plan was written, whatever the check found (the summary line says:
success, a collision and with what, a missed goal); 1 when no plan could be made (the
generator gave no finite path, as when IPOPT did not converge, or the Franka's IK found no
joint path): one line on stderr, nothing written; 2 for bad input, one line, nothing
written.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from negfb.help import DefaultsHelpFormatter
from negfb_control.data import AXES, MAX_FIELD_CHARS, MAX_ROWS, Trajectory
from negfb_control.errors import InputError

__all__ = ["register", "read_failure_csv", "MAX_FAILURE_BYTES", "EXIT_NO_PLAN"]

#: Bytes of one ``--failures`` CSV (a path of a million samples takes about 50 MB).
MAX_FAILURE_BYTES = 64 << 20
#: The exit status when no plan could be made (the solver or the IK failed).
EXIT_NO_PLAN = 1
#: The time columns a failure CSV may have (``t_s``: this command's Franka plans).
_TIME_COLUMNS = ("t", "t_s")


def read_failure_csv(path: str | Path, n_dims: int) -> list[Trajectory]:
    """Read the failed path(s) of a CSV: ``t,x,y(,z)``, or the demonstrations' long form.

    Parameters
    ----------
    path
        The file: header ``t`` (or ``t_s``) and ``x,y`` (``z`` when ``n_dims`` is 3), one
        row per sample, other columns ignored; or a file with a ``demo`` column, read by
        :func:`negfb_control.data.load_demos` (one failure per demonstration).
    n_dims
        The scene's dimension.

    Returns
    -------
    list of Trajectory
        The failed paths, time stamps normalised to phase.

    Raises
    ------
    InputError
        Naming the file, the line or column, and the problem: a missing or duplicated
        column, a non-numeric or non-finite value, time that does not increase, fewer than
        two samples, the wrong dimension, a file over :data:`MAX_FAILURE_BYTES`.
    """
    from negfb_control.data import load_demos

    path = Path(path)
    if not path.is_file():
        raise InputError(
            path, None, "no such failures file (a CSV of a failed path, or a run folder)"
        )
    size = path.stat().st_size
    if size > MAX_FAILURE_BYTES:
        raise InputError(
            path,
            None,
            f"is {size / 2**20:.0f} MiB; a failed path's CSV may hold at most "
            f"{MAX_FAILURE_BYTES >> 20} MiB",
        )
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(path, None, "not a UTF-8 text file") from None
    rows = csv.reader(io.StringIO(text, newline=""))
    try:
        header = [h.strip() for h in next(rows, [])]
    except csv.Error as exc:
        raise InputError(path, None, f"line 1: {exc}") from None
    if not header:
        raise InputError(path, None, "is empty")
    for name in dict.fromkeys(header):
        if name and header.count(name) > 1:
            raise InputError(
                path,
                name,
                f"column appears {header.count(name)} times in the header; give each column once",
            )
    if "demo" in header:
        return list(load_demos(path, n_dims=n_dims).demos)
    times = [c for c in _TIME_COLUMNS if c in header]
    if len(times) != 1:
        problem = "missing column" if not times else "give one time column, not both t and t_s"
        raise InputError(
            path,
            "t",
            f"{problem} (header is {','.join(header)}; expected t,{','.join(AXES[:n_dims])})",
        )
    axes = AXES[:n_dims]
    for axis in axes:
        if axis not in header:
            raise InputError(
                path,
                axis,
                f"missing column (header is {','.join(header)}; the scene is {n_dims}-D)",
            )
    if n_dims == 2 and "z" in header:
        raise InputError(path, "z", "the path is 3-D but the scene is 2-D")
    cols = [header.index(times[0]), *(header.index(a) for a in axes)]
    names = [times[0], *axes]
    values: list[list[float]] = []
    line = 1
    try:
        for line, row in enumerate(rows, start=2):
            if not row or all(not f.strip() for f in row):
                continue
            if len(values) >= MAX_ROWS:
                raise InputError(path, None, f"has more than {MAX_ROWS:,} rows")
            if len(row) != len(header):
                raise InputError(
                    path, f"line {line}", f"has {len(row)} fields, the header {len(header)}"
                )
            sample = []
            for c, name in zip(cols, names, strict=True):
                field = row[c].strip()
                if len(field) > MAX_FIELD_CHARS:
                    raise InputError(
                        path, name, f"line {line}: a field longer than {MAX_FIELD_CHARS} characters"
                    )
                try:
                    sample.append(float(field))
                except ValueError:
                    raise InputError(
                        path, name, f"line {line}: {field[:40]!r} is not a number"
                    ) from None
            values.append(sample)
    except csv.Error as exc:
        raise InputError(path, f"line {line + 1}", str(exc)) from None
    if not values:
        raise InputError(path, None, "has a header but no samples")
    array = np.array(values, dtype=float)
    try:
        return [Trajectory.from_times(array[:, 0], array[:, 1:])]
    except InputError as exc:
        raise InputError(path, exc.field, exc.problem) from None


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def _check_out(args: argparse.Namespace) -> Path:
    """Refuse ``--out`` unless a new ``.csv`` (or ``--force``) that is none of the inputs."""
    from negfb.checks import check_output_folder
    from negfb_control.io import confined

    out = Path(args.out)
    if out.suffix.lower() != ".csv":
        raise InputError(
            "--out", None, f"{out!s:.200} must end in .csv (the plan is written as CSV)"
        )
    if out.is_dir():
        raise InputError("--out", None, f"{out} is a folder, not a file")
    check_output_folder(out.parent if str(out.parent) else Path("."), "--out")
    inputs = [("--demos", args.demos), ("--scene", args.scene)] + [
        ("--failures", f) for f in args.failures or []
    ]
    for option, given in inputs:
        if given is None:
            continue
        path = Path(given)
        if path.is_dir():
            if path.resolve() in out.resolve().parents:
                raise InputError(
                    "--out",
                    None,
                    f"{out} is inside the run folder {path} given with {option}; "
                    "write the plan elsewhere",
                )
        elif (
            out.exists() and path.exists() and _same_file(out, path)
        ) or out.resolve() == path.resolve():
            raise InputError(
                "--out", None, f"{out} is the input given with {option}; write the plan elsewhere"
            )
    if out.exists() and not args.force:
        raise InputError("--out", None, f"{out} exists; pass --force to replace it")
    confined(
        out.resolve().parent if not out.is_symlink() else Path(os.path.abspath(out)).parent, out
    )
    return out


def _load_failures(args: argparse.Namespace, scene: Any) -> list[tuple[str, list[Trajectory]]]:
    """Every ``--failures`` as (what to call it, its failed paths), checked before anything runs."""
    from negfb.export_cmd import load_run, teaches
    from negfb_control.identity import scene_sha256
    from negfb_control.runs.folder import RunFolder

    given = args.failures or []
    runs = [f for f in given if Path(f).is_dir()]
    if args.trial is not None and not runs:
        raise InputError(
            "--trial", None, "chooses the trial of a run folder given with --failures, but none is"
        )
    trial = 0 if args.trial is None else args.trial
    loaded = []
    for item in given:
        path = Path(item)
        if not path.is_dir():
            loaded.append((str(path), read_failure_csv(path, scene.dim)))
            continue
        data = load_run(path, [trial])
        state = data.states[trial]
        source = RunFolder(path).state_file(trial)
        failed = [
            p
            for p, r in zip(state.paths, state.records, strict=True)
            if p is not None and teaches(r, source)
        ]
        if failed and failed[0].n_dims != scene.dim:
            raise InputError(
                path, None, f"its paths are {failed[0].n_dims}-D but the scene is {scene.dim}-D"
            )
        if data.config.scene_sha256 not in (None, scene_sha256(scene)):
            print(
                f"negfb: note: {path} was run on another scene than this one (scene_sha256 differs); its "
                "failed paths are learned from all the same",
                file=sys.stderr,
            )
        loaded.append((f"{path} trial {trial}", failed))
    return loaded


def _franka_joint_path(executor: Any, plan: Any) -> tuple[np.ndarray, np.ndarray, str] | str:
    """The plan's joint path (n, 7) and times (n,) s from 0, and where they came from; or why none.

    The check executor's own :meth:`models.franka.plan.JointPlanner.joint_path`: the plan's
    joint path and times if it has them, else IK of its Cartesian path. A joint path without
    times is timed as the Drake executor times it (:func:`models.franka.timing.time_joint_path`).
    """
    path = executor.planner.joint_path(plan)
    if path.failure is not None:
        return str(path.failure.get("reason", "no joint path"))
    q = np.asarray(path.q, dtype=float)[:, :7]
    made = "the optimiser's joint path" if plan.joint_path is not None else "a joint path by IK"
    times = path.times
    if times is None:
        from models.franka.timing import time_joint_path

        task = executor.task
        times = time_joint_path(
            q,
            min_duration=task.duration,
            model=executor.planner.model,
            finger_opening=task.finger_opening,
        ).times
    times = np.asarray(times, dtype=float)
    if times.shape != (len(q),) or np.any(np.diff(times) <= 0):
        return f"its times are not strictly increasing, shape ({len(q)},)"
    return q, times - times[0], made


def _franka_csv(x: np.ndarray, q: np.ndarray, times: np.ndarray) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["t_s", "x", "y", "z", *(f"q{j + 1}" for j in range(q.shape[1]))])
    for k in range(len(q)):
        writer.writerow(
            [
                repr(float(times[k])),
                *(repr(float(v)) for v in x[k]),
                *(repr(float(v)) for v in q[k]),
            ]
        )
    return out.getvalue()


def verdict(outcome: Any, units: str = "") -> str:
    """The check's outcome in a few words: success (its clearance in ``units``), a collision and with what, a missed goal."""
    from negfb.export_cmd import where_summary

    if outcome is None:
        return "not checked (--no-check)"
    if outcome.status == "success":
        clearance = outcome.min_clearance
        unit = f" {units}" if units else ""
        return "success" + (f" (clearance {clearance:.4g}{unit})" if np.isfinite(clearance) else "")
    where = where_summary(outcome.status, outcome.where)
    word = {
        "collision": "collision with",
        "missed_goal": "missed goal",
        "execution_failed": "execution failed:",
        "generator_failed": "no plan:",
    }.get(outcome.status, outcome.status)
    return f"{word} {where}".strip()


def _cmd(args: argparse.Namespace) -> int:
    from negfb.checks import check_grid_budget
    from negfb.export_cmd import path_csv
    from negfb.feedback_cmd import (
        compile_from_args,
        policy_config_from_args,
        sample_config_from_args,
        starts_from_args,
    )
    from negfb.robots import kind_of
    from negfb.wiring import load_task_pool, load_task_scene, make_executor, make_generator
    from negfb_control.io import atomic_write_text
    from negfb_control.policies import build_policy

    # every input checked before anything is fitted or written
    out = _check_out(args)
    scene, task = load_task_scene(args.task, args.scene)
    policy_config = policy_config_from_args(args, scene)
    check_grid_budget(
        policy_config.cells_for(scene.dim),
        policy_config.mask_cells,
        policy_config.n_steps,
        scene.dim,
    )
    sample_config, starts = sample_config_from_args(args), starts_from_args(args)
    failures = _load_failures(args, scene)
    compile_knots = compile_from_args(args)
    # the pool last: the Franka's bundled one takes seconds of inverse kinematics
    pool = load_task_pool(scene, args.task, args.demos, args.seed)
    # a robot with joints (the Franka) writes its joint path, which its check executor
    # (FrankaCheckExecutor) makes: it lends its planner and world
    joints = kind_of(scene).has_joints
    generator = make_generator(args.generator, scene, sample_config, starts, compile_knots)()
    executor: Any = make_executor("check", scene)() if args.check or joints else None

    policy = build_policy(args.method, pool, policy_config, args.seed)
    taught = 0
    for _, paths in failures:
        for path in paths:
            policy.add_failure(path)
            taught += 1
    plan = generator.generate(policy, np.random.default_rng([args.seed, 1]))
    if not plan.ok:
        print(
            f"negfb: no plan: the {args.generator} generator gave no path ({plan.status}); nothing written "
            f"to {out}; try another --seed, or --generator sample",
            file=sys.stderr,
        )
        return EXIT_NO_PLAN
    traj = plan.trajectory
    assert traj is not None  # plan.ok
    if joints:
        joint = _franka_joint_path(executor, plan)
        if isinstance(joint, str):
            print(
                f"negfb: no plan: the {args.generator} generator's path has no joint path ({joint}); nothing "
                f"written to {out}; try another --seed, or --generator optimise",
                file=sys.stderr,
            )
            return EXIT_NO_PLAN
        q, times, made = joint
        # the optimiser's tool path is the forward kinematics of its joint path, IK's joint path that of the path
        x = traj.x if len(traj.x) == len(q) else executor.world.tool_positions(q)
        text, timing = _franka_csv(x, q, times), f"t_s 0 to {times[-1]:.3g} s, {made}"
    elif plan.times is not None:
        stamps = np.asarray(plan.times, dtype=float)
        text, timing = (
            path_csv(traj, stamps - stamps[0]),
            f"t in s, 0 to {stamps[-1] - stamps[0]:.3g}",
        )
    else:
        text, timing = path_csv(traj), "t the phase"
    outcome = executor.execute(plan) if args.check else None
    atomic_write_text(out, text, root=Path(os.path.abspath(out)).parent)
    learned = f"{taught} failed path(s) learned" if failures else "no failures given"
    print(
        f"{out}: {task}, {traj.n_steps} samples ({timing}), {args.generator} generator, {learned}; "
        f"check: {verdict(outcome, scene.units)}"
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``plan`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    from negfb.feedback_cmd import (
        add_optimise_options,
        add_policy_options,
        add_sample_options,
    )
    from negfb.wiring import GENERATORS, TASKS

    p = sub.add_parser(
        "plan",
        help="fit a policy on demonstrations, learn from failures, write one planned path",
        description="Fit a policy on the demonstrations, teach it each failed path given with "
        "--failures (a CSV t,x,y(,z), or a run folder: the failed paths of one of its "
        "trials), plan one path from it, check it against the scene, and write it as "
        "CSV: t,x,y(,z) for point robots (t the phase), t_s,x,y,z,q1..q7 for the "
        "Franka. Exit status 0 when the plan was written, even if the check found a "
        "collision (the summary line says so); 1 when no plan could be made (the "
        "solver or the IK failed), nothing written; 2 for bad input.",
        formatter_class=DefaultsHelpFormatter,
    )
    g = p.add_argument_group("task")
    g.add_argument("--task", choices=TASKS, help="a bundled task's scene; give --task or --scene")
    g.add_argument("--scene", metavar="FILE", help="a scene TOML file instead of --task")
    g.add_argument(
        "--demos", metavar="FILE", required=True, help="the demonstrations to fit (CSV or NPZ)"
    )
    g.add_argument(
        "--failures",
        metavar="RUN_OR_CSV",
        nargs="+",
        action="extend",
        default=None,
        help="failed paths to learn from, in order: CSV files (t,x,y(,z)) or run folders (the paths "
        "of --trial whose outcome teaches) (unset: none)",
    )
    g.add_argument(
        "--trial",
        type=int,
        default=None,
        help="which trial of a run folder given with --failures (unset: trial 0)",
    )
    add_policy_options(p)
    add_sample_options(p)
    add_optimise_options(p)
    g = p.add_argument_group("plan")
    g.add_argument(
        "--generator",
        choices=GENERATORS,
        default="optimise",
        help="how the path is made from the policy: the optimiser (smooth, start and goal exact), or "
        "a draw of the sampler",
    )
    g.add_argument(
        "--seed", type=int, default=0, help="seed of the policy's fit and of the plan's draw"
    )
    g.add_argument(
        "--check",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="check the plan with the scene's collision check and goal tolerance (default: check)",
    )
    g.add_argument("--out", metavar="FILE", required=True, help="the plan's CSV file (.csv)")
    g.add_argument("--force", action="store_true", help="replace an existing --out")
    p.set_defaults(func=_cmd)
