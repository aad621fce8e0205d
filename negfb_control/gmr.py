"""Gaussian Mixture Regression: the positive expert p+(x | t) read out of a GMM over (t, x).

For a GMM with components (pi_k, m_k, S_k) over z = (t, x), conditioning on the phase t
(Calinon et al. 2007) gives, per component,

    h_k(t)   = pi_k N(t | m_k^t, S_k^tt) / sum_j pi_j N(t | m_j^t, S_j^tt)
    m_k(t)   = m_k^x + S_k^xt (S_k^tt)^-1 (t - m_k^t)
    S_k^x|t  = S_k^xx - S_k^xt (S_k^tt)^-1 S_k^tx

Two readouts:

- ``mixture``: the whole conditional mixture sum_k h_k(t) N(x | m_k(t), S_k^x|t);
- ``moment``: one Gaussian per t with the mixture's mean sum_k h_k m_k and covariance
  sum_k h_k (S_k^x|t + m_k m_k^T) - mean mean^T. This is the paper's baseline output: on
  an ambiguous task it averages the modes, and its mean runs through the obstacle.

Everything is vectorised over the time steps: ``t`` (n_t,) gives arrays with n_t first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from negfb_control.gmm import GMM, gaussian_log_pdf, logsumexp, paired_gaussian_log_pdf
from negfb_control.settings import READOUTS

__all__ = ["ConditionalMixture", "condition_on_time", "time_component_log_pdf", "READOUTS"]


@dataclass(frozen=True)
class ConditionalMixture:
    """The conditional mixture p(x | t) at ``n_t`` phases.

    ``weights`` (n_t, K), ``means`` (n_t, K, d), ``covariances`` (n_t, K, d, d).
    """

    weights: NDArray[np.float64]
    means: NDArray[np.float64]
    covariances: NDArray[np.float64]

    def moment(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mean (n_t, d) and covariance (n_t, d, d) of the conditional mixture."""
        h = self.weights
        mean = np.einsum("tk,tkd->td", h, self.means)
        second = np.einsum(
            "tk,tkij->tij", h, self.covariances + np.einsum("tki,tkj->tkij", self.means, self.means)
        )
        cov = second - np.einsum("ti,tj->tij", mean, mean)
        cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
        return mean, cov

    def as_moment(self) -> ConditionalMixture:
        """The moment readout as a one-component conditional mixture."""
        mean, cov = self.moment()
        return ConditionalMixture(np.ones((len(mean), 1)), mean[:, None, :], cov[:, None, :, :])

    def paired_log_terms(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """log(h_k N(x_n | m_k, S_k)) with point n at the n-th phase, and ``S_k^-1 (x_n - m_k)``.

        Shapes (n, K) and (n, K, d) for ``x`` (n, d), one point per phase: their log-sum-exp
        over k is the log density of each point at its own phase (a path's knots), and minus
        the responsibility-weighted sum of the second is its gradient.
        """
        log_n, solved = paired_gaussian_log_pdf(x, self.means, self.covariances)
        with np.errstate(divide="ignore"):
            log_w = np.log(self.weights)
        return log_w + log_n, solved

    def log_peak(self) -> NDArray[np.float64]:
        """Log of the mixture's largest value at its components' means, per phase: (n_t,).

        Exact for one Gaussian (the ``moment`` readout); a mixture's peak may lie between
        its means.
        """
        n, k, d = self.means.shape
        at_means = ConditionalMixture(
            np.repeat(self.weights, k, axis=0),
            np.repeat(self.means, k, axis=0),
            np.repeat(self.covariances, k, axis=0),
        )
        terms, _ = at_means.paired_log_terms(self.means.reshape(-1, d))
        return logsumexp(terms, axis=1).reshape(n, k).max(axis=1)

    def log_pdf(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The log density log p(x | t_i) at points ``x`` (n_pts, d): shape (n_t, n_pts)."""
        x = np.atleast_2d(x)
        comp = gaussian_log_pdf(x, self.means, self.covariances)  # (n_t, K, n_pts)
        with np.errstate(divide="ignore"):
            log_w = np.log(self.weights)
        return logsumexp(comp + log_w[:, :, None], axis=1)


def time_component_log_pdf(gmm: GMM, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """log(pi_k N(t | m_k^t, S_k^tt)) of every component at phases ``t`` (n_t,): shape (n_t, K).

    The phase marginal of a GMM over (t, x), per component: GMR's responsibilities are its
    softmax, and its log-sum-exp is the log density of the phase.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    mt, stt = gmm.means[:, 0], gmm.covariances[:, 0, 0]
    return np.log(gmm.weights)[None, :] - 0.5 * (
        np.log(2.0 * np.pi * stt)[None, :] + (t[:, None] - mt[None, :]) ** 2 / stt[None, :]
    )


def condition_on_time(gmm: GMM, t: NDArray[np.float64]) -> ConditionalMixture:
    """Condition a GMM over (t, x) on phases ``t`` (n_t,): the GMR of Calinon 2007."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    mt = gmm.means[:, 0]  # (K,)
    mx = gmm.means[:, 1:]  # (K, d)
    stt = gmm.covariances[:, 0, 0]  # (K,)
    sxt = gmm.covariances[:, 1:, 0]  # (K, d)
    sxx = gmm.covariances[:, 1:, 1:]  # (K, d, d)
    # responsibilities of the components for each t
    log_h = time_component_log_pdf(gmm, t)
    log_h -= logsumexp(log_h, axis=1, keepdims=True)
    gain = sxt / stt[:, None]  # (K, d)
    means = mx[None, :, :] + gain[None, :, :] * (t[:, None, None] - mt[None, :, None])
    cond_cov = sxx - np.einsum("ki,kj->kij", sxt, sxt) / stt[:, None, None]
    covs = np.broadcast_to(cond_cov, (len(t), *cond_cov.shape)).copy()
    return ConditionalMixture(np.exp(log_h), means, covs)
