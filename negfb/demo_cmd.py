"""``negfb demo``: the main job on built-in defaults (the README's first command).

Runs the simple ambiguous task through PoE negative feedback against no feedback, draws
one trial's demonstrations, mask and every cycle's path (as its run kept them); then one Franka trial (three
demonstrations, PoE, the CasADi optimiser, the FCL check, the Drake simulation) until it
succeeds or three cycles pass, with the standalone HTML replay of its last run; and
writes a short report of both.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from negfb.help import DefaultsHelpFormatter
from negfb_control.errors import InputError
from negfb_control.extras import require

__all__ = ["register"]


def _cmd(args: argparse.Namespace) -> int:
    from negfb.progress import progress_bar
    from negfb.wiring import load_task, make_executor, make_generator
    from negfb_control.io import atomic_write_text
    from negfb_control.policies import PolicyConfig
    from negfb_control.report import comparison_table, plot_run_trials, plot_success
    from negfb_control.runs.config import ExperimentConfig
    from negfb_control.runs.execute import run_experiment
    from negfb_control.runs.folder import RunFolder

    out = Path(args.out)
    if _check_demo_folder(out, args.force):
        if args.force:
            _clear_demo(out)
            print(
                f"negfb: note: {out}: the earlier demo was removed; running afresh", file=sys.stderr
            )
        else:
            print(
                f"negfb: note: {out}: continuing the earlier demo (finished runs are reused, the plots and "
                "report drawn again; --force starts afresh)",
                file=sys.stderr,
            )
    if not args.no_franka:
        for extra in ("franka", "sim"):
            require(extra, "negfb demo's Franka trial (--no-franka runs the planar part alone)")
    scene, pool, task = load_task("planar_simple", None, None, args.seed)
    rows, runs = [], {}
    for method in ("poe", "none"):
        config = ExperimentConfig(
            method=method, n_demos=2, cycles=5, trials=args.trials, seed=args.seed, task=task
        )
        run_dir = RunFolder(out / f"planar_simple_{method}")
        runs[method] = (config.identified(pool, scene), run_dir)
        bar = progress_bar(config.trials * 6, f"demo planar_simple {method}", disable=args.quiet)
        try:
            results = run_experiment(
                config,
                pool,
                make_generator("sample", scene),
                make_executor("check", scene),
                run_dir,
                resume=run_dir.config_file.exists(),
                progress=bar.update,
                scene=scene,
            )
        finally:
            bar.close()
        rows.append(("PoE negative feedback" if method == "poe" else "no feedback", results))
    plot_success(
        rows,
        out / "success.png",
        f"planar_simple, 2 demonstrations, mask {PolicyConfig().threshold:g} %",
        root=out,
    )
    # one trial drawn in full, from the paths its run kept
    config, run_dir = runs["poe"]
    plot_run_trials(
        run_dir.path,
        config,
        pool,
        scene,
        out / "trial.png",
        "one trial of PoE feedback: demonstrations, mask-free cells (shaded), every cycle's path",
        [0],
        root=out,
    )
    table = comparison_table(rows)
    report = (
        f"# negfb demo\n\nTask `planar_simple` (over or under one disk), 2 demonstrations per trial, "
        f"{args.trials} trials, seed {args.seed}. Success rate (%) of the policy after c feedback cycles:\n\n"
        f"{table}\n\n![success](success.png)\n\n![trial](trial.png)\n"
    )
    if not args.no_franka:
        report += _franka_trial(out, args.seed, args.quiet)
    atomic_write_text(out / "report.md", report, root=out)
    print(table)
    print(f"\nwritten: {out / 'report.md'}, {out / 'success.png'}, {out / 'trial.png'}")
    return 0


#: What ``negfb demo`` writes into its own folder that a run also has (the plots).
DEMO_FILES = ("success.png", "success.svg", "trial.png")
#: Everything else ``negfb demo`` writes into its folder: the report, a run per method, the Franka trial.
DEMO_OWN = ("report.md", "planar_simple_poe", "planar_simple_none", "franka")


def _clear_demo(out: Path) -> None:
    """Remove what an earlier demo wrote into ``out`` (its files and folders only), for ``--force``."""
    import shutil

    for name in (*DEMO_FILES, *DEMO_OWN):
        path = out / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()


def _check_demo_folder(out: Path, force: bool) -> bool:
    """Whether ``out`` holds an earlier demo (to continue, or with ``force`` to replace); refuse it if it holds another command's output.

    A folder holding another command's run (its ``config.json``, ``state/``, ...: what
    ``negfb_control.runs.folder.RunFolder`` refuses to mix a fresh run into) or another command's
    report is refused whatever ``force`` says: the demo would mix its files into it and
    overwrite its plots.
    """
    from negfb_control.runs.folder import RUN_FILES, RunFolder

    theirs = [
        name
        for name in RUN_FILES
        if name not in DEMO_FILES and ((out / name).exists() or (out / name).is_symlink())
    ]
    if theirs:
        try:
            RunFolder(out).check_fresh()
        except InputError as exc:
            raise InputError(
                out,
                None,
                f"{exc.problem.split(';')[0]}: another command's run, which the demo "
                "would mix its files into; choose another --out",
            ) from None
    report = out / "report.md"
    if report.is_file():
        with open(report, "rb") as fh:
            first = fh.readline()
        if not first.startswith(b"# negfb demo"):
            raise InputError(
                out, None, "holds a report.md that is not a demo's; choose another --out"
            )
        return True
    return any((out / name).exists() for name in DEMO_OWN)


def _franka_trial(out: Path, seed: int, quiet: bool) -> str:
    """One Franka trial in Drake; returns its report section."""
    import numpy as np

    from negfb.wiring import load_task, make_generator, scene_policy_config
    from negfb_control.feedback import learn_until_success
    from negfb_control.policies import build_policy
    from negfb_control.runs.draw import draw_demos
    from sims.replay import load_recording, replay

    if not quiet:
        print(
            "franka_pick_place: one trial in Drake (optimise, FCL check, simulate) ...",
            file=sys.stderr,
        )
    scene, pool, _ = load_task("franka_pick_place", None, None, seed)
    rng = np.random.default_rng([seed, 0])
    policy = build_policy(
        "poe", draw_demos(pool, 3, rng), scene_policy_config(scene), int(rng.integers(2**31 - 1))
    )
    generator = make_generator("optimise", scene)()
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor

    # simulate even plans the FCL check rejects, so that the demo always shows Drake at work
    executor = make_drake_executor(
        scene, DrakeExecutorConfig(simulate_all=True), out / "franka" / "recordings"
    )
    result = learn_until_success(policy, generator, executor, rng, max_cycles=2)
    lines = [
        "\n## One Franka trial in Drake\n",
        "| cycle | outcome | where | Drake | IPOPT iterations |",
        "|---|---|---|---|---|",
    ]
    recording = None
    for r in result.records:
        where = r.where.get("obstacle") or r.where.get("distance") or ""
        lines.append(
            f"| {r.cycle} | {r.status} | {r.where.get('body', '')} {where} | {r.details.get('drake', '')} | "
            f"{r.generator.get('iterations', '')} |"
        )
        recording = r.details.get("recording") or recording
    if recording:
        html = out / "franka" / "replay.html"
        replay(load_recording(recording), html, root=out)
        lines.append(
            f"\nReplay of the last run: [{html.name}](franka/{html.name}) (standalone HTML)."
        )
        print(f"franka replay: {html}")
    lines.append(
        f"\n{'Succeeded' if result.success else 'Not solved'} after {len(result.records) - 1} feedback cycle(s)."
    )
    return "\n".join(lines) + "\n"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser(
        "demo",
        help="the main job on built-in defaults: PoE feedback on the simple task, with plots",
        description="Run the simple ambiguous task with PoE negative feedback and without feedback, "
        "plot the success rates and one trial, then run one Franka trial in Drake with "
        "its HTML replay, and write a short report. Run again to continue it (finished runs "
        "are reused), or with --force to start afresh.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument(
        "--out", metavar="DIR", default="runs/demo", help="where the report and plots go"
    )
    p.add_argument("--trials", type=int, default=30, help="trials per method")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    p.add_argument(
        "--force", action="store_true", help="remove an earlier demo in --out and start afresh"
    )
    p.add_argument(
        "--no-franka", action="store_true", help="skip the Franka trial in Drake (planar part only)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd)
