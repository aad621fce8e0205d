"""The point-robot FCL world against closed-form distances, and the swept check."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.point_world import PointWorld
from negfb_control.scene import parse_scene

DIST = 5e-6  # FCL's GJK on primitives converges to about 1e-6 relative (seen: 1.3e-6 on 0.74)


def _scene(dim: int, obstacles: list[dict], radius: float = 0.1) -> object:
    start, goal = [-5.0] + [0.0] * (dim - 1), [5.0] + [0.0] * (dim - 1)
    return parse_scene({"dim": dim, "start": start, "goal": goal, "goal_tolerance": 0.3,
                        "robot_radius": radius, "obstacles": obstacles})


@pytest.mark.parametrize("dim", [2, 3])
def test_clearance_matches_closed_form_for_spheres_and_boxes(dim, rng):
    obstacles = [{"shape": "sphere", "center": [0.0] * dim, "radius": 1.0},
                 {"shape": "box", "center": [3.0] + [1.0] * (dim - 1), "size": [1.0] * dim}]
    scene = _scene(dim, obstacles)
    world = PointWorld(scene)
    for _ in range(20):
        p = rng.uniform(-4, 4, dim)
        if scene.clearance(p[None])[0] < 0.2:
            continue
        # a degenerate path (one point twice) is the robot standing still
        check = world.check_path(np.array([0.0, 1.0]), np.vstack([p, p]))
        assert_allclose(check.min_clearance, scene.clearance(p[None])[0] - scene.robot_radius, atol=DIST)
        assert not check.collided


def test_sweep_catches_a_segment_that_jumps_over_an_obstacle():
    world = PointWorld(_scene(2, [{"shape": "sphere", "center": [0.0, 0.0], "radius": 0.5}]))
    x = np.array([[-5.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [5.0, 0.0]])  # no sample inside the disk
    check = world.check_path(np.linspace(0, 1, 4), x)
    assert check.collided and check.sample == 1 and check.obstacle == "sphere0"
    assert_allclose(check.min_clearance, -0.6, atol=DIST)


def test_outcomes():
    scene = _scene(2, [{"shape": "box", "center": [0.0, 0.0], "size": [1.0, 1.0]}])
    world = PointWorld(scene)
    t = np.linspace(0, 1, 3)
    hit = world.outcome(t, np.array([[-5.0, 0.0], [0.0, 0.0], [5.0, 0.0]]))
    assert hit.status == "collision" and hit.where["obstacle"] == "box0"
    short = world.outcome(t, np.array([[-5.0, 2.0], [0.0, 2.0], [3.0, 2.0]]))
    assert short.status == "missed_goal" and short.where["distance"] > 2
    ok = world.outcome(t, np.array([[-5.0, 0.0], [0.0, 2.0], [5.0, 0.0]]))
    assert ok.success and ok.min_clearance > 0


def test_three_d_cylinder_is_finite_along_z():
    scene = _scene(3, [{"shape": "cylinder", "center": [0.0, 0.0, 0.0], "radius": 0.5, "height": 1.0}])
    world = PointWorld(scene)
    over = world.check_path(np.linspace(0, 1, 2), np.array([[-5.0, 0.0, 1.0], [5.0, 0.0, 1.0]]))
    assert not over.collided
    assert_allclose(over.min_clearance, 0.5 - scene.robot_radius, atol=DIST)
