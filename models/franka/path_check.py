"""Path check of the Panda's collision world: whether a linearly interpolated joint path is free.

Spacing (the guarantee)
-----------------------
A joint path is piecewise linear between samples. For a joint step ``dq`` no point of a
body ``b`` moves more than ``D_b(dq) = sum_j R_bj |dq_j|``, where ``R_bj`` bounds the
distance from joint ``j``'s origin to any point of ``b`` (triangle inequality along the
chain; 1 for a prismatic joint). Each segment is split so that ``max_b D_b <=
WorldConfig.max_displacement`` (default 1 cm) between consecutive checked configurations.
Along a sub-segment of bound ``D`` the distance of a pair cannot drop below
``max(c_0 - u D, c_1 - (1 - u) D)``, so the pair is certified free when ``c_0 + c_1 > D``
(``> D_a + D_b`` for two moving bodies), with ``c`` a lower bound on its distance at the
ends: first bounding spheres (closed form, vectorised over all configurations); then, in
path order, exact FCL distances where the spheres do not suffice, each of which also
bounds the neighbouring configurations (``d - |cumulative D|``, conservative advancement);
then bisection with exact distances down to ``WorldConfig.resolution``. Hence nothing is
skipped: a contact deeper than ``resolution`` (default 0.1 mm) anywhere along the
interpolated path is found. The first contact is bisected to where it begins.

The configurations are posed by :class:`models.franka.fk.JointChain`, Pinocchio's kinematics
composed in numpy (tested equal to ``pinocchio.updateGeometryPlacements`` to 1e-12 m).
The geometry, the pair index arrays, the sphere bounds and the exact distances are the
world's (:class:`models.franka.world.FrankaWorld`, whose ``check_path`` calls
:func:`check_path`); this module only decides where to look. What it reads of the world is
:class:`CollisionWorld`, so that it needs nothing of the world's module, which builds on it.

An FCL failure during the check (an exception from the library, or a distance that is not
finite: the world raises :class:`FCLError`) is a recorded result, status ``"check_error"``
with the message, not a crash.

Public API: :func:`check_path` -> :class:`PathCheckResult` (``first_contact`` a
:class:`Contact`), :class:`CollisionWorld`, :class:`FCLError`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from models.franka.fk import JointChain
from models.franka.robot import N_ARM
from negfb_control.scene import Obstacle

__all__ = ["Contact", "PathCheckResult", "check_path", "CollisionWorld", "FCLError"]

Pair = tuple[str, int, int]
"""``("o", body, obstacle)`` or ``("s", body, body)``: indices into the world's bodies and
obstacles."""


class FCLError(RuntimeError):
    """FCL failed: it raised, or gave a distance that is not finite."""


class _Named(Protocol):
    @property
    def name(self) -> str: ...


class _CheckSettings(Protocol):
    """The settings the check reads (:class:`models.franka.world.WorldConfig`)."""

    @property
    def max_displacement(self) -> float: ...
    @property
    def resolution(self) -> float: ...
    @property
    def finger_opening(self) -> float: ...
    @property
    def stop_at_first_contact(self) -> bool: ...


class CollisionWorld(Protocol):
    """What :func:`check_path` reads of a collision world (:class:`models.franka.world.FrankaWorld`).

    Beside the public members, the world's own arrays and queries: the pair index arrays
    (``_obs_a``, ``_obs_o`` the body and obstacle of each obstacle pair, ``_obs_shift`` its
    resting tolerance, ``_obs_resting`` whether it has one; ``_self_a``, ``_self_b`` the
    bodies of each self pair), the reach bounds ``_R`` (n_bodies, nq), the sphere lower
    bounds at joint poses (``_lower_bounds``) and the exact distance of one pair
    (``_exact``, which raises :class:`FCLError` when FCL fails).
    """

    @property
    def model(self) -> Any:
        """The Pinocchio model (its joint limits and names)."""
        ...

    @property
    def config(self) -> _CheckSettings:
        """The settings: spacing, resolution, finger opening, whether to stop at a contact."""
        ...

    @property
    def chain(self) -> JointChain:
        """The kinematics that pose the joints along the path."""
        ...

    @property
    def bodies(self) -> Sequence[_Named]:
        """The collision bodies, in the index order of the pairs."""
        ...

    @property
    def obstacles(self) -> Sequence[Obstacle]:
        """The scene's obstacles, in the index order of the pairs."""
        ...

    @property
    def _obs_a(self) -> NDArray[np.int_]: ...
    @property
    def _obs_o(self) -> NDArray[np.int_]: ...
    @property
    def _obs_shift(self) -> NDArray[np.float64]: ...
    @property
    def _obs_resting(self) -> NDArray[np.bool_]: ...
    @property
    def _self_a(self) -> NDArray[np.int_]: ...
    @property
    def _self_b(self) -> NDArray[np.int_]: ...
    @property
    def _R(self) -> NDArray[np.float64]: ...
    def _lower_bounds(self, X: NDArray) -> tuple[NDArray, NDArray]: ...
    def _exact(self, X_J: NDArray, pair: Pair) -> tuple[float, NDArray]: ...


