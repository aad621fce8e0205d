"""The collision world of a point robot: a disk (2-D) or a sphere (3-D) of radius r.

The robot swept along a path segment is exactly a capsule of radius r around the segment,
so the check covers the whole path, not only its samples: every segment [x_k, x_{k+1}] is
tested against every obstacle, and the first segment that touches one is the first
contact along the path.

Distances are closed-form or exactly solved (``models.primitives``): the clearance of a
segment is the smallest signed distance of the robot to the obstacle along it (negative:
minus the depth of its deepest position), in the scene's own units. Nothing depends on an
absolute tolerance, so the check holds at any unit scale. (It used FCL before: its
tolerances are absolute, and in sub-millimetre scenes its signed capsule-sphere distance
threw C++ errors that aborted the process.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from models.primitives import capsule_distance, first_touch
from negfb_control.interfaces import Outcome
from negfb_control.scene import Scene

__all__ = ["PointWorld", "PathCheck"]


@dataclass(frozen=True)
class PathCheck:
    """First contact along a path, and the smallest signed clearance (scene units).

    ``sample`` is the index of the segment [x_k, x_{k+1}] where the robot first touches an
    obstacle, ``t`` its phase t_k, ``point`` the robot's centre (dim,) at the touch, and
    ``obstacle`` the obstacle it touches first along that segment.
    """

    collided: bool
    obstacle: str | None
    sample: int | None
    t: float | None
    point: NDArray[np.float64] | None
    min_clearance: float


class PointWorld:
    """Obstacles of a ``Scene``, checked against a disk or sphere robot."""

    def __init__(self, scene: Scene) -> None:
        scene.require_robot("point", "the swept-disk check")
        self.scene = scene
        self.dim = scene.dim
        self.radius = float(scene.robot_radius)

    def check_path(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> PathCheck:
        """Sweep the robot along a polyline.

        Parameters
        ----------
        t : ndarray, shape (n,)
            Phases of the samples.
        x : ndarray, shape (n, dim)
            Robot centre at each sample (scene units); a single sample is the robot at rest.

        Returns
        -------
        PathCheck
            The first contact (if any) and the smallest clearance over the whole path
            (``inf`` without obstacles).

        Raises
        ------
        ValueError
            If ``x`` is not (n >= 1, dim) or not finite.
        """
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.dim or len(x) == 0:
            raise ValueError(f"a path must have shape (n >= 1, {self.dim}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("a path must be finite (NaN or inf would compare as no contact)")
        a, b = (x[:-1], x[1:]) if len(x) > 1 else (x, x)
        obstacles = self.scene.obstacles
        if not obstacles:
            return PathCheck(False, None, None, None, None, float("inf"))
        clearance, where = np.array(
            [capsule_distance(o, a, b, self.radius) for o in obstacles]
        ).transpose(1, 0, 2)
        min_clearance = float(clearance.min())
        hits = clearance <= 0.0  # (obstacle, segment)
        if not hits.any():
            return PathCheck(False, None, None, None, None, min_clearance)
        k = int(np.argmax(hits.any(axis=0)))
        touched = np.flatnonzero(hits[:, k])
        s_in = np.array(
            [
                first_touch(obstacles[j], a[k], b[k], self.radius, where[j, k : k + 1])[0]
                for j in touched
            ]
        )
        first = int(np.argmin(s_in))  # ties: the first in scene order
        point = a[k] + s_in[first] * (b[k] - a[k])
        return PathCheck(True, obstacles[touched[first]].name, k, float(t[k]), point, min_clearance)

    def outcome(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> Outcome:
        """Collision first, then the goal tolerance."""
        check = self.check_path(t, x)
        if check.collided:
            return Outcome(
                "collision",
                {
                    "obstacle": check.obstacle,
                    "body": "robot",
                    "sample": check.sample,
                    "t": check.t,
                    "point": check.point,
                },
                check.min_clearance,
            )
        miss = float(np.linalg.norm(x[-1] - self.scene.goal))
        if miss > self.scene.goal_tolerance:
            return Outcome("missed_goal", {"distance": miss}, check.min_clearance)
        return Outcome("success", {}, check.min_clearance)
