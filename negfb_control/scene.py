"""Scenes: start, goal, tolerance and obstacles, read from TOML (README, "File formats").

A scene is the task the robot is given. The learner never reads the obstacles: only the
checkers and executors do. Obstacles are axis-aligned shapes in the scene's own units:

- ``sphere``: ``center``, ``radius`` (a disk when ``dim`` = 2);
- ``box``: ``center``, ``size`` (full edge lengths);
- ``cylinder``: ``center``, ``radius`` and, when ``dim`` = 3, ``height`` (axis along z; in
  2-D a cylinder seen from above is a disk).

Four more tables are kept in ``Scene.extra`` for the code that reads them: ``[franka]``
(the pick-and-place robot, ``models.franka.task``), ``[demos]`` (the routes of the bundled
planar demonstration generator, ``models.planar_demos``), ``[generated]`` (where a
generated scene came from, ``models.scene_family``) and ``[policy]``
(``negfb_control.policies.PolicyConfig`` settings).

An optional top-level ``units`` names the scene's length unit, for people: plots label
their axes with it (``x (cm)``) and reports state it. It is one of :data:`UNITS`
(``"m"``, ``"cm"``, ``"mm"``, ``"um"``, ``"km"``, ``"in"``, ``"ft"`` or ``"scene units"``);
nothing converts by it, the numbers stay as written. Unset, :attr:`Scene.units` is ``"m"``
for a scene with a ``[franka]`` table (the robot's frame is in metres) and ``"scene
units"`` otherwise. A given ``units`` is kept in ``Scene.extra["units"]``, so a scene
without it hashes as before (``negfb_control.identity``) and one with it as other data.

A scene is read strictly, because a typo must not run another task: a key the format does
not know is refused at every level, naming the dotted field and the closest known key; a
value must have its type (a bool is not a number, nor a float an integer), be finite and
at most ``MAX_MAGNITUDE`` in size; lengths and radii are positive, vectors have ``dim``
entries, strings hold at most ``MAX_STRING`` printable characters, arrays at most
``MAX_ITEMS`` entries (``MAX_OBSTACLES`` obstacles), a file at most ``MAX_FILE_BYTES``.
The ``[policy]`` table's keys are ``PolicyConfig``'s fields, which this module does not
import (that would load scikit-learn wherever a scene is read): the command line checks
them with :func:`check_settings` when it loads a scene
(``negfb.wiring.scene_policy_config``). Ranges only the reading code knows
(the Panda's finger travel) are checked by that code.

The checks are a small table of checkers written here rather than a validation library:
none is installed, pydantic would be a dependency for some thirty keys, and its messages
(nested locations, type names) would have to be rewritten into the one-line
``InputError`` (file, dotted field, problem) anyway.
"""

from __future__ import annotations

import difflib
import json
import math
import re
import reprlib
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet
from negfb_control.errors import InputError

__all__ = [
    "Obstacle",
    "Scene",
    "ROBOT_KINDS",
    "load_scene",
    "UNITS",
    "DEFAULT_UNITS",
    "parse_scene",
    "check_settings",
    "check_units",
    "UNIT_TOLERANCE",
    "SHAPES",
    "MAX_FILE_BYTES",
    "MAX_OBSTACLES",
    "MAX_ITEMS",
    "MAX_STRING",
    "MAX_MAGNITUDE",
    "MAX_ROUTES",
]

SHAPES = ("sphere", "box", "cylinder")

