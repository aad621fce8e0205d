"""The experts of the product: the positive expert p+(x | t) and the avoidance experts.

- ``PositiveExpert``: a GMM over (t, x) fitted by EM to all positive demonstrations,
  read out by GMR (``moment`` or ``mixture``, see ``negfb_control.gmr``).
- ``AvoidanceExpert``: a small GMM pi_alpha over (t, x) fitted to the selected part of
  ONE failed trajectory. Its factor is

      f(t, x) = 1 - beta * mu(x) * pi_alpha(t, x) / max pi_alpha,

  clipped to [0, 1] (DESIGN.md). A single trajectory is a thin curve, so its fitted
  covariances would be nearly singular across the path; ``width`` sets their floor in the
  positive expert's standardised units (the demonstrations' own spread per axis), which
  makes the expert's reach a fixed fraction of the task's scale, whatever its units.
  EM is initialised by cutting the segment into ``K`` consecutive pieces in time (a
  trajectory is ordered), so the fit is deterministic and takes about a millisecond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet, Trajectory
from negfb_control.gmm import GMM, fit_gmm, fit_weighted_gmm, logsumexp
from negfb_control.gmr import READOUTS, ConditionalMixture, condition_on_time

__all__ = ["PositiveExpert", "AvoidanceExpert", "fit_positive_expert", "fit_avoidance_expert",
           "time_marginal_log_pdf"]


def time_marginal_log_pdf(gmm: GMM, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """log p(t) of a GMM over (t, x), marginalised over x: shape (n_t,)."""
    t = np.atleast_1d(t)
    mt, stt = gmm.means[:, 0], gmm.covariances[:, 0, 0]
    comp = np.log(gmm.weights)[None, :] - 0.5 * (np.log(2 * np.pi * stt)[None, :]
                                                  + (t[:, None] - mt[None, :]) ** 2 / stt[None, :])
    return logsumexp(comp, axis=1)


@dataclass(frozen=True)
class PositiveExpert:
    """p+(x | t): the GMM over (t, x), its readout, and the data's spread ``scale`` (D,)."""

    gmm: GMM
    readout: str
    scale: NDArray[np.float64]

    def conditional(self, t: NDArray[np.float64]) -> ConditionalMixture:
        cm = condition_on_time(self.gmm, t)
        return cm.as_moment() if self.readout == "moment" else cm

    def log_density(self, t: NDArray[np.float64], points: NDArray[np.float64]) -> NDArray[np.float64]:
        """log p+(x | t) for every phase and point: shape (n_t, n_pts)."""
        return self.conditional(t).log_pdf(points)

    def nbytes(self) -> int:
        return self.gmm.nbytes()


def fit_positive_expert(demos: DemoSet, n_components: int, readout: str,
                        random_state: int | np.random.Generator | None,
                        max_iter: int = 200, reg_covar: float = 1e-4) -> PositiveExpert:
    """EM (scikit-learn) on the stacked (t, x) samples of every demonstration.

    The samples are sorted first, so the fit does not depend on the order in which the
    demonstrations were given (k-means initialisation picks samples by index).
    """
    if readout not in READOUTS:
        raise ValueError(f"unknown readout {readout!r}; expected one of {READOUTS}")
    z = demos.stacked()
    z = z[np.lexsort(z.T[::-1])]
    gmm = fit_gmm(z, n_components, random_state, max_iter=max_iter, reg_covar=reg_covar)
    scale = z.std(axis=0)
    return PositiveExpert(gmm, readout, np.where(scale > 1e-12, scale, 1.0))


@dataclass(frozen=True)
class AvoidanceExpert:
    """pi_alpha over (t, x) with its peak value and strength ``beta`` in (0, 1]."""

    gmm: GMM
    peak: float
    beta: float

    def log_pdf(self, t: NDArray[np.float64], points: NDArray[np.float64]) -> NDArray[np.float64]:
        """log pi_alpha(t_i, x_j): shape (n_t, n_pts)."""
        return time_marginal_log_pdf(self.gmm, t)[:, None] + condition_on_time(self.gmm, t).log_pdf(points)

    def factor(self, t: NDArray[np.float64], points: NDArray[np.float64],
               mu: NDArray[np.float64]) -> NDArray[np.float64]:
        """f(t_i, x_j) = clip(1 - beta mu(x_j) pi_alpha / peak, 0, 1): shape (n_t, n_pts)."""
        ratio = np.exp(self.log_pdf(t, points) - np.log(self.peak))
        return np.clip(1.0 - self.beta * mu[None, :] * ratio, 0.0, 1.0)

    def nbytes(self) -> int:
        return self.gmm.nbytes() + 16  # peak and beta


def fit_avoidance_expert(segment: Trajectory, scale: NDArray[np.float64], n_components: int = 3,
                         width: float = 0.15, beta: float = 1.0, max_iter: int = 30) -> AvoidanceExpert | None:
    """Learn pi_alpha from one selected failed segment; ``None`` if fewer than 2 samples remain."""
    if not 0.0 < beta <= 1.0:
        raise ValueError(f"beta must be in (0, 1], got {beta}")
    z = np.column_stack([segment.t, segment.x])
    if len(z) < 2:
        return None
    k = max(1, min(n_components, len(z) // 2))
    pieces = np.array_split(np.arange(len(z)), k)
    cov_floor = np.diag((width * scale) ** 2)
    init = GMM(np.array([len(p) for p in pieces], float) / len(z),
               np.array([z[p].mean(axis=0) for p in pieces]),
               np.array([np.cov(z[p].T, bias=True).reshape(z.shape[1], z.shape[1]) + cov_floor for p in pieces]))
    gmm = fit_weighted_gmm(z, np.ones(len(z)), k, init=init, max_iter=max_iter,
                           reg_covar=width**2, scale=scale)
    candidates = np.vstack([z, gmm.means])
    peak = float(np.exp(gmm.log_pdf(candidates).max()))
    return AvoidanceExpert(gmm, peak, float(beta))


