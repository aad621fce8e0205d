"""``negfb experiment``: the paper's experiments as named groups of runs, with a report.

    negfb experiment simple_methods --out runs/paper --trials 100
    negfb experiment paper --out runs/paper --jobs 2   # every group (about an hour here)
    negfb experiment paper --out runs/quick --quick    # every group, 10 trials (4 on the Franka)

The groups are the paper's figures: the simple task's methods and selections, the slalom's
methods and selections, the Franka pick-and-place simulated in Drake (its own, smaller
trial count: each trial simulates every plan the FCL check passes), and the positive-only
tools people use today as further no-feedback rows. What they hold, and the paper's
reported figures, are data in :mod:`negfb.paper_catalogue`; this module runs
them and writes the report.

Each run is an ordinary ``feedback`` run in ``OUT/GROUP/NAME`` (resumable with
``--resume``); the group's table goes to ``OUT/GROUP/table.md`` and its plot to
``OUT/GROUP/success.png``; ``OUT/report.md`` collects every group that has finished.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from negfb.help import DefaultsHelpFormatter
from negfb.jobs import add_jobs_options, jobs_from_args
from negfb.paper_catalogue import (
    EFFICIENCY_DEMOS,
    EFFICIENCY_GROUP,
    GROUPS,
    MISSION_ROWS,
    PAPER_FIGURES,
    PAPER_ROBOT_DATASET_BYTES,
    PAPER_ROBOT_POE_BYTES,
    Group,
    RunSpec,
    method_label,
    run_name,
)
from negfb_control.errors import InputError
from negfb_control.io import read_json

if TYPE_CHECKING:
    from negfb_control.feedback import CycleRecord

__all__ = [
    "register",
    "run_group",
    "RunFolders",
    "paper_section",
    "efficiency_section",
    "check_group_needs",
    "check_group_layout",
    "plans_note",
]


class RunFolders:
    """The finished runs under ``out`` (``OUT/GROUP/RUN_NAME``), read as the catalogue's figures need them."""

    def __init__(self, out: Path) -> None:
        self.out = out

    def results(self, group: str, label: str) -> dict[str, Any] | None:
        """Read the run's ``results.json``; None if it has not finished."""
        from negfb_control.runs.folder import RunFolder

        path = RunFolder(self.out / group / run_name(label)).results_file
        if not path.exists():
            return None
        results = read_json(path, "a finished run's results")
        rate, solved = results.get("success_rate"), results.get("solved_by")
        for name, value in (("success_rate", rate), ("solved_by", solved)):
            if not (
                isinstance(value, list)
                and value
                and all(
                    isinstance(v, int | float) and not isinstance(v, bool) and 0 <= v <= 1
                    for v in value
                )
            ):
                raise InputError(
                    path,
                    name,
                    f"is not a rate per cycle; resume group {group!r} to rebuild it from "
                    "the trial states",
                )
        interval = results.get("success_interval")
        pairs = interval is None or (
            isinstance(interval, list)
            and len(interval) == len(rate)
            and all(
                isinstance(p, list) and len(p) == 2 and all(isinstance(v, int | float) for v in p)
                for p in interval
            )
        )
        if not (
            isinstance(results.get("n_trials"), int)
            and isinstance(results.get("config"), dict)
            and isinstance(results.get("plans", {}), dict)
            and len(solved) == len(rate)
            and pairs
        ):
            raise InputError(
                path,
                None,
                f"is not a run's results; resume group {group!r} to rebuild it from the "
                "trial states",
            )
        return results

    def cycles(self, group: str, label: str) -> list[CycleRecord]:
        """Read the run's cycle records (``cycles.jsonl``); empty if there are none."""
        from negfb_control.runs.folder import RunFolder

        folder = RunFolder(self.out / group / run_name(label))
        if not folder.cycles_file.exists():
            return []

        def refuse(message: str) -> None:
            raise ValueError(message)

        try:
            return folder.read_cycle_log(warn=refuse)
        except (OSError, ValueError) as exc:
            raise InputError(
                folder.cycles_file,
                None,
                f"not a log of cycle records ({str(exc).removeprefix(f'{folder.cycles_file}: ')}); "
                f"resume group {group!r} to rebuild it from the trial states",
            ) from None


