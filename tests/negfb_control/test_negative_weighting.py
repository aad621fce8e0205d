"""Negative weighting: the weighted EM against closed forms, the weight rule, PSD covariances,
and a refit that moves off a failure."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from negfb_control.data import Trajectory
from negfb_control.gmm import fit_weighted_gmm
from negfb_control.persist import load_policy, save_policy
from negfb_control.policies import PolicyConfig, SettingError, build_policy
from tests.conftest import ambiguous_demos

SMALL = PolicyConfig(n_steps=30, n_cells=24, n_components=4)


def _blob(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    return rng.multivariate_normal(
        [0.5, 1.0, -2.0], [[0.1, 0.02, 0.0], [0.02, 1.0, 0.3], [0.0, 0.3, 0.5]], n
    )


def test_one_component_with_zero_failure_weight_is_the_sample_mean_and_covariance(rng):
    z = _blob(rng)
    failures = rng.normal(size=(50, 3))
    fit = fit_weighted_gmm(
        np.vstack([z, failures]), np.r_[np.ones(len(z)), np.zeros(50)], 1, reg_covar=1e-8
    )
    assert_allclose(fit.means[0], z.mean(axis=0), atol=1e-12)
    assert_allclose(fit.covariances[0], np.cov(z.T, bias=True), atol=1e-10)


def test_one_component_refit_moves_its_mean_away_from_a_failure_in_closed_form(rng):
    # K = 1: m = (sum_+ z - a sum_- z) / (P - a n_f), the weighted mean; the failure sits off the mean at f
    z = _blob(rng)
    f = z.mean(axis=0) + np.array([0.0, 0.5, 0.2])
    failures = f + rng.normal(0, 0.01, size=(40, 3))
    a = 2.0  # total |weight| 80 of 400: below the per-component cap
    fit = fit_weighted_gmm(
        np.vstack([z, failures]), np.r_[np.ones(len(z)), -a * np.ones(40)], 1, reg_covar=1e-8
    )
    expected = (z.sum(axis=0) - a * failures.sum(axis=0)) / (len(z) - a * 40)
    assert_allclose(fit.means[0], expected, atol=1e-10)
    assert np.linalg.norm(fit.means[0] - f) > np.linalg.norm(z.mean(axis=0) - f)


def test_per_component_cap_keeps_the_count_positive_and_covariances_definite(rng):
    # failures far heavier than the demonstrations: the negative count is capped at 0.9 of the positive
    z = _blob(rng)
    failures = rng.normal(size=(400, 3))
    for k in (1, 3):
        fit = fit_weighted_gmm(
            np.vstack([z, failures]), np.r_[np.ones(len(z)), -5.0 * np.ones(400)], k
        )
        assert np.all(np.isfinite(fit.means)) and np.all(fit.weights > 0)
        assert np.all(np.linalg.eigvalsh(fit.covariances) > 0)
    with pytest.raises(ValueError, match="max_negative_fraction"):
        fit_weighted_gmm(z, np.ones(len(z)), 1, max_negative_fraction=1.0)


def _mid_failure(n: int = 60) -> Trajectory:
    t = np.linspace(0, 1, n)
    return Trajectory(
        t, np.column_stack([10 * t, np.zeros(n)])
    )  # along the mean of the two behaviours


def test_failures_never_outweigh_the_demonstrations(rng):
    demos = ambiguous_demos(rng, 1)
    config = PolicyConfig(
        n_steps=30, n_cells=24, n_components=4, selection="none", nw_weight=1.0, nw_cap=0.4
    )
    policy = build_policy("nw", demos, config, 0)
    n_pos = len(demos.stacked())
    for i in range(6):
        policy.add_failure(_mid_failure())
        w = policy.sample_weights()
        n_neg = 60 * (i + 1)
        assert_allclose(w[w > 0], 1.0)
        assert_allclose(
            -w[w < 0], min(1.0, 0.4 * n_pos / n_neg)
        )  # the rule, all failure samples alike
        assert -w[w < 0].sum() <= 0.4 * n_pos + 1e-9
    assert np.all(np.linalg.eigvalsh(policy.current.gmm.covariances) > 0)


def test_moment_refit_lowers_the_density_on_the_failure_overall(rng):
    demos = ambiguous_demos(rng, 2)
    policy = build_policy(
        "nw", demos, PolicyConfig(n_steps=30, n_cells=24, n_components=4, selection="none"), 0
    )
    before = policy.density_grid().copy()
    policy.add_failure(_mid_failure())
    cells = policy.grid.flat_indices(_mid_failure().resampled(30).x)
    rows = np.arange(30)
    assert policy.density_grid()[rows, cells].sum() < 0.9 * before[rows, cells].sum()


def test_nw_state_round_trips_with_its_weight_rule(tmp_path, rng):
    demos = ambiguous_demos(rng, 1)
    policy = build_policy(
        "nw", demos, PolicyConfig(n_steps=30, n_cells=24, n_components=4, nw_cap=0.3), 0
    )
    policy.add_failure(_mid_failure())
    policy.add_failure(_mid_failure(40))
    save_policy(policy, tmp_path / "s.npz")
    back, _ = load_policy(tmp_path / "s.npz")
    assert_allclose(back.sample_weights(), policy.sample_weights())
    assert_allclose(back.density_grid(), policy.density_grid())


@pytest.mark.parametrize("cap", [0.0, 1.0, -0.1])
def test_nw_cap_out_of_range_is_refused(cap):
    with pytest.raises(SettingError, match="nw_cap"):
        PolicyConfig(nw_cap=cap)
