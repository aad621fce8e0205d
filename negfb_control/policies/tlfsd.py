"""TLFSD: learning from successful and failed demonstrations (Hertel & Ahmadzadeh 2021).

Reimplemented from the paper ("Learning from Successful and Failed Demonstrations via
Optimization", IROS 2021, arXiv 2107.11918), not from its code. Two GMM/GMR models
encode the demonstrations (the successes) and the failures: GMR at phase t gives the
success model's mean and covariance (m_s(t), S_s(t)) and the failure model's (m_f(t),
S_f(t)). A path X = (x_1, ..., x_N) at phases t_n costs

    J(X) = sum_n [ c_s(t_n, x_n) - A_n (x_n - m_f)^T S_f^-1 (x_n - m_f) ] + (k / 2) sum_n |x_{n+1} - x_n|^2

- the pull ``c_s(t, x) = -2 log p_s(x | t)`` up to a constant: under the ``moment``
  readout (the paper's) exactly the Mahalanobis term ``(x - m_s)^T S_s^-1 (x - m_s)``;
  under ``mixture`` the whole conditional mixture of the demonstrations (our variant);
- the push from the failure model, weighted per phase by the paper's
  ``w_n = |m_s(t_n) - m_f(t_n)| / max_n |m_s - m_f|`` (push hardest where successes and
  failures differ most) times ``lambda`` (``PolicyConfig.tlfsd_push``);
- the elastic term (the paper's smoothness).

The paper's cost is unbounded below wherever the push's curvature exceeds the pull's
(a single failed path gives a narrow S_f, so ``S_f^-1`` is large), and its BFGS then
stops wherever it is. We keep it bounded: ``A_n = lambda w_n c_n`` with
``c_n = min(1, rho / (lambda w_n max_k eig_max(S_k S_f^-1)))`` over the pull's components
k, so that at every phase ``A_n S_f^-1 <= rho S_k^-1`` with ``rho`` =
``PolicyConfig.tlfsd_bound`` < 1, and the moment readout's cost is a strictly convex
quadratic. Near rho = 1 the push may almost cancel the pull, and the minimiser is thrown
far from the failure model (by up to rho / (1 - rho) times their distance). The push has
no gradient at the failure model's own mean: a failure on the success mean (the average of
two behaviours) gives it a direction only through the two models' difference, which
is then a fit's error (``docs/tuning.md``).
(The authors' published code weighs the push by S_f itself, its inverse commented out;
we use the inverse, the Mahalanobis form of the pull.) Its successes are the demonstrations; every failure of the loop
joins its failure set, and the failure model is refitted on all of them (it keeps the
data, as negative weighting does).

The policy's density at phase t_n is the Gibbs density of its per-phase cost,
``pi(x | t_n) ~ exp(-(c_s - A_n q_f) / 2)``, normalised on the grid, so both generators
apply: ``sample`` draws from it (the sampler's random walk in place of the elastic
term), and ``optimise`` solves ``-log pi + smoothness`` with our CasADi/IPOPT
optimiser (``planners.tlfsd``, its own path problem: each knot's term in closed form from
the view's :meth:`~negfb_control.view.TLFSDView.knot_terms`, IPOPT with the exact Hessian;
on the Franka, the joint-space optimiser's grid mode), in
place of the paper's finite-difference BFGS (``scipy.optimize.minimize``), and with our
second-difference smoothness in place of the first-difference elastic term.
:meth:`TLFSDPolicy.path_cost` is the paper's whole cost with its gradient.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet, Trajectory
from negfb_control.experts import PositiveExpert, TLFSDPush
from negfb_control.gmm import GMM, as_seed, fit_gmm
from negfb_control.gmr import ConditionalMixture
from negfb_control.masks import Mask
from negfb_control.policies.base import GridPolicy, fit_shared_parts, normalise_rows
from negfb_control.settings import PolicyConfig
from negfb_control.space import Grid
from negfb_control.view import TLFSDView

__all__ = ["TLFSDPolicy"]


class TLFSDPolicy(GridPolicy):
    """TLFSD's success and failure models and its cost (see the module docstring)."""

    method = "tlfsd"
    view_class = TLFSDView

    def __init__(
        self,
        positive: PositiveExpert,
        grid: Grid,
        mask: Mask | None,
        config: PolicyConfig,
        failure_samples: NDArray[np.float64] | None = None,
        failure_gmm: GMM | None = None,
        random_state: int | None = None,
    ) -> None:
        super().__init__(positive, grid, mask, config)
        d = positive.gmm.n_features
        self.failure_samples = (
            np.empty((0, d)) if failure_samples is None else np.asarray(failure_samples, float)
        )
        self.failure_gmm = failure_gmm
        self.random_state = random_state
        self._grid: NDArray[np.float64] | None = None

    @classmethod
    def from_demos(
        cls,
        demos: DemoSet,
        config: PolicyConfig | None = None,
        random_state: int | np.random.Generator | None = 0,
    ) -> TLFSDPolicy:
        """The shared parts of ``demos``; ``random_state`` also seeds every failure model's EM."""
        config = config or PolicyConfig()
        seed = as_seed(random_state)
        return cls(*fit_shared_parts(demos, config, seed), config, random_state=seed)

    # -- the models ---------------------------------------------------------------------
    def add_failure(
        self, failure: Trajectory, manual_range: tuple[int, int] | None = None
    ) -> dict[str, Any]:
        """Add ``failure`` to the failure set and refit the failure GMM on every failure.

        Parameters
        ----------
        failure
            The failed path (its phases and positions).
        manual_range
            Ignored: TLFSD models whole failed paths.

        Returns
        -------
        dict
            ``learned``, ``n_failure_samples`` and ``seconds``.
        """
        t0 = time.perf_counter()
        z = np.column_stack([failure.t, failure.x])
        self.failure_samples = np.vstack([self.failure_samples, z])
        k = min(self.config.tlfsd_components, max(1, len(self.failure_samples) // 10))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.failure_gmm = fit_gmm(
                self.failure_samples,
                k,
                self.random_state,
                max_iter=self.config.max_iter,
                reg_covar=self.config.reg_covar,
            )
        self.n_failures += 1
        self._grid = None
        self._view = None
        return {
            "learned": True,
            "n_failure_samples": len(self.failure_samples),
            "seconds": time.perf_counter() - t0,
        }

    def _pull_mixture(self, t: NDArray[np.float64]) -> ConditionalMixture:
        return self.positive.conditional(t)

    def push(self) -> TLFSDPush:
        """The failure model and its bounded push as they are now (replaced, never changed, on learning)."""
        return TLFSDPush(
            self.failure_gmm, self.config.tlfsd_push, self.config.tlfsd_bound, self.times
        )

    def push_terms(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The failure model's GMR mean m_f (n_t, d) and its weighted precision A_n S_f^-1 (n_t, d, d).

        Zero precision where there is no failure yet or ``tlfsd_push`` is 0
        (:meth:`negfb_control.experts.TLFSDPush.terms`).
        """
        return self.push().terms(self.positive, t)

    def stage_cost(
        self, t: NDArray[np.float64], points: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """c_s(t, x) - A q_f(t, x), every phase against every point: shape (n_t, n_pts).

        ``c_s = -2 log p_s(x | t)`` (the readout's), so under ``moment`` it is the
        paper's Mahalanobis term plus a constant per phase.
        """
        t = np.atleast_1d(np.asarray(t, float))
        points = np.atleast_2d(points)
        pull = -2.0 * self.positive.log_density(t, points)
        m_f, a_p = self.push_terms(t)
        diff = points[None, :, :] - m_f[:, None, :]
        return pull - np.einsum("tni,tij,tnj->tn", diff, a_p, diff)

    def density_grid(self) -> NDArray[np.float64]:
        """exp(-stage_cost / 2) on the grid, normalised per phase: shape (n_steps, n_cells)."""
        if self._grid is None:
            log_p = -0.5 * self.stage_cost(self.times, self.grid.centres)
            log_p -= log_p.max(axis=1, keepdims=True)
            self._grid, dead = normalise_rows(np.exp(log_p))
            self.underflow_rows += dead
        return self._grid

    def _closed_form(self) -> tuple[PositiveExpert | None, tuple[Any, ...]]:
        return None, ()  # p+ alone is not this policy: its closed form is the view's pull and push

    def _view_fields(self) -> dict[str, Any]:
        return {"pull": self.positive, "push": self.push()}

    def stages(
        self, t: NDArray[np.float64], x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The per-phase cost of paired points, each at its own phase, and its gradient.

        Parameters
        ----------
        t
            Phases (N,) in [0, 1].
        x
            Positions (N, d), in the scene's units.

        Returns
        -------
        tuple of ndarray
            ``c_s(t_n, x_n) - A_n q_f(t_n, x_n)`` (N,) and its gradient in x (N, d).
        """
        t, x = np.atleast_1d(np.asarray(t, float)), np.atleast_2d(np.asarray(x, float))
        cm = self._pull_mixture(t)
        # pull: -2 log sum_k h_k N(x_n | m_k, S_k) at each own phase, and its gradient
        log_terms, solved = cm.paired_log_terms(x)
        peak = log_terms.max(axis=1, keepdims=True)
        r = np.exp(log_terms - peak)
        log_p = np.log(r.sum(axis=1)) + peak[:, 0]
        r /= r.sum(axis=1, keepdims=True)
        grad = 2.0 * np.einsum("nk,nki->ni", r, solved)
        m_f, a_p = self.push_terms(t)
        df = x - m_f
        cost = -2.0 * log_p - np.einsum("ni,nij,nj->n", df, a_p, df)
        return cost, grad - 2.0 * np.einsum("nij,nj->ni", a_p, df)

    def path_cost(
        self, t: NDArray[np.float64], x: NDArray[np.float64], elastic: float
    ) -> tuple[float, NDArray[np.float64]]:
        """The paper's whole cost J of a path and its gradient.

        Parameters
        ----------
        t
            Phases (N,) in [0, 1].
        x
            Positions (N, d), in the scene's units.
        elastic
            k, the weight of ``(k / 2) sum_n |x_{n+1} - x_n|^2``.

        Returns
        -------
        tuple of float and ndarray
            J and dJ/dx, shape (N, d).
        """
        cost, grad = self.stages(t, x)
        step = np.diff(np.asarray(x, float), axis=0)
        grad = grad.copy()
        grad[:-1] -= elastic * step
        grad[1:] += elastic * step
        return float(cost.sum()) + 0.5 * elastic * float(np.sum(step**2)), grad

    def knot_terms(self, t: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """The closed-form pieces of the per-phase cost at phases ``t`` (n,): the view's.

        See :meth:`negfb_control.view.TLFSDView.knot_terms`.
        """
        view = self.view()
        assert isinstance(view, TLFSDView), "a TLFSD policy's view_class is TLFSDView"
        return view.knot_terms(t)

    # -- persistence --------------------------------------------------------------------
    def nbytes(self) -> dict[str, int]:
        """Stored bytes: the shared parts, the failure model and the kept failures."""
        parts = super().nbytes()
        if self.failure_gmm is not None:
            parts["failure_model"] = self.failure_gmm.nbytes()
        parts["dataset"] = int(self.failure_samples.nbytes)
        return parts

    def state(self) -> dict[str, NDArray]:
        """The shared arrays, the kept failures and the failure model."""
        arrays = super().state()
        arrays["failure_samples"] = self.failure_samples
        if self.failure_gmm is not None:
            arrays.update(self.failure_gmm.to_arrays("failure_"))
        arrays["random_state"] = np.array(-1 if self.random_state is None else self.random_state)
        return arrays

    @classmethod
    def from_state(
        cls,
        positive: PositiveExpert,
        grid: Grid,
        mask: Mask | None,
        config: PolicyConfig,
        arrays: dict[str, NDArray],
    ) -> TLFSDPolicy:
        """The TLFSD policy of :meth:`state` arrays, its failures and failure model included."""
        gmm = GMM.from_arrays(arrays, "failure_") if "failure_weights" in arrays else None
        seed = int(arrays.get("random_state", -1))
        return cls(
            positive,
            grid,
            mask,
            config,
            np.asarray(arrays["failure_samples"], float),
            gmm,
            None if seed < 0 else seed,
        )
