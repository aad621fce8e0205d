"""``negfb experiment``: the paper's experiments as named groups of runs, with a report.

    negfb experiment simple_methods --out runs/paper --trials 100
    negfb experiment paper --out runs/paper            # every group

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

from negfb_control.errors import InputError

__all__ = ["GROUPS", "register", "run_group"]

METHOD_NAMES = {"poe": "PoE", "moe": "MoE", "nw": "neg. weighting", "none": "no feedback"}


def _simple_methods() -> list[tuple[str, dict[str, Any]]]:
    return [(f"{METHOD_NAMES[m]}, {n} demos", {"task": "planar_simple", "method": m, "n_demos": n})
            for n in (2, 4, 6, 8) for m in ("poe", "moe", "nw", "none")]


def _selection(task: str, n_demos: int) -> list[tuple[str, dict[str, Any]]]:
    cases = [("no selection", "none", 50.0), ("central", "central", 50.0), ("mask 25 %", "mask", 25.0),
             ("mask 50 %", "mask", 50.0), ("mask 75 %", "mask", 75.0)]
    return [(label, {"task": task, "method": "poe", "n_demos": n_demos, "selection": sel, "threshold": th})
            for label, sel, th in cases]


GROUPS: dict[str, dict[str, Any]] = {
    "simple_methods": {"title": "Simple task: the four methods, 2 to 8 demonstrations", "runs": _simple_methods},
    "simple_selection": {"title": "Simple task: selection methods (PoE, 2 demonstrations)",
                         "runs": lambda: _selection("planar_simple", 2)},
    "slalom_methods": {"title": "Slalom: the feedback methods (4 demonstrations)",
                       "runs": lambda: [(METHOD_NAMES[m], {"task": "planar_slalom", "method": m, "n_demos": 4})
                                        for m in ("poe", "moe", "nw", "none")]},
    "slalom_selection": {"title": "Slalom: selection methods (PoE, 4 demonstrations)",
                         "runs": lambda: _selection("planar_slalom", 4)},
    "simple_baselines": {"title": "Simple task: what people use today (no feedback), beside PoE",
                         "runs": lambda: [(f"{label}, {n} demos", {"task": "planar_simple", "method": "none",
                                                                     "n_demos": n, "baseline": b})
                                          for n in (2, 4, 6, 8)
                                          for label, b in (("gmr package (GMR mean)", "gmr_mean"),
                                                           ("movement_primitives ProMP", "promp"))]},
}


def run_group(group: str, out: Path, trials: int, seed: int, cycles: int, jobs: int, resume: bool,
              quiet: bool, scheduler: str | None = None) -> list[tuple[str, dict[str, Any]]]:
    """Run every run of ``group`` into ``out/group`` and write its table and plot."""
    from tqdm import tqdm

    from negfb_control.cli.wiring import load_task, make_executor, make_generator
    from negfb_control.experiment import ExperimentConfig, run_experiment
    from negfb_control.io import atomic_write_text
    from negfb_control.policies import PolicyConfig
    from negfb_control.report import comparison_table, plot_success

    runs = GROUPS[group]["runs"]()
    rows = []
    for label, spec in runs:
        name = label.replace(" ", "_").replace(",", "").replace("%", "pct").replace(".", "")
        run_dir = out / group / name
        policy = replace(PolicyConfig(), selection=spec.get("selection", "mask"), threshold=spec.get("threshold", 50.0))
        config = ExperimentConfig(method=spec["method"], n_demos=spec["n_demos"], cycles=cycles, trials=trials,
                                  seed=seed, task=spec["task"], policy=policy)
        if (run_dir / "results.json").exists() and not resume:
            raise InputError(run_dir, None, "already holds a run; use --resume to continue or choose another --out")
        if (run_dir / "results.json").exists():
            results = json.loads((run_dir / "results.json").read_text())
        elif "baseline" in spec:
            from negfb_control.baselines import run_baseline
            from negfb_control.io import atomic_write_json

            scene, pool, _ = load_task(spec["task"], None, None, seed)
            results = run_baseline(spec["baseline"], config, pool, make_executor("check", scene), scene.start)
            atomic_write_json(run_dir / "results.json", results)
        else:
            scene, pool, _ = load_task(spec["task"], None, None, seed)
            bar = tqdm(total=trials * (cycles + 1), desc=f"{group}: {label}", unit="cycle", disable=quiet,
                       file=sys.stderr)
            try:
                results = run_experiment(config, pool, make_generator("sample", scene),
                                         make_executor("check", scene), run_dir,
                                         resume=(run_dir / "config.json").exists(), n_jobs=jobs,
                                         progress=bar.update, scheduler=scheduler)
            finally:
                bar.close()
        rows.append((label, results))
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
        poe = _cycle_lines(out / "simple_methods" / f"PoE_{n}_demos")
        nw = _cycle_lines(out / "simple_methods" / f"neg_weighting_{n}_demos")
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


def _write_report(out: Path) -> Path:
    from negfb_control.io import atomic_write_text

    parts = ["# negfb_control: the paper's experiments, regenerated\n"]
    for group in GROUPS:
        table = out / group / "table.md"
        if table.exists():
            parts.append(table.read_text() + f"\n![{group}]({group}/success.png)\n")
    parts.append(efficiency_section(out))
    atomic_write_text(out / "report.md", "\n".join(parts))
    return out / "report.md"


def _cmd(args: argparse.Namespace) -> int:
    groups = list(GROUPS) if args.group == "paper" else [args.group]
    out = Path(args.out)
    if args.trials < 1 or args.cycles < 0 or args.jobs == 0:
        raise InputError("options", None, "--trials must be at least 1, --cycles non-negative, --jobs non-zero")
    for group in groups:
        rows = run_group(group, out, args.trials, args.seed, args.cycles, args.jobs, args.resume, args.quiet,
                         args.scheduler)
        from negfb_control.report import comparison_table

        print(f"\n{GROUPS[group]['title']} ({args.trials} trials)\n{comparison_table(rows)}")
    print(f"\nreport: {_write_report(out)}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="regenerate the paper's experiments with tables and plots",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("group", choices=["paper", *GROUPS], help="one group of runs, or 'paper' for all")
    p.add_argument("--out", metavar="DIR", required=True, help="where runs, tables, plots and report.md go")
    p.add_argument("--trials", type=int, default=100, help="trials per run")
    p.add_argument("--cycles", type=int, default=5, help="feedback cycles per trial")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    p.add_argument("--jobs", type=int, default=1, help="trials in parallel (joblib)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None, help="run trials on this Dask scheduler")
    p.add_argument("--resume", action="store_true", help="reuse finished runs and continue unfinished ones")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd)
