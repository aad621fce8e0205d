"""The CasADi density expressions against the numpy policies of negfb_control (the oracle)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from negfb_control.data import Trajectory
from negfb_control.policies import PolicyConfig, build_policy
from planners.density import build_knot_densities, smooth_mask

# the CasADi and numpy log densities are two evaluations of the same Gaussians
LOG_TOL = 1e-8


def _through_middle(policy) -> Trajectory:
    """A failure along the positive expert's mean (through the obstacle on planar_simple)."""
    mean, _ = policy.positive.conditional(policy.times).moment()
    return Trajectory(policy.times, mean)


def _rel(density, k, pts):
    return np.array([float(density.rel_density(k, p)) for p in pts])


@pytest.mark.parametrize("readout", ["moment", "mixture"])
def test_analytic_poe_matches_policy_log_density_up_to_a_constant(planar_demos, rng, readout):
    policy = build_policy("poe", planar_demos, PolicyConfig(selection="none", readout=readout))
    policy.add_failure(_through_middle(policy))
    policy.add_failure(_through_middle(policy).segment(20, 80))
    assert len(policy.factors) == 2
    knots = np.array([0.2, 0.5, 0.8])
    density = build_knot_densities(policy.view(), knots, "analytic")
    lo, hi = policy.grid.lower, policy.grid.upper
    pts = lo + (hi - lo) * rng.uniform(0.2, 0.8, (25, 2))
    ref = policy.log_density(knots, pts)  # (3, 25)
    for k in range(len(knots)):
        ours = np.log(_rel(density, k, pts))
        ok = np.isfinite(ref[k]) & (ours > -600)
        diff = ours[ok] - ref[k][ok]
        assert_allclose(diff, diff[0], atol=LOG_TOL * max(1.0, np.abs(ref[k][ok]).max()))


def test_relative_density_peaks_at_one_without_factors(arc_demos):
    policy = build_policy("none", arc_demos, PolicyConfig(n_components=3))
    density = build_knot_densities(policy.view(), policy.times[::10], "analytic")
    mean, _ = policy.positive.conditional(policy.times[::10]).moment()
    for k, m in enumerate(mean):
        assert_allclose(_rel(density, k, [m]), 1.0, rtol=1e-9)


def test_smooth_mask_is_the_mask_at_cell_centres_when_sharp(planar_demos):
    policy = build_policy("poe", planar_demos, PolicyConfig(threshold=40.0))
    mask = policy.mask
    assert mask.protected.any()
    f = smooth_mask(mask, 0.05)
    centres = mask.grid.centres
    values = np.asarray(f.map(len(centres))(centres.T)).ravel()
    assert_allclose(values, mask.protected.ravel().astype(float), atol=1e-6)


def test_smooth_mask_stays_in_the_unit_interval(planar_demos, rng):
    policy = build_policy("poe", planar_demos, PolicyConfig(threshold=40.0))
    f = smooth_mask(policy.mask, 1.5)
    lo, hi = policy.grid.lower, policy.grid.upper
    pts = lo + (hi - lo) * rng.uniform(-0.1, 1.1, (500, 2))
    values = np.asarray(f.map(len(pts))(pts.T)).ravel()
    assert values.min() >= -1e-12 and values.max() <= 1 + 1e-12


def test_grid_mode_interpolates_the_grid_density(planar_demos):
    policy = build_policy("moe", planar_demos, PolicyConfig(n_cells=24))
    policy.add_failure(_through_middle(policy))
    k = 40
    density = build_knot_densities(policy.view(), policy.times[k : k + 1], "grid", grid_floor=1e-9)
    grid = policy.density_grid()[k]
    rel = np.maximum(grid / grid.max(), 1e-9)
    centres = policy.grid.centres
    ours = _rel(density, 0, centres)
    # a cubic B-spline through the log values: exact at the data points up to its fit
    assert_allclose(np.log(ours), np.log(rel), atol=1e-6)


def test_moe_has_no_analytic_form(planar_demos):
    policy = build_policy("moe", planar_demos)
    with pytest.raises(ValueError, match="no analytic form"):
        build_knot_densities(policy.view(), policy.times, "analytic")


