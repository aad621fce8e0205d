"""A plan's starts in one process or shared with a forked one: wall time, CPU, the same plans.

    .venv/bin/python -m benchmarks.bench_starts --out docs/bench-starts.json [--plans 7] [--trials 3 --cycles 3]

``planners.forked``: after the first start (which builds or fetches the NLP), a plan's other
starts are shared among ``processes`` processes, this one and forked children. Measured for
the cases of :mod:`benchmarks.profile_plan` (the 2-D, 3-D and Franka policies, three starts),
with 1 and 2 processes interleaved in one run:

- **plans**: the policy after two failures; the first plan of its structure (the NLP built
  in memory, the compiled libraries already on disk) and ``--plans`` plans after it;
- **trials**: whole trials of ``--cycles`` + 1 cycles from no failure,
  :func:`benchmarks.profile_plan.trial_cycles` (plan, check, a failure taught), each
  trial in both modes with the built solvers forgotten before it (as a fresh process).

Per mode: the medians of wall time and of CPU (this process and its children, the forked
ones included), the ratio of the wall medians (2 processes over 1), and whether the kept
paths are the same in every bit (SHA-1 of each plan's path, joint path and times). The
libraries are compiled into a temporary disk cache before anything is timed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.profile_plan import (
    CASES,
    _children_cpu,
    _config,
    _forget_builds,
    _load_case,
    _path_hash,
    trial_cycles,
)

__all__ = ["main", "run_plans", "run_trials"]

MODES = (1, 2)


def _plan(gen: Any, policy: Any, rng: Any) -> Any:
    """A plan solved (not the generator's kept plan of the same stream)."""
    gen.forget()
    return gen.generate(policy, rng)


def _timed(fn: Any, *args: Any) -> tuple[Any, float, float]:
    """``fn(*args)``, its wall seconds and its CPU seconds (this process and its finished children)."""
    w, c, k = time.perf_counter(), time.process_time(), _children_cpu()
    out = fn(*args)
    return out, time.perf_counter() - w, time.process_time() - c + _children_cpu() - k


def _generator(scene: Any, processes: int, directory: str) -> Any:
    from negfb.robots import kind_of
    from planners.generator import make_optimise_generator

    gen = make_optimise_generator(
        scene,
        _config(scene, "auto", directory),
        n_starts=3,
        problem_factory=kind_of(scene).optimise_problems,
    )
    gen.processes = processes
    return gen


def _summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    return {
        "wall_median_s": float(np.median([r["wall_s"] for r in rows])),
        "cpu_median_s": float(np.median([r["cpu_s"] for r in rows])),
    }


def run_plans(plans: int, seed: int, cases: tuple[str, ...], directory: str) -> dict[str, Any]:
    """The plans part (see the module docstring)."""
    from benchmarks.bench_planners import _with_failures
    from negfb.robots import kind_of
    from negfb_control.policies import build_policy
    from planners.compiled import wait_for_background
    from planners.generator import make_optimise_generator

    out: dict[str, Any] = {}
    for name in cases:
        scene, demos = _load_case(name, seed)
        teach = make_optimise_generator(
            scene,
            _config(scene, "off", None),
            n_starts=1,
            problem_factory=kind_of(scene).optimise_problems,
        )
        policy = _with_failures(build_policy("poe", demos), teach.generate, 2, seed)
        gens = {p: _generator(scene, p, directory) for p in MODES}
        gens[1].generate(policy, np.random.default_rng([seed, 10**6]))  # compile, untimed
        wait_for_background()
        first: dict[int, dict[str, Any]] = {}
        for p in MODES:
            _forget_builds()
            plan, wall, cpu = _timed(_plan, gens[p], policy, np.random.default_rng([seed, 10**6]))
            first[p] = {"wall_s": wall, "cpu_s": cpu, "path_sha1": _path_hash(plan)}
        rows: dict[int, list[dict[str, Any]]] = {p: [] for p in MODES}
        for i in range(plans):
            for p in MODES:
                plan, wall, cpu = _timed(_plan, gens[p], policy, np.random.default_rng([seed, i]))
                rows[p].append(
                    {
                        "wall_s": wall,
                        "cpu_s": cpu,
                        "status": plan.status,
                        "path_sha1": _path_hash(plan),
                    }
                )
        summary = {p: _summary(rows[p]) for p in MODES}
        out[name] = {
            "first_plan": first,
            "plans": rows,
            "median": summary,
            "wall_ratio": summary[2]["wall_median_s"] / summary[1]["wall_median_s"],
            "first_plan_wall_ratio": first[2]["wall_s"] / first[1]["wall_s"],
            "same_paths": all(
                a["path_sha1"] == b["path_sha1"] for a, b in zip(rows[1], rows[2], strict=True)
            )
            and first[1]["path_sha1"] == first[2]["path_sha1"],
        }
        print(
            f"{name}: plans {summary[1]['wall_median_s'] * 1e3:.0f} -> "
            f"{summary[2]['wall_median_s'] * 1e3:.0f} ms wall ({out[name]['wall_ratio']:.2f}), "
            f"first plan {first[1]['wall_s'] * 1e3:.0f} -> {first[2]['wall_s'] * 1e3:.0f} ms, "
            f"same paths {out[name]['same_paths']}",
            flush=True,
        )
    return out


def _trial(scene: Any, demos: Any, gen: Any, cycles: int, seed: int) -> dict[str, Any]:
    """One trial of ``cycles`` + 1 cycles from no failure (``profile_plan.trial_cycles``)."""
    from negfb_control.policies import build_policy

    outcomes, hashes = trial_cycles(scene, build_policy("poe", demos), gen, cycles, seed)
    return {"outcomes": outcomes, "path_sha1": hashes}


def run_trials(
    trials: int, cycles: int, seed: int, cases: tuple[str, ...], directory: str
) -> dict[str, Any]:
    """The trials part (see the module docstring)."""
    from planners.compiled import wait_for_background

    out: dict[str, Any] = {}
    for name in cases:
        scene, demos = _load_case(name, seed)
        gens = {p: _generator(scene, p, directory) for p in MODES}
        _trial(scene, demos, gens[1], cycles, seed)  # every structure compiled, untimed
        wait_for_background()
        rows: dict[int, list[dict[str, Any]]] = {p: [] for p in MODES}
        for trial in range(trials):
            for p in MODES:
                _forget_builds()
                got, wall, cpu = _timed(_trial, scene, demos, gens[p], cycles, seed + trial)
                rows[p].append({"wall_s": wall, "cpu_s": cpu, **got})
        summary = {p: _summary(rows[p]) for p in MODES}
        out[name] = {
            "trials": rows,
            "median": summary,
            "wall_ratio": summary[2]["wall_median_s"] / summary[1]["wall_median_s"],
            "same_paths": all(
                a["path_sha1"] == b["path_sha1"] for a, b in zip(rows[1], rows[2], strict=True)
            ),
        }
        print(
            f"{name}: trials of {cycles + 1} cycles {summary[1]['wall_median_s']:.2f} -> "
            f"{summary[2]['wall_median_s']:.2f} s wall ({out[name]['wall_ratio']:.2f}), "
            f"CPU {summary[1]['cpu_median_s']:.2f} -> {summary[2]['cpu_median_s']:.2f} s, "
            f"same paths {out[name]['same_paths']}",
            flush=True,
        )
    return out


def table(results: dict[str, Any]) -> str:
    """The markdown table of both parts."""
    lines = [
        "| case | 1 process | 2 processes | ratio | CPU, 1 / 2 | same paths |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for part, unit, scale in (("plans", "ms", 1e3), ("trials", "s", 1.0)):
        for name, r in results.get(part, {}).items():
            m = r["median"]
            label = "plan" if part == "plans" else "trial"
            lines.append(
                f"| {name}, {label} | {m[1]['wall_median_s'] * scale:.0f} {unit} | "
                f"{m[2]['wall_median_s'] * scale:.0f} {unit} | {r['wall_ratio']:.2f} | "
                f"{m[1]['cpu_median_s'] * scale:.0f} / {m[2]['cpu_median_s'] * scale:.0f} {unit} | "
                f"{r['same_paths']} |"
            )
            if part == "plans":
                f = r["first_plan"]
                lines.append(
                    f"| {name}, first plan | {f[1]['wall_s'] * 1e3:.0f} ms | "
                    f"{f[2]['wall_s'] * 1e3:.0f} ms | {r['first_plan_wall_ratio']:.2f} | "
                    f"{f[1]['cpu_s'] * 1e3:.0f} / {f[2]['cpu_s'] * 1e3:.0f} ms | |"
                )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/bench-starts.json", help="the JSON results")
    parser.add_argument("--plans", type=int, default=7, help="plans per case and mode")
    parser.add_argument("--trials", type=int, default=0, help="whole trials per case and mode")
    parser.add_argument("--cycles", type=int, default=3, help="cycles of a trial after the first")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    args = parser.parse_args(argv)
    if args.plans < 0 or args.trials < 0 or args.cycles < 0:
        parser.error("--plans, --trials and --cycles are counts, at least 0")
    t0 = time.perf_counter()
    cases = tuple(args.cases)
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="bench-starts-casadi-") as directory:
        if args.plans:
            results["plans"] = run_plans(args.plans, args.seed, cases, directory)
        if args.trials:
            results["trials"] = run_trials(args.trials, args.cycles, args.seed, cases, directory)
    results.update(
        cycles=args.cycles,
        load_average_1min=os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan"),
        machine={"python": platform.python_version(), "cpus": os.cpu_count()},
        total_s=time.perf_counter() - t0,
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(results, indent=2) + "\n")
    tmp.replace(out)
    print(table(results))
    print(f"total {results['total_s']:.0f} s; load average {results['load_average_1min']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
