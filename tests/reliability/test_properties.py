"""Property tests (hypothesis): the method's invariants over random inputs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from models.point_world import PointWorld
from negfb_control.data import DemoSet, Trajectory
from negfb_control.experts import fit_avoidance_expert
from negfb_control.gmr import condition_on_time
from negfb_control.policies import PoEPolicy, PolicyConfig, build_policy
from negfb_control.scene import parse_scene
from tests.conftest import ambiguous_demos

SMALL = PolicyConfig(n_steps=20, n_cells=16, n_components=3)
PROPS = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
seeds = st.integers(0, 2**31 - 1)


def _random_failure(rng: np.random.Generator) -> Trajectory:
    t = np.linspace(0, 1, int(rng.integers(10, 60)))
    a, b = rng.normal(0, 1.5, 2)
    return Trajectory(t, np.column_stack([10 * t + rng.normal(0, 0.2), a + b * np.sin(np.pi * t)]))


@PROPS
@given(seed=seeds, n_failures=st.integers(1, 4))
def test_policy_normalised_and_factors_in_unit_interval(seed, n_failures):
    rng = np.random.default_rng(seed)
    policy = build_policy("poe", ambiguous_demos(rng, 1), SMALL, seed % 1000)
    for _ in range(n_failures):
        policy.add_failure(_random_failure(rng))
    grid = policy.density_grid()
    assert np.all(np.isfinite(grid)) and np.all(grid >= 0)
    assert_allclose(grid.sum(axis=1), 1.0, rtol=1e-10)
    for expert in policy.factors:
        f = policy.factor_grid(expert)
        assert f.min() >= 0.0 and f.max() <= 1.0


@PROPS
@given(seed=seeds)
def test_factors_commute_and_spare_protected_cells(seed):
    rng = np.random.default_rng(seed)
    # 60 cells per axis, two in every mask cell, so that some lie wholly in protected ones
    base = build_policy("poe", ambiguous_demos(rng, 2), replace(SMALL, n_cells=60), 0)
    experts = [
        e
        for e in (fit_avoidance_expert(_random_failure(rng), base.positive) for _ in range(3))
        if e
    ]
    forward, backward = (PoEPolicy(base.positive, base.grid, base.mask, SMALL) for _ in range(2))
    for e in experts:
        forward.add_factor(e)
    for e in reversed(experts):
        backward.add_factor(e)
    assert_allclose(forward.density_grid(), backward.density_grid(), rtol=1e-10, atol=1e-300)
    protected = base.factor_mask.cell_average(base.grid) == 0  # wholly inside protected mask cells
    assert protected.any()
    for e in experts:
        assert np.all(base.factor_grid(e)[:, protected] == 1.0)


@PROPS
@given(seed=seeds)
def test_gmr_does_not_depend_on_the_order_of_demonstrations(seed):
    rng = np.random.default_rng(seed)
    demos = ambiguous_demos(rng, 2)
    shuffled = DemoSet(tuple(demos.demos[i] for i in rng.permutation(len(demos))))
    t = np.linspace(0, 1, 15)
    a = condition_on_time(build_policy("none", demos, SMALL, 3).positive.gmm, t).moment()
    b = condition_on_time(build_policy("none", shuffled, SMALL, 3).positive.gmm, t).moment()
    assert_allclose(a[0], b[0], rtol=1e-9, atol=1e-9)
    assert_allclose(a[1], b[1], rtol=1e-9, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(seed=seeds, dim=st.sampled_from([2, 3]))
def test_collision_check_agrees_with_analytic_distance(seed, dim):
    rng = np.random.default_rng(seed)
    sphere = {
        "shape": "sphere",
        "center": rng.uniform(-1, 1, dim).tolist(),
        "radius": float(rng.uniform(0.2, 1)),
    }
    box = {
        "shape": "box",
        "center": (rng.uniform(-1, 1, dim) + 3).tolist(),
        "size": rng.uniform(0.2, 1.5, dim).tolist(),
    }
    scene = parse_scene(
        {
            "dim": dim,
            "start": [-9.0] * dim,
            "goal": [9.0] * dim,
            "goal_tolerance": 0.1,
            "robot_radius": float(rng.uniform(0.01, 0.2)),
            "obstacles": [sphere, box],
        }
    )
    world = PointWorld(scene)
    p = rng.uniform(-3, 6, dim)
    check = world.check_path(np.array([0.0, 1.0]), np.vstack([p, p]))
    expected = scene.clearance(p[None])[0] - scene.robot_radius
    assert check.collided == (expected <= 0)
    assert_allclose(check.min_clearance, expected, rtol=1e-12, atol=1e-12)  # closed forms both
