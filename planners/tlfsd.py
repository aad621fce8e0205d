"""TLFSD's path problem in CasADi, with IPOPT's exact Hessian.

TLFSD (``negfb_control.policies.tlfsd``) minimises, per knot, the pull of the demonstrations'
GMR minus the bounded push from the failures' GMR. The paper solves its whole cost by
finite-difference BFGS (``scipy.optimize.minimize``); here each knot's term is a CasADi
expression in closed form, read from the view's ``knot_terms`` at the knots' phases
(:class:`negfb_control.view.TLFSDView`, plain data: the success and failure models):

    J / n = (1/n) sum_k (1/2) [ -2 log sum_j h_kj N(x_k | m_kj, S_kj) - (x_k - m_f,k)^T A_k (x_k - m_f,k) ]
            + smoothness (1/n) sum_k |(n - 1)^2 (x_{k+1} - 2 x_k + x_{k-1}) / s|^2

with the start and goal fixed; the smoothness term is the Cartesian optimiser's
(:mod:`planners.cartesian`), in place of the paper's first-difference elastic term.
Under the ``moment`` readout (one Gaussian per knot) the cost is a strictly convex
quadratic (the push is bounded below the pull), so IPOPT converges in a step or two.

:class:`TLFSDProblem` is TLFSD's path problem for a point robot
(:class:`planners.generator.OptimiseGenerator` looks it up by the view's
``cost_model``): the Cartesian problem's guesses and plans, this solve.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from negfb_control.gmm import gaussian_factors
from negfb_control.view import PolicyView, TLFSDView
from planners.cartesian import (
    CartesianProblem,
    OptimiseConfig,
    OptimiseResult,
    knot_times,
    path_scale,
    pin_ends,
    solve_interior_knots,
)
from planners.density import logsumexp_terms

__all__ = ["TLFSDProblem", "optimise_tlfsd"]


def optimise_tlfsd(
    terms: dict[str, NDArray[np.float64]],
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    x_init: NDArray[np.float64],
    scale: float,
    config: OptimiseConfig | None = None,
) -> OptimiseResult:
    """Minimise TLFSD's cost over a path from ``start`` to ``goal`` at the knots of ``terms``.

    Parameters
    ----------
    terms
        At the n knots' phases (``negfb_control.view.TLFSDView.knot_terms``):
        ``weights`` (n, K) of the pull's components, ``means`` (n, K, d), ``covariances``
        (n, K, d, d); ``push_mean`` (n, d) and ``push_precision`` (n, d, d), the failure
        model's mean and its weighted, bounded precision A_k.
    start, goal
        The fixed ends, shape (d,), in scene units.
    x_init
        The initial guess (n, d), its ends already at start and goal.
    scale
        s, the length of the smoothness term and of the solver's units.
    config
        ``smoothness``, ``max_iter``, ``tol`` and ``accept_acceptable`` are used.

    Returns
    -------
    OptimiseResult
        Never raises for a failed solve.
    """
    cfg = config or OptimiseConfig()
    t0 = time.perf_counter()
    weights, means, covs = terms["weights"], terms["means"], terms["covariances"]
    m_f, a_f = terms["push_mean"], terms["push_precision"]
    n, n_comp, d = means.shape
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    t = knot_times(n)
    centre = 0.5 * (start + goal)
    z = ca.SX.sym("z", d, n - 2)
    X = ca.horzcat(ca.DM(start), ca.repmat(ca.DM(centre), 1, n - 2) + scale * z, ca.DM(goal))
    chol_inv, log_det = gaussian_factors(covs)  # S^-1 = L^-T L^-1
    # log h - log det(S) / 2: the pull up to the constant d log(2 pi) / 2, which moves no optimum
    log_c = np.log(np.maximum(weights, 1e-300)) - 0.5 * log_det
    stage = 0
    for k in range(n):
        x = X[:, k]
        log_p = logsumexp_terms(
            [
                float(log_c[k, j])
                - 0.5 * ca.sumsqr(ca.mtimes(ca.DM(chol_inv[k, j]), x - ca.DM(means[k, j])))
                for j in range(n_comp)
            ]
        )
        df = x - ca.DM(m_f[k])
        stage += -log_p - 0.5 * ca.mtimes([df.T, ca.DM(a_f[k]), df])
    D = float((n - 1) ** 2) * (X[:, 2:] - 2 * X[:, 1:-1] + X[:, :-2])
    J = stage / n + cfg.smoothness * ca.sumsqr(D / scale) / n
    options = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": int(cfg.max_iter),
        "ipopt.tol": float(cfg.tol),
    }
    if cfg.accept_acceptable:
        options.update(
            {"ipopt.acceptable_tol": max(1e-4, 100 * float(cfg.tol)), "ipopt.acceptable_iter": 10}
        )
    x0 = np.array(x_init, float)
    z0 = ((x0[1:-1] - centre) / scale).ravel()  # vec of (d, n - 2) is the rows of (n - 2, d)
    build_s = time.perf_counter() - t0
    return solve_interior_knots(
        "tlfsd_path",
        z,
        J,
        options,
        z0,
        x0,
        t,
        start,
        goal,
        centre,
        scale,
        t0,
        build_s,
        {"hessian": "exact", "cost_model": "tlfsd"},
    )


@dataclass(frozen=True)
class TLFSDProblem(CartesianProblem):
    """TLFSD's path problem on a point robot: the Cartesian problem with TLFSD's own solve.

    Its guesses, plans and settings are :class:`planners.cartesian.CartesianProblem`'s
    (the same knots, smoothness and IPOPT settings); its solve minimises TLFSD's cost in
    closed form (:func:`optimise_tlfsd`), as it is, without the Cartesian solve's box on
    the policy's grid.
    """

    def solve(self, view: PolicyView, guess: tuple[NDArray, NDArray]) -> OptimiseResult:
        """One IPOPT solve of ``view``'s cost (a :class:`TLFSDView`) from the guess (x, t)."""
        if not isinstance(view, TLFSDView):
            raise TypeError(
                f"TLFSD's path problem solves a TLFSD view, not a {type(view).__name__}"
            )
        cfg = self.config
        n = cfg.n_knots or len(view.times)
        t = np.linspace(0.0, 1.0, n)
        x, t_init = guess
        x0 = pin_ends(
            np.column_stack([np.interp(t, t_init, x[:, j]) for j in range(x.shape[1])]),
            t,
            self.start,
            self.goal,
        )
        return optimise_tlfsd(view.knot_terms(t), self.start, self.goal, x0, path_scale(view), cfg)
