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
  derivative. It enters either smoothed (``mask="smooth"``: the protected cells blurred
  by a Gaussian of ``mask_sigma`` cells, in closed form, :func:`smooth_mask`) or as
  constants frozen at the initial guess (``mask="initial"``).

Everything is read from the policy's frozen view (``negfb_control.view.PolicyView``),
never from a policy class: a view without a closed form (an accumulated grid, as the
mixture of experts keeps) uses ``mode="grid"``, an interpolating cubic B-spline over x
per knot of the log of the policy's grid density, floored at ``grid_floor`` times each
phase's maximum (:func:`cubic_bspline`).

Every knot's density is reported relative to a reference (the peak of p+ at that phase, or
the grid maximum), so that ``eps`` in the cost ``-log(pi* + eps)`` is a relative floor:
``pi*`` below ``eps`` times its phase's peak is "outside the policy" and costs the same.

The optimisers take the blurred mask apart from the knots (``OptimiseConfig.mask_apart``,
the default): :class:`BlurredMask` evaluates it with its gradient and Hessian in numpy at all
knots at once, :func:`mask_callback` hands CasADi those numbers once per point IPOPT asks
for, and the knots' functions take them as inputs (:func:`knot_functions_given_mask`), so
their structure holds no mask and recurs across trials (and its compiled library with it,
:mod:`planners.compiled`).

