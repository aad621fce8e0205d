"""``negfb experiment``: the paper's experiments as named groups of runs, with a report.

    negfb experiment simple_methods --out runs/paper --trials 100
    negfb experiment paper --out runs/paper --jobs 2   # every group (about an hour here)
    negfb experiment paper --out runs/quick --quick    # every group, 10 trials (4 on the Franka)

The groups are the paper's figures: the simple task's methods and selections, the slalom's
methods and selections, the Franka pick-and-place simulated in Drake (its own, smaller
trial count: each trial simulates every plan the FCL check passes), and the positive-only
tools people use today as further no-feedback rows.

Each run is an ordinary ``feedback`` run in ``OUT/GROUP/NAME`` (resumable with
``--resume``); the group's table goes to ``OUT/GROUP/table.md`` and its plot to
``OUT/GROUP/success.png``; ``OUT/report.md`` collects every group that has finished.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from negfb_control.cli.help import DefaultsHelpFormatter
from negfb_control.errors import InputError

__all__ = ["GROUPS", "register", "run_group"]

METHOD_NAMES = {"poe": "PoE", "moe": "MoE", "nw": "neg. weighting", "none": "no feedback"}


def _simple_methods() -> list[tuple[str, dict[str, Any]]]:
    return [(f"{label}, {n} demos", spec) for n in (2, 4, 6, 8) for label, spec in _methods("planar_simple", n)]


def _selection(task: str, n_demos: int, generator: str = "sample") -> list[tuple[str, dict[str, Any]]]:
    """PoE with each selection of the part of a failure that is learned from."""
    cases = [("no selection", "none", 50.0), ("central", "central", 50.0), ("mask 25 %", "mask", 25.0),
             ("mask 50 %", "mask", 50.0), ("mask 75 %", "mask", 75.0)]
    return [(label, {"task": task, "method": "poe", "n_demos": n_demos, "selection": sel, "threshold": th,
                     "generator": generator})
            for label, sel, th in cases]


def _methods(task: str, n_demos: int, generator: str = "sample",
             executor: str = "check") -> list[tuple[str, dict[str, Any]]]:
    """The four feedback methods on one task, labelled by method."""
    return [(METHOD_NAMES[m], {"task": task, "method": m, "n_demos": n_demos, "generator": generator,
                               "executor": executor})
            for m in ("poe", "moe", "nw", "none")]


GROUPS: dict[str, dict[str, Any]] = {
    "simple_methods": {"title": "Simple task: the four methods, 2 to 8 demonstrations", "runs": _simple_methods},
    "simple_selection": {"title": "Simple task: selection methods (PoE, 2 demonstrations)",
                         "runs": lambda: _selection("planar_simple", 2)},
    "simple_optimise_methods": {"title": "Simple task, optimise generator: the four methods (2 demonstrations)",
                                "runs": lambda: _methods("planar_simple", 2, "optimise")},
    "simple_optimise_selection": {"title": "Simple task, optimise generator: selection methods (PoE, 2 demonstrations)",
                                  "runs": lambda: _selection("planar_simple", 2, "optimise")},
    "slalom_methods": {"title": "Slalom: the feedback methods (4 demonstrations)",
                       "runs": lambda: _methods("planar_slalom", 4)},
    "slalom_selection": {"title": "Slalom: selection methods (PoE, 4 demonstrations)",
                         "runs": lambda: _selection("planar_slalom", 4)},
    # the smooth CasADi generator: sampled paths wander about a grid cell per step, which the
    # slalom's 2.7-cell corridors do not forgive
    "slalom_optimise_methods": {"title": "Slalom, optimise generator: the feedback methods (4 demonstrations)",
                                "runs": lambda: _methods("planar_slalom", 4, "optimise")},
    "slalom_optimise_selection": {"title": "Slalom, optimise generator: selection methods (PoE, 4 demonstrations)",
                                  "runs": lambda: _selection("planar_slalom", 4, "optimise")},
    "franka_methods": {"title": "Franka pick-and-place in Drake: the feedback methods (3 demonstrations)",
                       "robot": True,
                       "runs": lambda: _methods("franka_pick_place", 3, "optimise", "drake")},
    "simple_baselines": {"title": "Simple task: what people use today (no feedback), beside PoE",
                         "runs": lambda: [(f"{label}, {n} demos", {"task": "planar_simple", "method": "none",
                                                                     "n_demos": n, "baseline": b})
                                          for n in (2, 4, 6, 8)
                                          for label, b in (("gmr package (GMR mean)", "gmr_mean"),
                                                           ("movement_primitives ProMP", "promp"))]},
}


def run_name(label: str) -> str:
    """The folder of a run inside its group's folder, made from its label (never from user input)."""
    return label.replace(" ", "_").replace(",", "").replace("%", "pct").replace(".", "")