@dataclass(frozen=True)
class Contact:
    """A contact (or the closest approach) between a body and an obstacle or another body.

    ``body`` is a link name or the object's name, ``other`` an obstacle name (or a link
    for self-collision); the contact is at path sample ``sample`` + ``fraction`` of the
    way to the next one, time ``t`` (the path's time units). ``distance`` is signed (m,
    negative = penetration depth); ``point`` the tool position ``p_WT`` (3,) at that
    instant; ``witness`` the nearest point on the body.
    """

    body: str
    other: str
    kind: str  # "obstacle" | "self"
    sample: int
    fraction: float
    t: float
    distance: float
    point: NDArray[np.float64]
    witness: NDArray[np.float64]

    def as_where(self) -> dict[str, Any]:
        """The ``Outcome.where`` dictionary: obstacle, body, sample, t, point (+ extras)."""
        return {
            "obstacle": self.other,
            "body": self.body,
            "sample": self.sample,
            "t": self.t,
            "point": self.point.tolist(),
            "kind": self.kind,
            "fraction": self.fraction,
            "distance": self.distance,
            "witness": self.witness.tolist(),
        }


@dataclass
class PathCheckResult:
    """Verdict on a joint path.

    ``status``: ``"collision_free"``, ``"collision"`` (an obstacle), ``"self_collision"``,
    ``"joint_limit"`` (``message`` names the sample and joint; not checked further),
    ``"check_error"`` (FCL failed; ``message`` says on which pair and how).
    ``first_contact`` is the earliest contact along the path, located by bisection to
    1/4096 of a sub-segment (its ``distance`` is then about zero, just inside);
    ``min_distance`` (m) the smallest obstacle distance over the checked configurations
    (resting pairs excluded; up to the first contact with ``stop_at_first_contact``), at
    ``closest``. ``n_configurations`` counts the broad-phase configurations,
    ``n_exact`` the exact FCL distance queries.
    """

    success: bool
    status: str
    first_contact: Contact | None
    min_distance: float
    closest: Contact | None
    n_configurations: int = 0
    n_exact: int = 0
    time_s: float = 0.0
    message: str = ""
    timings: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------- the pieces


@dataclass(frozen=True)
class _PairGroup:
    """One kind of pair along the broad-phase configurations, with its distance bounds.

    ``kind`` is ``"o"`` (a body and an obstacle, pairs ``(a[p], b[p])``) or ``"s"`` (two
    bodies). ``lower`` (n_cfg, n_pairs) are the sphere lower bounds (``shift`` added: the
    resting tolerance), ``D`` (n_cfg - 1, n_pairs) the displacement bound of each
    sub-segment, ``cumD`` (n_cfg, n_pairs) its running sum, all in m.
    """

    kind: str
    lower: NDArray[np.float64]
    D: NDArray[np.float64]
    cumD: NDArray[np.float64]
    a: NDArray[np.int_]
    b: NDArray[np.int_]
    shift: NDArray[np.float64]

    def pair(self, p: int) -> Pair:
        return (self.kind, int(self.a[p]), int(self.b[p]))


@dataclass(frozen=True)
class _Hit:
    """A pair in contact (or, for the closest approach, nearest) at path parameter ``s``.

    ``s`` is the sample index + fraction. Also held: its ``pair``, resting ``shift`` (m),
    the broad-phase configuration ``config`` it was seen at (-1 if found by bisection
    inside a sub-segment), the signed ``distance`` (m) and the ``witness`` point on the
    body.
    """

    s: float
    pair: Pair
    shift: float
    config: int
    distance: float
    witness: NDArray[np.float64]


