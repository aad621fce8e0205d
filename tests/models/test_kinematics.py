"""Kinematics: symbolic (CasADi) and batched (numpy) FK against Pinocchio, Jacobians against
finite differences, IK reaching targets or saying it cannot."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

from models.franka import N_ARM, READY_Q, TOOL_FRAME, ConfigurationError
from models.kinematics import (
    IKConfig,
    JointChain,
    casadi_fk,
    forward_kinematics,
    frame_jacobian,
    solve_ik,
    solve_ik_path,
    tool_fk_function,
    tool_position,
)

FK_TOL = 1e-9  # m and rotation-matrix entries: the requirement (we get ~1e-15)
FD_TOL = 1e-6  # central differences with h = 1e-6: O(h^2) truncation + rounding
IK_TOL = 1e-4  # m: the requirement for demonstration paths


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
        assert_allclose(R7[:, 3 * i:3 * i + 3], X.rotation, atol=FK_TOL)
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
    assert_allclose(np.array(J(READY_Q)), frame_jacobian(panda[0], READY_Q)[:3, :N_ARM], atol=FK_TOL)


def test_batched_chain_matches_pinocchio_geometry_placements(panda, rng):
    model, collision, _ = panda
    data, gdata = model.createData(), pin.GeometryData(collision)
    chain = JointChain(model)
    Q = _random_q(model, rng, 100)
    X = chain.joint_poses(Q)
    for i, q in enumerate(Q):
        pin.updateGeometryPlacements(model, data, collision, gdata, q)
        for g, obj in enumerate(collision.geometryObjects):
            assert_allclose(X[i, obj.parentJoint] @ obj.placement.homogeneous, gdata.oMg[g].homogeneous, atol=1e-12)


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


def test_ik_reaches_reachable_targets(panda, rng):
    model = panda[0]
    lo, hi = model.lowerPositionLimit[:N_ARM], model.upperPositionLimit[:N_ARM]
    R_down = forward_kinematics(model, READY_Q)[:3, :3]
    n_ok = 0
    for _ in range(20):
        q_true = READY_Q + rng.normal(0, 0.3, N_ARM)
        q_true = np.clip(q_true, lo + 0.01, hi - 0.01)
        X = forward_kinematics(model, q_true)
        res = solve_ik(model, X[:3, 3], X[:3, :3], rng=rng)
        assert res.success, res
        assert np.linalg.norm(tool_position(model, res.q) - X[:3, 3]) <= IK_TOL
        assert np.all(res.q >= lo) and np.all(res.q <= hi)
        n_ok += 1
    # position only
    res = solve_ik(model, np.array([0.4, 0.3, 0.3]), None)
    assert res.success and res.rotation_error == 0.0
    res = solve_ik(model, np.array([0.5, 0.0, 0.2]), R_down)
    assert res.success and res.rotation_error <= IKConfig().tol_rotation


def test_ik_unreachable_targets_are_reported(panda):
    model = panda[0]
    far = solve_ik(model, np.array([2.0, 0.0, 0.5]))
    assert not far.success and far.status == "out_of_reach"
    R_up = np.diag([1.0, 1.0, 1.0])  # pointing up, at the edge of the workspace: no solution
    edge = solve_ik(model, np.array([0.0, 0.8, 0.25]), R_up, config=IKConfig(n_restarts=2, max_iters=100))
    assert not edge.success and edge.status == "not_converged"
    lo, hi = model.lowerPositionLimit[:N_ARM], model.upperPositionLimit[:N_ARM]
    assert np.all(edge.q >= lo) and np.all(edge.q <= hi)


@pytest.mark.parametrize("target", [np.zeros(2), np.array([np.nan, 0, 0]), np.zeros((3, 1))])
def test_ik_bad_target_raises(panda, target):
    with pytest.raises(ValueError, match="target"):
        solve_ik(panda[0], target)


def test_ik_config_validated():
    with pytest.raises(ValueError):
        IKConfig(tol_position=0)
    with pytest.raises(ValueError):
        IKConfig(max_iters=0)


def test_ik_path_is_continuous_and_reports_failures(panda, scene_task):
    model = panda[0]
    _, task = scene_task
    P = np.linspace(task.pick, task.place, 60) + [0, 0, 0.1]
    res = solve_ik_path(model, P, task.R_WT, finger_opening=task.finger_opening)
    assert res.success and res.status == "ok", res.message
    assert res.position_errors.max() <= IK_TOL
    assert res.max_joint_step < 0.1
    P_bad = P.copy()
    P_bad[30] = [2.0, 0.0, 0.3]
    bad = solve_ik_path(model, P_bad, task.R_WT)
    assert not bad.success and bad.status == "unreachable" and 30 in bad.failed_indices
    assert bad.q_path.shape == (60, N_ARM)
    inv = solve_ik_path(model, np.zeros((4, 2)))
    assert inv.status == "invalid_input" and not inv.success
