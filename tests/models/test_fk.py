"""Numeric kinematics: the batched (numpy) FK against Pinocchio's geometry placements,
Jacobians against finite differences, bad configurations."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

from models.franka.fk import JointChain, forward_kinematics, frame_jacobian, tool_position
from models.franka.robot import ConfigurationError

FD_TOL = 1e-6  # central differences with h = 1e-6: O(h^2) truncation + rounding


def _random_q(model, rng, n):
    return rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(n, model.nq))


def test_batched_chain_matches_pinocchio_geometry_placements(panda, rng):
    model, collision, _ = panda
    data, gdata = model.createData(), pin.GeometryData(collision)
    chain = JointChain(model)
    Q = _random_q(model, rng, 100)
    X = chain.joint_poses(Q)
    for i, q in enumerate(Q):
        pin.updateGeometryPlacements(model, data, collision, gdata, q)
        for g, obj in enumerate(collision.geometryObjects):
            assert_allclose(
                X[i, obj.parentJoint] @ obj.placement.homogeneous,
                gdata.oMg[g].homogeneous,
                atol=1e-12,
            )


def test_jacobian_against_finite_differences(panda, rng):
    model = panda[0]
    for q in _random_q(model, rng, 10):
        J = frame_jacobian(model, q)
        h = 1e-6
        for j in range(model.nv):
            dq = np.zeros(model.nq)
            dq[j] = h
            Xp, Xm = forward_kinematics(model, q + dq), forward_kinematics(model, q - dq)
            assert_allclose((Xp[:3, 3] - Xm[:3, 3]) / (2 * h), J[:3, j], atol=FD_TOL)
            w = pin.log3(Xp[:3, :3] @ Xm[:3, :3].T) / (2 * h)
            assert_allclose(w, J[3:, j], atol=FD_TOL)


def test_fk_rejects_wrong_length(panda):
    with pytest.raises(ConfigurationError):
        tool_position(panda[0], np.zeros(5))


def test_skew_is_the_cross_product(rng):
    from models.franka.fk import skew

    for _ in range(10):
        a, b = rng.normal(size=3), rng.normal(size=3)
        assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-15)
