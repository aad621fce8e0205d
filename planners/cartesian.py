"""The Cartesian trajectory optimiser (point robots, 2-D and 3-D).

Decision variables: the positions x_1 .. x_{n-2} at the interior knots (phases
t_k = k / (n - 1)); x_0 = start and x_{n-1} = goal are constants, so both are kept
exactly. The cost is

    J = sum_k -log(pi*(x_k | t_k) + eps) + lambda sum_k ||x_{k+1} - 2 x_k + x_{k-1}||^2

written per knot and in the demonstrations' standardised units, so that one setting
works whatever the scene's units and the number of knots:

    J / n = (1/n) sum_k -log(pi*(x_k | t_k) / peak_k + eps)
            + smoothness (1/n) sum_k || (n - 1)^2 (x_{k+1} - 2 x_k + x_{k-1}) / s ||^2

with ``s`` the demonstrations' spread (the root mean square over the axes of their
standard deviations: one number, so the smoothness stays isotropic) and
``peak_k`` the peak of p+ at t_k (:mod:`planners.density`); the lambda above is
``smoothness (n-1)^4 / s^2``.
The positions are bounded to the policy's grid box. IPOPT (exact Hessian, MUMPS) solves
it from a seeded draw of the policy (``negfb_control.sampling.SampleGenerator``), over
the knots in normalised units, ``x = c + s z`` with ``c`` the grid box's centre: its
tolerances are absolute, so this is what makes a solve the same in millimetres as in
kilometres.

A solve that does not converge or gives NaN is a result with ``success=False`` and the
IPOPT status, never an exception.

Reference: Wächter & Biegler (2006), "On the implementation of an interior-point filter
line-search algorithm for large-scale nonlinear programming" (IPOPT).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from negfb_control.data import Trajectory
from negfb_control.interfaces import OPTIMISE_STARTS
from negfb_control.masks import MASK_BLUR
from negfb_control.view import PolicyView
from planners.density import (
    DENSITY_MODES,
    MASK_MODES,
    KnotDensity,
    build_knot_densities,
    keep_alive,
    knot_cost_derivatives,
    knot_functions_given_mask,
    mask_callback,
)

__all__ = [
    "OptimiseConfig",
    "OptimiseResult",
    "optimise_cartesian",
    "solve_interior_knots",
    "path_cost",
    "knot_costs",
    "ipopt_options",
    "SUCCESS_STATUSES",
    "UNCONVERGED",
    "knot_times",
    "SolverCache",
    "cost_function",
    "pin_ends",
    "CartesianProblem",
    "with_overrides",
    "knot_derivatives",
    "path_cost_smoothness",
    "nlp_parameters",
]

SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: What an unconverged solve hands the loop (``OptimiseConfig.unconverged``).
UNCONVERGED = ("execute", "discard")


@dataclass(frozen=True)
class OptimiseConfig:
    """Settings of the optimiser.

    n_knots: knots of the path (``None``: the policy's phases). smoothness: the weight of
    the second-difference term in standardised units (see the module docstring). eps: the
    relative density floor in ``-log(pi* + eps)``. density: ``auto`` | ``analytic`` |
    ``grid`` (:mod:`planners.density`); mask: ``smooth`` | ``initial``; mask_sigma: the
    blur of the mask, in mask cells. max_iter, tol: IPOPT's. accept_acceptable: count
    IPOPT's ``Solved_To_Acceptable_Level`` as converged. n_starts: solves per plan, each
    from its own draw of the policy; the converged one of lowest cost is kept (a single
    start can settle in a local minimum the policy does not prefer). warm_start: start from
    the previous solution when the policy has not changed since (one solve, no fresh draw).
    expand: let CasADi expand the NLP to scalar expressions (``None``: only for the Franka
    without ``knot_hessian``, where it solves about 5x faster; with the knot-wise derivatives
    it builds 4.7x slower and solves no faster, and for the point robot it builds slower and
    solves no faster). Built solvers are cached by structure. unconverged: what
    a solve that ends without converging (IPOPT's ``Maximum_Iterations_Exceeded``,
    ``Restoration_Failed``, ...) hands the loop: ``"discard"`` (default) no path, so the
    loop records ``generator_failed`` with IPOPT's status and learns nothing (a solver that
    gave up says nothing about where the policy is wrong, and a path that was not optimised
    is never scored as an optimised one); ``"execute"`` its last iterate, which the executor
    judges and a failure of which feeds back as usual. knot_hessian: give IPOPT the
    gradient and exact Hessian assembled knot by knot (:func:`knot_derivatives`; the same
    derivatives to rounding, about three times cheaper); ``False`` lets CasADi derive them
    through the whole path (the former route). Analytic densities only. compile: evaluate the
    per-knot functions (cost, gradient, Hessian; with ``knot_hessian`` and an analytic density,
    else ignored) as machine code compiled by the system C compiler (:mod:`planners.compiled`;
    the same numbers in every bit): ``True`` compiles a structure the disk cache does not
    hold yet before planning with it (about a second, once per structure and machine),
    ``None`` (default) uses a compiled structure if the disk cache holds it and otherwise
    CasADi's virtual machine, and compiles the missing one in the background for the next
    build (only structures without a mask, ``mask_apart``: one with a trial's mask baked in
    is seldom seen again, measured: docs/benchmarks.md), ``False`` never; without a C
    compiler every setting plans in the virtual machine. compile_dir: the disk cache (``None``:
    :func:`planners.compiled.default_cache_dir`). mask_apart: with ``knot_hessian`` and a
    smooth mask, evaluate the blurred mask and its derivatives once per point IPOPT asks
    for, in numpy over the protected cells (:func:`planners.density.mask_callback`), and
    pass them to the knots' functions, whose structure then holds no mask
    (:func:`planners.density.knot_functions_given_mask`; the same derivatives to rounding,
    measured in docs/benchmarks.md); ``False``: the mask inside every knot's expression.
    """

    n_knots: int | None = None
    smoothness: float = 1e-3
    eps: float = 1e-6
    density: str = "auto"
    mask: str = "smooth"
    mask_sigma: float = MASK_BLUR
    max_iter: int = 300
    tol: float = 1e-6
    accept_acceptable: bool = True
    n_starts: int = OPTIMISE_STARTS
    warm_start: bool = False
    expand: bool | None = None
    unconverged: str = "discard"
    knot_hessian: bool = True
    compile: bool | None = None
    compile_dir: str | None = None
    mask_apart: bool = True

    def __post_init__(self) -> None:
        checks = [
            (self.n_knots is None or self.n_knots >= 3, "n_knots must be at least 3"),
            (self.smoothness >= 0, "smoothness must be non-negative"),
            (self.eps > 0, "eps must be positive"),
            (self.density in DENSITY_MODES, f"density must be one of {DENSITY_MODES}"),
            (self.mask in MASK_MODES, f"mask must be one of {MASK_MODES}"),
            (self.mask_sigma >= 0, "mask_sigma must be non-negative"),
            (self.max_iter >= 1, "max_iter must be at least 1"),
            (self.tol > 0, "tol must be positive"),
            (
                isinstance(self.n_starts, int) and self.n_starts >= 1,
                "n_starts must be a whole number, at least 1",
            ),
            (self.unconverged in UNCONVERGED, f"unconverged must be one of {UNCONVERGED}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)


def with_overrides(
    config: OptimiseConfig, n_starts: int | None = None, compile: bool | None = None
) -> OptimiseConfig:
    """``config`` with ``n_starts`` and ``compile`` replaced where given (``negfb --starts``, ``--compile``).

    ``None`` keeps the setting, so a robot's default settings survive a command line that
    says nothing of them.
    """
    if n_starts is not None:
        config = replace(config, n_starts=n_starts)
    if compile is not None:
        config = replace(config, compile=compile)
    return config


class SolveSummary:
    """The record a run keeps of one solve (JSON-ready), for the solvers' result classes.

    A result class that has ``success``, ``status``, ``iterations``, ``solve_s``,
    ``build_s``, ``cost`` and ``stats`` inherits :meth:`summary` from it.
    """

    # what summary() reads; declared only (not fields: this is no dataclass), set by the subclass
    success: bool
    status: str
    iterations: int
    solve_s: float
    build_s: float
    cost: float
    stats: dict[str, Any]

    def summary(self) -> dict[str, Any]:
        """The numbers a run record keeps (JSON-ready)."""
        return {
            "success": self.success,
            "status": self.status,
            "ipopt_status": self.status,
            "iterations": self.iterations,
            "solve_s": self.solve_s,
            "build_s": self.build_s,
            "cost": self.cost,
            **self.stats,
        }


@dataclass
class OptimiseResult(SolveSummary):
    """One solve of the Cartesian path problem.

    ``x`` (n_knots, d) the path (the last iterate if not converged), ``t`` (n_knots,) its
    phases; ``status`` IPOPT's return status (or ``"nan"``, ``"error: ..."``); ``cost``
    J / n at ``x``; ``solve_s`` IPOPT's wall time (s), ``build_s`` building the NLP (s).
    """

    success: bool
    status: str
    x: NDArray[np.float64]
    t: NDArray[np.float64]
    cost: float
    iterations: int
    solve_s: float
    build_s: float
    x_init: NDArray[np.float64]
    stats: dict[str, Any] = field(default_factory=dict)


def knot_times(n_knots: int) -> NDArray[np.float64]:
    """The knots' phases: ``n_knots`` uniform phases from 0 to 1, shape (n_knots,)."""
    return np.linspace(0.0, 1.0, n_knots)