The last few builds are kept for their views: the optimiser's starts of one plan (and any
other call with the same view and settings) share one density, and with it one built
solver, also in grid mode, where each build gets a key of its own. The CasADi functions
are kept by what they are built from: the blurred mask, computed once from the
demonstrations, is built once per trial rather than once per feedback cycle (most of a
3-D density's build).

Notation: ``d`` the space's dimension, ``x`` a CasADi column (d, 1).
"""

from __future__ import annotations

import itertools
import weakref
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from negfb_control.experts import AvoidanceExpert, PositiveExpert, time_marginal_log_pdf
from negfb_control.gmm import gaussian_factors
from negfb_control.gmr import condition_on_time
from negfb_control.masks import MASK_BLUR, Mask
from negfb_control.space import Grid
from negfb_control.view import PolicyView

__all__ = [
    "KnotDensity",
    "build_knot_densities",
    "smooth_mask",
    "grid_interpolants",
    "cubic_bspline",
    "DENSITY_MODES",
    "MASK_MODES",
    "logsumexp_terms",
    "knot_cost_derivatives",
    "knot_cost_curvature",
    "knot_functions_given_mask",
    "knot_curvature_given_mask",
    "knot_cost_given_mask",
    "BlurredMask",
    "mask_callback",
    "keep_alive",
]

DENSITY_MODES = ("auto", "analytic", "grid")
MASK_MODES = ("smooth", "initial")
_LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class _Gaussians:
    """The terms log c_j + log N(x | m_j, S_j) at one phase.

    ``log_c`` (K,), ``means`` (K, d), ``chol_inv`` (K, d, d) with
    S_j^-1 = chol_inv^T chol_inv.
    """

    log_c: NDArray[np.float64]
    means: NDArray[np.float64]
    chol_inv: NDArray[np.float64]


def _gaussians(
    log_w: NDArray[np.float64],
    means: NDArray[np.float64],
    covs: NDArray[np.float64],
    keep_above: float = -np.inf,
) -> _Gaussians:
    """Normalised Gaussian terms; drops components whose peak log value is below ``keep_above``."""
    d = means.shape[-1]
    # symmetric, and a ridge of 1e-12 of the mean variance: the inverse factor enters the
    # expression IPOPT differentiates, so a covariance on the edge of singular stays finite
    chol_inv, log_det = gaussian_factors(0.5 * (covs + np.swapaxes(covs, -1, -2)), jitter=1e-12)
    log_c = log_w - 0.5 * (d * _LOG_2PI + log_det)
    keep = np.flatnonzero(np.isfinite(log_c) & (log_c > keep_above))
    return _Gaussians(log_c[keep], means[keep], chol_inv[keep])


_PAD_LOG = -700.0  # log c of a padding component: exp() is 1e-304, never NaN


def _pack(g: _Gaussians, n_slots: int, d: int) -> NDArray[np.float64]:
    """Gaussian terms as ``n_slots`` blocks (log c, mean (d), chol_inv (d*d) row-major), padded."""
    block = np.zeros((n_slots, 1 + d + d * d))
    block[:, 0] = _PAD_LOG
    block[:, 1 + d :] = np.eye(d).ravel()
    m = min(n_slots, len(g.log_c))
    order = np.argsort(-g.log_c)[:m]
    block[:m, 0] = g.log_c[order]
    block[:m, 1 : 1 + d] = g.means[order]
    block[:m, 1 + d :] = g.chol_inv[order].reshape(m, d * d)
    return block.ravel()


def _terms(x: Any, theta: Any, offset: int, n_slots: int, d: int) -> list[Any]:
    """The terms log c_j - 0.5 |L_j^-1 (x - m_j)|^2 of the packed blocks of ``theta``.

    The blocks start at ``offset``.
    """
    size = 1 + d + d * d
    out = []
    for j in range(n_slots):
        b = offset + j * size
        mean = theta[b + 1 : b + 1 + d]
        L = ca.reshape(theta[b + 1 + d : b + size], d, d).T  # row-major in theta
        out.append(theta[b] - 0.5 * ca.sumsqr(ca.mtimes(L, x - mean)))
    return out


def logsumexp_terms(terms: list[Any]) -> Any:
    """Log sum_j exp(terms_j) of CasADi expressions, stable (the one term itself if alone)."""
    if len(terms) == 1:
        return terms[0]
    v = ca.vertcat(*terms)
    m = ca.mmax(v)  # its derivative cancels: d/dv [m + log sum exp(v - m)] = softmax(v)
    return m + ca.log(ca.sum1(ca.exp(v - m)))


def _runs(protected: NDArray[np.bool_]) -> list[tuple[tuple[int, ...], int, int]]:
    """Maximal runs of protected cells along the last axis: (leading index, first, stop)."""
    runs = []
    flat = protected.reshape(-1, protected.shape[-1])
    for row, line in enumerate(flat):
        lead = np.unravel_index(row, protected.shape[:-1]) if protected.ndim > 1 else ()
        padded = np.r_[False, line, False].astype(int)
        edges = np.flatnonzero(np.diff(padded))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            runs.append((tuple(int(i) for i in lead), int(a), int(b)))
    return runs


def smooth_mask(mask: Mask, sigma_cells: float) -> ca.Function:
    """``protected(x)`` in [0, 1]: the mask's protected cells blurred by a Gaussian, in closed form.

    The Gaussian's width is ``sigma_cells`` cells.

    The blur of a box's indicator is separable, prod_j [Phi((x_j - lo_j) / s_j) -
    Phi((x_j - hi_j) / s_j)]; the protected cells are merged into runs along the last axis
    (boxes) and their blurs summed (they are disjoint, so the sum stays in [0, 1]). It is the
    continuous counterpart of ``scipy.ndimage.gaussian_filter`` of the bits (zero outside),
    smooth everywhere with exact derivatives; a cubic B-spline fit of the 30^3 bits instead
    took 4 s per policy.
    ``sigma_cells = 0`` is treated as 1e-3 cells (a nearly sharp mask).
    """
    grid = mask.grid
    d = grid.n_dims
    cs = grid.cell_size
    s = np.maximum(sigma_cells, 1e-3) * cs * np.sqrt(2.0)
    x = ca.SX.sym("x", d)
    # Neighbouring boxes share their cell edges and leading cells: each edge's erf and each
    # leading product is one node, in the same operation order as a box written alone, so the
    # value is the same in every bit with a third of the operations (3-D: 3.3k -> 1.1k).
    erfs: dict[tuple[int, int], Any] = {}

    def edge_erf(j: int, edge: int) -> Any:
        if (j, edge) not in erfs:
            erfs[j, edge] = ca.erf((x[j] - (grid.lower[j] + float(edge) * cs[j])) / s[j])
        return erfs[j, edge]

    def blur(j: int, first: int, stop: int) -> Any:
        return edge_erf(j, first) - edge_erf(j, stop)

    leads: dict[tuple[int, ...], Any] = {}
    total = 0
    for lead, a, b in _runs(np.asarray(mask.protected, bool)):
        if lead not in leads:
            term = 1
            for j, i in enumerate(lead):
                term = term * 0.5 * blur(j, i, i + 1)
            leads[lead] = term
        total = total + leads[lead] * 0.5 * blur(d - 1, a, b)
    return ca.Function("protected", [x], [total])


class BlurredMask:
    """The blurred mask of :func:`smooth_mask` with its gradient and Hessian, in numpy, at many points.

    The same function, ``P(x) = sum_c prod_j 0.5 [erf((x_j - lo_cj) / s_j) - erf((x_j -
    hi_cj) / s_j)]`` over the protected cells ``c``, evaluated for all knots at once: each
    axis's cell factors and their first two derivatives at every knot (one erf and one exp
    per cell edge and knot), gathered at the protected cells and multiplied out. Far from a
    cell its factor is 0 in floating point (erf saturates), so the sum is exact to rounding;
    its terms are added in another order than CasADi's expression of the same sum, so the
    two agree to rounding, not in every bit (``tests/planners/test_knot_derivatives.py``).

    The optimisers evaluate it once per point IPOPT asks for (:func:`mask_callback`),
    instead of differentiating it inside every knot's expression in CasADi's virtual
    machine, where it was about two thirds of a 3-D knot's Hessian.
    """

    def __init__(self, mask: Mask, sigma_cells: float) -> None:
        grid = mask.grid
        self.n_dims = grid.n_dims
        self.lower = np.asarray(grid.lower, float)
        self.cell_size = np.asarray(grid.cell_size, float)
        self.scale = np.maximum(sigma_cells, 1e-3) * self.cell_size * np.sqrt(2.0)
        cells = np.argwhere(np.asarray(mask.protected, bool))  # (m, d)
        self.n_cells = len(cells)
        # every axis's cell edges from the first cell a protected cell uses to the last one's
        # upper edge, in one row (so that each evaluation's erf and exp are one call each):
        # the axis of each edge, its coordinate and its axis's scale
        first = cells.min(axis=0) if self.n_cells else np.zeros(self.n_dims, int)
        last = cells.max(axis=0) if self.n_cells else np.zeros(self.n_dims, int)
        axes: list[NDArray[np.int_]] = []
        coords: list[NDArray[np.float64]] = []
        starts: list[int] = []
        for j in range(self.n_dims):
            starts.append(sum(len(c) for c in coords))
            coords.append(self.lower[j] + np.arange(first[j], last[j] + 2) * self.cell_size[j])
            axes.append(np.full(len(coords[-1]), j))
        self._edge_axis = np.concatenate(axes)
        self._edges = np.concatenate(coords)
        self._edge_scale = self.scale[self._edge_axis]
        #: per axis: each protected cell's lower edge in that row (its upper edge is the next)
        self._lower_edge = [starts[j] + cells[:, j] - first[j] for j in range(self.n_dims)]

    def _factors(
        self, X: NDArray[np.float64], derivatives: bool = True
    ) -> list[list[NDArray[np.float64]]]:
        """Each axis's cell factors u, du/dx, d2u/dx2 at the points ``X`` (d, n): ``[axis][order]`` (n, m).

        Without ``derivatives``, u alone.
        """
        from scipy.special import erf

        s = self._edge_scale
        z = (X[self._edge_axis].T - self._edges) / s  # (n, edges)
        # a cell's factor is its lower edge's term minus its upper edge's
        if not derivatives:
            e = 0.5 * erf(z)
            diff = e[:, :-1] - e[:, 1:]
            return [[diff[:, i]] for i in self._lower_edge]
        terms = np.empty((3, *z.shape))
        terms[0] = 0.5 * erf(z)
        # d/dx of 0.5 erf((x - e) / s) is exp(-z^2) / (sqrt(pi) s), and its derivative -2 z / s times that
        np.multiply(np.exp(-z * z), 1.0 / (np.sqrt(np.pi) * s), out=terms[1])
        np.multiply(terms[1], (-2.0 / s) * z, out=terms[2])
        diff = terms[:, :, :-1] - terms[:, :, 1:]
        return [list(diff[:, :, i]) for i in self._lower_edge]

    def value(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """``P`` (n,) alone at the points ``X`` (d, n): what a cost evaluation needs."""
        X = np.asarray(X, float)
        if self.n_cells == 0:
            return np.zeros(X.shape[1])
        u = self._factors(X, derivatives=False)
        term = u[0][0]
        for j in range(1, self.n_dims):
            term = term * u[j][0]
        return term.sum(axis=1)

    def __call__(
        self, X: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``P`` (n,), its gradient (d, n) and Hessian (d, d, n) at the points ``X`` (d, n)."""
        X = np.asarray(X, float)
        d, n = self.n_dims, X.shape[1]
        if self.n_cells == 0:
            return np.zeros(n), np.zeros((d, n)), np.zeros((d, d, n))
        u = self._factors(X)  # u[j][order]: (n, m)
        # the products of every axis but the last, for each derivative order (o_0, ..., o_{d-2})
        # of total order <= 2, each then summed against the last axis's factor of the order left
        left: dict[tuple[int, ...], NDArray[np.float64]] = {(): np.ones_like(u[0][0])}
        if d > 1:
            left = {(o,): u[0][o] for o in range(3)}
        for j in range(1, d - 1):
            left = {t + (o,): f * u[j][o] for t, f in left.items() for o in range(3 - sum(t))}

        def term(order: tuple[int, ...]) -> NDArray[np.float64]:
            return np.einsum("nm,nm->n", left[order[:-1]], u[d - 1][order[-1]])

        def unit(*axes: int) -> tuple[int, ...]:
            o = [0] * d
            for j in axes:
                o[j] += 1
            return tuple(o)

        # the value as :meth:`value` sums it, so that both give it in the same bits
        P = (left[(0,) * (d - 1)] * u[d - 1][0]).sum(axis=1)
        G = np.stack([term(unit(j)) for j in range(d)])
        H = np.empty((d, d, n))
        for j in range(d):
            H[j, j] = term(unit(j, j))
            for i in range(j):
                H[i, j] = H[j, i] = term(unit(i, j))
        return P, G, H


