"""CasADi expressions of the policy's log density at fixed knot phases.

The optimiser evaluates ``log pi*(x | t_k)`` at ``n_knots`` fixed phases ``t_k``. At a
fixed phase every expert of the PoE policy is a closed form in ``x`` (the GMR of
``negfb_control.gmr``, Calinon 2007, is evaluated here in numpy once per knot; only the
resulting Gaussians are turned into CasADi expressions):

- the positive expert p+(x | t_k) is a Gaussian mixture in x (one Gaussian for the
  ``moment`` readout, K for ``mixture``);
- an avoidance factor f_i(t_k, x) = clip(1 - beta mu(x) pi_alpha_i(t_k, x) / peak_i, 0, 1)
  has pi_alpha_i(t_k, x) = p_i(t_k) p_i(x | t_k), again a Gaussian mixture in x
  (``negfb_control.experts.AvoidanceExpert``);
- the mask mu(x) is piecewise constant (one bit per mask cell), so it has no useful
  derivative. It enters either as a smooth interpolant (``mask="smooth"``: the protected
  bits blurred by a Gaussian of ``mask_sigma`` cells and read through a cubic B-spline) or
  as constants frozen at the initial guess (``mask="initial"``).

Grid policies without a closed form (MoE's accumulated grid) use ``mode="grid"``: a cubic
B-spline interpolant over (t, x) of the log of the policy's grid density, floored at
``grid_floor`` times each phase's maximum. NW refits a GMM, so it has the closed form of
its current expert.

Every knot's density is reported relative to a reference (the peak of p+ at that phase, or
the grid maximum), so that ``eps`` in the cost ``-log(pi* + eps)`` is a relative floor:
``pi*`` below ``eps`` times its phase's peak is "outside the policy" and costs the same.

Notation: ``d`` the space's dimension, ``x`` a CasADi column (d, 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter

__all__ = ["KnotDensity", "build_knot_densities", "gaussian_mixture_terms", "smooth_mask", "grid_interpolant",
           "DENSITY_MODES", "MASK_MODES"]

DENSITY_MODES = ("auto", "analytic", "grid")
MASK_MODES = ("smooth", "initial")
_LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class _Gaussians:
    """log c_j + log N(x | m_j, S_j) terms at one phase: ``log_c`` (K,), ``means`` (K, d),
    ``chol_inv`` (K, d, d) with S_j^-1 = chol_inv^T chol_inv."""

    log_c: NDArray[np.float64]
    means: NDArray[np.float64]
    chol_inv: NDArray[np.float64]


def _gaussians(log_w: NDArray[np.float64], means: NDArray[np.float64], covs: NDArray[np.float64],
               keep_above: float = -np.inf) -> _Gaussians:
    """Normalised Gaussian terms; drops components whose peak log value is below ``keep_above``."""
    d = means.shape[-1]
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    chol = np.linalg.cholesky(covs + 1e-12 * np.eye(d) * np.trace(covs, axis1=-2, axis2=-1)[:, None, None] / d)
    log_det = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    log_c = log_w - 0.5 * (d * _LOG_2PI + log_det)
    keep = np.flatnonzero(np.isfinite(log_c) & (log_c > keep_above))
    return _Gaussians(log_c[keep], means[keep], np.linalg.inv(chol[keep]))


def gaussian_mixture_terms(x: Any, g: _Gaussians) -> list[Any]:
    """The CasADi terms log c_j - 0.5 |L_j^-1 (x - m_j)|^2, one per component."""
    terms = []
    for j in range(len(g.log_c)):
        r = ca.mtimes(ca.DM(g.chol_inv[j]), x - ca.DM(g.means[j]))
        terms.append(float(g.log_c[j]) - 0.5 * ca.sumsqr(r))
    return terms


def _logsumexp(terms: list[Any]) -> Any:
    if len(terms) == 1:
        return terms[0]
    v = ca.vertcat(*terms)
    m = ca.mmax(v)  # its derivative cancels: d/dv [m + log sum exp(v - m)] = softmax(v)
    return m + ca.log(ca.sum1(ca.exp(v - m)))


def smooth_mask(mask: Any, sigma_cells: float) -> ca.Function:
    """``protected(x)`` in [0, 1]: the mask's protected bits blurred by ``sigma_cells`` cells,
    as a cubic B-spline over the cell centres (0 outside the mask's box, where mu = 1)."""
    bits = mask.protected.astype(float)
    if sigma_cells > 0:
        bits = gaussian_filter(bits, sigma_cells, mode="nearest")
    axes = [np.asarray(a, float) for a in mask.grid.axes]
    return ca.interpolant("protected", "bspline", axes, bits.ravel(order="F"))


def grid_interpolant(times: NDArray[np.float64], grid: Any, density: NDArray[np.float64],
                     floor: float) -> tuple[ca.Function, float]:
    """A cubic B-spline over (t, x) of ``log(density / row max)`` floored at ``log(floor)``.

    Returns the interpolant of ``G = max(log rel, log floor) - log floor`` (>= 0, and 0 outside
    the grid, which is therefore "at the floor") and ``log(floor)``, so that
    ``log(pi / peak) = G + log(floor)``.
    """
    rel = density / np.maximum(density.max(axis=1, keepdims=True), 1e-300)
    log_floor = float(np.log(floor))
    with np.errstate(divide="ignore"):
        g = np.maximum(np.log(rel), log_floor) - log_floor
    values = g.reshape((len(times), *grid.shape))
    axes = [np.asarray(times, float)] + [np.asarray(a, float) for a in grid.axes]
    return ca.interpolant("log_density", "bspline", axes, values.ravel(order="F")), log_floor


@dataclass
class KnotDensity:
    """The log density at the knots: ``log_rel(k, x)`` returns the CasADi expression of
    ``log(pi*(x | t_k) / peak_k)`` (it may be -inf-free but very negative), and ``describe``
    the choices made (for the run record)."""

    times: NDArray[np.float64]
    mode: str
    _builders: list[Any]
    info: dict[str, Any]

    def rel_density(self, k: int, x: Any) -> Any:
        """pi*(x | t_k) / peak_k as a CasADi expression of the (d, 1) column ``x``."""
        return self._builders[k](x)


def _positive_gaussians(expert: Any, t: NDArray[np.float64]) -> tuple[list[_Gaussians], NDArray[np.float64]]:
    cm = expert.conditional(t)
    with np.errstate(divide="ignore"):
        log_w = np.log(cm.weights)
    gs = [_gaussians(log_w[k], cm.means[k], cm.covariances[k], keep_above=-np.inf) for k in range(len(t))]
    # reference: the largest value of p+ over the component means (exact for one Gaussian)
    lp = cm.log_pdf(cm.means.reshape(-1, cm.means.shape[-1]))  # (n_t, n_t*K)
    per_knot = np.array([lp[k, k * cm.means.shape[1]:(k + 1) * cm.means.shape[1]].max() for k in range(len(t))])
    return gs, per_knot


def _factor_gaussians(expert: Any, t: NDArray[np.float64], prune: float) -> list[_Gaussians]:
    """pi_alpha(t_k, x) / peak as Gaussian terms in x per knot, with components of negligible
    peak (below ``prune`` relative) dropped."""
    from negfb_control.experts import time_marginal_log_pdf
    from negfb_control.gmr import condition_on_time

    lt = time_marginal_log_pdf(expert.gmm, t)  # (n_t,)
    cm = condition_on_time(expert.gmm, t)
    with np.errstate(divide="ignore"):
        log_w = np.log(cm.weights) + lt[:, None] - np.log(expert.peak) + np.log(expert.beta)
    return [_gaussians(log_w[k], cm.means[k], cm.covariances[k], keep_above=np.log(prune)) for k in range(len(t))]


def build_knot_densities(policy: Any, times: NDArray[np.float64], mode: str = "auto", mask: str = "smooth",
                         mask_sigma: float = 0.5, mu_initial: NDArray[np.float64] | None = None,
                         factor_prune: float = 1e-6, grid_floor: float = 1e-9) -> KnotDensity:
    """The relative density ``pi*(x | t_k) / peak_k`` of ``policy`` at phases ``times`` (n_knots,).

    Parameters
    ----------
    policy
        A ``negfb_control.policies`` policy (PoE, MoE, NW or none).
    mode
        ``analytic`` (closed-form experts; PoE, NW, none), ``grid`` (B-spline of the grid
        density; every method) or ``auto`` (analytic where it exists, else grid).
    mask
        PoE analytic only: ``smooth`` (blurred, interpolated mask) or ``initial`` (mu frozen
        at ``mu_initial`` (n_knots,), the mask at the initial guess).
    factor_prune
        Avoidance components whose relative peak at a knot is below this are dropped there.
    """
    if mode not in DENSITY_MODES:
        raise ValueError(f"mode must be one of {DENSITY_MODES}, got {mode!r}")
    if mask not in MASK_MODES:
        raise ValueError(f"mask must be one of {MASK_MODES}, got {mask!r}")
    method = policy.method
    if mode == "auto":
        mode = "grid" if method == "moe" else "analytic"
    if mode == "analytic" and method == "moe":
        raise ValueError("the MoE policy is an accumulated grid: it has no analytic form (use mode='grid')")
    times = np.asarray(times, float)
    info: dict[str, Any] = {"density": mode, "method": method}
    if mode == "grid":
        interp, log_floor = grid_interpolant(policy.times, policy.grid, policy.density_grid(), grid_floor)
        builders = [(lambda x, tk=float(tk): ca.exp(interp(ca.vertcat(tk, x)) + log_floor)) for tk in times]
        info["grid_floor"] = grid_floor
        return KnotDensity(times, mode, builders, info)
    expert = policy.current if method == "nw" else policy.positive
    pos, ref = _positive_gaussians(expert, times)
    factors = list(getattr(policy, "factors", [])) if method == "poe" else []
    fac = [_factor_gaussians(f, times, factor_prune) for f in factors]
    use_mask = method == "poe" and policy.mask is not None and policy.config.selection == "mask" and factors
    protected = None
    if use_mask and mask == "smooth":
        protected = smooth_mask(policy.mask, mask_sigma)
    if use_mask and mask == "initial" and mu_initial is None:
        raise ValueError("mask='initial' needs mu_initial, the mask at the initial guess")
    n_terms = [sum(len(f[k].log_c) for f in fac) for k in range(len(times))]
    info.update(mask=mask if use_mask else "none", n_factors=len(factors),
                factor_terms_per_knot=float(np.mean(n_terms)) if n_terms else 0.0)

    def build(k: int) -> Any:
        def rel(x: Any) -> Any:
            lp = _logsumexp(gaussian_mixture_terms(x, pos[k])) - float(ref[k])
            out = ca.exp(lp)
            if not n_terms[k]:
                return out
            if protected is not None:
                mu = ca.fmin(ca.fmax(1.0 - protected(x), 0.0), 1.0)
            elif use_mask:
                mu = float(mu_initial[k])
            else:
                mu = 1.0
            for fk in fac:
                terms = gaussian_mixture_terms(x, fk[k])
                if not terms:
                    continue
                ratio = ca.sum1(ca.exp(ca.vertcat(*terms)))
                out = out * ca.fmax(1.0 - mu * ratio, 0.0)
            return out
        return rel

    return KnotDensity(times, mode, [build(k) for k in range(len(times))], info)
