"""Generated scenes with their demonstrations: a tuning family and a test family.

The bundled tasks are three fixed scenes; settings chosen on them may fit them only. This
module draws as many scenes as wanted, each with demonstrations of 2 to 5 distinct ways
past its obstacles, so that settings can be chosen on one family of scenes (``"tuning"``,
seeds ``0 .. n-1``) and reported on another (``"test"``, seeds ``TEST_SEED_OFFSET + i``).
A case is a pure function of its kind and seed; nothing here reads a policy setting.

Kinds
-----
``point2d``, ``point3d``
    A disk or sphere robot of radius r from start to goal past 1 to 3 obstacles (axis-
    aligned boxes, spheres, z-axis cylinders; a cylinder is a disk in 2-D) placed on the
    straight start-goal line. A behaviour passes each obstacle on one side (2-D: over or
    under, 3-D: one of 8 directions 45 degrees apart: left, over_left, over, ...) at one of
    three heights. Its via points clear the obstacle by a margin: for an obstacle with
    support function h (the largest extent along a unit direction d), a via point at
    lateral offset o along d is at least o - h(d) from it (convexity), and the path is
    held at that offset over the obstacle's extent along the line plus r and the margin.
    A demonstration is a PCHIP curve through start, via points and goal, varied like a
    person: jittered via points, a smooth deviation vanishing at both ends, a minimum-jerk
    time profile under a random monotone warp, uneven time stamps in seconds (60 to 140
    samples, random start time and duration), sensor noise zero at the ends. The margin,
    deviation and noise are drawn per scene, so the spread varies between scenes. The
    scene's unit factor is drawn log-uniformly in [1e-3, 1e3] (millimetres to kilometres)
    and every length -- positions, sizes, radius, tolerance, demonstrations -- is scaled
    by it.
``gates2d``
    A disk robot through 2 or 3 walls across the start-goal line, each a row of 4 to 6
    posts (spheres, cylinders or boxes) with 3 to 5 gaps: a behaviour goes through one
    gap of every wall, as in the bundled slalom but at other sizes, spacings and angles.
    A gap leaves the robot's centre 25 to 45 % of the post spacing. Demonstrations, unit
    factor and verification as for ``point2d``.
``franka``
    The Panda's pick-and-place on a table (metres): pick and place poses on either side,
    an obstacle (box, sphere or cylinder) between them, 2 to 4 behaviours as via points
    (left of it, right of it, over it, a wider way round one side). The scene is TOML
    text with a ``[franka]`` table like ``models/scenes/franka_pick_place.toml`` (and no
    ``[policy]`` table); pick, place and every via point must be reachable by IK with the
    grasp orientation, and :func:`models.franka.demos.generate_franka_demo_paths` draws
    the demonstrations and verifies each with the arm's collision world.
``bend2d``, ``bend3d``
    As ``point2d`` / ``point3d``, but the route bends: its centre line is a quadratic
    Bezier curve from start to goal whose tangent turns by 50 to 100 degrees (3-D: in a
    plane through the start-goal line and its horizontal normal), and 2 or 3 obstacles
    sit on it in a row. The via offsets are lateral in the frame of the curve's tangent,
    and each obstacle's side is drawn on its own, so that a route may pass the first on
    one side and the next on the other; 2 to 4 routes. One more obstacle, ``aside``,
    stands beside the route 30 to 70 % of the way along, farther out than any route's
    via offset: every demonstration keeps the robot's surface at least
    :data:`ASIDE_CLEARANCE` times the start-goal distance from it (checked on the
    demonstration's segments; a draw that comes nearer is redrawn). A planner that cuts
    a corner or strays from the demonstrations can still hit it.
``franka2``
    As ``franka`` with two obstacles (70 % of its sizes) in a row on the carry, a
    quarter to two fifths and three fifths to three quarters of the way; a behaviour
    passes each on its own side, left or right (``left-right``, ...), 2 to 4 of the 4.

Verification
------------
A case is kept only if every demonstration is collision-free (point robots: the FCL
swept check of :class:`models.point_world.PointWorld`, the robot inflated by 10 %; the
Franka: the world check inside ``generate_franka_demo_paths``) and the average of the
behaviours -- the mean of one demonstration per behaviour, resampled to common phase --
collides (point robots: ``PointWorld``; the Franka: IK of the average cube path, then the
arm's world check must find a contact). Otherwise the case is redrawn from the next
attempt's seed, so the result stays deterministic.

Public API: :data:`KINDS`, :data:`FRANKA_KINDS`, :data:`FAMILIES`,
:data:`TEST_SEED_OFFSET`, :data:`ASIDE_CLEARANCE`, :class:`Case`, :func:`family_seeds`,
:func:`kind_dim`, :func:`unit_factor`, :func:`make_case`, :func:`scene_family`,
:func:`average_path`, :func:`scene_toml`, :func:`write_case`.
"""

from __future__ import annotations

import functools
import json
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from models.motion import min_jerk
from negfb_control.data import DemoSet, Trajectory, save_demos
from negfb_control.scene import Obstacle, Scene, parse_scene

__all__ = [
    "KINDS",
    "FRANKA_KINDS",
    "FAMILIES",
    "ASIDE_CLEARANCE",
    "TEST_SEED_OFFSET",
    "Case",
    "family_seeds",
    "kind_dim",
    "unit_factor",
    "make_case",
    "scene_family",
    "average_path",
    "scene_toml",
    "write_case",
]

KINDS = ("point2d", "point3d", "gates2d", "franka", "bend2d", "bend3d", "franka2")
#: the kinds on the Panda (in metres, needing the ``franka`` extra); the others are point robots
FRANKA_KINDS = ("franka", "franka2")
FAMILIES = ("tuning", "test")
#: the test family's seeds start here; the tuning family holds at most this many scenes
TEST_SEED_OFFSET = 10_000
#: phases at which the average of the behaviours is formed and checked
AVERAGE_STEPS = 200
_KIND_CODE = {
    "point2d": 2,
    "point3d": 3,
    "gates2d": 12,
    "franka": 7,
    "bend2d": 22,
    "bend3d": 23,
    "franka2": 17,
}
_MAX_SLOPE = 2.0  # a person moves more along the line than across it
#: the average of the behaviours must go this deep into an obstacle (fraction of its inradius)
_MIN_DEPTH = 0.25
_UNIT_RANGE = (1e-3, 1e3)
_MAX_ATTEMPTS = {
    "point2d": 300,
    "point3d": 300,
    "gates2d": 300,
    "franka": 40,
    "bend2d": 300,
    "bend3d": 300,
    "franka2": 60,
}
#: bend kinds: every demonstration keeps the robot's surface at least this far from the
#: obstacle beside the route (a fraction of the start-goal distance)
ASIDE_CLEARANCE = 0.04


