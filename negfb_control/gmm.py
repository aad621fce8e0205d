"""Gaussian mixture models over joint (t, x) samples, fitted by EM.

Notation: ``D`` = 1 + n_dims (phase first, then position); a GMM has ``K`` components with
``weights`` (K,), ``means`` (K, D) and ``covariances`` (K, D, D).

Two fitters:

- ``fit_gmm`` wraps scikit-learn's ``GaussianMixture`` (full covariances, seeded, bounded
  iterations, covariance regularisation). Data are standardised per dimension first, so
  ``reg_covar`` is relative to the data's own spread and the fit does not depend on the
  scene's units; the parameters are mapped back afterwards.
- ``fit_weighted_gmm`` is our own EM with one real weight per sample, possibly negative,
  which scikit-learn does not offer (the weighted EM of Argall, Browning, Veloso (2007)
  and of the GMM-wEM of Hertel & Ahmadzadeh (2021) for failed demonstrations). It
  maximises the weighted log likelihood ``L = sum_n w_n log p(z_n)``. What keeps it valid
  under negative weights:

  - the E-step's responsibilities ``r_nk = pi_k N(z_n | m_k, S_k) / p(z_n)`` are the
    current (positive) mixture's posterior, in [0, 1] and summing to 1 whatever the
    weights; only the M-step sees the signs;
  - the M-step splits each component's signed statistics into the positive part (the
    demonstrations') and the negative part (the failures'), and scales the negative part
    of component k so that its count is at most ``max_negative_fraction`` (< 1) of the
    positive count: ``N_k = N_k+ - c_k N_k-``, ``c_k = min(1, f N_k+ / N_k-)``, so
    ``N_k >= (1 - f) N_k+ > 0``; a mean moves at most to
    ``(m_k+ - f m_k-) / (1 - f)`` (``2 m_k+ - m_k-`` at the default f = 0.5). A
    component whose positive count is below ``min_count_fraction`` of the positive mass
    keeps its mean and covariance (its count is floored there): left to the failures
    alone, it would collapse onto them and put a spike of density where they failed;
  - means ``m_k = (sum_n+ r z - c_k sum_n- |w| r z) / N_k``; covariances are the signed
    scatter about ``m_k`` divided by ``N_k``, which a negative part can still make
    indefinite, so ``S_k`` is projected onto the symmetric matrices with eigenvalues at
    least ``reg_covar`` (in standardised units): positive definite by construction.

  It stops after ``max_iter`` iterations or when ``L`` changes by less than ``tol`` per
  unit weight. (Negative weights make EM non-monotone; the bounded iterations and the
  caps keep it finite.) With one component it is closed form: the weighted mean and
  covariance of the samples, which the tests check.

References: Calinon, Guenter, Billard (2007), "On learning, representing and generalizing
a task in a humanoid robot", IEEE T-SMC B; Dempster, Laird, Rubin (1977); Argall,
Browning, Veloso (2007), "Learning by demonstration with critique from a human teacher",
HRI; Hertel, Ahmadzadeh (2021), "Learning from successful and failed demonstrations via
optimization", IROS (arXiv 2107.11918).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "GMM",
    "as_seed",
    "fit_gmm",
    "fit_weighted_gmm",
    "gaussian_factors",
    "gaussian_log_pdf",
    "paired_gaussian_log_pdf",
    "logsumexp",
]

_LOG_2PI = np.log(2.0 * np.pi)


def logsumexp(a: NDArray[np.float64], axis: int, keepdims: bool = False) -> NDArray[np.float64]:
    """log(sum(exp(a))) along ``axis``, stable; -inf where every term is -inf.

    Plain numpy: scipy's version (with its array-API dispatch) was most of the cost of
    evaluating the policy on its grid.
    """
    peak = np.max(a, axis=axis, keepdims=True)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(a - peak), axis=axis, keepdims=True)) + peak
    return out if keepdims else np.squeeze(out, axis=axis)


def gaussian_log_pdf(
    z: NDArray[np.float64], mean: NDArray[np.float64], cov: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Log density of N(mean, cov) at points ``z``; batched over the leading axes of mean/cov.

    ``z`` has shape (n, D), shared by every Gaussian; ``mean`` (..., D), ``cov`` (..., D, D);
    returns (..., n). The Mahalanobis term is expanded as a quadratic form in the features
    (z_i z_j, z_i, 1), so a whole batch is one matrix product (the grid evaluation of the
    policy is its hot path); it is clipped at zero against rounding. Covariances that are
    not numerically positive definite are repaired with a tiny jitter, so a finite input
    never gives NaN.
    """
    z = np.atleast_2d(z)
    D = mean.shape[-1]
    chol_inv, log_det = gaussian_factors(cov)
    prec = np.swapaxes(chol_inv, -1, -2) @ chol_inv
    iu, ju = np.triu_indices(D)
    quad = (prec * (2.0 - np.eye(D)))[..., iu, ju]  # off-diagonal terms appear twice
    prec_mean = np.einsum("...ij,...j->...i", prec, mean)
    coeffs = np.concatenate(
        [quad, -2.0 * prec_mean, np.einsum("...i,...i->...", mean, prec_mean)[..., None]], axis=-1
    )
    feats = np.concatenate([z[:, iu] * z[:, ju], z, np.ones((len(z), 1))], axis=1)  # (n, F)
    maha = np.maximum(coeffs @ feats.T, 0.0)
    return -0.5 * (D * _LOG_2PI + log_det[..., None] + maha)


