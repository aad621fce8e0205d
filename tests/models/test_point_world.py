"""The point-robot world against closed-form distances, and the swept check at any unit scale."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from models.point_world import PointWorld
from models.primitives import capsule_distance
from negfb_control.scene import parse_scene

DIST = 1e-12  # closed forms: rounding only
ROOT = Path(__file__).resolve().parents[2]


def _scene(dim: int, obstacles: list[dict], radius: float = 0.1) -> object:
    start, goal = [-5.0] + [0.0] * (dim - 1), [5.0] + [0.0] * (dim - 1)
    return parse_scene(
        {
            "dim": dim,
            "start": start,
            "goal": goal,
            "goal_tolerance": 0.3,
            "robot_radius": radius,
            "obstacles": obstacles,
        }
    )


@pytest.mark.parametrize("dim", [2, 3])
def test_clearance_matches_closed_form_for_spheres_and_boxes(dim, rng):
    obstacles = [
        {"shape": "sphere", "center": [0.0] * dim, "radius": 1.0},
        {"shape": "box", "center": [3.0] + [1.0] * (dim - 1), "size": [1.0] * dim},
    ]
    scene = _scene(dim, obstacles)
    world = PointWorld(scene)
    for _ in range(20):
        p = rng.uniform(-4, 4, dim)
        if scene.clearance(p[None])[0] < 0.2:
            continue
        # a degenerate path (one point twice) is the robot standing still
        check = world.check_path(np.array([0.0, 1.0]), np.vstack([p, p]))
        assert_allclose(
            check.min_clearance, scene.clearance(p[None])[0] - scene.robot_radius, atol=DIST
        )
        assert not check.collided


def test_sweep_catches_a_segment_that_jumps_over_an_obstacle():
    world = PointWorld(_scene(2, [{"shape": "sphere", "center": [0.0, 0.0], "radius": 0.5}]))
    x = np.array([[-5.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [5.0, 0.0]])  # no sample inside the disk
    check = world.check_path(np.linspace(0, 1, 4), x)
    assert check.collided and check.sample == 1 and check.obstacle == "sphere0"
    assert_allclose(check.min_clearance, -0.6, atol=DIST)
    assert_allclose(check.point, [-0.6, 0.0], atol=DIST)  # the robot's centre when it touches


def test_first_contact_is_the_first_obstacle_touched_along_the_segment():
    """One segment through two disks: the contact is the one reached first, whatever the
    order of the obstacles in the scene."""
    disks = [
        {"shape": "sphere", "center": [2.0, 0.0], "radius": 0.5},
        {"shape": "sphere", "center": [-2.0, 0.0], "radius": 0.5},
    ]
    world = PointWorld(_scene(2, disks))
    check = world.check_path(np.array([0.0, 1.0]), np.array([[-4.0, 0.0], [4.0, 0.0]]))
    assert check.obstacle == "sphere1" and check.sample == 0
    assert_allclose(check.point, [-2.6, 0.0], atol=DIST)


def test_outcomes():
    scene = _scene(2, [{"shape": "box", "center": [0.0, 0.0], "size": [1.0, 1.0]}])
    world = PointWorld(scene)
    t = np.linspace(0, 1, 3)
    hit = world.outcome(t, np.array([[-5.0, 0.0], [0.0, 0.0], [5.0, 0.0]]))
    assert hit.status == "collision" and hit.where["obstacle"] == "box0"
    assert hit.where["sample"] == 0 and hit.where["t"] == 0.0
    assert_allclose(
        hit.min_clearance, -0.6, atol=DIST
    )  # at the centre: half the box and the radius
    short = world.outcome(t, np.array([[-5.0, 2.0], [0.0, 2.0], [3.0, 2.0]]))
    assert short.status == "missed_goal" and short.where["distance"] > 2
    ok = world.outcome(t, np.array([[-5.0, 0.0], [0.0, 2.0], [5.0, 0.0]]))
    assert ok.success and ok.min_clearance > 0


def test_three_d_cylinder_is_finite_along_z():
    scene = _scene(
        3, [{"shape": "cylinder", "center": [0.0, 0.0, 0.0], "radius": 0.5, "height": 1.0}]
    )
    world = PointWorld(scene)
    over = world.check_path(np.linspace(0, 1, 2), np.array([[-5.0, 0.0, 1.0], [5.0, 0.0, 1.0]]))
    assert not over.collided
    assert_allclose(over.min_clearance, 0.5 - scene.robot_radius, atol=DIST)


def test_a_path_of_the_wrong_shape_is_refused():
    world = PointWorld(_scene(2, []))
    with pytest.raises(ValueError, match="shape"):
        world.check_path(np.zeros(3), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        world.check_path(np.zeros(2), np.array([[0.0, 0.0], [np.nan, 0.0]]))
    assert world.check_path(np.zeros(1), np.zeros((1, 2))).min_clearance == math.inf


def _random_scene(rng: np.random.Generator, dim: int, scale: float) -> dict:
    """A scene with one obstacle of each shape, and the robot's radius, every length x scale."""
    obstacles = [
        {
            "shape": "sphere",
            "center": (rng.uniform(-3, -1, dim) * scale).tolist(),
            "radius": float(rng.uniform(0.2, 1)) * scale,
        },
        {
            "shape": "box",
            "center": (rng.uniform(-1, 1, dim) * scale).tolist(),
            "size": (rng.uniform(0.2, 1.5, dim) * scale).tolist(),
        },
        {
            "shape": "cylinder",
            "center": (rng.uniform(1, 3, dim) * scale).tolist(),
            "radius": float(rng.uniform(0.2, 1)) * scale,
        },
    ]
    if dim == 3:
        obstacles[2]["height"] = float(rng.uniform(0.2, 2)) * scale
    return {
        "dim": dim,
        "start": [-9.0 * scale] * dim,
        "goal": [9.0 * scale] * dim,
        "goal_tolerance": 0.5 * scale,
        "robot_radius": float(rng.uniform(0.0, 0.3)) * scale,
        "obstacles": obstacles,
    }