def ipopt_options(config: OptimiseConfig, expand: bool = False) -> dict[str, Any]:
    """IPOPT's options: exact Hessian, MUMPS, quiet; ``expand`` when ``config.expand`` is None."""
    return {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": config.max_iter,
        "ipopt.tol": config.tol,
        "ipopt.acceptable_tol": max(1e-4, 100 * config.tol),
        "ipopt.acceptable_iter": 10,
        "ipopt.hessian_approximation": "exact",
        "ipopt.linear_solver": "mumps",
        "ipopt.mu_strategy": "adaptive",
        "expand": expand if config.expand is None else config.expand,
    }


def knot_costs(density: KnotDensity, eps: float) -> ca.Function:
    """``c(x (d, 1), theta) = -log(pi* / peak + eps)``, the policy term of one knot.

    It is the closed form's parametric function.
    """
    f = density.function
    assert f is not None, "a closed form has one parametric function"
    x = density.sym.sym("x", f.size1_in(0))
    th = density.sym.sym("theta", f.size1_in(1))
    return ca.Function("knot_cost", [x, th], [-ca.log(f(x, th) + eps)])


def knot_derivatives(density: KnotDensity, eps: float) -> tuple[ca.Function, ca.Function]:
    """``(c, dc/dx (d, 1))`` and ``d2c/dx2 (d, d)`` of one knot's policy term, ``c = -log(pi* / peak + eps)``.

    The cost is a sum over knots of this term (plus the smoothness, a quadratic), so its
    exact Hessian is block diagonal in the knots: differentiated here once, on one knot's
    scalar expression in ``d`` variables (the blurred mask on its own,
    :func:`planners.density.knot_cost_derivatives`), rather than by CasADi through the whole
    path (which colours the path's Hessian and sweeps every knot once per colour, about 20
    times the cost's own evaluation). Two functions, as IPOPT asks for the gradient more
    often than for the Hessian. Analytic densities only (SX).
    """
    return knot_cost_derivatives(density, eps)


