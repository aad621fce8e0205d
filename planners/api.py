"""The planners' Python API: optimise a path for a scene from a policy, and check it.

A researcher's loop without the command line::

    policy = build_policy("poe", demos)            # negfb_control: learn from demonstrations
    plan = optimise_path(policy, scene, rng)       # planners: a smooth path from the policy
    outcome = check_plan(scene, plan)              # models: the collision check and the goal
    if not outcome.success:
        policy.add_failure(plan.trajectory)        # negfb_control: learn from the failure

:func:`optimise_density` optimises a path through any density a user writes (an object
with ``log_density(t, x)`` and ``grad_log_density(t, x)`` on paired points), with the
same smoothness cost; an estimator of ``negfb_control.estimator`` is built in closed form
as :func:`optimise_path` builds its policy, a user's own density called back per iterate.

:func:`optimise_path` keeps one generator per scene and robot (the Franka's model and the
built solvers are reused), so calling it in a loop is cheap after the first call. The robot
is what the calls are given, not read from the scene: a point robot by default, the Franka
with ``problem_factory=planners.joint_space.joint_space_problems`` and
``check_plan(..., executor=models.franka.executor.FrankaCheckExecutor)`` (the command line
gives each robot kind's, ``negfb.robots``).
"""

from __future__ import annotations

import math
import numbers
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any, Protocol

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from negfb_control.identity import scene_sha256
from negfb_control.interfaces import Executor, KnotDensity, Outcome, Plan, Policy
from negfb_control.masks import MASK_BLUR
from negfb_control.scene import Scene
from negfb_control.validation import check_int, check_real, real_array
from planners.cartesian import (
    SUCCESS_STATUSES,
    OptimiseConfig,
    OptimiseResult,
    SolverCache,
    knot_times,
    solve_interior_knots,
)
from planners.density import build_knot_densities
from planners.generator import OptimiseGenerator, ProblemFactory, cartesian_problems

__all__ = ["optimise_path", "check_plan", "generator_for", "optimise_density", "Density"]

#: Most knots of :func:`optimise_density` (the solver's variables are d x (n_knots - 2)).
MAX_KNOTS = 10_000

#: generators and checkers by what the scene holds (its content hash, not its ``id()``, which a
#: new scene can reuse), at most :data:`_KEPT` of each
_KEPT = 8
_GENERATORS = SolverCache(_KEPT)
_CHECKERS = SolverCache(_KEPT)
#: :func:`optimise_density`'s closed-form solvers by structure (a replan of the same policy reuses its solver)
_DENSITY_SOLVERS = SolverCache(4)


def generator_for(
    scene: Scene,
    config: OptimiseConfig | None = None,
    problem_factory: ProblemFactory = cartesian_problems,
) -> OptimiseGenerator:
    """The ``optimise`` generator of ``scene`` with the robot's ``problem_factory``, cached.

    The default is a point robot's (the Cartesian problem); the Franka's is
    ``planners.joint_space.joint_space_problems`` (joint space), and
    ``negfb.robots.kind_of(scene).optimise_problems`` that of the scene's robot.
    """
    from planners.generator import make_optimise_generator

    return _GENERATORS.get(
        (scene_sha256(scene), config, problem_factory),
        lambda: make_optimise_generator(scene, config, problem_factory=problem_factory),
    )[0]


def optimise_path(
    policy: Policy,
    scene: Scene,
    rng: np.random.Generator | int | None = None,
    config: OptimiseConfig | None = None,
    problem_factory: ProblemFactory = cartesian_problems,
) -> Plan:
    """Optimise one path of ``policy`` for ``scene`` from a seeded draw of the policy.

    Returns the ``Plan`` the feedback loop would get: ``trajectory`` (the Cartesian or tool
    path), ``status`` (``"ok"`` or IPOPT's), ``stats`` (iterations, solve seconds, cost),
    and for the Franka ``joint_path`` and ``times`` (s). Never raises for a failed solve.
    ``problem_factory`` is the robot's path problems (:func:`generator_for`): a point
    robot's by default, for the Franka ``planners.joint_space.joint_space_problems``.
    """
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    return generator_for(scene, config, problem_factory).generate(policy, rng)


