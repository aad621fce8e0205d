"""GMM densities: against scipy, normalisation, NaN-safety, and the weighted EM."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose
from scipy.stats import multivariate_normal

from negfb_control.gmm import GMM, fit_gmm, fit_weighted_gmm, gaussian_log_pdf


def test_gaussian_log_pdf_matches_scipy(rng):
    z = rng.normal(size=(500, 3)) * 3
    a = rng.normal(size=(3, 3))
    cov = a @ a.T + 0.1 * np.eye(3)
    mean = rng.normal(size=3)
    assert_allclose(
        gaussian_log_pdf(z, mean, cov),
        multivariate_normal(mean, cov).logpdf(z),
        rtol=1e-10,
        atol=1e-9,
    )


def test_log_pdf_is_finite_far_away_and_for_singular_covariances():
    gmm = GMM(
        np.array([0.5, 0.5]),
        np.array([[0.0, 0.0], [1.0, 1.0]]),
        np.array([np.eye(2) * 1e-3, np.array([[1.0, 1.0], [1.0, 1.0]])]),
    )  # second is singular
    values = gmm.log_pdf(np.array([[1e6, -1e6], [0.0, 0.0], [2.0, 2.0]]))
    assert np.all(np.isfinite(values))


def test_gmm_density_integrates_to_one(rng):
    z = np.vstack([rng.normal([0, 0], 0.3, (200, 2)), rng.normal([2, 1], 0.5, (200, 2))])
    gmm = fit_gmm(z, 3, random_state=0)
    xs = np.linspace(-3, 5, 401)
    mesh = np.stack(np.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)
    mass = gmm.pdf(mesh).sum() * (xs[1] - xs[0]) ** 2
    assert abs(mass - 1.0) < 1e-3  # Riemann sum on a fine grid


def test_weighted_em_with_unit_weights_fits_as_well_as_sklearn(rng):
    z = np.vstack([rng.normal([0, 0], 0.3, (300, 2)), rng.normal([3, 1], 0.5, (300, 2))])
    reference = fit_gmm(z, 2, random_state=0)
    ours = fit_weighted_gmm(z, np.ones(len(z)), 2, random_state=0)
    assert abs(ours.log_pdf(z).mean() - reference.log_pdf(z).mean()) < 1e-2


def test_negative_weights_lower_the_density_at_the_negatives(rng):
    z = rng.normal([0, 0], 1.0, (400, 2))
    negatives = rng.normal([0.0, 0.0], 0.2, (100, 2))
    plain = fit_weighted_gmm(z, np.ones(len(z)), 3, random_state=0)
    signed = fit_weighted_gmm(
        np.vstack([z, negatives]),
        np.r_[np.ones(len(z)), -np.ones(len(negatives))],
        3,
        random_state=0,
    )
    assert signed.log_pdf(negatives).mean() < plain.log_pdf(negatives).mean()
    assert np.all(np.linalg.eigvalsh(signed.covariances) > 0)
