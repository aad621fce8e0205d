"""The planar (point-robot) executor: the swept collision check of a disk or sphere robot.

For such a robot the check is the execution. Satisfies
``negfb_control.interfaces.Executor``.
"""

from __future__ import annotations

from models.point_world import PointWorld
from negfb_control.interfaces import Outcome, Plan
from negfb_control.scene import Scene

__all__ = ["PointCheckExecutor"]


class PointCheckExecutor:
    """Judges a plan's Cartesian path with the swept-disk check and the goal tolerance.

    The check is ``models.point_world``'s, closed form at any unit scale.
    """

    name = "check"

    def __init__(self, scene: Scene) -> None:
        self.world = PointWorld(scene)

    def execute(self, plan: Plan) -> Outcome:
        """The world's verdict on the plan's path; ``generator_failed`` without a finite path."""
        traj = plan.trajectory
        if traj is None or not plan.ok:
            return Outcome("generator_failed", {"status": plan.status})
        return self.world.outcome(traj.t, traj.x)