@dataclass(frozen=True)
class Case:
    """One generated scene with its demonstrations.

    ``scene`` is the project's ``Scene`` (parsed from :func:`scene_toml`'s text, so the file
    written is exactly what was verified); ``demos`` the learner's view (phase and
    positions, labels = behaviour names); ``times`` each demonstration's time stamps in
    seconds (shape (M_i,)); ``unit`` the factor every length was scaled by (1 for the
    Franka, in metres); ``attempts`` the draws it took to pass the verification.
    """

    kind: str
    seed: int
    unit: float
    n_behaviours: int
    scene: Scene
    demos: DemoSet
    times: tuple[NDArray[np.float64], ...]
    behaviours: tuple[str, ...]
    attempts: int

    @property
    def name(self) -> str:
        """The scene's name."""
        return self.scene.name

    @property
    def family(self) -> str:
        """The seed's family: ``"test"`` from ``TEST_SEED_OFFSET`` on, else ``"tuning"``."""
        return "test" if self.seed >= TEST_SEED_OFFSET else "tuning"


def family_seeds(family: str, n: int) -> list[int]:
    """The seeds of the first ``n`` scenes of a family.

    Tuning has ``0..n-1``, test ``TEST_SEED_OFFSET + 0..n-1`` (disjoint as long as
    n <= TEST_SEED_OFFSET).

    Parameters
    ----------
    family
        ``"tuning"`` or ``"test"``.
    n
        Number of scenes, 0 to ``TEST_SEED_OFFSET``.

    Returns
    -------
    list of int
        ``n`` seeds, increasing.

    Raises
    ------
    ValueError
        For an unknown family, a negative ``n`` or one that would overlap the families.
    """
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    if not 0 <= n <= TEST_SEED_OFFSET:
        raise ValueError(
            f"n must be in [0, {TEST_SEED_OFFSET}] so that the families stay disjoint, got {n}"
        )
    offset = 0 if family == "tuning" else TEST_SEED_OFFSET
    return [offset + i for i in range(n)]


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")


def kind_dim(kind: str) -> int:
    """The dimension of a kind's scenes: 2 for the planar point robots, else 3.

    Parameters
    ----------
    kind
        One of :data:`KINDS`.

    Returns
    -------
    int
        2 or 3.
    """
    _check_kind(kind)
    return 2 if kind in ("point2d", "gates2d", "bend2d") else 3


def unit_factor(kind: str, seed: int) -> float:
    """The factor every length of the case is scaled by.

    Log-uniform in [1e-3, 1e3] for point robots (drawn from its own stream, so redraws
    keep it), 1 for the Franka (m).

    Parameters
    ----------
    kind
        One of :data:`KINDS`.
    seed
        The case's seed.

    Returns
    -------
    float
        The factor (scene lengths = nominal lengths x factor).
    """
    _check_kind(kind)
    if kind in FRANKA_KINDS:
        return 1.0
    lo, hi = np.log10(_UNIT_RANGE)
    return float(10.0 ** np.random.default_rng([_KIND_CODE[kind], seed, 0]).uniform(lo, hi))


def scene_family(kind: str, family: str, n: int) -> list[Case]:
    """The first ``n`` verified cases of ``kind`` in ``family`` (see :func:`family_seeds`).

    Parameters
    ----------
    kind
        One of :data:`KINDS`.
    family
        ``"tuning"`` or ``"test"``.
    n
        Number of scenes.

    Returns
    -------
    list of Case
        In seed order.
    """
    _check_kind(kind)
    return [make_case(kind, seed) for seed in family_seeds(family, n)]


def make_case(kind: str, seed: int, n_per_behaviour: int = 1, unit: float | None = None) -> Case:
    """The verified case ``(kind, seed)``, redrawn deterministically until it passes.

    Parameters
    ----------
    kind
        One of :data:`KINDS`.
    seed
        Non-negative seed; the same (kind, seed) always gives the same case.
    n_per_behaviour
        Demonstrations drawn per behaviour (1: one each).
    unit
        Length unit factor of a point-robot case (default: :func:`unit_factor`); the
        Franka is always in metres.

    Returns
    -------
    Case

    Raises
    ------
    RuntimeError
        If no draw passes the verification in the allowed attempts.
    """
    _check_kind(kind)
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    if n_per_behaviour < 1:
        raise ValueError(f"n_per_behaviour must be at least 1, got {n_per_behaviour}")
    if kind in FRANKA_KINDS:
        if unit not in (None, 1.0):
            raise ValueError("the Franka scenes are in metres: unit must be 1")
        return _franka_case(kind, seed, n_per_behaviour)
    u = unit_factor(kind, seed) if unit is None else float(unit)
    if not u > 0 or not math.isfinite(u):
        raise ValueError(f"unit must be a positive finite number, got {unit}")
    dim = kind_dim(kind)
    for attempt in range(1, _MAX_ATTEMPTS[kind] + 1):
        rng = np.random.default_rng([_KIND_CODE[kind], seed, attempt])
        layout = (
            _draw_gates(rng)
            if kind == "gates2d"
            else _draw_layout(rng, dim, bend=kind.startswith("bend"))
        )
        case = (
            None
            if layout is None
            else _point_attempt(kind, seed, layout, u, n_per_behaviour, rng, attempt)
        )
        if case is not None:
            return case
    raise RuntimeError(
        f"no {kind} scene for seed {seed} passed the verification in {_MAX_ATTEMPTS[kind]} attempts"
    )


# --------------------------------------------------------------------------- geometry


def _support(o: Obstacle, d: NDArray[np.float64]) -> float:
    """The support value: max over the obstacle's points p of d . (p - centre), unit ``d``."""
    if o.shape == "box":
        return float(np.abs(d) @ (np.asarray(o.size) / 2.0))
    assert o.radius is not None, "a sphere or cylinder has a radius"
    if o.shape == "sphere" or len(d) == 2:
        return float(o.radius)
    assert o.height is not None, "a 3-D cylinder has a height"
    return float(o.radius * np.linalg.norm(d[:2]) + o.height / 2.0 * abs(d[2]))


def _inradius(o: Obstacle) -> float:
    """The radius of the largest ball inside the obstacle."""
    if o.shape == "box":
        assert o.size is not None, "a box has a size"
        return float(np.min(o.size)) / 2.0
    assert o.radius is not None, "a sphere or cylinder has a radius"
    if o.shape == "cylinder" and o.height is not None:
        return min(float(o.radius), float(o.height) / 2.0)
    return float(o.radius)


def _depth(scene: Scene, x: NDArray[np.float64]) -> float:
    """How deep the path's centre line goes into an obstacle, as a fraction of its inradius.

    The largest over the obstacles: 1 when it reaches an obstacle's deepest point, 0 when
    it only touches, negative (minus the clearance over the inradius) when it enters none.
    """
    return max(float(-o.distance(x).min()) / _inradius(o) for o in scene.obstacles)