def path_cost(
    density: KnotDensity,
    X: Any,
    Theta: Any,
    inv_scale: Any,
    smoothness: float,
    eps: float,
    knot_cost: ca.Function | None = None,
    mask_value: Any = None,
) -> tuple[Any, Any, Any]:
    """``(J / n, policy part, smoothness part)`` for the knot positions ``X`` (d, n) (MX).

    ``Theta`` (n_theta, n) are the knots' density numbers and ``inv_scale`` (d, 1) = 1 / s;
    ``knot_cost`` is :func:`knot_costs`'s function (default: built here), or its compiled
    counterpart, or with ``mask_value`` (the blurred mask at the knots, (1, n)) the knot
    cost given the mask (:func:`planners.density.knot_functions_given_mask`).
    """
    n = X.shape[1]
    if density.per_knot is not None:
        nll = sum(-ca.log(density.per_knot[k](X[:, k]) + eps) for k in range(n)) / n
    else:
        cost = knot_cost if knot_cost is not None else knot_costs(density, eps)
        mask_args = [] if mask_value is None else [mask_value]
        nll = ca.sum2(cost.map(n)(X, Theta, *mask_args)) / n
    smooth = path_cost_smoothness(X, inv_scale)
    return nll + smoothness * smooth, nll, smooth