def test_nw_analytic_uses_the_refitted_expert(planar_demos):
    policy = build_policy("nw", planar_demos, PolicyConfig(selection="none"))
    policy.add_failure(_through_middle(policy))
    knots = np.array([0.5])
    density = build_knot_densities(policy.view(), knots, "analytic")
    pts = policy.grid.centres[::97]
    ref = policy.current.log_density(knots, pts)[0]
    ours = np.log(_rel(density, 0, pts))
    ok = ours > -600
    diff = ours[ok] - ref[ok]
    assert_allclose(diff, diff[0], atol=1e-8 * max(1.0, np.abs(ref[ok]).max()))


def test_the_cost_of_a_restored_view_is_the_cost_of_the_policy(planar_demos):
    """The planners read the view alone: a view rebuilt from its arrays gives the same numbers."""
    from negfb_control.view import PolicyView

    policy = build_policy("poe", planar_demos)
    mean, _ = policy.positive.conditional(policy.times).moment()
    policy.add_failure(Trajectory(policy.times, mean))
    knots = policy.times[::10]
    a = build_knot_densities(policy.view(), knots, "analytic")
    b = build_knot_densities(PolicyView.from_arrays(policy.view().to_arrays()), knots, "analytic")
    np.testing.assert_array_equal(a.theta, b.theta)
    assert a.key == b.key


def test_one_view_with_the_same_settings_shares_its_density_and_a_new_view_does_not(planar_demos):
    knots = np.linspace(0, 1, 9)
    policy = build_policy("moe", planar_demos, PolicyConfig(selection="none"))
    view = policy.view()
    first = build_knot_densities(view, knots, "grid")
    assert build_knot_densities(view, knots, "grid") is first  # the starts of one plan: one build
    assert build_knot_densities(view, knots[:-1], "grid") is not first  # other knots: built afresh
    policy.add_failure(_through_middle(policy))
    again = build_knot_densities(policy.view(), knots, "grid")
    assert again is not first and again.key != first.key  # a grid build's key is its own
    before = [float(first.rel_density(4, p)) for p in planar_demos.demos[0].x[::10]]
    after = [float(again.rel_density(4, p)) for p in planar_demos.demos[0].x[::10]]
    assert not np.allclose(before, after)  # the failure changed the density it was built from


@pytest.mark.parametrize("readout", ["moment", "mixture"])
def test_the_poe_density_is_one_on_the_grid_at_points_and_in_casadi(planar_demos, rng, readout):
    """One product, four evaluations: the grid, the view's closed form, the estimator's paired
    points and the CasADi expression, at random cells of random phases, up to each phase's
    normaliser (the grid's sum, the estimator's Z, the CasADi peak).

    Without a mask (``selection="none"``), whose four treatments differ by design (the grid's cell
    average, the sharp mask, the estimator's and CasADi's blur); the estimator's floor is made
    negligible. The evaluations differ in their order of operations and the CasADi factors' 1e-12
    jitter only (up to about 1e-8 of the log's size, through the Mahalanobis terms of nearly
    singular conditionals), while any difference in what is computed (a factor, a weight, the
    readout) is of order one.
    """
    from negfb_control import PoE

    est = PoE(selection="none", readout=readout, floor=1e-300, random_state=0).fit(planar_demos)
    policy = est.policy_
    est.add_failure(_through_middle(policy))
    est.add_failure(_through_middle(policy).segment(20, 80))
    assert len(policy.factors) == 2
    view = policy.view()
    ks = np.sort(rng.choice(np.arange(5, len(policy.times) - 5), 4, replace=False))
    knots = build_knot_densities(view, policy.times[ks], "analytic")
    grid = policy.density_grid()
    centres = policy.grid.centres
    for j, k in enumerate(ks):
        alive = np.flatnonzero(grid[k] > 1e-3 * grid[k].max())
        cells = np.r_[np.argmax(grid[k]), rng.choice(alive, min(12, len(alive)), replace=False)]
        x, t = centres[cells], np.full(len(cells), policy.times[k])
        evaluations = {
            "grid": np.log(grid[k, cells]),
            "view": view.log_density(policy.times[k : k + 1], x)[0],
            "points": est.log_density(t, x),
            "casadi": np.log(_rel(knots, j, x)),
        }
        relative = {name: v - v[0] for name, v in evaluations.items()}  # against the row's peak
        scale = max(1.0, np.abs(evaluations["view"]).max())  # the log's size: its rounding's
        for name, v in relative.items():
            assert_allclose(v, relative["view"], atol=LOG_TOL * scale, err_msg=f"{name} at {k}")
        assert np.ptp(relative["view"]) > 0.5  # the cells span the density, not one value
