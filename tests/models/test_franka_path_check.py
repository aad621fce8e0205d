"""The path check: its spacing guarantee (contacts between samples, against dense
sampling), stopping at the first contact, joint limits and malformed paths, and an FCL
failure recorded as a result."""

from __future__ import annotations

import fcl
import numpy as np
import pytest

from models.franka.fk import JointChain
from models.franka.ik import solve_ik, solve_ik_path
from models.franka.robot import READY_Q, ConfigurationError, full_configuration
from models.franka.world import FrankaWorld, WorldConfig
from negfb_control.scene import Obstacle


def _sphere(name, center, r):
    return Obstacle("sphere", np.asarray(center, dtype=float), radius=r, name=name)


def _box(name, center, size):
    return Obstacle(
        "box", np.asarray(center, dtype=float), size=np.asarray(size, dtype=float), name=name
    )


def test_path_check_finds_a_thin_plate_between_two_samples(panda):
    """Two samples 30 cm apart on either side of a 2 mm plate: the samples are free, the
    interpolated motion is not, and the check must say so."""
    world = FrankaWorld([], WorldConfig(self_collision=False), panda)
    model = panda[0]
    R = np.diag([1.0, -1.0, -1.0])
    qa = solve_ik(model, np.array([0.5, -0.15, 0.3]), R).q
    qb = solve_ik(model, np.array([0.5, 0.15, 0.3]), R, q_init=qa).q
    plate = _box("plate", [0.5, 0.0, 0.3], [0.3, 0.002, 0.3])
    world = FrankaWorld([plate], WorldConfig(self_collision=False), panda)
    assert not world.check_configuration(qa).in_collision
    assert not world.check_configuration(qb).in_collision
    res = world.check_path(np.vstack([qa, qb]), times=np.array([0.0, 2.0]))
    assert res.status == "collision" and res.first_contact.other == "plate"
    assert res.first_contact.sample == 0 and 0 < res.first_contact.t < 2.0
    assert res.n_configurations >= 10  # the spacing, not the samples, decides


def test_path_check_agrees_with_dense_sampling(franka_world, scene_task, rng):
    """Random paths near the box against a brute-force check at 40 configurations per
    segment: the same verdict, the contact's entry between the same dense samples, and the
    minimum distances agree."""
    scene, task = scene_task
    w = franka_world
    model = w.model
    start = solve_ik(model, task.pick, task.R_WT, finger_opening=task.finger_opening).q
    verdicts = set()
    vias = np.array([[0.30, -0.2, 0.09], [0.5, -0.12, 0.15], [0.5, -0.12, 0.36], [0.7, -0.2, 0.09]])
    for via in vias + rng.normal(0, 0.005, vias.shape):
        P = np.vstack(
            [
                np.linspace(task.pick + [0, 0, 0.05], via, 6),
                np.linspace(via, task.place + [0, 0, 0.05], 6)[1:],
            ]
        )
        ik = solve_ik_path(model, P, task.R_WT, q_start=start, finger_opening=task.finger_opening)
        res = w.check_path(ik.q_path)
        dense = []
        for k in range(len(P) - 1):
            for u in np.linspace(0, 1, 40, endpoint=False):
                dense.append(
                    w.check_configuration(ik.q_path[k] + u * (ik.q_path[k + 1] - ik.q_path[k]))
                )
        dense_hit = next((i for i, c in enumerate(dense) if c.in_collision), None)
        verdicts.add(dense_hit is None)
        if dense_hit is not None:
            assert not res.success
            # the contact begins between the last free dense sample and the first hit
            s_entry = res.first_contact.sample + res.first_contact.fraction
            assert (dense_hit - 1) / 40 - 1e-9 <= s_entry <= dense_hit / 40 + 1e-9
        dense_min = min(c.min_distance for c in dense)
        # both sample the same continuous distance, each within its spacing of the minimum
        assert abs(res.min_distance - dense_min) <= w.config.max_displacement
    assert verdicts == {True, False}  # the seeded paths include free and colliding ones


