"""Benchmark of the Drake simulation (``docs/benchmarks.md``, section "sims (Drake)").

    .venv/bin/python -m benchmarks.bench_sims --out docs/bench-sims.json

Measures

1. ``realtime``: simulated seconds per wall second of a 5-second motion (a verified
   demonstration re-timed to 5 s, the cube carried) with the impedance controller at
   1 kHz and the plant at 1 ms, the contact check after every step and the recording on;
   ``repeats`` runs, median and best;
2. ``controller_us``: the wall time of one controller update (the Python law with Drake's
   Jacobian, bias and gravity), median over many calls;
3. ``cycle``: the wall time of one full cycle of the loop on ``franka_pick_place``: build
   a PoE policy from 3 demonstrations, optimise a plan (``planners``), the FCL check, and
   the Drake execution (the whole motion simulated even if the check fails, to time it).

The machine's load (``os.getloadavg``) is written beside the numbers: the CPU is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["bench_realtime", "bench_controller", "bench_cycle", "main"]


def _scene():
    from models.franka.task import FRANKA_SCENE
    from negfb_control.scene import load_scene

    return load_scene(FRANKA_SCENE)


def bench_realtime(repeats: int = 3, duration: float = 5.0, seed: int = 3) -> dict[str, Any]:
    """Sim seconds per wall second for a ``duration``-second motion."""
    from models.franka.demos import generate_franka_demo_paths
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor

    scene = _scene()
    demos = generate_franka_demo_paths(scene, 1, np.random.default_rng(seed), behaviours=("over",))
    q, t = demos.joint_paths[0], demos.times[0]
    times = (t - t[0]) / (t[-1] - t[0]) * duration
    ex = make_drake_executor(
        scene, DrakeExecutorConfig(hold_time=0.0, settle_time=0.0, precheck=False)
    )
    runs = []
    for _ in range(repeats):
        c0 = time.process_time()
        r = ex.simulator.simulate(q[:, :7], times)
        cpu = time.process_time() - c0
        runs.append(
            {
                "sim_s": r.sim_time_s,
                "wall_s": r.wall_time_s,
                "realtime_factor": r.realtime_factor,
                "cpu_s": cpu,
                "sim_per_cpu_s": r.sim_time_s / cpu,
                "status": r.status,
                "max_tracking_error_m": r.max_tracking_error,
                "n_contact_checks": r.n_contact_checks,
            }
        )
    rt = [r["realtime_factor"] for r in runs]
    per_cpu = [r["sim_per_cpu_s"] for r in runs]
    return {
        "motion_s": duration,
        "plant_step_s": ex.simulator.sim.config.time_step,
        "control_period_s": ex.simulator.sim.config.control_period,
        "contact_model": ex.simulator.sim.config.contact_model,
        "grasp": ex.simulator.sim.config.grasp,
        "realtime_factor_median": float(np.median(rt)),
        "realtime_factor_best": float(np.max(rt)),
        "sim_per_cpu_s_median": float(np.median(per_cpu)),
        "runs": runs,
    }


def bench_controller(n: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Median wall time (µs) of one controller evaluation."""
    from sims.drake_scene import build_diagram
    from sims.impedance import REF_SIZE

    sim = build_diagram(_scene())
    rng = np.random.default_rng(seed)
    x = np.r_[rng.uniform(-1, 1, 7), 0.02, 0.02, rng.normal(0, 0.3, 7), 0, 0]
    ref = np.zeros(REF_SIZE)
    ref[3:12] = np.eye(3).ravel()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        sim.controller.saturate(sim.controller.compute(x, ref), np.zeros(7))
        times.append(time.perf_counter() - t0)
    return {"controller_update_us_median": 1e6 * float(np.median(times)), "n": n}


def bench_cycle(repeats: int = 2, seed: int = 0) -> dict[str, Any]:
    """Wall time of optimise + FCL check + Drake execution, with a PoE policy from 3 demos."""
    # the optimiser comes through the composition root: sims never imports planners
    from negfb.wiring import bundled_pool, make_generator
    from negfb_control.policies import PolicyConfig, build_policy
    from negfb_control.runs.draw import draw_demos
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor

    scene = _scene()
    pool = bundled_pool(scene, "franka_pick_place", seed)
    generator = make_generator("optimise", scene)()
    # the whole motion is simulated (no stop at the first contact), as for a successful plan
    ex = make_drake_executor(scene, DrakeExecutorConfig(simulate_all=True, stop_at_contact=False))
    cycles = []
    for r in range(repeats):
        rng = np.random.default_rng([seed, r])
        policy = build_policy(
            "poe", draw_demos(pool, 3, rng), PolicyConfig(), int(rng.integers(2**31 - 1))
        )
        c0 = time.process_time()
        t0 = time.perf_counter()
        plan = generator.generate(policy, rng)
        t1 = time.perf_counter()
        fcl = ex.precheck.checker.execute(plan)
        t2 = time.perf_counter()
        out = ex.execute(plan)  # runs the check again, then simulates
        t3 = time.perf_counter()
        cpu = time.process_time() - c0
        sim_wall = out.details.get("wall_time_s", float("nan"))
        cycles.append(
            {
                "optimise_s": t1 - t0,
                "check_s": t2 - t1,
                "execute_s": t3 - t2,
                "simulate_wall_s": sim_wall,
                "sim_s": out.details.get("sim_time_s"),
                "cycle_s": (t1 - t0) + (t2 - t1) + (t3 - t2 - (t2 - t1)),
                "cpu_s_incl_second_check": cpu,
                "plan_duration_s": float(plan.times[-1] - plan.times[0])
                if plan.times is not None
                else None,
                "fcl": fcl.status,
                "drake": out.status,
                "max_tracking_error_m": out.details.get("max_tracking_error"),
            }
        )
    return {"cycles": cycles, "cycle_s_median": float(np.median([c["cycle_s"] for c in cycles]))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", default=None, help="write the JSON here")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument(
        "--skip-cycle", action="store_true", help="no full-cycle timing (needs planners)"
    )
    args = p.parse_args(argv)
    res: dict[str, Any] = {
        "machine": {
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "loadavg_before": os.getloadavg(),
        }
    }
    from importlib.metadata import version

    res["machine"]["drake"] = version("drake")
    res["realtime"] = bench_realtime(args.repeats)
    res["controller"] = bench_controller()
    if not args.skip_cycle:
        res["cycle"] = bench_cycle(max(1, args.repeats - 1))
    res["machine"]["loadavg_after"] = os.getloadavg()
    text = json.dumps(res, indent=2)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