class _MaskCallback(ca.Callback):
    """``X (d, n) -> (P (1, n), grad P (d, n), hess P (d, d n))`` of a :class:`BlurredMask`, for CasADi.

    The last point and its values are kept: IPOPT asks for the cost, the gradient and the
    Hessian at the same point, and each is a function of its own that calls this one.
    No derivatives: the optimisers join ``P`` to the knots' costs by the chain rule.
    """

    def __init__(self, blurred: BlurredMask, n: int) -> None:
        ca.Callback.__init__(self)
        self.blurred, self.n = blurred, n
        self._last: tuple[bytes, list[NDArray[np.float64]]] | None = None
        self.construct("blurred_mask", {})

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 3

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.blurred.n_dims, self.n)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        d = self.blurred.n_dims
        return ca.Sparsity.dense(*[(1, self.n), (d, self.n), (d, d * self.n)][i])

    def has_eval_buffer(self) -> bool:
        return True

    def eval_buffer(self, arg: Any, res: Any) -> int:
        d, n = self.blurred.n_dims, self.n
        x = np.frombuffer(arg[0], dtype=np.float64)
        key = x.tobytes()
        if self._last is None or self._last[0] != key:
            self._last = (key, [])
        kept = self._last[1]
        # a cost evaluation asks for the value alone (about a third of the work)
        if len(kept) < 3 and (res[1] is not None or res[2] is not None):
            P, G, H = self.blurred(x.reshape(n, d).T)  # CasADi's buffers are column-major
            # column-major (1, n), (d, n), and (d, d n) with knot k's block in columns k d .. k d + d
            kept[:] = [P, G.T.ravel(), H.transpose(2, 1, 0).ravel()]
        elif not kept:
            kept.append(self.blurred.value(x.reshape(n, d).T))
        for out, values in zip(res, kept, strict=False):
            if out is not None:  # an output the caller does not use has no buffer
                np.frombuffer(out, dtype=np.float64)[:] = values
        return 0


