"""TLFSD through the CasADi optimiser: a solved path that moves off the failures."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from negfb_control.data import Trajectory
from negfb_control.policies import PolicyConfig, build_policy
from planners.cartesian import CartesianProblem, OptimiseConfig
from planners.generator import OptimiseGenerator
from planners.tlfsd import TLFSDProblem


def test_optimised_tlfsd_path_moves_away_from_the_failures(arc_demos, rng):
    config = PolicyConfig(n_steps=60, n_cells=48, n_components=4)
    policy = build_policy("tlfsd", arc_demos, config, 0)
    ends = np.array([0.0, 0.0]), np.array([4.0, 0.0])
    gen = OptimiseGenerator(
        CartesianProblem(*ends, OptimiseConfig()),
        problems={"tlfsd": TLFSDProblem(*ends, OptimiseConfig())},
    )
    before = gen.generate(policy, np.random.default_rng(1))
    assert before.ok, before.status
    t = np.linspace(0, 1, 80)
    for k in range(2):  # failures just under the arcs
        policy.add_failure(
            Trajectory(t, np.column_stack([4 * t, 0.8 * np.sin(np.pi * t) + 0.01 * k]))
        )
    after = gen.generate(policy, np.random.default_rng(1))
    assert after.ok, after.status
    mid = slice(int(0.35 * len(after.trajectory.t)), int(0.65 * len(after.trajectory.t)))
    lift = after.trajectory.x[mid, 1] - before.trajectory.x[mid, 1]
    assert np.all(lift > 0.02), lift  # pushed up, away from the failures below


def test_moment_solve_equals_the_quadratic_s_linear_solve(arc_demos):
    # under the moment readout the cost is a convex quadratic: its minimiser solves one linear system
    from planners.cartesian import knot_times
    from planners.tlfsd import optimise_tlfsd

    policy = build_policy(
        "tlfsd", arc_demos, PolicyConfig(n_steps=40, n_cells=32, n_components=4), 0
    )
    t_f = np.linspace(0, 1, 80)
    policy.add_failure(Trajectory(t_f, np.column_stack([4 * t_f, 0.8 * np.sin(np.pi * t_f)])))
    n, d, mu, s = 25, 2, 1e-3, 1.3
    t = knot_times(n)
    terms = policy.knot_terms(t)
    start, goal = np.array([0.0, 0.0]), np.array([4.0, 0.0])
    # gradient = 0:  (1/n) [(P - A) x - (P m - A m_f)] + (2 mu (n-1)^4 / (n s^2)) (D^T D x) = 0
    P = np.linalg.inv(terms["covariances"][:, 0])
    A = terms["push_precision"]
    H = np.zeros((n * d, n * d))
    b = np.zeros(n * d)
    for k in range(n):
        H[k * d : (k + 1) * d, k * d : (k + 1) * d] = (P[k] - A[k]) / n
        b[k * d : (k + 1) * d] = (P[k] @ terms["means"][k, 0] - A[k] @ terms["push_mean"][k]) / n
    D = np.zeros((n - 2, n))
    for k in range(n - 2):
        D[k, k : k + 3] = (1.0, -2.0, 1.0)
    H += 2 * mu * (n - 1) ** 4 / (n * s**2) * np.kron(D.T @ D, np.eye(d))
    inner = slice(d, (n - 1) * d)
    ends = np.r_[start, np.zeros((n - 2) * d), goal]
    x_inner = np.linalg.solve(H[inner, inner], b[inner] - H[inner] @ ends)
    x0 = np.column_stack([4 * t, np.zeros(n)])
    result = optimise_tlfsd(
        terms, start, goal, x0, s, OptimiseConfig(smoothness=mu, tol=1e-10, accept_acceptable=False)
    )
    assert result.success, result.status
    assert_allclose(result.x[1:-1].ravel(), x_inner, atol=1e-6)


def test_the_generator_solves_a_view_by_the_problem_of_its_cost_model(arc_demos):
    # TLFSD's view goes to TLFSD's own problem (its closed form, stats cost_model "tlfsd"), a
    # PoE view to the robot's; a cost model without its own problem is solved from its grid
    from negfb_control.scene import Scene
    from planners.generator import make_optimise_generator

    config = PolicyConfig(n_steps=40, n_cells=32, n_components=4)
    scene = Scene("arc", 2, np.array([0.0, 0.0]), np.array([4.0, 0.0]), 0.4, 0.1, ())
    gen = make_optimise_generator(scene, n_starts=1)
    tlfsd = build_policy("tlfsd", arc_demos, config, 0)
    plan = gen.generate(tlfsd, np.random.default_rng(1))
    assert plan.ok and plan.stats["cost_model"] == "tlfsd"
    poe = gen.generate(build_policy("poe", arc_demos, config, 0), np.random.default_rng(1))
    assert poe.ok and "cost_model" not in poe.stats
    robot_only = OptimiseGenerator(gen.problem)
    grid = robot_only.generate(tlfsd, np.random.default_rng(1))
    assert grid.ok and grid.stats["density"] == "grid" and "cost_model" not in grid.stats
