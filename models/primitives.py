"""Exact distances between a swept disk or sphere and the scene's primitive obstacles.

A robot of radius ``r`` whose centre moves along the segment p(s) = a + s (b - a),
s in [0, 1], sweeps a capsule (a stadium in 2-D). Its clearance to an obstacle is

    min over s of  sdf(p(s)) - r,

``sdf`` the obstacle's signed distance (``Obstacle.distance``: negative inside). When the two
are apart this is the exact capsule-obstacle distance. When they overlap it is minus the
depth of the robot at its deepest position along the segment: for a sphere (or 2-D disk)
that equals the capsule's penetration depth; for a box or a cylinder it is at most the
capsule's (the robot is never at all of the segment at once).

The signed distance of a convex set is a convex function of the point, so along a segment
it is convex in s, and each shape is minimised by a method that is exact or converges to a
tolerance in s, which is dimensionless: the results scale with the scene, whatever its
units (unlike absolute solver tolerances, which fail for very small or very large ones).

- sphere (and the 2-D cylinder, a disk): the closest point of the segment, closed form;
- box: the minimum of a convex piecewise function, exact. Outside the box the squared
  distance is quadratic between the points where p(s) crosses a face plane, and each
  piece's minimum is the segment's closest point to a face plane, an edge line or a
  vertex; inside, sdf is the largest of the 2 dim linear functions +-p_i - h_i, whose
  minimum lies where two of them cross. The smallest sdf over all these candidates (and
  the two ends) is the minimum;
- 3-D cylinder (axis along z, finite height): golden-section search on the convex
  function to 1e-12 of the segment, then the smallest of the bracket and the two ends.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import NDArray

from negfb_control.scene import Obstacle

__all__ = ["segment_min_sdf", "capsule_distance", "first_touch"]

GOLDEN_TOL = 1e-12  # bracket width in s (a fraction of the segment) for the 3-D cylinder
_INVPHI = (math.sqrt(5.0) - 1.0) / 2.0
_GOLDEN_STEPS = math.ceil(math.log(GOLDEN_TOL) / math.log(_INVPHI))
_BISECT_STEPS = 60  # 2^-60 of the segment: below double precision of s in [0, 1]


def _divide(num: NDArray[np.float64], den: NDArray[np.float64]) -> NDArray[np.float64]:
    """The quotient num / den where den is not zero, else 0.

    A zero ``den`` is a constant piece: any s is a minimiser.
    """
    return np.divide(
        num, den, out=np.zeros(np.broadcast_shapes(num.shape, den.shape)), where=den != 0
    )


def _sphere_candidates(
    obstacle: Obstacle, a: NDArray[np.float64], d: NDArray[np.float64]
) -> NDArray[np.float64]:
    s = _divide(np.einsum("ij,ij->i", obstacle.center - a, d), np.einsum("ij,ij->i", d, d))
    return s[:, None]


def _patterns(dim: int) -> NDArray[np.float64]:
    """Every sign pattern in {-1, 0, +1}^dim but all zeros, shape (3^dim - 1, dim).

    A pattern names a face (one non-zero), an edge (two) or a vertex (three) of a box, by
    the side of each coordinate it lies on.
    """
    return np.array([p for p in itertools.product((-1.0, 0.0, 1.0), repeat=dim) if any(p)])


def _box_candidates(
    obstacle: Obstacle, a: NDArray[np.float64], d: NDArray[np.float64]
) -> NDArray[np.float64]:
    half = np.asarray(obstacle.size, dtype=float) / 2.0
    a = a - obstacle.center
    dim = a.shape[1]
    # outside pieces: sum over the coordinates i outside their slab of (p_i(s) - sign_i h_i)^2,
    # minimised at s = -sum d_i (a_i - sign_i h_i) / sum d_i^2 (one pattern per piece)
    signs = _patterns(dim)
    mask = np.abs(signs)
    quadratic = _divide(-((d * a) @ mask.T - (d * half) @ signs.T), (d * d) @ mask.T)
    # inside piece: the largest of l_k(s) = sign_k p_i(s) - h_i, kinks where two cross
    axis = np.repeat(np.arange(dim), 2)
    sign = np.tile([1.0, -1.0], dim)
    offset = sign * a[:, axis] - half[axis]
    slope = sign * d[:, axis]
    i, j = np.triu_indices(2 * dim, k=1)
    kinks = _divide(offset[:, i] - offset[:, j], slope[:, j] - slope[:, i])
    ends = np.tile([0.0, 1.0], (len(a), 1))
    return np.concatenate([ends, quadratic, kinks], axis=1)


def _golden_candidates(
    obstacle: Obstacle, a: NDArray[np.float64], d: NDArray[np.float64]
) -> NDArray[np.float64]:
    def f(s: NDArray[np.float64]) -> NDArray[np.float64]:
        return obstacle.distance(a + s[:, None] * d)

    n = len(a)
    lo, hi = np.zeros(n), np.ones(n)
    x1, x2 = hi - _INVPHI * (hi - lo), lo + _INVPHI * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(_GOLDEN_STEPS):
        left = f1 <= f2  # a convex function: the minimum is in [lo, x2], else in [x1, hi]
        hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
        kept_x, kept_f = np.where(left, x1, x2), np.where(left, f1, f2)
        new = np.where(left, hi - _INVPHI * (hi - lo), lo + _INVPHI * (hi - lo))
        fn = f(new)
        x1, f1 = np.where(left, new, kept_x), np.where(left, fn, kept_f)
        x2, f2 = np.where(left, kept_x, new), np.where(left, kept_f, fn)
    return np.column_stack([np.zeros(n), np.ones(n), lo, hi, x1, x2])


def segment_min_sdf(
    obstacle: Obstacle, a: NDArray[np.float64], b: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The smallest signed distance from ``obstacle`` of a point on each segment [a, b].

    Parameters
    ----------
    obstacle : Obstacle
        A sphere, an axis-aligned box or a cylinder (a disk in 2-D, a finite z-aligned
        cylinder in 3-D), in scene units.
    a, b : ndarray, shape (n, dim)
        Segment ends (scene units); a == b is a point.

    Returns
    -------
    distance : ndarray, shape (n,)
        min over s in [0, 1] of ``obstacle.distance(a + s (b - a))`` (scene units,
        negative inside): the value of ``obstacle.distance`` at ``s``.
    s : ndarray, shape (n,)
        A minimiser, as a fraction of the segment.
    """
    a, b = np.atleast_2d(np.asarray(a, dtype=float)), np.atleast_2d(np.asarray(b, dtype=float))
    d = b - a
    if obstacle.shape == "box":
        s = _box_candidates(obstacle, a, d)
    elif obstacle.shape == "sphere" or a.shape[1] == 2:
        s = _sphere_candidates(obstacle, a, d)
    else:
        s = _golden_candidates(obstacle, a, d)
    s = np.clip(s, 0.0, 1.0)
    n, k = s.shape
    values = obstacle.distance(
        (a[:, None, :] + s[..., None] * d[:, None, :]).reshape(n * k, -1)
    ).reshape(n, k)
    best = np.argmin(values, axis=1)
    rows = np.arange(n)
    return values[rows, best], s[rows, best]