#: the mask callbacks made, most recent last, by (the blurred mask's id, n): each holds its
#: blurred mask, so an id is not reused while its entry lives. A CasADi function derived from
#: a solver (``get_function``) does not hold the Python object it calls; kept here, the last
#: :data:`_CALLBACKS_SIZE` stay callable however the caller keeps their solvers
_CALLBACKS: dict[tuple[int, int], _MaskCallback] = {}
_CALLBACKS_SIZE = 64


def keep_alive(function: ca.Function, callback: ca.Function | None) -> None:
    """Let ``function`` (a solver, or a function that calls ``callback``) hold the callback's Python object."""
    function.keep_alive = callback  # type: ignore[attr-defined]  # a SWIG proxy takes attributes


def mask_callback(density: KnotDensity, n: int) -> ca.Function | None:
    """The blurred mask of ``density`` over ``n`` points as a CasADi function, or None without one.

    See :class:`_MaskCallback`. A CasADi callback is a Python object: the solvers built on it
    hold it (``keep_alive``), and the last few made are kept here as well (:data:`_CALLBACKS`).
    """
    if density.blurred is None:
        return None
    key = (id(density.blurred), n)
    callback = _CALLBACKS.pop(key, None) or _MaskCallback(density.blurred, n)
    _CALLBACKS[key] = callback
    while len(_CALLBACKS) > _CALLBACKS_SIZE:
        _CALLBACKS.pop(next(iter(_CALLBACKS)))
    return callback


def cubic_bspline(
    axes: list[NDArray[np.float64]], values: NDArray[np.float64], pad: int = 3
) -> ca.Function:
    """An interpolating cubic B-spline over a regular grid, as a CasADi function of (D, 1).

    ``axes`` are uniformly spaced coordinates, ``values`` of shape ``[len(a) for a in axes]``.
    The coefficients come from ``scipy.ndimage.spline_filter`` (a recursive filter, linear
    in the number of values) on the grid padded by ``pad`` edge values per side, and feed
    ``casadi.bspline`` directly; CasADi's own ``interpolant("bspline")`` solves a sparse
    system instead, which took 14 s for 100 x 24 x 24 values. Zero outside the padded grid.
    """
    from scipy.ndimage import spline_filter

    padded = np.pad(np.asarray(values, float), pad, mode="edge")
    coeffs = spline_filter(padded, order=3, mode="mirror")
    knots = []
    for a in axes:
        a = np.asarray(a, float)
        h = (a[-1] - a[0]) / (len(a) - 1)
        # basis j is centred on padded sample j: knots from 2 steps before the first
        knots.append((a[0] + h * np.arange(-pad - 2, len(a) + pad + 2)).tolist())
    z = ca.MX.sym("z", len(axes))
    v = ca.bspline(z, ca.DM(coeffs.ravel(order="F")), knots, [3] * len(axes), 1, {})
    return ca.Function("cubic_bspline", [z], [v])


def grid_interpolants(
    times: NDArray[np.float64],
    phases: NDArray[np.float64],
    grid: Grid,
    density: NDArray[np.float64],
    floor: float,
) -> tuple[list[ca.Function], float]:
    """One cubic B-spline in x per knot phase of ``log(density / row max)``, floored.

    Each spline is of ``G = max(log rel, log floor) - log floor`` (>= 0, and 0 far outside
    the grid, which is therefore "at the floor"), so ``log(pi / peak) = G + log(floor)``.
    A knot between two of the policy's ``phases`` takes the linear blend of their rows.
    One spline per knot over x alone, rather than one over (t, x): the exact Hessian of
    100 two-dimensional splines builds in about 1 s, of one three-dimensional spline in 6 s.
    """
    rel = density / np.maximum(density.max(axis=1, keepdims=True), 1e-300)
    log_floor = float(np.log(floor))
    with np.errstate(divide="ignore"):
        g = (np.maximum(np.log(rel), log_floor) - log_floor).reshape((len(phases), *grid.shape))
    axes = [np.asarray(a, float) for a in grid.axes]
    out = []
    for tk in np.asarray(times, float):
        u = np.interp(tk, phases, np.arange(len(phases)))
        i = min(int(np.floor(u)), len(phases) - 2)
        w = u - i
        out.append(cubic_bspline(axes, (1 - w) * g[i] + w * g[i + 1]))
    return out, log_floor


