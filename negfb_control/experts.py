"""The experts of the product: the positive expert p+(x | t) and the avoidance experts.

- ``PositiveExpert``: a GMM over (t, x) fitted by EM to all positive demonstrations,
  read out by GMR (``moment`` or ``mixture``, see ``negfb_control.gmr``).
- ``AvoidanceExpert``: a small GMM pi_alpha over (t, x) fitted to the selected part of
  ONE failed trajectory. Its factor is

      f(t, x) = 1 - beta * mu(x) * pi_alpha(t, x) / max pi_alpha,

  clipped to [0, 1].
- ``TLFSDPush``: TLFSD's failure model and its push, bounded below the pull
  (``negfb_control.policies.tlfsd``); plain data, read by the policy and by its view.

The reach of an avoidance expert. A single trajectory is a thin curve, so its fitted
covariances are nearly singular across the path: on their own they would move the next
path by the curve's own noise. Each component j (mean phase t_j) is widened across the
path by the positive expert's own spread at that phase,

    S_j,xx  <-  S_j,xx + rho^2 Sigma+(t_j) + w^2 diag(s_x)^2,        S_j,tt  <-  S_j,tt + (tau s_t)^2,

where Sigma+(t) is the covariance of the conditional mixture p+(x | t) (the moment
covariance: the spread of the demonstrations at phase t, between their behaviours and
within them), s_x and s_t the demonstrations' overall spread per axis and of their
phases, and tau = ``TIME_WIDTH``. The first term reaches across the path as far as the
demonstrations disagree at that moment; the second, w of the task's overall size per
axis, reaches along the path too, where the demonstrations' timing varies. So
the conditional covariance of the expert at t_j is at least rho^2 Sigma+(t_j): its reach
is ``rho`` standard deviations of what the demonstrations do at that moment. It uses only
what the paper's learner has (the demonstrations and the failed trajectory), is wide where
the demonstrations disagree and narrow where they agree (at the start and the goal, where
they all meet), follows their shape (a full covariance, not one width per axis), and is
scale-free: multiplying the scene and the demonstrations by any unit factor multiplies
Sigma+ by its square and leaves every factor value unchanged.

Why that reach lets one failure be enough where the averaged path is the only way to fail:
under the moment readout p+(x | t) = N(m(t), Sigma+(t)), the failed path lies near m(t),
and p+ * f is then, in the Mahalanobis radius r of Sigma+, proportional to
exp(-r^2 / 2) (1 - beta exp(-r^2 / (2 rho^2))), whose maximum with beta = 1 lies at
r*^2 = 2 rho^2 log(1 + 1 / rho^2), which grows with rho from 0 towards 2. Where the
demonstrated behaviours lie depends on how many directions across the path they can
disagree in. Across a planar path there is one (this side or that), and behaviours on
either side lie about one standard deviation from the mean: rho = 0.6 puts r* at 0.98.
Around a 3-D path there are two, and behaviours spread around the obstacle lie about
sqrt(2) standard deviations out (the mean r^2 of points in a plane is 2), a radius one
failure reaches only as rho grows without bound; each failure then moves the plan short of
the behaviours, onto the obstacle's edge, and kills that side, so the plans go round the
obstacle one near miss at a time. rho = 1.8 puts r* at 1.32, and a wider factor also covers
more of the ring per failure. :func:`negfb_control.settings.default_reach` is therefore 0.6 in 2-D and 1.8 in 3-D
(chosen on the tuning family: in 3-D, success at c3 85 % with 0.6 and 100 % with 1.8, 60
trials; in 2-D no change within the intervals; docs/tuning.md).

The widened components are then weighted so that they all peak at the same height
(w_j proportional to sqrt(det S_j)): the failure says the whole selected part is wrong,
and without this the components where the demonstrations disagree, which the widening
makes widest, would peak lowest, so the factor would be weakest exactly where the
averaged path fails.

EM is initialised by cutting the segment into ``K`` consecutive pieces in time (a
trajectory is ordered), so the fit is deterministic and takes about a millisecond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet, Trajectory
from negfb_control.gmm import GMM, fit_gmm, fit_weighted_gmm, logsumexp, paired_gaussian_log_pdf
from negfb_control.gmr import (
    READOUTS,
    ConditionalMixture,
    condition_on_time,
    time_component_log_pdf,
)
from negfb_control.settings import default_reach

__all__ = [
    "PositiveExpert",
    "AvoidanceExpert",
    "fit_positive_expert",
    "fit_avoidance_expert",
    "TIME_WIDTH",
    "factors_to_arrays",
    "factors_from_arrays",
    "time_marginal_log_pdf",
    "TLFSDPush",
]


def time_marginal_log_pdf(gmm: GMM, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """The log density log p(t) of a GMM over (t, x), marginalised over x: shape (n_t,)."""
    return logsumexp(time_component_log_pdf(gmm, t), axis=1)


@dataclass(frozen=True)
class PositiveExpert:
    """p+(x | t): the GMM over (t, x), its readout, and the data's spread ``scale`` (D,)."""

    gmm: GMM
    readout: str
    scale: NDArray[np.float64]

    def conditional(self, t: NDArray[np.float64]) -> ConditionalMixture:
        """p+(x | t) at phases ``t`` (n_t,) in the expert's readout.

        Parameters
        ----------
        t : ndarray, shape (n_t,)
            Phases in [0, 1].

        Returns
        -------
        ConditionalMixture
            The whole conditional mixture (``mixture`` readout), or its moment Gaussian as
            one component (``moment`` readout).
        """
        cm = condition_on_time(self.gmm, t)
        return cm.as_moment() if self.readout == "moment" else cm

    def log_density(
        self, t: NDArray[np.float64], points: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The log density log p+(x | t) for every phase and point: shape (n_t, n_pts)."""
        return self.conditional(t).log_pdf(points)

    def spread(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Sigma+(t): the covariance of the conditional mixture p(x | t), shape (n_t, d, d).

        It is the same whatever the readout: the demonstrations' spread at each phase.
        """
        return condition_on_time(self.gmm, np.atleast_1d(t)).moment()[1]

    def nbytes(self) -> int:
        """Stored bytes: those of the GMM's parameters."""
        return self.gmm.nbytes()


def fit_positive_expert(
    demos: DemoSet,
    n_components: int,
    readout: str,
    random_state: int | np.random.Generator | None,
    max_iter: int = 200,
    reg_covar: float = 1e-4,
) -> PositiveExpert:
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
    # a flat axis (every demonstration at one height) takes the largest spatial spread, not
    # an absolute unit: the policy's units stay the scene's own, whatever their scale
    flat_unit = max(float(scale[1:].max()), np.finfo(float).tiny)
    return PositiveExpert(gmm, readout, np.where(scale > 1e-12 * flat_unit, scale, flat_unit))


@dataclass(frozen=True)
class AvoidanceExpert:
    """pi_alpha over (t, x) with its peak value and strength ``beta`` in (0, 1]."""

    gmm: GMM
    peak: float
    beta: float

    def log_pdf(self, t: NDArray[np.float64], points: NDArray[np.float64]) -> NDArray[np.float64]:
        """The log density log pi_alpha(t_i, x_j) for every phase and point: shape (n_t, n_pts)."""
        return time_marginal_log_pdf(self.gmm, t)[:, None] + condition_on_time(self.gmm, t).log_pdf(
            points
        )

    def factor(
        self, t: NDArray[np.float64], points: NDArray[np.float64], mu: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """f(t_i, x_j) = clip(1 - beta mu(x_j) pi_alpha / peak, 0, 1): shape (n_t, n_pts)."""
        ratio = np.exp(self.log_pdf(t, points) - np.log(self.peak))
        return np.clip(self.raw_factor(ratio, mu[None, :]), 0.0, 1.0)

    def raw_factor(
        self, ratio: NDArray[np.float64], mu: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """``1 - beta mu ratio`` for ``ratio = pi_alpha / peak``: the factor before its clip to [0, 1].

        Where it is below 0 the factor is 0 and flat (no gradient).
        """
        return 1.0 - self.beta * mu * ratio

    def paired_log_terms(
        self, t: NDArray[np.float64], x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """log(w_k N((t_n, x_n) | m_k, S_k) / peak) for paired points, and their gradients' parts.

        Parameters
        ----------
        t : ndarray, shape (n,)
            Phases, one per point.
        x : ndarray, shape (n, d)
            Positions.

        Returns
        -------
        terms : ndarray, shape (n, K)
            Their log-sum-exp is log(pi_alpha(t_n, x_n) / peak).
        solved : ndarray, shape (n, K, d)
            The x part of ``S_k^-1 (z_n - m_k)``: the gradient of each term is minus it.
        """
        z = np.column_stack([t, x])
        comp, solved = paired_gaussian_log_pdf(
            z,
            np.broadcast_to(self.gmm.means, (len(z), *self.gmm.means.shape)),
            self.gmm.covariances,
        )
        return np.log(self.gmm.weights) + comp - np.log(self.peak), solved[:, :, 1:]

    def nbytes(self) -> int:
        """Stored bytes: the GMM's parameters, the peak and beta (two float64)."""
        return self.gmm.nbytes() + 16  # peak and beta


#: tau: the avoidance expert's width in phase, in units of the demonstrations' phase spread s_t.
TIME_WIDTH = 0.25


#: The EM floor (standardised units) that keeps a thin curve's components invertible.
_EM_FLOOR = 1e-4


def fit_avoidance_expert(
    segment: Trajectory,
    positive: PositiveExpert,
    n_components: int = 3,
    reach: float | None = None,
    beta: float = 1.0,
    max_iter: int = 30,
    floor: float = 0.25,
) -> AvoidanceExpert | None:
    """Learn pi_alpha from one selected failed segment (see the module docstring).

    Parameters
    ----------
    segment
        The selected part of the failed trajectory (phases and positions).
    positive
        The positive expert: its spread per phase sets the reach, its ``scale`` the units.
    n_components
        K, the components along the segment (fewer if it is short).
    reach
        rho: the expert's reach across the path, in standard deviations of p+(x | t)
        (``None``: ``negfb_control.settings.default_reach`` of the segment's dimension).
    floor
        w: its reach along every axis, in the demonstrations' overall standard deviations.
    beta
        The factor's strength in (0, 1].
    max_iter
        EM iterations.

    Returns
    -------
    AvoidanceExpert or None
        ``None`` if fewer than 2 samples remain.
    """
    if not 0.0 < beta <= 1.0:
        raise ValueError(f"beta must be in (0, 1], got {beta}")
    z = np.column_stack([segment.t, segment.x])
    if reach is None:
        reach = default_reach(z.shape[1] - 1)
    if not reach > 0.0:
        raise ValueError(f"reach must be positive, got {reach}")
    if len(z) < 2:
        return None
    scale = positive.scale
    k = max(1, min(n_components, len(z) // 2))
    pieces = np.array_split(np.arange(len(z)), k)
    em_floor = np.diag(_EM_FLOOR * scale**2)
    init = GMM(
        np.array([len(p) for p in pieces], float) / len(z),
        np.array([z[p].mean(axis=0) for p in pieces]),
        np.array(
            [np.cov(z[p].T, bias=True).reshape(z.shape[1], z.shape[1]) + em_floor for p in pieces]
        ),
    )
    fitted = fit_weighted_gmm(
        z, np.ones(len(z)), k, init=init, max_iter=max_iter, reg_covar=_EM_FLOOR, scale=scale
    )
    covariances = fitted.covariances.copy()
    covariances[:, 0, 0] += (TIME_WIDTH * scale[0]) ** 2
    covariances[:, 1:, 1:] += reach**2 * positive.spread(fitted.means[:, 0]) + np.diag(
        (floor * scale[1:]) ** 2
    )
    # equal heights along the path: a failure says the whole selected part is wrong, not
    # that it is more wrong where the demonstrations agree (narrow components peak higher)
    heights = np.sqrt(np.linalg.det(covariances))
    gmm = GMM(heights / heights.sum(), fitted.means, covariances)
    candidates = np.vstack([z, gmm.means])
    peak = float(np.exp(gmm.log_pdf(candidates).max()))
    return AvoidanceExpert(gmm, peak, float(beta))


def factors_to_arrays(
    factors: list[AvoidanceExpert] | tuple[AvoidanceExpert, ...],
) -> dict[str, NDArray]:
    """Plain arrays of avoidance experts: each one's GMM, peak and beta (``avoid{i}_*``)."""
    arrays: dict[str, NDArray] = {}
    for i, expert in enumerate(factors):
        arrays.update(expert.gmm.to_arrays(f"avoid{i}_"))
        arrays[f"avoid{i}_peak_beta"] = np.array([expert.peak, expert.beta])
    return arrays


def factors_from_arrays(arrays: dict[str, NDArray], n_factors: int) -> list[AvoidanceExpert]:
    """The ``n_factors`` avoidance experts that :func:`factors_to_arrays` wrote."""
    factors = []
    for i in range(n_factors):
        peak, beta = np.asarray(arrays[f"avoid{i}_peak_beta"], float)
        factors.append(
            AvoidanceExpert(GMM.from_arrays(arrays, f"avoid{i}_"), float(peak), float(beta))
        )
    return factors


@dataclass(frozen=True)
class TLFSDPush:
    """TLFSD's push from its failure model, bounded below the pull (``negfb_control.policies.tlfsd``).

    ``gmm`` is the failure model over (t, x) (``None``: no failure yet), ``push`` lambda,
    ``bound`` rho < 1, and ``reference`` the phases (n_steps,) over which the weight's
    largest success-failure distance is taken (the policy's). Plain data: the policy's
    grid and an optimiser's closed form read the same :meth:`terms`.
    """

    gmm: GMM | None
    push: float
    bound: float
    reference: NDArray[np.float64]

    def terms(
        self, pull: PositiveExpert, t: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The failure model's GMR mean m_f (n_t, d) and its weighted precision A_n S_f^-1 (n_t, d, d).

        ``A_n = lambda w_n c_n``, with ``w_n = |m_s(t_n) - m_f(t_n)| / max |m_s - m_f|``
        over :attr:`reference` and ``c_n = min(1, rho / (lambda w_n max_k eig_max(S_k
        S_f^-1)))`` over the components k of ``pull`` at t_n, so that ``A_n S_f^-1 <= rho
        S_k^-1``. Zero precision where there is no failure yet or ``push`` is 0.
        """
        t = np.atleast_1d(np.asarray(t, float))
        d = pull.gmm.n_features - 1
        if self.gmm is None or self.push == 0:
            return np.zeros((len(t), d)), np.zeros((len(t), d, d))
        m_f, s_f = condition_on_time(self.gmm, t).moment()
        p_f = np.linalg.inv(
            s_f + 1e-12 * np.eye(d) * np.trace(s_f, axis1=1, axis2=2)[:, None, None]
        )
        m_s = condition_on_time(pull.gmm, t).moment()[0]
        ref_s, ref_f = (
            condition_on_time(pull.gmm, self.reference).moment()[0],
            condition_on_time(self.gmm, self.reference).moment()[0],
        )
        top = float(np.max(np.linalg.norm(ref_s - ref_f, axis=1)))
        w = np.linalg.norm(m_s - m_f, axis=1) / top if top > 0 else np.zeros(len(t))
        a = self.push * np.minimum(w, 1.0)
        comps = pull.conditional(t).covariances  # (n_t, K, d, d)
        # eig_max(S_k S_f^-1) = eig_max of the symmetric S_f^-1/2 S_k S_f^-1/2
        chol = np.linalg.cholesky(p_f)  # p_f = L L^T
        sym = np.einsum("tji,tkjl,tlm->tkim", chol, comps, chol)
        top_eig = np.linalg.eigvalsh(sym)[..., -1].max(axis=1)  # (n_t,)
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(a * top_eig > 0, np.minimum(1.0, self.bound / (a * top_eig)), 0.0)
        return m_f, (a * c)[:, None, None] * p_f

    def to_arrays(self, prefix: str) -> dict[str, NDArray]:
        """Plain arrays of the push (``{prefix}lambda_rho``, ``{prefix}reference``, the GMM's)."""
        arrays: dict[str, NDArray] = {
            f"{prefix}lambda_rho": np.array([self.push, self.bound]),
            f"{prefix}reference": self.reference,
        }
        if self.gmm is not None:
            arrays.update(self.gmm.to_arrays(prefix))
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray], prefix: str) -> TLFSDPush:
        """The push that :meth:`to_arrays` wrote under ``prefix``."""
        push, bound = np.asarray(arrays[f"{prefix}lambda_rho"], float)
        gmm = GMM.from_arrays(arrays, prefix) if f"{prefix}weights" in arrays else None
        return cls(gmm, float(push), float(bound), np.asarray(arrays[f"{prefix}reference"], float))
