"""Loading the Panda from example-robot-data: files, models, tool frame, limits, postures."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

from models.franka.robot import (
    N_ARM,
    READY_Q,
    TOOL_FRAME,
    ConfigurationError,
    RobotDataNotFoundError,
    find_panda_files,
    full_configuration,
    joint_limits,
    ready_configuration,
    self_collision_pairs,
    srdf_disabled_pairs,
    validate_configuration,
)

EXACT = 1e-12  # m; two evaluations of the same closed form


def test_files_come_from_the_installed_package():
    files = find_panda_files()
    assert files.urdf.is_file() and files.srdf.is_file()
    assert "cmeel.prefix" in files.share_dir.parts and files.share_dir.name == "share"
    assert len(list(files.collision_mesh_dir.glob("*.stl"))) == 10


def test_missing_package_is_a_clear_error(tmp_path):
    with pytest.raises(RobotDataNotFoundError, match="example-robot-data"):
        find_panda_files(tmp_path)


def test_models(panda):
    model, collision, visual = panda
    assert model.nq == 9 and model.nv == 9
    assert len(collision.geometryObjects) == 17
    assert len(visual.geometryObjects) >= 10
    assert model.existFrame(TOOL_FRAME)


def test_tool_frame_is_between_the_finger_pads(panda):
    model, collision, _ = panda
    data, gdata = model.createData(), pin.GeometryData(collision)
    q = ready_configuration(finger_opening=0.03)
    pin.framesForwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, collision, gdata, q)
    pads = [
        gdata.oMg[collision.getGeometryId(f"panda_{side}finger_3")].translation
        for side in ("left", "right")
    ]
    X_WT = data.oMf[model.getFrameId(TOOL_FRAME)]
    # the rubber pads' centres are 1.5e-4 m beyond the TCP along the approach axis
    assert_allclose(X_WT.translation, (pads[0] + pads[1]) / 2, atol=5e-4)
    assert_allclose(X_WT.rotation[:, 2], [0, 0, -1], atol=1e-6)  # ready: pointing down


def test_limits_from_the_urdf(panda):
    model = panda[0]
    lim = joint_limits(model)
    assert lim.lower.shape == lim.upper.shape == lim.velocity.shape == lim.effort.shape == (N_ARM,)
    assert np.all(lim.lower < lim.upper)
    assert_allclose(lim.velocity, [2.175] * 4 + [2.61] * 3)
    assert_allclose(lim.effort, [87] * 4 + [12] * 3)
    assert_allclose(lim.lower[3], -3.0718)
    assert np.all(lim.acceleration > 0) and np.all(lim.jerk > 0)
    full = joint_limits(model, include_fingers=True)
    assert full.lower.shape == (9,) and full.upper[-1] == pytest.approx(0.04)


def test_ready_posture(panda):
    model = panda[0]
    assert_allclose(
        READY_Q, [0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4], atol=EXACT
    )
    q = validate_configuration(model, READY_Q)
    assert q.shape == (9,)


@pytest.mark.parametrize("q", [np.zeros(6), np.zeros(8), np.zeros((7, 1)), np.full(7, np.nan)])
def test_bad_configurations_are_clear_errors(panda, q):
    with pytest.raises(ConfigurationError, match="configuration|NaN"):
        full_configuration(panda[0], q)


def test_configuration_outside_limits_names_the_joint(panda):
    q = READY_Q.copy()
    q[3] = 0.5  # joint 4 must be negative
    with pytest.raises(ConfigurationError, match="panda_joint4"):
        validate_configuration(panda[0], q)


def test_srdf_pairs(panda):
    model, collision, _ = panda
    disabled = srdf_disabled_pairs()
    assert len(disabled) == 35
    assert ("panda_link0", "panda_link1") in disabled
    pairs = self_collision_pairs(model, collision)
    assert len(pairs) == 44
    links = {
        tuple(
            sorted(
                (
                    model.frames[collision.geometryObjects[a].parentFrame].name,
                    model.frames[collision.geometryObjects[b].parentFrame].name,
                )
            )
        )
        for a, b in pairs
    }
    assert not links & set(disabled)