def _run_one(
    group: Group,
    spec: RunSpec,
    run_dir: Path,
    trials: int,
    seed: int,
    cycles: int,
    jobs: int,
    resume: bool,
    quiet: bool,
    scheduler: str | None,
) -> dict[str, Any]:
    """One run of a group: a feedback run (or a no-feedback baseline) into ``run_dir``."""
    from negfb.progress import progress_bar
    from negfb.wiring import (
        load_task,
        make_executor,
        make_generator,
        scene_policy_config,
    )
    from negfb_control.runs.config import ExperimentConfig
    from negfb_control.runs.execute import run_experiment
    from negfb_control.runs.folder import RunFolder

    folder = RunFolder(run_dir)
    if folder.results_file.exists() and not resume:
        raise InputError(
            run_dir, None, "already holds a run; use --resume to continue or choose another --out"
        )
    scene, pool, _ = load_task(spec.task, None, None, seed)
    # the same policy defaults as ``negfb feedback``: the scene's [policy] table, then the run's selection
    policy = replace(
        scene_policy_config(scene),
        selection=spec.selection,
        threshold=spec.threshold,
        readout=spec.readout,
    )
    method, generator, make_policy, make_gen = spec.method, spec.generator, None, None
    if spec.baseline is not None:  # a positive-only model of another package, drawing its own paths
        import functools

        from negfb_control.baselines import BaselineGenerator, fit_baseline

        method, generator, make_gen = spec.baseline, BaselineGenerator.name, BaselineGenerator
        make_policy = functools.partial(fit_baseline, method, start=scene.start)
    config = ExperimentConfig(
        method=method,
        n_demos=spec.n_demos,
        cycles=cycles,
        trials=trials,
        seed=seed,
        task=spec.task,
        generator=generator,
        executor=spec.executor,
        policy=policy,
        keep_success=False,  # the paper's protocol: the catalogue reproduces its figures
    ).identified(pool, scene)
    # a finished run is resumed like an unfinished one: checked against its config.json, and its
    # results.json rebuilt from the trial states (never trusted as it is), with a note if it disagreed
    executor = make_executor(spec.executor, scene)
    bar = progress_bar(
        trials * (cycles + 1), f"experiment {group.name}: {spec.label}", disable=quiet
    )
    try:
        return run_experiment(
            config,
            pool,
            make_gen or make_generator(generator, scene, None, config.starts),
            executor,
            folder,
            resume=folder.config_file.exists(),
            n_jobs=jobs,
            progress=bar.update,
            scheduler=scheduler,
            make_policy=make_policy,
            scene=scene,
            notes=lambda note: print(f"negfb: note: {note}", file=sys.stderr),
        )
    finally:
        bar.close()


def run_group(
    group: str,
    out: Path,
    trials: int,
    seed: int,
    cycles: int,
    jobs: int,
    resume: bool,
    quiet: bool,
    scheduler: str | None = None,
) -> list[tuple[str, dict[str, Any]]]:
    """Run every run of a group into ``out/group`` and write its table and plot.

    Parameters
    ----------
    group
        A name in :data:`negfb.paper_catalogue.GROUPS`.
    out
        The experiment's folder; the group's runs go to ``out/group/RUN_NAME``, its table
        to ``out/group/table.md`` and its plot to ``out/group/success.png``.
    trials, seed, cycles
        Of every run of the group (a finished run with other settings is refused).
    jobs, scheduler
        Trials in parallel on the local host (joblib), or on a Dask scheduler's address.
    resume
        Reuse finished runs and continue unfinished ones (else a finished run is an error).
    quiet
        No progress bars.

    Returns
    -------
    list of (str, dict)
        Each run's label and its results, in the group's order.
    """
    from negfb_control.io import atomic_write_text
    from negfb_control.report import comparison_table, plot_success

    g = GROUPS[group]
    rows = [
        (
            spec.label,
            _run_one(
                g,
                spec,
                out / group / spec.run_name,
                trials,
                seed,
                cycles,
                jobs,
                resume,
                quiet,
                scheduler,
            ),
        )
        for spec in g.runs
    ]
    table = comparison_table(rows)
    atomic_write_text(
        out / group / "table.md",
        f"## {g.title}\n\nsuccess rate (%) per feedback cycle, "
        f"{trials} trials, seed {seed}\n\n{table}\n{plans_note(rows)}",
        root=out,
    )
    plot_success(rows, out / group / "success.png", g.title, root=out)
    return rows


