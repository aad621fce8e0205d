"""TLFSD: its cost against finite differences and its own stages, the bound that keeps it
convex, a path pushed off a failure, and a state that round-trips."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from negfb_control.data import Trajectory
from negfb_control.gmr import condition_on_time
from negfb_control.persist import load_policy, save_policy
from negfb_control.policies import PolicyConfig, build_policy
from tests.conftest import ambiguous_demos

SMALL = PolicyConfig(n_steps=30, n_cells=24, n_components=4)


def _offset_failure(rng: np.random.Generator, offset: float, n: int = 60) -> Trajectory:
    t = np.linspace(0, 1, n)
    y = offset * np.sin(np.pi * t) + rng.normal(0, 0.05, n)
    return Trajectory(t, np.column_stack([10 * t, y]))


@pytest.fixture
def policy(rng):
    p = build_policy("tlfsd", ambiguous_demos(rng, 2), SMALL, 0)
    p.add_failure(_offset_failure(rng, 0.5))
    p.add_failure(_offset_failure(rng, 0.3))
    return p


@pytest.mark.parametrize("readout", ["moment", "mixture"])
def test_path_cost_gradient_matches_finite_differences(rng, readout):
    policy = build_policy(
        "tlfsd",
        ambiguous_demos(rng, 2),
        PolicyConfig(n_steps=30, n_cells=24, n_components=4, readout=readout),
        0,
    )
    policy.add_failure(_offset_failure(rng, 0.5))
    t = np.linspace(0, 1, 12)
    x = np.column_stack([10 * t, 0.7 * np.sin(np.pi * t)]) + rng.normal(0, 0.2, (12, 2))
    cost, grad = policy.path_cost(t, x, elastic=0.3)
    h = 1e-6
    numeric = np.zeros_like(x)
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            e = np.zeros_like(x)
            e[i, j] = h
            numeric[i, j] = (
                policy.path_cost(t, x + e, 0.3)[0] - policy.path_cost(t, x - e, 0.3)[0]
            ) / (2 * h)
    assert np.isfinite(cost)
    assert_allclose(grad, numeric, rtol=1e-5, atol=1e-5 * np.abs(numeric).max())


def test_path_cost_is_its_stages_plus_the_elastic_term(policy):
    t = np.linspace(0, 1, 9)
    x = np.column_stack([10 * t, np.cos(3 * t)])
    stages = np.array([policy.stage_cost(t[[n]], x[[n]])[0, 0] for n in range(9)])
    cost, _ = policy.path_cost(t, x, elastic=2.0)
    assert_allclose(cost, stages.sum() + 1.0 * np.sum(np.diff(x, axis=0) ** 2), rtol=1e-10)


def test_push_never_outweighs_the_pull(policy):
    # the bound: A_n S_f^-1 <= rho S_s^-1 at every phase, so the moment readout's cost is convex
    t = policy.times
    _, a_p = policy.push_terms(t)
    s_s = condition_on_time(policy.positive.gmm, t).moment()[1]
    p_s = np.linalg.inv(s_s)
    assert np.all(
        np.linalg.eigvalsh(policy.config.tlfsd_bound * p_s - a_p) > -1e-9 * np.abs(p_s).max()
    )
    assert np.any(np.abs(a_p) > 0)


def test_minimiser_moves_away_from_the_failure_model():
    # one behaviour (no ambiguity) and failures on one side of it: the per-phase minimiser of the
    # moment readout's quadratic cost sits on the far side of the success mean
    rng = np.random.default_rng(3)
    t = np.linspace(0, 1, 80)
    demos = ambiguous_demos(rng, 3)
    over = type(demos)(tuple(d for d in demos.demos if d.label == "over"))
    policy = build_policy(
        "tlfsd", over, PolicyConfig(n_steps=40, n_cells=48, n_components=4, tlfsd_push=1.0), 0
    )
    before = policy.density_grid().copy()
    for _ in range(2):
        policy.add_failure(
            Trajectory(
                t, np.column_stack([10 * t, 1.0 * np.sin(np.pi * t) + rng.normal(0, 0.1, 80)])
            )
        )
    after = policy.density_grid()
    y = policy.grid.centres[:, 1]
    mid = slice(12, 28)
    mean_before, mean_after = (before @ y)[mid], (after @ y)[mid]
    m_s = condition_on_time(policy.positive.gmm, policy.times).moment()[0][mid, 1]
    assert np.all(mean_after > mean_before + 0.05)  # pushed up, away from the failures below
    assert np.all(mean_after > m_s)


def test_without_failures_or_push_it_is_the_positive_expert(rng):
    demos = ambiguous_demos(rng, 2)
    policy = build_policy("tlfsd", demos, SMALL, 0)
    assert_allclose(
        policy.density_grid(), build_policy("none", demos, SMALL, 0).density_grid(), atol=1e-12
    )
    pushless = build_policy(
        "tlfsd", demos, PolicyConfig(n_steps=30, n_cells=24, n_components=4, tlfsd_push=0.0), 0
    )
    pushless.add_failure(_offset_failure(rng, 0.5))
    assert_allclose(pushless.density_grid(), policy.density_grid(), atol=1e-12)


def test_state_round_trips(policy, tmp_path):
    save_policy(policy, tmp_path / "tlfsd.npz")
    back, _ = load_policy(tmp_path / "tlfsd.npz")
    assert back.method == "tlfsd" and back.version == policy.version
    assert_allclose(back.failure_samples, policy.failure_samples)
    assert_allclose(back.density_grid(), policy.density_grid(), rtol=1e-12)
    back.add_failure(Trajectory(np.linspace(0, 1, 20), np.zeros((20, 2))))
    policy.add_failure(Trajectory(np.linspace(0, 1, 20), np.zeros((20, 2))))
    assert_allclose(back.density_grid(), policy.density_grid(), rtol=1e-10)
