"""The FR3 model from franky-sim's description: the Panda's kinematics, its own published limits."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip(
    "franky_sim", reason="the FR3's description comes with the [robot] extra (franky-sim)"
)


@pytest.fixture(scope="module")
def fr3():
    from models.franka.fr3 import load_fr3

    return load_fr3()


@pytest.fixture(scope="module")
def panda():
    from models.franka.robot import load_panda

    return load_panda()


def test_the_flange_and_the_tool_agree_with_the_panda_inside_both_limit_sets(fr3, panda):
    """The same chain: FK of the flange and the tool at 200 random configurations allowed to both.

    The tolerance, 1e-9 m and 1e-9 of a rotation entry, is far below any modelling
    difference (the URDFs give offsets to 0.1 mm) and far above double rounding over 8
    joint transforms.
    """
    from models.franka.fk import forward_kinematics
    from models.franka.fr3 import FR3_LIMITS
    from models.franka.limits import PANDA_LIMITS

    lo = np.maximum(FR3_LIMITS.lower, PANDA_LIMITS.lower)
    hi = np.minimum(FR3_LIMITS.upper, PANDA_LIMITS.upper)
    assert np.all(lo < hi)
    rng = np.random.default_rng(27)
    for q in rng.uniform(lo, hi, size=(200, 7)):
        for fr3_frame, panda_frame in (("fr3_link8", "panda_link8"), ("tool", "tool")):
            a = forward_kinematics(fr3[0], q, fr3_frame)
            b = forward_kinematics(panda[0], q, panda_frame)
            np.testing.assert_allclose(a, b, atol=1e-9, err_msg=f"{fr3_frame} at {q}")


def test_the_model_keeps_the_published_table_inside_the_urdf_range(fr3):
    """The published position limits lie inside the URDF's, and the model is narrowed to them."""
    import pinocchio as pin

    from models.franka.fr3 import FR3_LIMITS, find_fr3_urdf

    urdf = pin.buildModelFromUrdf(str(find_fr3_urdf()))
    assert np.all(urdf.lowerPositionLimit[:7] <= FR3_LIMITS.lower)
    assert np.all(FR3_LIMITS.upper <= urdf.upperPositionLimit[:7])
    model = fr3[0]
    np.testing.assert_array_equal(model.lowerPositionLimit[:7], FR3_LIMITS.lower)
    np.testing.assert_array_equal(model.upperPositionLimit[:7], FR3_LIMITS.upper)
    np.testing.assert_array_equal(model.velocityLimit[:7], FR3_LIMITS.velocity)
    np.testing.assert_array_equal(model.effortLimit[:7], FR3_LIMITS.torque)
    # the velocity and torque limits are the URDF's own numbers
    np.testing.assert_array_equal(urdf.velocityLimit[:7], FR3_LIMITS.velocity)
    np.testing.assert_array_equal(urdf.effortLimit[:7], FR3_LIMITS.torque)


def test_the_fr3_world_sees_the_box_and_the_panda_limits_refuse_what_the_fr3_allows(fr3):
    """The FR3's collision world (its meshes' hulls) finds a configuration in the box, and a
    joint-6 value below the Panda's range (allowed there) is outside the FR3's."""
    from models.franka.arms import franka_arm
    from models.franka.demos import make_franka_world
    from models.franka.ik import solve_ik
    from models.franka.robot import ConfigurationError, validate_configuration
    from models.franka.task import load_franka_task
    from models.franka.world import WorldConfig

    scene, task = load_franka_task()
    arm = franka_arm("fr3")
    cfg = arm.world_config(WorldConfig(finger_opening=task.finger_opening))
    assert cfg.convex_hulls and cfg.allowed == (("fr3_link0", "table"),)
    world = make_franka_world(scene, task, cfg, fr3)
    box = next(o for o in scene.obstacles if o.name == "box")
    inside = solve_ik(fr3[0], np.asarray(box.center), task.R_WT, finger_opening=0.025)
    assert inside.success
    check = world.check_configuration(inside.q)
    assert check.in_collision and any(o == "box" for _, o, _ in check.contacts)
    pick = solve_ik(fr3[0], task.pick, task.R_WT, finger_opening=0.025)
    assert not world.check_configuration(pick.q).in_collision
    q = pick.q.copy()
    q[5] = 0.3  # inside the Panda's joint 6 range [-0.0175, 3.7525], below the FR3's 0.5445
    with pytest.raises(ConfigurationError, match="fr3_joint6"):
        validate_configuration(fr3[0], q)
