"""The swept-disk/sphere distances of ``models.primitives`` against independent references.

Two references, for every shape in 2-D and 3-D:

- the obstacle's surface, sampled densely, and the segment, sampled densely: a distance
  computed from points only (a k-d tree of surface samples, the sign from the shape's
  inequalities), with a proven error bound (the samples' covering radius and the segment
  spacing);
- the closed-form point distance ``Obstacle.distance`` along the segment: the returned
  minimum must be attained at the returned s, no dense sample may go below it, and (the
  function being convex in s) no nearby s either, which bounds its error by 1e-9 of the
  segment.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.spatial import cKDTree

from models.primitives import capsule_distance, first_touch, segment_min_sdf
from negfb_control.scene import Obstacle

PROPS = settings(max_examples=150, deadline=None)
seeds = st.integers(0, 2**31 - 1)
CASES = [(2, "sphere"), (2, "box"), (2, "cylinder"), (3, "sphere"), (3, "box"), (3, "cylinder")]


def _obstacle(rng: np.random.Generator, dim: int, shape: str, scale: float = 1.0) -> Obstacle:
    centre = rng.uniform(-1, 1, dim) * scale
    if shape == "box":
        return Obstacle("box", centre, size=rng.uniform(0.2, 2.0, dim) * scale)
    height = float(rng.uniform(0.2, 2.0)) * scale if (shape == "cylinder" and dim == 3) else None
    return Obstacle(shape, centre, radius=float(rng.uniform(0.2, 1.0)) * scale, height=height)


def _scaled(obstacle: Obstacle, k: float) -> Obstacle:
    """The obstacle with every length multiplied by ``k``."""
    return Obstacle(
        obstacle.shape,
        obstacle.center * k,
        None if obstacle.radius is None else obstacle.radius * k,
        None if obstacle.size is None else obstacle.size * k,
        None if obstacle.height is None else obstacle.height * k,
        obstacle.name,
    )


def _segments(
    rng: np.random.Generator, obstacle: Obstacle, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Segments about the obstacle: through it, beside it, inside it, along the axes
    (zero components of b - a, which make the box's pieces constant) and points (a == b)."""
    dim, scale = len(obstacle.center), 2.5
    a = obstacle.center + rng.uniform(-scale, scale, (n, dim))
    b = obstacle.center + rng.uniform(-scale, scale, (n, dim))
    kind = rng.integers(0, 4, n)
    axis = rng.integers(0, dim, n)
    for i in np.flatnonzero(kind == 1):  # axis-parallel: b - a along one axis
        b[i] = a[i]
        b[i, axis[i]] += rng.uniform(-2 * scale, 2 * scale)
    for i in np.flatnonzero(kind == 2):  # one component of b - a zero
        b[i, axis[i]] = a[i, axis[i]]
    b[kind == 3] = a[kind == 3]  # a point
    return a, b


