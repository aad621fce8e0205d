"""Benchmark of the Franka models: path check, symbolic FK, IK of a path.

Run::

    .venv/bin/python -m benchmarks.bench_franka --out docs/bench-franka.json

Measures (medians over ``--repeats``):

- the collision check of a 100-sample joint path against the ``franka_pick_place`` scene
  (cube attached): one collision-free demonstration of each behaviour, and the colliding
  average of the three (the paper's failure case), in full and stopping at the first
  contact (as the executor does); target < 20 ms;
- one evaluation of the CasADi tool FK (``tool_fk_function``), and 100 through ``map``;
- IK (:func:`models.franka.ik.solve_ik_path`) of a 100-point Cartesian demonstration.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from models.franka.demos import generate_franka_demo_paths, make_franka_world
from models.franka.ik import solve_ik, solve_ik_path
from models.franka.symbolic_fk import tool_fk_function
from models.franka.task import FRANKA_SCENE, load_franka_task
from models.franka.world import WorldConfig

_CPU: list[float] = []


def _median_ms(fn, repeats: int) -> tuple[float, list[float]]:
    """Median wall time (ms); the median CPU time of the same runs goes to ``_CPU``, which is
    what to compare when other processes share the machine."""
    times, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu.append((time.process_time() - c0) * 1e3)
        times.append((time.perf_counter() - t0) * 1e3)
    _CPU.append(statistics.median(cpu))
    return statistics.median(times), times


def run(repeats: int = 30, seed: int = 0, scene_path: str | Path = FRANKA_SCENE) -> dict:
    scene, task = load_franka_task(scene_path)
    world = make_franka_world(scene, task)
    model = world.model
    rng = np.random.default_rng(seed)
    demos = generate_franka_demo_paths(scene, 1, rng, world=world)
    start = solve_ik(model, task.pick, task.R_WT, finger_opening=task.finger_opening).q
    paths: dict[str, np.ndarray] = {}
    cartesian: dict[str, np.ndarray] = {}
    for d in demos.demos.demos:
        x = d.resampled(100).x
        ik = solve_ik_path(model, x, task.R_WT, q_start=start, finger_opening=task.finger_opening)
        paths[d.label] = ik.q_path
        cartesian[d.label] = x
    mean = np.mean([cartesian[b] for b in ("left", "right", "over")], axis=0)
    paths["average (collides)"] = solve_ik_path(
        model, mean, task.R_WT, q_start=start, finger_opening=task.finger_opening
    ).q_path
    out: dict = {
        "load_average_1min": os.getloadavg()[0],
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
            "system": platform.platform(),
        },
        "repeats": repeats,
        "path_check": {},
    }
    for name, q in paths.items():
        world.check_path(q)  # warm-up
        med, _ = _median_ms(lambda q=q: world.check_path(q), repeats)
        res = world.check_path(q)
        out["path_check"][name] = {
            "n_samples": len(q),
            "median_ms": med,
            "median_cpu_ms": _CPU[-1],
            "status": res.status,
            "min_distance_m": res.min_distance,
            "n_configurations": res.n_configurations,
            "n_exact_queries": res.n_exact,
        }
    fast = make_franka_world(
        scene,
        task,
        WorldConfig(finger_opening=task.finger_opening, stop_at_first_contact=True),
        robot=(world.model, world.collision_model, None),
    )
    q = paths["average (collides)"]
    fast.check_path(q)
    med, _ = _median_ms(lambda: fast.check_path(q), repeats)
    res = fast.check_path(q)
    out["path_check"]["average, stop at first contact"] = {
        "n_samples": len(q),
        "median_ms": med,
        "median_cpu_ms": _CPU[-1],
        "status": res.status,
        "min_distance_m": res.min_distance,
        "n_configurations": res.n_configurations,
        "n_exact_queries": res.n_exact,
    }
    fk = tool_fk_function(model)
    q1 = paths["over"][50]
    fk(q1)
    n_inner = 1000
    med, _ = _median_ms(lambda: [fk(q1) for _ in range(n_inner)], max(3, repeats // 5))
    cpu1 = _CPU[-1]
    fk100 = fk.map(100)
    Q = paths["over"].T.copy()
    fk100(Q)
    med100, _ = _median_ms(lambda: fk100(Q), repeats)
    out["symbolic_fk"] = {
        "single_eval_us": med / n_inner * 1e3,
        "single_eval_cpu_us": cpu1 / n_inner * 1e3,
        "map_100_ms": med100,
        "map_100_cpu_ms": _CPU[-1],
    }
    x = cartesian["over"]
    med_ik, _ = _median_ms(
        lambda: solve_ik_path(
            model, x, task.R_WT, q_start=start, finger_opening=task.finger_opening
        ),
        repeats,
    )
    ik = solve_ik_path(model, x, task.R_WT, q_start=start, finger_opening=task.finger_opening)
    out["ik_path"] = {
        "n_points": len(x),
        "median_ms": med_ik,
        "median_cpu_ms": _CPU[-1],
        "status": ik.status,
        "max_position_error_m": float(ik.position_errors.max()),
        "iterations": ik.iterations,
    }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="JSON file to write")
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    result = run(args.repeats, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"load average (1 min) at start: {result['load_average_1min']:.2f}; medians, wall (CPU)")
    for name, r in result["path_check"].items():
        print(
            f"path check {name:32s} {r['median_ms']:7.2f} ms ({r['median_cpu_ms']:.2f})  {r['status']}  "
            f"({r['n_configurations']} configurations, {r['n_exact_queries']} exact queries)"
        )
    fk = result["symbolic_fk"]
    print(
        f"symbolic FK: {fk['single_eval_us']:.1f} us ({fk['single_eval_cpu_us']:.1f}) / eval, "
        f"{fk['map_100_ms']:.3f} ms ({fk['map_100_cpu_ms']:.3f}) for 100 (map)"
    )
    ik = result["ik_path"]
    print(
        f"IK of a {ik['n_points']}-point path: {ik['median_ms']:.1f} ms ({ik['median_cpu_ms']:.1f})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
