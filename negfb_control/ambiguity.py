"""Predicting the ambiguity failure before anything runs.

Where the demonstrations split into several behaviours, the conditional density p+(x | t)
of the positive GMM is multimodal, and the GMR mean (the moment readout) runs between the
modes, through space no demonstration visited: on an obstacle task, that is where the
averaged motion collides. ``ambiguity_profile`` measures, at every phase,

    valley(t) = p(mean(t) | t) / max_k p(m_k(t) | t)

the conditional mixture's density at its own mean relative to its density at the best
component mean (1 for a unimodal density whose mean is its mode; near 0 when the mean lies
in a valley between modes), and ``flag_segments`` returns the phase intervals where it
stays below ``threshold`` while at least two components carry weight and their means lie
farther apart than ``min_separation`` (in scene units; near a shared start or goal the
behaviours differ by less than a sensor's noise, which is no ambiguity worth a warning).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from negfb_control.gmm import GMM
from negfb_control.gmr import condition_on_time

__all__ = ["AmbiguityProfile", "ambiguity_profile", "flag_segments"]


@dataclass(frozen=True)
class AmbiguityProfile:
    """The conditional density p+(x | t) summarised per phase, to find where its mean misleads.

    Per phase ``t`` (n_t,): the conditional ``mean`` (n_t, d) and ``covariance``
    (n_t, d, d), the ``valley`` ratio (n_t,), the number of active modes ``n_modes``
    (n_t,), and the largest distance between the active components' means,
    ``separation`` (n_t,), in scene units.
    """

    t: NDArray[np.float64]
    mean: NDArray[np.float64]
    covariance: NDArray[np.float64]
    valley: NDArray[np.float64]
    n_modes: NDArray[np.int_]
    separation: NDArray[np.float64]


def ambiguity_profile(
    gmm: GMM, t: NDArray[np.float64], min_weight: float = 0.1
) -> AmbiguityProfile:
    """The valley ratio, active modes and their separation of p+(x | t) at every phase ``t``.

    See the module docstring for the valley ratio. A component is active at a phase when
    its conditional weight h_k(t) is at least ``min_weight``.

    Parameters
    ----------
    gmm : GMM
        The positive GMM over (t, x), D = 1 + d.
    t : ndarray, shape (n_t,)
        Phases in [0, 1].
    min_weight : float
        Smallest conditional weight of an active component.

    Returns
    -------
    AmbiguityProfile
        Mean (n_t, d), covariance (n_t, d, d), valley ratio in [0, 1], number of active
        components and the largest distance between their means (0 with fewer than two).
    """
    cm = condition_on_time(gmm, t)
    mean, cov = cm.moment()
    valley = np.empty(len(t))
    for i in range(len(t)):
        single = type(cm)(cm.weights[i : i + 1], cm.means[i : i + 1], cm.covariances[i : i + 1])
        at_mean = single.log_pdf(mean[i][None])[0, 0]
        at_modes = single.log_pdf(cm.means[i])[0].max()
        valley[i] = float(np.exp(min(at_mean - at_modes, 0.0)))
    active = cm.weights >= min_weight
    separation = np.zeros(len(t))
    for i in range(len(t)):
        m = cm.means[i][active[i]]
        if len(m) > 1:
            separation[i] = float(np.max(np.linalg.norm(m[:, None] - m[None], axis=-1)))
    return AmbiguityProfile(np.asarray(t), mean, cov, valley, active.sum(axis=1), separation)


def flag_segments(
    profile: AmbiguityProfile,
    threshold: float = 0.25,
    min_separation: float = 0.0,
    min_length: int = 3,
) -> list[tuple[int, int]]:
    """Index ranges [start, stop) of at least ``min_length`` phases where the mean is between modes.

    A phase is flagged when its valley ratio is below ``threshold``, at least two
    components are active and their means lie farther apart than ``min_separation``
    (scene units).
    """
    bad = (
        (profile.valley < threshold)
        & (profile.n_modes >= 2)
        & (profile.separation > min_separation)
    )
    segments, start = [], None
    for i, b in enumerate(np.append(bad, False)):
        if b and start is None:
            start = i
        elif not b and start is not None:
            if i - start >= min_length:
                segments.append((start, i))
            start = None
    return segments
