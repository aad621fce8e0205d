"""Hardware in the loop against the in-process Drake executor, on the same plans.

    .venv/bin/python -m benchmarks.bench_hil --repeats 3 --out docs/bench-hil.json

The plans are the bundled demonstrations (one per behaviour, timed within the Panda's
limits, ``benchmarks.agreement.demo_plans``), and optionally the plans recorded in run
folders (``--runs DIR``). Each runs once in process and ``--repeats`` times on the robot
process (``--executor hil``), both without the FCL pre-check, so that every plan is
simulated. It writes, per plan and run, the two verdicts and the HIL timing of
``details["hil"]`` (loop rate, latency median and p99, jitter, missed deadlines), and
prints a table. The loop rate and the misses depend on what else shares the cores: quote
the load with the figures.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from benchmarks.agreement import demo_plans, run_plans

__all__ = ["main"]


def _hil_row(name: str, run: int, outcome: Any) -> dict[str, Any]:  # noqa: ANN401 (an Outcome)
    h = outcome.details.get("hil", {})
    return {
        "plan": name,
        "run": run,
        "status": outcome.status,
        "kind": outcome.where.get("kind"),
        "loop_rate_hz": h.get("loop_rate_hz"),
        "ticks": h.get("ticks"),
        "latency_median_ms": (h.get("latency_ms") or {}).get("median"),
        "latency_p99_ms": (h.get("latency_ms") or {}).get("p99"),
        "jitter_std_ms": (h.get("jitter_ms") or {}).get("std"),
        "missed": h.get("missed_deadlines"),
        "max_consecutive_missed": h.get("max_consecutive_missed"),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--repeats", type=int, default=3, help="HIL runs of each plan")
    p.add_argument(
        "--runs",
        nargs="*",
        default=[],
        metavar="DIR",
        help="run folders whose recorded plans to add",
    )
    p.add_argument("--limit", type=int, default=None, help="at most this many recorded plans")
    p.add_argument("--out", default="docs/bench-hil.json")
    args = p.parse_args(argv)

    from models.franka.task import FRANKA_SCENE
    from negfb_control.io import atomic_write_json
    from negfb_control.scene import load_scene
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor
    from sims.hil_executor import make_hil_executor

    scene = load_scene(FRANKA_SCENE)
    plans = demo_plans(1, seed=3) + run_plans(args.runs, args.limit)
    config = DrakeExecutorConfig(precheck=False)
    in_process = make_drake_executor(scene, config)
    hil = make_hil_executor(scene, config)
    rows: list[dict[str, Any]] = []
    try:
        for name, plan in plans:
            ref = in_process.execute(plan)
            for run in range(args.repeats):
                row = _hil_row(name, run, hil.execute(plan))
                row["in_process"] = ref.status
                row["agree"] = row["status"] == ref.status
                rows.append(row)
                print(
                    f"{name:28s} run {run}: in process {ref.status:16s} hil {row['status']:16s} "
                    f"{row['kind'] or '':35s} {row['loop_rate_hz'] or 0:6.0f} Hz  latency "
                    f"{row['latency_median_ms'] or 0:.2f} / {row['latency_p99_ms'] or 0:.2f} ms  "
                    f"missed {row['missed']} of {row['ticks']}",
                    flush=True,
                )
    finally:
        hil.close()
    load = os.getloadavg()
    result = {
        "n_plans": len(plans),
        "repeats": args.repeats,
        "load_average": load,
        "agree": sum(r["agree"] for r in rows),
        "n_runs": len(rows),
        "rows": rows,
    }
    atomic_write_json(Path(args.out), result)
    print(f"agree {result['agree']} of {len(rows)}; load average {load[0]:.1f}; written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
