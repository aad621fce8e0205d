"""Kinematics of the Panda: Pinocchio FK and Jacobians, the same FK as CasADi and batched
numpy expressions built from the ``pin.Model``, and inverse kinematics.

Notation as in :mod:`models.franka`: ``X_WT`` (4, 4) the pose of the tool frame in the
world, ``p_WT`` (3,) its position in metres, ``R_WT`` (3, 3) its rotation. Jacobians
``J_WT`` are (6, nv) with rows [linear; angular], expressed in world-aligned axes at the
frame origin (Pinocchio's ``LOCAL_WORLD_ALIGNED``; Drake orders the rows the other way).

The symbolic FK composes, joint by joint, the parent's pose, the joint placement
(``model.jointPlacements``) and the joint motion about or along its axis (read from the
model by moving each joint alone), exactly as Pinocchio does; it exists because the ``pin``
wheel has no ``pinocchio.casadi``. :class:`JointChain` is the same composition in numpy,
vectorised over many configurations (the collision checker's broad phase uses it).

Public API (used by ``planners`` and ``sims``)
----------------------------------------------
- :func:`forward_kinematics`, :func:`tool_position`, :func:`frame_jacobian`.
- :func:`casadi_fk` -> ``casadi.Function`` ``q (n_q_in,) -> p_W<F> (3,1), R_W<F> (3,3)``
  per frame; :func:`tool_fk_function` -> ``fk(q7) -> (p_WT, R_WT)``.
- :class:`JointChain` (batched numpy FK).
- :class:`IKConfig`, :func:`solve_ik` -> :class:`IKResult`, :func:`solve_ik_path` ->
  :class:`IKPathResult` (damped least squares with joint limits; a result with
  ``success`` and ``status`` for unreachable targets, never an exception).

Reference: Sugihara, "Solvability-unconcerned inverse kinematics by the Levenberg-Marquardt
method", IEEE T-RO 2011 (the damping), Nakamura 1991 (null-space posture task).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from models.franka import (
    DEFAULT_FINGER_OPENING,
    N_ARM,
    READY_Q,
    TOOL_FRAME,
    ConfigurationError,
    full_configuration,
)

__all__ = [
    "forward_kinematics",
    "tool_position",
    "frame_jacobian",
    "JointSpec",
    "JointChain",
    "casadi_fk",
    "tool_fk_function",
    "IKConfig",
    "IKResult",
    "IKPathResult",
    "solve_ik",
    "solve_ik_path",
]


def _frame_id(model: pin.Model, frame: str) -> int:
    fid = model.getFrameId(frame)
    if fid >= model.nframes:
        raise ValueError(f"the model has no frame {frame!r}")
    return fid


def forward_kinematics(
    model: pin.Model,
    q: NDArray[np.float64],
    frame: str = TOOL_FRAME,
    data: pin.Data | None = None,
) -> NDArray[np.float64]:
    """Pose ``X_WF`` (4, 4) of ``frame`` at configuration ``q`` ((7,) or (9,), rad/m)."""
    data = data or model.createData()
    qf = full_configuration(model, q)
    fid = _frame_id(model, frame)
    pin.forwardKinematics(model, data, qf)
    return pin.updateFramePlacement(model, data, fid).homogeneous.copy()


def tool_position(
    model: pin.Model, q: NDArray[np.float64], data: pin.Data | None = None
) -> NDArray[np.float64]:
    """Position ``p_WT`` (3,) of the tool frame, in metres."""
    return forward_kinematics(model, q, TOOL_FRAME, data)[:3, 3]


def frame_jacobian(
    model: pin.Model,
    q: NDArray[np.float64],
    frame: str = TOOL_FRAME,
    data: pin.Data | None = None,
) -> NDArray[np.float64]:
    """Jacobian ``J_WF`` (6, nv), rows [linear; angular], world-aligned at the frame origin."""
    data = data or model.createData()
    qf = full_configuration(model, q)
    return pin.computeFrameJacobian(
        model, data, qf, _frame_id(model, frame), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    ).copy()


# --------------------------------------------------------------------------- joint chain


@dataclass(frozen=True)
class JointSpec:
    """One 1-DoF joint: ``kind`` ``"revolute"`` or ``"prismatic"``, unit ``axis`` (3,) in
    the joint frame, ``placement`` (4, 4) in the parent joint frame, ``idx_q``."""

    name: str
    parent: int
    placement: NDArray[np.float64]
    kind: str
    axis: NDArray[np.float64]
    idx_q: int


def _joint_specs(model: pin.Model) -> list[JointSpec]:
    """Read each joint's kind and axis by moving it alone (Pinocchio's own joint models)."""
    specs = []
    data = model.createData()
    theta = 0.5
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq != 1 or jm.nv != 1:
            raise NotImplementedError(f"joint {model.names[j]} has nq={jm.nq}: only 1-DoF joints are supported")
        q = pin.neutral(model)
        q[jm.idx_q] = theta
        pin.forwardKinematics(model, data, q)
        M = model.jointPlacements[j]
        motion = M.inverse() * data.liMi[j]
        rot_angle = np.linalg.norm(pin.log3(motion.rotation))
        if rot_angle > 1e-12:
            kind, axis = "revolute", pin.log3(motion.rotation) / theta
        else:
            kind, axis = "prismatic", motion.translation / theta
        axis = axis / np.linalg.norm(axis)
        # snap axis-aligned axes so that the symbolic FK is exact
        axis = np.where(np.abs(axis) < 1e-12, 0.0, axis)
        axis = np.where(np.abs(np.abs(axis) - 1.0) < 1e-12, np.sign(axis), axis)
        specs.append(JointSpec(model.names[j], int(model.parents[j]), M.homogeneous.copy(), kind, axis, int(jm.idx_q)))
    return specs


def _skew(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class JointChain:
    """Pinocchio's forward kinematics in numpy, vectorised over configurations.

    ``joint_poses(Q)`` for ``Q`` of shape (n, nq) returns ``X_WJ`` (n, njoints, 4, 4) with
    index 0 the world; ``frame_poses(Q, frames)`` returns (n, len(frames), 4, 4).
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.specs = _joint_specs(model)
        self.nq = model.nq
        self._K = [_skew(s.axis) for s in self.specs]
        self._K2 = [k @ k for k in self._K]

    def joint_poses(self, Q: NDArray[np.float64]) -> NDArray[np.float64]:
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        if Q.shape[1] != self.nq:
            raise ConfigurationError(f"JointChain needs configurations of length {self.nq}, got {Q.shape}")
        n = len(Q)
        X = np.empty((n, len(self.specs) + 1, 4, 4))
        X[:, 0] = np.eye(4)
        for j, s in enumerate(self.specs, start=1):
            qj = Q[:, s.idx_q]
            motion = np.zeros((n, 4, 4))
            motion[:, 3, 3] = 1.0
            if s.kind == "revolute":
                sn, cs = np.sin(qj), np.cos(qj)
                motion[:, :3, :3] = (
                    np.eye(3) + sn[:, None, None] * self._K[j - 1] + (1.0 - cs)[:, None, None] * self._K2[j - 1]
                )
            else:
                motion[:, :3, :3] = np.eye(3)
                motion[:, :3, 3] = qj[:, None] * s.axis
            X[:, j] = X[:, s.parent] @ (s.placement @ motion)
        return X

    def frame_poses(self, Q: NDArray[np.float64], frames: list[str] | tuple[str, ...]) -> NDArray[np.float64]:
        X = self.joint_poses(Q)
        out = np.empty((len(X), len(frames), 4, 4))
        for i, name in enumerate(frames):
            f = self.model.frames[_frame_id(self.model, name)]
            out[:, i] = X[:, f.parentJoint] @ f.placement.homogeneous
        return out