class SolverCache:
    """Built solvers by structure key (a small LRU).

    Building the NLP and its exact Hessian is the expensive part, and within a trial the
    structure changes only when a failure adds a factor.
    """

    def __init__(self, size: int = 8) -> None:
        self.size = size
        self._items: dict[Any, Any] = {}
        self.hits = 0

    def get(self, key: Any, build: Any) -> tuple[Any, bool]:
        """The solver stored under ``key``, built by ``build()`` and stored if missing.

        Parameters
        ----------
        key : hashable or None
            The structure key; None builds afresh and stores nothing.
        build : callable
            Called without arguments to build the value on a miss.

        Returns
        -------
        (value, bool)
            The value, and whether it came from the cache (a hit). A hit becomes the most
            recent entry; beyond ``size`` entries the least recent is dropped.
        """
        if key is not None and key in self._items:
            self.hits += 1
            value = self._items.pop(key)
            self._items[key] = value
            return value, True
        value = build()
        if key is not None:
            self._items[key] = value
            while len(self._items) > self.size:
                self._items.pop(next(iter(self._items)))
        return value, False

    def __contains__(self, key: Any) -> bool:
        return key in self._items

    def __len__(self) -> int:
        return len(self._items)


_CACHE = SolverCache()


def path_scale(view: PolicyView) -> float:
    """The one length ``s`` of the smoothness term: RMS of the demonstrations' per-axis spread."""
    return float(np.sqrt(np.mean(np.asarray(view.scale[1:], float) ** 2)))


def cost_function(
    view: PolicyView,
    n_knots: int | None = None,
    config: OptimiseConfig | None = None,
    mu_initial: NDArray[np.float64] | None = None,
) -> ca.Function:
    """The optimiser's cost as a CasADi function of a whole path: ``J(X (d, n)) -> J / n``.

    The objective IPOPT sees, start and goal included as the path's first and last
    columns; for tests and for researchers inspecting a path's cost.

    Parameters
    ----------
    view
        The policy's frozen view (``policy.view()``).
    n_knots
        Knots of the path (default: the config's, else the policy's phases).
    config
        The optimiser's settings.
    mu_initial
        The mask at the knots, shape (n_knots,), for ``mask="initial"``.

    Returns
    -------
    casadi.Function
        ``J(X)`` with ``X`` of shape (d, n_knots).
    """
    cfg = config or OptimiseConfig()
    n = n_knots or cfg.n_knots or len(view.times)
    density = build_knot_densities(
        view, knot_times(n), cfg.density, cfg.mask, cfg.mask_sigma, mu_initial
    )
    X = density.sym.sym("X", view.n_dims, n)
    inv_s = ca.DM(np.full(view.n_dims, 1.0 / path_scale(view)))
    J, _, _ = path_cost(density, X, ca.DM(density.theta), inv_s, cfg.smoothness, cfg.eps)
    return ca.Function("J", [X], [J], ["X"], ["J"])


def _resample(
    x: NDArray[np.float64], t_from: NDArray[np.float64], t_to: NDArray[np.float64]
) -> NDArray[np.float64]:
    if len(t_from) == len(t_to) and np.allclose(t_from, t_to):
        return x.copy()
    return np.column_stack([np.interp(t_to, t_from, x[:, j]) for j in range(x.shape[1])])