def check_plan(
    scene: Scene, plan: Plan, executor: Callable[[Scene], Executor] | None = None
) -> Outcome:
    """Judge ``plan`` in ``scene``: the swept collision check and the goal tolerance.

    The check is ``models.point_world``'s for point robots (the default); ``executor``
    builds another robot's check from the scene, e.g.
    ``models.franka.executor.FrankaCheckExecutor`` for the Franka (or
    ``negfb.robots.kind_of(scene).check_executor``). Kept per scene content and executor.
    """

    def build() -> Any:
        if executor is not None:
            return executor(scene)
        from models.point_world import PointWorld

        return PointWorld(scene)

    checker, _ = _CHECKERS.get((scene_sha256(scene), executor), build)
    if hasattr(checker, "execute"):
        return checker.execute(plan)
    traj = plan.trajectory
    if traj is None or not plan.ok:
        return Outcome("generator_failed", {"status": plan.status})
    return checker.outcome(traj.t, traj.x)


class Density(Protocol):
    """What :func:`optimise_density` needs of a density: its log and gradient on paired points."""

    def log_density(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The log density log p(x_j | t_j) at phases ``t`` (n,) and positions ``x`` (n, d): (n,), finite."""
        ...

    def grad_log_density(
        self, t: NDArray[np.float64], x: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The gradient of ``log_density`` with respect to x: shape (n, d)."""
        ...


class _PolicyTerm(ca.Callback):
    """``-(1/n) sum_k log p(x_k | t_k)`` over the interior knots, a numpy density wrapped for CasADi.

    The input is the knots' positions ``vec(X)`` of X (d, m) (column k is knot k); the
    gradient comes from the density's own ``grad_log_density`` (CasADi's ``get_jacobian``).
    """

    def __init__(
        self, density: Density, t: NDArray, d: int, n: int, name: str = "policy_term"
    ) -> None:
        ca.Callback.__init__(self)
        self.density, self.t, self.d, self.n = density, t, d, n
        self.size = d * len(t)
        self._jacobian: Any = None
        #: the first error the density raised (or its wrong output) during the solve: CasADi
        #: would print a traceback for an exception raised in a callback and go on, so the
        #: callbacks return NaN instead, and the result names this error
        self.error: str | None = None
        self.construct(name, {"enable_fd": False})

    def call_density(self, method: str, points: NDArray) -> NDArray | None:
        """``density.<method>(t, points)`` checked for its shape and finiteness; None (error kept) if not."""
        shape = (len(self.t),) if method == "log_density" else (len(self.t), self.d)
        try:
            value = _density_output(self.density, method, self.t, points, shape)
        except Exception as exc:  # noqa: BLE001 -- reported in the result, not printed by CasADi
            if self.error is None:
                self.error = f"{type(exc).__name__}: {exc}".splitlines()[0]
            return None
        return value

    def _points(self, arg: Any) -> NDArray:
        return np.asarray(arg, float).reshape(len(self.t), self.d)  # vec of (d, m) = rows of (m, d)

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> Any:
        return ca.Sparsity.dense(self.size, 1)

    def get_sparsity_out(self, i: int) -> Any:
        return ca.Sparsity.dense(1, 1)

    def eval(self, arg: Sequence[Any]) -> list[Any]:
        value = self.call_density("log_density", self._points(arg[0]))
        return [float("nan") if value is None else -float(np.sum(value)) / self.n]

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(
        self, name: str, inames: Sequence[str], onames: Sequence[str], opts: Mapping[str, Any]
    ) -> Any:
        self._jacobian = _PolicyGradient(self, name)  # CasADi holds no reference to it: keep one
        return self._jacobian


class _PolicyGradient(ca.Callback):
    """The Jacobian (1, d m) of :class:`_PolicyTerm`, from the density's gradient."""

    def __init__(self, term: _PolicyTerm, name: str) -> None:
        ca.Callback.__init__(self)
        self.term = term
        self.construct(name, {"enable_fd": False})

    def get_n_in(self) -> int:
        return 2  # the input and the (unused) output of the function

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> Any:
        return ca.Sparsity.dense(self.term.size, 1) if i == 0 else ca.Sparsity.dense(1, 1)

    def get_sparsity_out(self, i: int) -> Any:
        return ca.Sparsity.dense(1, self.term.size)

    def eval(self, arg: Sequence[Any]) -> list[Any]:
        term = self.term
        grad = term.call_density("grad_log_density", term._points(arg[0]))
        if grad is None:
            return [ca.DM(np.full((1, term.size), np.nan))]
        return [ca.DM(-grad.reshape(1, -1) / term.n)]


def _density_output(
    density: Density, method: str, t: NDArray, x: NDArray, shape: tuple[int, ...]
) -> NDArray:
    """``density.<method>(t, x)`` as a float array of ``shape``, finite; else a ``ValueError`` naming it.

    A ``NotImplementedError`` (the mixture of experts has no gradient in closed form)
    becomes a ``TypeError``: that density cannot be optimised here.
    """
    try:
        value = getattr(density, method)(t, x)
    except NotImplementedError as exc:
        raise TypeError(
            f"density.{method} is not available ({exc}); optimise_density needs the log density "
            "and its gradient in closed form".splitlines()[0]
        ) from None
    try:
        value = np.asarray(value)
    except (ValueError, TypeError):
        raise ValueError(
            f"density.{method} returned a ragged sequence, not an array of shape {shape}"
        ) from None
    if value.dtype.kind not in "iuf":
        raise ValueError(
            f"density.{method} returned an array of dtype {value.dtype}, not of real numbers"
        )
    if value.shape != shape:
        raise ValueError(
            f"density.{method} returned shape {value.shape} for {len(t)} points; expected {shape}"
        )
    value = value.astype(float)
    if not np.all(np.isfinite(value)):
        raise ValueError(f"density.{method} returned NaN or infinity; it must be finite everywhere")
    return value


def _check_density(density: Any) -> None:
    for method in ("log_density", "grad_log_density"):
        if not callable(getattr(density, method, None)):
            raise TypeError(
                f"density must have a method {method}(t, x) (planners.api.Density); "
                f"{type(density).__name__} has none"
            )


def _knot_density(density: Any, t: NDArray[np.float64]) -> KnotDensity | None:
    """``density.knot_density(t)`` if the density offers its closed form, else None.

    An estimator of ``negfb_control.estimator`` offers it, unless a subclass redefines its
    density; a user's own density keeps the callback route, its ``log_density`` being what
    is optimised.
    """
    method = getattr(density, "knot_density", None)
    form = method(t) if callable(method) else None
    return form if isinstance(form, KnotDensity) else None


class _ClosedForm:
    """An estimator's log density at fixed knots as CasADi expressions (:mod:`planners.density`).

    ``log p(x | t_k) = log(rel_k(x) + eps_k) + offset_k`` with ``rel_k`` the policy's
    relative density at knot k (``build_knot_densities``: p+ prod_i f_i / peak_k, the mask
    blurred by ``MASK_BLUR`` as the estimator blurs it), ``eps_k = floor Z_k`` and
    ``offset_k = log peak_k - log Z_k``: the estimator's ``log(pi* + floor peak)`` with
    ``pi* = p+ prod_i f_i / Z``, term for term, so the two routes optimise the same cost.
    """

    def __init__(self, form: KnotDensity, t: NDArray[np.float64]) -> None:
        self.density = build_knot_densities(form.view, t, "analytic", "smooth", MASK_BLUR)
        self.eps = form.floor * np.exp(form.log_z)
        self.offset = form.log_peak - form.log_z
        f = self.density.function
        assert f is not None, "an analytic density has one parametric function"
        x = ca.SX.sym("x", f.size1_in(0))
        th, e = ca.SX.sym("theta", f.size1_in(1)), ca.SX.sym("eps")
        #: -log(rel(x, theta) + eps) at one knot, mapped over the knots by the NLP
        self.knot = ca.Function("knot_nll", [x, th, e], [-ca.log(f(x, th) + e)])

    def log_density(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The log density at the knots' positions ``x`` (n_knots, d), evaluated through CasADi."""
        n = len(x)
        nll = self.knot.map(n)(
            ca.DM(x.T), ca.DM(self.density.theta), ca.DM(self.eps.reshape(1, -1))
        )
        return -np.asarray(nll, float).ravel() + self.offset


def _closed_form_solver(
    d: int, n: int, form: _ClosedForm, options: dict[str, Any]
) -> tuple[Any, bool]:
    """IPOPT on the closed form (exact Hessian), built once per structure and reused (``_DENSITY_SOLVERS``)."""
    n_theta = form.density.theta.shape[0]

    def build() -> tuple[Any, Any]:
        z = ca.MX.sym("z", d, n - 2)
        par = ca.MX.sym("p", (n_theta + 1) * (n - 2) + 3 * d + 3)
        m = n - 2
        Theta = ca.reshape(par[: n_theta * m], n_theta, m)
        eps = ca.reshape(par[n_theta * m : (n_theta + 1) * m], 1, m)
        rest = (n_theta + 1) * m
        start, goal, centre = (par[rest + i * d : rest + (i + 1) * d] for i in range(3))
        length, smoothness, ends = par[rest + 3 * d], par[rest + 3 * d + 1], par[rest + 3 * d + 2]
        interior = ca.repmat(centre, 1, m) + length * z
        X = ca.horzcat(start, interior, goal)
        nll = ca.sum2(form.knot.map(m)(interior, Theta, eps)) / n
        D = float((n - 1) ** 2) * (X[:, 2:] - 2 * X[:, 1:-1] + X[:, :-2])
        J = ends + nll + smoothness * ca.sumsqr(D / length) / n
        zv = ca.vec(z)
        return ca.nlpsol(
            "density_path", "ipopt", {"x": zv, "p": par, "f": J}, options
        ), ca.Function("J", [zv, par], [J])

    key = ("density_path", d, n, form.density.key, tuple(sorted(options.items())))
    return _DENSITY_SOLVERS.get(key, build)


def _optimise_closed_form(
    form: _ClosedForm,
    t: NDArray,
    x0: NDArray,
    start: NDArray,
    goal: NDArray,
    centre: NDArray,
    length: float,
    smoothness: float,
    ends: float,
    max_iter: int,
    tol: float,
    t0: float,
) -> OptimiseResult:
    """:func:`optimise_density`'s solve on an estimator's closed form; the result as the callback route's."""
    n, d = x0.shape
    options = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": int(max_iter),
        "ipopt.tol": float(tol),
        "ipopt.acceptable_tol": max(1e-4, 100 * float(tol)),
        "ipopt.acceptable_iter": 10,
        "ipopt.hessian_approximation": "exact",
        "ipopt.linear_solver": "mumps",
        "ipopt.mu_strategy": "adaptive",
    }
    # the offsets log peak_k - log Z_k do not move the optimum; they make the cost the callback route's J / n
    constant = ends - float(np.sum(form.offset[1:-1])) / n
    par = np.concatenate(
        [
            form.density.theta[:, 1:-1].ravel(order="F"),
            form.eps[1:-1],
            start,
            goal,
            centre,
            [length, smoothness, constant],
        ]
    )
    z0 = ((x0[1:-1] - centre) / length).ravel()
    info = {"hessian": "exact", "route": "closed-form", **form.density.info}
    try:
        (solver, cost), cached = _closed_form_solver(d, n, form, options)
        build_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        sol = solver(x0=z0, p=par)
        solve_s = time.perf_counter() - t1
        stats: dict[str, Any] = solver.stats()
        status, iterations = (
            str(stats.get("return_status", "unknown")),
            int(stats.get("iter_count", -1)),
        )
        zs = np.asarray(sol["x"], float).ravel()
        J = float(cost(zs, par))
    except Exception as exc:  # noqa: BLE001 -- a failed build or solve is a reported outcome
        return OptimiseResult(
            False,
            f"error: {type(exc).__name__}: {exc}".splitlines()[0],
            x0,
            t,
            float("nan"),
            0,
            0.0,
            time.perf_counter() - t0,
            x0,
            info,
        )
    x = np.vstack([start, centre + length * zs.reshape(n - 2, d), goal])
    finite = bool(np.all(np.isfinite(x)) and np.isfinite(J))
    return OptimiseResult(
        finite and status in SUCCESS_STATUSES,
        status if finite else "nan",
        x,
        t,
        J,
        iterations,
        solve_s,
        build_s,
        x0,
        dict(info, solver_cached=cached),
    )


def optimise_density(
    density: Density,
    start: ArrayLike,
    goal: ArrayLike,
    n_knots: int = 50,
    smoothness: float = 1e-3,
    random_state: int | np.random.Generator | None = None,
    x_init: ArrayLike | None = None,
    scale: float | None = None,
    max_iter: int = 300,
    tol: float = 1e-6,
) -> OptimiseResult:
    """Optimise a path from ``start`` to ``goal`` through a user's density, with IPOPT.

    The cost is the Cartesian optimiser's (:mod:`planners.cartesian`) with the density's
    own log in place of the policy's:

        J / n = -(1/n) sum_k log p(x_k | t_k) + smoothness (1/n) sum_k ||(n-1)^2 (x_{k+1} - 2 x_k + x_{k-1}) / s||^2

    over the interior knots (start and goal fixed). Two routes to the same cost:

    - a fitted estimator of ``negfb_control.estimator`` with experts (``PoE``,
      ``NegativeWeighting``, ``NoFeedback``) is built in closed form, as
      :func:`optimise_path` builds its policy (:mod:`planners.density`, the estimator's
      floor and normaliser Z(t) included, so its log density term for term), and solved
      with IPOPT's exact Hessian; the solver is kept for the next call of the same
      structure (``stats["route"] == "closed-form"``);
    - any other density is numpy code, wrapped as a CasADi callback with its gradient,
      called at every iterate; IPOPT approximates the Hessian (limited memory, L-BFGS),
      as a callback has none (``stats["route"] == "callback"``). A subclass that redefines
      the estimator's density takes this route too.

    Parameters
    ----------
    density
        Any object with ``log_density(t, x)`` and ``grad_log_density(t, x)`` on paired
        points (:class:`Density`), finite everywhere: ``negfb_control.PoE`` and the other
        estimators, or a user's own.
    start, goal
        The path's fixed ends, shape (d,).
    n_knots
        Knots at phases ``linspace(0, 1, n_knots)``, the ends included.
    smoothness
        The weight of the second-difference term.
    random_state
        Seeds the initial guess when ``x_init`` is not given: the straight line bent by a
        random smooth bump (a tenth of ``s`` per axis), so that different seeds may find
        different modes of the density.
    x_init
        The initial guess (n_knots, d); its ends are replaced by ``start`` and ``goal``.
    scale
        ``s``, the length of the smoothness term and of the solver's units (default: the
        start-to-goal distance, else 1).
    max_iter, tol
        IPOPT's; as in the Cartesian optimiser, ``Solved_To_Acceptable_Level`` (ten
        iterations within ``max(1e-4, 100 tol)``) counts as converged.

    Returns
    -------
    OptimiseResult
        ``x`` (n_knots, d), ``t``, ``status`` (IPOPT's), ``cost`` (J / n), ``iterations``;
        never raises for a failed solve. A density that raises, or gives a wrong shape or
        NaN, at an iterate ends the solve as failed with status ``"error: density: ..."``
        naming it (CasADi would print its traceback and go on).

    Raises
    ------
    TypeError
        A density without ``log_density`` and ``grad_log_density``, or whose gradient is not
        available (``NotImplementedError``: the mixture of experts has none in closed form);
        parameters of the wrong type (``n_knots=5.0``, complex or string arrays).
    ValueError
        Before IPOPT starts: ``start``/``goal``/``x_init`` of the wrong shape, not finite
        or over ``negfb_control.data.MAX_ABS_POSITION``; a start of another dimension than
        the estimator's fit; ``n_knots`` outside [3, ``MAX_KNOTS``], ``max_iter`` < 1,
        ``tol`` or ``scale`` not positive, ``smoothness`` negative; a density whose output
        at the initial guess has the wrong shape or is not finite.
    """
    t0 = time.perf_counter()
    _check_density(density)
    start, goal = real_array(start, "start"), real_array(goal, "goal")
    if start.ndim != 1 or not 1 <= start.size:
        raise ValueError(f"start must have shape (d,), got {start.shape}")
    n, d = check_int(n_knots, "n_knots", 3, MAX_KNOTS), len(start)
    if goal.shape != (d,):
        raise ValueError(f"goal must have the shape of start ({d},), got {goal.shape}")
    expected = getattr(density, "n_dims_", None)
    if isinstance(expected, numbers.Integral) and d != expected:
        raise ValueError(
            f"start and goal have {d} coordinates, but the density was fitted on {expected}"
        )
    smoothness = check_real(smoothness, "smoothness", minimum=0.0)
    max_iter = check_int(max_iter, "max_iter", 1, 10**9)
    tol = check_real(tol, "tol", positive=True)
    if random_state is not None and not isinstance(random_state, np.random.Generator):
        check_int(random_state, "random_state", 0, 2**63 - 1)
    t = knot_times(n)
    span = float(np.linalg.norm(goal - start))
    length = check_real(scale, "scale", positive=True) if scale is not None else span or 1.0
    if not math.isfinite(span) or not math.isfinite(length * length):
        raise ValueError(f"start and goal are too far apart for the solver's units ({span:g})")
    if x_init is None:
        rng = (
            random_state
            if isinstance(random_state, np.random.Generator)
            else np.random.default_rng(random_state)
        )
        x0 = (
            start
            + t[:, None] * (goal - start)
            + 0.1 * length * np.sin(np.pi * t)[:, None] * rng.normal(size=d)
        )
    else:
        x0 = real_array(x_init, "x_init")
        if x0.shape != (n, d):
            raise ValueError(f"x_init must have shape (n_knots, d) = ({n}, {d}), got {x0.shape}")
        x0 = x0.copy()
    x0[0], x0[-1] = start, goal
    # the density is asked once before IPOPT: one that cannot give its log and gradient, or gives
    # them in the wrong shape or not finite, is an error here rather than a failed solve
    _density_output(density, "log_density", t, x0, (n,))
    _density_output(density, "grad_log_density", t, x0, (n, d))
    centre = 0.5 * (start + goal)
    ends = (
        -float(
            np.sum(
                _density_output(density, "log_density", t[[0, -1]], np.vstack([start, goal]), (2,))
            )
        )
        / n
    )
    form = _knot_density(density, t)
    if form is not None:
        return _optimise_closed_form(
            _ClosedForm(form, t),
            t,
            x0,
            start,
            goal,
            centre,
            length,
            smoothness,
            ends,
            max_iter,
            tol,
            t0,
        )
    z = ca.MX.sym("z", d, n - 2)
    interior = ca.repmat(ca.DM(centre), 1, n - 2) + length * z
    X = ca.horzcat(ca.DM(start), interior, ca.DM(goal))
    term = _PolicyTerm(density, t[1:-1], d, n)
    D = float((n - 1) ** 2) * (X[:, 2:] - 2 * X[:, 1:-1] + X[:, :-2])
    smooth = ca.sumsqr(D / length) / n
    J = ends + term(ca.vec(interior)) + smoothness * smooth
    options = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": int(max_iter),
        "ipopt.tol": float(tol),
        "ipopt.acceptable_tol": max(1e-4, 100 * float(tol)),
        "ipopt.acceptable_iter": 10,
        "ipopt.hessian_approximation": "limited-memory",
    }
    z0 = ((x0[1:-1] - centre) / length).ravel()
    build_s = time.perf_counter() - t0
    result = solve_interior_knots(
        "density_path",
        z,
        J,
        options,
        z0,
        x0,
        t,
        start,
        goal,
        centre,
        length,
        t0,
        build_s,
        {"hessian": "limited-memory", "route": "callback"},
    )
    if term.error is not None:  # the density failed at an iterate: a failed solve that says why
        return replace(result, success=False, status=f"error: density: {term.error}")
    return result