@dataclass
class KnotDensity:
    """The relative density at the knots as one parametric CasADi function.

    ``function(x (d, 1), theta (n_theta, 1)) -> pi*(x | t_k) / peak_k`` with the knot's
    numbers in column k of ``theta`` (n_theta, n_knots); ``key`` identifies the function's
    structure (equal keys: the same function, so solvers built on it can be reused with new
    ``theta``; ``None``: not reusable). ``info`` records the choices made.
    """

    times: NDArray[np.float64]
    mode: str
    function: ca.Function | None
    theta: NDArray[np.float64]
    key: tuple | None
    info: dict[str, Any]
    per_knot: list[ca.Function] | None = None
    #: with a smooth mask: ``protected(x)``, the blurred mask, and ``function`` with the mask's
    #: value as an input, ``(x, p, theta) -> rel``, so that derivatives can take the mask on its
    #: own (:func:`knot_cost_derivatives`)
    protected: ca.Function | None = None
    given_mask: ca.Function | None = None
    #: with a smooth mask: the same blurred mask in numpy (:class:`BlurredMask`), for
    #: :func:`mask_callback` and :func:`knot_functions_given_mask`
    blurred: BlurredMask | None = None

    @property
    def sym(self) -> Any:
        """The CasADi symbol class its function accepts: ``SX`` (analytic) or ``MX`` (grid)."""
        return ca.MX if self.mode == "grid" else ca.SX

    def rel_density(self, k: int, x: Any) -> Any:
        """pi*(x | t_k) / peak_k at knot ``k`` (CasADi or numeric ``x`` (d,))."""
        if self.per_knot is not None:
            return self.per_knot[k](x)
        assert self.function is not None, "a closed-form density has its function"
        return self.function(x, self.theta[:, k])


def _positive_gaussians(expert: PositiveExpert, t: NDArray[np.float64]) -> list[_Gaussians]:
    """The ratio p+(x | t_k) / max_x p+ as Gaussian terms, per knot.

    The max is taken over the component means: exact for the one-Gaussian ``moment``
    readout.
    """
    cm = expert.conditional(t)
    K, d = cm.means.shape[1], cm.means.shape[2]
    lp = cm.log_pdf(cm.means.reshape(-1, d))  # (n_t, n_t*K)
    ref = np.array([lp[k, k * K : (k + 1) * K].max() for k in range(len(t))])
    with np.errstate(divide="ignore"):
        log_w = np.log(cm.weights) - ref[:, None]
    return [_gaussians(log_w[k], cm.means[k], cm.covariances[k]) for k in range(len(t))]


def _factor_gaussians(expert: AvoidanceExpert, t: NDArray[np.float64]) -> list[_Gaussians]:
    """The scaled density beta pi_alpha(t_k, x) / peak as Gaussian terms in x, per knot."""
    lt = time_marginal_log_pdf(expert.gmm, t)  # (n_t,)
    cm = condition_on_time(expert.gmm, t)
    with np.errstate(divide="ignore"):
        log_w = np.log(cm.weights) + lt[:, None] - np.log(expert.peak) + np.log(expert.beta)
    return [_gaussians(log_w[k], cm.means[k], cm.covariances[k]) for k in range(len(t))]


def _rel_expression(
    x: Any, theta: Any, n_theta: int, d: int, n_pos: int, n_factors: int, n_avoid: int, p: Any
) -> Any:
    """The relative density's SX expression at ``x`` with the blurred mask's value ``p`` (None: no mask)."""
    size = 1 + d + d * d
    pos = _terms(x, theta, 0, n_pos, d)
    out = ca.exp(logsumexp_terms(pos))
    if n_factors:
        a, b = theta[n_theta - 2], theta[n_theta - 1]
        mu = a
        if p is not None:
            mu = a + b * ca.fmin(ca.fmax(1.0 - p, 0.0), 1.0)
        for i in range(n_factors):
            terms = _terms(x, theta, (n_pos + i * n_avoid) * size, n_avoid, d)
            ratio = ca.sum1(ca.exp(ca.vertcat(*terms)))
            out = out * ca.fmax(1.0 - mu * ratio, 0.0)
    return out


def _analytic_function(
    d: int, n_pos: int, n_factors: int, n_avoid: int, protected: ca.Function | None
) -> tuple[ca.Function, ca.Function | None]:
    """``rel(x, theta)``, and with a smooth mask ``rel(x, p, theta)``: the same with the mask's value as ``p``.

    The first is the second at ``p = protected(x)``, the same operations in the same order.
    """
    n_theta = (n_pos + n_factors * n_avoid) * (1 + d + d * d) + 2
    x = ca.SX.sym("x", d)
    theta = ca.SX.sym("theta", n_theta)
    shape = (n_theta, d, n_pos, n_factors, n_avoid)
    mask_value = protected(x) if protected is not None and n_factors > 0 else None
    out = _rel_expression(x, theta, *shape, mask_value)
    f = ca.Function("rel_density", [x, theta], [out], ["x", "theta"], ["rel"])
    if mask_value is None:
        return f, None
    p = ca.SX.sym("p")
    given = ca.Function(
        "rel_density_given_mask",
        [x, p, theta],
        [_rel_expression(x, theta, *shape, p)],
        ["x", "p", "theta"],
        ["rel"],
    )
    return f, given


