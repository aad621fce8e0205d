"""The Drake scene: the same robot as the FCL world, actuated, filtered, with the scene."""

from __future__ import annotations

import pytest
from numpy.testing import assert_allclose

pytestmark = pytest.mark.drake

FK_TOL = 1e-10  # the same URDF through two libraries: agreement to rounding


def test_actuators_have_the_franka_effort_limits(sim):
    from pydrake.multibody.tree import JointActuatorIndex

    plant = sim.plant
    limits = {
        plant.get_joint_actuator(JointActuatorIndex(i)).joint().name(): plant.get_joint_actuator(
            JointActuatorIndex(i)
        ).effort_limit()
        for i in range(plant.num_actuators())
    }
    assert [limits[f"panda_joint{i}"] for i in range(1, 8)] == [87.0] * 4 + [12.0] * 3
    assert limits["panda_finger_joint1"] == 100.0


def test_self_collision_candidates_are_the_fcl_pairs(sim):
    """The SRDF filters leave Drake the 44 robot pairs the FCL world checks."""
    from models.franka.robot import load_panda

    inspector = sim.scene_graph.model_inspector()
    plant = sim.plant
    robot_ids = {
        g
        for b in plant.GetBodyIndices(sim.robot)
        for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))
    }
    pairs = [
        p for p in inspector.GetCollisionCandidates() if p[0] in robot_ids and p[1] in robot_ids
    ]
    _, collision_model, _ = load_panda()
    assert len(pairs) == len(collision_model.collisionPairs) == 44


def test_scene_obstacles_and_cube(sim, scene):
    names = sorted(sim.obstacle_bodies.values())
    assert names == sorted(o.name for o in scene.obstacles)
    ctx = sim.plant.CreateDefaultContext()
    for idx, name in sim.obstacle_bodies.items():
        from pydrake.multibody.tree import BodyIndex

        o = next(o for o in scene.obstacles if o.name == name)
        X = sim.plant.EvalBodyPoseInWorld(ctx, sim.plant.get_body(BodyIndex(idx)))
        assert_allclose(X.translation(), o.center, atol=FK_TOL)
    assert sim.plant.time_step() == pytest.approx(1e-3)
    assert sim.cube.default_mass() == pytest.approx(sim.config.cube_mass)


def test_tool_pose_matches_pinocchio(sim, rng):
    from models.franka.fk import forward_kinematics
    from models.franka.robot import load_panda

    model = load_panda()[0]
    plant = sim.plant
    ctx = plant.CreateDefaultContext()
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    tool = plant.GetFrameByName("panda_hand_tcp", sim.robot)
    for _ in range(5):
        q = rng.uniform(lo, hi)
        plant.SetPositions(ctx, sim.robot, q)
        assert_allclose(
            tool.CalcPoseInWorld(ctx).GetAsMatrix4(), forward_kinematics(model, q), atol=FK_TOL
        )
