"""The ``franka_pick_place`` task: the scene's ``[franka]`` table, validated.

The scene (``models/scenes/franka_pick_place.toml``) uses the common format
(:mod:`negfb_control.scene`): ``start`` and ``goal`` are the cube centre -- which is the
tool point between the fingers -- at the pick and place poses, ``goal_tolerance`` applies to
the cube's final position, the box and the table are ``[[obstacles]]``. The ``[franka]``
table adds what only the robot needs:

- ``cube_size`` (m), ``finger_opening`` (m, each finger when holding the cube),
- ``grasp_rpy`` (rad): the tool orientation ``R_WT`` kept along the whole motion,
- ``table_height`` (m), ``lift_height`` (m), ``duration`` (s), ``n_samples``,
- ``[franka.behaviours]``: for each behaviour (``left``, ``right``, ``over``) a list of
  via points (m) the cube passes through.

The obstacles' names must be non-empty and unique: the collision world and the Drake
simulation name a body after each.

Public API: :data:`FRANKA_SCENE` (the bundled file), :class:`FrankaTask`,
:func:`franka_task` (from a ``Scene``), :func:`load_franka_task` (scene and task from a file),
:func:`check_reachable` (the start and goal within the arm's reach, by inverse kinematics).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from negfb_control.errors import InputError
from negfb_control.scene import Scene, load_scene

__all__ = ["FRANKA_SCENE", "FrankaTask", "franka_task", "load_franka_task", "check_reachable"]

FRANKA_SCENE = Path(__file__).resolve().parents[1] / "scenes" / "franka_pick_place.toml"


@dataclass(frozen=True)
class FrankaTask:
    """The robot side of the pick-and-place scene (all lengths in m)."""

    pick: NDArray[np.float64]  # (3,) cube centre at pick = scene.start
    place: NDArray[np.float64]  # (3,) cube centre at place = scene.goal
    goal_tolerance: float
    cube_size: float
    finger_opening: float
    R_WT: NDArray[np.float64]  # (3, 3) grasp orientation
    table_height: float
    lift_height: float
    duration: float
    n_samples: int
    behaviours: dict[str, NDArray[np.float64]]  # name -> via points (k, 3)

    @property
    def cube_extent(self) -> NDArray[np.float64]:
        """Edge lengths of the cube, shape (3,), in m (all ``cube_size``)."""
        return np.full(3, self.cube_size)


def _number(
    raw: dict[str, Any], key: str, source: str, positive: bool = True, default: float | None = None
) -> float:
    name = f"franka.{key}"
    if key not in raw:
        if default is None:
            raise InputError(source, name, "missing")
        return default
    v = raw[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(source, name, f"must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise InputError(source, name, f"must be positive, got {v}")
    return float(v)


def _points(value: Any, source: str, name: str) -> NDArray[np.float64]:
    ok = (
        isinstance(value, list)
        and len(value) > 0
        and all(
            isinstance(p, list)
            and len(p) == 3
            and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                for c in p
            )
            for p in value
        )
    )
    if not ok:
        raise InputError(
            source, name, f"must be a non-empty list of [x, y, z] points, got {value!r}"
        )
    return np.asarray(value, dtype=float)


def franka_task(scene: Scene) -> FrankaTask:
    """Validate the ``[franka]`` table of a 3-D scene; every problem is an ``InputError``."""
    src = scene.source
    if scene.dim != 3:
        raise InputError(src, "dim", f"the Franka task needs dim = 3, got {scene.dim}")
    raw = scene.extra.get("franka")
    if not isinstance(raw, dict):
        raise InputError(src, "franka", "missing [franka] table")
    seen: dict[str, int] = {}
    for i, o in enumerate(scene.obstacles):
        if not o.name.strip():
            raise InputError(
                src,
                f"obstacles[{i}].name",
                f"must not be empty, got {o.name!r}: the Franka's collision "
                "world and simulation name a body after each obstacle",
            )
        if o.name in seen:
            raise InputError(
                src,
                f"obstacles[{i}].name",
                f"{o.name!r} is also obstacles[{seen[o.name]}]'s name: the "
                "Franka's obstacles need unique names (the simulation's bodies)",
            )
        seen[o.name] = i
    rpy = raw.get("grasp_rpy")
    if not (
        isinstance(rpy, list)
        and len(rpy) == 3
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in rpy)
    ):
        raise InputError(
            src, "franka.grasp_rpy", f"must be [roll, pitch, yaw] in radians, got {rpy!r}"
        )
    cube = _number(raw, "cube_size", src)
    opening = _number(raw, "finger_opening", src, default=cube / 2)
    if not 0 <= opening <= 0.04:
        raise InputError(
            src,
            "franka.finger_opening",
            f"must be in [0, 0.04] m (the Panda's finger travel), got {opening}",
        )
    n_samples = raw.get("n_samples", 100)
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 10:
        raise InputError(src, "franka.n_samples", f"must be an integer >= 10, got {n_samples!r}")
    beh_raw = raw.get("behaviours", {})
    if not isinstance(beh_raw, dict) or not beh_raw:
        raise InputError(
            src, "franka.behaviours", "must be a table of behaviour = [[x, y, z], ...]"
        )
    behaviours = {str(k): _points(v, src, f"franka.behaviours.{k}") for k, v in beh_raw.items()}
    return FrankaTask(
        pick=scene.start.copy(),
        place=scene.goal.copy(),
        goal_tolerance=scene.goal_tolerance,
        cube_size=cube,
        finger_opening=opening,
        R_WT=pin.rpy.rpyToMatrix(*map(float, rpy)),
        table_height=_number(raw, "table_height", src, positive=False, default=0.0),
        lift_height=_number(raw, "lift_height", src, default=0.06),
        duration=_number(raw, "duration", src, default=5.0),
        n_samples=n_samples,
        behaviours=behaviours,
    )


@functools.lru_cache(maxsize=1)
def _panda_model() -> pin.Model:
    from models.franka.robot import load_panda

    return load_panda()[0]


def check_reachable(scene: Scene, task: FrankaTask, model: pin.Model | None = None) -> None:
    """Refuse a start (pick) or goal (place) the Panda cannot reach with the grasp orientation.

    One inverse-kinematics solve each (``models.franka.ik.solve_ik``, a few ms after the model is
    loaded once), so that an unreachable goal is named before anything is written, not as
    every demonstration or plan failing. ``model`` is the Panda's, if the caller has it
    loaded (else loaded here, once per process).

    Raises
    ------
    InputError
        Naming the scene file and ``start`` or ``goal``.
    """
    from models.franka.ik import solve_ik

    model = model if model is not None else _panda_model()
    for key, point in (("start", task.pick), ("goal", task.place)):
        result = solve_ik(model, point, task.R_WT, finger_opening=task.finger_opening)
        if not result.success:
            raise InputError(
                scene.source,
                key,
                f"{point.tolist()} is out of the Franka's reach with the grasp "
                f"orientation franka.grasp_rpy (inverse kinematics: {result.status}, "
                f"{result.position_error:.3g} m off)",
            )


def load_franka_task(path: str | Path = FRANKA_SCENE) -> tuple[Scene, FrankaTask]:
    """Read a Franka scene file (default: the bundled ``franka_pick_place.toml``)."""
    scene = load_scene(path)
    return scene, franka_task(scene)
