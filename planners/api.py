"""The planners' Python API: optimise a path for a scene from a policy, and check it.

A researcher's loop without the command line::

    policy = build_policy("poe", demos)            # negfb_control: learn from demonstrations
    plan = optimise_path(policy, scene, rng)       # planners: a smooth path from the policy
    outcome = check_plan(scene, plan)              # models: the collision check and the goal
    if not outcome.success:
        policy.add_failure(plan.trajectory)        # negfb_control: learn from the failure

:func:`optimise_path` keeps one generator per scene (the Franka's model and the built
solvers are reused), so calling it in a loop is cheap after the first call.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from negfb_control.interfaces import Outcome, Plan, Policy
from negfb_control.scene import Scene
from planners.cartesian import OptimiseConfig
from planners.generator import OptimiseGenerator

__all__ = ["optimise_path", "check_plan", "generator_for"]

_GENERATORS: dict[tuple[int, Any], Any] = {}
_CHECKERS: dict[int, Any] = {}


def generator_for(scene: Scene, config: OptimiseConfig | None = None) -> OptimiseGenerator:
    """The ``optimise`` generator of ``scene`` (Cartesian, or joint space for the Franka), cached."""
    from planners.generator import make_optimise_generator

    key = (id(scene), config)
    if key not in _GENERATORS:
        _GENERATORS[key] = (scene, make_optimise_generator(scene, config))
    return _GENERATORS[key][1]


def optimise_path(policy: Policy, scene: Scene, rng: np.random.Generator | int | None = None,
                  config: OptimiseConfig | None = None) -> Plan:
    """Optimise one path of ``policy`` for ``scene`` from a seeded draw of the policy.

    Returns the ``Plan`` the feedback loop would get: ``trajectory`` (the Cartesian or tool
    path), ``status`` (``"ok"`` or IPOPT's), ``stats`` (iterations, solve seconds, cost),
    and for the Franka ``joint_path`` and ``times`` (s). Never raises for a failed solve.
    """
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    return generator_for(scene, config).generate(policy, rng)


def check_plan(scene: Scene, plan: Plan) -> Outcome:
    """Judge ``plan`` in ``scene``: the swept collision check and the goal tolerance.

    The check is ``models.point_world``'s for point robots and ``models.franka_executor``'s
    for the Franka.
    """
    if id(scene) not in _CHECKERS:
        if "franka" in scene.extra:
            from models.franka_executor import FrankaCheckExecutor

            _CHECKERS[id(scene)] = (scene, FrankaCheckExecutor(scene))
        else:
            from models.point_world import PointWorld

            _CHECKERS[id(scene)] = (scene, PointWorld(scene))
    checker = _CHECKERS[id(scene)][1]
    if hasattr(checker, "execute"):
        return checker.execute(plan)
    if not plan.ok:
        return Outcome("generator_failed", {"status": plan.status})
    return checker.outcome(plan.trajectory.t, plan.trajectory.x)
