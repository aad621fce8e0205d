"""The planners' Python API: demonstrations -> policy -> optimised path -> check -> feedback.

Two demonstrations of planar_simple (one over the disk, one under) make an ambiguous
policy whose mean runs through the disk; each failed path is fed back as an avoidance
factor (PoE, the paper's method) until the optimised path gets through.

    .venv/bin/python examples/planner_api.py
"""

import numpy as np

from negfb.wiring import load_task
from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.runs.draw import draw_demos
from planners import OptimiseConfig, check_plan, optimise_path

scene, pool, _ = load_task("planar_simple", None, None, seed=0)  # scene + bundled demonstrations
demos = draw_demos(pool, 2, np.random.default_rng(1))  # one per behaviour (labels unseen)
policy = build_policy("poe", demos, PolicyConfig(selection="mask", threshold=10.0))
config = OptimiseConfig(smoothness=1e-3)  # the defaults, spelled out

for cycle in range(6):
    plan = optimise_path(policy, scene, rng=cycle, config=config)  # seeded draw, then IPOPT
    outcome = check_plan(scene, plan)  # the collision check: the optimiser never sees the disk
    print(
        f"cycle {cycle}: {outcome.status:<10} IPOPT {plan.status!r}, {plan.stats['iterations']} iterations, "
        f"{1e3 * plan.stats['solve_s']:.0f} ms, cost {plan.stats['cost']:.3f}"
    )
    if outcome.success:
        print("path:", np.round(plan.trajectory.x[::20], 2).tolist())
        break
    policy.add_failure(plan.trajectory)  # learn from this one failure