def test_stopping_at_the_first_contact_finds_the_same_contact(
    franka_demos, franka_world, panda, scene_task
):
    scene, task = scene_task
    mean = np.mean([d.resampled(80).x for d in franka_demos.demos.demos], axis=0)
    start = solve_ik(panda[0], task.pick, task.R_WT, finger_opening=task.finger_opening).q
    q = solve_ik_path(
        panda[0], mean, task.R_WT, q_start=start, finger_opening=task.finger_opening
    ).q_path
    full = franka_world.check_path(q)
    fast_world = FrankaWorld.from_scene(
        scene, WorldConfig(finger_opening=task.finger_opening, stop_at_first_contact=True), panda
    )
    fast_world.attach_box(task.cube_extent)
    fast = fast_world.check_path(q)
    assert full.status == fast.status == "collision"
    assert (fast.first_contact.body, fast.first_contact.other, fast.first_contact.sample) == (
        full.first_contact.body,
        full.first_contact.other,
        full.first_contact.sample,
    )
    assert fast.first_contact.t == pytest.approx(full.first_contact.t)
    assert fast.n_exact < full.n_exact
    assert fast.min_distance >= full.min_distance


def test_joint_limits_and_malformed_paths(franka_world):
    w = franka_world
    q = np.tile(READY_Q, (5, 1))
    q[2, 3] = 0.3
    res = w.check_path(q)
    assert res.status == "joint_limit" and not res.success and "panda_joint4" in res.message
    with pytest.raises(ValueError, match="shape"):
        w.check_path(np.zeros((5, 6)))
    with pytest.raises(ValueError, match="NaN"):
        w.check_path(np.full((3, 7), np.nan))
    with pytest.raises(ValueError, match="times"):
        w.check_path(np.tile(READY_Q, (3, 1)), times=np.array([0.0, 0.0, 1.0]))
    with pytest.raises(ConfigurationError):
        w.check_configuration(np.zeros(3))
    with pytest.raises(ConfigurationError, match="outside"):
        w.check_configuration(q[2])
    assert w.check_path(READY_Q[None]).success  # a single sample is a valid (static) path


def test_half_millimetre_contacts_between_samples_are_found(panda):
    """A sphere the fingers pass 0.5 mm from (free), or 0.5 mm into (contact), between two
    samples 20 cm apart: the check tells the two apart (its resolution is 0.1 mm)."""
    model = panda[0]
    R = np.diag([1.0, -1.0, -1.0])
    qa = solve_ik(model, np.array([0.45, -0.1, 0.3]), R).q
    qb = solve_ik(model, np.array([0.45, 0.1, 0.3]), R, q_init=qa).q
    chain = JointChain(model)
    U = np.linspace(0, 1, 2001)
    p_mid = chain.frame_poses(full_configuration(model, 0.5 * (qa + qb))[None], ["tool"])[
        0, 0, :3, 3
    ]
    centre = p_mid + [0.0, 0.0, -0.06]
    probe = FrankaWorld([_sphere("ball", centre, 0.01)], WorldConfig(self_collision=False), panda)
    dense = min(probe.check_configuration(qa + u * (qb - qa)).min_distance for u in U)
    assert dense > 0.005
    path = np.vstack([qa, qb])
    for gap, expect in ((5e-4, True), (-5e-4, False)):
        world = FrankaWorld(
            [_sphere("ball", centre, 0.01 + dense - gap)], WorldConfig(self_collision=False), panda
        )
        res = world.check_path(path)
        assert res.success is expect, (gap, res)
        if expect:
            assert gap - 1e-6 <= res.min_distance <= gap + world.config.max_displacement
        else:
            assert res.first_contact.other == "ball" and res.first_contact.distance < 0


def test_an_fcl_failure_is_a_recorded_result(franka_world, scene_task, monkeypatch):
    """FCL failing in the middle of a check (here its third exact query raises, as
    python-fcl does for a C++ exception; then every query gives NaN) is a result with
    status "check_error" and a message naming the pair, not an exception."""
    _, task = scene_task
    q0 = solve_ik(franka_world.model, task.pick, task.R_WT, finger_opening=task.finger_opening).q
    path = np.linspace(
        q0, q0 + [0.0, -0.2, 0.0, 0.2, 0.0, 0.0, 0.0], 4
    )  # the cube rests on the table
    assert franka_world.check_path(path).n_exact >= 3
    real, calls = fcl.distance, []

    def fail_on_the_third(*args):
        calls.append(args)
        if len(calls) == 3:
            raise RuntimeError("simulated failure inside FCL")
        return real(*args)

    monkeypatch.setattr(fcl, "distance", fail_on_the_third)
    res = franka_world.check_path(path)
    assert res.status == "check_error" and not res.success and res.first_contact is None
    assert (
        res.message.startswith("the path check failed: FCL failed on ")
        and "simulated failure" in res.message
    )
    assert np.isnan(res.min_distance) and res.n_configurations > len(path)
    monkeypatch.setattr(fcl, "distance", lambda *args: float("nan"))
    res = franka_world.check_path(path)
    assert res.status == "check_error" and "FCL gave a distance of nan" in res.message
