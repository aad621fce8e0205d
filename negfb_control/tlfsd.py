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
optimiser (``planners.tlfsd``: each knot's term in closed form from :meth:`TLFSDPolicy.knot_terms`,
IPOPT with the exact Hessian; on the Franka, the joint-space optimiser's grid mode), in
place of the paper's finite-difference BFGS (``scipy.optimize.minimize``), and with our
second-difference smoothness in place of the first-difference elastic term.
:meth:`TLFSDPolicy.path_cost` is the paper's whole cost with its gradient.
"""

from __future__ import annotations

import copy
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import Trajectory
from negfb_control.experts import PositiveExpert
from negfb_control.gmm import GMM, fit_gmm
from negfb_control.gmr import ConditionalMixture, condition_on_time
from negfb_control.masks import Mask
from negfb_control.policies import GridPolicy, PolicyConfig, normalise_rows
from negfb_control.space import Grid
from negfb_control.view import PolicyView

__all__ = ["TLFSDPolicy", "TLFSDView"]


@dataclass(frozen=True, eq=False)
class TLFSDView(PolicyView):
    """A TLFSD policy's view: its grid (``positive`` is None) and its cost's pieces per knot.

    ``knot_terms(t)`` is :meth:`TLFSDPolicy.knot_terms` of the policy as it was when the
    view was taken, so an optimiser can build the cost in closed form
    (``planners.tlfsd``). ``to_arrays`` keeps the grid only.
    """

    knot_terms: Callable[[NDArray[np.float64]], dict[str, NDArray[np.float64]]] | None = None


class TLFSDPolicy(GridPolicy):
    """TLFSD's success and failure models and its cost (see the module docstring)."""

    method = "tlfsd"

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

    def push_terms(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The failure model's GMR mean m_f (n_t, d) and its weighted precision A_n S_f^-1 (n_t, d, d).

        Zero precision where there is no failure yet or ``tlfsd_push`` is 0.
        """
        t = np.atleast_1d(np.asarray(t, float))
        d = self.n_dims
        if self.failure_gmm is None or self.config.tlfsd_push == 0:
            return np.zeros((len(t), d)), np.zeros((len(t), d, d))
        m_f, s_f = condition_on_time(self.failure_gmm, t).moment()
        p_f = np.linalg.inv(
            s_f + 1e-12 * np.eye(d) * np.trace(s_f, axis1=1, axis2=2)[:, None, None]
        )
        m_s = condition_on_time(self.positive.gmm, t).moment()[0]
        ref_s, ref_f = (
            condition_on_time(self.positive.gmm, self.times).moment()[0],
            condition_on_time(self.failure_gmm, self.times).moment()[0],
        )
        top = float(np.max(np.linalg.norm(ref_s - ref_f, axis=1)))
        w = np.linalg.norm(m_s - m_f, axis=1) / top if top > 0 else np.zeros(len(t))
        a = self.config.tlfsd_push * np.minimum(w, 1.0)
        comps = self._pull_mixture(t).covariances  # (n_t, K, d, d)
        # eig_max(S_k S_f^-1) = eig_max of the symmetric S_f^-1/2 S_k S_f^-1/2
        chol = np.linalg.cholesky(p_f)  # p_f = L L^T
        sym = np.einsum("tji,tkjl,tlm->tkim", chol, comps, chol)
        top_eig = np.linalg.eigvalsh(sym)[..., -1].max(axis=1)  # (n_t,)
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(
                a * top_eig > 0, np.minimum(1.0, self.config.tlfsd_bound / (a * top_eig)), 0.0
            )
        return m_f, (a * c)[:, None, None] * p_f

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
        return None, ()  # p+ alone is not this policy: its closed form is ``knot_terms``

    def view(self) -> TLFSDView:
        """The frozen view of this version, with the cost's pieces (cached until it learns)."""
        if not isinstance(self._view, TLFSDView):
            base = super().view()
            snapshot = copy.copy(
                self
            )  # its models are replaced, never changed in place, on learning
            self._view = TLFSDView(
                **{f.name: getattr(base, f.name) for f in fields(PolicyView)},
                knot_terms=snapshot.knot_terms,
            )
        return self._view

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
        diff = x[:, None, :] - cm.means  # (N, K, d)
        prec = np.linalg.inv(cm.covariances)
        maha = np.einsum("nki,nkij,nkj->nk", diff, prec, diff)
        with np.errstate(divide="ignore"):
            log_terms = np.log(cm.weights) - 0.5 * (
                np.linalg.slogdet(cm.covariances)[1] + maha + x.shape[1] * np.log(2 * np.pi)
            )
        peak = log_terms.max(axis=1, keepdims=True)
        r = np.exp(log_terms - peak)
        log_p = np.log(r.sum(axis=1)) + peak[:, 0]
        r /= r.sum(axis=1, keepdims=True)
        grad = 2.0 * np.einsum("nk,nkij,nkj->ni", r, prec, diff)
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
        """The closed-form pieces of the per-phase cost at phases ``t`` (n,), for an optimiser.

        Returns
        -------
        dict of str to ndarray
            The pull's conditional mixture in the policy's readout: ``weights`` (n, K),
            ``means`` (n, K, d), ``covariances`` (n, K, d, d); the push: ``push_mean``
            m_f (n, d) and ``push_precision`` A S_f^-1 (n, d, d) (:meth:`push_terms`).
        """
        cm = self._pull_mixture(np.atleast_1d(np.asarray(t, float)))
        m_f, a_p = self.push_terms(t)
        return {
            "weights": cm.weights,
            "means": cm.means,
            "covariances": cm.covariances,
            "push_mean": m_f,
            "push_precision": a_p,
        }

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
