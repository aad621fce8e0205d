"""Policies: normalisation, factors in [0, 1] that commute, protected cells untouched,
stored size independent of the data (PoE) or growing with it (negative weighting)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from negfb_control.data import Trajectory
from negfb_control.experts import fit_avoidance_expert
from negfb_control.persist import load_policy, save_policy
from negfb_control.policies import METHODS, PoEPolicy, PolicyConfig, build_policy
from tests.conftest import ambiguous_demos

SMALL = PolicyConfig(n_steps=30, n_cells=24, n_components=4)


def _failure(n: int = 40) -> Trajectory:
    t = np.linspace(0, 1, n)
    return Trajectory(
        t, np.column_stack([10 * t, 0.05 * np.sin(7 * t)])
    )  # straight through the middle


@pytest.mark.parametrize("method", METHODS)
def test_policy_is_normalised_per_phase_before_and_after_feedback(method, demos):
    policy = build_policy(method, demos, SMALL, 0)
    assert_allclose(policy.density_grid().sum(axis=1), 1.0, rtol=1e-12)
    policy.add_failure(_failure())
    policy.add_failure(_failure(30))
    grid = policy.density_grid()
    assert np.all(grid >= 0)
    assert_allclose(grid.sum(axis=1), 1.0, rtol=1e-12)


def test_feedback_removes_mass_from_the_failure(demos):
    policy = build_policy("poe", demos, SMALL, 0)
    failure = _failure()
    before = policy.density_grid().copy()
    policy.add_failure(failure)
    after = policy.density_grid()
    cells = policy.grid.flat_indices(failure.resampled(SMALL.n_steps).x)
    rows = np.arange(SMALL.n_steps)
    middle = slice(8, 22)  # where the mask leaves the failure unprotected
    # the factor is 1 - pi_alpha / peak at cell centres beside the path, not on it: cut by at least 40 %
    assert np.all(after[rows, cells][middle] < 0.6 * before[rows, cells][middle])


def test_factors_lie_in_unit_interval_and_commute(demos, rng):
    policy = build_policy("poe", demos, SMALL, 0)
    experts = []
    for _ in range(3):
        t = np.linspace(0, 1, 40)
        x = np.column_stack([10 * t, rng.normal(0, 1.0) + 0.3 * np.sin(5 * t)])
        experts.append(fit_avoidance_expert(Trajectory(t, x), policy.positive, 3, 0.6, 1.0))
    grids = [policy.factor_grid(e) for e in experts]
    for g in grids:
        assert g.min() >= 0.0 and g.max() <= 1.0
    orders = [(0, 1, 2), (2, 0, 1), (1, 2, 0)]
    results = []
    for order in orders:
        p = PoEPolicy(policy.positive, policy.grid, policy.mask, policy.config)
        for i in order:
            p.add_factor(experts[i])
        results.append(p.density_grid())
    for r in results[1:]:
        assert_allclose(r, results[0], rtol=1e-12, atol=1e-300)


def test_protected_cells_are_never_changed_by_feedback(demos):
    # 60 cells per axis: two in every mask cell, so some lie wholly in a protected one
    policy = build_policy("poe", demos, replace(SMALL, n_cells=60), 0)
    # the grid cells wholly inside protected mask cells (a cell straddling a protected
    # cell's edge is changed in proportion to the unprotected part of it only)
    protected = policy.factor_mask.cell_average(policy.grid) == 0
    assert protected.any() and (~protected).any()
    for n in (40, 25, 60):
        policy.add_failure(_failure(n))
    for expert in policy.factors:
        assert np.all(policy.factor_grid(expert)[:, protected] == 1.0)
    # and pointwise: anywhere in a protected mask cell, every factor is exactly 1
    mgrid = policy.factor_mask.grid
    cells = np.argwhere(policy.factor_mask.protected)
    rng = np.random.default_rng(0)
    points = mgrid.lower + (cells + rng.uniform(0.0, 1.0, cells.shape)) * mgrid.cell_size
    for expert in policy.factors:
        assert np.all(expert.factor(policy.times, points, policy.mu(points)) == 1.0)
    # the product differs from p+ in protected cells by the per-phase normaliser only
    after, before = policy.density_grid()[:, protected], policy.positive_grid()[:, protected]
    for row_after, row_before in zip(after, before, strict=True):
        alive = row_before > 1e-250  # far tails underflow to zero in both
        if alive.any():
            ratio = row_after[alive] / row_before[alive]
            assert_allclose(ratio, ratio[0], rtol=1e-9)


def test_poe_stored_size_does_not_grow_with_the_demonstrations(rng):
    small = build_policy("poe", ambiguous_demos(rng, 1), SMALL, 0)
    large = build_policy("poe", ambiguous_demos(rng, 20), SMALL, 0)
    assert sum(small.nbytes().values()) == sum(large.nbytes().values())
    nw_small = build_policy("nw", ambiguous_demos(rng, 1), SMALL, 0)
    nw_large = build_policy("nw", ambiguous_demos(rng, 20), SMALL, 0)
    assert sum(nw_large.nbytes().values()) > 10 * sum(nw_small.nbytes().values()) / 2


def test_poe_stored_size_grows_by_one_expert_per_failure(demos):
    policy = build_policy("poe", demos, SMALL, 0)
    sizes = [sum(policy.nbytes().values())]
    for _ in range(3):
        policy.add_failure(_failure())
        sizes.append(sum(policy.nbytes().values()))
    steps = np.diff(sizes)
    assert np.all(steps == steps[0]) and steps[0] > 0


@pytest.mark.parametrize("method", METHODS)
def test_saved_policy_restores_the_same_density(method, demos, tmp_path):
    policy = build_policy(method, demos, SMALL, 0)
    policy.add_failure(_failure())
    save_policy(policy, tmp_path / "p.npz", {"note": "x"})
    restored, extra = load_policy(tmp_path / "p.npz")
    assert extra == {"note": "x"} and restored.method == method
    assert_allclose(restored.density_grid(), policy.density_grid(), rtol=1e-12)


def test_a_state_with_complex_numbers_is_refused_naming_the_array(demos, tmp_path):
    from negfb_control.errors import InputError

    save_policy(build_policy("poe", demos, SMALL, 0), tmp_path / "p.npz")
    with np.load(tmp_path / "p.npz", allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    arrays["positive_means"] = (
        arrays["positive_means"] + 1e-3j
    )  # numpy casts this to real with a warning only
    np.savez(tmp_path / "crafted.npz", **arrays)
    with pytest.raises(
        InputError, match="positive_means.*complex128; a policy state holds real numbers"
    ):
        load_policy(tmp_path / "crafted.npz")


def test_every_method_is_registered_once_in_its_own_module():
    import negfb_control.policies as policies

    assert tuple(policies.POLICIES) == METHODS
    for method, cls in policies.POLICIES.items():
        assert cls.method == method
        assert cls.__module__ == f"negfb_control.policies.{method}"
    with pytest.raises(ValueError, match="unknown method 'pie'; expected one of poe"):
        build_policy("pie", None)


@pytest.mark.parametrize("method", METHODS)
def test_each_class_fits_itself_from_demonstrations(method, demos):
    from negfb_control.policies import POLICIES

    policy = POLICIES[method].from_demos(demos, SMALL, np.random.default_rng(4))
    assert type(policy) is POLICIES[method] and policy.version == 0
    again = build_policy(method, demos, SMALL, np.random.default_rng(4))
    np.testing.assert_array_equal(policy.density_grid(), again.density_grid())
    policy.add_failure(_failure())
    assert policy.version == 1
