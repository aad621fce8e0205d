"""JointPlanner: a plan's joint path as it is, or the IK of its Cartesian trajectory from
the pick configuration, checked by forward kinematics; failures say why."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.franka.fk import forward_kinematics
from models.franka.plan import JointPlanner
from negfb_control.data import Trajectory
from negfb_control.interfaces import Plan

IK_TOL = 1e-4  # m: the accuracy required of demonstration paths (IKConfig's default is 1e-5)


@pytest.fixture(scope="module")
def planner(panda, scene_task):
    return JointPlanner(scene_task[1], panda[0])


def test_the_pick_configuration_holds_the_cube_at_the_pick_pose(planner, scene_task):
    _, task = scene_task
    X = forward_kinematics(planner.model, planner.q_pick)
    assert planner.pick.success
    assert_allclose(X[:3, 3], task.pick, atol=IK_TOL)
    assert_allclose(X[:3, :3], task.R_WT, atol=1e-3)


def test_a_joint_path_is_taken_as_it_is(planner):
    q, t = np.zeros((4, 7)), np.arange(4.0)
    path = planner.joint_path(Plan(None, joint_path=q, times=t))
    assert path.ok and path.q is q and path.times is t and path.ik_status is None
    assert planner.joint_path(Plan(None, joint_path=q)).times is None


def test_a_cartesian_plan_is_solved_from_the_pick_and_timed(
    planner, franka_demos, franka_world, scene_task
):
    _, task = scene_task
    demo = franka_demos.demos.demos[0]
    path = planner.joint_path(Plan(demo))
    assert path.ok and path.ik_status == "ok"
    assert np.linalg.norm(franka_world.tool_positions(path.q) - demo.x, axis=1).max() <= IK_TOL
    assert (
        np.max(np.abs(path.q[0] - planner.q_pick)) < 0.05
    )  # the posture of the pick, not another branch
    assert_allclose(path.times, demo.t * task.duration)
    assert_allclose(planner.joint_path(Plan(demo), duration=2.0).times, demo.t * 2.0)
    own = np.linspace(0.0, 7.0, len(demo.t))
    assert planner.joint_path(Plan(demo, times=own)).times is own


def test_failures_say_why(planner, scene_task):
    _, task = scene_task
    assert planner.joint_path(Plan(None)).failure == {"reason": "the plan has no joint path"}
    nan = planner.joint_path(Plan(Trajectory(np.linspace(0, 1, 3), np.full((3, 3), np.nan))))
    assert not nan.ok and nan.q is None and "finite (n, 3)" in nan.failure["reason"]
    x = np.linspace(task.pick, task.place, 5)
    x[2] = [2.0, 0.0, 0.3]  # out of reach
    far = planner.joint_path(Plan(Trajectory(np.linspace(0, 1, 5), x)))
    assert far.q is None and far.ik_status == "unreachable"
    assert far.failure["sample"] == 2 and far.failure["point"] == [2.0, 0.0, 0.3]
    assert far.failure["reason"].startswith("IK: unreachable")