def _surface(obstacle: Obstacle, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples of ``obstacle`` and their covering radius: no surface point is
    farther than it from a sample."""
    c = obstacle.center
    if obstacle.shape == "box":
        half = np.asarray(obstacle.size) / 2
        h = float(half.max()) / 60
        axes = [np.linspace(-hk, hk, math.ceil(2 * hk / h) + 1) for hk in half]
        faces = []
        for k in range(dim):
            grids = np.meshgrid(*[axes[j] for j in range(dim) if j != k], indexing="ij")
            rest = np.column_stack([g.ravel() for g in grids])
            for side in (-half[k], half[k]):
                faces.append(np.insert(rest, k, side, axis=1))
        return c + np.vstack(faces), h / 2 * math.sqrt(dim - 1)
    r = float(obstacle.radius)
    n = 720 if dim == 2 else 360
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    if dim == 2:  # a disk (sphere or cylinder)
        return c + r * np.column_stack([np.cos(phi), np.sin(phi)]), 2 * r * math.sin(
            math.pi / (2 * n)
        )
    if obstacle.shape == "sphere":
        theta = np.linspace(0, np.pi, n // 2 + 1)
        tt, pp = np.meshgrid(theta, phi, indexing="ij")
        pts = r * np.column_stack(
            [
                (np.sin(tt) * np.cos(pp)).ravel(),
                (np.sin(tt) * np.sin(pp)).ravel(),
                np.cos(tt).ravel(),
            ]
        )
        return c + pts, r * (theta[1] + phi[1]) / 2
    hh = float(obstacle.height) / 2
    z = np.linspace(-hh, hh, math.ceil(2 * hh / (r * phi[1])) + 1)
    radii = np.linspace(0, r, 121)
    zz, ps = np.meshgrid(z, phi, indexing="ij")
    side = np.column_stack([r * np.cos(ps).ravel(), r * np.sin(ps).ravel(), zz.ravel()])
    rr, pc = np.meshgrid(radii, phi, indexing="ij")
    disk = np.column_stack([(rr * np.cos(pc)).ravel(), (rr * np.sin(pc)).ravel()])
    caps = np.vstack([np.column_stack([disk, np.full(len(disk), zc)]) for zc in (-hh, hh)])
    cover = max(math.hypot(r * phi[1] / 2, (z[1] - z[0]) / 2), (radii[1] + r * phi[1]) / 2)
    return c + np.vstack([side, caps]), cover


def _inside(obstacle: Obstacle, p: np.ndarray) -> np.ndarray:
    q = p - obstacle.center
    if obstacle.shape == "box":
        return np.all(np.abs(q) < np.asarray(obstacle.size) / 2, axis=1)
    if obstacle.shape == "sphere" or p.shape[1] == 2:
        return np.sum(q**2, axis=1) < obstacle.radius**2
    return (np.sum(q[:, :2] ** 2, axis=1) < obstacle.radius**2) & (
        np.abs(q[:, 2]) < obstacle.height / 2
    )


@settings(max_examples=60, deadline=None)
@given(seed=seeds, case=st.sampled_from(CASES))
def test_against_sampled_surface_and_segment(seed, case):
    dim, shape = case
    rng = np.random.default_rng(seed)
    obstacle = _obstacle(rng, dim, shape)
    radius = float(rng.uniform(0.0, 0.3))
    a, b = _segments(rng, obstacle, 4)
    got, _ = capsule_distance(obstacle, a, b, radius)
    surface, cover = _surface(obstacle, dim)
    tree = cKDTree(surface)
    s = np.linspace(0, 1, 2001)
    for i in range(len(a)):
        p = a[i] + s[:, None] * (b[i] - a[i])
        nearest, _ = tree.query(p)
        reference = np.min(np.where(_inside(obstacle, p), -nearest, nearest)) - radius
        # the sampled distance of a point is within `cover` of the true one, and the true
        # minimum over the segment is within half a spacing (times its length) of the sampled
        spacing = np.linalg.norm(b[i] - a[i]) * (s[1] - s[0]) / 2
        assert reference - cover - spacing - 1e-12 <= got[i] <= reference + cover + 1e-12, (
            f"{shape} {dim}-D segment {a[i]} -> {b[i]}: {got[i]} vs sampled {reference} (+- {cover + spacing})"
        )


@PROPS
@given(seed=seeds, case=st.sampled_from(CASES), scale=st.sampled_from([1e-6, 1e-3, 1.0, 1e3, 1e6]))
def test_the_minimum_is_attained_and_not_beaten_along_the_segment(seed, case, scale):
    dim, shape = case
    rng = np.random.default_rng(seed)
    obstacle = _obstacle(rng, dim, shape)
    a, b = (x * scale for x in _segments(rng, obstacle, 8))
    obstacle = _scaled(obstacle, scale)
    got, s_min = segment_min_sdf(obstacle, a, b)
    length = np.linalg.norm(b - a, axis=1)
    fp = 1e-13 * scale  # rounding, relative to the scene's size
    dense = np.linspace(0, 1, 10001)
    for i in range(len(a)):
        d = b[i] - a[i]
        assert 0.0 <= s_min[i] <= 1.0
        assert_allclose(got[i], obstacle.distance(a[i] + s_min[i] * d)[0], rtol=0, atol=fp)
        assert got[i] <= obstacle.distance(a[i] + dense[:, None] * d).min() + fp
        # convex in s: no smaller value within 1e-9 either side means none anywhere, and
        # the error is at most 1e-9 of the segment
        near = np.clip(s_min[i] + np.array([-1e-9, 1e-9]), 0.0, 1.0)
        assert np.all(
            obstacle.distance(a[i] + near[:, None] * d) >= got[i] - fp - 1e-15 * length[i]
        )


@PROPS
@given(seed=seeds, case=st.sampled_from(CASES))
def test_first_touch_is_where_the_clearance_reaches_zero(seed, case):
    dim, shape = case
    rng = np.random.default_rng(seed)
    obstacle = _obstacle(rng, dim, shape)
    radius = float(rng.uniform(0.0, 0.3))
    a, b = _segments(rng, obstacle, 8)
    clearance, s_min = capsule_distance(obstacle, a, b, radius)
    hit = clearance <= 0
    if not hit.any():
        return
    a, b, s_min = a[hit], b[hit], s_min[hit]
    s_in = first_touch(obstacle, a, b, radius, s_min)
    assert np.all((0 <= s_in) & (s_in <= s_min))
    d = b - a
    assert np.all(obstacle.distance(a + s_in[:, None] * d) - radius <= 0)
    before = s_in > 0
    earlier = np.maximum(s_in - 1e-12, 0)[:, None]
    assert np.all(obstacle.distance((a + earlier * d)[before]) - radius > -1e-12)
    # nothing touches before: the dense samples before s_in are all clear
    dense = np.linspace(0, 1, 2001)
    for i in range(len(a)):
        early = dense[dense < s_in[i] - 1e-9]
        assert np.all(obstacle.distance(a[i] + early[:, None] * d[i]) - radius > 0)


def test_sphere_closed_form():
    """A disk of radius 1 at the origin, robot radius 0.25: the segment's closest point."""
    disk = Obstacle("sphere", np.zeros(2), radius=1.0)
    a = np.array([[-3.0, 2.0], [-3.0, 0.5], [2.0, 0.0], [0.5, 0.0]])
    b = np.array([[3.0, 2.0], [3.0, 0.5], [4.0, 0.0], [0.5, 0.0]])
    clearance, s = capsule_distance(disk, a, b, 0.25)
    assert_allclose(clearance, [0.75, -0.75, 0.75, -0.75], rtol=0, atol=1e-15)
    assert_allclose(s, [0.5, 0.5, 0.0, 0.0], rtol=0, atol=1e-15)
    s_in = first_touch(disk, a[1:2], b[1:2], 0.25, s[1:2])
    assert_allclose(s_in, [0.5 - math.sqrt(1.25**2 - 0.25) / 6], rtol=1e-15)


def test_box_exact_in_the_corner_region_and_inside():
    """A unit square at the origin: a segment passing the corner (1/2, 1/2) at distance
    sqrt(2)/2 (a vertex piece), and one crossing the square (deepest point its centre)."""
    square = Obstacle("box", np.zeros(2), size=np.ones(2))
    a = np.array([[0.0, 2.0], [-3.0, 0.1]])
    b = np.array([[2.0, 0.0], [3.0, 0.1]])
    got, s = segment_min_sdf(square, a, b)
    assert_allclose(got, [math.sqrt(2) / 2, -0.4], rtol=0, atol=1e-15)
    assert_allclose(s[0], 0.5, atol=1e-15)
    assert 0.5 - 0.4 / 6 - 1e-15 <= s[1] <= 0.5 + 0.4 / 6 + 1e-15  # sdf = -0.4 on |x| <= 0.4


def test_three_d_cylinder_rim_and_side():
    """A cylinder of radius 1, height 2 at the origin: a segment over the rim, one beside
    the side and one through the axis."""
    cyl = Obstacle("cylinder", np.zeros(3), radius=1.0, height=2.0)
    a = np.array([[-3.0, 2.0, 2.0], [-3.0, 2.0, 0.3], [-3.0, 0.0, 0.0]])
    b = np.array([[3.0, 2.0, 2.0], [3.0, 2.0, 0.3], [3.0, 0.0, 0.0]])
    got, _ = segment_min_sdf(cyl, a, b)
    # golden-section search: s within 1e-12, the kink through the axis has slope 6
    assert_allclose(got, [math.sqrt(2), 1.0, -1.0], rtol=0, atol=6e-12)


@pytest.mark.parametrize("shape", ["sphere", "box", "cylinder"])
def test_scale_covariant(shape, rng):
    """Scaling the obstacle and the segments by k scales the distances by k and keeps s."""
    obstacle = _obstacle(rng, 3, shape)
    a, b = _segments(rng, obstacle, 50)
    base, _ = segment_min_sdf(obstacle, a, b)
    for k in (1e-6, 1e-3, 1e3, 1e6):
        got, _ = segment_min_sdf(_scaled(obstacle, k), a * k, b * k)
        assert_allclose(got, base * k, rtol=0, atol=1e-12 * k)
