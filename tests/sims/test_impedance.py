"""The impedance controller against the same law computed independently with Pinocchio
(Jacobian, gravity and Coriolis from Pinocchio, the rotation error from ``pin.log3``), as
Drake tests its controllers against inverse dynamics."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

from sims.impedance import (
    REF_FINGER,
    REF_HOLD,
    REF_P,
    REF_QDD,
    REF_QNS,
    REF_R,
    REF_SIZE,
    REF_V,
    REF_W,
    ImpedanceConfig,
    rotation_error,
)

pytestmark = pytest.mark.drake

TORQUE_TOL = 1e-8  # N m: two rigid-body libraries on the same URDF agree to ~1e-12
ROT_TOL = 1e-9


def _pin_law(model, data, x, ref, cfg: ImpedanceConfig, load_mass: float):
    """J^T (K e + D (V_d - V)) + N (k (q_ns - q) - d v) + C v + g + J_v^T m g, Pinocchio."""
    q9, v9 = x[:9], x[9:]
    fid = model.getFrameId("tool")
    pin.computeJointJacobians(model, data, q9)
    pin.updateFramePlacements(model, data)
    J_lw = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, :7]
    J = np.vstack([J_lw[3:], J_lw[:3]])  # Pinocchio [linear; angular] -> [angular; linear]
    M = data.oMf[fid]
    g = pin.computeGeneralizedGravity(model, data, q9)[:7]
    cv = pin.nonLinearEffects(model, data, q9, v9)[:7] - g
    R_d = ref[REF_R].reshape(3, 3)
    e = np.r_[pin.log3(R_d @ M.rotation.T), ref[REF_P] - M.translation]
    clip = np.r_[[cfg.rotational_clip] * 3, [cfg.translational_clip] * 3]
    e = np.clip(e, -clip, clip)
    K = np.diag([cfg.rotational_stiffness] * 3 + [cfg.translational_stiffness] * 3)
    D = np.diag(
        [2 * np.sqrt(cfg.rotational_stiffness)] * 3 + [2 * np.sqrt(cfg.translational_stiffness)] * 3
    )
    v = v9[:7]
    tau = J.T @ (K @ e + D @ (np.r_[ref[REF_W], ref[REF_V]] - J @ v))
    k = cfg.nullspace_stiffness
    N = np.eye(7) - J.T @ np.linalg.pinv(J.T)
    tau += N @ (k * (ref[REF_QNS] - x[:7]) - 2 * np.sqrt(k) * v)
    if ref[REF_HOLD] > 0.5:
        tau += J[3:].T @ np.array([0, 0, load_mass * 9.81])
    if cfg.acceleration_feedforward:
        tau += pin.crba(model, data, q9)[:7, :7] @ ref[REF_QDD]
    return tau + cv + g


def _random_case(model, rng, near: bool):
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    q9 = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))
    v9 = rng.normal(0, 0.5, 9)
    v9[7:] = 0.0
    data = model.createData()
    q_d = q9 + (rng.normal(0, 0.02, 9) if near else rng.normal(0, 0.5, 9))
    q_d = np.clip(q_d, lo, hi)
    pin.framesForwardKinematics(model, data, q_d)
    M_d = data.oMf[model.getFrameId("tool")]
    ref = np.zeros(REF_SIZE)
    ref[REF_P] = M_d.translation
    ref[REF_R] = M_d.rotation.ravel()
    ref[REF_W] = rng.normal(0, 0.2, 3)
    ref[REF_V] = rng.normal(0, 0.1, 3)
    ref[REF_QNS] = q_d[:7]
    ref[REF_FINGER] = 0.02
    ref[REF_HOLD] = float(rng.random() < 0.5)
    ref[REF_QDD] = rng.normal(0, 1.0, 7)
    return np.r_[q9, v9], ref


@pytest.mark.parametrize("near", [True, False], ids=["small-error", "clipped-error"])
def test_torque_matches_pinocchio_law(sim, rng, near):
    from models.franka.robot import load_panda

    model = load_panda()[0]
    data = model.createData()
    ctrl = sim.controller
    for _ in range(20):
        x, ref = _random_case(model, rng, near)
        assert_allclose(
            ctrl.compute(x, ref),
            _pin_law(model, data, x, ref, ctrl.config, ctrl.load_mass),
            atol=TORQUE_TOL,
            rtol=0,
        )


def test_acceleration_feedforward_matches_pinocchio(scene, rng):
    from models.franka.robot import load_panda
    from sims.drake_scene import DrakeSceneConfig, build_diagram

    sim = build_diagram(
        scene, DrakeSceneConfig(impedance=ImpedanceConfig(acceleration_feedforward=True))
    )
    model = load_panda()[0]
    data = model.createData()
    for _ in range(5):
        x, ref = _random_case(model, rng, near=True)
        ctrl = sim.controller
        assert_allclose(
            ctrl.compute(x, ref),
            _pin_law(model, data, x, ref, ctrl.config, ctrl.load_mass),
            atol=TORQUE_TOL,
            rtol=0,
        )


def test_gravity_only_at_the_reference(sim, rng):
    """At rest on the reference (and its nullspace posture) the torque is g(q) alone."""
    from models.franka.robot import load_panda

    model = load_panda()[0]
    data = model.createData()
    x, ref = _random_case(model, rng, near=True)
    x[9:] = 0.0
    pin.framesForwardKinematics(model, data, x[:9])
    M = data.oMf[model.getFrameId("tool")]
    ref[REF_QDD] = 0.0
    ref[REF_P], ref[REF_R], ref[REF_W], ref[REF_V], ref[REF_QNS], ref[REF_HOLD] = (
        M.translation,
        M.rotation.ravel(),
        0,
        0,
        x[:7],
        0,
    )
    assert_allclose(
        sim.controller.compute(x, ref),
        pin.computeGeneralizedGravity(model, data, x[:9])[:7],
        atol=TORQUE_TOL,
    )


def test_rotation_error_is_log3(rng):
    for angle in (0.0, 1e-8, 0.3, 2.0, np.pi - 1e-6, np.pi):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = pin.exp3(rng.normal(size=3))
        R_d = pin.exp3(angle * axis) @ R
        err = rotation_error(R_d, R)
        if angle < np.pi - 1e-3:
            assert_allclose(err, pin.log3(R_d @ R.T), atol=ROT_TOL)
        assert_allclose(pin.exp3(err), R_d @ R.T, atol=1e-6)


def test_torque_rate_and_torque_limits(sim):
    ctrl = sim.controller
    step = ctrl.config.max_torque_rate * ctrl.period
    prev = np.zeros(7)
    out = ctrl.saturate(np.full(7, 500.0), prev)
    assert_allclose(out, np.full(7, step))  # 1 N m per 1 ms tick
    big = ctrl.saturate(np.full(7, 500.0), np.full(7, 90.0))
    assert_allclose(big, ctrl.torque_limits)
    assert_allclose(ctrl.torque_limits, [87, 87, 87, 87, 12, 12, 12])


def test_holds_a_pose_under_gravity(sim, scene):
    """Closed loop: a constant reference at the start pose is held within a millimetre."""
    from pydrake.systems.analysis import Simulator

    from models.franka.ik import solve_ik

    task = sim.task
    from models.franka.robot import load_panda

    model = load_panda()[0]
    q0 = solve_ik(model, task.pick + [0, 0, 0.1], task.R_WT, finger_opening=task.finger_opening).q[
        :7
    ]
    sim.reference.set_path(np.array([0.0, 1.0]), np.vstack([q0, q0]), 0.04, 0.04, 0.0, 1.0)
    ctx = sim.diagram.CreateDefaultContext()
    pc = sim.plant.GetMyContextFromRoot(ctx)
    sim.plant.SetPositions(pc, sim.robot, np.r_[q0, 0.04, 0.04])
    from pydrake.math import RigidTransform

    sim.plant.SetFreeBodyPose(pc, sim.cube, RigidTransform(task.place))  # resting on the table
    if sim.weld_id is not None:
        sim.plant.SetConstraintActiveStatus(pc, sim.weld_id, False)
    simulator = Simulator(sim.diagram, ctx)
    simulator.AdvanceTo(0.5)
    tool = sim.plant.GetFrameByName("panda_hand_tcp", sim.robot)
    p = tool.CalcPoseInWorld(pc).translation()
    assert np.linalg.norm(p - sim.reference.table[0, :3]) < 1e-3


def test_solve_small_is_numpy_solve(rng):
    """The controller's direct LAPACK solve gives numpy's answer, and refuses a singular system."""
    from sims.impedance import solve_small

    for _ in range(20):
        J = rng.normal(size=(6, 7))
        A, b = J @ J.T, rng.normal(size=6)
        assert_allclose(solve_small(A, b), np.linalg.solve(A, b), rtol=1e-12, atol=1e-14)
    with pytest.raises(np.linalg.LinAlgError):
        solve_small(np.zeros((6, 6)), np.ones(6))


def test_torque_log_counts_excesses_and_non_finite_torques():
    """A tick within the limits only raises the peaks; one beyond them, or not finite, is clipped."""
    from sims.impedance import TorqueLog

    log = TorqueLog(np.full(7, 10.0))
    log.record(0.0, np.full(7, 5.0))
    assert log.clipped_ticks == 0 and log.first_excess is None
    assert_allclose(log.peak_ratio, 0.5)
    log.record(0.001, np.r_[0.0, -12.0, np.zeros(5)])
    log.record(0.002, np.r_[np.nan, np.zeros(6)])
    assert log.clipped_ticks == 2
    assert log.first_excess == {"t": 0.001, "joint": 1, "demanded": -12.0, "limit": 10.0}