def _locate(n: int, s: float) -> tuple[int, int, float]:
    """Sample ``k``, next sample ``k1`` and fraction ``u`` of parameter ``s`` on ``n`` samples."""
    k = min(int(math.floor(s)), n - 1)
    return k, min(k + 1, n - 1), s - k


def _configuration_at(Q: NDArray, s: float) -> NDArray:
    """The linearly interpolated configuration at path parameter ``s``."""
    k, k1, u = _locate(len(Q), s)
    return Q[k] + u * (Q[k1] - Q[k])


class _ExactDistances:
    """Exact (FCL) distances along the path; counts queries.

    Cached at the broad-phase configurations (poses ``X`` (n_cfg, njoints, 4, 4)),
    computed afresh between them.
    """

    def __init__(self, world: CollisionWorld, X: NDArray) -> None:
        self.world, self.X = world, X
        self.cache: dict[tuple[int, Pair], tuple[float, NDArray]] = {}
        self.n_exact = 0

    def at_config(self, c: int, pair: Pair) -> tuple[float, NDArray]:
        key = (c, pair)
        if key not in self.cache:
            self.cache[key] = self.world._exact(self.X[c], pair)
            self.n_exact += 1
        return self.cache[key]

    def at_param(self, Q: NDArray, s: float, pair: Pair) -> tuple[float, NDArray]:
        X = self.world.chain.joint_poses(_configuration_at(Q, s)[None])[0]
        self.n_exact += 1
        return self.world._exact(X, pair)


