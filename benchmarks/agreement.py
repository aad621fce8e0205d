"""How often the FCL check and the Drake simulation disagree, and why.

    .venv/bin/python -m benchmarks.agreement --demos 3 --runs runs/franka_poe --limit 40 --out docs/sims-agreement.json

Simulates every plan in Drake (``DrakeExecutorConfig(simulate_all=True)``, so plans the
FCL check rejects are simulated too) and tabulates the two verdicts:

- ``--demos N``: N verified demonstrations of each behaviour (the bundled generator, FCL
  says success); their tracking error is the "tracking along a successful demonstration";
- ``--runs DIR ...``: the plans recorded by the Drake executor in run folders
  (``cycles.jsonl`` -> ``details.recording``; their ``plan_q`` and ``plan_times``).

For every disagreement it writes what each side saw: FCL's first contact (body, obstacle,
time, penetration) and minimum clearance, Drake's contact (body, obstacle, time, depth) or
final cube distance, the tracking error, and the largest tool deviation from the plan up to
the time of the event -- enough to tell a grazing contact that tracking error turns into
a miss (or a hit), a cube that settles beyond the tolerance, or a checker's resolution.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from negfb_control.interfaces import Plan

__all__ = ["compare", "main"]


def _row(name: str, out, fcl_where: dict | None = None) -> dict[str, Any]:  # noqa: ANN001
    d = out.details
    row = {
        "plan": name,
        "fcl": d.get("fcl_status"),
        "drake": out.status,
        "agree": d.get("agree"),
        "fcl_min_clearance": d.get("fcl_min_clearance"),
        "drake_min_clearance": out.min_clearance,
        "max_tracking_error": d.get("max_tracking_error"),
        "rms_tracking_error": d.get("rms_tracking_error"),
        "goal_distance": d.get("goal_distance"),
        "realtime_factor": d.get("realtime_factor"),
    }
    if out.status == "collision":
        row["drake_contact"] = {
            k: out.where.get(k) for k in ("body", "obstacle", "t", "depth", "contact_point")
        }
    if d.get("fcl_where"):
        row["fcl_contact"] = d["fcl_where"]
    return row


def compare(
    plans: list[tuple[str, Plan]], scene: Any = None, plain: bool = False
) -> dict[str, Any]:
    """Simulate ``plans`` ((name, Plan) pairs) and tabulate FCL against Drake; ``plain``
    switches the controller's velocity and acceleration feed-forward off."""
    from models.franka.task import FRANKA_SCENE
    from negfb_control.scene import load_scene
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor
    from sims.drake_scene import DrakeSceneConfig
    from sims.impedance import ImpedanceConfig

    scene = scene or load_scene(FRANKA_SCENE)
    imp = (
        ImpedanceConfig(velocity_feedforward=False, acceleration_feedforward=False)
        if plain
        else ImpedanceConfig()
    )
    ex = make_drake_executor(
        scene, DrakeExecutorConfig(scene=DrakeSceneConfig(impedance=imp), simulate_all=True)
    )
    rows = []
    for name, plan in plans:
        out = ex.execute(plan)
        rows.append(_row(name, out))
    table = Counter((r["fcl"], r["drake"]) for r in rows)
    n = len(rows)
    disagree = [r for r in rows if not r["agree"]]
    return {
        "n_plans": n,
        "n_disagree": len(disagree),
        "disagree_rate": len(disagree) / n if n else float("nan"),
        "table": {f"fcl={a} drake={b}": c for (a, b), c in sorted(table.items())},
        "disagreements": disagree,
        "rows": rows,
    }


def demo_plans(n_per_behaviour: int, seed: int = 11) -> list[tuple[str, Plan]]:
    """The demonstrations as plans, timed within the Panda's limits at their pace or slower.

    At their own times the splines through their samples can break the acceleration or
    torque-rate limits, and the Drake executor would refuse them.
    """
    from models.franka.demos import generate_franka_demo_paths
    from models.franka.task import FRANKA_SCENE
    from models.franka.timing import time_joint_path
    from negfb_control.scene import load_scene

    demos = generate_franka_demo_paths(
        load_scene(FRANKA_SCENE), n_per_behaviour, np.random.default_rng(seed)
    )
    return [
        (
            f"demo {i} ({d.label})",
            Plan(
                d,
                joint_path=q,
                times=time_joint_path(np.asarray(q)[:, :7], min_duration=t[-1] - t[0]).times,
            ),
        )
        for i, (d, q, t) in enumerate(
            zip(demos.demos.demos, demos.joint_paths, demos.times, strict=True)
        )
    ]


def run_plans(runs: list[str], limit: int | None) -> list[tuple[str, Plan]]:
    from sims.replay import find_recordings, load_recording

    plans = []
    for run in runs:
        for rec, path in find_recordings(run):
            r = load_recording(path)
            plans.append(
                (
                    f"{run} trial {rec.trial} cycle {rec.cycle}",
                    Plan(None, joint_path=r.plan_q, times=r.plan_times),
                )
            )
    if limit is not None and len(plans) > limit:
        idx = np.linspace(0, len(plans) - 1, limit).round().astype(int)
        plans = [plans[i] for i in idx]
    return plans


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--demos", type=int, default=0, metavar="N", help="N demonstrations of each behaviour"
    )
    p.add_argument(
        "--runs", nargs="*", default=[], metavar="DIR", help="run folders with recordings"
    )
    p.add_argument(
        "--limit", type=int, default=None, help="at most this many recorded plans, evenly spread"
    )
    p.add_argument("--plain", action="store_true", help="the plain impedance law (no feed-forward)")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    plans = (demo_plans(args.demos) if args.demos else []) + run_plans(args.runs, args.limit)
    res = compare(plans, plain=args.plain)
    demo_rows = [r for r in res["rows"] if r["plan"].startswith("demo") and r["drake"] == "success"]
    if demo_rows:
        res["demo_max_tracking_error"] = max(r["max_tracking_error"] for r in demo_rows)
    summary = {k: v for k, v in res.items() if k != "rows"}
    print(json.dumps(summary, indent=2, default=str))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(res, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
