"""The frozen policy view: what it holds per method, when it changes, and that it round-trips."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from negfb_control.data import Trajectory
from negfb_control.interfaces import Learner, Policy
from negfb_control.policies import METHODS, PolicyConfig, build_policy
from negfb_control.view import PolicyView, TLFSDView, view_from_arrays

SMALL = PolicyConfig(n_steps=30, n_cells=24, n_components=4)


def _failure(n: int = 40) -> Trajectory:
    t = np.linspace(0, 1, n)
    return Trajectory(
        t, np.column_stack([10 * t, 0.05 * np.sin(7 * t)])
    )  # straight through the middle


@pytest.mark.parametrize("method", METHODS)
def test_every_policy_satisfies_the_protocols_and_its_view_is_its_grid(method, demos):
    policy = build_policy(method, demos, SMALL)
    assert isinstance(policy, Policy) and isinstance(policy, Learner)
    view = policy.view()
    assert view is policy.view()  # cached while the policy does not learn
    assert_array_equal(view.density, policy.density_grid())
    assert view.version == policy.version == 0
    policy.add_failure(_failure())
    after = policy.view()
    assert after is not view and after.version == policy.version == 1
    assert_array_equal(after.density, policy.density_grid())


def test_the_view_holds_closed_forms_where_they_exist(demos):
    poe = build_policy("poe", demos, SMALL)
    poe.add_failure(_failure())
    assert poe.view().closed_form and len(poe.view().factors) == 1
    moe = build_policy("moe", demos, SMALL)
    moe.add_failure(_failure())
    assert not moe.view().closed_form and moe.view().factors == ()
    nw = build_policy("nw", demos, SMALL)
    nw.add_failure(_failure())
    assert nw.view().positive is nw.current  # the refit, not the first fit


def test_the_selection_decides_the_views_mask_in_one_place(demos):
    for selection, has_mask in (("mask", True), ("central", False), ("none", False)):
        policy = build_policy(
            "poe", demos, PolicyConfig(n_steps=30, n_cells=24, n_components=4, selection=selection)
        )
        view = policy.view()
        assert (view.mask is not None) == has_mask
        pts = policy.grid.centres
        assert_array_equal(view.mu(pts), policy.mu(pts))


@pytest.mark.parametrize("method", METHODS)
def test_a_view_round_trips_through_plain_arrays(method, demos):
    policy = build_policy(method, demos, SMALL)
    policy.add_failure(_failure())
    view = policy.view()
    arrays = view.to_arrays()
    assert all(isinstance(a, np.ndarray) and a.dtype != object for a in arrays.values())
    back = view_from_arrays(arrays)
    assert type(back) is type(view)
    assert back.version == view.version and back.closed_form == view.closed_form
    assert_array_equal(back.density, view.density)
    assert len(back.factors) == len(view.factors)
    t, pts = policy.times[::7], policy.grid.centres[::11]
    if view.positive is not None:
        assert_array_equal(back.positive.log_density(t, pts), view.positive.log_density(t, pts))
    for a, b in zip(back.factors, view.factors, strict=True):
        assert_array_equal(a.factor(t, pts, np.ones(len(pts))), b.factor(t, pts, np.ones(len(pts))))
    assert_array_equal(back.mu(pts), view.mu(pts))


def test_a_view_refuses_a_density_of_the_wrong_shape(demos):
    view = build_policy("poe", demos, SMALL).view()
    with pytest.raises(ValueError, match="density must have shape"):
        PolicyView(view.times, view.grid, view.scale, view.density[:, :5], view.positive)


@pytest.mark.parametrize("method", METHODS)
def test_a_view_is_plain_data(method, demos):
    """No field of a view is a function (a bound method of a policy would carry the policy)."""
    policy = build_policy(method, demos, SMALL)
    policy.add_failure(_failure())
    view = policy.view()
    assert not [f.name for f in fields(view) if callable(getattr(view, f.name))]


def test_a_tlfsd_view_carries_its_cost_as_data_and_keeps_it_when_the_policy_learns(demos):
    policy = build_policy("tlfsd", demos, SMALL)
    policy.add_failure(_failure())
    view = policy.view()
    assert isinstance(view, TLFSDView) and view.cost_model == "tlfsd" and not view.closed_form
    t = policy.times[::5]
    terms = view.knot_terms(t)
    m_f, a_p = policy.push_terms(t)
    assert_array_equal(terms["push_mean"], m_f)
    assert_array_equal(terms["push_precision"], a_p)
    assert_array_equal(terms["covariances"], policy.positive.conditional(t).covariances)
    assert np.abs(a_p).max() > 0  # a failure pushes
    back = view_from_arrays(view.to_arrays())
    for name, value in back.knot_terms(t).items():
        assert_array_equal(value, terms[name], err_msg=name)
    policy.add_failure(_failure(60))
    assert policy.view() is not view
    for name, value in view.knot_terms(t).items():  # the view is of the version it was taken at
        assert_array_equal(value, terms[name], err_msg=name)
    assert np.abs(policy.view().knot_terms(t)["push_mean"] - m_f).max() > 0