#: grid densities have no structure to share: each build is a key of its own
_GRID_BUILDS = itertools.count()
#: the last builds without ``mu_initial``, most recent last: (its view, weakly; its settings; the density)
_last_builds: list[tuple[Any, tuple, KnotDensity]] = []
#: builds kept in ``_last_builds`` (a few views planned in turn, as a benchmark's interleaved cases, share none)
_LAST_BUILDS = 4
#: built CasADi functions by everything they are built from (bytes, not hashes): the blurred
#: mask, computed once from the demonstrations, is the same function every feedback cycle
_FUNCTIONS: dict[tuple, Any] = {}
_FUNCTIONS_SIZE = 8


def _memo_function(key: tuple, build: Any) -> Any:
    """The function built by ``build()`` for ``key``, built once (a small LRU, :data:`_FUNCTIONS_SIZE`)."""
    if key in _FUNCTIONS:
        f = _FUNCTIONS.pop(key)
    else:
        f = build()
    _FUNCTIONS[key] = f
    while len(_FUNCTIONS) > _FUNCTIONS_SIZE:
        _FUNCTIONS.pop(next(iter(_FUNCTIONS)))
    return f


def _clear_memos() -> None:
    """Forget every kept build and function (tests: the route that builds everything afresh)."""
    _last_builds.clear()
    _FUNCTIONS.clear()


def build_knot_densities(
    view: PolicyView,
    times: NDArray[np.float64],
    mode: str = "auto",
    mask: str = "smooth",
    mask_sigma: float = MASK_BLUR,
    mu_initial: NDArray[np.float64] | None = None,
    grid_floor: float = 1e-9,
    factor_slots: int = 1,
) -> KnotDensity:
    """The relative density ``pi*(x | t_k) / peak_k`` of a policy at phases ``times`` (n_knots,).

    Parameters
    ----------
    view
        The policy's frozen view (``policy.view()``): its experts, or its grid density.
    times
        The knot phases in [0, 1], shape (n_knots,).
    mode
        ``analytic`` (the view's closed form), ``grid`` (B-spline of the grid density;
        every policy) or ``auto`` (analytic where a closed form exists, else grid).
    mask
        Analytic with factors only: ``smooth`` (the mask blurred by ``mask_sigma`` mask
        cells, :func:`smooth_mask`) or ``initial`` (mu frozen at ``mu_initial`` (n_knots,),
        the mask at the initial guess).
    grid_floor
        Grid mode: the relative density below which every point costs the same.
    factor_slots
        The function has room for a multiple of this many factors (the unused ones are
        padded with f = 1), so that solvers built on it serve several feedback cycles.

    Returns
    -------
    KnotDensity
        The parametric function and its numbers per knot.

    Raises
    ------
    ValueError
        For an unknown mode, or ``analytic`` on a view without a closed form.
    """
    times = np.asarray(times, float)
    settings = (
        mode,
        mask,
        float(mask_sigma),
        float(grid_floor),
        int(factor_slots),
        times.tobytes(),
    )
    if mu_initial is None:
        for i, (ref, kept_settings, kept) in enumerate(_last_builds):
            if ref() is view and kept_settings == settings:
                _last_builds.append(_last_builds.pop(i))
                return kept
    density = _build_knot_densities(
        view, times, mode, mask, mask_sigma, mu_initial, grid_floor, factor_slots
    )
    if mu_initial is None:
        _last_builds[:] = [b for b in _last_builds if b[0]() is not None][-(_LAST_BUILDS - 1) :]
        _last_builds.append((weakref.ref(view), settings, density))
    return density


