"""Inverse kinematics of the Panda: damped least squares within the joint limits.

:func:`solve_ik` places the tool frame at a position ``p_WT`` (3,), m, and optionally a
rotation ``R_WT`` (3, 3); :func:`solve_ik_path` follows a Cartesian path (n_points, 3)
keeping the posture continuous. Joint angles in radians; configurations are arm
configurations (7,) (the fingers are held at ``finger_opening``, m). Unreachable targets
give a result with ``success`` and ``status``, never an exception.

Public API: :class:`IKConfig`, :func:`solve_ik` -> :class:`IKResult`,
:func:`solve_ik_path` -> :class:`IKPathResult`.

Reference: Sugihara, "Solvability-unconcerned inverse kinematics by the Levenberg-Marquardt
method", IEEE T-RO 2011 (the damping), Nakamura 1991 (null-space posture task).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from models.franka.fk import frame_id, joint_specs
from models.franka.limits import DEFAULT_FINGER_OPENING
from models.franka.robot import N_ARM, READY_Q, TOOL_FRAME, full_configuration

__all__ = ["IKConfig", "IKResult", "IKPathResult", "solve_ik", "solve_ik_path"]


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
        for name in (
            "tol_position",
            "tol_rotation",
            "orientation_weight",
            "max_step",
            "max_joint_step",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"IKConfig.{name} must be positive, got {getattr(self, name)}")
        for name in ("damping", "limit_margin", "posture_gain"):
            if getattr(self, name) < 0:
                raise ValueError(f"IKConfig.{name} must be non-negative, got {getattr(self, name)}")
        if self.max_iters < 1 or self.n_restarts < 0:
            raise ValueError("IKConfig.max_iters must be >= 1 and n_restarts >= 0")


@dataclass
class IKResult:
    """One IK solve.

    ``q`` (7,) is the best configuration found (inside the limits), whether or not
    ``success``; ``status`` is ``"ok"``, ``"out_of_reach"`` (beyond the arm's reach, not
    attempted) or ``"not_converged"``; errors in m and rad.
    """

    success: bool
    status: str
    q: NDArray[np.float64]
    position_error: float
    rotation_error: float
    iterations: int
    time_s: float


@dataclass
class IKPathResult:
    """IK of a Cartesian path.

    ``q_path`` (n_points, 7); ``failed_indices`` the points not reached within
    tolerance; ``status`` ``"ok"``, ``"unreachable"``, ``"discontinuous"`` (a joint step
    larger than ``IKConfig.max_joint_step`` between consecutive points, at
    ``discontinuities``) or ``"invalid_input"``.
    """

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
    def __init__(
        self,
        model: pin.Model,
        config: IKConfig,
        data: pin.Data | None,
        frame: str,
        finger_opening: float,
    ) -> None:
        self.model = model
        self.cfg = config
        self.data = data or model.createData()
        self.fid = frame_id(model, frame)
        self.lo = model.lowerPositionLimit[:N_ARM] + config.limit_margin
        self.hi = model.upperPositionLimit[:N_ARM] - config.limit_margin
        self.finger = np.full(model.nq - N_ARM, finger_opening)
        # reach bound: distance from the shoulder (joint 2) to the tool, by the triangle inequality
        chain = joint_specs(model)
        f = model.frames[self.fid]
        self.shoulder = chain[0].placement[:3, 3] + chain[1].placement[:3, 3]
        self.reach = sum(
            np.linalg.norm(s.placement[:3, 3]) for s in chain[2:N_ARM]
        ) + np.linalg.norm(f.placement.translation)

    def errors(self, q: NDArray, p_t: NDArray, R_t: NDArray | None) -> tuple[NDArray, float, float]:
        pin.forwardKinematics(self.model, self.data, np.concatenate([q, self.finger]))
        X = pin.updateFramePlacement(self.model, self.data, self.fid)
        e_p = p_t - X.translation
        e_R = pin.log3(R_t @ X.rotation.T) if R_t is not None else np.zeros(3)
        return (
            np.concatenate([e_p, self.cfg.orientation_weight * e_R]),
            float(np.linalg.norm(e_p)),
            float(np.linalg.norm(e_R)),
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
                self.model,
                self.data,
                np.concatenate([q, self.finger]),
                self.fid,
                pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
            )[:, :N_ARM].copy()
            J[3:] *= cfg.orientation_weight
            J, e = J[rows], e[rows]
            lam = cfg.damping + 0.5 * float(e @ e)
            free = np.ones(N_ARM, dtype=bool)
            posture = cfg.posture_gain * (q_ref - q)
            # at the reference posture (a path point's first iteration) the null-space task
            # adds zeros: its pseudo-inverse, a third of an iteration's time, is skipped
            pull = cfg.posture_gain > 0 and bool(posture.any())
            for _ in range(N_ARM):
                Jf = J * free
                dq = np.linalg.solve(Jf.T @ Jf + lam * np.eye(N_ARM), Jf.T @ e)
                if pull:
                    Jp = np.linalg.pinv(Jf)
                    dq += (np.eye(N_ARM) - Jp @ Jf) @ (posture * free)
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
        if (
            R.shape != (3, 3)
            or not np.allclose(R.T @ R, np.eye(3), atol=1e-6)
            or np.linalg.det(R) < 0
        ):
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
    """Joint configuration (7,) placing ``frame`` at ``p_target`` (3,), m, within the joint limits.

    If ``R_target`` (3, 3) is given, the frame's rotation is placed too.

    Starts at ``q_init`` (default :data:`models.franka.robot.READY_Q`); if that fails, tries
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
        if (res.success, -res.position_error - res.rotation_error) > (
            best.success,
            -best.position_error - best.rotation_error,
        ):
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
    """IK of a Cartesian path ``p_path`` (n_points, 3), m, the posture chosen continuously.

    The orientation ``R_target``, if given, is fixed (3, 3) or per point (n_points, 3, 3).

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
        return IKPathResult(
            False,
            "invalid_input",
            empty,
            np.zeros(0),
            np.zeros(0),
            message=f"p_path must be a finite (n_points, 3) array, got shape {P.shape}",
        )
    if R_target is None:
        Rs: list[NDArray | None] = [None] * n
    else:
        Ra = np.asarray(R_target, dtype=float)
        if Ra.shape == (3, 3):
            Rs = [Ra] * n
        elif Ra.shape == (n, 3, 3):
            Rs = list(Ra)
        else:
            return IKPathResult(
                False,
                "invalid_input",
                empty,
                np.zeros(0),
                np.zeros(0),
                message=f"R_target must be (3, 3) or ({n}, 3, 3), got {Ra.shape}",
            )
    solver = _IKSolver(model, cfg, data, frame, finger_opening)
    Q = np.empty((n, N_ARM))
    ep, eR = np.empty(n), np.empty(n)
    failed: list[int] = []
    iters = 0
    first = solve_ik(model, P[0], Rs[0], q_start, cfg, solver.data, rng, frame, finger_opening)
    Q[0], ep[0], eR[0], iters = (
        first.q,
        first.position_error,
        first.rotation_error,
        first.iterations,
    )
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
        success=status == "ok",
        status=status,
        q_path=Q,
        position_errors=ep,
        rotation_errors=eR,
        failed_indices=failed,
        discontinuities=jumps,
        max_joint_step=float(steps.max()) if steps.size else 0.0,
        iterations=iters,
        time_s=time.perf_counter() - t0,
        message=msg,
    )
