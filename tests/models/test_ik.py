"""IK reaching targets or saying it cannot; paths continuous, failures reported."""

from __future__ import annotations

import numpy as np
import pytest

from models.franka.fk import forward_kinematics, tool_position
from models.franka.ik import IKConfig, solve_ik, solve_ik_path
from models.franka.robot import N_ARM, READY_Q

IK_TOL = 1e-4  # m: the accuracy required of demonstration paths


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
    edge = solve_ik(
        model, np.array([0.0, 0.8, 0.25]), R_up, config=IKConfig(n_restarts=2, max_iters=100)
    )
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
