"""The pick-and-place demonstrations: three behaviours, human-like variation, reachable by
IK within 1e-4 m, collision-free by the checker, and the average of them collides."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.franka.demos import DemoConfig, draw_cartesian_path, save_franka_demos
from models.franka.ik import solve_ik, solve_ik_path
from negfb_control.data import load_demos

IK_TOL = 1e-4  # m: the required IK accuracy


def test_three_labelled_behaviours(franka_demos):
    demos = franka_demos.demos
    assert demos.n_dims == 3
    assert sorted(set(demos.labels)) == ["left", "over", "right"]
    assert [demos.labels.count(b) for b in ("left", "right", "over")] == [3, 3, 3]
    assert len(franka_demos.joint_paths) == len(demos) == len(franka_demos.times)


def test_demos_are_verified(franka_demos, franka_world, scene_task):
    _, task = scene_task
    for d, q, t, check in zip(
        franka_demos.demos.demos,
        franka_demos.joint_paths,
        franka_demos.times,
        franka_demos.checks,
        strict=True,
    ):
        assert check.success and check.min_distance >= DemoConfig().min_clearance
        assert q.shape == (d.n_steps, 7)
        # the joint path realises the demonstration: IK reached every point within 1e-4 m
        assert np.linalg.norm(franka_world.tool_positions(q) - d.x, axis=1).max() <= IK_TOL
        assert_allclose(d.x[0], task.pick, atol=1e-12)
        assert np.linalg.norm(d.x[-1] - task.place) <= task.goal_tolerance / 4
        assert np.all(np.diff(t) > 0) and d.t[0] == 0 and d.t[-1] == 1
        # the grasp orientation is kept all along
        Qf = np.hstack([q, np.full((len(q), 2), task.finger_opening)])
        R = franka_world.chain.frame_poses(Qf, ["tool"])[:, 0, :3, :3]
        angle = np.arccos(np.clip((np.einsum("nij,ij->n", R, task.R_WT) - 1) / 2, -1, 1))
        assert angle.max() <= 1e-3


def test_behaviours_pass_where_they_should(franka_demos, scene_task):
    scene, _ = scene_task
    box = next(o for o in scene.obstacles if o.name == "box")
    for d in franka_demos.demos.demos:
        at_box = d.x[np.argmin(np.abs(d.x[:, 1] - box.center[1]))]
        if d.label == "left":
            assert at_box[0] < box.center[0] - box.size[0] / 2
        elif d.label == "right":
            assert at_box[0] > box.center[0] + box.size[0] / 2
        else:
            assert at_box[2] > box.center[2] + box.size[2] / 2


def test_human_like_variation(franka_demos):
    demos = franka_demos.demos.demos
    lengths = {d.n_steps for d in demos}
    assert len(lengths) > 1  # different sample counts
    durations = [t[-1] for t in franka_demos.times]
    assert np.ptp(durations) > 0.1  # different durations (s)
    steps = np.diff(franka_demos.times[0])
    assert np.ptp(steps) > 0  # uneven time stamps
    lefts = [d.resampled(50).x for d in demos if d.label == "left"]
    spread = np.std(np.stack(lefts), axis=0).max()
    # the same behaviour varies by centimetres at the same phase (paths and timing both vary)
    assert 1e-3 < spread < 0.12


def test_the_average_of_the_behaviours_collides(franka_demos, franka_world, scene_task):
    """The paper's failure case: the moment readout of GMR averages the modes, which runs
    into the box; the checker must say so."""
    _, task = scene_task
    mean = np.mean([d.resampled(100).x for d in franka_demos.demos.demos], axis=0)
    start = solve_ik(franka_world.model, task.pick, task.R_WT, finger_opening=task.finger_opening)
    ik = solve_ik_path(
        franka_world.model, mean, task.R_WT, q_start=start.q, finger_opening=task.finger_opening
    )
    assert ik.success and ik.position_errors.max() <= IK_TOL
    res = franka_world.check_path(ik.q_path)
    assert res.status == "collision" and res.first_contact.other == "box"
    assert res.min_distance < 0


def test_save_and_reload(franka_demos, tmp_path):
    joints = save_franka_demos(franka_demos, tmp_path / "demos.csv")
    back = load_demos(tmp_path / "demos.csv", n_dims=3)
    assert back.labels == franka_demos.demos.labels
    assert_allclose(back.demos[0].x, franka_demos.demos.demos[0].x, atol=1e-12)
    with np.load(joints, allow_pickle=False) as z:
        assert_allclose(z["q_0"], franka_demos.joint_paths[0])
        assert str(z["label_0"]) == franka_demos.demos.demos[0].label


def test_draw_is_seeded(scene_task):
    _, task = scene_task
    a = draw_cartesian_path(task, "over", np.random.default_rng(3))
    b = draw_cartesian_path(task, "over", np.random.default_rng(3))
    assert_allclose(a[1], b[1])
    with pytest.raises(KeyError, match="unknown behaviour"):
        draw_cartesian_path(task, "under", np.random.default_rng(3))
    with pytest.raises(ValueError):
        DemoConfig(warp=1.5)


def test_ten_of_each(scene_task):
    from models.franka.demos import generate_franka_demos

    scene, _ = scene_task
    demos = generate_franka_demos(scene, 10, np.random.default_rng(11))
    assert len(demos) == 30 and demos.n_dims == 3