def _validated_path(
    world: CollisionWorld, q_path: NDArray, times: NDArray | None
) -> tuple[NDArray, NDArray]:
    """The path as full configurations (n, nq) and its times (n,); ``ValueError`` if malformed."""
    Q = np.asarray(q_path, dtype=float)
    nq = world.model.nq
    if Q.ndim != 2 or Q.shape[1] not in (N_ARM, nq) or len(Q) < 1:
        raise ValueError(f"a joint path has shape (n, {N_ARM}) or (n, {nq}); got {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise ValueError("the joint path contains NaN or infinity")
    n = len(Q)
    if Q.shape[1] == N_ARM:
        Q = np.hstack([Q, np.full((n, nq - N_ARM), world.config.finger_opening)])
    T = np.linspace(0.0, 1.0, n) if times is None else np.asarray(times, dtype=float)
    if T.shape != (n,) or not np.all(np.isfinite(T)) or (n > 1 and np.any(np.diff(T) <= 0)):
        raise ValueError(f"times must be a strictly increasing finite array of shape ({n},)")
    return Q, T


def _joint_limit_violation(world: CollisionWorld, Q: NDArray) -> str:
    """The first sample and joint outside the limits, in words; ``""`` if none."""
    lo, hi = world.model.lowerPositionLimit, world.model.upperPositionLimit
    bad = (Q < lo - 1e-9) | (Q > hi + 1e-9)
    if not bad.any():
        return ""
    k, j = map(int, np.argwhere(bad)[0])
    return f"sample {k}: joint {world.model.names[j + 1]} = {Q[k, j]:.6g} outside [{lo[j]:.6g}, {hi[j]:.6g}]"


def _subsample(Q: NDArray, R: NDArray, max_displacement: float) -> tuple[NDArray, NDArray, NDArray]:
    """The broad-phase configurations: each segment split by the reach bounds ``R`` (n_bodies, nq).

    Each segment is split so that no point of any body moves more than
    ``max_displacement`` (m) between consecutive configurations.

    Returns the path parameter of each configuration ``s`` (n_cfg,), the configurations
    ``Qs`` (n_cfg, nq) and the displacement bound of each sub-segment per body ``D``
    (n_cfg - 1, n_bodies), m.
    """
    n = len(Q)
    dQ = np.abs(np.diff(Q, axis=0))
    D_seg = dQ @ R.T  # (n-1, n_bodies)
    n_sub = np.maximum(1, np.ceil(D_seg.max(axis=1, initial=0.0) / max_displacement).astype(int))
    seg = np.repeat(np.arange(n - 1), n_sub)
    frac = np.concatenate([np.arange(m) / m for m in n_sub]) if n > 1 else np.zeros(0)
    s_param = np.concatenate([seg + frac, [n - 1]])
    idx0 = np.minimum(np.floor(s_param).astype(int), n - 1)
    u = s_param - idx0
    idx1 = np.minimum(idx0 + 1, n - 1)
    Qs = Q[idx0] + u[:, None] * (Q[idx1] - Q[idx0])
    D_sub = (D_seg / n_sub[:, None])[seg] if n > 1 else np.zeros((0, R.shape[0]))
    return s_param, Qs, D_sub


def _pair_groups(
    world: CollisionWorld, lb_obs: NDArray, lb_self: NDArray, D_sub: NDArray
) -> list[_PairGroup]:
    """The obstacle pairs, then the self pairs (each only if there are any)."""
    groups = []
    for kind, lb, D, A, B in (
        ("o", lb_obs, D_sub[:, world._obs_a], world._obs_a, world._obs_o),
        (
            "s",
            lb_self,
            D_sub[:, world._self_a] + D_sub[:, world._self_b],
            world._self_a,
            world._self_b,
        ),
    ):
        if lb.shape[1] == 0:
            continue
        shift = world._obs_shift if kind == "o" else np.zeros(lb.shape[1])
        cumD = (
            np.vstack([np.zeros((1, lb.shape[1])), np.cumsum(D, axis=0)])
            if len(D)
            else np.zeros((1, lb.shape[1]))
        )
        groups.append(_PairGroup(kind, lb, D, cumD, A, B, shift))
    return groups


def _uncertified(groups: list[_PairGroup]) -> list[tuple[int, int, int]]:
    """``(sub-segment, group, pair)`` the sphere bounds do not certify, in path order."""
    items = []
    for k, g in enumerate(groups):
        if len(g.D):
            for c, p in zip(*np.nonzero(g.lower[:-1] + g.lower[1:] <= g.D), strict=True):
                items.append((int(c), k, int(p)))
        else:  # a single configuration: only the bounds at it
            for p in np.flatnonzero(g.lower[0] <= 0):
                items.append((0, k, int(p)))
    items.sort()
    return items


def _refine(
    exact: _ExactDistances,
    Q: NDArray,
    s0: float,
    s1: float,
    c0: float,
    c1: float,
    D: float,
    pair: Pair,
    shift: float,
    resolution: float,
) -> tuple[float, float, NDArray] | None:
    """Bisect a sub-segment whose ends are free but not certified.

    Returns the earliest contact ``(s, distance, witness)``, or None.
    """
    stack = [(s0, s1, c0, c1, D)]
    found: tuple[float, float, NDArray] | None = None
    while stack:
        a, b, ca_, cb, Dab = stack.pop()
        if ca_ + cb > Dab or Dab <= resolution:
            continue
        m = 0.5 * (a + b)
        d, w = exact.at_param(Q, m, pair)
        cm = d + shift
        if cm < 0:
            if found is None or m < found[0]:
                found = (m, d, w)
            continue
        # later half first on the stack so that the earlier half is processed first
        stack.append((m, b, cm, cb, Dab / 2))
        stack.append((a, m, ca_, cm, Dab / 2))
    return found


def _entry(exact: _ExactDistances, Q: NDArray, s_free: float, hit: _Hit, n_iter: int = 12) -> _Hit:
    """Bisect between a free parameter and a contact to where the contact begins.

    ``n_iter`` halvings: by default to 1/4096 of a sub-segment.
    """
    lo, hi = s_free, hit.s
    d_hit, w_hit = hit.distance, hit.witness
    for _ in range(n_iter):
        m = 0.5 * (lo + hi)
        d, w = exact.at_param(Q, m, hit.pair)
        if d + hit.shift < 0:
            hi, d_hit, w_hit = m, d, w
        else:
            lo = m
    return _Hit(hi, hit.pair, hit.shift, hit.config, d_hit, w_hit)


class _NarrowPhase:
    """Exact distances where the spheres do not certify a sub-segment, in path order.

    An exact distance ``d`` at configuration ``c`` bounds the distance further on by
    ``d - |cumD[c'] - cumD[c]|`` (conservative advancement), which certifies most of the
    following sub-segments; what stays uncertified between two free ends is bisected.
    With ``stop`` nothing beyond the first configuration in contact is looked at.
    """

    def __init__(
        self,
        exact: _ExactDistances,
        Q: NDArray,
        s_param: NDArray,
        groups: list[_PairGroup],
        stop: bool,
        resolution: float,
    ) -> None:
        self.exact, self.Q, self.s_param, self.groups = exact, Q, s_param, groups
        self.stop, self.resolution = stop, resolution
        self.hits: list[_Hit] = []
        self.last: dict[
            tuple[int, int], tuple[int, float]
        ] = {}  # (group, pair) -> (config, d + shift)
        self.c_stop = len(s_param)

    def distance(self, c: int, k: int, p: int) -> float:
        """The exact distance (shift added) of pair ``p`` of group ``k`` at configuration ``c``.

        Records a contact and the latest exact value.
        """
        g = self.groups[k]
        d, w = self.exact.at_config(c, g.pair(p))
        if d + g.shift[p] < 0:
            self.hits.append(_Hit(self.s_param[c], g.pair(p), float(g.shift[p]), c, d, w))
        if self.last.get((k, p), (-1, 0.0))[0] < c:
            self.last[(k, p)] = (c, d + g.shift[p])
        return d + g.shift[p]

    def bound(self, c: int, k: int, p: int) -> float:
        """A lower bound on that distance: the sphere bound, or the latest exact one advanced.

        The latest exact distance is advanced by the motion since (the distance is
        1-Lipschitz in it, both ways).
        """
        g = self.groups[k]
        b = g.lower[c, p]
        if (k, p) in self.last:
            ce, de = self.last[(k, p)]
            if ce == c:
                return de
            b = max(b, de - abs(g.cumD[c, p] - g.cumD[ce, p]))
        return b

    def run(self, items: list[tuple[int, int, int]]) -> None:
        for c, k, p in items:
            if c >= self.c_stop:
                break
            g = self.groups[k]
            if not len(g.D):
                if self.distance(c, k, p) < 0 and self.stop:
                    self.c_stop = c
                continue
            b0, b1 = self.bound(c, k, p), self.bound(c + 1, k, p)
            if b0 + b1 > g.D[c, p]:
                continue
            b1 = self.distance(c + 1, k, p)
            if b1 < 0 and self.stop:
                self.c_stop = min(self.c_stop, c + 1)
            if b0 + b1 > g.D[c, p]:
                continue
            b0 = self.distance(c, k, p)
            if b0 < 0 and self.stop:
                self.c_stop = min(self.c_stop, c)
            if b0 + b1 > g.D[c, p] or b0 < 0 or b1 < 0:
                continue
            pair, shift = g.pair(p), float(g.shift[p])
            found = _refine(
                self.exact,
                self.Q,
                self.s_param[c],
                self.s_param[c + 1],
                b0,
                b1,
                float(g.D[c, p]),
                pair,
                shift,
                self.resolution,
            )
            if found is not None:
                self.hits.append(_Hit(found[0], pair, shift, -1, found[1], found[2]))
                if self.stop:
                    self.c_stop = min(self.c_stop, c + 1)


def _closest_approach(
    world: CollisionWorld, lb_obs: NDArray, s_param: NDArray, c_stop: int, exact: _ExactDistances
) -> _Hit | None:
    """The smallest exact obstacle distance over configurations ``0 .. c_stop``.

    Resting pairs are excluded. Found by branch and bound on the sphere bounds; None
    without such pairs.
    """
    closest = None
    best = math.inf
    nonrest = np.flatnonzero(~world._obs_resting)
    if len(nonrest):
        L = lb_obs[: c_stop + 1, nonrest]
        order = np.argsort(L, axis=None)
        for flat_i in order:
            c, pp = divmod(int(flat_i), L.shape[1])
            if L[c, pp] >= best and L[c, pp] > 0:
                break  # a positive sphere bound is a lower bound: no closer pair remains
            p = int(nonrest[pp])
            pair = ("o", int(world._obs_a[p]), int(world._obs_o[p]))
            d, w = exact.at_config(c, pair)
            if d < best:
                best, closest = d, _Hit(s_param[c], pair, 0.0, c, d, w)
    return closest


def _first_contact(exact: _ExactDistances, Q: NDArray, s_param: NDArray, hits: list[_Hit]) -> _Hit:
    """The earliest of ``hits``, each earliest one bisected to where it begins.

    The bisection is needed because a contact first seen at a checked configuration began
    somewhere after the configuration before it (free, or it would have been seen).
    """
    s_first = min(h.s for h in hits)
    refined = [
        _entry(exact, Q, float(s_param[h.config - 1]), h) if h.s == s_first and h.config > 0 else h
        for h in hits
    ]
    return min(refined, key=lambda h: (h.s, h.distance))


def _contact(world: CollisionWorld, Q: NDArray, T: NDArray, hit: _Hit) -> Contact:
    kind, i, j = hit.pair
    k, k1, u = _locate(len(Q), hit.s)
    q = Q[k] + u * (Q[k1] - Q[k])
    t = float(T[k] + u * (T[k1] - T[k]))
    X = world.chain.frame_poses(q[None], ["tool"])[0, 0]
    other = world.obstacles[j].name if kind == "o" else world.bodies[j].name
    return Contact(
        world.bodies[i].name,
        other,
        "obstacle" if kind == "o" else "self",
        k,
        float(u),
        t,
        float(hit.distance),
        X[:3, 3].copy(),
        hit.witness,
    )


# --------------------------------------------------------------------------- the check


def check_path(
    world: CollisionWorld, q_path: NDArray[np.float64], times: NDArray[np.float64] | None = None
) -> PathCheckResult:
    """Check the joint path ``q_path`` in ``world``, linearly interpolated.

    Parameters
    ----------
    world
        The collision world (robot, obstacles, carried object).
    q_path
        Joint positions (n, 7) or (n, 9) (rad; fingers in m), one row a sample.
    times
        Sample times (n,), increasing (any unit; default the phase ``linspace(0, 1, n)``).

    Returns
    -------
    PathCheckResult
        The first contact along the path (obstacle or self), or none, and the minimum
        obstacle distance (m); ``"joint_limit"`` or ``"check_error"`` (FCL failed) with a
        message. See the module docstring for the spacing guarantee.

    Raises
    ------
    ValueError
        For a malformed path (shape, NaN) or times; joint limits are a reported result.
    """
    t_start = time.perf_counter()
    cfg = world.config
    Q, T = _validated_path(world, q_path, times)
    limit = _joint_limit_violation(world, Q)
    if limit:
        return PathCheckResult(
            False,
            "joint_limit",
            None,
            math.nan,
            None,
            message=limit,
            time_s=time.perf_counter() - t_start,
        )
    s_param, Qs, D_sub = _subsample(Q, world._R, cfg.max_displacement)
    t_fk = time.perf_counter()
    X = world.chain.joint_poses(Qs)
    lb_obs, lb_self = world._lower_bounds(X)
    t_lb = time.perf_counter()
    exact = _ExactDistances(world, X)
    try:
        narrow = _NarrowPhase(
            exact,
            Q,
            s_param,
            _pair_groups(world, lb_obs, lb_self, D_sub),
            cfg.stop_at_first_contact,
            cfg.resolution,
        )
        narrow.run(_uncertified(narrow.groups))
        t_narrow = time.perf_counter()
        closest = _closest_approach(world, lb_obs, s_param, narrow.c_stop, exact)
        t_min = time.perf_counter()
        first = _first_contact(exact, Q, s_param, narrow.hits) if narrow.hits else None
    except FCLError as exc:
        return PathCheckResult(
            False,
            "check_error",
            None,
            math.nan,
            None,
            n_configurations=len(Qs),
            n_exact=exact.n_exact,
            time_s=time.perf_counter() - t_start,
            message=f"the path check failed: {exc}",
        )
    timings = {
        "broad_phase": t_lb - t_fk,
        "narrow_phase": t_narrow - t_lb,
        "min_distance": t_min - t_narrow,
    }
    closest_contact = _contact(world, Q, T, closest) if closest is not None else None
    first_contact = _contact(world, Q, T, first) if first is not None else None
    status = "collision_free"
    if first is not None:
        status = "collision" if first.pair[0] == "o" else "self_collision"
    return PathCheckResult(
        success=first_contact is None,
        status=status,
        first_contact=first_contact,
        min_distance=closest.distance if closest is not None else math.inf,
        closest=closest_contact,
        n_configurations=len(Qs),
        n_exact=exact.n_exact,
        time_s=time.perf_counter() - t_start,
        timings=timings,
        message=""
        if first_contact is None
        else f"{first_contact.body} touches {first_contact.other} at sample {first_contact.sample} "
        f"(t = {first_contact.t:.4g})",
    )
