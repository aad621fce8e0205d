"""The Cartesian optimiser: its gradient, its constraints, and its optimum without factors."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from negfb_control.data import Trajectory
from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.sampling import SampleGenerator
from planners.cartesian import OptimiseConfig, cost_function, optimise_cartesian

ENDPOINT_TOL = 1e-6  # the required accuracy at start and goal


def _poe_with_failure(demos, **policy_kwargs):
    policy = build_policy("poe", demos, PolicyConfig(**policy_kwargs))
    mean, _ = policy.positive.conditional(policy.times).moment()
    policy.add_failure(Trajectory(policy.times, mean))
    return policy


@pytest.mark.parametrize("mode", ["analytic", "grid"])
def test_gradient_agrees_with_finite_differences(planar_demos, rng, mode):
    policy = _poe_with_failure(planar_demos, n_cells=32)
    n = 30
    J = cost_function(policy.view(), n, OptimiseConfig(density=mode))
    mean, _ = policy.positive.conditional(np.linspace(0, 1, n)).moment()
    X = mean.T + rng.normal(0.0, 0.3, (2, n))
    X_sym = ca.MX.sym("X", 2, n)
    grad = ca.Function("g", [X_sym], [ca.gradient(J(X_sym), X_sym)])
    g = np.asarray(grad(X))
    h = 1e-6  # central differences: error O(h^2) times the third derivative
    fd = np.zeros_like(X)
    for idx in np.ndindex(*X.shape):
        e = np.zeros_like(X)
        e[idx] = h
        fd[idx] = (float(J(X + e)) - float(J(X - e))) / (2 * h)
    assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_optimised_path_keeps_start_and_goal_and_the_bounds(planar_scene, planar_demos):
    policy = _poe_with_failure(planar_demos)
    draw = SampleGenerator(planar_scene.start).generate(policy, np.random.default_rng(3)).trajectory
    result = optimise_cartesian(
        policy.view(), planar_scene.start, planar_scene.goal, draw.x, draw.t
    )
    assert result.success, result.status
    assert_allclose(result.x[0], planar_scene.start, atol=ENDPOINT_TOL)
    assert_allclose(result.x[-1], planar_scene.goal, atol=ENDPOINT_TOL)
    assert np.all(result.x[1:-1] >= policy.grid.lower - 1e-9)
    assert np.all(result.x[1:-1] <= policy.grid.upper + 1e-9)
    assert result.cost < result.stats["initial_cost"]
    assert result.iterations > 0 and result.solve_s > 0


def test_without_factors_the_optimum_follows_the_gmr_mean(arc_demos):
    policy = build_policy("none", arc_demos, PolicyConfig(n_components=4))
    mean, cov = policy.positive.conditional(policy.times).moment()
    start, goal = mean[0], mean[-1]
    guess = mean + np.random.default_rng(0).normal(0.0, 0.05, mean.shape)
    cfg = OptimiseConfig(smoothness=1e-8)  # nearly no smoothing: each knot at its maximum
    result = optimise_cartesian(policy.view(), start, goal, guess, policy.times, cfg)
    assert result.success, result.status
    sd = np.sqrt(np.einsum("tii->ti", cov)).max()
    # the optimum of the one-Gaussian-per-knot policy term is the mean itself
    assert_allclose(result.x, mean, atol=1e-3 * sd)


def test_smoothness_pulls_towards_a_straighter_path_than_the_mean(arc_demos):
    policy = build_policy("none", arc_demos, PolicyConfig(n_components=4))
    mean, _ = policy.positive.conditional(policy.times).moment()
    soft = optimise_cartesian(
        policy.view(), mean[0], mean[-1], mean, policy.times, OptimiseConfig(smoothness=1e-8)
    )
    stiff = optimise_cartesian(
        policy.view(), mean[0], mean[-1], mean, policy.times, OptimiseConfig(smoothness=1e-1)
    )

    def bend(x):
        return np.sum(np.diff(x, 2, axis=0) ** 2)

    assert bend(stiff.x) < bend(soft.x)


def test_a_solve_cut_short_is_a_reported_outcome(planar_scene, planar_demos):
    policy = _poe_with_failure(planar_demos)
    draw = SampleGenerator(planar_scene.start).generate(policy, np.random.default_rng(4)).trajectory
    result = optimise_cartesian(
        policy.view(),
        planar_scene.start,
        planar_scene.goal,
        draw.x,
        draw.t,
        OptimiseConfig(max_iter=1),
    )
    assert not result.success
    assert result.status == "Maximum_Iterations_Exceeded"
    assert result.iterations == 1
    assert np.all(np.isfinite(result.x))


def test_a_nan_guess_is_a_reported_outcome(planar_scene, planar_demos):
    policy = _poe_with_failure(planar_demos)
    guess = np.full((20, 2), np.nan)
    result = optimise_cartesian(policy.view(), planar_scene.start, planar_scene.goal, guess)
    assert not result.success
    assert result.status != "Solve_Succeeded"


@pytest.mark.parametrize("method", ["poe", "moe", "nw", "none"])
def test_every_method_optimises(planar_scene, planar_demos, method):
    policy = build_policy(method, planar_demos, PolicyConfig(n_cells=32))
    mean, _ = policy.positive.conditional(policy.times).moment()
    policy.add_failure(Trajectory(policy.times, mean))
    draw = SampleGenerator(planar_scene.start).generate(policy, np.random.default_rng(5)).trajectory
    result = optimise_cartesian(
        policy.view(), planar_scene.start, planar_scene.goal, draw.x, draw.t
    )
    assert result.success, result.status
    assert result.stats["density"] == ("grid" if method == "moe" else "analytic")


def test_a_three_dimensional_point_robot_path(rng):
    from negfb_control.data import DemoSet

    demos = []
    for _ in range(4):
        t = np.linspace(0.0, 1.0, 60)
        x = np.column_stack(
            [3 * t, np.sin(np.pi * t) * (1 + rng.normal(0, 0.05)), 0.5 * np.sin(np.pi * t)]
        )
        demos.append(Trajectory(t, x + rng.normal(0, 0.01, x.shape) * np.sin(np.pi * t)[:, None]))
    policy = build_policy("poe", DemoSet(tuple(demos)), PolicyConfig(n_components=3, n_steps=40))
    mean, _ = policy.positive.conditional(policy.times).moment()
    policy.add_failure(Trajectory(policy.times, mean))
    start, goal = np.zeros(3), np.array([3.0, 0.0, 0.0])
    draw = SampleGenerator(start).generate(policy, rng).trajectory
    result = optimise_cartesian(policy.view(), start, goal, draw.x, draw.t)
    assert result.success, result.status
    assert result.x.shape == (40, 3)
    assert_allclose(result.x[0], start, atol=ENDPOINT_TOL)
    assert_allclose(result.x[-1], goal, atol=ENDPOINT_TOL)


def test_the_optimiser_never_sees_the_obstacles(planar_scene, planar_demos):
    from dataclasses import replace

    from planners.generator import make_optimise_generator

    policy = _poe_with_failure(planar_demos)
    empty = replace(planar_scene, obstacles=())
    a = (
        make_optimise_generator(planar_scene)
        .generate(policy, np.random.default_rng(9))
        .trajectory.x
    )
    b = make_optimise_generator(empty).generate(policy, np.random.default_rng(9)).trajectory.x
    assert_allclose(a, b, atol=0)