#: a scene file's largest size: a hand-written scene is a few kB, 256 obstacles about 30 kB
MAX_FILE_BYTES = 1_000_000
#: most obstacles in a scene; each one is checked against every path segment of every cycle
MAX_OBSTACLES = 256
#: most entries of any other array (stages, gaps, via points, behaviours)
MAX_ITEMS = 256
#: longest string (names, labels)
MAX_STRING = 256
#: largest magnitude of any number; squared distances of such numbers stay finite and exact enough
MAX_MAGNITUDE = 1e12
#: the length units a scene's optional ``units`` key may name (a label for people; nothing converts by it)
UNITS = ("m", "cm", "mm", "um", "km", "in", "ft", "scene units")
#: what axes and reports say when a scene names no unit (and has no ``[franka]`` table, which is in metres)
DEFAULT_UNITS = "scene units"
#: The robots a scene can be for (:attr:`Scene.robot`): a disk or sphere, or the Franka Panda.
ROBOT_KINDS = ("point", "franka")
#: most routes of the ``[demos]`` generator (the product of each stage's gaps); 20 in planar_slalom
MAX_ROUTES = 1000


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
        if self.shape == "box":
            return _box_sdf(p, np.asarray(self.size) / 2.0)
        assert self.radius is not None, "a sphere or cylinder has a radius"
        if self.shape == "sphere" or (self.shape == "cylinder" and d == 2):
            return np.linalg.norm(p, axis=1) - float(self.radius)
        # 3-D cylinder along z
        assert self.height is not None, "a 3-D cylinder has a height"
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

    @property
    def robot(self) -> str:
        """The robot kind, one of :data:`ROBOT_KINDS`: ``"franka"`` with a ``[franka]`` table, else ``"point"``.

        The one place that reads it from the scene's tables. The robot kinds of
        ``negfb.robots`` claim a scene by it (``RobotKind.claims``); no other module
        compares it with a kind's name.
        """
        return "franka" if "franka" in self.extra else "point"

    def require_robot(self, robot: str, what: str) -> None:
        """Refuse (``InputError`` naming the scene's file) ``what`` unless the scene is of ``robot``.

        A guard for code built for one robot kind (a point robot's Cartesian problem, its
        swept-disk check), so that a Franka scene handed to it is refused, not planned as a
        point robot's; choosing by kind is ``negfb.robots``' job.
        """
        if robot not in ROBOT_KINDS:
            raise ValueError(f"robot must be one of {', '.join(ROBOT_KINDS)}, got {robot!r}")
        if self.robot != robot:
            raise InputError(
                self.source,
                None,
                f"{what} is for the {robot} robot, and this scene is of the {self.robot} robot "
                "(negfb.robots.kind_of(scene) gives its robot's problems and check)",
            )

    @property
    def units(self) -> str:
        """The scene's length unit for labels: its ``units`` key, else ``"m"`` with a ``[franka]`` table, else :data:`DEFAULT_UNITS`.

        A ``[franka]`` table's lengths are metres (the arm's models are); the robot kinds
        (``negfb.robots``) state the same default as their ``units``, and a test holds the
        two together.
        """
        return str(self.extra.get("units", "m" if "franka" in self.extra else DEFAULT_UNITS))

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
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise InputError(
                path, None, f"is {size} bytes; a scene file is at most {MAX_FILE_BYTES}"
            )
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(path, None, f"cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise InputError(path, None, f"not valid TOML ({exc})") from None
    try:
        raw = tomllib.loads(text)
    except (
        ValueError
    ) as exc:  # a TOMLDecodeError, or an integer of more digits than Python converts
        raise InputError(path, None, f"not valid TOML ({exc})") from None
    except RecursionError:
        raise InputError(
            path, None, "not a usable TOML file: arrays or tables nested too deep"
        ) from None
    return parse_scene(raw, source=str(path))


# --------------------------------------------------------------------------- checkers
#
# A checker takes (value, field, source), raises an InputError naming the source and the
# dotted field, and returns the value as the program uses it.

_Checker = Callable[[Any, str, str], Any]

_SHOW = reprlib.Repr()
_SHOW.maxlevel, _SHOW.maxstring, _SHOW.maxother, _SHOW.maxlong = 3, 40, 40, 40
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]{1,40}")


def _show(value: Any) -> str:
    """``value`` for a message: one line, bounded in length and depth, whatever the input."""
    return _SHOW.repr(value)


def _field(where: str, key: str) -> str:
    """The dotted field of ``key`` in the table at ``where``; a key that is not bare is quoted as TOML would."""
    name = (
        key if _BARE_KEY.fullmatch(key) else json.dumps(key if len(key) <= 40 else key[:40] + "...")
    )
    return f"{where}.{name}" if where else name


def _unknown(source: str, where: str, key: str, known: Iterable[str]) -> InputError:
    """The error of a key the table does not have, suggesting the closest known one."""
    known = sorted(known)
    close = difflib.get_close_matches(key, known, n=1)
    hint = f"did you mean {close[0]}?" if close else f"expected one of {', '.join(known)}"
    return InputError(source, _field(where, key), f"unknown key; {hint}")