def _run_one(group: str, label: str, spec: dict[str, Any], run_dir: Path, trials: int, seed: int, cycles: int,
             jobs: int, resume: bool, quiet: bool, scheduler: str | None) -> dict[str, Any]:
    """One run of a group: a feedback run (or a no-feedback baseline) into ``run_dir``."""
    from tqdm import tqdm

    from negfb_control.cli.wiring import (
        load_task,
        make_executor,
        make_generator,
        scene_policy_config,
    )
    from negfb_control.experiment import ExperimentConfig, run_experiment

    finished = run_dir / "results.json"
    if finished.exists() and not resume:
        raise InputError(run_dir, None, "already holds a run; use --resume to continue or choose another --out")
    scene, pool, _ = load_task(spec["task"], None, None, seed)
    # the same policy defaults as ``negfb feedback``: the scene's [policy] table, then the run's selection
    policy = replace(scene_policy_config(scene), selection=spec.get("selection", "mask"),
                     threshold=spec.get("threshold", 50.0))
    generator, executor_name = spec.get("generator", "sample"), spec.get("executor", "check")
    method, make_policy, make_gen = spec["method"], None, None
    if "baseline" in spec:  # a positive-only model of another package, drawing its own paths
        import functools

        from negfb_control.baselines import BaselineGenerator, fit_baseline

        method, generator, make_gen = spec["baseline"], BaselineGenerator.name, BaselineGenerator
        make_policy = functools.partial(fit_baseline, method, start=scene.start)
    config = ExperimentConfig(method=method, n_demos=spec["n_demos"], cycles=cycles, trials=trials,
                              seed=seed, task=spec["task"], generator=generator, executor=executor_name,
                              policy=policy)
    if finished.exists():  # reused only if it is this run (a resumed unfinished one is checked likewise)
        results = json.loads(finished.read_text())
        if results.get("config") != json.loads(json.dumps(config.to_json())):
            raise InputError(finished, "config", "holds a run with other settings (trials, cycles, seed or policy); "
                             "choose another --out")
        return results
    executor = make_executor(executor_name, scene)
    bar = tqdm(total=trials * (cycles + 1), desc=f"{group}: {label}", unit="cycle", disable=quiet, file=sys.stderr)
    try:
        return run_experiment(config, pool, make_gen or make_generator(generator, scene), executor,
                              run_dir, resume=(run_dir / "config.json").exists(), n_jobs=jobs,
                              progress=bar.update, scheduler=scheduler, make_policy=make_policy)
    finally:
        bar.close()


def run_group(group: str, out: Path, trials: int, seed: int, cycles: int, jobs: int, resume: bool,
              quiet: bool, scheduler: str | None = None) -> list[tuple[str, dict[str, Any]]]:
    """Run every run of ``group`` into ``out/group`` and write its table and plot."""
    from negfb_control.io import atomic_write_text
    from negfb_control.report import comparison_table, plot_success

    rows = []
    for label, spec in GROUPS[group]["runs"]():
        rows.append((label, _run_one(group, label, spec, out / group / run_name(label), trials, seed, cycles, jobs,
                                     resume, quiet, scheduler)))
    table = comparison_table(rows)
    atomic_write_text(out / group / "table.md", f"## {GROUPS[group]['title']}\n\nsuccess rate (%) per feedback cycle, "
                      f"{trials} trials, seed {seed}\n\n{table}\n")
    plot_success(rows, out / group / "success.png", GROUPS[group]["title"])
    return rows