def plans_note(rows: list[tuple[str, dict[str, Any]]]) -> str:
    """For a group of ``optimise`` runs, how many solves gave no plan, and why (else "").

    A solve that does not converge, or fails, is ``generator_failed`` (nothing learned);
    the note says so in numbers, so a success rate is never read as if every cycle had an
    optimised path.
    """
    optimised = [(label, r) for label, r in rows if r["config"].get("generator") == "optimise"]
    if not optimised:
        return ""
    parts = []
    for label, r in optimised:
        plans = r.get("plans", {})
        failed = {status: n for status, n in plans.items() if status != "ok"}
        why = ", ".join(f"{n} {status}" for status, n in sorted(failed.items()))
        parts.append(
            f"{label} {sum(failed.values())} of {sum(plans.values())}"
            + (f" ({why})" if why else "")
        )
    return (
        "\nSolves without a plan (unconverged or failed; each cycle `generator_failed`, nothing learned): "
        + "; ".join(parts)
        + ".\n"
    )


def efficiency_section(out: Path) -> str:
    """Tabulate the feedback-step time per cycle and the stored bytes, PoE against negative weighting.

    Read from the cycle records of the :data:`~negfb.paper_catalogue.EFFICIENCY_GROUP`
    runs under ``out`` (the paper's efficiency figure); empty if none has finished.
    """
    import numpy as np

    runs = RunFolders(out)
    lines = []
    for n in EFFICIENCY_DEMOS:
        poe = runs.cycles(EFFICIENCY_GROUP, method_label("poe", n))
        nw = runs.cycles(EFFICIENCY_GROUP, method_label("nw", n))
        if not poe or not nw:
            continue
        lines.append(
            f"\n### Feedback-step time, {n} demonstrations (mean over the trials that failed at that cycle)\n"
        )
        lines.append("| cycle | PoE (ms) | negative weighting (ms) | ratio |\n|---|---:|---:|---:|")
        for c in range(max(r.cycle for r in poe)):
            a = [r.feedback["seconds"] for r in poe if r.cycle == c and r.feedback.get("seconds")]
            b = [r.feedback["seconds"] for r in nw if r.cycle == c and r.feedback.get("seconds")]
            if a and b:
                lines.append(
                    f"| {c} | {1e3 * np.mean(a):.2f} | {1e3 * np.mean(b):.1f} | {np.mean(b) / np.mean(a):.2g} x |"
                )
        last_poe = max(poe, key=lambda r: r.policy_bytes)
        last_nw = max(nw, key=lambda r: r.policy_bytes)
        lines.append(
            f"\nStored after the most feedback ({n} demonstrations): PoE {last_poe.policy_bytes} bytes "
            f"({', '.join(f'{k} {v}' for k, v in sorted(last_poe.policy_parts.items()))}); "
            f"negative weighting {last_nw.policy_bytes} bytes, of which the kept data "
            f"{last_nw.policy_parts.get('dataset', 0)} bytes. The paper: {PAPER_ROBOT_DATASET_BYTES} "
            f"bytes of data against {PAPER_ROBOT_POE_BYTES} bytes of PoE state."
        )
    return (
        ("## Efficiency: PoE against negative weighting\n" + "\n".join(lines) + "\n")
        if lines
        else ""
    )


