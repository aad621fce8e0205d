"""GMR against the independent `gmr` package and against the closed-form conditional Gaussian."""

from __future__ import annotations

import numpy as np
from gmr import GMM as ReferenceGMM
from numpy.testing import assert_allclose

from negfb_control.gmm import GMM, fit_gmm
from negfb_control.gmr import condition_on_time

AGREE = 1e-6  # the required agreement with the gmr package


def _fitted(rng: np.random.Generator) -> GMM:
    t = np.linspace(0, 1, 150)
    z = np.vstack(
        [
            np.column_stack(
                [
                    t,
                    np.sin(3 * t) + rng.normal(0, 0.1, t.size),
                    np.cos(2 * t) + rng.normal(0, 0.1, t.size),
                    t**2,
                ]
            )
            for _ in range(6)
        ]
    )
    return fit_gmm(z, 5, random_state=0)


def test_conditional_mixture_matches_gmr_package(rng):
    gmm = _fitted(rng)
    ref = ReferenceGMM(
        n_components=gmm.n_components,
        priors=gmm.weights,
        means=gmm.means,
        covariances=gmm.covariances,
    )
    t = np.array([0.0, 0.13, 0.5, 0.77, 1.0])
    ours = condition_on_time(gmm, t)
    for i, ti in enumerate(t):
        theirs = ref.condition([0], np.array([ti]))
        assert_allclose(ours.weights[i], theirs.priors, atol=AGREE)
        assert_allclose(ours.means[i], theirs.means, atol=AGREE)
        assert_allclose(ours.covariances[i], theirs.covariances, atol=AGREE)


def test_moment_readout_matches_gmr_predict(rng):
    gmm = _fitted(rng)
    ref = ReferenceGMM(
        n_components=gmm.n_components,
        priors=gmm.weights,
        means=gmm.means,
        covariances=gmm.covariances,
    )
    t = np.linspace(0, 1, 200)
    mean, _ = condition_on_time(gmm, t).moment()
    assert_allclose(mean, ref.predict([0], t[:, None]), atol=AGREE)


def test_moment_covariance_matches_sampled_mixture(rng):
    """The moment covariance is the covariance of the conditional mixture (sampled check)."""
    gmm = _fitted(rng)
    cm = condition_on_time(gmm, np.array([0.4]))
    _, cov = cm.moment()
    ks = rng.choice(gmm.n_components, 200_000, p=cm.weights[0])
    samples = np.array(
        [
            rng.multivariate_normal(cm.means[0, k], cm.covariances[0, k])
            for k in range(gmm.n_components)
        ]
    )
    draws = cm.means[0][ks] + np.einsum(
        "nij,nj->ni", np.linalg.cholesky(cm.covariances[0][ks]), rng.normal(size=(len(ks), 3))
    )
    del samples
    assert_allclose(np.cov(draws.T), cov[0], atol=5e-3)  # Monte Carlo error of 2e5 draws


def test_single_component_is_the_closed_form_conditional_gaussian():
    mean = np.array([0.5, 1.0, -2.0])
    a = np.array([[0.2, 0.1, 0.0], [0.1, 1.0, 0.3], [0.0, 0.3, 0.5]])
    cov = a @ a.T + 0.05 * np.eye(3)
    gmm = GMM(np.array([1.0]), mean[None], cov[None])
    t = 0.8
    expected_mean = mean[1:] + cov[1:, 0] / cov[0, 0] * (t - mean[0])
    expected_cov = cov[1:, 1:] - np.outer(cov[1:, 0], cov[0, 1:]) / cov[0, 0]
    cm = condition_on_time(gmm, np.array([t]))
    assert_allclose(cm.means[0, 0], expected_mean, rtol=1e-12)
    assert_allclose(cm.covariances[0, 0], expected_cov, rtol=1e-12)