def _scaled(raw: dict, k: float) -> dict:
    out = dict(
        raw,
        start=[v * k for v in raw["start"]],
        goal=[v * k for v in raw["goal"]],
        goal_tolerance=raw["goal_tolerance"] * k,
        robot_radius=raw["robot_radius"] * k,
    )
    out["obstacles"] = [
        {
            key: (
                [v * k for v in val]
                if isinstance(val, list)
                else val * k
                if key != "shape"
                else val
            )
            for key, val in o.items()
        }
        for o in raw["obstacles"]
    ]
    return out


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    dim=st.sampled_from([2, 3]),
    k=st.sampled_from([1e-6, 1e-3, 1e3, 1e6]),
)
def test_the_check_is_the_same_at_every_unit_scale(seed, dim, k):
    """Scene and path times k: the same outcome, the distances times k (to 1e-9 of the scene)."""
    rng = np.random.default_rng(seed)
    raw = _random_scene(rng, dim, 1.0)
    n = int(rng.integers(2, 30))
    x = np.cumsum(rng.normal(0, 1.0, (n, dim)), axis=0) + rng.uniform(-3, 3, dim)
    t = np.linspace(0, 1, n)
    world, scaled = PointWorld(parse_scene(raw)), PointWorld(parse_scene(_scaled(raw, k)))
    extent = 10.0  # the scene's size, to which rounding is relative
    clearances = [
        capsule_distance(o, x[:-1], x[1:], world.radius)[0] for o in world.scene.obstacles
    ]
    assume(np.all(np.abs(clearances) > 1e-9 * extent))  # a graze within rounding may go either way
    base, got = world.check_path(t, x), scaled.check_path(t, x * k)
    assert (got.collided, got.obstacle, got.sample, got.t) == (
        base.collided,
        base.obstacle,
        base.sample,
        base.t,
    )
    assert_allclose(got.min_clearance, base.min_clearance * k, rtol=0, atol=1e-9 * extent * k)
    if base.collided:
        assert_allclose(got.point, base.point * k, rtol=0, atol=1e-9 * extent * k)
    a, b = world.outcome(t, x), scaled.outcome(t, x * k)
    assert a.status == b.status


