"""The avoidance expert's default reach: 0.6 in 2-D, 1.8 in 3-D, and what it is derived from."""

from __future__ import annotations

import numpy as np
import pytest

from models.scene_family import make_case
from negfb_control.data import Trajectory
from negfb_control.experts import fit_avoidance_expert
from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.settings import SettingError, default_reach
from tests.conftest import ambiguous_demos

SMALL = PolicyConfig(n_steps=30, n_components=4)


def _peak_radius(rho: float) -> float:
    """Where exp(-r^2 / 2) (1 - exp(-r^2 / (2 rho^2))) peaks, found on a fine grid (not the closed form)."""
    r = np.linspace(0.0, 3.0, 300_001)
    return float(r[np.argmax(np.exp(-0.5 * r**2) * (1.0 - np.exp(-0.5 * r**2 / rho**2)))])


@pytest.mark.parametrize(("rho", "expected"), [(0.6, 0.978), (1.8, 1.320)])
def test_one_failure_on_the_mean_moves_the_density_peak_as_the_docstring_derives(rho, expected):
    closed_form = np.sqrt(2 * rho**2 * np.log(1 + 1 / rho**2))
    assert _peak_radius(rho) == pytest.approx(closed_form, abs=1e-4)
    assert closed_form == pytest.approx(expected, abs=1e-3)


def test_no_reach_pushes_one_failure_as_far_as_behaviours_around_a_3d_path():
    # around a 3-D path the behaviours lie about sqrt(2) standard deviations out: the peak
    # approaches it only as rho grows
    radii = [_peak_radius(rho) for rho in (0.6, 1.2, 1.8, 5.0, 50.0)]
    assert radii == sorted(radii) and radii[-1] < np.sqrt(2)


def test_the_default_is_by_dimension_and_a_given_reach_wins():
    assert (default_reach(2), default_reach(3)) == (0.6, 1.8)
    assert (PolicyConfig().reach_for(2), PolicyConfig().reach_for(3)) == (0.6, 1.8)
    assert PolicyConfig(avoid_reach=0.9).reach_for(3) == 0.9
    with pytest.raises(SettingError, match="avoid_reach must be positive"):
        PolicyConfig(avoid_reach=0.0)


def _factor_covariances(demos, config, failure):
    policy = build_policy("poe", demos, config, 0)
    policy.add_failure(failure)
    return policy.view().factors[0].gmm.covariances


def test_a_planar_policy_learns_the_factor_of_reach_0_6_in_every_bit(rng):
    demos = ambiguous_demos(rng)
    t = np.linspace(0, 1, 40)
    failure = Trajectory(t, np.column_stack([10 * t, 0.05 * np.sin(7 * t)]))
    default = _factor_covariances(demos, SMALL, failure)
    explicit = _factor_covariances(
        demos, PolicyConfig(n_steps=30, n_components=4, avoid_reach=0.6), failure
    )
    assert np.array_equal(default, explicit)


def _straight(case) -> Trajectory:
    """The straight path from the case's start to its goal: through the obstacle, unprotected."""
    t = np.linspace(0, 1, 60)
    start, goal = np.asarray(case.scene.start, float), np.asarray(case.scene.goal, float)
    return Trajectory(t, start + t[:, None] * (goal - start))


def test_a_3d_policy_learns_the_factor_of_reach_1_8_in_every_bit():
    case = make_case("point3d", 0)
    demos, failure = case.demos, _straight(case)
    default = _factor_covariances(demos, SMALL, failure)
    explicit = _factor_covariances(
        demos, PolicyConfig(n_steps=30, n_components=4, avoid_reach=1.8), failure
    )
    assert np.array_equal(default, explicit)
    narrow = _factor_covariances(
        demos, PolicyConfig(n_steps=30, n_components=4, avoid_reach=0.6), failure
    )
    assert not np.array_equal(default, narrow)


def test_fit_avoidance_expert_takes_the_segments_dimension():
    case = make_case("point3d", 0)
    policy = build_policy("poe", case.demos, SMALL, 0)
    segment = _straight(case)
    by_default = fit_avoidance_expert(segment, policy.positive)
    assert by_default is not None
    explicit = fit_avoidance_expert(segment, policy.positive, reach=1.8)
    assert explicit is not None
    assert np.array_equal(by_default.gmm.covariances, explicit.gmm.covariances)
