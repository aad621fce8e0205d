"""FrankaCheckExecutor: the Executor protocol on the Franka task."""

from __future__ import annotations

import numpy as np
import pytest

from models.franka.executor import FrankaCheckExecutor
from models.franka.ik import solve_ik, solve_ik_path
from models.franka.robot import READY_Q
from negfb_control.data import Trajectory
from negfb_control.interfaces import Executor, Plan


@pytest.fixture(scope="module")
def executor(scene_task, franka_world):
    scene, _ = scene_task
    return FrankaCheckExecutor(scene, world=franka_world)


def _plan(q, x=None):
    x = np.zeros((len(q), 3)) if x is None else x
    return Plan(Trajectory(np.linspace(0, 1, len(q)), x), joint_path=q)


def test_is_an_executor(executor):
    assert isinstance(executor, Executor)


def test_demonstration_succeeds(executor, franka_demos):
    out = executor.execute(_plan(franka_demos.joint_paths[0], franka_demos.demos.demos[0].x))
    assert out.status == "success" and out.min_clearance > 0


def test_average_collides_with_where(executor, franka_demos, franka_world, scene_task):
    _, task = scene_task
    mean = np.mean([d.resampled(60).x for d in franka_demos.demos.demos], axis=0)
    start = solve_ik(franka_world.model, task.pick, task.R_WT, finger_opening=task.finger_opening)
    ik = solve_ik_path(
        franka_world.model, mean, task.R_WT, q_start=start.q, finger_opening=task.finger_opening
    )
    out = executor.execute(
        Plan(
            Trajectory(np.linspace(0, 1, 60), mean),
            joint_path=ik.q_path,
            times=np.linspace(0, 5, 60),
        )
    )
    assert out.status == "collision"
    assert {"obstacle", "body", "sample", "t", "point"} <= set(out.where)
    assert out.where["obstacle"] == "box" and 0 < out.where["t"] < 5
    assert len(out.where["point"]) == 3 and out.min_clearance < 0


def test_missed_goal(executor, franka_demos):
    q = franka_demos.joint_paths[0]
    out = executor.execute(_plan(q[: len(q) // 2]))
    assert out.status in ("missed_goal", "collision")
    if out.status == "missed_goal":
        assert out.where["distance"] > executor.task.goal_tolerance


def test_missed_goal_from_ready(executor):
    out = executor.execute(_plan(np.tile(READY_Q, (3, 1))))
    assert out.status == "missed_goal" and out.where["distance"] > 0.1


def test_cartesian_only_plans_are_solved_by_ik(executor, franka_demos):
    demo = franka_demos.demos.demos[0]
    out = executor.execute(Plan(demo))
    assert out.status == "success" and out.details["joint_path_from_ik"]
    mean = np.mean([d.resampled(60).x for d in franka_demos.demos.demos], axis=0)
    out = executor.execute(Plan(Trajectory(np.linspace(0, 1, 60), mean)))
    assert out.status == "collision" and out.where["obstacle"] == "box"
    far = mean.copy()
    far[30] = [2.0, 0.0, 0.3]
    out = executor.execute(Plan(Trajectory(np.linspace(0, 1, 60), far)))
    assert out.status == "execution_failed" and out.where["sample"] == 30


def test_bad_plans_are_reported(executor):
    assert executor.execute(Plan(None)).status == "execution_failed"
    out = executor.execute(_plan(np.zeros((4, 5))))
    assert out.status == "execution_failed" and "shape" in out.where["reason"]
    q = np.tile(READY_Q, (3, 1))
    q[1, 0] = 4.0
    out = executor.execute(_plan(q))
    assert out.status == "execution_failed" and "panda_joint1" in out.where["reason"]


def test_an_fcl_failure_is_an_execution_failure(executor, monkeypatch):
    """FCL raising during the check (as python-fcl does for a C++ exception) is an
    ``execution_failed`` outcome saying so, and the loop goes on."""
    import fcl

    def fail(*args):
        raise RuntimeError("simulated failure inside FCL")

    monkeypatch.setattr(fcl, "distance", fail)
    out = executor.execute(_plan(np.tile(READY_Q, (3, 1))))
    assert out.status == "execution_failed" and out.details["check_status"] == "check_error"
    assert "FCL failed on" in out.where["reason"] and "simulated failure" in out.where["reason"]