# The sub-millimetre scene where FCL's signed capsule-sphere distance (GJK/EPA through
# libccd) threw std::logic_error ("validateNearestFeatureOfPolytopeBeingEdge(): The origin is
# outside of the polytope") through python-fcl and aborted the process, and on the second
# segment crashed it (SIGSEGV). Run in a subprocess, so that a crash is a failure, not the end
# of pytest.
_SUB_MM = textwrap.dedent("""
    import json
    import numpy as np
    from models.point_world import PointWorld
    from negfb_control.interfaces import Plan
    from negfb_control.data import Trajectory
    from negfb_control.scene import parse_scene
    from sims.planar import PointCheckExecutor

    scene = parse_scene({"dim": 2, "start": [-0.01, 0.0], "goal": [0.01, 0.0], "goal_tolerance": 0.003,
                         "robot_radius": 0.00047, "obstacles": [{"shape": "sphere", "center": [0.0, 0.0], "radius": 0.0016}]})
    world = PointWorld(scene)
    paths = {
        "aborted": [[-0.0014285714285714284, 0.002106135945230456], [-0.0010204081632653062, 0.0017365934674514545]],
        "crashed": [[-0.0022448979591836735, -0.00027293245315184833], [-0.0018367346938775505, -0.00019157076932077956]],
        "close": [[-0.01, 0.0021], [0.0, 0.0021], [0.01, 0.0021]],
        "hit": [[-0.01, 0.002], [0.0, 0.002], [0.01, 0.002]],
    }
    out = {}
    for name, x in paths.items():
        x = np.array(x)
        t = np.linspace(0, 1, len(x))
        c = world.check_path(t, x)
        o = PointCheckExecutor(scene).execute(Plan(Trajectory(t, x)))
        out[name] = {"collided": c.collided, "sample": c.sample, "min_clearance": c.min_clearance, "status": o.status}
    # many random paths about the disk, as the crash was found
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = np.column_stack([np.linspace(-0.01, 0.01, 50), rng.uniform(-0.003, 0.003) + rng.normal(0, 0.0003, 50)])
        world.check_path(np.linspace(0, 1, 50), x)
    print(json.dumps(out))
""")


def _segment_clearance(x: np.ndarray, centre: np.ndarray, radius: float) -> float:
    """Closed form: the smallest distance of the polyline's points to ``centre`` minus the radii."""
    best = math.inf
    for a, b in zip(x[:-1], x[1:], strict=True):
        d = b - a
        s = min(max(float(np.dot(centre - a, d) / np.dot(d, d)), 0.0), 1.0)
        best = min(best, float(np.linalg.norm(a + s * d - centre)))
    return best - radius


def test_sub_millimetre_scene_returns_instead_of_aborting():
    proc = subprocess.run(
        [sys.executable, "-c", _SUB_MM], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr[-2000:]}"
    out = json.loads(proc.stdout)
    radii = 0.00047 + 0.0016
    expected = {
        "aborted": _segment_clearance(
            np.array(
                [
                    [-0.0014285714285714284, 0.002106135945230456],
                    [-0.0010204081632653062, 0.0017365934674514545],
                ]
            ),
            np.zeros(2),
            radii,
        ),
        "crashed": _segment_clearance(
            np.array(
                [
                    [-0.0022448979591836735, -0.00027293245315184833],
                    [-0.0018367346938775505, -0.00019157076932077956],
                ]
            ),
            np.zeros(2),
            radii,
        ),
        "close": 0.0021 - radii,
        "hit": 0.002 - radii,
    }
    for name, clearance in expected.items():
        assert_allclose(out[name]["min_clearance"], clearance, rtol=1e-12, atol=1e-18)
        assert out[name]["collided"] == (clearance <= 0)
        assert out[name]["status"] == ("collision" if clearance <= 0 else "success")
    assert out["close"]["min_clearance"] > 0 and out["hit"]["sample"] == 0
    assert out["aborted"]["min_clearance"] < 0 and out["crashed"]["min_clearance"] < 0


def test_the_point_robot_check_does_not_load_fcl():
    """No FCL for point robots: its absolute tolerances fail at small and large units."""
    code = "import sys, models.point_world, sims.planar; print('fcl' in sys.modules)"
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"