def mission_section(out: Path) -> str:
    """Tabulate what each method can and cannot do, measured from the finished runs under ``out``.

    Per method: whether its state keeps data that grows with the failures (the ``dataset``
    part of its stored bytes), its largest stored state, the median time of one feedback
    step on the simple task (2 demonstrations, the trials that failed), and its success at
    the last cycle with its 95 % interval on the simple task and the slalom (A = 20), with
    each generator. Empty if no run has finished.
    """
    import numpy as np

    from negfb_control.report import rate_with_interval

    runs = RunFolders(out)
    lines = []
    for label, _, where in MISSION_ROWS:
        results = [runs.results(*w) if w else None for w in where]
        if all(r is None for r in results):
            continue
        cycles = runs.cycles(*where[0]) + (runs.cycles(*where[1]) if where[1] else [])
        data = max((r.policy_parts.get("dataset", 0) for r in cycles), default=0)
        biggest = max((r.policy_bytes for r in cycles), default=0)
        steps = [
            r.feedback["seconds"]
            for r in cycles
            if r.feedback.get("learned") and r.feedback.get("seconds") is not None
        ]
        rates = [rate_with_interval(r, len(r["success_rate"]) - 1) if r else "—" for r in results]
        lines.append(
            f"| {label} | {f'yes, up to {data} B' if data else 'no'} | {biggest} B | "
            f"{f'{1e3 * np.median(steps):.2f} ms' if steps else 'learns nothing'} | "
            + " | ".join(rates)
            + " |"
        )
    if not lines:
        return ""
    return (
        "## What each method can and cannot do\n\nMeasured on the runs above: whether the state keeps data "
        "(the demonstrations and failures, growing with each failure), its largest stored size, the median "
        "time of one feedback step (simple task, the trials that failed; both generators), and success (%) at "
        "the last cycle with its 95 % interval. A baseline draws its own paths, so it has one column per "
        "task (—: not a run of that generator).\n\n"
        "| method | keeps data | largest state | feedback step | simple, sample | simple, optimise | "
        "slalom (A = 20), sample | slalom, optimise |\n|---|---|---:|---:|---:|---:|---:|---:|\n"
        + "\n".join(lines)
        + "\n"
    )


def paper_section(out: Path) -> str:
    """Write each of the paper's figures beside ours, read from the finished runs in ``out``.

    The figures are :data:`~negfb.paper_catalogue.PAPER_FIGURES`; the section is
    Markdown, the report's "Beside the paper".
    """
    runs = RunFolders(out)
    body = "\n".join(f"| {f.what} | {f.paper} | {f.ours(runs)} |" for f in PAPER_FIGURES)
    return (
        "## Beside the paper\n\nThe paper's figures (10 trials per point, a real Franka) and ours (the trials "
        "stated in each table below, the Franka simulated in Drake). Read each group's table for the whole "
        "curve.\n\n| figure | paper | ours |\n|---|---|---|\n" + body + "\n"
    )


def _write_report(out: Path) -> Path:
    from negfb_control.io import atomic_write_text

    parts = ["# negfb_control: the paper's experiments, regenerated\n", paper_section(out)]
    for group in GROUPS:
        table = out / group / "table.md"
        if table.exists():
            parts.append(table.read_text() + f"\n![{group}]({group}/success.png)\n")
    parts.append(efficiency_section(out))
    parts.append(mission_section(out))
    atomic_write_text(out / "report.md", "\n".join(parts), root=out)
    return out / "report.md"


QUICK = {"trials": 10, "robot_trials": 4}
FULL = {"trials": 100, "robot_trials": 20}


def check_group_needs(groups: list[str]) -> None:
    """Refuse, before any run starts, groups that need a package this install lacks.

    The Franka, Drake and baselines' packages are extras (:mod:`negfb_control.extras`);
    without this check a later group would fail after every group before it had run.
    """
    from negfb_control.extras import require

    for group in groups:
        for spec in GROUPS[group].runs:
            what = f"group {group!r}"
            if spec.baseline is not None:
                require("baselines", what)
            if spec.task == "franka_pick_place":
                require("franka", what)
            if spec.executor == "drake":
                require("sim", what)


