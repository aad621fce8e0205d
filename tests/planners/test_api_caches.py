"""``planners.api`` keeps its generators and checkers by what a scene holds, not by ``id()``."""

from __future__ import annotations

import dataclasses

import numpy as np

import planners.api as api
from negfb_control.identity import scene_sha256
from negfb_control.interfaces import Plan
from negfb_control.scene import load_scene
from tests.planners.conftest import scene_file

NO_PATH = Plan(None, status="no path")


def _shifted(goal_shift: float):
    scene = load_scene(scene_file("planar_simple"))
    return dataclasses.replace(scene, goal=np.asarray(scene.goal, float) + goal_shift)


def test_equal_scenes_share_a_generator_and_another_scene_gets_its_own():
    a, b = _shifted(0.0), _shifted(0.0)
    assert a is not b
    assert api.generator_for(a) is api.generator_for(b)
    moved = _shifted(0.5)
    assert api.generator_for(moved) is not api.generator_for(a)
    assert np.allclose(api.generator_for(moved).problem.goal, moved.goal)


def test_scenes_made_and_dropped_in_turn_each_get_their_own_checker():
    keys = []
    for shift in (0.0, 0.25, 0.5):
        scene = _shifted(shift)  # the one before is freed: its id may come back
        assert api.check_plan(scene, NO_PATH).status == "generator_failed"
        keys.append(scene_sha256(scene))
        del scene
    # kept by the content and the check (None: the default, a point robot's)
    assert len(set(keys)) == 3 and all((k, None) in api._CHECKERS for k in keys)


def test_the_caches_stay_small():
    for i in range(api._KEPT + 4):
        api.check_plan(_shifted(0.01 * i), NO_PATH)
    assert len(api._CHECKERS) <= api._KEPT
