"""The Drake executor: contacts judged from Drake's contact results, the FCL pre-check,
timing derived for untimed plans, and a demonstration carried to the place pose."""

from __future__ import annotations

import numpy as np
import pytest

from negfb_control.interfaces import Plan

pytestmark = pytest.mark.drake

CONTACT_TOL = 5e-3  # m: Drake's contact point lies on (or within the penetration of) the box


def _ids(sim, body_name):
    plant = sim.plant
    if body_name == "cube":
        body = sim.cube
    else:
        body = plant.GetBodyByName(body_name)
    return list(plant.GetCollisionGeometriesForBody(body))


@pytest.fixture(scope="module")
def straight_plan(scene, demo_paths):
    """Pick to place along a low arc straight through the box: a collision (timed within the limits)."""
    from models.franka.ik import solve_ik_path
    from models.franka.robot import load_panda
    from models.franka.task import franka_task
    from models.franka.timing import time_joint_path

    task = franka_task(scene)
    x = np.linspace(scene.start, scene.goal, 40)
    x[:, 2] += 0.06 * np.sin(np.linspace(0, np.pi, 40))
    ik = solve_ik_path(
        load_panda()[0],
        x,
        task.R_WT,
        q_start=demo_paths.joint_paths[0][0],
        finger_opening=task.finger_opening,
    )
    assert ik.success
    timing = time_joint_path(ik.q_path[:, :7], min_duration=4.0)
    assert timing.ok and timing.duration == pytest.approx(4.0)  # the arc is slow enough at 4 s
    return Plan(None, joint_path=ik.q_path, times=timing.times)


def test_contact_classification(executor):
    cls = executor.simulator._classify
    sim = executor.simulator.sim
    cube, box, table = _ids(sim, "cube")[0], _ids(sim, "box")[0], _ids(sim, "table")[0]
    hand, link3, link5 = (
        _ids(sim, "panda_hand")[0],
        _ids(sim, "panda_link3")[0],
        _ids(sim, "panda_link5")[0],
    )
    finger = _ids(sim, "panda_leftfinger")[0]
    assert cls.failing(cube, table) is None  # the cube rests on the table
    assert cls.failing(box, cube) == ("cube", "box")
    assert cls.failing(finger, box) == ("panda_leftfinger", "box")
    assert cls.failing(link5, table) == ("panda_link5", "table")
    assert cls.failing(hand, cube) is None and cls.failing(finger, cube) is None  # holding it
    assert cls.failing(link3, cube) == ("cube", "panda_link3")


def test_collision_with_the_box_from_drake_contacts(executor, straight_plan, scene):
    out = executor.execute(straight_plan)
    assert out.status == "collision"
    w = out.where
    assert w["obstacle"] == "box" and w["kind"] == "drake_contact"
    assert w["body"] in {"cube", "panda_hand", "panda_leftfinger", "panda_rightfinger"} or w[
        "body"
    ].startswith("panda_link")
    assert 0 < w["t"] < straight_plan.times[-1] and 0 <= w["sample"] < 40
    box = next(o for o in scene.obstacles if o.name == "box")
    assert abs(box.distance(np.array([w["contact_point"]]))[0]) < CONTACT_TOL
    assert out.details["fcl_status"] == "collision" and out.details["agree"]
    assert out.details["sim_time_s"] < straight_plan.times[-1]  # stopped at the first contact


def test_a_plan_the_precheck_rejects_is_simulated_unless_asked_not_to(scene, straight_plan):
    """By default Drake runs every plan the arm can run and judges it, the pre-check's
    verdict recorded beside; ``simulate_all=False`` skips the simulation (faster)."""
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor

    out = make_drake_executor(scene).execute(straight_plan)
    assert out.details["drake"] == "simulated" and out.details["fcl_status"] == "collision"
    assert out.status == "collision" and out.where["kind"] == "drake_contact"
    fast = make_drake_executor(scene, DrakeExecutorConfig(simulate_all=False)).execute(
        straight_plan
    )
    assert fast.status == "collision" and fast.details["drake"] == "skipped"


