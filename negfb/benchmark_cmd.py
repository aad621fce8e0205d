r"""``negfb benchmark scenes``: the feedback loop on generated scenes, tabulated per kind.

    negfb benchmark scenes --kind point2d point3d --family tuning --n-scenes 10 --trials 5 \
                           --generator optimise --out runs/bench
    negfb benchmark scenes --kind point2d --n-scenes 3 --write scenes/   # only write them

The scenes come from :mod:`models.scene_family`, identified by kind and seed: the
``tuning`` family (seeds 0..N-1) is for choosing settings, the ``test`` family (seeds
10000 + i) for reporting them once chosen. Each scene is an ordinary feedback run in
``OUT/<kind>/<seed>/`` (``--resume`` continues it) beside the scene's ``scene.toml`` and
``demos.csv``; its own demonstrations are the pool and every trial learns from all of
them. Then ``OUT/summary.json``, ``OUT/table.md`` and ``OUT/success.png``: per kind the
mean success per cycle across scenes, the pooled success per cycle over all trials with a
95 % Wilson interval, and each scene's success before feedback and at the last cycle.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from negfb.checks import check_grid_budget

# the feedback command's option helpers (the one place they are imported from)
from negfb.feedback_cmd import (
    add_optimise_options,
    add_policy_options,
    add_protocol_option,
    add_sample_options,
    compile_from_args,
    policy_config_from_args,
    sample_config_from_args,
    starts_from_args,
)
from negfb.help import DefaultsHelpFormatter
from negfb.jobs import add_jobs_options, jobs_from_args
from negfb.wiring import EXECUTORS, GENERATORS
from negfb_control.errors import InputError
from negfb_control.extras import require
from negfb_control.settings import PolicyConfig

__all__ = ["register", "summarise_kind", "format_benchmark_table", "plot_benchmark"]


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _kinds(args: argparse.Namespace) -> tuple[str, ...]:
    from models.scene_family import KINDS

    if "all" in args.kind:
        return KINDS
    return tuple(dict.fromkeys(args.kind))


def _run_dir(out: Path, kind: str, seed: int) -> Path:
    return out / kind / str(seed)


def _same_case(run_dir: Path, case: Any) -> bool:
    """Whether the scene and demonstrations kept in ``run_dir`` are the generated ones."""
    from models.scene_family import scene_toml
    from negfb_control.data import load_demos

    scene_file, demos_file = run_dir / "scene.toml", run_dir / "demos.csv"
    if not scene_file.is_file() or not demos_file.is_file():
        return False
    if scene_file.read_text(encoding="utf-8") != scene_toml(case.scene):
        return False
    kept = load_demos(demos_file, n_dims=case.scene.dim)
    return len(kept) == len(case.demos) and all(
        a.label == b.label
        and a.x.shape == b.x.shape
        and np.array_equal(a.x, b.x)
        and np.allclose(a.t, b.t, atol=1e-12)
        for a, b in zip(kept.demos, case.demos.demos, strict=True)
    )


def _run_scene(
    case: Any, args: argparse.Namespace, out: Path, bar: Any, jobs: int
) -> dict[str, Any]:
    """One scene's feedback run in ``OUT/<kind>/<seed>/``; a finished one is reused if it is this run."""
    from models.scene_family import write_case
    from negfb.wiring import make_executor, make_generator
    from negfb_control.runs.config import ExperimentConfig
    from negfb_control.runs.execute import run_experiment
    from negfb_control.runs.folder import RunFolder

    run_dir = _run_dir(out, case.kind, case.seed)
    folder = RunFolder(run_dir)
    sample, starts = sample_config_from_args(args), starts_from_args(args)
    try:
        config = ExperimentConfig(
            method=args.method,
            n_demos=len(case.demos),
            cycles=args.cycles,
            trials=args.trials,
            seed=args.seed,
            task=case.name,
            generator=args.generator,
            executor=args.executor,
            policy=policy_config_from_args(args, case.scene),
            sample=sample,
            starts=starts,
            keep_success=not args.paper_protocol,
        ).identified(case.demos, case.scene)
    except ValueError as exc:
        raise InputError("options", None, str(exc)) from None
    make_gen = make_generator(
        args.generator, case.scene, config.sample, config.starts, compile_from_args(args)
    )
    make_exe = make_executor(args.executor, case.scene)
    kept = [folder.config_file, run_dir / "scene.toml", run_dir / "demos.csv"]
    if kept[0].exists() or (kept[1].exists() and kept[2].exists()):
        if not _same_case(run_dir, case):
            raise InputError(
                run_dir,
                None,
                "holds another scene or other demonstrations than the generator gives "
                "for this kind and seed; choose another --out",
            )
    else:
        write_case(case, run_dir, root=out)
    # a finished scene is resumed like an unfinished one: its results.json rebuilt from the trial states
    return run_experiment(
        config,
        case.demos,
        make_gen,
        make_exe,
        folder,
        resume=folder.config_file.exists(),
        n_jobs=jobs,
        progress=bar.update,
        scene=case.scene,
        notes=lambda note: print(f"negfb: note: {note}", file=sys.stderr),
    )


