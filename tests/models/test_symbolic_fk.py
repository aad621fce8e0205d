"""Symbolic (CasADi) FK against Pinocchio, and its derivative against Pinocchio's Jacobian."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.testing import assert_allclose

from models.franka.fk import frame_jacobian
from models.franka.robot import N_ARM, READY_Q, TOOL_FRAME
from models.franka.symbolic_fk import casadi_fk, tool_fk_function

FK_TOL = 1e-9  # m and rotation-matrix entries: the required accuracy (we get ~1e-15)


def _random_q(model, rng, n):
    return rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(n, model.nq))


def test_symbolic_fk_matches_pinocchio_at_1000_configurations(panda, rng):
    model = panda[0]
    data = model.createData()
    fk7, fk9 = tool_fk_function(model), casadi_fk(model, n_q_in=model.nq)
    Q = _random_q(model, rng, 1000)
    Q[:, 7:] = 0.04  # the 7-input function holds the fingers at the default opening
    P7, R7 = (np.array(v) for v in fk7.map(len(Q))(Q[:, :N_ARM].T))
    for i, q in enumerate(Q):
        pin.framesForwardKinematics(model, data, q)
        X = data.oMf[model.getFrameId(TOOL_FRAME)]
        assert_allclose(P7[:, i], X.translation, atol=FK_TOL)
        assert_allclose(R7[:, 3 * i : 3 * i + 3], X.rotation, atol=FK_TOL)
        p9, R9 = fk9(q)
        assert_allclose(np.array(p9).ravel(), X.translation, atol=FK_TOL)
        assert_allclose(np.array(R9), X.rotation, atol=FK_TOL)


def test_symbolic_fk_of_finger_frames(panda, rng):
    model = panda[0]
    data = model.createData()
    frames = ("panda_leftfinger", "panda_rightfinger", "panda_link4")
    fk = casadi_fk(model, frames, n_q_in=model.nq)
    for q in _random_q(model, rng, 50):
        out = fk(q)
        pin.framesForwardKinematics(model, data, q)
        for k, name in enumerate(frames):
            X = data.oMf[model.getFrameId(name)]
            assert_allclose(np.array(out[2 * k]).ravel(), X.translation, atol=FK_TOL)
            assert_allclose(np.array(out[2 * k + 1]), X.rotation, atol=FK_TOL)


def test_symbolic_fk_is_differentiable(panda):
    import casadi as ca

    fk = tool_fk_function(panda[0])
    q = ca.SX.sym("q", N_ARM)
    J = ca.Function("J", [q], [ca.jacobian(fk(q)[0], q)])
    assert_allclose(
        np.array(J(READY_Q)), frame_jacobian(panda[0], READY_Q)[:3, :N_ARM], atol=FK_TOL
    )