def _swept_clearance(o: Obstacle, x: NDArray[np.float64]) -> float:
    """A lower bound on the distance from the obstacle to the polyline ``x`` (n, d).

    Each segment is sampled at a hundredth of the obstacle's inradius or finer; the least
    distance of the samples less half that step bounds every point of the segments.
    """
    step = _inradius(o) / 100.0
    n = np.maximum(1, np.ceil(np.linalg.norm(np.diff(x, axis=0), axis=1) / step)).astype(int)
    pieces = [
        a + np.arange(k)[:, None] / k * (b - a) for a, b, k in zip(x[:-1], x[1:], n, strict=True)
    ]
    return float(o.distance(np.vstack([*pieces, x[-1:]])).min()) - step / 2


def average_path(demos: DemoSet, n_steps: int = AVERAGE_STEPS) -> Trajectory:
    """The average of the behaviours: the mean of the first demonstration of each label.

    Each is resampled (linearly) to ``n_steps`` uniform phases first.

    Parameters
    ----------
    demos
        Labelled demonstrations (n_dims d).
    n_steps
        Common phases.

    Returns
    -------
    Trajectory
        Phases (n_steps,) and mean positions (n_steps, d), in the demonstrations' units.
    """
    reps: dict[str | None, Trajectory] = {}
    for d in demos.demos:
        reps.setdefault(d.label, d)
    resampled = [d.resampled(n_steps) for d in reps.values()]
    return Trajectory(resampled[0].t, np.mean([r.x for r in resampled], axis=0), "average")


