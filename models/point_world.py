"""The FCL collision world of a point robot: a disk (2-D) or a sphere (3-D) of radius r.

The robot swept along a path segment is exactly a capsule of radius r around the segment,
so the check covers the whole path, not only its samples: every segment [x_k, x_{k+1}]
becomes an ``fcl.Capsule`` and is tested against every obstacle, in order, so the first
contact found is the first along the path.

2-D scenes are embedded in the plane z = 0: a disk obstacle (``sphere`` or ``cylinder``) is
an ``fcl.Sphere`` centred in the plane and a box an ``fcl.Box`` 4 scene-extents tall; by
symmetry about z = 0 the closest points of a planar capsule and either shape lie in the
plane, so 3-D distances are the planar ones. (Tall cylinders and very tall boxes go
through FCL's GJK, which misreported distances by up to 0.02; the property tests found it.) Clearances are FCL's
unsigned distances (closed form for a capsule and a sphere), and where those find an
overlap, the signed (negative) depth from FCL's GJK/EPA.
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np
from numpy.typing import NDArray

from negfb_control.interfaces import Outcome
from negfb_control.scene import Obstacle, Scene

__all__ = ["PointWorld", "PathCheck"]

_TALL = 4.0  # prism height in scene extents: tall enough, yet GJK stays accurate (1e3 was not)


def _rotation_z_to(direction: NDArray[np.float64]) -> NDArray[np.float64]:
    """A rotation taking the local z axis onto the unit vector ``direction``."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, direction)
    c = float(np.dot(z, direction))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * (1.0 / (1.0 + c))


def _obstacle_object(obstacle: Obstacle, dim: int, extent: float) -> fcl.CollisionObject:
    centre = np.zeros(3)
    centre[:dim] = obstacle.center
    if obstacle.shape == "box":
        size = np.full(3, _TALL * extent)
        size[:dim] = obstacle.size
        geom = fcl.Box(*size)
    elif obstacle.shape == "sphere" or dim == 2:
        # a disk in 2-D is a sphere centred in the plane: its closest points to a planar
        # capsule lie in the plane, and FCL's sphere-capsule distance is closed-form
        # (a tall fcl.Cylinder went through GJK and was off by up to 0.02)
        geom = fcl.Sphere(obstacle.radius)
    else:
        geom = fcl.Cylinder(obstacle.radius, obstacle.height)
    return fcl.CollisionObject(geom, fcl.Transform(np.eye(3), centre))


@dataclass(frozen=True)
class PathCheck:
    """First contact along a path, and the smallest signed clearance (scene units)."""

    collided: bool
    obstacle: str | None
    sample: int | None
    t: float | None
    point: NDArray[np.float64] | None
    min_clearance: float


class PointWorld:
    """Obstacles of a ``Scene`` in FCL, checked against a disk or sphere robot."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.dim = scene.dim
        self.radius = max(scene.robot_radius, 1e-9)
        pts = [scene.start, scene.goal] + [o.center for o in scene.obstacles]
        extent = float(np.ptp(np.vstack(pts), axis=0).max()) or 1.0
        self._objects = [_obstacle_object(o, self.dim, extent) for o in scene.obstacles]
        self._names = [o.name for o in scene.obstacles]
        self._request = fcl.CollisionRequest(enable_contact=True)
        # FCL's unsigned sphere/capsule distance is closed form; its signed one goes through
        # GJK/EPA (off by up to 2.4e-5 where the property test looked). The signed query is
        # only needed for a depth, so it runs only when the unsigned one finds an overlap.
        self._dist_request = fcl.DistanceRequest()
        self._depth_request = fcl.DistanceRequest(enable_signed_distance=True)

    def _segment(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> fcl.CollisionObject:
        a3, b3 = np.zeros(3), np.zeros(3)
        a3[: self.dim], b3[: self.dim] = a, b
        axis = b3 - a3
        length = float(np.linalg.norm(axis))
        rotation = _rotation_z_to(axis / length) if length > 1e-12 else np.eye(3)
        return fcl.CollisionObject(fcl.Capsule(self.radius, max(length, 1e-9)),
                                   fcl.Transform(rotation, 0.5 * (a3 + b3)))

    def check_path(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> PathCheck:
        """Sweep the robot along the polyline ``x`` (n, dim) with phases ``t`` (n,)."""
        x = np.asarray(x, dtype=float)
        min_clearance = np.inf
        first: PathCheck | None = None
        for k in range(len(x) - 1 if len(x) > 1 else 1):
            seg = self._segment(x[k], x[min(k + 1, len(x) - 1)])
            for obj, name in zip(self._objects, self._names, strict=True):
                clearance = fcl.distance(seg, obj, self._dist_request, fcl.DistanceResult())
                if clearance <= 0.0:
                    clearance = min(fcl.distance(seg, obj, self._depth_request, fcl.DistanceResult()), 0.0)
                min_clearance = min(min_clearance, clearance)
                if first is None and clearance <= 0.0:
                    cres = fcl.CollisionResult()
                    fcl.collide(seg, obj, self._request, cres)
                    point = (np.asarray(cres.contacts[0].pos)[: self.dim] if cres.contacts
                             else 0.5 * (x[k] + x[min(k + 1, len(x) - 1)]))
                    first = PathCheck(True, name, k, float(t[k]), point, clearance)
        if first is not None:
            return PathCheck(True, first.obstacle, first.sample, first.t, first.point, float(min_clearance))
        return PathCheck(False, None, None, None, None, float(min_clearance))

    def outcome(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> Outcome:
        """Collision first, then the goal tolerance (DESIGN.md "Tasks")."""
        check = self.check_path(t, x)
        if check.collided:
            return Outcome("collision", {"obstacle": check.obstacle, "body": "robot", "sample": check.sample,
                                         "t": check.t, "point": check.point}, check.min_clearance)
        miss = float(np.linalg.norm(x[-1] - self.scene.goal))
        if miss > self.scene.goal_tolerance:
            return Outcome("missed_goal", {"distance": miss}, check.min_clearance)
        return Outcome("success", {}, check.min_clearance)
