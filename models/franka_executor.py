"""An ``Executor`` for the Franka task that checks a plan instead of simulating it.

:class:`FrankaCheckExecutor` satisfies :class:`negfb_control.interfaces.Executor` by shape:
``execute(plan) -> Outcome``. It checks ``plan.joint_path`` ((n, 7) or (n, 9)) with the
collision world of the scene, the cube attached to the tool, and then whether the cube's
final position is within the scene's goal tolerance of the place pose. A plan with only a
Cartesian trajectory (as the ``sample`` generator gives: cube positions (n, 3), m) is first
turned into a joint path by IK with the grasp orientation, from the pick posture
(``ik_fallback``, on by default); points IK cannot reach make the outcome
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

from models.franka_demos import make_franka_world
from models.franka_task import franka_task
from models.franka_world import FrankaWorld, WorldConfig
from models.ik import solve_ik, solve_ik_path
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
    """

    scene: Scene
    world: FrankaWorld | None = None
    config: WorldConfig | None = None
    ik_fallback: bool = True

    def __post_init__(self) -> None:
        self.task = franka_task(self.scene)
        if self.world is None:
            cfg = self.config or WorldConfig(finger_opening=self.task.finger_opening, stop_at_first_contact=True)
            self.world = make_franka_world(self.scene, self.task, cfg)

    def execute(self, plan: Plan) -> Outcome:
        """Check ``plan.joint_path`` (and ``plan.times`` if given); see the module docstring."""
        world = self.world
        assert world is not None
        if plan.trajectory is None and plan.joint_path is None and plan.status != "ok":
            return Outcome("generator_failed", {"status": plan.status})  # the generator said why
        q = plan.joint_path
        times = plan.times
        if q is None and self.ik_fallback and plan.trajectory is not None:
            x = plan.trajectory.x
            if x.ndim != 2 or x.shape[1] != 3 or not np.all(np.isfinite(x)):
                return Outcome("execution_failed", {"reason": f"the trajectory must be finite (n, 3) positions, got {x.shape}"})
            ik = self._ik(x)
            if not ik.success:
                k = ik.failed_indices[0] if ik.failed_indices else (ik.discontinuities or [0])[0]
                return Outcome("execution_failed", {"reason": f"IK: {ik.status} ({ik.message})", "sample": int(k),
                                                    "point": x[k].tolist()}, details={"ik_status": ik.status})
            q = ik.q_path
            if times is None:
                times = plan.trajectory.t * self.task.duration
        if q is None:
            return Outcome("execution_failed", {"reason": "the plan has no joint path"})
        try:
            result = world.check_path(np.asarray(q, dtype=float), times)
        except ValueError as exc:
            return Outcome("execution_failed", {"reason": str(exc)})
        details = {
            "check_status": result.status, "n_configurations": result.n_configurations,
            "n_exact": result.n_exact, "check_time_s": result.time_s,
        }
        if result.status in ("joint_limit", "check_error"):
            return Outcome("execution_failed", {"reason": result.message}, details=details)
        if result.first_contact is not None:
            return Outcome("collision", result.first_contact.as_where(), result.min_distance, details)
        p_end = world.tool_positions(np.asarray(q, dtype=float)[-1:])[0]
        miss = float(np.linalg.norm(p_end - self.task.place))
        details["final_position"] = p_end.tolist()
        if plan.joint_path is None:
            details["joint_path_from_ik"] = True
        if miss > self.task.goal_tolerance:
            return Outcome("missed_goal", {"distance": miss}, result.min_distance, details)
        return Outcome("success", {}, result.min_distance, details)

    def _ik(self, x: np.ndarray):
        world = self.world
        assert world is not None
        if not hasattr(self, "_q_pick"):
            self._q_pick = solve_ik(world.model, self.task.pick, self.task.R_WT,
                                    finger_opening=self.task.finger_opening).q
        return solve_ik_path(world.model, x, self.task.R_WT, q_start=self._q_pick,
                             finger_opening=self.task.finger_opening)