def _cycle_lines(run_dir: Path) -> list[dict[str, Any]]:
    path = run_dir / "cycles.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def efficiency_section(out: Path) -> str:
    """Feedback-step time per cycle and stored bytes, PoE against negative weighting, read
    from the ``simple_methods`` runs' cycle records (the paper's efficiency figure)."""
    import numpy as np

    lines = []
    for n in (2, 8):
        poe = _cycle_lines(out / "simple_methods" / run_name(f"{METHOD_NAMES['poe']}, {n} demos"))
        nw = _cycle_lines(out / "simple_methods" / run_name(f"{METHOD_NAMES['nw']}, {n} demos"))
        if not poe or not nw:
            continue
        lines.append(f"\n### Feedback-step time, {n} demonstrations (mean over the trials that failed at that cycle)\n")
        lines.append("| cycle | PoE (ms) | negative weighting (ms) | ratio |\n|---|---:|---:|---:|")
        for c in range(max(r["cycle"] for r in poe)):
            a = [r["feedback"]["seconds"] for r in poe if r["cycle"] == c and r["feedback"].get("seconds")]
            b = [r["feedback"]["seconds"] for r in nw if r["cycle"] == c and r["feedback"].get("seconds")]
            if a and b:
                lines.append(f"| {c} | {1e3 * np.mean(a):.2f} | {1e3 * np.mean(b):.1f} | {np.mean(b) / np.mean(a):.0f} x |")
        last_poe = max(poe, key=lambda r: r["policy_bytes"])
        last_nw = max(nw, key=lambda r: r["policy_bytes"])
        lines.append(f"\nStored after the most feedback ({n} demonstrations): PoE {last_poe['policy_bytes']} bytes "
                     f"({', '.join(f'{k} {v}' for k, v in sorted(last_poe['policy_parts'].items()))}); "
                     f"negative weighting {last_nw['policy_bytes']} bytes, of which the kept data "
                     f"{last_nw['policy_parts'].get('dataset', 0)} bytes. The paper: 8768 bytes of data against "
                     f"512 bytes of PoE state.")
    return ("## Efficiency: PoE against negative weighting\n" + "\n".join(lines) + "\n") if lines else ""


def _results(out: Path, group: str, label: str) -> dict[str, Any] | None:
    path = out / group / run_name(label) / "results.json"
    return json.loads(path.read_text()) if path.exists() else None


def _pct(results: dict[str, Any] | None, cycle: int) -> str:
    if results is None:
        return "not run"
    if cycle >= len(results["success_rate"]):
        return f"(no c{cycle})"
    return f"{100 * results['success_rate'][cycle]:.0f} %"


def _best_selection(out: Path, group: str) -> str:
    """The selection(s) with the highest success rate at the last cycle, with that rate."""
    rows = [(label, _results(out, group, label)) for label, _ in GROUPS[group]["runs"]()]
    rows = [(label, r["success_rate"][-1]) for label, r in rows if r is not None]
    if not rows:
        return "not run"
    best = max(rate for _, rate in rows)
    return " and ".join(label for label, rate in rows if rate == best) + f" ({100 * best:.0f} %)"


def _poe_leads(out: Path) -> str:
    """At how many (demonstrations, cycle > 0) cells PoE is at or above both MoE and negative weighting."""
    cells = met = 0
    for n in (2, 4, 6, 8):
        rates = [_results(out, "simple_methods", f"{METHOD_NAMES[m]}, {n} demos") for m in ("poe", "moe", "nw")]
        if any(r is None for r in rates):
            continue
        for c in range(1, len(rates[0]["success_rate"])):
            cells += 1
            met += rates[0]["success_rate"][c] >= max(rates[1]["success_rate"][c], rates[2]["success_rate"][c])
    return f"{met} of {cells} (demonstrations, cycle) cells" if cells else "not run"


def _robot_memory(out: Path) -> str:
    """Franka: the stored dataset (negative weighting keeps it) against PoE's state after the most feedback."""
    poe = _cycle_lines(out / "franka_methods" / run_name(METHOD_NAMES["poe"]))
    nw = _cycle_lines(out / "franka_methods" / run_name(METHOD_NAMES["nw"]))
    if not poe or not nw:
        return "not run"
    data = sorted({r["policy_parts"].get("dataset", 0) for r in nw if r["cycle"] == 0})
    data_text = f"{data[0]} B" if len(data) == 1 else f"{data[0]} to {data[-1]} B"
    last = max(poe, key=lambda r: r["policy_bytes"])
    parts = ", ".join(f"{k} {v}" for k, v in sorted(last["policy_parts"].items()))
    return (f"{data_text} of demonstrations (the trials' draws differ in length) against "
            f"{last['policy_bytes']} B of PoE state at most ({parts})")


