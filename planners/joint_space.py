"""The joint-space optimiser for the Franka, and the timing of its path.

Decision variables: the joint positions q_1 .. q_{n-1} (7 each) at the knots
t_k = k / (n - 1); q_0 is the start configuration (IK of the pick pose with the grasp
orientation, solved once to 1e-9 m), so the start is kept exactly. The end-effector
(tool = cube centre) position p(q) and rotation R(q) are the symbolic forward kinematics
of ``models.franka.symbolic_fk.tool_fk_function`` (Pinocchio's model composed in CasADi). Cost
(per knot, as in :mod:`planners.cartesian`):

    J / n = (1/n) sum_k -log(pi*(p(q_k) | t_k) / peak_k + eps)                  policy
          + smoothness (1/n) sum_k ||(n-1)^2 (p_{k+1} - 2 p_k + p_{k-1}) / s||^2  smoothness
          + orientation (1/n) sum_k ||R(q_k) - R_WT||_F^2                          keep the grasp
          + posture (1/n) sum_k ||q_k - q_0||^2                                    posture regulariser
          + joint_smoothness (1/n) sum_k ||(n-1)^2 (q_{k+1} - 2 q_k + q_{k-1})||^2   smooth joints

subject to p(q_{n-1}) = goal (the place pose, exactly), the joint position limits (minus
``limit_margin``), and the joint velocity limits at the nominal duration,
|q_{k+1} - q_k| <= velocity_fraction * v_max * duration / (n - 1).

IPOPT needs the exact Hessian here (L-BFGS did not converge on this problem).

:func:`time_path` then times the plan's joint path (the knot path resampled at the
policy's phases, what the executor runs) with :func:`models.franka.timing.time_joint_path`:
TOPPRA's time-optimal timing within ``time_fraction`` of the Panda's velocity and
acceleration limits, stretched until the 1 kHz reference the arm tracks is within every
limit of the published table (jerk and torque rate included), and never faster than the
demonstrations' pace (``min_duration``).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from models.franka.limits import DEFAULT_FINGER_OPENING
from negfb_control.data import Trajectory
from negfb_control.scene import Scene
from negfb_control.view import PolicyView
from planners.cartesian import (
    _CACHE,
    SUCCESS_STATUSES,
    OptimiseConfig,
    SolveSummary,
    _mask_apart,
    _resample,
    compiled_knot_functions,
    ipopt_options,
    knot_costs,
    knot_times,
    path_cost,
    path_cost_smoothness,
    path_scale,
    pin_ends,
    with_overrides,
)
from planners.density import (
    build_knot_densities,
    keep_alive,
    knot_cost_curvature,
    knot_cost_given_mask,
    knot_curvature_given_mask,
    mask_callback,
)

if TYPE_CHECKING:
    from models.franka.task import FrankaTask
    from planners.generator import PathProblem

__all__ = [
    "JointConfig",
    "JointResult",
    "FrankaOptimiser",
    "time_path",
    "shared_optimiser",
    "joint_space_problems",
    "FRANKA_OPTIMISE_CONFIG",
]

#: The Franka's default settings: a smaller smoothness weight than the point robots' (1e-3),
#: so that the tool path can bend around a region learnt from failures within the
#: demonstrations' spread instead of shifting as a whole (measured: docs/benchmarks.md).
FRANKA_OPTIMISE_CONFIG = OptimiseConfig(smoothness=1e-4)


@dataclass(frozen=True)
class JointConfig:
    """Settings of the joint-space optimiser (on top of the Cartesian ``OptimiseConfig``).

    n_knots: knots of the joint path. orientation: weight of ||R - R_WT||_F^2. posture:
    weight of ||q - q_0||^2 (rad^-2). joint_smoothness: weight of the joints' second
    differences (per phase^2, like the Cartesian term but in rad). limit_margin (rad):
    distance kept from the position limits. velocity_fraction: share of the velocity limit
    allowed at the nominal duration. time_fraction: share of the velocity and acceleration
    limits the timing uses. min_duration (s): the shortest path duration (``None``: the
    task's nominal duration, the demonstrations' pace, so the arm never moves faster than
    the person showed it unless the limits ask for more time).
    """

    n_knots: int = 50
    orientation: float = 1.0
    posture: float = 1e-3
    joint_smoothness: float = 1e-5
    limit_margin: float = 0.02
    velocity_fraction: float = 0.5
    time_fraction: float = 0.8
    min_duration: float | None = None

    def __post_init__(self) -> None:
        if self.n_knots < 3:
            raise ValueError("n_knots must be at least 3")
        for name in ("orientation", "posture", "joint_smoothness", "limit_margin"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be non-negative")
        for name in ("velocity_fraction", "time_fraction"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1]")
        if self.min_duration is not None and self.min_duration <= 0:
            raise ValueError("min_duration must be positive")


@dataclass
class JointResult(SolveSummary):
    """One joint-space solve of the Franka's path problem.

    ``q`` (n_knots, 7) rad, ``p`` (n_knots, 3) m the tool path, ``t`` (n_knots,) phases,
    ``times`` (n_knots,) s, and ``plan_times`` (n_steps,) s the times :func:`time_path`
    gave the plan's joint path (at the policy's phases); the rest as in
    ``planners.cartesian.OptimiseResult``.
    """

    success: bool
    status: str
    q: NDArray[np.float64]
    p: NDArray[np.float64]
    t: NDArray[np.float64]
    times: NDArray[np.float64]
    cost: float
    iterations: int
    solve_s: float
    build_s: float
    q_init: NDArray[np.float64]
    stats: dict[str, Any] = field(default_factory=dict)
    plan_times: NDArray[np.float64] | None = None
    #: set by :meth:`JointProblem.optimise` for ``timed=False``; :meth:`JointProblem.finish` times it
    untimed: bool = field(default=False, repr=False, compare=False)


def time_path(
    q: NDArray[np.float64],
    fraction: float = 0.8,
    min_duration: float = 1.0,
    finger_opening: float = DEFAULT_FINGER_OPENING,
) -> tuple[NDArray[np.float64], float, dict[str, Any]]:
    """Sample times (n,) s of the joint path ``q`` (n, 7) within the Panda's limits.

    Parameters
    ----------
    q
        Joint path (n, 7) rad, from rest to rest.
    fraction
        Share of the velocity and acceleration limits TOPPRA may use.
    min_duration
        The shortest duration (s).
    finger_opening
        Finger position (m) for the dynamics of the torque checks.

    Returns
    -------
    times, T, info
        Times (n,) from 0, the duration T (s), and ``info``: ``toppra_s`` (TOPPRA's
        duration before any stretch), ``timing_stretches`` and ``timing_violation`` (the
        first limit still broken, :meth:`models.franka.timing.LimitViolation.describe`,
        or ``None``).
    """
    from models.franka.timing import time_joint_path

    timing = time_joint_path(
        q, fraction=fraction, min_duration=min_duration, finger_opening=finger_opening
    )
    info = {
        "toppra_s": timing.toppra_s,
        "timing_stretches": timing.stretches,
        "timing_violation": None if timing.violation is None else timing.violation.describe(),
    }
    return timing.times, timing.duration, info


class FrankaOptimiser:
    """The joint-space optimiser for one Franka scene (the model and FK are built once).

    It is the Franka's path problem for :class:`planners.generator.OptimiseGenerator`
    (``guess_from_draw``, ``solve``, ``plan_fields``, ...).
    """

    def __init__(
        self,
        scene: Scene,
        config: OptimiseConfig | None = None,
        joint_config: JointConfig | None = None,
        task: FrankaTask | None = None,
        model: Any = None,
    ) -> None:
        from models.franka.ik import IKConfig, solve_ik
        from models.franka.robot import joint_limits, load_panda
        from models.franka.symbolic_fk import tool_fk_function
        from models.franka.task import franka_task

        self.scene = scene
        #: the scene's validated ``[franka]`` table (given by the caller that has it, else validated here)
        self.task = task or franka_task(scene)
        self.config = config or FRANKA_OPTIMISE_CONFIG
        self.joint_config = joint_config or JointConfig()
        #: the Panda's Pinocchio model (the caller's, if it has one loaded; read, never changed)
        self.model = model if model is not None else load_panda()[0]
        self.limits = joint_limits(self.model)
        self.fk = tool_fk_function(self.model)
        self.ik_config = IKConfig(tol_position=1e-9, tol_rotation=1e-8, max_iters=500)
        start = solve_ik(
            self.model,
            self.task.pick,
            self.task.R_WT,
            config=self.ik_config,
            finger_opening=self.task.finger_opening,
        )
        if not start.success:
            raise RuntimeError(
                f"the pick pose {self.task.pick.tolist()} is not reachable ({start.status})"
            )
        self.q_start = start.q
        q_sym = ca.SX.sym("q", 7)
        self._fk_num = ca.Function("p", [q_sym], [self.fk(q_sym)[0]])

    def tool_positions(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """p_WT (n, 3) m of joint configurations (n, 7), from the same symbolic FK."""
        q = np.atleast_2d(q)
        return np.asarray(self._fk_num.map(len(q))(q.T)).T

    def ik_guess(self, p: NDArray[np.float64]) -> tuple[NDArray[np.float64], dict[str, Any]]:
        """A joint path (n, 7) following the Cartesian path ``p`` (n, 3) with the grasp orientation.

        Damped least squares from the start configuration; unreachable points keep the
        best configuration found.
        """
        from models.franka.ik import IKConfig, solve_ik_path

        res = solve_ik_path(
            self.model,
            p,
            self.task.R_WT,
            q_start=self.q_start,
            config=IKConfig(max_iters=50, n_restarts=0),
            finger_opening=self.task.finger_opening,
        )
        q = res.q_path.copy()
        q[0] = self.q_start
        return q, {
            "ik_status": res.status,
            "ik_failed_points": len(res.failed_indices),
            "ik_s": res.time_s,
        }

    def _build(
        self, density: Any, n: int, n_theta: int, with_solver: bool = True
    ) -> tuple[Any, ca.Function]:
        """The NLP for ``n`` knots, with every number (density, start, goal, grasp) a parameter."""
        cfg, jc = self.config, self.joint_config
        Z = ca.MX.sym("q", 7, n - 1)
        par = ca.MX.sym("p", n_theta * n + 7 + 3 + 3 + 9)
        o = n_theta * n
        Theta = ca.reshape(par[:o], n_theta, n)
        q_s, goal, inv_s = par[o : o + 7], par[o + 7 : o + 10], par[o + 10 : o + 13]
        R_ref = ca.reshape(par[o + 13 : o + 22], 3, 3)
        Q = ca.horzcat(q_s, Z)
        knot_cost = None
        knot_wise = density.mode == "analytic" and cfg.knot_hessian
        # the tool path's forward kinematics, compiled as cfg.compile asks where IPOPT is given
        # the derivatives (its structure is the robot's alone); the goal constraint keeps the
        # differentiable one, whose Jacobian CasADi takes
        fk_path = (
            compiled_knot_functions([self.fk], cfg)[0] if with_solver and knot_wise else self.fk
        )
        P, R = fk_path.map(n)(Q)  # (3, n), (3, 3n)
        # the blurred mask at the tool positions, evaluated apart (cfg.mask_apart): P, dP, d2P;
        # not for the cost alone (cost_function), which CasADi differentiates
        mask = mask_callback(density, n) if with_solver and _mask_apart(density, cfg) else None
        mask_args = [] if mask is None else list(mask(P))
        if with_solver and knot_wise:
            cost = (
                knot_cost_given_mask(density, cfg.eps)
                if mask is not None
                else knot_costs(density, cfg.eps)
            )
            (knot_cost,) = compiled_knot_functions(
                [cost], cfg, holds_mask=mask is None and density.protected is not None
            )
        J, nll, smooth = path_cost(
            density,
            P,
            Theta,
            inv_s,
            cfg.smoothness,
            cfg.eps,
            knot_cost,
            mask_args[0] if mask_args else None,
        )
        orient = ca.sumsqr(R[:, 3:] - ca.repmat(R_ref, 1, n - 1)) / n
        posture = ca.sumsqr(Z - ca.repmat(q_s, 1, n - 1)) / n
        c = float((n - 1) ** 2)
        jsmooth = ca.sumsqr(c * (Q[:, 2:] - 2 * Q[:, 1:-1] + Q[:, :-2])) / n
        total = J + jc.orientation * orient + jc.posture * posture + jc.joint_smoothness * jsmooth
        # the goal through its own FK call: the constraints and their Jacobian then touch the
        # last knot's kinematics alone, not the map over every knot
        g = ca.vertcat(self.fk(Z[:, -1])[0] - goal, ca.vec(Q[:, 1:] - Q[:, :-1]))
        zv = ca.vec(Z)
        parts = ca.Function("parts", [zv, par], [total, nll, smooth, orient, posture, P.T])
        keep_alive(parts, mask)  # the mask's callback is a Python object the function calls
        if not with_solver:
            return None, parts
        # expanded to scalars the NLP builds in 0.75 s of CPU against 0.16 s as it is, and with
        # the knot-wise derivatives (below) solves no faster, to the same bits: expanded only
        # where CasADi differentiates the whole path itself
        options = ipopt_options(cfg, expand=density.mode == "analytic" and not knot_wise)
        if knot_wise:
            options.update(
                self._knot_wise_derivatives(
                    density, Z, par, Theta, q_s, inv_s, R_ref, total, zv, mask_args, fk_path
                )
            )
        if (
            mask is not None
            or fk_path.is_a("External")
            or (knot_cost is not None and knot_cost.is_a("External"))
        ):
            # a compiled function or the mask's callback has no derivatives: no multipliers
            # of the parameters
            options.update(no_nlp_grad=True, calc_lam_p=False, calc_lam_x=False)
        solver = ca.nlpsol("joint_space", "ipopt", {"x": zv, "p": par, "f": total, "g": g}, options)
        keep_alive(solver, mask)
        return solver, parts

    def _knot_wise_derivatives(
        self,
        density: Any,
        Z: Any,
        par: Any,
        Theta: Any,
        q_s: Any,
        inv_s: Any,
        R_ref: Any,
        total: Any,
        zv: Any,
        mask_args: list[Any] | None = None,
        fk_path: ca.Function | None = None,
    ) -> dict[str, ca.Function]:
        """IPOPT's ``grad_f`` and ``hess_lag`` assembled knot by knot, with the exact second derivatives.

        The objective is ``sum_k phi_k(q_k) + psi(P) + chi(Q)``: the per-knot terms (policy,
        orientation, posture), the tool path's smoothness (a quadratic in the tool positions
        ``P = p(Q)``) and the joints' (a quadratic in ``Q``); the only constraint with
        curvature is the goal, ``p(q_{n-1}) = goal``. So, with ``w_k = sigma dpsi/dP_k`` (plus
        the goal's multipliers at the last knot),

            grad = [grad phi_k + J_k^T dpsi/dP_k]_k + grad chi
            hess = blockdiag_k hess_q (sigma phi_k + w_k . p(q_k)) + J^T (sigma hess psi) J + sigma hess chi

        with ``J = blockdiag_k dp/dq (q_k)``. Each knot's terms are differentiated once, on one
        knot's expression in 7 variables, rather than through the whole path (the build of
        that Hessian, expanded, took seconds per feedback cycle).
        """
        cfg, jc = self.config, self.joint_config
        n = Z.shape[1] + 1
        q = ca.SX.sym("q", 7)
        th = ca.SX.sym("theta", density.function.size1_in(1))
        q0, R0, w, sig = (
            ca.SX.sym("q0", 7),
            ca.SX.sym("R0", 3, 3),
            ca.SX.sym("w", 3),
            ca.SX.sym("sigma"),
        )
        p_k, R_k = self.fk(q)
        J_k = ca.jacobian(p_k, q)
        # with the mask apart (mask_args: its value, gradient and Hessian at the tool
        # positions) the cost is c(p, P) at the given value, joined by the chain rule
        mask_args = mask_args or []
        pm, dP, d2P = ca.SX.sym("P"), ca.SX.sym("dP", 3), ca.SX.sym("d2P", 3, 3)
        mask_in = [pm, dP, d2P] if mask_args else []
        if mask_args:
            cost_k = knot_cost_given_mask(density, cfg.eps)(p_k, th, pm)
        else:
            cost_k = -ca.log(density.function(p_k, th) + cfg.eps)
        phi = (cost_k + jc.orientation * ca.sumsqr(R_k - R0) + jc.posture * ca.sumsqr(q - q0)) / n
        lag = sig * phi + ca.dot(w, p_k)
        g_k = ca.gradient(lag, q)
        if mask_args:  # the mask's part: (sigma / n) c_P J^T dP
            g_k = g_k + (sig / n) * ca.gradient(cost_k, pm) * ca.mtimes(J_k.T, dP)
        knot = ca.Function("knot_gradient", [q, th, q0, R0, w, sig, *mask_in[:2]], [g_k])
        # its Hessian by the chain rule through the tool position, so that the density is
        # differentiated in its 3 coordinates and the FK alone in the 7 joints (half the
        # operations of differentiating the composition in q):
        # hess = (sigma/n) J^T c_xx J + hess_q [v . p(q) + sigma (orientation + posture)]
        # with v = (sigma/n) c_x + w held fixed
        # (the density's Hessian with the blurred mask differentiated on its own)
        v = ca.SX.sym("v", 3)
        density_derivatives = (
            knot_curvature_given_mask(density, cfg.eps)
            if mask_args
            else knot_cost_curvature(density, cfg.eps)
        )
        fk_part = (
            ca.dot(v, p_k)
            + sig * (jc.orientation * ca.sumsqr(R_k - R0) + jc.posture * ca.sumsqr(q - q0)) / n
        )
        fk_hessian = ca.Function("fk_hessian", [q, v, q0, R0, sig], [ca.hessian(fk_part, q)[0]])
        cx, cxx = density_derivatives(p_k, th, *mask_in)
        H_k = (sig / n) * ca.mtimes([J_k.T, cxx, J_k]) + fk_hessian(
            q, (sig / n) * cx + w, q0, R0, sig
        )
        knot_h = ca.Function("knot_hessian", [q, th, q0, R0, w, sig, *mask_in], [H_k, J_k])
        knot, knot_h = compiled_knot_functions(
            [knot, knot_h], cfg, holds_mask=not mask_args and density.protected is not None
        )
        Q = ca.horzcat(q_s, Z)
        P = (fk_path or self.fk).map(n)(Q)[0]
        P0, Pz, inv = ca.MX.sym("P0", 3), ca.MX.sym("P", 3, n - 1), ca.MX.sym("inv_s", 3)
        psi = cfg.smoothness * path_cost_smoothness(ca.horzcat(P0, Pz), inv)
        Pv = ca.vec(Pz)
        psi_gradient = ca.Function("psi_gradient", [P0, Pz, inv], [ca.gradient(psi, Pv)])
        hess_psi = ca.Function("psi_hessian", [inv], [ca.hessian(psi, Pv)[0]])(
            inv_s
        )  # a quadratic: constant in P
        dpsi = ca.reshape(psi_gradient(P[:, 0], P[:, 1:], inv_s), 3, n - 1)
        c = float((n - 1) ** 2)
        chi = jc.joint_smoothness * ca.sumsqr(c * (Q[:, 2:] - 2 * Q[:, 1:-1] + Q[:, :-2])) / n
        args = (Z, Theta[:, 1:], ca.repmat(q_s, 1, n - 1), ca.repmat(R_ref, 1, n - 1))
        # the mask at knots 1 .. n-1: its value (1, n), gradient (3, n), Hessian (3, 3 n) less knot 0
        at_knots = [a[:, a.shape[1] // n :] for a in mask_args]
        G = knot.map(n - 1)(*args, dpsi, 1.0, *at_knots[:2])
        grad = ca.vec(G) + ca.gradient(chi, zv)
        sigma = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", 3 + 7 * (n - 1))
        W = sigma * dpsi + ca.horzcat(ca.MX.zeros(3, n - 2), lam_g[:3])
        H, Jp = knot_h.map(n - 1)(*args, W, sigma, *at_knots)
        blocks = ca.diagcat(*[H[:, 7 * k : 7 * (k + 1)] for k in range(n - 1)])
        J = ca.diagcat(*[Jp[:, 7 * k : 7 * (k + 1)] for k in range(n - 1)])
        hess = blocks + sigma * (ca.mtimes([J.T, hess_psi, J]) + ca.hessian(chi, zv)[0])
        # left as MX: expanded to scalars they evaluate no faster (measured) and build 4 times slower
        return {
            "grad_f": ca.Function("grad_f", [zv, par], [total, grad]),
            "hess_lag": ca.Function("hess_lag", [zv, par, sigma, lam_g], [ca.triu(hess)]),
        }

    def cost_function(
        self, view: PolicyView, q: NDArray[np.float64]
    ) -> tuple[ca.Function, NDArray[np.float64]]:
        """The objective IPOPT sees as ``J(z)``, and ``z`` of the joint path ``q`` (n_knots, 7).

        ``z`` is the stacked q_1..q_{n-1}; the pair is for tests and inspection.
        """
        cfg = self.config
        n = len(q)
        t = knot_times(n)
        mu0 = view.mu(self.tool_positions(q)) if cfg.mask == "initial" else None
        density = build_knot_densities(view, t, cfg.density, cfg.mask, cfg.mask_sigma, mu0)
        _, parts = self._build(density, n, density.theta.shape[0], with_solver=False)
        par = self._parameters(view, density)
        z = ca.MX.sym("z", 7 * (n - 1))
        return ca.Function("J", [z], [parts(z, par)[0]]), np.asarray(q[1:], float).ravel()

    def _parameters(self, view: PolicyView, density: Any) -> NDArray[np.float64]:
        return np.concatenate(
            [
                density.theta.ravel(order="F"),
                self.q_start,
                self.task.place,
                np.full(3, 1.0 / path_scale(view)),
                self.task.R_WT.ravel(order="F"),
            ]
        )

    def optimise(
        self, view: PolicyView, q_init: NDArray[np.float64], timed: bool = True
    ) -> JointResult:
        """Minimise J over joint paths from ``q_init`` (n_knots, 7); see the module docstring.

        ``timed=False`` leaves a finite solve untimed (``plan_times`` None, ``times`` the
        phases, ``duration_s`` NaN) for :meth:`finish` to time later: the generator times
        only the start it keeps, as the timing changes nothing of the choice.
        """
        cfg, jc = self.config, self.joint_config
        t_build = time.perf_counter()
        n = jc.n_knots
        t = knot_times(n)
        q_init = np.asarray(q_init, float)
        if len(q_init) != n:
            q_init = _resample(q_init, knot_times(len(q_init)), t)
        lo = self.limits.lower + jc.limit_margin
        hi = self.limits.upper - jc.limit_margin
        q0 = np.clip(q_init, lo, hi)
        q0[0] = self.q_start
        nan_p = np.full((n, 3), np.nan)
        try:
            mu0 = view.mu(self.tool_positions(q0)) if cfg.mask == "initial" else None
            density = build_knot_densities(view, t, cfg.density, cfg.mask, cfg.mask_sigma, mu0)
            n_theta = density.theta.shape[0]
            key = None if density.key is None else ("joint", n, density.key, cfg, jc)
            (solver, parts), cached = _CACHE.get(key, lambda: self._build(density, n, n_theta))
        except Exception as exc:  # noqa: BLE001 -- a failed build is a reported outcome
            return JointResult(
                False,
                f"error: {type(exc).__name__}: {exc}",
                q0,
                nan_p,
                t,
                t.copy(),
                float("nan"),
                0,
                0.0,
                time.perf_counter() - t_build,
                q0,
            )
        build_s = time.perf_counter() - t_build
        par = self._parameters(view, density)
        dq_max = jc.velocity_fraction * self.limits.velocity * self.task.duration / (n - 1)
        lbg = np.concatenate([np.zeros(3), np.tile(-dq_max, n - 1)])
        ubg = np.concatenate([np.zeros(3), np.tile(dq_max, n - 1)])
        z0 = q0[1:].ravel()
        accepted = SUCCESS_STATUSES if cfg.accept_acceptable else SUCCESS_STATUSES[:1]
        try:
            t_solve, c_solve = time.perf_counter(), time.process_time()
            sol = solver(
                x0=z0, p=par, lbx=np.tile(lo, n - 1), ubx=np.tile(hi, n - 1), lbg=lbg, ubg=ubg
            )
            solve_s, solve_cpu_s = time.perf_counter() - t_solve, time.process_time() - c_solve
            st = solver.stats()
            status = str(st.get("return_status", "unknown"))
            iterations = int(st.get("iter_count", -1))
            z = np.asarray(sol["x"]).ravel()
        except Exception as exc:  # noqa: BLE001 -- IPOPT errors are reported outcomes
            return JointResult(
                False,
                f"error: {type(exc).__name__}: {exc}",
                q0,
                nan_p,
                t,
                t.copy(),
                float("nan"),
                0,
                0.0,
                build_s,
                q0,
                dict(density.info),
            )
        q = np.vstack([self.q_start, z.reshape(n - 1, 7)])
        total_v, nll_v, smooth_v, orient_v, post_v, p = parts(z, par)
        p = np.asarray(p)
        cost = float(total_v)
        finite = bool(np.all(np.isfinite(q)) and np.isfinite(cost))
        if not finite:
            status = "nan"
        phases = np.asarray(view.times, float)
        timing: dict[str, Any] = {}
        plan_times: NDArray[np.float64] | None
        if finite and timed:
            plan_times, duration, timing = self._time(q, t, phases)
            times = np.interp(t, phases, plan_times)
        elif finite:  # timed by finish()
            plan_times, times, duration = None, t.copy(), float("nan")
        else:
            plan_times, times, duration = phases.copy(), t.copy(), float("nan")
        goal_error = float(np.linalg.norm(p[-1] - self.task.place)) if finite else float("nan")
        stats = dict(
            density.info,
            policy_cost=float(nll_v),
            smoothness_cost=float(smooth_v),
            orientation_cost=float(orient_v),
            posture_cost=float(post_v),
            duration_s=duration,
            goal_error_m=goal_error,
            initial_cost=float(parts(z0, par)[0]),
            solver_cached=cached,
            solve_cpu_s=solve_cpu_s,
            **timing,
        )
        result = JointResult(
            finite and status in accepted,
            status,
            q,
            p,
            t,
            times,
            cost,
            iterations,
            solve_s,
            build_s,
            q0,
            stats,
            plan_times,
        )
        if finite and not timed:
            result.untimed = True
        return result

    def _time(
        self, q: NDArray[np.float64], t: NDArray[np.float64], phases: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], float, dict[str, Any]]:
        """:func:`time_path` of the knot path ``q`` at ``t``, resampled at the policy's ``phases``."""
        jc = self.joint_config
        return time_path(
            _resample(q, t, phases),
            jc.time_fraction,
            jc.min_duration or self.task.duration,
            self.task.finger_opening,
        )

    def finish(self, result: JointResult, view: PolicyView) -> JointResult:
        """Time ``result`` if :meth:`optimise` left it untimed (``timed=False``); else return it as is.

        Fills ``plan_times``, ``times`` and the stats ``duration_s``, ``toppra_s``,
        ``timing_stretches`` and ``timing_violation``, with the numbers ``optimise(...,
        timed=True)`` gives: the timing is a function of the joint path and the phases alone.
        """
        if not result.untimed:
            return result
        phases = np.asarray(view.times, float)
        plan_times, duration, timing = self._time(result.q, result.t, phases)
        result.untimed = False
        result.plan_times = plan_times
        result.times = np.interp(result.t, phases, plan_times)
        stats: dict[str, Any] = {}
        for (
            key,
            value,
        ) in result.stats.items():  # the keys in the order optimise(timed=True) gives them
            stats[key] = duration if key == "duration_s" else value
            if key == "solve_cpu_s":
                stats.update(timing)
        result.stats = stats
        return result

    # --- the path problem of planners.generator.OptimiseGenerator ---

    #: time every start's solve (the former route), not only the kept one's (:meth:`finish`); for tests
    _time_every_start = False

    def guess_from_draw(self, draw: Trajectory) -> tuple[NDArray[np.float64], dict[str, Any]]:
        """A joint path guess from a draw of the policy.

        The draw is resampled to the knots, its ends moved onto pick and place, then IK
        (:meth:`ik_guess`).
        """
        t = knot_times(self.joint_config.n_knots)
        p = pin_ends(_resample(draw.x, draw.t, t), t, self.task.pick, self.task.place)
        return self.ik_guess(p)

    def guess_from_result(self, result: JointResult) -> NDArray[np.float64]:
        """Restart from an earlier solution's joint path."""
        return result.q

    def solve(self, view: PolicyView, guess: NDArray[np.float64]) -> JointResult:
        """One joint-space solve from the joint path ``guess``, untimed; see :meth:`optimise` and :meth:`finish`."""
        return self.optimise(view, guess, timed=self._time_every_start)

    def finite(self, result: JointResult) -> bool:
        """Whether the solve's joint path is finite."""
        return bool(np.all(np.isfinite(result.q)))

    def plan_fields(self, result: JointResult, view: PolicyView) -> dict[str, Any]:
        """The plan of a solve: the tool path at the policy's phases, with joint path and times.

        The knot path is linearly resampled at those phases (``joint_path`` (n_steps, 7)
        rad, the same piecewise-linear path the checker interpolates), with the ``times``
        (n_steps,) s :func:`time_path` gave it.
        """
        phases = np.asarray(view.times, float)
        q = _resample(result.q, result.t, phases)
        times = (
            result.plan_times if result.plan_times is not None else phases * float(result.times[-1])
        )
        return {
            "trajectory": Trajectory(phases.copy(), self.tool_positions(q)),
            "joint_path": q,
            "times": np.asarray(times, float).copy(),
        }