# --------------------------------------------------------------------------- CasADi FK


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
    specs = _joint_specs(model)
    R_W: list[Any] = [ca.SX.eye(3)]
    p_W: list[Any] = [ca.SX.zeros(3, 1)]
    for s in specs:
        Rp, pp = R_W[s.parent], p_W[s.parent]
        R_J = Rp @ ca.DM(s.placement[:3, :3])
        p_J = pp + Rp @ ca.DM(s.placement[:3, 3])
        qj = q_all[s.idx_q]
        if s.kind == "revolute":
            K = ca.DM(_skew(s.axis))
            R_J = R_J @ (ca.DM.eye(3) + ca.sin(qj) * K + (1 - ca.cos(qj)) * (K @ K))
        else:
            p_J = p_J + R_J @ (ca.DM(s.axis) * qj)
        R_W.append(R_J)
        p_W.append(p_J)
    outputs, names = [], []
    for fname in frames:
        f = model.frames[_frame_id(model, fname)]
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


# --------------------------------------------------------------------------- IK


@dataclass(frozen=True)
class IKConfig:
    """Settings of the damped-least-squares IK.

    ``tol_position`` (m) and ``tol_rotation`` (rad) decide success; ``orientation_weight``
    (m/rad) scales the rotation error against the position error; ``damping`` is the
    constant part of the Levenberg-Marquardt damping (the rest is half the squared error,
    after Sugihara 2011); ``max_step`` (rad) caps a joint update; ``limit_margin`` (rad)
    keeps solutions strictly inside the joint limits; ``posture_gain`` pulls the
    redundant (null-space) direction toward a reference posture; ``n_restarts`` random
    restarts are tried for a single target that fails from its initial guess;
    ``max_joint_step`` (rad) is the largest change between consecutive path points
    accepted as continuous.
    """

    tol_position: float = 1e-5
    tol_rotation: float = 1e-4
    orientation_weight: float = 0.2
    damping: float = 1e-6
    max_iters: int = 200
    max_step: float = 0.3
    limit_margin: float = 1e-3
    posture_gain: float = 0.1
    n_restarts: int = 8
    max_joint_step: float = 0.35

    def __post_init__(self) -> None:
        for name in ("tol_position", "tol_rotation", "orientation_weight", "max_step", "max_joint_step"):
            if not getattr(self, name) > 0:
                raise ValueError(f"IKConfig.{name} must be positive, got {getattr(self, name)}")
        for name in ("damping", "limit_margin", "posture_gain"):
            if getattr(self, name) < 0:
                raise ValueError(f"IKConfig.{name} must be non-negative, got {getattr(self, name)}")
        if self.max_iters < 1 or self.n_restarts < 0:
            raise ValueError("IKConfig.max_iters must be >= 1 and n_restarts >= 0")