def _human_timing(
    rng: np.random.Generator, n: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Uneven time stamps (s) and the progress s in [0, 1] along the path at each of them.

    The progress is a minimum-jerk profile of a randomly warped time (monotone:
    |warp| < 1).
    """
    gaps = rng.uniform(0.6, 1.4, n - 1)
    tau = np.concatenate([[0.0], np.cumsum(gaps)])
    tau /= tau[-1]
    warp = rng.uniform(-0.5, 0.5)
    s = min_jerk(tau + warp * np.sin(2 * np.pi * tau) / (2 * np.pi))
    t_sec = rng.uniform(0.0, 5.0) + tau * rng.uniform(2.0, 8.0)
    return t_sec, np.clip(s, 0.0, 1.0)


# --------------------------------------------------------------------------- point robots

_DIRECTIONS = {
    2: ("over", "under"),
    3: ("left", "over_left", "over", "over_right", "right", "under_right", "under", "under_left"),
}


@dataclass(frozen=True)
class _Spine:
    """A bent route's centre line: a quadratic Bezier curve, tabulated by arc length.

    ``points[j]`` is the curve at arc length ``a[j]``; ``theta[j]`` the angle its tangent has
    turned there since the start, in the plane of the unit vectors ``e1`` (the start
    tangent) and ``e2`` (the in-plane normal at the start).
    """

    a: NDArray[np.float64]
    points: NDArray[np.float64]
    theta: NDArray[np.float64]
    e1: NDArray[np.float64]
    e2: NDArray[np.float64]

    @property
    def length(self) -> float:
        return float(self.a[-1])

    def at(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        """The centre line's points (n, dim) at arc lengths ``a`` (n,)."""
        return np.column_stack([np.interp(a, self.a, p) for p in self.points.T])

    def rotate(self, a: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        """Vectors ``v`` (n, dim), given in the start's frame, turned as the tangent at ``a`` (n,)."""
        th = np.interp(a, self.a, self.theta)[:, None]
        c1, c2 = (v @ self.e1)[:, None], (v @ self.e2)[:, None]
        rest = v - c1 * self.e1 - c2 * self.e2
        cos, sin = np.cos(th), np.sin(th)
        return rest + (c1 * cos - c2 * sin) * self.e1 + (c1 * sin + c2 * cos) * self.e2


def _draw_spine(
    rng: np.random.Generator,
    start: NDArray[np.float64],
    chord: float,
    e: NDArray[np.float64],
    n: NDArray[np.float64],
) -> _Spine:
    """A Bezier centre line from ``start`` to ``start + chord e`` bowing towards unit ``n``.

    Its tangent leaves at an angle of 25 to 50 degrees from ``e`` towards ``n`` and arrives
    as far turned the other way, so the route bends by 50 to 100 degrees in all.
    """
    beta = np.radians(rng.uniform(25.0, 50.0))
    p0, p2 = start, start + chord * e
    p1 = start + chord / 2 * e + chord / 2 * np.tan(beta) * n
    u = np.linspace(0.0, 1.0, 4001)[:, None]
    points = (1 - u) ** 2 * p0 + 2 * u * (1 - u) * p1 + u**2 * p2
    tangent = 2 * (1 - u) * (p1 - p0) + 2 * u * (p2 - p1)
    a = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    theta = np.unwrap(np.arctan2(tangent @ n, tangent @ e)) - beta
    e1 = np.cos(beta) * e + np.sin(beta) * n
    e2 = -np.sin(beta) * e + np.cos(beta) * n
    return _Spine(a, points, theta, e1, e2)


@dataclass(frozen=True)
class _Layout:
    """A point scene in nominal units (unit factor 1); lengths relative to ``length``."""

    dim: int
    start: NDArray[np.float64]
    direction: NDArray[np.float64]  # (dim,) unit, start -> goal
    lateral: NDArray[np.float64]  # (dim - 1, dim) orthonormal, perpendicular to direction
    length: float
    radius: float
    tolerance: float
    margin: float
    gap: float  # offset between the heights of one side
    deviation: float
    noise: float
    obstacles: tuple[Obstacle, ...]
    along: NDArray[np.float64]  # (k,) obstacle positions along the line (gates2d: the walls')
    hold: NDArray[
        np.float64
    ]  # (k,) half-lengths of the stretch held beside each obstacle (or wall)
    #: gates2d: per wall, the lateral offsets (along ``lateral[0]``) of its gaps' centres;
    #: empty for the other kinds, whose obstacles sit on the line one by one
    gates: tuple[NDArray[np.float64], ...] = ()
    #: bend kinds: the bent centre line (``along`` and ``length`` are then arc lengths on
    #: it, ``direction`` and ``lateral`` its frame at the start); None: the straight line
    spine: _Spine | None = None
    #: bend kinds: the obstacle beside the route, which no route passes
    aside: tuple[Obstacle, ...] = ()

    @property
    def goal(self) -> NDArray[np.float64]:
        if self.spine is not None:
            return self.spine.points[-1]
        return self.start + self.length * self.direction

    def point(self, a: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        """Scene points (n, dim) at ``a`` (n,) along the route, offset by ``v`` (n, dim).

        ``v`` is lateral in the start's frame; on a bent route it turns with the tangent.
        """
        if self.spine is None:
            return self.start + a[:, None] * self.direction + v
        return self.spine.at(a) + self.spine.rotate(a, v)

    def turned(self, a: float, v: NDArray[np.float64]) -> NDArray[np.float64]:
        """The start-frame vector ``v`` (dim,) as the route's frame at ``a`` has it."""
        return v if self.spine is None else self.spine.rotate(np.array([a]), v[None])[0]

    def direction_vector(self, index: int) -> NDArray[np.float64]:
        """Unit lateral direction (in scene coordinates) of direction ``index``."""
        if self.dim == 2:
            return self.lateral[0] * (1.0 if index == 0 else -1.0)
        angle = index * np.pi / 4
        return np.cos(angle) * self.lateral[0] + np.sin(angle) * self.lateral[1]

    def offset(self, i: int, index: int, level: int) -> NDArray[np.float64]:
        """Lateral via vector (scene coordinates) past obstacle ``i``.

        It points in direction ``index`` at height ``level`` and clears the obstacle by
        r + margin + level * gap (support-function bound).
        """
        d = self.direction_vector(index)
        o = self.obstacles[i]
        on_line = self.point(self.along[i : i + 1], np.zeros((1, self.dim)))[0]
        d_here = self.turned(float(self.along[i]), d)
        o_len = (
            _support(o, d_here)
            + float(d_here @ (o.center - on_line))
            + self.radius
            + self.margin
            + level * self.gap
        )
        return o_len * d


def _draw_obstacle(rng: np.random.Generator, dim: int, size: float, name: str) -> dict[str, Any]:
    shape = str(rng.choice(["box", "sphere", "cylinder"]))
    out: dict[str, Any] = {"name": name, "shape": shape}
    if shape == "box":
        out["size"] = 2 * size * rng.uniform(0.6, 1.5, dim)
    else:
        out["radius"] = size
        if shape == "cylinder" and dim == 3:
            out["height"] = 2 * size * rng.uniform(0.8, 2.5)
    return out


def _make_obstacle(raw: dict[str, Any], center: NDArray[np.float64]) -> Obstacle:
    return Obstacle(
        raw["shape"],
        center,
        radius=raw.get("radius"),
        size=None if "size" not in raw else np.asarray(raw["size"]),
        height=raw.get("height"),
        name=raw["name"],
    )


def _circumradius(o: Obstacle) -> float:
    """The radius of the smallest ball about the obstacle's centre holding it."""
    if o.shape == "box":
        assert o.size is not None, "a box has its size"
        return float(np.linalg.norm(o.size)) / 2.0
    assert o.radius is not None, "a sphere or cylinder has its radius"
    if o.shape == "cylinder" and o.height is not None:
        return float(math.hypot(o.radius, o.height / 2.0))
    return float(o.radius)


def _draw_layout(rng: np.random.Generator, dim: int, bend: bool = False) -> _Layout | None:
    """A scene of 1 to 3 obstacles on the start-goal line (``bend``: 2 or 3 on a bent route).

    A bent route's centre line is :func:`_draw_spine`'s curve, bowing to the left or right
    (3-D: horizontally); the obstacles sit on it in a row, each passed on a side of its
    own, and one more obstacle stands beside it, farther out than any route goes (see
    :func:`_place_aside`).
    """
    length = rng.uniform(6.0, 14.0)
    start = rng.uniform(-0.5, 0.5, dim) * length
    if dim == 2:
        angle = rng.uniform(0, 2 * np.pi)
        e = np.array([np.cos(angle), np.sin(angle)])
        lateral = np.array([[-e[1], e[0]]])
    else:
        yaw, pitch = rng.uniform(0, 2 * np.pi), rng.uniform(-0.3, 0.3)
        e = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
        left = np.cross([0.0, 0.0, 1.0], e)
        left /= np.linalg.norm(left)
        lateral = np.array([left, np.cross(e, left)])
    spine = None
    if bend:
        toward = 1.0 if rng.uniform() < 0.5 else -1.0
        spine = _draw_spine(rng, start, length, e, toward * lateral[0])
        # the start's frame: "left" (2-D "over") stays on the same side, the second axis is the plane's normal
        e, lateral = spine.e1, np.vstack([toward * spine.e2, lateral[1:]])
        length = spine.length
    radius = rng.uniform(0.008, 0.025) * length
    margin = rng.uniform(0.015, 0.04) * length
    spread = rng.uniform(0.08, 0.3)  # the demonstrators' spread, relative to the margin
    k = int(rng.integers(2, 4)) if bend else int(rng.integers(1, 4))
    size_range = {1: (0.05, 0.12), 2: (0.035, 0.08), 3: (0.025, 0.05)}[k]
    raws = [
        _draw_obstacle(rng, dim, rng.uniform(*size_range) * length, f"obstacle{i}")
        for i in range(k)
    ]
    # extents along the line, with the centre still at the origin (on a bent route, in any direction)
    probes = [_make_obstacle(r, np.zeros(dim)) for r in raws]
    extent = _circumradius if bend else (lambda p: _support(p, e))
    hold = np.array([extent(p) + radius + margin for p in probes])
    lo, hi, min_gap = 0.12 * length, 0.88 * length, 0.04 * length
    free = (hi - lo) - 2 * hold.sum() - (k - 1) * min_gap
    if free <= 0:
        return None
    gaps = rng.dirichlet(np.ones(k + 1)) * free
    along = np.empty(k)
    cursor = lo
    for i in range(k):
        cursor += gaps[i] + hold[i]
        along[i] = cursor
        cursor += hold[i] + min_gap
    obstacles = []
    for i, (raw, probe) in enumerate(zip(raws, probes, strict=True)):
        if spine is None:
            on_line, here = start + along[i] * e, lateral
        else:
            on_line = spine.at(along[i : i + 1])[0]
            here = spine.rotate(np.full(len(lateral), along[i]), lateral)
        shift = sum(rng.uniform(-0.25, 0.25) * _support(probe, b) * b for b in here)
        centre = on_line + shift
        if _make_obstacle(raw, centre).distance(on_line[None])[0] >= -radius:
            centre = on_line  # the line must pass through the obstacle, deep enough for the robot
        obstacles.append(_make_obstacle(raw, centre))
    layout = _Layout(
        dim,
        start,
        e,
        lateral,
        length,
        radius,
        rng.uniform(0.03, 0.05) * length,
        margin,
        rng.uniform(1.5, 2.5) * margin,
        spread * margin,
        rng.uniform(0.0005, 0.002) * length,
        tuple(obstacles),
        along,
        hold,
        spine=spine,
    )
    return (
        layout
        if spine is None
        else _place_aside(rng, layout, float(np.linalg.norm(spine.points[-1] - start)))
    )


def _place_aside(rng: np.random.Generator, layout: _Layout, chord: float) -> _Layout:
    """``layout`` with an obstacle beside its bent route, out of every route's way.

    It stands 30 to 70 % of the way along, on a random side, its near surface farther out
    than any route's via offset (the third height included) by the demonstrators' spread,
    the robot's radius and ``ASIDE_CLEARANCE`` plus 1 to 5 % of the start-goal distance
    ``chord``. The demonstrations are checked against it afterwards (:func:`_point_attempt`).
    """
    n_dirs = len(_DIRECTIONS[layout.dim])
    farthest = max(
        float(np.linalg.norm(layout.offset(i, index, 2)))
        for i in range(len(layout.obstacles))
        for index in range(n_dirs)
    )
    a = rng.uniform(0.3, 0.7) * layout.length
    d = layout.direction_vector(int(rng.integers(n_dirs)))
    raw = _draw_obstacle(rng, layout.dim, rng.uniform(0.03, 0.07) * chord, "aside")
    d_here = layout.turned(a, d)
    gap = (
        farthest
        + 4 * layout.deviation
        + layout.radius
        + (ASIDE_CLEARANCE + rng.uniform(0.01, 0.05)) * chord
        + _support(_make_obstacle(raw, np.zeros(layout.dim)), d_here)
    )
    centre = layout.point(np.array([a]), gap * d[None])[0]
    return replace(layout, aside=(_make_obstacle(raw, centre),))


def _route_label(dim: int, route: tuple[tuple[int, int], ...]) -> str:
    names = [
        _DIRECTIONS[dim][index] + ("" if level == 0 else str(level + 1)) for index, level in route
    ]
    return names[0] if len(set(names)) == 1 else "-".join(names)


def _steepness(layout: _Layout, steps: list[tuple[int, int]]) -> float:
    """:func:`_slope` of the route that passes obstacle i on side ``steps[i] = (index, level)``."""
    return _slope(
        layout, [layout.offset(i, index, level) for i, (index, level) in enumerate(steps)]
    )


def _slope(layout: _Layout, offsets: list[NDArray[np.float64]]) -> float:
    """The largest lateral change per unit length along the line between a route's held stretches.

    ``offsets[i]`` is the route's lateral vector beside obstacle (or wall) i. The stretches
    run from the start to the first obstacle, obstacle to obstacle, and from the last to
    the goal.
    """
    ends = [(0.0, np.zeros(layout.dim))]
    for i, v in enumerate(offsets):
        ends += [(layout.along[i] - layout.hold[i], v), (layout.along[i] + layout.hold[i], v)]
    ends.append((layout.length, np.zeros(layout.dim)))
    return max(
        float(np.linalg.norm(v1 - v0)) / (a1 - a0)
        for (a0, v0), (a1, v1) in zip(ends[::2], ends[1::2], strict=True)
    )


def _draw_routes(
    rng: np.random.Generator, layout: _Layout, n_routes: int
) -> list[tuple[str, NDArray]] | None:
    """``n_routes`` distinct routes whose mean via point lies inside some obstacle.

    The average of the behaviours is then meant to collide. Each route is a label and its
    (k, dim) via offsets; None if 50 attempts found no such routes. On a straight line a
    route passes the next obstacle on another side with probability 0.3; on a bent route
    each obstacle's side is drawn on its own (uniformly).
    """
    n_dirs = len(_DIRECTIONS[layout.dim])
    k = len(layout.obstacles)
    switch = 0.3 if layout.spine is None else 1.0 - 1.0 / n_dirs
    for _ in range(50):
        bases = rng.permutation(n_dirs)  # distinct sides first, then any
        routes: set[tuple[tuple[int, int], ...]] = set()
        for b in range(20 * n_routes):
            if len(routes) == n_routes:
                break
            level = int(rng.choice(3, p=[0.6, 0.3, 0.1]))
            index = int(bases[b]) if b < n_dirs else int(rng.integers(n_dirs))
            steps = []
            for _i in range(k):
                steps.append((index, level))
                if rng.uniform() < switch:  # the next obstacle passed on another side
                    index = (
                        index + (1 if layout.dim == 2 else int(rng.integers(1, n_dirs)))
                    ) % n_dirs
            if _steepness(layout, steps) <= _MAX_SLOPE:
                routes.add(tuple(steps))
        if len(routes) < n_routes:
            continue
        ordered = sorted(routes)
        offsets = [
            np.array([layout.offset(i, idx, lev) for i, (idx, lev) in enumerate(r)])
            for r in ordered
        ]
        mean = layout.point(layout.along, np.mean(offsets, axis=0))
        inside = [o.distance(mean[i : i + 1])[0] < 0 for i, o in enumerate(layout.obstacles)]
        if any(inside):
            return [
                (_route_label(layout.dim, r), off) for r, off in zip(ordered, offsets, strict=True)
            ]
    return None


def _scaled_obstacle(raw: dict[str, Any], h: float) -> dict[str, Any]:
    """``raw`` (drawn at size 1 by :func:`_draw_obstacle`) with every length times ``h``."""
    out = dict(raw)
    for key in ("size", "radius", "height"):
        if key in out:
            out[key] = out[key] * h
    return out


def _draw_gates(rng: np.random.Generator) -> _Layout | None:
    """A 2-D course of 2 or 3 walls across the line, each of posts with 3 to 5 gaps between them.

    A route goes through one gap of every wall (the bundled slalom's kind of ambiguity, at
    other sizes, spacings, shapes and angles). The free width a gap leaves the robot's
    centre is 25 to 45 % of the post spacing; the posts of one wall share a shape
    (sphere, z-cylinder or box, all disks or rectangles in 2-D).
    """
    length = rng.uniform(8.0, 14.0)
    start = rng.uniform(-0.5, 0.5, 2) * length
    angle = rng.uniform(0, 2 * np.pi)
    e = np.array([np.cos(angle), np.sin(angle)])
    lat = np.array([-e[1], e[0]])
    radius = rng.uniform(0.008, 0.02) * length
    n_walls = int(rng.integers(2, 4))
    walls = []
    for _ in range(n_walls):
        n_gaps = int(rng.integers(3, 6))
        spacing = rng.uniform(0.1, 0.16) * length
        free = rng.uniform(0.25, 0.45) * spacing  # what a gap leaves the robot's centre
        unit_post = _draw_obstacle(rng, 2, 1.0, "")
        probe = _make_obstacle(unit_post, np.zeros(2))
        h = (spacing - 2 * radius - free) / (2 * _support(probe, lat))
        if h <= 0:
            return None
        post = _scaled_obstacle(unit_post, h)
        along_half = _support(_make_obstacle(post, np.zeros(2)), e)
        hold = along_half + radius + rng.uniform(0.3, 0.6) * free
        shift = rng.uniform(-0.25, 0.25) * spacing
        walls.append((n_gaps, spacing, free, post, hold, shift))
    holds = np.array([wall[4] for wall in walls])
    lo, hi, min_gap = 0.15 * length, 0.85 * length, 0.04 * length
    room = (hi - lo) - 2 * holds.sum() - (n_walls - 1) * min_gap
    if room <= 0:
        return None
    gaps = rng.dirichlet(np.ones(n_walls + 1)) * room
    along, cursor = np.empty(n_walls), lo
    for w in range(n_walls):
        cursor += gaps[w] + holds[w]
        along[w] = cursor
        cursor += holds[w] + min_gap
    obstacles: list[Obstacle] = []
    gates: list[NDArray[np.float64]] = []
    for w, (n_gaps, spacing, _free, post, _hold, shift) in enumerate(walls):
        on_line = start + along[w] * e
        for j in range(n_gaps + 1):
            raw = dict(post, name=f"wall{w}_post{j}")
            obstacles.append(
                _make_obstacle(raw, on_line + (shift + (j - n_gaps / 2) * spacing) * lat)
            )
        gates.append(np.asarray(shift + (np.arange(n_gaps) + 0.5 - n_gaps / 2) * spacing, float))
    narrowest = min(wall[2] for wall in walls)
    return _Layout(
        2,
        start,
        e,
        lat[None],
        length,
        radius,
        rng.uniform(0.03, 0.05) * length,
        narrowest / 2,
        0.0,
        rng.uniform(0.05, 0.15) * narrowest,
        rng.uniform(0.0005, 0.0015) * length,
        tuple(obstacles),
        along,
        holds,
        tuple(gates),
    )


def _draw_gate_routes(
    rng: np.random.Generator, layout: _Layout, n_routes: int
) -> list[tuple[str, NDArray]] | None:
    """``n_routes`` distinct routes through the walls' gaps whose mean lies inside a post.

    Like :func:`_draw_routes`: each route is a label (its gap per wall, ``A`` the first,
    e.g. ``B-D``) and its (k, 2) lateral via offsets; None if 50 attempts found none.
    """
    for _ in range(50):
        routes: set[tuple[int, ...]] = set()
        for _b in range(20 * n_routes):
            if len(routes) == n_routes:
                break
            route = tuple(int(rng.integers(len(g))) for g in layout.gates)
            if (
                _slope(
                    layout, [layout.gates[w][g] * layout.lateral[0] for w, g in enumerate(route)]
                )
                <= _MAX_SLOPE
            ):
                routes.add(route)
        if len(routes) < n_routes:
            continue
        ordered = sorted(routes)
        offsets = [
            np.array([layout.gates[w][g] * layout.lateral[0] for w, g in enumerate(r)])
            for r in ordered
        ]
        mean = np.mean(offsets, axis=0)
        points = layout.start + layout.along[:, None] * layout.direction + mean
        if any(o.distance(points).min() < 0 for o in layout.obstacles):
            return [
                ("-".join("ABCDE"[g] for g in r), off)
                for r, off in zip(ordered, offsets, strict=True)
            ]
    return None


def _draw_point_demo(
    rng: np.random.Generator, layout: _Layout, offsets: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One human-like demonstration past the via offsets (k, dim): times (s) and positions."""
    # imported here, so that the command line's parser reads KINDS without loading SciPy
    from scipy.interpolate import PchipInterpolator

    jitter = layout.deviation
    knots_a, knots_v = [0.0], [np.zeros(layout.dim)]
    for i, v in enumerate(offsets):
        lat = v + jitter * (rng.uniform(-1, 1, layout.dim - 1) @ layout.lateral)
        for da in (-layout.hold[i], 0.0, layout.hold[i]):
            knots_a.append(layout.along[i] + da)
            knots_v.append(lat)
    knots_a.append(layout.length)
    knots_v.append(np.zeros(layout.dim))
    curve = PchipInterpolator(np.array(knots_a), np.array(knots_v), axis=0)
    n = int(rng.integers(60, 141))
    t_sec, s = _human_timing(rng, n)
    a = s * layout.length
    x = layout.point(a, curve(a))
    for j in (1, 2, 3):
        x += np.sin(j * np.pi * s)[:, None] * rng.normal(0.0, layout.deviation / j, layout.dim)
    x += (
        rng.normal(0.0, layout.noise, x.shape)
        * np.clip(np.minimum(s, 1 - s) / 0.05, 0.0, 1.0)[:, None]
    )
    x[0], x[-1] = layout.start, layout.goal
    return t_sec, x


def _point_attempt(
    kind: str,
    seed: int,
    layout: _Layout,
    unit: float,
    n_per_behaviour: int,
    rng: np.random.Generator,
    attempt: int,
) -> Case | None:
    from models.point_world import PointWorld

    dim = layout.dim
    draw_routes = _draw_gate_routes if layout.gates else _draw_routes
    # 2 to 5 behaviours; 2 to 4 on a bent route, whose obstacles are passed each on its own side
    routes = draw_routes(rng, layout, int(rng.integers(2, 6 if layout.spine is None else 5)))
    if routes is None:
        return None
    raw = {
        "name": f"{kind}_{seed}",
        "dim": dim,
        "start": unit * layout.start,
        "goal": unit * layout.goal,
        "goal_tolerance": unit * layout.tolerance,
        "robot_radius": unit * layout.radius,
        "obstacles": [_obstacle_table(o, unit) for o in layout.obstacles + layout.aside],
        "generated": {
            "kind": kind,
            "seed": seed,
            "unit": unit,
            "behaviours": [label for label, _ in routes],
        },
    }
    scene = _parse_generated(raw)
    check = PointWorld(replace(scene, robot_radius=1.1 * scene.robot_radius))
    aside = [o for o in scene.obstacles if o.name == "aside"]
    # how near the robot's centre may come to the obstacle beside the route
    keep_off = scene.robot_radius + ASIDE_CLEARANCE * float(
        np.linalg.norm(scene.goal - scene.start)
    )
    trajs, times = [], []
    for label, offsets in routes:
        for _ in range(n_per_behaviour):
            for _try in range(20):
                t_sec, x = _draw_point_demo(rng, layout, offsets)
                x, phase = unit * x, (t_sec - t_sec[0]) / (t_sec[-1] - t_sec[0])
                x[0], x[-1] = scene.start, scene.goal
                if not check.check_path(phase, x).collided:
                    break
            else:
                return None
            if any(_swept_clearance(o, x) < keep_off for o in aside):
                return None
            trajs.append(Trajectory(phase, x, label))
            times.append(t_sec)
    demos = DemoSet(tuple(trajs), f"<{scene.name} demonstrations>")
    average = average_path(demos)
    if (
        not PointWorld(scene).check_path(average.t, average.x).collided
        or _depth(scene, average.x) < _MIN_DEPTH
    ):
        return None
    return Case(
        kind,
        seed,
        unit,
        len(routes),
        scene,
        demos,
        tuple(times),
        tuple(label for label, _ in routes),
        attempt,
    )


def _obstacle_table(o: Obstacle, unit: float) -> dict[str, Any]:
    table: dict[str, Any] = {"name": o.name, "shape": o.shape, "center": unit * o.center}
    if o.shape == "box":
        table["size"] = unit * np.asarray(o.size)
    else:
        assert o.radius is not None, "a sphere or cylinder has a radius"
        table["radius"] = unit * o.radius
        if o.height is not None:
            table["height"] = unit * o.height
    return table


def _parse_generated(raw: dict[str, Any]) -> Scene:
    """The scene exactly as its TOML text reads back (what is verified is what is written)."""
    text = scene_toml(raw)
    return parse_scene(tomllib.loads(text), source=f"<generated {raw['name']}>")


# --------------------------------------------------------------------------- Franka

_TABLE = {"name": "table", "shape": "box", "center": [0.35, 0.0, -0.025], "size": [1.3, 1.4, 0.05]}
_FRANKA: dict[str, Any] = {
    "cube_size": 0.05,
    "grasp_rpy": [math.pi, 0.0, 0.0],
    "finger_opening": 0.025,
    "table_height": 0.0,
    "lift_height": 0.06,
}


#: horizontal distances (m) from the robot's base within which the Panda, pointing down,
#: reaches a point and keeps clear of itself (nearer, the demonstrations hit the arm; farther, IK fails)
_REACH = (0.28, 0.76)


def _reach_room(points: NDArray[np.float64]) -> float:
    """How far (m) the points (n, 3) stay inside the reach band; negative: outside it."""
    radial = np.linalg.norm(points[:, :2], axis=1)
    return float(min(radial.min() - _REACH[0], _REACH[1] - radial.max()))


@functools.lru_cache(maxsize=1)
def _panda() -> tuple[Any, Any, Any]:
    from models.franka.robot import load_panda

    return load_panda()


def _franka_carry(
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pick and place on either side of the table's centre line, the carry and its side.

    Returns pick, place, the carry's horizontal unit direction ``e`` and ``side``, the
    horizontal normal toward the robot's base ("left", as in the bundled scene).
    """
    cube = _FRANKA["cube_size"]
    pick = np.array([rng.uniform(0.38, 0.62), rng.uniform(-0.42, -0.28), cube / 2])
    place = np.array([rng.uniform(0.38, 0.62), rng.uniform(0.28, 0.42), cube / 2])
    if rng.uniform() < 0.5:
        pick, place = place, pick
    e = place - pick
    e[2] = 0.0
    e /= np.linalg.norm(e)
    side = np.array([-e[1], e[0], 0.0])
    if side[0] > 0:
        side = -side
    return pick, place, e, side


def _franka_obstacle(
    rng: np.random.Generator, mid: NDArray[np.float64], name: str, scale: float = 1.0
) -> tuple[dict[str, Any], float]:
    """An obstacle standing on the table at ``mid`` (box, sphere or cylinder) and its top's height.

    Its sizes are drawn for the one-obstacle layout and multiplied by ``scale``.
    """
    shape = str(rng.choice(["box", "sphere", "cylinder"]))
    obstacle: dict[str, Any] = {"name": name, "shape": shape}
    if shape == "box":
        size = scale * np.array(
            [rng.uniform(0.10, 0.18), rng.uniform(0.06, 0.10), rng.uniform(0.12, 0.20)]
        )
        obstacle["size"], top = size, size[2]
        centre_z = size[2] / 2
    elif shape == "sphere":
        r = scale * rng.uniform(0.05, 0.08)
        centre_z = r + rng.uniform(0.0, 0.04)
        obstacle["radius"], top = r, centre_z + r
    else:
        r, h = scale * rng.uniform(0.04, 0.07), scale * rng.uniform(0.12, 0.20)
        obstacle["radius"], obstacle["height"], top = r, h, h
        centre_z = h / 2
    obstacle["center"] = np.array([mid[0], mid[1], centre_z])
    return obstacle, float(top)


def _franka_around(
    rng: np.random.Generator,
    obstacle: dict[str, Any],
    e: NDArray[np.float64],
    direction: NDArray[np.float64],
    clearance: float,
) -> list[NDArray[np.float64]]:
    """Three via points past the obstacle on the side ``direction`` (unit, horizontal).

    Before, beside and after it along the carry ``e``, ``clearance`` beyond its side, at a
    drawn height of 7 to 10 cm (a centimetre lower before and after).
    """
    probe = _make_obstacle(obstacle, np.zeros(3))
    half_along, half_side = _support(probe, e), _support(probe, direction)
    ground = np.array([obstacle["center"][0], obstacle["center"][1], 0.0])
    lateral = half_side + clearance
    z = rng.uniform(0.07, 0.10)
    before, after = ground - (half_along + 0.05) * e, ground + (half_along + 0.05) * e
    return [
        before + 0.8 * lateral * direction + [0, 0, z - 0.01],
        ground + lateral * direction + [0, 0, z],
        after + 0.8 * lateral * direction + [0, 0, z - 0.01],
    ]


def _franka_raw(rng: np.random.Generator, seed: int) -> dict[str, Any]:
    """A pick-and-place layout: poses, obstacle, via points of 2 to 4 behaviours."""
    pick, place, e, side = _franka_carry(rng)
    mid = pick + rng.uniform(0.35, 0.6) * (place - pick)
    obstacle, top = _franka_obstacle(rng, mid, "obstacle")
    probe = _make_obstacle(obstacle, np.zeros(3))
    half_along = _support(probe, e)
    ground = np.array([mid[0], mid[1], 0.0])

    def around(direction: NDArray, clearance: float) -> list[NDArray]:
        return _franka_around(rng, obstacle, e, direction, clearance)

    over_z = top + rng.uniform(0.12, 0.15)
    reach = half_along + rng.uniform(0.11, 0.15)
    behaviours = {
        "left": around(side, rng.uniform(0.11, 0.14)),
        "right": around(-side, rng.uniform(0.11, 0.14)),
        "over": [
            ground - reach * e + [0, 0, top + 0.04],
            ground + [0, 0, over_z],
            ground + reach * e + [0, 0, top + 0.04],
        ],
    }
    n_behaviours = int(rng.integers(2, 5))
    if n_behaviours == 2:
        names = [["left", "right"], ["left", "over"], ["right", "over"]][
            int(rng.choice(3, p=[0.6, 0.2, 0.2]))
        ]
    else:
        names = ["left", "right", "over"]
    if n_behaviours == 4:  # a wider way round the side with more room to the arm's reach
        clearance = rng.uniform(0.19, 0.22)
        wide = {w: around(side if w == "left" else -side, clearance) for w in ("left", "right")}
        room = {w: _reach_room(np.array(v)) for w, v in wide.items()}
        best = max(room, key=lambda w: room[w])
        behaviours[f"wide_{best}"] = wide[best]
        names.append(f"wide_{best}")
    return {
        "name": f"franka_{seed}",
        "dim": 3,
        "start": pick,
        "goal": place,
        "goal_tolerance": 0.02,
        "obstacles": [obstacle, dict(_TABLE)],
        "franka": dict(
            _FRANKA,
            duration=rng.uniform(4.0, 6.0),
            n_samples=int(rng.integers(75, 116)),
            behaviours={b: np.array(behaviours[b]) for b in names},
        ),
        "generated": {"kind": "franka", "seed": seed, "unit": 1.0, "behaviours": names},
    }


def _franka2_raw(rng: np.random.Generator, seed: int) -> dict[str, Any] | None:
    """A pick-and-place layout with two obstacles in a row on the carry, each passed on its own side.

    The obstacles (70 % of the one-obstacle sizes) stand a quarter to two fifths and three
    fifths to three quarters of the way; a behaviour passes each on the left or the right
    (``left-right``: left of the first, right of the second), 2 to 4 of the 4 ways. None if
    the two obstacles' via points would overlap along the carry.
    """
    pick, place, e, side = _franka_carry(rng)
    mids = [pick + rng.uniform(*f) * (place - pick) for f in ((0.25, 0.4), (0.6, 0.75))]
    obstacles = [_franka_obstacle(rng, m, f"obstacle{i}", 0.7)[0] for i, m in enumerate(mids)]
    ways = [
        {
            "left": _franka_around(rng, o, e, side, rng.uniform(0.10, 0.13)),
            "right": _franka_around(rng, o, e, -side, rng.uniform(0.10, 0.13)),
        }
        for o in obstacles
    ]
    # the first obstacle's last via point must come well before the second's first
    last = max(float((v[-1] - pick) @ e) for v in ways[0].values())
    first = min(float((v[0] - pick) @ e) for v in ways[1].values())
    if first - last < 0.04:
        return None
    combos = [(a, b) for a in ("left", "right") for b in ("left", "right")]
    picked = rng.choice(len(combos), size=int(rng.integers(2, 5)), replace=False)
    names = [f"{combos[j][0]}-{combos[j][1]}" for j in sorted(picked)]
    behaviours = {
        f"{a}-{b}": np.array(ways[0][a] + ways[1][b]) for a, b in combos if f"{a}-{b}" in names
    }
    return {
        "name": f"franka2_{seed}",
        "dim": 3,
        "start": pick,
        "goal": place,
        "goal_tolerance": 0.02,
        "obstacles": [*obstacles, dict(_TABLE)],
        "franka": dict(
            _FRANKA,
            duration=rng.uniform(5.0, 7.0),
            n_samples=int(rng.integers(90, 131)),
            behaviours={b: behaviours[b] for b in names},
        ),
        "generated": {"kind": "franka2", "seed": seed, "unit": 1.0, "behaviours": names},
    }


def _franka_case(kind: str, seed: int, n_per_behaviour: int) -> Case:
    from models.franka.demos import DemoConfig, generate_franka_demo_paths, make_franka_world
    from models.franka.ik import solve_ik, solve_ik_path
    from models.franka.task import franka_task

    robot = _panda()
    draw = _franka_raw if kind == "franka" else _franka2_raw
    for attempt in range(1, _MAX_ATTEMPTS[kind] + 1):
        rng = np.random.default_rng([_KIND_CODE[kind], seed, attempt])
        raw = draw(rng, seed)
        if raw is None:
            continue
        scene = _parse_generated(raw)
        task = franka_task(scene)
        model = robot[0]
        targets = [task.pick, task.place, *np.vstack(list(task.behaviours.values()))]
        if _reach_room(np.array(targets)) < 0:
            continue
        ik = [
            solve_ik(model, p, task.R_WT, finger_opening=task.finger_opening) for p in targets[:2]
        ]
        if not all(r.success for r in ik):
            continue  # pick or place out of reach with the grasp orientation
        if not all(
            solve_ik(
                model, p, task.R_WT, q_init=ik[0].q, finger_opening=task.finger_opening
            ).success
            for p in targets[2:]
        ):
            continue
        world = make_franka_world(scene, task, robot=robot)
        try:
            drawn = generate_franka_demo_paths(
                scene, n_per_behaviour, rng, DemoConfig(max_attempts=8), world=world
            )
        except RuntimeError:
            continue  # a behaviour could not be demonstrated collision-free
        average = average_path(drawn.demos, task.n_samples)
        path = solve_ik_path(
            model, average.x, task.R_WT, q_start=ik[0].q, finger_opening=task.finger_opening
        )
        if not path.success:
            continue  # the average must be executable, and collide
        if world.check_path(path.q_path).first_contact is None:
            continue
        names = tuple(task.behaviours)
        demos = DemoSet(drawn.demos.demos, f"<{scene.name} demonstrations>")
        return Case(kind, seed, 1.0, len(names), scene, demos, drawn.times, names, attempt)
    raise RuntimeError(
        f"no {kind} scene for seed {seed} passed the verification in {_MAX_ATTEMPTS[kind]} attempts"
    )


# --------------------------------------------------------------------------- files


def _toml_value(v: Any) -> str:
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            raise ValueError(f"cannot write a non-finite number ({v}) to a scene")
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_table(prefix: str, table: dict[str, Any], lines: list[str]) -> None:
    tables = {k: v for k, v in table.items() if isinstance(v, dict)}
    arrays = {
        k: v
        for k, v in table.items()
        if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)
    }
    for k, v in table.items():
        if k not in tables and k not in arrays:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, rows in arrays.items():
        for row in rows:
            lines += ["", f"[[{prefix}{k}]]"]
            _toml_table(f"{prefix}{k}.", row, lines)
    for k, sub in tables.items():
        lines += ["", f"[{prefix}{k}]"]
        _toml_table(f"{prefix}{k}.", sub, lines)


def scene_toml(raw: dict[str, Any] | Scene) -> str:
    """The TOML text of a scene (the format of :mod:`negfb_control.scene`), numbers written exactly.

    Numbers are written by ``repr``, so that the text reads back to the same values.

    Parameters
    ----------
    raw
        A scene table (as ``tomllib`` would give it; arrays may be numpy) or a ``Scene``
        (its extra tables, e.g. ``[franka]``, kept).

    Returns
    -------
    str
        The text, headed by a comment naming the generated case.
    """
    if isinstance(raw, Scene):
        scene = raw
        raw = {
            "name": scene.name,
            "dim": scene.dim,
            "start": scene.start,
            "goal": scene.goal,
            "goal_tolerance": scene.goal_tolerance,
            "robot_radius": scene.robot_radius,
            "obstacles": [_obstacle_table(o, 1.0) for o in scene.obstacles],
            **scene.extra,
        }
    generated = raw.get("generated", {})
    lines = [
        f"# A generated scene (models.scene_family): kind {generated.get('kind', '?')}, "
        f"seed {generated.get('seed', '?')}, unit factor {generated.get('unit', '?')}."
    ]
    _toml_table("", raw, lines)
    return "\n".join(lines) + "\n"


def write_case(case: Case, folder: str | Path, root: str | Path | None = None) -> tuple[Path, Path]:
    """Write ``scene.toml`` and ``demos.csv`` into ``folder``, for ``negfb feedback`` to reuse.

    The demonstrations are written with time stamps in seconds, labelled, so that
    ``negfb feedback --scene ... --demos ...`` can read them.

    Parameters
    ----------
    case
        A generated case.
    folder
        Created if missing; the two files in it are replaced.
    root
        The output folder both files must resolve inside (:mod:`negfb_control.io`); None:
        not checked.

    Returns
    -------
    (Path, Path)
        The scene file and the demonstrations file.
    """
    from negfb_control.io import atomic_write_text

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    scene_path, demos_path = folder / "scene.toml", folder / "demos.csv"
    atomic_write_text(scene_path, scene_toml(case.scene), root)
    # the file format takes time stamps in seconds; its reader normalises them to phase
    save_demos(case.demos, demos_path, times=case.times, root=root)
    return scene_path, demos_path