_OPTIMISERS: dict[tuple, FrankaOptimiser] = {}


def shared_optimiser(
    scene: Scene,
    config: OptimiseConfig | None = None,
    joint_config: JointConfig | None = None,
    task: FrankaTask | None = None,
    model: Any = None,
) -> FrankaOptimiser:
    """One :class:`FrankaOptimiser` per scene and settings in this process.

    The loop builds a generator per trial, and loading the Panda and solving the start IK
    take about a second. ``task``, the scene's validated ``[franka]`` table, and ``model``,
    the Panda's loaded model, are used when the optimiser is first built.
    """
    key = (
        scene.source,
        scene.name,
        tuple(scene.start),
        tuple(scene.goal),
        repr(scene.extra),
        config,
        joint_config,
    )
    if key not in _OPTIMISERS:
        _OPTIMISERS[key] = FrankaOptimiser(scene, config, joint_config, task, model)
    return _OPTIMISERS[key]


def joint_space_problems(
    scene: Scene,
    config: OptimiseConfig | None = None,
    n_starts: int | None = None,
    compile: bool | None = None,
    task: FrankaTask | None = None,
    model: Any = None,
) -> tuple[PathProblem, Mapping[str, PathProblem]]:
    """The Franka's path problems (``planners.generator.ProblemFactory``): the shared joint-space one.

    It solves every view from its density (no cost model has a problem of its own on the
    arm); default settings :data:`FRANKA_OPTIMISE_CONFIG`, ``n_starts`` and ``compile``, if
    given, replacing theirs. ``task`` and ``model`` as :func:`shared_optimiser`'s.
    """
    config = with_overrides(config or FRANKA_OPTIMISE_CONFIG, n_starts, compile)
    return shared_optimiser(scene, config, task=task, model=model), {}
