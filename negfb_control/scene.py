"""Scenes: start, goal, tolerance and obstacles, read from TOML (README, "File formats").

A scene is the task the robot is given. The learner never reads the obstacles: only the
checkers and executors do. Obstacles are axis-aligned shapes in the scene's own units:

- ``sphere``: ``center``, ``radius`` (a disk when ``dim`` = 2);
- ``box``: ``center``, ``size`` (full edge lengths);
- ``cylinder``: ``center``, ``radius`` and, when ``dim`` = 3, ``height`` (axis along z; in
  2-D a cylinder seen from above is a disk).

Extra tables (for instance ``[franka]`` for the pick-and-place task) are kept verbatim in
``Scene.extra`` for the packages that understand them.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.errors import InputError

__all__ = ["Obstacle", "Scene", "load_scene", "parse_scene", "SHAPES"]

SHAPES = ("sphere", "box", "cylinder")


@dataclass(frozen=True)
class Obstacle:
    """One obstacle of shape ``sphere``, ``box`` or ``cylinder``, in scene units.

    ``size`` is the full edge lengths of a box, ``radius`` that of a sphere or cylinder,
    ``height`` the full length of a 3-D cylinder along z.
    """

    shape: str
    center: NDArray[np.float64]
    radius: float | None = None
    size: NDArray[np.float64] | None = None
    height: float | None = None
    name: str = ""

    def distance(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signed distance from ``points`` (shape (n, d)) to the surface: negative inside.

        A closed form used by tests and by scene validation (checkers use FCL).
        """
        p = np.atleast_2d(np.asarray(points, dtype=float)) - self.center
        d = p.shape[1]
        if self.shape == "sphere" or (self.shape == "cylinder" and d == 2):
            return np.linalg.norm(p, axis=1) - float(self.radius)
        if self.shape == "box":
            return _box_sdf(p, np.asarray(self.size) / 2.0)
        # 3-D cylinder along z
        radial = np.linalg.norm(p[:, :2], axis=1) - float(self.radius)
        axial = np.abs(p[:, 2]) - float(self.height) / 2.0
        outside = np.hypot(np.maximum(radial, 0.0), np.maximum(axial, 0.0))
        inside = np.minimum(np.maximum(radial, axial), 0.0)
        return outside + inside


def _box_sdf(p: NDArray[np.float64], half: NDArray[np.float64]) -> NDArray[np.float64]:
    q = np.abs(p) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside


@dataclass(frozen=True)
class Scene:
    """A task: ``dim``-dimensional start and goal, goal tolerance, robot radius, obstacles."""

    name: str
    dim: int
    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    goal_tolerance: float
    robot_radius: float
    obstacles: tuple[Obstacle, ...]
    extra: dict[str, Any] = field(default_factory=dict)
    source: str = "<scene>"

    def clearance(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Closed-form distance from each point to the nearest obstacle surface (shape (n,))."""
        pts = np.atleast_2d(points)
        if not self.obstacles:
            return np.full(len(pts), np.inf)
        return np.min([o.distance(pts) for o in self.obstacles], axis=0)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a TOML scene; every problem is an ``InputError`` naming the field."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "no such scene file")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, None, f"not valid TOML ({exc})") from None
    return parse_scene(raw, source=str(path))


def _vector(raw: dict[str, Any], key: str, dim: int, source: str, where: str = "") -> NDArray:
    name = f"{where}{key}"
    if key not in raw:
        raise InputError(source, name, "missing")
    value = raw[key]
    if not isinstance(value, list) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    ):
        raise InputError(source, name, f"must be a list of {dim} numbers, got {value!r}")
    if len(value) != dim:
        raise InputError(source, name, f"must have {dim} entries (dim = {dim}), got {len(value)}")
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise InputError(source, name, "must be finite")
    return arr


def _positive(raw: dict[str, Any], key: str, source: str, where: str = "",
              default: float | None = None, allow_zero: bool = False) -> float:
    name = f"{where}{key}"
    if key not in raw:
        if default is not None:
            return default
        raise InputError(source, name, "missing")
    value = raw[key]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise InputError(source, name, f"must be a finite number, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise InputError(source, name, f"must be {'non-negative' if allow_zero else 'positive'}, got {value}")
    return float(value)


def parse_scene(raw: dict[str, Any], source: str = "<scene>") -> Scene:
    """Validate a scene already read from TOML (a dict)."""
    dim = raw.get("dim")
    if dim not in (2, 3) or isinstance(dim, bool):
        raise InputError(source, "dim", f"must be 2 or 3, got {dim!r}")
    name = raw.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise InputError(source, "name", "must be a string")
    start = _vector(raw, "start", dim, source)
    goal = _vector(raw, "goal", dim, source)
    tol = _positive(raw, "goal_tolerance", source)
    radius = _positive(raw, "robot_radius", source, default=0.0, allow_zero=True)
    obstacles_raw = raw.get("obstacles", [])
    if not isinstance(obstacles_raw, list):
        raise InputError(source, "obstacles", "must be an array of tables ([[obstacles]])")
    obstacles = []
    for i, o in enumerate(obstacles_raw):
        where = f"obstacles[{i}]."
        if not isinstance(o, dict):
            raise InputError(source, f"obstacles[{i}]", "must be a table")
        shape = o.get("shape")
        if shape not in SHAPES:
            raise InputError(source, f"{where}shape", f"unknown shape {shape!r}; expected one of {', '.join(SHAPES)}")
        center = _vector(o, "center", dim, source, where)
        oname = o.get("name", f"{shape}{i}")
        if not isinstance(oname, str):
            raise InputError(source, f"{where}name", "must be a string")
        if shape == "box":
            size = _vector(o, "size", dim, source, where)
            if np.any(size <= 0):
                raise InputError(source, f"{where}size", f"edge lengths must be positive, got {size.tolist()}")
            obstacles.append(Obstacle("box", center, size=size, name=oname))
        else:
            r = _positive(o, "radius", source, where)
            height = _positive(o, "height", source, where) if (shape == "cylinder" and dim == 3) else None
            obstacles.append(Obstacle(shape, center, radius=r, height=height, name=oname))
    extra = {k: v for k, v in raw.items() if k not in
             {"name", "dim", "start", "goal", "goal_tolerance", "robot_radius", "obstacles"}}
    scene = Scene(name, dim, start, goal, tol, radius, tuple(obstacles), extra, source)
    for key, point in (("start", start), ("goal", goal)):
        if obstacles:
            clearance = scene.clearance(point[None])[0]
            if clearance < radius:
                raise InputError(source, key, f"{point.tolist()} is inside an obstacle (clearance {clearance:.3g} < robot radius {radius:.3g})")
    return scene
