"""Symbolic forward kinematics of the Panda for CasADi, built from the ``pin.Model``.

The same composition as :class:`models.franka.fk.JointChain` (parent pose, joint placement, joint
motion about or along its axis), as an SX graph; it exists because the ``pin`` wheel has no
``pinocchio.casadi``. Positions in metres, joint angles in radians.

Public API: :func:`casadi_fk` -> ``casadi.Function`` ``q (n_q_in,) -> p_W<F> (3,1),
R_W<F> (3,3)`` per frame; :func:`tool_fk_function` -> ``fk(q7) -> (p_WT, R_WT)``.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import pinocchio as pin

from models.franka.fk import frame_id, joint_specs, skew
from models.franka.limits import DEFAULT_FINGER_OPENING
from models.franka.robot import N_ARM, TOOL_FRAME

__all__ = ["casadi_fk", "tool_fk_function"]


def casadi_fk(
    model: pin.Model,
    frames: tuple[str, ...] = (TOOL_FRAME,),
    n_q_in: int = N_ARM,
    finger_opening: float = DEFAULT_FINGER_OPENING,
    name: str = "fk",
) -> ca.Function:
    """Symbolic forward kinematics of ``frames`` as a CasADi function (SX graph).

    Parameters
    ----------
    n_q_in
        Length of the input ``q``: 7 (arm; finger joints fixed at ``finger_opening``) or
        ``model.nq``.

    Returns
    -------
    casadi.Function
        ``name(q) -> (p_W<F1> (3,1), R_W<F1> (3,3), p_W<F2>, ...)``; outputs named
        ``p_<frame>`` and ``R_<frame>``.
    """
    if n_q_in not in (N_ARM, model.nq):
        raise ValueError(f"n_q_in must be {N_ARM} or {model.nq}, got {n_q_in}")
    q = ca.SX.sym("q", n_q_in)
    q_all = [q[i] if i < n_q_in else finger_opening for i in range(model.nq)]
    specs = joint_specs(model)
    R_W: list[Any] = [ca.SX.eye(3)]
    p_W: list[Any] = [ca.SX.zeros(3, 1)]
    for s in specs:
        Rp, pp = R_W[s.parent], p_W[s.parent]
        R_J = Rp @ ca.DM(s.placement[:3, :3])
        p_J = pp + Rp @ ca.DM(s.placement[:3, 3])
        qj = q_all[s.idx_q]
        if s.kind == "revolute":
            K = ca.DM(skew(s.axis))
            R_J = R_J @ (ca.DM.eye(3) + ca.sin(qj) * K + (1 - ca.cos(qj)) * (K @ K))
        else:
            p_J = p_J + R_J @ (ca.DM(s.axis) * qj)
        R_W.append(R_J)
        p_W.append(p_J)
    outputs, names = [], []
    for fname in frames:
        f = model.frames[frame_id(model, fname)]
        Rj, pj = R_W[f.parentJoint], p_W[f.parentJoint]
        outputs += [pj + Rj @ ca.DM(f.placement.translation), Rj @ ca.DM(f.placement.rotation)]
        names += [f"p_{fname}", f"R_{fname}"]
    return ca.Function(name, [q], outputs, ["q"], names)


def tool_fk_function(model: pin.Model) -> ca.Function:
    """``fk(q7) -> (p_WT (3,1), R_WT (3,3))``, the tool frame's pose as a CasADi function."""
    f = casadi_fk(model, (TOOL_FRAME,), N_ARM, name="tool_fk")
    q = ca.SX.sym("q", N_ARM)
    p, R = f(q)
    return ca.Function("tool_fk", [q], [p, R], ["q"], ["p_WT", "R_WT"])
