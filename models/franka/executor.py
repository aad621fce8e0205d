"""An ``Executor`` for the Franka task that checks a plan instead of simulating it.

:class:`FrankaCheckExecutor` satisfies :class:`negfb_control.interfaces.Executor` by shape:
``execute(plan) -> Outcome``. It checks ``plan.joint_path`` ((n, 7) or (n, 9)) with the
collision world of the scene, the cube attached to the tool, and then whether the cube's
final position is within the scene's goal tolerance of the place pose. A plan with only a
Cartesian trajectory (as the ``sample`` generator gives: cube positions (n, 3), m) is first
turned into a joint path by IK with the grasp orientation, from the pick posture
(:class:`models.franka.plan.JointPlanner`, the step the Drake executor shares;
``ik_fallback``, on by default); points IK cannot reach make the outcome
``"execution_failed"`` with ``where = {"reason", "sample", "point"}``.

- ``"collision"``: ``where = {"obstacle", "body", "sample", "t", "point"}`` (``point`` the
  tool/cube position p_WT when it happens, in m; self-collision names a link as obstacle;
  extras: ``kind``, ``fraction``, ``distance``, ``witness``);
- ``"missed_goal"``: ``where = {"distance"}`` (m, from the place pose);
- ``"success"``;
- ``"execution_failed"``: no joint path, a malformed one, one outside the joint limits, or
  a check FCL failed on (``where = {"reason", ...}``);
- ``"generator_failed"``: no path at all and a failure status from the generator (a NaN or
  discarded unconverged solve): ``where = {"status"}``, the generator's (IPOPT's) word.

``min_clearance`` is the smallest distance (m) to an obstacle over the checked
configurations (up to the first contact: the world it builds stops there,
``WorldConfig.stop_at_first_contact``). The Drake simulation (``sims``) is the other executor of this task.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.franka.demos import make_franka_world
from models.franka.plan import JointPlanner
from models.franka.task import FrankaTask, franka_task
from models.franka.world import FrankaWorld, WorldConfig
from negfb_control.interfaces import Outcome, Plan
from negfb_control.scene import Scene

__all__ = ["FrankaCheckExecutor"]


@dataclass
class FrankaCheckExecutor:
    """Check plans against ``scene`` (the ``franka_pick_place`` scene or one like it).

    Parameters
    ----------
    scene
        A 3-D scene with a ``[franka]`` table.
    world
        A prepared world (cube attached); built from the scene if omitted.
    config
        World settings when the world is built here.
    ik_fallback
        Solve IK for plans that carry only a Cartesian trajectory.
    task
        The scene's validated ``[franka]`` table, if the caller has it (else validated here).
    """

    scene: Scene
    world: FrankaWorld | None = None
    config: WorldConfig | None = None
    ik_fallback: bool = True
    task: FrankaTask | None = None

    def __post_init__(self) -> None:
        task = self.task = self.task or franka_task(self.scene)
        if self.world is None:
            cfg = self.config or WorldConfig(
                finger_opening=task.finger_opening, stop_at_first_contact=True
            )
            self.world = make_franka_world(self.scene, task, cfg)
        self.planner = JointPlanner(task, self.world.model)

    def execute(self, plan: Plan) -> Outcome:
        """Check ``plan.joint_path`` (and ``plan.times`` if given); see the module docstring."""
        world, task = self.world, self.task
        assert world is not None and task is not None  # both set by __post_init__
        if plan.trajectory is None and plan.joint_path is None and plan.status != "ok":
            return Outcome("generator_failed", {"status": plan.status})  # the generator said why
        if plan.joint_path is None and not self.ik_fallback:
            return Outcome("execution_failed", {"reason": "the plan has no joint path"})
        path = self.planner.joint_path(plan)
        if path.failure is not None:
            return Outcome(
                "execution_failed",
                path.failure,
                details={} if path.ik_status is None else {"ik_status": path.ik_status},
            )
        q, times = path.q, path.times
        try:
            result = world.check_path(np.asarray(q, dtype=float), times)
        except ValueError as exc:
            return Outcome("execution_failed", {"reason": str(exc)})
        details = {
            "check_status": result.status,
            "n_configurations": result.n_configurations,
            "n_exact": result.n_exact,
            "check_time_s": result.time_s,
        }
        if result.status in ("joint_limit", "check_error"):
            return Outcome("execution_failed", {"reason": result.message}, details=details)
        if result.first_contact is not None:
            return Outcome(
                "collision", result.first_contact.as_where(), result.min_distance, details
            )
        p_end = world.tool_positions(np.asarray(q, dtype=float)[-1:])[0]
        miss = float(np.linalg.norm(p_end - task.place))
        details["final_position"] = p_end.tolist()
        if plan.joint_path is None:
            details["joint_path_from_ik"] = True
        if miss > task.goal_tolerance:
            return Outcome("missed_goal", {"distance": miss}, result.min_distance, details)
        return Outcome("success", {}, result.min_distance, details)