def check_group_layout(out: Path, groups: list[str]) -> None:
    """Refuse, before any run starts, a path the experiment writes that is of another kind.

    ``OUT/report.md`` and each group's ``table.md`` and ``success.png`` must be files or
    absent, ``OUT``, each group's folder and each run's folder folders or absent (a run's
    own files are checked when it starts, :func:`negfb_control.runs.execute.run_experiment`);
    else the last write of a long experiment would fail after every run had finished.
    """

    def refuse(path: Path, kind: str) -> None:
        raise InputError(
            path,
            None,
            f"is not a {kind}, where the experiment writes one; move it away or choose "
            "another --out",
        )

    folders = (
        [out]
        + [out / g for g in groups]
        + [out / g / spec.run_name for g in groups for spec in GROUPS[g].runs]
    )
    for folder in folders:
        if (folder.exists() or folder.is_symlink()) and not folder.is_dir():
            refuse(folder, "folder")
    files = [out / "report.md"] + [
        out / g / name for g in groups for name in ("table.md", "success.png", "success.svg")
    ]
    for path in files:
        if path.exists() and not path.is_file():
            refuse(path, "regular file")


def _cmd(args: argparse.Namespace) -> int:
    import time

    from negfb_control.policies import SettingError
    from negfb_control.report import comparison_table
    from negfb_control.runs.cluster import check_scheduler_address
    from negfb_control.runs.config import check_run_size

    groups = list(GROUPS) if args.group == "paper" else [args.group]
    sizes = QUICK if args.quick else FULL
    trials = getattr(args, "trials", sizes["trials"])
    robot_trials = getattr(args, "robot_trials", sizes["robot_trials"])
    out = Path(args.out)
    if trials < 1 or robot_trials < 1 or args.cycles < 0:
        raise InputError(
            "options", None, "--trials and --robot-trials must be at least 1, --cycles non-negative"
        )
    for option, n in (("--trials", trials), ("--robot-trials", robot_trials)):
        try:
            check_run_size(n, args.cycles)
        except SettingError as exc:
            raise InputError(
                option if exc.setting == "trials" else "--cycles", None, str(exc)
            ) from None
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    jobs = jobs_from_args(args, args.scheduler)
    check_group_needs(groups)
    check_group_layout(out, groups)
    started = time.monotonic()
    for group in groups:
        n = robot_trials if GROUPS[group].robot else trials
        rows = run_group(
            group, out, n, args.seed, args.cycles, jobs, args.resume, args.quiet, args.scheduler
        )
        print(f"\n{GROUPS[group].title} ({n} trials)\n{comparison_table(rows)}")
    print(f"\nreport: {_write_report(out)} ({(time.monotonic() - started) / 60:.1f} min)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``experiment`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser(
        "experiment",
        help="regenerate the paper's experiments with tables and plots",
        description="Run the paper's experiments as named groups of feedback runs (or every "
        "group: 'paper'), each run resumable, and write each group's table and plot "
        "and a report beside the paper's figures.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument(
        "group", choices=["paper", *GROUPS], help="one group of runs, or 'paper' for all"
    )
    p.add_argument(
        "--out", metavar="DIR", required=True, help="where runs, tables, plots and report.md go"
    )
    p.add_argument(
        "--trials",
        type=int,
        default=argparse.SUPPRESS,
        help=f"trials per planar run (default {FULL['trials']}, {QUICK['trials']} with --quick)",
    )
    p.add_argument(
        "--robot-trials",
        type=int,
        default=argparse.SUPPRESS,
        help=f"trials per Franka (Drake) run (default {FULL['robot_trials']}, "
        f"{QUICK['robot_trials']} with --quick; the paper ran 10)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="every group, with fewer trials: a check that the whole pipeline runs, not a result",
    )
    p.add_argument("--cycles", type=int, default=5, help="feedback cycles per trial")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    add_jobs_options(p)
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run trials on this Dask scheduler (tcp://host:port; unset: --jobs on this machine)",
    )
    p.add_argument(
        "--resume", action="store_true", help="reuse finished runs and continue unfinished ones"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd)