def pin_ends(
    x: NDArray[np.float64],
    t: NDArray[np.float64],
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Move a path so that it starts at ``start`` and ends at ``goal`` (linear blend in phase)."""
    x = np.array(x, float)
    s = (t - t[0]) / (t[-1] - t[0])
    x += (1 - s)[:, None] * (start - x[0]) + s[:, None] * (goal - x[-1])
    return x


def optimise_cartesian(
    view: PolicyView,
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    x_init: NDArray[np.float64],
    t_init: NDArray[np.float64] | None = None,
    config: OptimiseConfig | None = None,
) -> OptimiseResult:
    """Minimise J over a Cartesian path from ``start`` to ``goal`` (both (d,)).

    Parameters
    ----------
    view
        The policy's frozen view (``policy.view()``): the cost is built from it alone.
    start, goal
        The path's fixed ends, shape (d,), in scene units.
    x_init
        The initial guess (m, d) at phases ``t_init`` (default ``linspace(0, 1, m)``); it is
        resampled to the knots and its ends moved onto start and goal.
    t_init
        Phases of ``x_init``, shape (m,).
    config
        The optimiser's settings.

    Returns
    -------
    OptimiseResult
        Never raises for a failed solve; ``success`` and ``status`` say what happened.
    """
    cfg = config or OptimiseConfig()
    t0 = time.perf_counter()
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    x_init = np.asarray(x_init, float)
    t_init = knot_times(len(x_init)) if t_init is None else np.asarray(t_init, float)
    n = cfg.n_knots or len(view.times)
    t = knot_times(n)
    d = len(start)
    x0 = pin_ends(_resample(x_init, t_init, t), t, start, goal)
    lo, hi = view.grid.lower, view.grid.upper
    x0[1:-1] = np.clip(x0[1:-1], lo, hi)
    try:
        mu0 = view.mu(x0) if cfg.mask == "initial" else None
        density = build_knot_densities(view, t, cfg.density, cfg.mask, cfg.mask_sigma, mu0)
        n_theta = density.theta.shape[0]

        def build() -> tuple[ca.Function, ca.Function]:
            z = ca.MX.sym(
                "z", d, n - 2
            )  # the interior knots in normalised units: x = centre + length z
            par = ca.MX.sym("p", n_theta * n + 4 * d + 1)
            Theta = ca.reshape(par[: n_theta * n], n_theta, n)
            s_, g_, inv_s, centre = (
                par[n_theta * n + i * d : n_theta * n + (i + 1) * d] for i in range(4)
            )
            length = par[n_theta * n + 4 * d]
            X = ca.horzcat(s_, ca.repmat(centre, 1, n - 2) + length * z, g_)
            knots = _knot_functions(density, cfg)
            mask = mask_callback(density, n) if _mask_apart(density, cfg) else None
            mask_args = [] if mask is None else list(mask(X))  # P (1, n), dP (d, n), d2P (d, d n)
            J, nll, smooth = path_cost(
                density,
                X,
                Theta,
                inv_s,
                cfg.smoothness,
                cfg.eps,
                knots[0] if knots else None,
                mask_args[0] if mask_args else None,
            )
            zv = ca.vec(z)
            options = ipopt_options(cfg)
            if knots is not None and cfg.knot_hessian:
                options.update(
                    _knot_wise_derivatives(
                        knots[1], knots[2], cfg, X, Theta, inv_s, length, zv, par, mask_args
                    )
                )
            if mask is not None or (knots is not None and any(f.is_a("External") for f in knots)):
                # a compiled function or the mask's callback has no derivatives: no multipliers
                # of the parameters (an output the plan does not read; CasADi would differentiate J for them)
                options.update(no_nlp_grad=True, calc_lam_p=False, calc_lam_x=False)
            solver = ca.nlpsol("cartesian", "ipopt", {"x": zv, "p": par, "f": J}, options)
            parts = ca.Function("parts", [zv, par], [J, nll, smooth])
            # the mask's callback is a Python object these functions call: kept alive with them
            keep_alive(solver, mask)
            keep_alive(parts, mask)
            return solver, parts

        key = None if density.key is None else ("cartesian", n, d, density.key, cfg)
        (solver, parts), cached = _CACHE.get(key, build)
    except Exception as exc:  # noqa: BLE001 -- a failed build is a reported outcome
        return OptimiseResult(
            False,
            f"error: {type(exc).__name__}: {exc}",
            x0,
            t,
            float("nan"),
            0,
            0.0,
            time.perf_counter() - t0,
            x0,
        )
    build_s = time.perf_counter() - t0
    length = path_scale(view)
    centre = 0.5 * (lo + hi)
    par = nlp_parameters(view, density, start, goal)
    lbx = np.tile((lo - centre) / length, n - 2)
    ubx = np.tile((hi - centre) / length, n - 2)
    z0 = (
        (x0[1:-1] - centre) / length
    ).ravel()  # (n-2, d) row-major == the columns of z (d, n-2), by ca.vec
    accepted = SUCCESS_STATUSES if cfg.accept_acceptable else SUCCESS_STATUSES[:1]
    info = dict(density.info, solver_cached=cached)
    return _solve(
        solver,
        parts,
        z0,
        par,
        lbx,
        ubx,
        start,
        goal,
        t,
        x0,
        build_s,
        info,
        accepted,
        centre,
        length,
    )


def nlp_parameters(
    view: PolicyView, density: KnotDensity, start: NDArray[np.float64], goal: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The point robot's NLP parameters: the knots' density numbers, start, goal, 1 / s, centre, s.

    ``s`` is :func:`path_scale` and the centre the middle of the policy's grid; the interior
    knots are ``centre + s z`` in the NLP's variables ``z``.
    """
    length = path_scale(view)
    centre = 0.5 * (view.grid.lower + view.grid.upper)
    d = len(start)
    return np.concatenate(
        [density.theta.ravel(order="F"), start, goal, np.full(d, 1.0 / length), centre, [length]]
    )


def _knot_functions(density: KnotDensity, cfg: OptimiseConfig) -> list[ca.Function] | None:
    """A knot's cost (:func:`knot_costs`), and with ``knot_hessian`` its gradient and Hessian.

    With ``knot_hessian`` the three are compiled as ``cfg.compile`` asks
    (:func:`compiled_knot_functions`); without it CasADi differentiates the cost through the
    path, which a compiled function does not allow, so it is left as it is. None for a grid
    density (its knots are functions of their own, left to CasADi).
    """
    if density.per_knot is not None:
        return None
    if not cfg.knot_hessian:
        return [knot_costs(density, cfg.eps)]
    if _mask_apart(density, cfg):
        return compiled_knot_functions(list(knot_functions_given_mask(density, cfg.eps)), cfg)
    return compiled_knot_functions(
        [knot_costs(density, cfg.eps), *knot_derivatives(density, cfg.eps)],
        cfg,
        holds_mask=density.protected is not None,
    )


def _mask_apart(density: KnotDensity, cfg: OptimiseConfig) -> bool:
    """Whether the NLP takes the blurred mask from :func:`planners.density.mask_callback` (``cfg.mask_apart``)."""
    return cfg.mask_apart and cfg.knot_hessian and density.blurred is not None


def compiled_knot_functions(
    functions: list[ca.Function], cfg: OptimiseConfig, holds_mask: bool = False
) -> list[ca.Function]:
    """``functions`` compiled by :func:`planners.compiled.compiled_functions` as ``cfg.compile`` asks.

    ``False``: as they are; ``True``: compiled (into the disk cache if missing); ``None``:
    compiled if the disk cache already holds them, else as they are, and unless they hold
    a mask (``holds_mask``: a structure of one trial's demonstrations, seldom seen again)
    compiled in the background for the next build of the same structure. As they are
    without a C compiler.
    """
    if cfg.compile is False:
        return functions
    from pathlib import Path

    from planners.compiled import compiled_functions

    directory = None if cfg.compile_dir is None else Path(cfg.compile_dir)
    out, _ = compiled_functions(
        functions,
        compile_missing=bool(cfg.compile),
        cache_dir=directory,
        background=cfg.compile is None and not holds_mask,
    )
    return out


def _knot_wise_derivatives(
    gradient: ca.Function,
    hessian: ca.Function,
    cfg: OptimiseConfig,
    X: Any,
    Theta: Any,
    inv_s: Any,
    length: Any,
    zv: Any,
    par: Any,
    mask_args: list[Any] | None = None,
) -> dict[str, ca.Function]:
    """IPOPT's ``grad_f`` and ``hess_lag`` of ``J / n`` assembled knot by knot.

    ``gradient`` and ``hessian`` are :func:`knot_derivatives`'s two functions (or their
    compiled counterparts), or with ``mask_args`` (the blurred mask's value, gradient and
    Hessian at the knots) those of :func:`planners.density.knot_functions_given_mask`.

    ``X = [start, centre + length z, goal]``, so the policy term's gradient in ``z`` is
    ``length / n`` times the knots' gradients and its Hessian ``length^2 / n`` times their
    blocks; the smoothness term is a quadratic, differentiated by CasADi as a whole.
    """
    n = X.shape[1]
    d = X.shape[0]
    mask_args = mask_args or []
    C, G = gradient.map(n)(X, Theta, *mask_args[:2])
    H = hessian.map(n)(X, Theta, *mask_args)
    smooth = path_cost_smoothness(X, inv_s)
    weight = cfg.smoothness
    J = ca.sum2(C) / n + weight * smooth
    grad = ca.vec(G[:, 1:-1]) * (length / n) + weight * ca.gradient(smooth, zv)
    blocks = ca.diagcat(*[H[:, k * d : (k + 1) * d] for k in range(1, n - 1)])
    sigma = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", 0, 1)
    hess = sigma * (blocks * (length**2 / n) + weight * ca.hessian(smooth, zv)[0])
    return {
        "grad_f": ca.Function("grad_f", [zv, par], [J, grad]),
        "hess_lag": ca.Function("hess_lag", [zv, par, sigma, lam_g], [ca.triu(hess)]),
    }


def path_cost_smoothness(X: Any, inv_scale: Any) -> Any:
    """The smoothness part of :func:`path_cost`: the mean squared scaled second difference."""
    n = X.shape[1]
    D = float((n - 1) ** 2) * (X[:, 2:] - 2 * X[:, 1:-1] + X[:, :-2])
    return ca.sumsqr(D * ca.repmat(inv_scale, 1, n - 2)) / n


def _solve(
    solver: ca.Function,
    parts: ca.Function,
    z0: NDArray,
    par: NDArray,
    lbx: NDArray,
    ubx: NDArray,
    start: NDArray,
    goal: NDArray,
    t: NDArray,
    x0: NDArray,
    build_s: float,
    info: dict[str, Any],
    accepted: tuple[str, ...] = SUCCESS_STATUSES,
    centre: NDArray | float = 0.0,
    length: float = 1.0,
) -> OptimiseResult:
    d = len(start)
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        sol = solver(x0=z0, p=par, lbx=lbx, ubx=ubx)
        solve_s, solve_cpu_s = time.perf_counter() - t0, time.process_time() - c0
        st = solver.stats()
        status = str(st.get("return_status", "unknown"))
        z = np.asarray(sol["x"]).ravel()
        iterations = int(st.get("iter_count", -1))
    except Exception as exc:  # noqa: BLE001 -- IPOPT errors are reported outcomes
        return OptimiseResult(
            False,
            f"error: {type(exc).__name__}: {exc}",
            x0,
            t,
            float("nan"),
            0,
            0.0,
            build_s,
            x0,
            dict(info),
        )
    x = np.vstack([start, centre + length * z.reshape(-1, d), goal])
    J, nll, smooth = (float(v) for v in parts(z, par))
    finite = bool(np.all(np.isfinite(x)) and np.isfinite(J))
    if not finite:
        status = "nan"
    success = finite and status in accepted
    stats = dict(
        info,
        policy_cost=nll,
        smoothness_cost=smooth,
        initial_cost=float(parts(z0, par)[0]),
        solve_cpu_s=solve_cpu_s,
    )
    return OptimiseResult(success, status, x, t, J, iterations, solve_s, build_s, x0, stats)


@dataclass(frozen=True)
class CartesianProblem:
    """The point robot's path problem for :class:`planners.generator.OptimiseGenerator`.

    A Cartesian path from ``start`` to ``goal`` (both (d,), scene units).
    """

    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    config: OptimiseConfig = field(default_factory=OptimiseConfig)

    def guess_from_draw(self, draw: Trajectory) -> tuple[tuple[NDArray, NDArray], dict[str, Any]]:
        """The initial guess of a draw of the policy: its positions and phases."""
        return (draw.x, draw.t), {}

    def guess_from_result(self, result: OptimiseResult) -> tuple[NDArray, NDArray]:
        """The initial guess that restarts from an earlier solution."""
        return result.x, result.t

    def solve(self, view: PolicyView, guess: tuple[NDArray, NDArray]) -> OptimiseResult:
        """One IPOPT solve from ``guess``; see :func:`optimise_cartesian`."""
        return optimise_cartesian(view, self.start, self.goal, guess[0], guess[1], self.config)

    def finite(self, result: OptimiseResult) -> bool:
        """Whether the solve's path is finite."""
        return bool(np.all(np.isfinite(result.x)))

    def finish(self, result: OptimiseResult, view: PolicyView) -> OptimiseResult:
        """The kept solve as it is: a point robot's path needs no timing."""
        return result

    def plan_fields(self, result: OptimiseResult, view: PolicyView) -> dict[str, Any]:
        """What the plan carries: the Cartesian path at the knots."""
        return {"trajectory": Trajectory(result.t.copy(), result.x.copy())}


def solve_interior_knots(
    name: str,
    z: Any,  # the CasADi symbols of either class (MX, or SX for TLFSD's closed form)
    J: Any,
    options: dict[str, Any],
    z0: NDArray[np.float64],
    x0: NDArray[np.float64],
    t: NDArray[np.float64],
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    centre: NDArray[np.float64],
    scale: float,
    t0: float,
    build_s: float,
    info: dict[str, Any],
) -> OptimiseResult:
    """Minimise ``J`` over the interior knots ``z`` (d, n - 2, in units of ``scale`` about ``centre``) with IPOPT.

    The one solve step of the optimisers that fix the start and goal and scale the knots
    (:func:`planners.api.optimise_density`, :func:`planners.tlfsd.optimise_tlfsd`). ``x0``
    (n, d) is the initial path and ``z0`` its interior in the same units; ``t0`` the
    ``perf_counter`` at which building began. A solver error is a failed result naming it,
    not an exception.
    """
    n, d = x0.shape
    try:
        solver = ca.nlpsol(name, "ipopt", {"x": ca.vec(z), "f": J}, options)
        t1 = time.perf_counter()
        sol = solver(x0=z0)
        solve_s = time.perf_counter() - t1
        stats: dict[str, Any] = solver.stats()
        status, iterations = (
            str(stats.get("return_status", "unknown")),
            int(stats.get("iter_count", -1)),
        )
        zs = np.asarray(sol["x"], float).ravel()
        cost = float(sol["f"])
    except Exception as exc:  # noqa: BLE001 -- a failed solve is a reported outcome
        return OptimiseResult(
            False,
            f"error: {type(exc).__name__}: {exc}",
            x0,
            t,
            float("nan"),
            0,
            0.0,
            time.perf_counter() - t0,
            x0,
        )
    x = np.vstack([start, centre + scale * zs.reshape(n - 2, d), goal])
    finite = bool(np.all(np.isfinite(x)) and np.isfinite(cost))
    return OptimiseResult(
        finite and status in SUCCESS_STATUSES,
        status if finite else "nan",
        x,
        t,
        cost,
        iterations,
        solve_s,
        build_s,
        x0,
        info,
    )
