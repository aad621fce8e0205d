"""The Panda's collision world on python-fcl: robot, scene obstacles, table, carried object.

Geometry
--------
- Robot: the 10 collision STLs of ``example-robot-data`` as ``fcl.Convex`` (their convex
  hulls, checked convex: :func:`models.franka.meshes.load_convex_mesh`). Convex shapes give
  true signed distances (negative = penetration depth). The 8 finger boxes as ``fcl.Box``.
- Scene obstacles (:class:`negfb_control.scene.Obstacle`, axis-aligned ``box``,
  ``sphere``, ``cylinder`` along z), the table among them (by name, ``"table"``).
- An optional carried object, a box attached to the tool frame (:meth:`FrankaWorld.attach_box`).

Pairs checked: every robot geometry and the object against every obstacle (except the
base ``panda_link0`` against the table it stands on); self-collision for the 44 geometry
pairs the SRDF does not disable; the object against the arm links (not the hand and
fingers that hold it). The carried object may rest on the table: for that pair contact
counts only beyond ``WorldConfig.resting_tolerance`` of penetration.

Path check
----------
:meth:`FrankaWorld.check_path` is :func:`models.franka.path_check.check_path`: the
interpolated path, checked with the spacing guarantee explained there, using this world's
sphere bounds (:meth:`FrankaWorld._lower_bounds`), reach bounds and exact distances.
Single configurations (:meth:`FrankaWorld.check_configuration`) are posed by Pinocchio.

Every FCL call is guarded: an exception from it (python-fcl turns a C++ exception of a
shape's constructor into ``RuntimeError``), or a distance that is not finite, becomes an
:class:`models.franka.path_check.FCLError` naming the geometry or pair, which the path
check records as a result
(status ``"check_error"``). python-fcl 0.7 does not declare ``fcl::distance`` as throwing,
so a C++ exception inside it would end the process before Python sees it; only a
binding that declares it (``except +``) would let it reach this guard.

Public API (for ``planners`` and ``sims``)
------------------------------------------
:class:`WorldConfig`, :class:`FrankaWorld` (``from_scene``, ``attach_box``, ``detach``,
``tool_positions``, ``body_names``,
``check_configuration`` -> :class:`ConfigurationCheck`, ``check_path`` ->
:class:`models.franka.path_check.PathCheckResult`, ``displacement_bound``),
:func:`obstacle_geometry`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import fcl
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from models.franka.fk import JointChain
from models.franka.limits import DEFAULT_FINGER_OPENING
from models.franka.meshes import load_convex_mesh
from models.franka.path_check import FCLError, PathCheckResult, check_path
from models.franka.robot import N_ARM, load_panda, validate_configuration
from negfb_control.scene import Obstacle, Scene

__all__ = [
    "WorldConfig",
    "ConfigurationCheck",
    "FrankaWorld",
    "obstacle_geometry",
]


_T = TypeVar("_T")


def _fcl(what: str, call: Callable[..., _T], *args: Any) -> _T:
    """``call(*args)``, an FCL call; an exception from it becomes an :class:`FCLError`.

    The error says ``what`` was being done.
    """
    try:
        return call(*args)
    except Exception as exc:
        raise FCLError(f"FCL failed to {what}: {type(exc).__name__}: {exc}") from exc


@dataclass(frozen=True)
class WorldConfig:
    """Settings of the collision world.

    Parameters
    ----------
    max_displacement
        Largest motion (m) of any robot or object point between consecutive configurations
        of the broad phase (the spacing of the path check).
    resolution
        Finest refinement (m): contacts shallower than this may be missed.
    resting_tolerance
        Penetration (m) allowed between the carried object and a support (the table).
    finger_opening
        Finger joint value (m) used for 7-DoF configurations.
    supports
        Names of obstacles the carried object may rest on.
    allowed
        (body, obstacle) name pairs never checked (the base stands on the table).
    object_ignored_links
        Links the carried object may touch (the hand and fingers holding it).
    self_collision
        Check the SRDF's remaining self-collision pairs.
    stop_at_first_contact
        Compute nothing beyond the first configuration found in contact: the first contact
        is the same, ``min_distance`` then covers the path up to it (faster on colliding
        paths; what an executor needs).
    convex_hulls
        Take each collision mesh's convex hull, which contains it (a contact is never
        missed, a near miss may count as one), instead of refusing a mesh that is not
        convex. The Panda's meshes are convex; the FR3's (``models.franka.fr3``) are not.
    """

    max_displacement: float = 0.01
    resolution: float = 1e-4
    resting_tolerance: float = 2e-3
    finger_opening: float = DEFAULT_FINGER_OPENING
    supports: tuple[str, ...] = ("table",)
    allowed: tuple[tuple[str, str], ...] = (("panda_link0", "table"),)
    object_ignored_links: tuple[str, ...] = ("panda_hand", "panda_leftfinger", "panda_rightfinger")
    self_collision: bool = True
    stop_at_first_contact: bool = False
    convex_hulls: bool = False

    def __post_init__(self) -> None:
        if not self.max_displacement > 0:
            raise ValueError(
                f"WorldConfig.max_displacement must be positive, got {self.max_displacement}"
            )
        if not 0 < self.resolution <= self.max_displacement:
            raise ValueError("WorldConfig.resolution must be in (0, max_displacement]")
        if self.resting_tolerance < 0:
            raise ValueError("WorldConfig.resting_tolerance must be non-negative")


@dataclass
class ConfigurationCheck:
    """All pairs at one configuration: the contacts and the closest approach to obstacles.

    ``contacts`` are the pairs at distance < 0 (resting pairs beyond the tolerance),
    ``min_distance`` is the smallest distance to obstacles (m; resting pairs excluded),
    with its pair.
    """

    in_collision: bool
    contacts: list[tuple[str, str, float]]
    min_distance: float
    min_pair: tuple[str, str]
    distances: dict[tuple[str, str], float]


def obstacle_geometry(obstacle: Obstacle) -> fcl.CollisionGeometry:
    """The FCL shape of a scene obstacle (3-D only).

    Raises
    ------
    ValueError
        For an unknown shape, a 2-D obstacle or a missing size.
    FCLError
        If FCL cannot make the shape.
    """
    c = np.asarray(obstacle.center, dtype=float)
    if c.shape != (3,):
        raise ValueError(
            f"obstacle {obstacle.name!r}: the Franka world is 3-D, got center {c.tolist()}"
        )
    if obstacle.shape == "box":
        if obstacle.size is None or np.shape(obstacle.size) != (3,):
            raise ValueError(f"obstacle {obstacle.name!r}: a box needs size (3,)")
        return _fcl(f"make the box {obstacle.name!r}", fcl.Box, *map(float, obstacle.size))
    if obstacle.shape == "sphere":
        if obstacle.radius is None:
            raise ValueError(f"obstacle {obstacle.name!r}: a sphere needs a radius")
        return _fcl(f"make the sphere {obstacle.name!r}", fcl.Sphere, float(obstacle.radius))
    if obstacle.shape == "cylinder":
        if obstacle.radius is None or obstacle.height is None:
            raise ValueError(f"obstacle {obstacle.name!r}: a cylinder needs radius and height")
        return _fcl(
            f"make the cylinder {obstacle.name!r}",
            fcl.Cylinder,
            float(obstacle.radius),
            float(obstacle.height),
        )
    raise ValueError(
        f"obstacle {obstacle.name!r}: unknown shape {obstacle.shape!r}; expected box, sphere or cylinder"
    )


def _convex(V: NDArray, F: NDArray) -> fcl.Convex:
    faces = np.hstack([np.full((len(F), 1), 3), F]).ravel()
    return fcl.Convex(np.ascontiguousarray(V), len(F), faces)


def _box_vertices(size: NDArray) -> NDArray:
    h = np.asarray(size, dtype=float) / 2
    return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h


def _covering_spheres(V: NDArray, F: NDArray | None, n_max: int = 4) -> tuple[NDArray, NDArray]:
    """Spheres (centres (k, 3), radii (k,)) whose union contains the convex hull of ``V``.

    The hull is cut into slabs along its longest extent and each slab (its vertices plus
    the hull edges' crossings of the slab planes) is bounded by one sphere.
    """
    lo, hi = V.min(axis=0), V.max(axis=0)
    ext = hi - lo
    order = np.argsort(ext)[::-1]
    a = int(order[0])
    k = (
        1
        if F is None
        else int(min(n_max, max(1, math.ceil(ext[a] / max(ext[order[1]], 1e-9) - 0.25))))
    )
    cuts = np.linspace(lo[a], hi[a], k + 1)
    if F is not None:
        edges = np.unique(
            np.sort(np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0
        )
        P0, P1 = V[edges[:, 0]], V[edges[:, 1]]
    centres, radii = [], []
    for i in range(k):
        lo_c, hi_c = cuts[i], cuts[i + 1]
        pts = [V[(V[:, a] >= lo_c - 1e-12) & (V[:, a] <= hi_c + 1e-12)]]
        if F is not None:
            for c in (lo_c, hi_c):
                d0, d1 = P0[:, a] - c, P1[:, a] - c
                cross = d0 * d1 < 0
                u = d0[cross] / (d0[cross] - d1[cross])
                pts.append(P0[cross] + u[:, None] * (P1[cross] - P0[cross]))
        P = np.vstack(pts)
        centre = (P.min(axis=0) + P.max(axis=0)) / 2
        centres.append(centre)
        radii.append(np.linalg.norm(P - centre, axis=1).max() * (1 + 1e-9) + 1e-9)
    return np.array(centres), np.array(radii)


@dataclass
class _Body:
    name: str  # link name, or the object's name
    geom_name: str
    obj: fcl.CollisionObject
    joint: int  # parent joint index in the pin.Model
    X_JB: NDArray  # (4, 4) pose of the geometry in its joint frame
    vertices: NDArray  # (n, 3) in the geometry frame (for the displacement bound and tests)
    sphere_centres: NDArray  # (k, 3) in the joint frame
    sphere_radii: NDArray  # (k,)
    is_object: bool = False


_SIGNED = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)


def _fcl_transform(X: NDArray) -> fcl.Transform:
    return fcl.Transform(np.ascontiguousarray(X[:3, :3]), np.ascontiguousarray(X[:3, 3]))


class FrankaWorld:
    """The Panda, the scene's obstacles and an optional carried object, in python-fcl.

    Parameters
    ----------
    obstacles
        3-D scene obstacles (the table among them, by name).
    config
        :class:`WorldConfig`.
    robot
        ``(model, collision_model, visual_model)`` from :func:`models.franka.robot.load_panda`
        (loaded if omitted).
    """

    def __init__(
        self,
        obstacles: tuple[Obstacle, ...] | list[Obstacle],
        config: WorldConfig | None = None,
        robot: tuple[pin.Model, pin.GeometryModel, pin.GeometryModel] | None = None,
    ) -> None:
        self.config = config or WorldConfig()
        self.model, self.collision_model, _ = robot or load_panda()
        self.data = self.model.createData()
        self.chain = JointChain(self.model)
        self.tool_id = self.model.getFrameId("tool")
        self.obstacles = tuple(obstacles)
        names = [o.name for o in self.obstacles]
        if len(set(names)) != len(names):
            raise ValueError(f"obstacle names must be unique, got {names}")
        self._obstacle_objs = []
        for o in self.obstacles:
            what = f"place the obstacle {o.name!r}"
            X_WO = _fcl(what, fcl.Transform, np.asarray(o.center, dtype=float))
            self._obstacle_objs.append(_fcl(what, fcl.CollisionObject, obstacle_geometry(o), X_WO))
        self.robot_bodies: list[_Body] = []
        for g in self.collision_model.geometryObjects:
            link = self.model.frames[g.parentFrame].name
            geo = g.geometry
            if type(geo).__name__ == "Box":
                size = 2 * np.asarray(geo.halfSide, dtype=float)
                V, F = _box_vertices(size), None
                shape: fcl.CollisionGeometry = _fcl(f"make the box of {g.name}", fcl.Box, *size)
            elif g.meshPath:
                V, F = load_convex_mesh(g.meshPath, g.meshScale, self.config.convex_hulls)
                shape = _fcl(f"make the convex mesh of {g.name}", _convex, V, F)
            else:
                raise ValueError(f"unsupported collision geometry {g.name} ({type(geo).__name__})")
            X_JB = g.placement.homogeneous.copy()
            self.robot_bodies.append(
                self._make_body(link, g.name, shape, int(g.parentJoint), X_JB, V, F)
            )
        self._self_pairs = []
        if self.config.self_collision:
            for p in self.collision_model.collisionPairs:
                self._self_pairs.append((int(p.first), int(p.second)))
        self.object: _Body | None = None
        self._build_pairs()

    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        config: WorldConfig | None = None,
        robot: tuple[pin.Model, pin.GeometryModel, pin.GeometryModel] | None = None,
    ) -> FrankaWorld:
        """The world of a 3-D scene (all its obstacles, the table among them)."""
        if scene.dim != 3:
            raise ValueError(
                f"scene {scene.name!r} has dim = {scene.dim}; the Franka world needs dim = 3"
            )
        return cls(scene.obstacles, config, robot)

    # ------------------------------------------------------------------ construction
    def _make_body(
        self,
        name: str,
        geom_name: str,
        shape: fcl.CollisionGeometry,
        joint: int,
        X_JB: NDArray,
        V: NDArray,
        F: NDArray | None,
        is_object: bool = False,
    ) -> _Body:
        c, r = _covering_spheres(V, F)
        c_J = c @ X_JB[:3, :3].T + X_JB[:3, 3]
        what = f"make the collision object {geom_name!r}"
        obj = _fcl(what, fcl.CollisionObject, shape, _fcl(what, fcl.Transform))
        return _Body(name, geom_name, obj, joint, X_JB, np.asarray(V), c_J, r, is_object)

    def attach_box(
        self, size: NDArray[np.float64], X_TO: NDArray[np.float64] | None = None, name: str = "cube"
    ) -> None:
        """Attach a box of edge lengths ``size`` (3,), m, at pose ``X_TO`` (4, 4) in the tool frame.

        By default the box is centred on the tool point, its axes aligned with the tool's.
        """
        size = np.asarray(size, dtype=float)
        if size.shape != (3,) or np.any(size <= 0) or not np.all(np.isfinite(size)):
            raise ValueError(f"a carried box has three positive edge lengths, got {size!r}")
        X_TO = np.eye(4) if X_TO is None else np.asarray(X_TO, dtype=float)
        if name in {o.name for o in self.obstacles} or name in {b.name for b in self.robot_bodies}:
            raise ValueError(f"the carried object's name {name!r} is already used")
        f = self.model.frames[self.tool_id]
        X_JO = f.placement.homogeneous @ X_TO
        box = _fcl(f"make the carried box {name!r}", fcl.Box, *size)
        self.object = self._make_body(
            name, name, box, int(f.parentJoint), X_JO, _box_vertices(size), None, is_object=True
        )
        self.object_size = size
        self._build_pairs()

    def detach(self) -> None:
        """Remove the carried object."""
        self.object = None
        self._build_pairs()

    @property
    def bodies(self) -> list[_Body]:
        """Robot geometries, then the carried object if any (index order of the pairs)."""
        return self._bodies

    def _build_pairs(self) -> None:
        cfg = self.config
        self._bodies = self.robot_bodies + ([self.object] if self.object is not None else [])
        bodies = self._bodies
        allowed = {tuple(p) for p in cfg.allowed}
        # obstacle pairs: (body index, obstacle index, shift)
        obs_pairs = []
        for bi, b in enumerate(bodies):
            for oi, o in enumerate(self.obstacles):
                if (b.name, o.name) in allowed:
                    continue
                shift = cfg.resting_tolerance if (b.is_object and o.name in cfg.supports) else 0.0
                obs_pairs.append((bi, oi, shift))
        self._obs_a = np.array([p[0] for p in obs_pairs], dtype=int)
        self._obs_o = np.array([p[1] for p in obs_pairs], dtype=int)
        self._obs_shift = np.array([p[2] for p in obs_pairs], dtype=float)
        self._obs_resting = self._obs_shift > 0
        pairs = list(self._self_pairs)
        if self.object is not None:
            oi = len(bodies) - 1
            for bi, b in enumerate(self.robot_bodies):
                if b.name not in cfg.object_ignored_links:
                    pairs.append((bi, oi))
        self._self_a = np.array([p[0] for p in pairs], dtype=int)
        self._self_b = np.array([p[1] for p in pairs], dtype=int)
        # spheres
        self._sph_body = np.concatenate(
            [np.full(len(b.sphere_radii), i) for i, b in enumerate(bodies)]
        )
        self._sph_joint = np.array([bodies[i].joint for i in self._sph_body])
        self._sph_c = np.vstack([b.sphere_centres for b in bodies])
        self._sph_r = np.concatenate([b.sphere_radii for b in bodies])
        # sphere-pair index arrays for the self pairs
        sa, sb, pid = [], [], []
        for k, (a, b) in enumerate(zip(self._self_a, self._self_b, strict=True)):
            ia, ib = np.flatnonzero(self._sph_body == a), np.flatnonzero(self._sph_body == b)
            A, B = np.meshgrid(ia, ib, indexing="ij")
            sa.append(A.ravel())
            sb.append(B.ravel())
            pid.append(np.full(A.size, k))
        self._sp_a = np.concatenate(sa) if sa else np.zeros(0, int)
        self._sp_b = np.concatenate(sb) if sb else np.zeros(0, int)
        self._sp_id = np.concatenate(pid) if pid else np.zeros(0, int)
        self._sph_r_pair = self._sph_r[self._sp_a] + self._sph_r[self._sp_b]
        self._sp_starts = (
            np.flatnonzero(np.r_[True, np.diff(self._sp_id) != 0])
            if len(self._sp_id)
            else np.zeros(0, int)
        )
        self._R = self._reach_bounds()

    def _reach_bounds(self) -> NDArray[np.float64]:
        """``R[b, i]`` (n_bodies, nq): motion of any point of body b per unit of q_i."""
        model = self.model
        bodies = self.bodies
        R = np.zeros((len(bodies), model.nq))
        specs = self.chain.specs
        for bi, b in enumerate(bodies):
            V_J = b.vertices @ b.X_JB[:3, :3].T + b.X_JB[:3, 3]
            r_local = float(np.linalg.norm(V_J, axis=1).max())
            # walk from the body's joint to the root, accumulating the chain length
            j = b.joint
            length = r_local
            while j > 0:
                s = specs[j - 1]
                if s.kind == "revolute":
                    R[bi, s.idx_q] = length
                else:
                    R[bi, s.idx_q] = 1.0
                    qmax = max(
                        abs(model.lowerPositionLimit[s.idx_q]),
                        abs(model.upperPositionLimit[s.idx_q]),
                    )
                    length += qmax
                length += float(np.linalg.norm(s.placement[:3, 3]))
                j = s.parent
        return R

    # ------------------------------------------------------------------ queries
    def displacement_bound(
        self, q_a: NDArray[np.float64], q_b: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Bound (m) on how far any point of each body moves from ``q_a`` to ``q_b``, (n_bodies,).

        The motion is the straight joint-space segment between the two (full or arm
        configurations).
        """
        qa = validate_configuration(self.model, q_a, self.config.finger_opening, tolerance=np.inf)
        qb = validate_configuration(self.model, q_b, self.config.finger_opening, tolerance=np.inf)
        return self._R @ np.abs(qb - qa)

    def body_names(self) -> list[str]:
        """Names of the collision bodies in index order: the links', then an attached object's."""
        return [b.name for b in self.bodies]

    def _poses(self, X_J: NDArray, idx: list[int] | NDArray) -> NDArray:
        return np.stack([X_J[self.bodies[i].joint] @ self.bodies[i].X_JB for i in idx])

    def _pair_names(self, pair: tuple[str, int, int]) -> str:
        kind, i, j = pair
        other = self.obstacles[j].name if kind == "o" else self.bodies[j].name
        return f"{self.bodies[i].name} and {other}"

    def _exact(self, X_J: NDArray, pair: tuple[str, int, int]) -> tuple[float, NDArray]:
        """Signed distance and witness point on the body, for one pair at joint poses ``X_J``.

        The pair is an obstacle pair ``("o", body, obstacle)`` or a self pair
        ``("s", body, body)``.

        Raises
        ------
        FCLError
            If FCL raises, or its distance is not finite.
        """
        kind, i, j = pair
        bodies = self.bodies
        a = bodies[i]
        try:
            a.obj.setTransform(_fcl_transform(X_J[a.joint] @ a.X_JB))
            if kind == "o":
                other = self._obstacle_objs[j]
            else:
                b = bodies[j]
                b.obj.setTransform(_fcl_transform(X_J[b.joint] @ b.X_JB))
                other = b.obj
            res = fcl.DistanceResult()
            d = fcl.distance(a.obj, other, _SIGNED, res)
            witness = np.asarray(res.nearest_points[0], dtype=float)
        except Exception as exc:
            raise FCLError(
                f"FCL failed on {self._pair_names(pair)}: {type(exc).__name__}: {exc}"
            ) from exc
        if not math.isfinite(d):
            raise FCLError(f"FCL gave a distance of {d} between {self._pair_names(pair)}")
        return float(d), witness

    def check_configuration(self, q: NDArray[np.float64]) -> ConfigurationCheck:
        """Every pair's exact signed distance at ``q`` (7,) or (9,), posed by Pinocchio.

        Raises
        ------
        models.franka.robot.ConfigurationError
            For a configuration of the wrong length, not finite, or outside the limits.
        FCLError
            If FCL fails on a pair (the message names it).
        """
        qf = validate_configuration(self.model, q, self.config.finger_opening)
        pin.forwardKinematics(self.model, self.data, qf)
        X_J = np.stack([M.homogeneous for M in self.data.oMi])
        distances: dict[tuple[str, str], float] = {}
        contacts = []
        best, best_pair = math.inf, ("", "")
        bodies = self.bodies
        for a, o, shift in zip(self._obs_a, self._obs_o, self._obs_shift, strict=True):
            d, _ = self._exact(X_J, ("o", int(a), int(o)))
            key = (bodies[a].name, self.obstacles[o].name)
            distances[key] = min(d, distances.get(key, math.inf))
            if d + shift < 0:
                contacts.append((*key, d))
            if shift == 0 and d < best:
                best, best_pair = d, key
        for a, b in zip(self._self_a, self._self_b, strict=True):
            d, _ = self._exact(X_J, ("s", int(a), int(b)))
            key = (bodies[a].name, bodies[b].name)
            distances[key] = min(d, distances.get(key, math.inf))
            if d < 0:
                contacts.append((*key, d))
        return ConfigurationCheck(bool(contacts), contacts, best, best_pair, distances)

    # ------------------------------------------------------------------ path check
    def _lower_bounds(self, X: NDArray) -> tuple[NDArray, NDArray]:
        """Sphere lower bounds (n_cfg, n_obs_pairs) (shift added) and (n_cfg, n_self_pairs)."""
        n = len(X)
        Xs = X[:, self._sph_joint]  # (n, S, 4, 4)
        C = (
            np.einsum("nsij,sj->nsi", Xs[:, :, :3, :3], self._sph_c, optimize=False)
            + Xs[:, :, :3, 3]
        )  # (n, S, 3)
        lb_bo = np.empty((n, len(self.bodies), len(self.obstacles)))
        starts = self._body_starts()
        for oi, o in enumerate(self.obstacles):
            d = _sdf(o, C) - self._sph_r
            lb_bo[:, :, oi] = np.minimum.reduceat(d, starts, axis=1)
        lb_obs = lb_bo[:, self._obs_a, self._obs_o] + self._obs_shift
        if len(self._sp_id):
            Ct = np.ascontiguousarray(C.transpose(2, 0, 1))  # (3, n, S)
            dx = Ct[:, :, self._sp_a] - Ct[:, :, self._sp_b]
            dd = np.sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]) - self._sph_r_pair
            lb_self = np.minimum.reduceat(dd, self._sp_starts, axis=1)
        else:
            lb_self = np.zeros((n, 0))
        return lb_obs, lb_self

    def _body_starts(self) -> NDArray:
        return np.flatnonzero(np.r_[True, np.diff(self._sph_body) != 0])

    def check_path(
        self,
        q_path: NDArray[np.float64],
        times: NDArray[np.float64] | None = None,
    ) -> PathCheckResult:
        """Check the joint path ``q_path`` (n, 7) or (n, 9), linearly interpolated.

        See :func:`models.franka.path_check.check_path` (parameters, result, guarantee).
        """
        return check_path(self, q_path, times)

    def tool_positions(self, q_path: NDArray[np.float64]) -> NDArray[np.float64]:
        """Tool positions ``p_WT`` (n, 3) along a joint path (n, 7) or (n, 9)."""
        Q = np.atleast_2d(np.asarray(q_path, dtype=float))
        if Q.shape[1] == N_ARM:
            Q = np.hstack([Q, np.full((len(Q), self.model.nq - N_ARM), self.config.finger_opening)])
        return self.chain.frame_poses(Q, ["tool"])[:, 0, :3, 3]