@dataclass
class IKResult:
    """One IK solve. ``q`` (7,) is the best configuration found (inside the limits), whether
    or not ``success``; ``status`` is ``"ok"``, ``"out_of_reach"`` (beyond the arm's reach,
    not attempted) or ``"not_converged"``; errors in m and rad."""

    success: bool
    status: str
    q: NDArray[np.float64]
    position_error: float
    rotation_error: float
    iterations: int
    time_s: float


@dataclass
class IKPathResult:
    """IK of a Cartesian path. ``q_path`` (n_points, 7); ``failed_indices`` the points not
    reached within tolerance; ``status`` ``"ok"``, ``"unreachable"``, ``"discontinuous"``
    (a joint step larger than ``IKConfig.max_joint_step`` between consecutive points, at
    ``discontinuities``) or ``"invalid_input"``."""

    success: bool
    status: str
    q_path: NDArray[np.float64]
    position_errors: NDArray[np.float64]
    rotation_errors: NDArray[np.float64]
    failed_indices: list[int] = field(default_factory=list)
    discontinuities: list[int] = field(default_factory=list)
    max_joint_step: float = 0.0
    iterations: int = 0
    time_s: float = 0.0
    message: str = ""


class _IKSolver:
    def __init__(self, model: pin.Model, config: IKConfig, data: pin.Data | None, frame: str,
                 finger_opening: float) -> None:
        self.model = model
        self.cfg = config
        self.data = data or model.createData()
        self.fid = _frame_id(model, frame)
        self.lo = model.lowerPositionLimit[:N_ARM] + config.limit_margin
        self.hi = model.upperPositionLimit[:N_ARM] - config.limit_margin
        self.finger = np.full(model.nq - N_ARM, finger_opening)
        # reach bound: distance from the shoulder (joint 2) to the tool, by the triangle inequality
        chain = _joint_specs(model)
        f = model.frames[self.fid]
        self.shoulder = chain[0].placement[:3, 3] + chain[1].placement[:3, 3]
        self.reach = sum(np.linalg.norm(s.placement[:3, 3]) for s in chain[2:N_ARM]) + np.linalg.norm(
            f.placement.translation
        )

    def errors(self, q: NDArray, p_t: NDArray, R_t: NDArray | None) -> tuple[NDArray, float, float]:
        pin.forwardKinematics(self.model, self.data, np.concatenate([q, self.finger]))
        X = pin.updateFramePlacement(self.model, self.data, self.fid)
        e_p = p_t - X.translation
        e_R = pin.log3(R_t @ X.rotation.T) if R_t is not None else np.zeros(3)
        return np.concatenate([e_p, self.cfg.orientation_weight * e_R]), float(np.linalg.norm(e_p)), float(
            np.linalg.norm(e_R)
        )

    def solve(self, p_t: NDArray, R_t: NDArray | None, q0: NDArray, q_ref: NDArray) -> IKResult:
        t0 = time.perf_counter()
        cfg = self.cfg
        if np.linalg.norm(p_t - self.shoulder) > self.reach:
            q = np.clip(q0, self.lo, self.hi)
            _, ep, eR = self.errors(q, p_t, R_t)
            return IKResult(False, "out_of_reach", q, ep, eR, 0, time.perf_counter() - t0)
        rows = slice(0, 6) if R_t is not None else slice(0, 3)
        q = np.clip(q0, self.lo, self.hi)
        ep = eR = np.inf
        for it in range(cfg.max_iters + 1):
            e, ep, eR = self.errors(q, p_t, R_t)
            if ep <= cfg.tol_position and (R_t is None or eR <= cfg.tol_rotation):
                return IKResult(True, "ok", q, ep, eR, it, time.perf_counter() - t0)
            if it == cfg.max_iters:
                break
            J = pin.computeFrameJacobian(
                self.model, self.data, np.concatenate([q, self.finger]), self.fid,
                pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
            )[:, :N_ARM].copy()
            J[3:] *= cfg.orientation_weight
            J, e = J[rows], e[rows]
            lam = cfg.damping + 0.5 * float(e @ e)
            free = np.ones(N_ARM, dtype=bool)
            for _ in range(N_ARM):
                Jf = J * free
                dq = np.linalg.solve(Jf.T @ Jf + lam * np.eye(N_ARM), Jf.T @ e)
                if cfg.posture_gain > 0:
                    Jp = np.linalg.pinv(Jf)
                    dq += (np.eye(N_ARM) - Jp @ Jf) @ (cfg.posture_gain * (q_ref - q) * free)
                n = np.max(np.abs(dq))
                if n > cfg.max_step:
                    dq *= cfg.max_step / n
                out = free & (((q + dq) < self.lo) & (dq < 0) | ((q + dq) > self.hi) & (dq > 0))
                if not out.any():
                    break
                free &= ~out
            q = np.clip(q + dq * free, self.lo, self.hi)
        return IKResult(False, "not_converged", q, ep, eR, cfg.max_iters, time.perf_counter() - t0)


