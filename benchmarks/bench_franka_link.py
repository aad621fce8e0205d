"""The arm through libfranka against franky-sim, and Drake, on the same plans.

Ten verified demonstrations of the Franka task (``generate_franka_demo_paths``, one per
behaviour per seed, seeds 3, 4, 5 and the first of 6), each run on the ``franka``
executor (the FR3 in franky-sim, started here on the loopback address) and on the ``drake``
executor (the Panda in Drake), both with the pre-check and no colliding plan run. Writes
each plan's two verdicts, the tool's distance from the place pose, the tracking error and
the client's view of the loop (rate, missed ticks, latency, period) as JSON.

    python -m benchmarks.bench_franka_link --out docs/bench-franka-link.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--n", type=int, default=10, help="plans")
    args = parser.parse_args(argv)

    from models.franka.demos import generate_franka_demo_paths
    from models.franka.task import FRANKA_SCENE
    from negfb_control.interfaces import Plan
    from negfb_control.scene import load_scene
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor
    from sims.franka_link import FrankaLinkConfig, FrankySim, make_franka_executor

    scene = load_scene(FRANKA_SCENE)
    plans: list[tuple[str, Plan]] = []
    seed = 3
    while len(plans) < args.n:
        demos = generate_franka_demo_paths(scene, 1, np.random.default_rng(seed))
        for i, label in enumerate(demos.demos.labels):
            if len(plans) < args.n:
                q, t = demos.joint_paths[i][:, :7], demos.times[i]
                plans.append((f"seed {seed} {label}", Plan(None, joint_path=q, times=t)))
        seed += 1
    config = DrakeExecutorConfig(simulate_all=False)
    drake = make_drake_executor(scene, config)
    rows = []
    with FrankySim() as sim:
        # each plan starts at the pick and the arm ends at the place: the approach brings it back
        arm = make_franka_executor(scene, FrankaLinkConfig(sim.host, approach=True), config)
        for name, plan in plans:
            t0 = time.perf_counter()
            a = arm.execute(plan)
            wall_arm = time.perf_counter() - t0
            b = drake.execute(plan)
            row = {
                "plan": name,
                "franka": a.status,
                "drake": b.status,
                "agree": a.status == b.status,
                "franka_where": a.where,
                "drake_where": b.where,
                "franka_goal_distance_m": a.details.get("goal_distance"),
                "drake_goal_distance_m": b.details.get("goal_distance"),
                "franka_max_tracking_error_m": a.details.get("max_tracking_error"),
                "drake_max_tracking_error_m": b.details.get("max_tracking_error"),
                "franka_wall_s": wall_arm,
                "link": a.details.get("franka"),
            }
            rows.append(row)
            print(
                f"{name}: franka {a.status} ({row['franka_goal_distance_m']}), "
                f"drake {b.status} ({row['drake_goal_distance_m']})",
                flush=True,
            )
        arm.close()
    links = [r["link"] for r in rows if r["link"]]
    summary = {
        "agree": sum(r["agree"] for r in rows),
        "of": len(rows),
        "loop_rate_hz": [round(x["loop_rate_hz"], 1) for x in links if x.get("loop_rate_hz")],
        "missed_ticks": [x.get("missed_ticks") for x in links],
        "ticks": [x.get("ticks") for x in links],
        "latency_ms_median": [x["latency_ms"]["median"] for x in links if x.get("latency_ms")],
        "latency_ms_p99": [x["latency_ms"]["p99"] for x in links if x.get("latency_ms")],
        "latency_ms_max": [x["latency_ms"]["max"] for x in links if x.get("latency_ms")],
        "period_ms_p99": [x["period_ms"]["p99"] for x in links if x.get("period_ms")],
    }
    Path(args.out).write_text(
        json.dumps({"summary": summary, "plans": rows}, indent=1, default=str)
    )
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