def _number(minimum: float | None = None, positive: bool = False) -> _Checker:
    """A finite number (an integer is one too, a bool is not), at least ``minimum``, or > 0."""

    def check(value: Any, where: str, source: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(source, where, f"must be a number, got {_show(value)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(source, where, f"must be finite, got {value}")
        if abs(value) > MAX_MAGNITUDE:
            raise InputError(
                source, where, f"must be at most {MAX_MAGNITUDE:g} in magnitude, got {_show(value)}"
            )
        if positive and value <= 0:
            raise InputError(source, where, f"must be positive, got {value}")
        if minimum is not None and value < minimum:
            raise InputError(
                source,
                where,
                f"must be {'non-negative' if minimum == 0 else f'at least {minimum}'}, got {value}",
            )
        return float(value)

    return check


def _integer(minimum: int | None = None, maximum: int | None = None) -> _Checker:
    """An integer (not a bool, nor a float), in [``minimum``, ``maximum``]."""

    def check(value: Any, where: str, source: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(source, where, f"must be an integer, got {_show(value)}")
        if abs(value) > MAX_MAGNITUDE:
            raise InputError(
                source, where, f"must be at most {MAX_MAGNITUDE:g} in magnitude, got {_show(value)}"
            )
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            raise InputError(source, where, f"must be in [{minimum}, {maximum}], got {value}")
        return value

    return check


def _string(value: Any, where: str, source: str) -> str:
    """Printable text of at most ``MAX_STRING`` characters."""
    if not isinstance(value, str):
        raise InputError(source, where, f"must be a string, got {_show(value)}")
    if len(value) > MAX_STRING:
        raise InputError(
            source, where, f"must be at most {MAX_STRING} characters, got {len(value)}"
        )
    if not value.isprintable():
        raise InputError(source, where, f"must be printable text, got {_show(value)}")
    return value


def _scalar(value: Any, where: str, source: str) -> Any:
    """A setting's value: a bool, a number or a string (what a setting's reader checks further)."""
    if isinstance(value, str):
        return _string(value, where, source)
    if not isinstance(value, (bool, int, float)):
        raise InputError(source, where, f"must be a number or a string, got {_show(value)}")
    return value


def _array(item: _Checker, min_items: int = 0, max_items: int = MAX_ITEMS) -> _Checker:
    """An array of ``min_items`` to ``max_items`` entries, each checked by ``item``."""

    def check(value: Any, where: str, source: str) -> list[Any]:
        if not isinstance(value, list):
            raise InputError(source, where, f"must be an array, got {_show(value)}")
        if not min_items <= len(value) <= max_items:
            raise InputError(
                source, where, f"must have {min_items} to {max_items} entries, got {len(value)}"
            )
        return [item(v, f"{where}[{i}]", source) for i, v in enumerate(value)]

    return check


def _vector(length: int, positive: bool = False, why: str = "") -> _Checker:
    """``length`` numbers (positive ones if ``positive``), as a float array."""
    number = _number(positive=positive)

    def check(value: Any, where: str, source: str) -> NDArray[np.float64]:
        if not isinstance(value, list):
            raise InputError(
                source, where, f"must be a list of {length} numbers, got {_show(value)}"
            )
        if len(value) != length:
            raise InputError(source, where, f"must have {length} entries{why}, got {len(value)}")
        return np.array([number(v, f"{where}[{i}]", source) for i, v in enumerate(value)])

    return check


def _table(
    keys: Mapping[str, _Checker],
    required: Iterable[str] = (),
    values: _Checker | None = None,
    then: Callable[[dict[str, Any], str, str], None] | None = None,
) -> _Checker:
    """A table of ``keys`` (any other key refused), ``required`` ones present.

    ``values`` checks the entries of a table whose keys are names chosen by the user (at
    most ``MAX_ITEMS``); ``then`` checks what involves several keys.
    """

    def check(value: Any, where: str, source: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise InputError(source, where, f"must be a table, got {_show(value)}")
        if values is not None and len(value) > MAX_ITEMS:
            raise InputError(
                source, where, f"must have at most {MAX_ITEMS} entries, got {len(value)}"
            )
        out = {}
        for key, v in value.items():
            if key in keys:
                out[key] = keys[key](v, _field(where, key), source)
            elif values is not None:
                out[key] = values(v, _field(where, key), source)
            else:
                raise _unknown(source, where, key, keys)
        for key in required:
            if key not in value:
                raise InputError(source, _field(where, key), "missing")
        if then is not None:
            then(out, where, source)
        return out

    return check


def check_settings(
    table: Any, kinds: Mapping[str, type], where: str, source: str
) -> dict[str, Any]:
    """Check a table of settings against the types of its known keys; return it converted.

    For tables whose keys another module defines (``[policy]``: ``PolicyConfig``'s fields).

    Parameters
    ----------
    table
        The table as read (``Scene.extra[where]``).
    kinds
        Each known key's type: ``int``, ``float`` (an integer is accepted and converted) or ``str``.
    where, source
        The table's dotted field and the file, for the messages.

    Returns
    -------
    dict
        The settings, floats as floats.

    Raises
    ------
    InputError
        On an unknown key (with the closest known one), or a value of another type.
    """
    checkers = {int: _integer(), float: _number(), str: _string}
    return _table({key: checkers[kind] for key, kind in kinds.items()})(table, where, source)


# --------------------------------------------------------------------------- the format


def _labels_name_gaps(stage: dict[str, Any], where: str, source: str) -> None:
    if "labels" in stage and len(stage["labels"]) != len(stage["gaps"]):
        raise InputError(
            source,
            f"{where}.labels",
            f"must name each of the {len(stage['gaps'])} gaps, got {len(stage['labels'])} labels",
        )


def _few_routes(demos: dict[str, Any], where: str, source: str) -> None:
    n = math.prod(len(stage["gaps"]) for stage in demos.get("stages", []))
    if n > MAX_ROUTES:
        raise InputError(
            source,
            f"{where}.stages",
            f"gives {n} routes (the product of the stages' gaps); at most {MAX_ROUTES}",
        )


_STAGE = _table(
    {
        "x": _number(),
        "gaps": _array(_number(), min_items=1),
        "labels": _array(_string, min_items=1),
        "hold": _number(minimum=0),
        "jitter": _number(minimum=0),
    },
    required=("x", "gaps", "labels"),
    then=_labels_name_gaps,
)

#: the tables besides the obstacles, each with its checker
_EXTRA_TABLES: dict[str, _Checker] = {
    "franka": _table(
        {
            "cube_size": _number(positive=True),
            "grasp_rpy": _vector(3),
            "finger_opening": _number(minimum=0),
            "table_height": _number(),
            "lift_height": _number(positive=True),
            "duration": _number(positive=True),
            "n_samples": _integer(1, 10_000),
            "behaviours": _table({}, values=_array(_vector(3), min_items=1)),
        }
    ),
    "demos": _table(
        {"deviation": _number(minimum=0), "noise": _number(minimum=0), "stages": _array(_STAGE)},
        then=_few_routes,
    ),
    "generated": _table(
        {
            "kind": _string,
            "seed": _integer(),
            "unit": _number(positive=True),
            "behaviours": _array(_string),
        }
    ),
    "policy": _table({}, values=_scalar),
}
_TOP_KEYS = (
    "name",
    "dim",
    "units",
    "start",
    "goal",
    "goal_tolerance",
    "robot_radius",
    "obstacles",
    *_EXTRA_TABLES,
)
_OBSTACLE_KEYS = ("name", "shape", "center", "radius", "size", "height")


def _units(value: Any, where: str, source: str) -> str:
    """One of :data:`UNITS`, spelt exactly (a label, so ``"M"`` or ``"metres"`` is refused rather than guessed)."""
    if not isinstance(value, str) or value not in UNITS:
        choices = ", ".join(f'"{u}"' for u in UNITS)
        raise InputError(source, where, f"must be one of {choices}, got {_show(value)}")
    return value


def _shape_keys(shape: str, dim: int) -> tuple[str, ...]:
    """The keys of an obstacle of ``shape`` in ``dim`` dimensions."""
    sizes = {
        "sphere": ("radius",),
        "box": ("size",),
        "cylinder": ("radius", "height") if dim == 3 else ("radius",),
    }
    return ("name", "shape", "center", *sizes[shape])


def _required(raw: dict[str, Any], key: str, check: _Checker, where: str, source: str) -> Any:
    if key not in raw:
        raise InputError(source, _field(where, key), "missing")
    return check(raw[key], _field(where, key), source)


def _obstacle(raw: Any, i: int, dim: int, source: str) -> Obstacle:
    where = f"obstacles[{i}]"
    if not isinstance(raw, dict):
        raise InputError(source, where, "must be a table")
    shape = raw.get("shape")
    if shape not in SHAPES:
        raise InputError(
            source,
            f"{where}.shape",
            f"unknown shape {_show(shape)}; expected one of {', '.join(SHAPES)}",
        )
    keys = _shape_keys(shape, dim)
    for key in raw:
        if key in _OBSTACLE_KEYS and key not in keys:
            raise InputError(
                source,
                _field(where, key),
                f"a {dim}-D {shape} has no {key}; its keys are {', '.join(keys)}",
            )
        if key not in keys:
            raise _unknown(source, where, key, keys)
    center = _required(raw, "center", _vector(dim, why=f" (dim = {dim})"), where, source)
    name = _string(raw["name"], f"{where}.name", source) if "name" in raw else f"{shape}{i}"
    if shape == "box":
        size = _required(
            raw, "size", _vector(dim, positive=True, why=f" (dim = {dim})"), where, source
        )
        return Obstacle("box", center, size=size, name=name)
    radius = _required(raw, "radius", _number(positive=True), where, source)
    height = (
        _required(raw, "height", _number(positive=True), where, source)
        if "height" in keys
        else None
    )
    return Obstacle(shape, center, radius=radius, height=height, name=name)


def parse_scene(raw: dict[str, Any], source: str = "<scene>") -> Scene:
    """Validate a scene already read from TOML (a dict); every problem is an ``InputError``."""
    if not isinstance(raw, dict):
        raise InputError(source, None, f"must be a table, got {_show(raw)}")
    for key in raw:
        if key not in _TOP_KEYS:
            raise _unknown(source, "", key, _TOP_KEYS)
    dim = raw.get("dim")
    if isinstance(dim, bool) or not isinstance(dim, int) or dim not in (2, 3):
        raise InputError(source, "dim", f"must be 2 or 3 (an integer), got {_show(dim)}")
    name = _string(raw["name"], "name", source) if "name" in raw else Path(source).stem
    vector = _vector(dim, why=f" (dim = {dim})")
    start = _required(raw, "start", vector, "", source)
    goal = _required(raw, "goal", vector, "", source)
    tol = _required(raw, "goal_tolerance", _number(positive=True), "", source)
    radius = (
        _number(minimum=0)(raw["robot_radius"], "robot_radius", source)
        if "robot_radius" in raw
        else 0.0
    )
    obstacles_raw = raw.get("obstacles", [])
    if not isinstance(obstacles_raw, list):
        raise InputError(source, "obstacles", "must be an array of tables ([[obstacles]])")
    if len(obstacles_raw) > MAX_OBSTACLES:
        raise InputError(
            source, "obstacles", f"at most {MAX_OBSTACLES} obstacles, got {len(obstacles_raw)}"
        )
    obstacles = tuple(_obstacle(o, i, dim, source) for i, o in enumerate(obstacles_raw))
    for key, check in _EXTRA_TABLES.items():
        if key in raw:
            check(raw[key], key, source)
    extra = {
        k: v for k, v in raw.items() if k in _EXTRA_TABLES
    }  # as read: the readers take them from here
    if "units" in raw:
        extra["units"] = _units(raw["units"], "units", source)
    scene = Scene(name, dim, start, goal, tol, radius, obstacles, extra, source)
    for key, point in (("start", start), ("goal", goal)):
        if obstacles:
            clearance = scene.clearance(point[None])[0]
            if clearance < radius:
                raise InputError(
                    source,
                    key,
                    f"{point.tolist()} is inside an obstacle (clearance {clearance:.3g} < robot radius {radius:.3g})",
                )
    return scene


#: How far (a fraction of the scene's start-to-goal distance) a demonstration may start from
#: the scene's start or end from its goal (:func:`check_units`).
UNIT_TOLERANCE = 0.25
#: Unit factors :func:`check_units` names: powers of ten, and inches against (centi/milli)metres.
_UNIT_FACTORS = (
    *(10.0**k for k in range(-9, 10)),
    2.54,
    1 / 2.54,
    25.4,
    1 / 25.4,
    0.0254,
    1 / 0.0254,
)


def _scene_length(scene: Scene) -> float:
    """The scene's scale: its start-to-goal distance, else the diagonal of its start, goal and obstacles."""
    length = float(np.linalg.norm(np.asarray(scene.goal, float) - np.asarray(scene.start, float)))
    if length > 0:
        return length
    points = np.vstack([scene.start, scene.goal, *[o.center for o in scene.obstacles]])
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def check_units(scene: Scene, demos: DemoSet) -> None:
    """Refuse demonstrations that do not start at the scene's start and end at its goal.

    Demonstrations in metres against a scene in centimetres would learn a policy a hundred
    times too small, and every path would fail with no word of why. A demonstration whose
    first sample is farther than ``UNIT_TOLERANCE`` (a quarter) of the scene's start-to-goal
    distance ``L`` from the scene's start, or whose last sample is as far from its goal, is
    refused, naming the file, the distance and the unit factor the ratio of the scene's span
    to the demonstrations' suggests.

    Why a quarter: demonstrations in a unit ``c`` times the scene's start at ``c s`` and end
    at ``c g``, so one of their ends misses by ``|1 - c| max(|s|, |g|) >= |1 - c| L / 2``:
    more than ``L / 4`` for every ``c < 0.5`` or ``c > 1.5``, so every power of ten and the
    inch (2.54) is caught, wherever the scene's origin is. The bundled tasks and the
    generated scene families (``models.scene_family``, in units from micrometres to
    kilometres) miss by at most 1 % of ``L`` (the Franka's demonstrated tool path against
    the cube's pose), 25 times below it; a start a quarter of the way along is another task.

    Parameters
    ----------
    scene
        The task (its start, goal and obstacles, in its units).
    demos
        The demonstrations; ``demos.source`` names them in the error.

    Raises
    ------
    InputError
        If any demonstration starts or ends too far away (see above).
    """
    length = _scene_length(scene)
    if not length > 0:
        return
    start, goal = np.asarray(scene.start, float), np.asarray(scene.goal, float)
    firsts = np.array([d.x[0] for d in demos.demos])
    lasts = np.array([d.x[-1] for d in demos.demos])
    miss = np.maximum(np.linalg.norm(firsts - start, axis=1), np.linalg.norm(lasts - goal, axis=1))
    worst = int(np.argmax(miss))
    if not miss[worst] > UNIT_TOLERANCE * length:
        return
    which = (
        "starts"
        if np.linalg.norm(firsts[worst] - start) >= np.linalg.norm(lasts[worst] - goal)
        else "ends"
    )
    end = start if which == "starts" else goal
    span = float(np.median(np.linalg.norm(lasts - firsts, axis=1)))
    hint = ""
    if span > 0:
        ratio = length / span
        factor = min(_UNIT_FACTORS, key=lambda c: abs(math.log(ratio / c)))
        if abs(math.log(ratio)) < math.log(1.5):
            hint = "; their length matches the scene's, so they may be in another frame (origin) than the scene"
        elif abs(math.log(ratio / factor)) < math.log(1.5):
            hint = (
                f"; the scene spans {ratio:.3g} times the demonstrations' length: they look like another "
                f"unit (multiply them by {factor:g})"
            )
        else:
            hint = f"; the scene spans {ratio:.3g} times the demonstrations' length"
    raise InputError(
        demos.source,
        None,
        f"demonstration {worst} {which} {miss[worst]:.3g} from the scene's "
        f"{'start' if which == 'starts' else 'goal'} {end.tolist()}, more than {UNIT_TOLERANCE:g} of "
        f"the scene's start-to-goal distance {length:.3g}{hint} (scene: {scene.source})",
    )