def _check_target(p: NDArray, R: NDArray | None) -> tuple[NDArray, NDArray | None]:
    p = np.asarray(p, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"an IK target position has shape (3,) and is finite; got {p!r}")
    if R is not None:
        R = np.asarray(R, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError("an IK target rotation is a (3, 3) rotation matrix")
    return p, R


def solve_ik(
    model: pin.Model,
    p_target: NDArray[np.float64],
    R_target: NDArray[np.float64] | None = None,
    q_init: NDArray[np.float64] | None = None,
    config: IKConfig | None = None,
    data: pin.Data | None = None,
    rng: np.random.Generator | None = None,
    frame: str = TOOL_FRAME,
    finger_opening: float = DEFAULT_FINGER_OPENING,
) -> IKResult:
    """Joint configuration (7,) placing ``frame`` at ``p_target`` (3,), m, and, if given,
    rotation ``R_target`` (3, 3), within the joint limits.

    Starts at ``q_init`` (default :data:`models.franka.READY_Q`); if that fails, tries
    ``config.n_restarts`` random configurations drawn with ``rng`` (default seed 0) and
    returns the best. An unreachable target gives ``success=False``, never an exception;
    malformed input (wrong shapes, NaN) raises ``ValueError``.
    """
    cfg = config or IKConfig()
    p, R = _check_target(p_target, R_target)
    q0 = READY_Q.copy() if q_init is None else full_configuration(model, q_init)[:N_ARM]
    solver = _IKSolver(model, cfg, data, frame, finger_opening)
    best = solver.solve(p, R, q0, q0)
    if best.success or best.status == "out_of_reach":
        return best
    rng = rng or np.random.default_rng(0)
    total_iters, total_time = best.iterations, best.time_s
    for _ in range(cfg.n_restarts):
        qr = rng.uniform(solver.lo, solver.hi)
        res = solver.solve(p, R, qr, q0)
        total_iters += res.iterations
        total_time += res.time_s
        if (res.success, -res.position_error - res.rotation_error) > (best.success, -best.position_error - best.rotation_error):
            best = res
        if best.success:
            break
    best.iterations, best.time_s = total_iters, total_time
    return best


def solve_ik_path(
    model: pin.Model,
    p_path: NDArray[np.float64],
    R_target: NDArray[np.float64] | None = None,
    q_start: NDArray[np.float64] | None = None,
    config: IKConfig | None = None,
    data: pin.Data | None = None,
    rng: np.random.Generator | None = None,
    frame: str = TOOL_FRAME,
    finger_opening: float = DEFAULT_FINGER_OPENING,
) -> IKPathResult:
    """IK of a Cartesian path ``p_path`` (n_points, 3), m, with a fixed (3, 3) or per-point
    (n_points, 3, 3) orientation, the posture chosen continuously.

    The first point is solved from ``q_start`` (default ``READY_Q``, with restarts); each
    next point is warm-started from the previous solution, whose posture the null-space
    task keeps, so the joint path follows the branch of the start. Points that cannot be
    reached within tolerance are listed in ``failed_indices``; large joint jumps in
    ``discontinuities``. Never raises for unreachable points.
    """
    t0 = time.perf_counter()
    cfg = config or IKConfig()
    P = np.asarray(p_path, dtype=float)
    n = len(P) if P.ndim == 2 else 0
    empty = np.zeros((0, N_ARM))
    if P.ndim != 2 or P.shape[1] != 3 or n == 0 or not np.all(np.isfinite(P)):
        return IKPathResult(False, "invalid_input", empty, np.zeros(0), np.zeros(0),
                            message=f"p_path must be a finite (n_points, 3) array, got shape {P.shape}")
    if R_target is None:
        Rs: list[NDArray | None] = [None] * n
    else:
        Ra = np.asarray(R_target, dtype=float)
        if Ra.shape == (3, 3):
            Rs = [Ra] * n
        elif Ra.shape == (n, 3, 3):
            Rs = list(Ra)
        else:
            return IKPathResult(False, "invalid_input", empty, np.zeros(0), np.zeros(0),
                                message=f"R_target must be (3, 3) or ({n}, 3, 3), got {Ra.shape}")
    solver = _IKSolver(model, cfg, data, frame, finger_opening)
    Q = np.empty((n, N_ARM))
    ep, eR = np.empty(n), np.empty(n)
    failed: list[int] = []
    iters = 0
    first = solve_ik(model, P[0], Rs[0], q_start, cfg, solver.data, rng, frame, finger_opening)
    Q[0], ep[0], eR[0], iters = first.q, first.position_error, first.rotation_error, first.iterations
    if not first.success:
        failed.append(0)
    for k in range(1, n):
        res = solver.solve(P[k], Rs[k], Q[k - 1], Q[k - 1])
        Q[k], ep[k], eR[k] = res.q, res.position_error, res.rotation_error
        iters += res.iterations
        if not res.success:
            failed.append(k)
    steps = np.max(np.abs(np.diff(Q, axis=0)), axis=1) if n > 1 else np.zeros(0)
    jumps = [int(k) + 1 for k in np.flatnonzero(steps > cfg.max_joint_step)]
    status = "unreachable" if failed else ("discontinuous" if jumps else "ok")
    msg = ""
    if failed:
        msg = f"{len(failed)} of {n} points not reached (first: index {failed[0]}, error {ep[failed[0]]:.3g} m)"
    elif jumps:
        msg = f"joint step above {cfg.max_joint_step} rad before points {jumps[:5]}"
    return IKPathResult(
        success=status == "ok", status=status, q_path=Q, position_errors=ep, rotation_errors=eR,
        failed_indices=failed, discontinuities=jumps,
        max_joint_step=float(steps.max()) if steps.size else 0.0,
        iterations=iters, time_s=time.perf_counter() - t0, message=msg,
    )