def capsule_distance(
    obstacle: Obstacle, a: NDArray[np.float64], b: NDArray[np.float64], radius: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Signed clearance of a disk or sphere of ``radius`` swept along each segment [a, b].

    Parameters
    ----------
    obstacle : Obstacle
        The obstacle (scene units).
    a, b : ndarray, shape (n, dim)
        Segment ends of the robot's centre (scene units).
    radius : float
        Robot radius (scene units, >= 0).

    Returns
    -------
    clearance : ndarray, shape (n,)
        ``segment_min_sdf(obstacle, a, b)[0] - radius``: the capsule-obstacle distance when
        positive, minus the deepest penetration of the robot along the segment otherwise.
    s : ndarray, shape (n,)
        Where along each segment (fraction) the robot comes closest or goes deepest.
    """
    distance, s = segment_min_sdf(obstacle, a, b)
    return distance - radius, s


def first_touch(
    obstacle: Obstacle,
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    radius: float,
    s_min: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Where along each segment the robot first touches ``obstacle``.

    The clearance is convex in s, so it decreases on [0, s_min] and the first touch is its
    root there, found by bisection to below double precision of s.

    Parameters
    ----------
    obstacle : Obstacle
        The obstacle (scene units).
    a, b : ndarray, shape (n, dim)
        Segment ends of the robot's centre (scene units).
    radius : float
        Robot radius (scene units).
    s_min : ndarray, shape (n,)
        Where each segment's clearance is smallest (from ``capsule_distance``), at most 0
        there.

    Returns
    -------
    ndarray, shape (n,)
        The smallest s in [0, s_min] with clearance <= 0 (0 if the segment starts in contact).
    """
    a, b = np.atleast_2d(np.asarray(a, dtype=float)), np.atleast_2d(np.asarray(b, dtype=float))
    d = b - a

    def touching(s: NDArray[np.float64]) -> NDArray[np.bool_]:
        return obstacle.distance(a + s[:, None] * d) - radius <= 0.0

    lo, hi = np.zeros(len(a)), np.asarray(s_min, dtype=float).copy()
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        inside = touching(mid)
        hi, lo = np.where(inside, mid, hi), np.where(inside, lo, mid)
    return np.where(touching(np.zeros(len(a))), 0.0, hi)