def test_untimed_plan_gets_the_task_duration(executor, demo_paths):
    q = demo_paths.joint_paths[0]
    q_out, times, reason = executor.precheck.joint_path(Plan(None, joint_path=q))
    assert (
        reason == "" and times[0] == 0.0 and times[-1] == pytest.approx(executor.arm.task.duration)
    )
    assert np.all(np.diff(times) > 0)
    _, _, reason = executor.precheck.joint_path(Plan(None))
    assert reason


def test_both_executors_turn_a_cartesian_plan_into_the_same_joints(executor, scene, demo_paths):
    """One plan-to-joint-path step: the Drake executor uses its checker's; without a
    checker it makes its own, from its own model, and gets the same joint path."""
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor

    assert executor.precheck.planner is executor.precheck.checker.planner
    plan = Plan(demo_paths.demos.demos[0])
    q, times, reason = executor.precheck.joint_path(plan)
    assert reason == "" and q.shape == (len(plan.trajectory.t), 7)
    alone = make_drake_executor(scene, DrakeExecutorConfig(precheck=False))
    assert alone.precheck.checker is None
    assert alone.precheck.planner.model is not executor.precheck.planner.model
    q_alone, times_alone, _ = alone.precheck.joint_path(plan)
    assert np.array_equal(q_alone, q) and np.array_equal(times_alone, times)
    fcl = executor.precheck.checker.execute(plan)
    assert fcl.status == "success" and fcl.details["joint_path_from_ik"]


@pytest.mark.slow
def test_a_demonstration_is_carried_to_the_place_pose(executor, demo_paths, tmp_path):
    """A verified demonstration: success in Drake as in FCL, the cube within tolerance.

    Its own times break the Panda's acceleration limit (the spline through its samples
    peaks at 12.55 rad/s^2 on joint 4), so it is timed within the limits, at its pace or slower.
    """
    from models.franka.timing import time_joint_path
    from sims.drake_executor import make_drake_executor
    from sims.replay import load_recording

    ex = make_drake_executor(executor.scene, executor.config, tmp_path)
    i = demo_paths.demos.labels.index("left")
    q, t = demo_paths.joint_paths[i], demo_paths.times[i]
    times = time_joint_path(q[:, :7], min_duration=t[-1] - t[0]).times
    _, retimed, note = ex.validator.within_limits(
        q[:, :7], t - t[0]
    )  # what the executor does with its own times
    assert (
        note is not None and "acceleration" in note["reason"] and note["duration_s"] >= t[-1] - t[0]
    )
    assert retimed[-1] == pytest.approx(max(times[-1], ex.arm.task.duration), rel=0.05)
    out = ex.execute(Plan(demo_paths.demos.demos[i], joint_path=q, times=times))
    assert out.status == "success", out
    assert "retimed" not in out.details  # already within the limits
    assert out.details["goal_distance"] < ex.arm.task.goal_tolerance
    assert out.details["agree"]
    assert out.details["max_tracking_error"] < 0.03  # 400 N/m tracks to about a centimetre
    rec = load_recording(out.details["recording"])
    assert rec.status == "success" and rec.t[-1] > times[-1]


@pytest.mark.slow
def test_friction_grasp_carries_the_cube(scene, demo_paths):
    """grasp = "friction": no weld, the finger pads (hydroelastic) hold the cube by friction."""
    from scipy.spatial.transform import Rotation

    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor
    from sims.drake_scene import DrakeSceneConfig

    ex = make_drake_executor(
        scene, DrakeExecutorConfig(scene=DrakeSceneConfig(grasp="friction"), precheck=False)
    )
    assert ex.simulator.sim.weld_id is None
    i = demo_paths.demos.labels.index("left")
    q, t = demo_paths.joint_paths[i], demo_paths.times[i]
    r = ex.simulator.simulate(q[:, :7], t - t[0])
    assert r.status == "success" and r.goal_distance < ex.arm.task.goal_tolerance
    rec = r.recording
    held = rec.t <= t[-1] - t[0]
    slip = np.linalg.norm(rec.cube_p[held] - rec.p_WT[held], axis=1)
    assert slip.max() < 5e-3  # m: the cube stays between the pads
    tilt = np.degrees(
        np.arccos(np.abs(Rotation.from_quat(rec.cube_quat[-1, [1, 2, 3, 0]]).as_matrix()[2, 2]))
    )
    assert tilt < 5.0  # degrees: it lands flat