def _sdf(o: Obstacle, P: NDArray) -> NDArray:
    """Signed distance from points ``P`` (..., 3) to an axis-aligned obstacle (closed form).

    Written per coordinate: numpy reduces a short last axis slowly.
    """
    c = np.asarray(o.center, dtype=float)
    x, y, z = P[..., 0] - c[0], P[..., 1] - c[1], P[..., 2] - c[2]
    if o.shape == "sphere":
        assert o.radius is not None, "a sphere has a radius"
        return np.sqrt(x * x + y * y + z * z) - float(o.radius)
    if o.shape == "box":
        h = np.asarray(o.size, dtype=float) / 2
        qx, qy, qz = np.abs(x) - h[0], np.abs(y) - h[1], np.abs(z) - h[2]
        ox, oy, oz = np.maximum(qx, 0.0), np.maximum(qy, 0.0), np.maximum(qz, 0.0)
        return np.sqrt(ox * ox + oy * oy + oz * oz) + np.minimum(
            np.maximum(np.maximum(qx, qy), qz), 0.0
        )
    if o.shape == "cylinder":
        assert o.radius is not None and o.height is not None, "a 3-D cylinder has both"
        radial = np.sqrt(x * x + y * y) - float(o.radius)
        axial = np.abs(z) - float(o.height) / 2
        return np.hypot(np.maximum(radial, 0.0), np.maximum(axial, 0.0)) + np.minimum(
            np.maximum(radial, axial), 0.0
        )
    raise ValueError(f"obstacle {o.name!r}: unknown shape {o.shape!r}")