def summarise_kind(scenes: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean success per cycle across scenes, and the pooled rate over all their trials.

    The pooled rate comes with its 95 % Wilson interval and the summed outcome counts.

    Parameters
    ----------
    scenes
        One dict per scene with ``success_rate`` (per cycle), ``n_trials`` and
        ``outcomes`` (per cycle, status -> count), as a run's ``results.json`` has them.

    Returns
    -------
    dict
        ``n_scenes``, ``lost_successes`` (summed; None if a scene has no count), ``mean_success``
        (n_cycles,), ``pooled`` with ``successes``, ``n``, ``rate``,
        ``wilson_low``, ``wilson_high`` and ``outcomes``, each per cycle.
    """
    from negfb_control.stats import wilson_interval

    rates = np.array([s["success_rate"] for s in scenes], dtype=float)
    trials = np.array([s["n_trials"] for s in scenes])
    successes = np.rint(rates * trials[:, None]).astype(int).sum(axis=0)
    n = int(trials.sum())
    bounds = [wilson_interval(int(k), n) for k in successes]
    outcomes: list[dict[str, int]] = [{} for _ in range(rates.shape[1])]
    # results.json written before the count existed has none: then the kind's count is unknown
    lost = [s.get("lost_successes") for s in scenes]
    known = [int(k) for k in lost if k is not None]
    for s in scenes:
        for c, counts in enumerate(s["outcomes"]):
            for status, count in counts.items():
                outcomes[c][status] = outcomes[c].get(status, 0) + int(count)
    return {
        "n_scenes": len(scenes),
        "lost_successes": sum(known) if len(known) == len(lost) else None,
        "mean_success": rates.mean(axis=0).round(6).tolist(),
        "pooled": {
            "successes": successes.tolist(),
            "n": [n] * rates.shape[1],
            "rate": (successes / n).round(6).tolist(),
            "wilson_low": [round(lo, 6) for lo, _ in bounds],
            "wilson_high": [round(hi, 6) for _, hi in bounds],
            "outcomes": outcomes,
        },
    }


def format_benchmark_table(summary: dict[str, Any]) -> str:
    """The markdown of ``table.md``: per kind, the mean and pooled success per cycle.

    Then every scene's success before feedback and at the last cycle.

    Parameters
    ----------
    summary
        What ``summary.json`` holds: ``family``, ``settings`` and, per kind,
        :func:`summarise_kind`'s result with ``scenes``.

    Returns
    -------
    str
        Markdown text; rates in percent.
    """
    s = summary["settings"]
    lines = [
        f"# Generated scenes, {summary['family']} family",
        "",
        f"method {s['method']}, generator {s['generator']}, executor {s['executor']}; {_count(s['trials'], 'trial')} per "
        f"scene, {_count(s['cycles'], 'cycle')}, seed {s['seed']}; each trial learns from all of the scene's "
        f"demonstrations ({s['demos_per_behaviour']} per behaviour). Policy: "
        + ", ".join(f"{k} {v}" for k, v in s["policy"].items())
        + "."
        + (
            " Sample generator: " + ", ".join(f"{k} {v}" for k, v in s["sample"].items()) + "."
            if s.get("sample")
            else ""
        )
        + (f" Optimiser: {_count(s['starts'], 'start')} per plan." if s.get("starts") else "")
        + (
            " A success is planned again while the policy is unchanged."
            if s.get("keep_success")
            else " Every cycle draws afresh (the paper's protocol)."
        ),
        "",
        "Success rate (%) per feedback cycle. Pooled: all trials of all scenes together, with a 95 % Wilson "
        "interval that treats the trials as independent (the trials of one scene share its demonstrations, "
        "so the spread between scenes is wider than the interval says).",
    ]
    for kind, k in summary["kinds"].items():
        n_cycles = len(k["mean_success"])
        pooled = k["pooled"]
        head = "| | " + " | ".join(f"c{c}" for c in range(n_cycles)) + " |"
        sep = "|---|" + "---:|" * n_cycles
        mean = (
            f"| mean over {_count(k['n_scenes'], 'scene')} | "
            + " | ".join(f"{100 * v:.0f}" for v in k["mean_success"])
            + " |"
        )
        pool = (
            f"| pooled, {_count(pooled['n'][0], 'trial')} [95 % CI] | "
            + " | ".join(
                f"{100 * r:.0f} [{100 * lo:.0f}, {100 * hi:.0f}]"
                for r, lo, hi in zip(
                    pooled["rate"], pooled["wilson_low"], pooled["wilson_high"], strict=True
                )
            )
            + " |"
        )
        last = pooled["outcomes"][-1]
        outcome_text = ", ".join(f"{status} {count}" for status, count in sorted(last.items()))
        lines += [
            "",
            f"## {kind}",
            "",
            head,
            sep,
            mean,
            pool,
            "",
            f"Outcomes at the last cycle (c{n_cycles - 1}), pooled: {outcome_text}."
            + (
                ""
                if k.get("lost_successes") is None
                else f" Successes lost (a success, then a failure at the next cycle under the "
                f"same policy): {k['lost_successes']} of "
                f"{pooled['n'][0] * (n_cycles - 1)} steps."
            ),
            "",
            f"| seed | unit | behaviours | obstacles | c0 | c{n_cycles - 1} |",
            "|---:|---:|---|---|---:|---:|",
        ]
        for sc in k["scenes"]:
            rate = sc["success_rate"]
            lines.append(
                f"| {sc['seed']} | {sc['unit']:.3g} | {sc['n_behaviours']} ({', '.join(sc['behaviours'])}) | "
                f"{', '.join(sc['obstacles'])} | {100 * rate[0]:.0f} | {100 * rate[-1]:.0f} |"
            )
    return "\n".join(lines) + "\n"


def plot_benchmark(
    summary: dict[str, Any], path: str | Path, root: str | Path | None = None
) -> None:
    """Pooled success per cycle, one line per kind with its 95 % Wilson interval as a band.

    Parameters
    ----------
    summary
        As for :func:`format_benchmark_table`.
    path
        The PNG file to write (atomically).
    root
        The output folder ``path`` must resolve inside; None: not checked.
    """
    from negfb_control.plotting import pyplot
    from negfb_control.report import save_png

    plt = pyplot()  # Agg, whatever MPLBACKEND holds

    fig, ax = plt.subplots(figsize=(6.0, 3.8), dpi=120)
    for i, (kind, k) in enumerate(summary["kinds"].items()):
        pooled = k["pooled"]
        cycles = np.arange(len(pooled["rate"]))
        ax.fill_between(
            cycles,
            100 * np.array(pooled["wilson_low"]),
            100 * np.array(pooled["wilson_high"]),
            color=f"C{i}",
            alpha=0.2,
            linewidth=0,
        )
        ax.plot(
            cycles,
            100 * np.array(pooled["rate"]),
            color=f"C{i}",
            marker="o",
            ms=4,
            label=f"{kind} ({_count(k['n_scenes'], 'scene')}, {_count(pooled['n'][0], 'trial')})",
        )
    s = summary["settings"]
    ax.set_xlabel("feedback cycle")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-3, 103)
    ax.set_title(
        f"Generated scenes ({summary['family']}): {s['method']}, {s['generator']}; 95 % Wilson band",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, path, root)


def _write_only(args: argparse.Namespace, kinds: tuple[str, ...], seeds: list[int]) -> int:
    from models.scene_family import make_case, write_case
    from negfb_control.io import check_no_escaping_links

    folder = Path(args.write)
    for kind in kinds:
        for seed in seeds:
            if _run_dir(folder, kind, seed).exists():
                raise InputError(
                    _run_dir(folder, kind, seed), None, "exists; choose another --write folder"
                )
    check_no_escaping_links(folder)
    for kind in kinds:
        for seed in seeds:
            case = make_case(kind, seed, args.demos_per_behaviour)
            scene_file, demos_file = write_case(case, _run_dir(folder, kind, seed), folder)
            print(
                f"{kind} {seed}: {len(case.demos)} demonstrations ({', '.join(case.behaviours)}), unit "
                f"{case.unit:.3g}: negfb feedback --scene {scene_file} --demos {demos_file} "
                f"--n-demos {len(case.demos)}"
            )
    return 0


def _cmd(args: argparse.Namespace) -> int:
    from models.scene_family import FRANKA_KINDS, family_seeds, kind_dim, make_case
    from negfb.progress import progress_bar
    from negfb_control.io import atomic_write_json, atomic_write_text, check_no_escaping_links

    kinds = _kinds(args)
    for kind in kinds:
        if kind in FRANKA_KINDS:
            require("franka", f"--kind {kind}")
    if args.executor == "drake":
        require("sim", "--executor drake")
    if args.n_scenes < 1 or args.trials < 1 or args.cycles < 0 or args.demos_per_behaviour < 1:
        raise InputError(
            "options",
            None,
            "--n-scenes, --trials and --demos-per-behaviour must be at least 1, "
            "--cycles non-negative",
        )
    from negfb_control.policies import SettingError
    from negfb_control.runs.config import check_run_size

    try:  # each scene's run, bounded before any scene is generated
        check_run_size(args.trials, args.cycles)
    except SettingError as exc:
        raise InputError(f"--{exc.setting}", None, str(exc)) from None
    jobs = jobs_from_args(args)
    try:
        seeds = family_seeds(args.family, args.n_scenes)
    except ValueError as exc:
        raise InputError("--n-scenes", None, str(exc)) from None
    if args.write is not None:
        if args.out is not None:
            raise InputError(
                "--write", None, "only writes the scenes; give --out (without --write) to run them"
            )
        return _write_only(args, kinds, seeds)
    if args.out is None:
        raise InputError(
            "--out", None, "needs a folder for the runs (or --write DIR to only write the scenes)"
        )
    d, dim = PolicyConfig(), max(kind_dim(k) for k in kinds)
    # generated scenes have no [policy] table: the options given, else the defaults
    check_grid_budget(
        args.cells if args.cells is not None else d.cells_for(dim),
        args.mask_cells if args.mask_cells is not None else d.mask_cells,
        d.n_steps,
        dim,
    )
    if args.executor == "drake" and any(k not in FRANKA_KINDS for k in kinds):
        raise InputError(
            "--executor",
            None,
            "the drake executor runs the Franka only; use --kind "
            + " or ".join(FRANKA_KINDS)
            + " or --executor check",
        )
    out = Path(args.out)
    if not args.resume:
        for path in [out / "summary.json"] + [_run_dir(out, k, s) for k in kinds for s in seeds]:
            if path.exists():
                raise InputError(
                    path,
                    None,
                    "already holds a run; use --resume to continue it or choose another --out",
                )
    total = len(kinds) * len(seeds) * args.trials * (args.cycles + 1)
    summary: dict[str, Any] = {"benchmark": "scenes", "family": args.family, "kinds": {}}
    check_no_escaping_links(out)  # and every write below is confined to it
    bar = progress_bar(total, "benchmark", disable=args.quiet)
    try:
        for kind in kinds:
            scenes = []
            for seed in seeds:
                bar.set_description(f"benchmark {kind} {seed}")
                case = make_case(kind, seed, args.demos_per_behaviour)
                results = _run_scene(case, args, out, bar, jobs)
                scenes.append(
                    {
                        "seed": seed,
                        "name": case.name,
                        "unit": case.unit,
                        "n_behaviours": case.n_behaviours,
                        "behaviours": list(case.behaviours),
                        "obstacles": [o.shape for o in case.scene.obstacles if o.name != "table"],
                        "n_demos": len(case.demos),
                        "n_trials": results["n_trials"],
                        "success_rate": results["success_rate"],
                        "solved_by": results["solved_by"],
                        "outcomes": results["outcomes"],
                        "lost_successes": results.get("lost_successes"),
                    }
                )
                config = results["config"]
            summary["kinds"][kind] = dict(summarise_kind(scenes), scenes=scenes)
    finally:
        bar.close()
    summary["settings"] = {
        "method": args.method,
        "generator": args.generator,
        "executor": args.executor,
        "trials": args.trials,
        "cycles": args.cycles,
        "seed": args.seed,
        "n_scenes": args.n_scenes,
        "demos_per_behaviour": args.demos_per_behaviour,
        "policy": config["policy"],
        "sample": config.get("sample"),
        "starts": config.get("starts"),
        "keep_success": bool(config.get("keep_success", False)),
    }
    atomic_write_json(out / "summary.json", summary, root=out)
    table = format_benchmark_table(summary)
    atomic_write_text(out / "table.md", table, root=out)
    plot_benchmark(summary, out / "success.png", root=out)
    print(table)
    print(f"summary: {out / 'summary.json'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``benchmark`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    from models.scene_family import FAMILIES, KINDS

    bench = sub.add_parser(
        "benchmark",
        help="run the feedback loop on many scenes and tabulate success",
        description="Benchmark suites of the feedback loop; 'scenes' runs it on a family of "
        "generated scenes with their demonstrations.",
        formatter_class=DefaultsHelpFormatter,
    )
    suites = bench.add_subparsers(
        dest="suite",
        required=True,
        metavar="SUITE",
        help="what to benchmark: 'scenes', generated scenes with demonstrations",
    )
    p = suites.add_parser(
        "scenes",
        help="generated scenes with their demonstrations, tabulated per kind",
        description="Generate scenes of each kind with their demonstrations, run feedback "
        "trials on each (learning from all of its demonstrations), and tabulate "
        "success per kind; or only write the scenes (--write).",
        formatter_class=DefaultsHelpFormatter,
    )
    g = p.add_argument_group("scenes")
    g.add_argument(
        "--kind",
        nargs="+",
        choices=[*KINDS, "all"],
        default=["all"],
        help="kinds of scene (one or more; 'all' for every kind)",
    )
    g.add_argument(
        "--family",
        choices=FAMILIES,
        default="tuning",
        help="tuning (seeds 0..N-1) to choose settings on; test (seeds 10000+i) to report them",
    )
    g.add_argument("--n-scenes", type=int, default=10, metavar="N", help="scenes per kind")
    g.add_argument(
        "--demos-per-behaviour",
        type=int,
        default=1,
        metavar="K",
        help="demonstrations drawn per behaviour (every trial learns from all of them)",
    )
    g.add_argument(
        "--write",
        metavar="DIR",
        default=None,
        help="only write each scene's scene.toml and demos.csv to DIR/<kind>/<seed>/ (unset: run them)",
    )
    add_policy_options(p)
    add_sample_options(p)
    add_optimise_options(p)
    g = p.add_argument_group("run")
    g.add_argument("--cycles", type=int, default=5, metavar="C", help="feedback cycles per trial")
    add_protocol_option(g)
    g.add_argument(
        "--trials", type=int, default=5, metavar="T", help="independent trials per scene"
    )
    g.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of every random draw of the trials (not of the scenes)",
    )
    g.add_argument(
        "--generator",
        choices=GENERATORS,
        default="sample",
        help="how a path is drawn from the policy",
    )
    g.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="check",
        help="how a path is judged: the FCL check, or the Drake simulation (Franka only)",
    )
    add_jobs_options(g)
    g.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="runs go to DIR/<kind>/<seed>/, then summary.json, table.md and success.png",
    )
    g.add_argument(
        "--resume", action="store_true", help="reuse finished scenes and continue unfinished ones"
    )
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd)