def _build_knot_densities(
    view: PolicyView,
    times: NDArray[np.float64],
    mode: str,
    mask: str,
    mask_sigma: float,
    mu_initial: NDArray[np.float64] | None,
    grid_floor: float,
    factor_slots: int,
) -> KnotDensity:
    """:func:`build_knot_densities` without the memo of the last build."""
    if mode not in DENSITY_MODES:
        raise ValueError(f"mode must be one of {DENSITY_MODES}, got {mode!r}")
    if mask not in MASK_MODES:
        raise ValueError(f"mask must be one of {MASK_MODES}, got {mask!r}")
    if mode == "auto":
        mode = "analytic" if view.closed_form else "grid"
    if mode == "analytic" and not view.closed_form:
        raise ValueError(
            "this policy is an accumulated grid (mixture of experts): it has no analytic form "
            "(use mode='grid')"
        )
    times = np.asarray(times, float)
    n = len(times)
    d = view.n_dims
    info: dict[str, Any] = {"density": mode}
    if mode == "grid":
        splines, log_floor = grid_interpolants(
            times, view.times, view.grid, view.density, grid_floor
        )
        per_knot = []
        for f in splines:
            x = ca.MX.sym("x", d)  # MX: CasADi's B-spline node has no scalar (SX) form
            per_knot.append(
                ca.Function("rel_density", [x], [ca.exp(f(x) + log_floor)], ["x"], ["rel"])
            )
        info["grid_floor"] = grid_floor
        return KnotDensity(
            times, mode, None, np.zeros((0, n)), ("grid", next(_GRID_BUILDS)), info, per_knot
        )
    assert view.positive is not None  # closed_form
    pos = _positive_gaussians(view.positive, times)
    factors = list(view.factors)
    fac = [_factor_gaussians(f, times) for f in factors]
    n_pos = max(len(g.log_c) for g in pos)
    n_avoid = max([len(g.log_c) for fk in fac for g in fk], default=1)
    use_mask = bool(factors) and view.mask is not None
    protected = None
    blurred = None
    ab = np.tile([1.0, 0.0], (n, 1))  # mu = a + b (1 - protected(x))
    key_mask: tuple = ("none",)
    #: what the function is built from, in full (the structure ``key`` below holds a hash of the mask)
    built_from: tuple = ("none",)
    if use_mask and mask == "smooth":
        m, sigma = view.mask, float(mask_sigma)
        assert m is not None  # use_mask
        built_from = (
            "smooth",
            sigma,
            m.protected.shape,
            np.asarray(m.protected, bool).tobytes(),
            np.asarray(m.grid.lower, float).tobytes(),
            np.asarray(m.grid.upper, float).tobytes(),
            np.asarray(m.grid.n_per_axis).tobytes(),
        )
        protected = _memo_function(("mask", *built_from), lambda: smooth_mask(m, sigma))
        blurred = _memo_function(("blurred", *built_from), lambda: BlurredMask(m, sigma))
        ab[:] = [0.0, 1.0]
        key_mask = (
            "smooth",
            mask_sigma,
            hash(m.protected.tobytes()),
            tuple(m.grid.lower),
            tuple(m.grid.upper),
            m.grid.n_per_axis,
        )
    elif use_mask:
        if mu_initial is None:
            raise ValueError("mask='initial' needs mu_initial, the mask at the initial guess")
        ab[:, 0] = np.asarray(mu_initial, float)
        key_mask = ("initial",)
    n_slots = -(-len(factors) // factor_slots) * factor_slots
    empty = _Gaussians(np.zeros(0), np.zeros((0, d)), np.zeros((0, d, d)))
    pad = [_pack(empty, n_avoid, d)] * (n_slots - len(factors))
    theta = np.column_stack(
        [
            np.concatenate(
                [_pack(pos[k], n_pos, d)] + [_pack(fk[k], n_avoid, d) for fk in fac] + pad + [ab[k]]
            )
            for k in range(n)
        ]
    )
    key = ("analytic", d, n_pos, n_slots, n_avoid, key_mask)
    f, given = _memo_function(
        ("analytic", d, n_pos, n_slots, n_avoid, built_from),
        lambda: _analytic_function(d, n_pos, n_slots, n_avoid, protected),
    )
    info.update(mask=key_mask[0], n_factors=len(factors), factor_slots=n_slots)
    return KnotDensity(
        times,
        mode,
        f,
        theta,
        key,
        info,
        protected=protected if given else None,
        given_mask=given,
        blurred=blurred if given else None,
    )


def _chain_rule(density: KnotDensity, eps: float, x: Any, th: Any) -> tuple[Any, Any]:
    """``dc/dx`` and ``d2c/dx2`` of ``c = -log(pi* / peak + eps)`` at SX ``x``, ``th``, the mask apart.

    See :func:`knot_cost_derivatives`; without a smooth mask, CasADi's derivatives of the cost.
    """
    f = density.function
    assert f is not None, "an analytic density has one parametric function"
    if density.given_mask is None or density.protected is None:
        hess, grad = ca.hessian(-ca.log(f(x, th) + eps), x)
        return grad, hess
    # the chain rule of the mask given (knot_curvature_given_mask) at the mask's own derivatives
    P = density.protected(x)
    hess_P, grad_P = ca.hessian(P, x)
    grad, hess = knot_curvature_given_mask(density, eps)(x, th, P, grad_P, hess_P)
    return grad, hess


def _knot_symbols(density: KnotDensity) -> tuple[Any, Any]:
    f = density.function
    assert f is not None, "an analytic density has one parametric function"
    return ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("theta", f.size1_in(1))


def knot_cost_derivatives(density: KnotDensity, eps: float) -> tuple[ca.Function, ca.Function]:
    """``(c, dc/dx (d, 1))`` and ``d2c/dx2 (d, d)`` of one knot's ``c = -log(pi* / peak + eps)``.

    Analytic densities only (SX), as ``(x, theta)`` functions. With a smooth mask the
    blurred mask ``P(x)`` is differentiated on its own and joined by the chain rule,
    ``grad c = c_x + c_p grad P`` and ``hess c = c_xx + c_xp grad P^T + grad P c_px + c_pp
    grad P grad P^T + c_p hess P``, with ``c(x, p)`` the cost at mask value ``p``: the same
    derivatives as differentiating the composition (up to rounding) in about 0.6 of the
    operations, as CasADi's Hessian of the composition carries the mask's boxes through
    every factor's terms (3-D, two factors: 9.6k operations, 6.0k here, 1.2k without the
    mask). The gradient function is the composition's own (reverse mode costs a few times
    the value): its value and gradient are those of differentiating the composition, in
    every bit. :func:`knot_cost_curvature` gives the chain rule's gradient and Hessian at once.
    """
    x, th = _knot_symbols(density)
    assert density.function is not None
    c = -ca.log(density.function(x, th) + eps)
    return (
        ca.Function("knot_gradient", [x, th], [c, ca.gradient(c, x)]),
        ca.Function("knot_hessian", [x, th], [_chain_rule(density, eps, x, th)[1]]),
    )


def knot_cost_curvature(density: KnotDensity, eps: float) -> ca.Function:
    """``(x, theta) -> (dc/dx, d2c/dx2)`` of :func:`knot_cost_derivatives`' cost, both by its chain rule.

    For a caller that needs both at once, as the Franka's chain rule through the forward
    kinematics does.
    """
    x, th = _knot_symbols(density)
    return ca.Function("knot_curvature", [x, th], list(_chain_rule(density, eps, x, th)))


def _given_mask_parts(density: KnotDensity, eps: float) -> tuple[Any, ...]:
    """The symbols and the cost at mask value ``p`` of :func:`knot_functions_given_mask`."""
    given = density.given_mask
    assert given is not None, "a density with a smooth mask has its function of the mask's value"
    x, th = _knot_symbols(density)
    d = x.shape[0]
    p, dP, d2P = ca.SX.sym("p"), ca.SX.sym("dP", d), ca.SX.sym("d2P", d, d)
    return x, th, p, dP, d2P, -ca.log(given(x, p, th) + eps)


def _given_mask_chain_rule(x: Any, p: Any, dP: Any, d2P: Any, c: Any) -> tuple[Any, Any]:
    """``dc/dx`` and ``d2c/dx2`` of ``c(x, P(x))`` from ``c``'s derivatives in ``(x, p)`` and ``P``'s."""
    d = x.shape[0]
    H_z, g_z = ca.hessian(c, ca.vertcat(x, p))
    cross = ca.mtimes(H_z[:d, d], dP.T)
    hess = H_z[:d, :d] + cross + cross.T + H_z[d, d] * ca.mtimes(dP, dP.T) + g_z[d] * d2P
    return g_z[:d] + g_z[d] * dP, hess


def knot_functions_given_mask(
    density: KnotDensity, eps: float
) -> tuple[ca.Function, ca.Function, ca.Function]:
    """A knot's cost and its derivatives with the blurred mask's value and derivatives as inputs.

    ``(x, theta, p) -> c``, ``(x, theta, p, dP) -> (c, dc/dx)`` and ``(x, theta, p, dP,
    d2P) -> d2c/dx2``, with ``c(x, p)`` the cost at mask value ``p`` and ``P(x)``'s
    gradient ``dP`` (d, 1) and Hessian ``d2P`` (d, d) given (:func:`mask_callback`): the
    chain rule of :func:`knot_cost_derivatives`, with the mask evaluated once per point
    outside the knots' expressions. Their structure holds no mask, so every trial's
    policies with as many factors share them (and a compiled library of them,
    :mod:`planners.compiled`). Densities with a smooth mask only.
    """
    x, th, p, dP, d2P, c = _given_mask_parts(density, eps)
    g_z = ca.gradient(c, ca.vertcat(x, p))
    d = x.shape[0]
    return (
        ca.Function("knot_cost_given_mask", [x, th, p], [c]),
        ca.Function("knot_gradient_given_mask", [x, th, p, dP], [c, g_z[:d] + g_z[d] * dP]),
        ca.Function(
            "knot_hessian_given_mask",
            [x, th, p, dP, d2P],
            [_given_mask_chain_rule(x, p, dP, d2P, c)[1]],
        ),
    )


def knot_cost_given_mask(density: KnotDensity, eps: float) -> ca.Function:
    """``(x, theta, p) -> c`` of :func:`knot_functions_given_mask` alone (no derivative built)."""
    x, th, p, _, _, c = _given_mask_parts(density, eps)
    return ca.Function("knot_cost_given_mask", [x, th, p], [c])


def knot_curvature_given_mask(density: KnotDensity, eps: float) -> ca.Function:
    """``(x, theta, p, dP, d2P) -> (dc/dx, d2c/dx2)`` of :func:`knot_functions_given_mask`, both by the chain rule.

    For the Franka's knot, which needs both at once.
    """
    x, th, p, dP, d2P, c = _given_mask_parts(density, eps)
    return ca.Function(
        "knot_curvature_given_mask",
        [x, th, p, dP, d2P],
        list(_given_mask_chain_rule(x, p, dP, d2P, c)),
    )