def paper_section(out: Path) -> str:
    """Each of the paper's figures beside ours, read from the finished runs in ``out``."""
    poe2 = _results(out, "simple_methods", "PoE, 2 demos")
    slalom = _results(out, "slalom_methods", "PoE")
    slalom_opt = _results(out, "slalom_optimise_methods", "PoE")
    robot = _results(out, "franka_methods", "PoE")
    rows = [
        ("simple task, 2 demos, PoE, before feedback (c0)", "0 %", _pct(poe2, 0)),
        ("simple task, 2 demos, PoE, after 5 cycles (c5)", "60 %", _pct(poe2, 5)),
        ("simple task: PoE at or above MoE and neg. weighting after c0", "yes (figure)", _poe_leads(out)),
        ("simple task: best selection at the last cycle", "mask 50 %", _best_selection(out, "simple_selection")),
        ("simple task, optimise generator: best selection at the last cycle", "mask 50 %",
         _best_selection(out, "simple_optimise_selection")),
        ("slalom, PoE, after 3 cycles (c3)", "50 %", _pct(slalom, 3)),
        ("slalom: best selection at the last cycle", "mask 50 %", _best_selection(out, "slalom_selection")),
        ("slalom, optimise generator, PoE, after 3 cycles (c3)", "50 %", _pct(slalom_opt, 3)),
        ("slalom, optimise generator: best selection at the last cycle", "mask 50 %",
         _best_selection(out, "slalom_optimise_selection")),
        ("robot, 3 demos, PoE, c0 to c5 (ours: Franka in Drake)", "10 % to 100 %; 30 % to 80 %",
         f"{_pct(robot, 0)} to {_pct(robot, 5)}"),
        ("robot: stored dataset against the PoE state", "8768 B against 512 B", _robot_memory(out)),
    ]
    body = "\n".join(f"| {what} | {paper} | {ours} |" for what, paper, ours in rows)
    return ("## Beside the paper\n\nThe paper's figures (10 trials per point, a real Franka) and ours (the trials "
            "stated in each table below, the Franka simulated in Drake). Read each group's table for the whole "
            "curve.\n\n| figure | paper | ours |\n|---|---|---|\n" + body + "\n")


def _write_report(out: Path) -> Path:
    from negfb_control.io import atomic_write_text

    parts = ["# negfb_control: the paper's experiments, regenerated\n", paper_section(out)]
    for group in GROUPS:
        table = out / group / "table.md"
        if table.exists():
            parts.append(table.read_text() + f"\n![{group}]({group}/success.png)\n")
    parts.append(efficiency_section(out))
    atomic_write_text(out / "report.md", "\n".join(parts))
    return out / "report.md"


QUICK = {"trials": 10, "robot_trials": 4}
FULL = {"trials": 100, "robot_trials": 20}


def _cmd(args: argparse.Namespace) -> int:
    import time

    from negfb_control.report import comparison_table

    groups = list(GROUPS) if args.group == "paper" else [args.group]
    sizes = QUICK if args.quick else FULL
    trials = getattr(args, "trials", sizes["trials"])
    robot_trials = getattr(args, "robot_trials", sizes["robot_trials"])
    out = Path(args.out)
    if trials < 1 or robot_trials < 1 or args.cycles < 0 or args.jobs == 0:
        raise InputError("options", None, "--trials and --robot-trials must be at least 1, --cycles non-negative, "
                         "--jobs non-zero")
    started = time.monotonic()
    for group in groups:
        n = robot_trials if GROUPS[group].get("robot") else trials
        rows = run_group(group, out, n, args.seed, args.cycles, args.jobs, args.resume, args.quiet, args.scheduler)
        print(f"\n{GROUPS[group]['title']} ({n} trials)\n{comparison_table(rows)}")
    print(f"\nreport: {_write_report(out)} ({(time.monotonic() - started) / 60:.1f} min)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="regenerate the paper's experiments with tables and plots",
                       formatter_class=DefaultsHelpFormatter)
    p.add_argument("group", choices=["paper", *GROUPS], help="one group of runs, or 'paper' for all")
    p.add_argument("--out", metavar="DIR", required=True, help="where runs, tables, plots and report.md go")
    p.add_argument("--trials", type=int, default=argparse.SUPPRESS,
                   help=f"trials per planar run (default {FULL['trials']}, {QUICK['trials']} with --quick)")
    p.add_argument("--robot-trials", type=int, default=argparse.SUPPRESS,
                   help=f"trials per Franka (Drake) run (default {FULL['robot_trials']}, "
                        f"{QUICK['robot_trials']} with --quick; the paper ran 10)")
    p.add_argument("--quick", action="store_true",
                   help="every group, with fewer trials: a check that the whole pipeline runs, not a result")
    p.add_argument("--cycles", type=int, default=5, help="feedback cycles per trial")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    p.add_argument("--jobs", type=int, default=1, help="trials in parallel (joblib)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None, help="run trials on this Dask scheduler (tcp://host:port; unset: --jobs on this machine)")
    p.add_argument("--resume", action="store_true", help="reuse finished runs and continue unfinished ones")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd)
