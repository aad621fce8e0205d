"""From a plan of the Franka task to a joint path: the one step both executors share.

A plan that carries a joint path is taken as it is. A plan with only a Cartesian
trajectory (cube positions (n, 3), m, as the ``sample`` generator gives) is turned into a
joint path by IK with the grasp orientation ``R_WT``, starting from the pick configuration
(the IK of the pick pose, solved once when the :class:`JointPlanner` is made), and timed
by the trajectory's phase times the task's duration (s) unless the plan has times.

The FCL check (:class:`models.franka.executor.FrankaCheckExecutor`) and the Drake
simulation (``sims.drake_executor``) both call :meth:`JointPlanner.joint_path`, so a
Cartesian plan gives the same joint path in both.

Public API: :class:`JointPlanner`, :class:`JointPath`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from models.franka.ik import IKResult, solve_ik, solve_ik_path
from models.franka.task import FrankaTask
from negfb_control.interfaces import Plan

__all__ = ["JointPlanner", "JointPath"]


@dataclass(frozen=True)
class JointPath:
    """A plan's joint path, or why it has none.

    ``q`` is (n, 7) or (n, 9) (rad; fingers in m) and ``times`` (n,) in s, or ``None`` if
    the plan came with a joint path and no times. On failure both are ``None`` and
    ``failure`` is the ``Outcome.where`` of the ``"execution_failed"`` outcome:
    ``{"reason"}``, and for points IK cannot reach also ``{"sample", "point"}`` (the first
    such point, m). ``ik_status`` is the IK's status when IK was solved, else ``None``.
    """

    q: NDArray[np.float64] | None
    times: NDArray[np.float64] | None
    failure: dict[str, Any] | None = None
    ik_status: str | None = None

    @property
    def ok(self) -> bool:
        """Whether the plan has a joint path (no ``failure``)."""
        return self.failure is None


class JointPlanner:
    """Turn plans of ``task`` into joint paths of ``model`` (see the module docstring).

    Parameters
    ----------
    task
        The Franka task (pick pose, grasp orientation, finger opening, duration).
    model
        The Panda's Pinocchio model.
    """

    def __init__(self, task: FrankaTask, model: pin.Model) -> None:
        self.task, self.model = task, model
        self.pick: IKResult = solve_ik(
            model, task.pick, task.R_WT, finger_opening=task.finger_opening
        )

    @property
    def q_pick(self) -> NDArray[np.float64]:
        """The pick configuration (7,), rad: where the IK of a Cartesian plan starts."""
        return self.pick.q

    def joint_path(self, plan: Plan, duration: float | None = None) -> JointPath:
        """The joint path of ``plan``, by IK from the pick configuration if it has none.

        Parameters
        ----------
        plan
            A plan with a joint path, or with a Cartesian trajectory of cube positions
            (n, 3), m.
        duration
            Seconds the trajectory's phase [0, 1] spans when IK times it (default the
            task's ``duration``).

        Returns
        -------
        JointPath
            ``q`` (n, 7 or 9) and ``times`` (n,) s, or the failure.
        """
        if plan.joint_path is not None:
            return JointPath(plan.joint_path, plan.times)
        if plan.trajectory is None:
            return JointPath(None, None, {"reason": "the plan has no joint path"})
        x = plan.trajectory.x
        if x.ndim != 2 or x.shape[1] != 3 or not np.all(np.isfinite(x)):
            return JointPath(
                None,
                None,
                {"reason": f"the trajectory must be finite (n, 3) positions, got {x.shape}"},
            )
        task = self.task
        ik = solve_ik_path(
            self.model, x, task.R_WT, q_start=self.q_pick, finger_opening=task.finger_opening
        )
        if not ik.success:
            k = ik.failed_indices[0] if ik.failed_indices else (ik.discontinuities or [0])[0]
            failure = {
                "reason": f"IK: {ik.status} ({ik.message})",
                "sample": int(k),
                "point": x[k].tolist(),
            }
            return JointPath(None, None, failure, ik.status)
        times = plan.times
        if times is None:
            times = plan.trajectory.t * (task.duration if duration is None else duration)
        return JointPath(ik.q_path, times, None, ik.status)