def gaussian_factors(
    cov: NDArray[np.float64], jitter: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The inverse Cholesky factor and log determinant of covariances: the one factorisation.

    Every Gaussian of the package is evaluated from these (the grid's, the paired points',
    the CasADi expressions'), so they share one robustness: a covariance that is not
    numerically positive definite is projected onto the positive definite matrices and
    given a tiny jitter, so a finite input never gives NaN nor raises.

    Parameters
    ----------
    cov : ndarray, shape (..., D, D)
        Covariances (batched over the leading axes).
    jitter : float
        A ridge added first, relative to the mean variance ``trace / D`` (0: none).

    Returns
    -------
    chol_inv : ndarray, shape (..., D, D)
        ``L^-1`` with ``cov = L L^T``, so that ``cov^-1 = L^-T L^-1``.
    log_det : ndarray, shape (...)
        ``log det cov``.
    """
    if jitter:
        D = cov.shape[-1]
        cov = cov + jitter * np.eye(D) * np.trace(cov, axis1=-2, axis2=-1)[..., None, None] / D
    chol = _safe_cholesky(cov)
    log_det = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return np.asarray(np.linalg.inv(chol), dtype=np.float64), np.asarray(log_det, dtype=np.float64)


def paired_gaussian_log_pdf(
    x: NDArray[np.float64], means: NDArray[np.float64], covs: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Log N(x_n | m_nk, S_nk) for paired points, and the gradient's ``S_nk^-1 (x_n - m_nk)``.

    Unlike :func:`gaussian_log_pdf` (every point against every Gaussian), point n meets only
    its own K Gaussians (each at its own phase), as a path's knots do.

    Parameters
    ----------
    x : ndarray, shape (n, d)
        The points.
    means : ndarray, shape (n, K, d)
        Each point's Gaussians' means.
    covs : ndarray, shape (n, K, d, d) or (K, d, d)
        Their covariances (shared by every point if 3-D).

    Returns
    -------
    log_pdf : ndarray, shape (n, K)
    solved : ndarray, shape (n, K, d)
        ``S^-1 (x - m)``: minus the gradient of the log density in x.
    """
    chol_inv, log_det = gaussian_factors(covs)
    diff = x[:, None, :] - means
    white = np.einsum("...ij,...j->...i", chol_inv, diff)  # L^-1 (x - m)
    solved = np.einsum("...ji,...j->...i", chol_inv, white)  # L^-T L^-1 (x - m)
    quad = np.sum(white**2, axis=-1)
    log_pdf = -0.5 * (x.shape[1] * _LOG_2PI + log_det + quad)
    return np.asarray(log_pdf, dtype=np.float64), np.asarray(solved, dtype=np.float64)


def _safe_cholesky(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    try:
        return np.asarray(np.linalg.cholesky(cov), dtype=np.float64)
    except np.linalg.LinAlgError:
        D = cov.shape[-1]
        scale = np.maximum(np.trace(cov, axis1=-2, axis2=-1) / D, 1e-300)
        jitter = 1e-9 * scale[..., None, None] * np.eye(D)
        return np.linalg.cholesky(_project_psd(cov, 1e-12 * scale[..., None]) + jitter)


def _project_psd(cov: NDArray[np.float64], floor: float | NDArray) -> NDArray[np.float64]:
    sym = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    vals, vecs = np.linalg.eigh(sym)
    vals = np.maximum(vals, floor)
    return np.einsum("...ij,...j,...kj->...ik", vecs, vals, vecs)


@dataclass(frozen=True)
class GMM:
    """A Gaussian mixture: ``weights`` (K,), ``means`` (K, D), ``covariances`` (K, D, D)."""

    weights: NDArray[np.float64]
    means: NDArray[np.float64]
    covariances: NDArray[np.float64]

    @property
    def n_components(self) -> int:
        """Number of Gaussians, K."""
        return len(self.weights)

    @property
    def n_features(self) -> int:
        """Dimension D of the joint space (phase first, then position)."""
        return self.means.shape[1]

    def component_log_pdf(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """log(pi_k N(z | m_k, S_k)) for every component: shape (K, n) for z (n, D)."""
        z = np.atleast_2d(z)
        return np.log(self.weights)[:, None] + gaussian_log_pdf(z, self.means, self.covariances)

    def log_pdf(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """Log density at ``z`` (n, D), shape (n,); finite wherever z is finite."""
        return logsumexp(self.component_log_pdf(z), axis=0)

    def pdf(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """Density at ``z`` (n, D), shape (n,): the exponential of ``log_pdf``."""
        return np.exp(self.log_pdf(z))

    def nbytes(self) -> int:
        """Bytes of the stored parameters (weights, means and covariances)."""
        return int(self.weights.nbytes + self.means.nbytes + self.covariances.nbytes)

    def to_arrays(self, prefix: str) -> dict[str, NDArray]:
        """The parameters as named arrays for an NPZ file, each name starting with ``prefix``.

        Parameters
        ----------
        prefix : str
            Prepended to ``weights``, ``means`` and ``covariances``, so that several
            mixtures can share one file.

        Returns
        -------
        dict of str to ndarray
            ``{prefix}weights`` (K,), ``{prefix}means`` (K, D), ``{prefix}covariances`` (K, D, D).
        """
        return {
            f"{prefix}weights": self.weights,
            f"{prefix}means": self.means,
            f"{prefix}covariances": self.covariances,
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray], prefix: str) -> GMM:
        """The mixture stored by ``to_arrays`` under ``prefix`` (the inverse of ``to_arrays``).

        Parameters
        ----------
        arrays : dict of str to ndarray
            Named arrays, for instance an opened NPZ file.
        prefix : str
            The prefix the arrays were stored under.

        Returns
        -------
        GMM
            The mixture, its arrays converted to float.
        """
        return cls(
            np.asarray(arrays[f"{prefix}weights"], float),
            np.asarray(arrays[f"{prefix}means"], float),
            np.asarray(arrays[f"{prefix}covariances"], float),
        )


def _standardise(z: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    centre = z.mean(axis=0)
    scale = z.std(axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    return (z - centre) / scale, centre, scale


def _unstandardise(gmm: GMM, centre: NDArray, scale: NDArray) -> GMM:
    means = gmm.means * scale + centre
    covs = gmm.covariances * np.outer(scale, scale)
    return GMM(gmm.weights, means, covs)


def fit_gmm(
    z: NDArray[np.float64],
    n_components: int,
    random_state: int | np.random.Generator | None = 0,
    max_iter: int = 200,
    reg_covar: float = 1e-4,
    n_init: int = 1,
    init_params: str = "kmeans",
) -> GMM:
    """Fit a full-covariance GMM to samples ``z`` (n, D) by EM (scikit-learn), standardised.

    ``n_components`` is reduced to the number of distinct samples if larger. Non-convergence
    within ``max_iter`` is a ``ConvergenceWarning``, as in scikit-learn, not an error.
    """
    # imported here, not with the module: scikit-learn (and the scipy.stats it loads) take
    # seconds to import, which a command that only checks its inputs, or reads a finished
    # run, should not wait for
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    z = np.asarray(z, dtype=float)
    if z.ndim != 2 or len(z) < 2:
        raise ValueError(f"need at least two samples of shape (n, D), got {z.shape}")
    if not np.all(np.isfinite(z)):
        raise ValueError("samples contain NaN or infinity")
    zs, centre, scale = _standardise(z)
    k = int(min(n_components, len(np.unique(zs, axis=0))))
    seed = as_seed(random_state)
    model = GaussianMixture(
        n_components=k,
        covariance_type="full",
        reg_covar=reg_covar,
        max_iter=max_iter,
        n_init=n_init,
        init_params=init_params,
        random_state=seed,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(zs)
    if not model.converged_:
        warnings.warn(
            f"GMM EM did not converge in {max_iter} iterations", ConvergenceWarning, stacklevel=2
        )
    gmm = GMM(model.weights_.copy(), model.means_.copy(), model.covariances_.copy())
    return _unstandardise(gmm, centre, scale)


def as_seed(random_state: int | np.random.Generator | None) -> int | None:
    """An integer seed (or None): a ``Generator`` gives one draw of ``integers(2**31 - 1)``."""
    if isinstance(random_state, np.random.Generator):
        return int(random_state.integers(2**31 - 1))
    return random_state


def fit_weighted_gmm(
    z: NDArray[np.float64],
    sample_weight: NDArray[np.float64],
    n_components: int,
    random_state: int | np.random.Generator | None = 0,
    max_iter: int = 100,
    tol: float = 1e-4,
    reg_covar: float = 1e-4,
    min_count_fraction: float = 1e-3,
    init: GMM | None = None,
    scale: NDArray[np.float64] | None = None,
    max_negative_fraction: float = 0.5,
) -> GMM:
    """EM with signed per-sample weights (see the module docstring for the formulation).

    Parameters
    ----------
    z
        Samples (n, D), phase first.
    sample_weight
        (n,), positive for demonstrations and negative (or zero) for failures.
    n_components
        K.
    random_state, max_iter, tol, reg_covar, min_count_fraction
        As in the module docstring.
    init
        The starting mixture in data units (default: a plain GMM fit to the positive samples).
    scale
        (D,) fixes the standardisation (default: the spread of the positive samples), so
        that ``reg_covar`` can be set relative to another data set.
    max_negative_fraction
        f in [0, 1): the negative count of a component is at most f times its positive count.

    Returns
    -------
    GMM
        The refit, in data units, every covariance positive definite.
    """
    z = np.asarray(z, dtype=float)
    w = np.asarray(sample_weight, dtype=float)
    if w.shape != (len(z),):
        raise ValueError(f"sample_weight must have shape ({len(z)},), got {w.shape}")
    if not 0.0 <= max_negative_fraction < 1.0:
        raise ValueError(f"max_negative_fraction must be in [0, 1), got {max_negative_fraction}")
    positive = w > 0
    if not np.any(positive):
        raise ValueError("weighted EM needs at least one positive sample")
    # Standardise on the positive samples: the model describes them.
    _, centre, own_scale = _standardise(z[positive])
    scale = own_scale if scale is None else np.asarray(scale, dtype=float)
    zs = (z - centre) / scale
    if init is None:
        gmm = fit_gmm(zs[positive], n_components, random_state, reg_covar=reg_covar)
    else:
        gmm = GMM(
            init.weights, (init.means - centre) / scale, init.covariances / np.outer(scale, scale)
        )
    weights, means, covs = gmm.weights.copy(), gmm.means.copy(), gmm.covariances.copy()
    positive_mass = float(w[positive].sum())
    floor = min_count_fraction * positive_mass
    w_pos, w_neg = np.where(positive, w, 0.0), np.where(positive, 0.0, -w)  # both >= 0
    previous = -np.inf
    for _ in range(max_iter):
        log_comp = np.log(weights)[:, None] + gaussian_log_pdf(zs, means, covs)  # (K, n)
        log_p = logsumexp(log_comp, axis=0)
        resp = np.exp(log_comp - log_p)  # (K, n), in [0, 1] whatever the weights
        objective = float(np.dot(w, log_p)) / positive_mass
        n_pos, n_neg = resp @ w_pos, resp @ w_neg
        c = np.minimum(1.0, max_negative_fraction * n_pos / np.maximum(n_neg, 1e-300))
        wr = (
            resp * w_pos - c[:, None] * resp * w_neg
        )  # signed, the negative part capped per component
        counts = np.maximum(wr.sum(axis=1), floor)
        supported = n_pos >= floor  # a component no demonstration supports keeps its parameters
        new_means = (wr @ zs) / counts[:, None]
        diff = zs[None, :, :] - new_means[:, None, :]
        new_covs = _project_psd(
            np.einsum("kn,kni,knj->kij", wr, diff, diff) / counts[:, None, None], reg_covar
        )
        means = np.where(supported[:, None], new_means, means)
        covs = np.where(supported[:, None, None], new_covs, covs)
        weights = counts / counts.sum()
        if abs(objective - previous) < tol:
            break
        previous = objective
    return _unstandardise(GMM(weights, means, covs), centre, scale)
