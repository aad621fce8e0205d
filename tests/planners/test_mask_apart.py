"""The blurred mask evaluated apart from the knots (``OptimiseConfig.mask_apart``).

- ``planners.density.BlurredMask`` (numpy, over the protected cells) against CasADi's own
  derivatives of ``smooth_mask`` (the expression the knots held before), 2-D and 3-D, inside
  the grid, outside it and far away;
- the callback IPOPT's functions call hands CasADi the same numbers in its layout, whichever
  outputs are asked for and in whichever order;
- the knots' functions given the mask (``knot_functions_given_mask``) against the chain rule
  with the mask inside (``knot_cost_derivatives``), and IPOPT's gradient and Hessian of both
  NLPs, the point robots' and the Franka's;
- the plans of both routes side by side: the same to the solver's tolerance, not bitwise
  (the mask's terms are summed in another order);
- a solver kept in the cache keeps the callback it calls alive.
"""

from __future__ import annotations

import gc
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from negfb_control.data import Trajectory
from negfb_control.masks import Mask
from planners.cartesian import OptimiseConfig, knot_times, nlp_parameters
from planners.density import (
    _CALLBACKS,
    BlurredMask,
    _clear_memos,
    build_knot_densities,
    knot_cost_curvature,
    knot_cost_derivatives,
    knot_curvature_given_mask,
    knot_functions_given_mask,
    mask_callback,
    smooth_mask,
)


def _point3d_policy():
    """PoE on the generated point3d scene of seed 0 after two failures."""
    from models.scene_family import make_case
    from negfb_control.policies import build_policy

    policy = build_policy("poe", make_case("point3d", 0).demos)
    mean, _ = policy.positive.conditional(policy.times).moment()
    policy.add_failure(Trajectory(policy.times, mean))
    policy.add_failure(Trajectory(policy.times, mean + np.array([0.0, 0.2, 0.1])))
    return policy


@pytest.fixture(params=[2, 3], ids=["2-D", "3-D"])
def policy(request, planar_policy):
    return planar_policy if request.param == 2 else _point3d_policy()


def _points(mask: Mask, n_random: int, seed: int) -> np.ndarray:
    """The protected cells' centres and corners, points in and around the grid, and far away: (d, n)."""
    g = mask.grid
    cells = np.argwhere(np.asarray(mask.protected, bool))
    span = g.upper - g.lower
    rng = np.random.default_rng(seed)
    return np.vstack(
        [
            g.lower + (cells + 0.5) * g.cell_size,
            g.lower + cells * g.cell_size,
            rng.uniform(g.lower - 0.2 * span, g.upper + 0.2 * span, (n_random, g.n_dims)),
            g.upper + 10 * span,
        ]
    ).T


def test_the_numpy_mask_is_the_casadi_expressions_value_gradient_and_hessian(policy):
    mask = policy.view().mask
    for sigma in (0.5, 2.0):
        blurred, expression = BlurredMask(mask, sigma), smooth_mask(mask, sigma)
        x = ca.SX.sym("x", mask.grid.n_dims)
        hess, grad = ca.hessian(expression(x), x)
        reference = ca.Function("reference", [x], [expression(x), grad, hess])
        X = _points(mask, 400, 1)
        n, d = X.shape[1], X.shape[0]
        P_ref, G_ref, H_ref = (np.asarray(v) for v in reference.map(n)(X))
        P, G, H = blurred(X)
        assert P.max() > 0.1 and P[-1] == 0.0 and np.all(G[:, -1] == 0.0)
        assert_allclose(P, P_ref.ravel(), rtol=0, atol=1e-14)
        assert_allclose(G, G_ref, rtol=0, atol=1e-12 * np.abs(G_ref).max())
        H_blocks = H_ref.reshape(d, n, d).transpose(0, 2, 1)  # block k of (d, d n) -> [:, :, k]
        assert_allclose(H, H_blocks, rtol=0, atol=1e-12 * np.abs(H_blocks).max())
        assert_array_equal(H, H.transpose(1, 0, 2))
        assert_array_equal(blurred.value(X), P)  # a cost evaluation's value, in the same bits


def test_a_mask_without_protected_cells_is_zero_everywhere(planar_policy):
    mask = planar_policy.view().mask
    empty = BlurredMask(Mask(mask.grid, np.zeros_like(mask.protected), mask.threshold), 0.5)
    X = _points(mask, 10, 2)
    P, G, H = empty(X)
    assert not P.any() and not G.any() and not H.any() and not empty.value(X).any()


def test_the_callback_gives_casadi_the_same_numbers_whatever_it_asks_first(policy):
    view = policy.view()
    density = build_knot_densities(view, knot_times(30))
    callback = mask_callback(density, 30)
    assert callback is not None and density.blurred is not None
    d = view.n_dims
    X = _points(view.mask, 30, 3)[:, :30]
    P, G, H = density.blurred(X)
    Xs = ca.MX.sym("X", d, 30)
    outs = callback(Xs)
    value_only = ca.Function("value", [Xs], [outs[0]])
    everything = ca.Function("all", [Xs], list(outs))
    for first in (value_only, everything):  # the kept point's values, then a new point's
        callback._last = None
        first(X)
        v = np.asarray(value_only(X)).ravel()
        p, g, h = (np.asarray(o) for o in everything(X))
        assert_array_equal(v, P)
        assert_array_equal(p.ravel(), P)
        assert_array_equal(g, G)
        assert_array_equal(h, np.hstack([H[:, :, k] for k in range(30)]))
    other = X + 0.01
    assert_array_equal(np.asarray(value_only(other)).ravel(), density.blurred.value(other))


def test_the_knots_given_the_mask_are_the_chain_rule_with_the_mask_inside(policy):
    view = policy.view()
    density = build_knot_densities(view, knot_times(40))
    d = view.n_dims
    cost, gradient, hessian = knot_functions_given_mask(density, 1e-6)
    curvature = knot_curvature_given_mask(density, 1e-6)
    former_gradient, former_hessian = knot_cost_derivatives(density, 1e-6)
    former_curvature = knot_cost_curvature(density, 1e-6)
    lo, hi = view.grid.lower, view.grid.upper
    X = lo[:, None] + np.random.default_rng(4).random((d, 40)) * (hi - lo)[:, None]
    P, G, H = density.blurred(X)
    Hcols = np.hstack([H[:, :, k] for k in range(40)])
    th = density.theta
    c_b, g_b = (np.asarray(v) for v in former_gradient.map(40)(X, th))
    H_b = np.asarray(former_hessian.map(40)(X, th))
    c_a = np.asarray(cost.map(40)(X, th, P[None, :]))
    c_g, g_a = (np.asarray(v) for v in gradient.map(40)(X, th, P[None, :], G))
    H_a = np.asarray(hessian.map(40)(X, th, P[None, :], G, Hcols))
    assert np.abs(H_b).max() > 0 and np.abs(g_b).max() > 0
    assert_allclose(c_a, c_b, rtol=1e-12)
    assert_array_equal(c_g, c_a)
    assert_allclose(g_a, g_b, rtol=0, atol=1e-11 * np.abs(g_b).max())
    assert_allclose(H_a, H_b, rtol=0, atol=1e-11 * np.abs(H_b).max())
    g_c, H_c = (np.asarray(v) for v in curvature.map(40)(X, th, P[None, :], G, Hcols))
    g_f, H_f = (np.asarray(v) for v in former_curvature.map(40)(X, th))
    assert_allclose(g_c, g_f, rtol=0, atol=1e-11 * np.abs(g_f).max())
    assert_allclose(H_c, H_f, rtol=0, atol=1e-11 * np.abs(H_f).max())
    # the point of it: the knots' functions hold no mask
    assert hessian.n_instructions() < 0.6 * former_hessian.n_instructions()


def _nlp_functions(view, config):
    """IPOPT's gradient and Hessian of one built point-robot solver, as the solver evaluates them."""
    import planners.cartesian as cart

    cache = cart.SolverCache()
    old = cart._CACHE
    cart._CACHE = cache
    try:
        n = len(view.times)
        start, goal = view.grid.lower + 0.1, view.grid.upper - 0.1
        cart.optimise_cartesian(view, start, goal, np.linspace(start, goal, n), config=config)
        ((solver, _),) = cache._items.values()
    finally:
        cart._CACHE = old
    return solver, n


def test_the_nlps_gradient_and_hessian_are_those_with_the_mask_inside(policy):
    view = policy.view()
    (apart, n), (inside, _) = (
        _nlp_functions(view, OptimiseConfig(mask_apart=a)) for a in (True, False)
    )
    assert apart.keep_alive is not None and inside.keep_alive is None
    d = view.n_dims
    density = build_knot_densities(view, knot_times(n))
    par = nlp_parameters(view, density, view.grid.lower + 0.1, view.grid.upper - 0.1)
    rng = np.random.default_rng(5)
    for _ in range(3):
        z = rng.uniform(-1.0, 1.0, d * (n - 2)) * 0.8
        (f_a, g_a), (f_b, g_b) = (
            (np.asarray(v) for v in s.get_function("nlp_grad_f")(z, par)) for s in (apart, inside)
        )
        assert_allclose(f_a, f_b, rtol=1e-13)
        assert_allclose(g_a, g_b, rtol=0, atol=1e-11 * np.abs(g_b).max())
        h_a, h_b = (
            ca.DM(s.get_function("nlp_hess_l")(z, par, 1.0, [])).full() for s in (apart, inside)
        )
        assert np.abs(h_b).max() > 0
        assert_allclose(h_a, h_b, rtol=0, atol=1e-11 * np.abs(h_b).max())


@pytest.mark.parametrize("seed", [0, 1])
def test_plans_with_the_mask_apart_are_those_with_it_inside(policy, planar_scene, seed):
    from negfb.robots import kind_of
    from planners.generator import make_optimise_generator

    view = policy.view()
    if view.n_dims == 2:
        scene = planar_scene
    else:
        from models.scene_family import make_case

        scene = make_case("point3d", 0).scene
    gens = {}
    for apart in (True, False):
        gen = make_optimise_generator(
            scene, n_starts=3, problem_factory=kind_of(scene).optimise_problems
        )
        gen.problem = replace(gen.problem, config=replace(gen.problem.config, mask_apart=apart))
        gens[apart] = gen.generate(policy, np.random.default_rng([seed, 9]))
    a, b = gens[True], gens[False]
    assert a.ok and b.ok, (a.status, b.status)
    # both converge to the same optimum to IPOPT's tolerance (1e-6); the kept start may
    # differ only where starts reach it with costs tied to the last bits
    kept_a, kept_b = (p.stats["start_costs"][p.stats["chosen_start"]] for p in (a, b))
    assert kept_a == pytest.approx(kept_b, rel=1e-9, abs=0)
    span = float(np.max(view.grid.upper - view.grid.lower))
    assert_allclose(a.trajectory.x, b.trajectory.x, rtol=0, atol=1e-6 * span)


def test_a_cached_solver_keeps_its_mask_callback_alive(planar_policy):
    import planners.cartesian as cart

    view = planar_policy.view()
    n = len(view.times)
    start, goal = view.grid.lower + 0.1, view.grid.upper - 0.1
    guess = np.linspace(start, goal, n)
    cache = cart.SolverCache()
    old = cart._CACHE
    cart._CACHE = cache
    try:
        first = cart.optimise_cartesian(view, start, goal, guess)
        _clear_memos()  # the density (and its mask) no longer hold it either,
        _CALLBACKS.clear()  # nor the last callbacks made
        gc.collect()
        again = cart.optimise_cartesian(view, start, goal, guess)
    finally:
        cart._CACHE = old
    assert again.stats["solver_cached"] and first.success and again.success
    assert_array_equal(again.x, first.x)


@pytest.mark.slow  # the Panda and two builds of its NLP: about 20 s
def test_the_franka_nlps_gradient_and_hessian_are_those_with_the_mask_inside():
    from models.franka.demos import generate_franka_demos
    from models.franka.task import load_franka_task
    from negfb_control.policies import build_policy
    from planners.joint_space import FrankaOptimiser

    scene, _ = load_franka_task()
    policy = build_policy("poe", generate_franka_demos(scene, 1, np.random.default_rng(3)))
    mean, _ = policy.positive.conditional(policy.times).moment()
    policy.add_failure(Trajectory(policy.times, mean))
    view = policy.view()
    opt = FrankaOptimiser(scene)
    n = opt.joint_config.n_knots
    density = build_knot_densities(
        view, knot_times(n), opt.config.density, opt.config.mask, opt.config.mask_sigma
    )
    solvers = {}
    for apart in (True, False):
        opt.config = replace(opt.config, mask_apart=apart)
        solvers[apart], _ = opt._build(density, n, density.theta.shape[0])
    assert solvers[True].keep_alive is not None and solvers[False].keep_alive is None
    par = opt._parameters(view, density)
    rng = np.random.default_rng(0)
    # tool paths near the demonstrations (the mask's protected cells) and farther out
    for spread in (0.05, 0.2):
        z = (opt.q_start + rng.normal(0, spread, (n - 1, 7))).ravel()
        lam_g = rng.normal(0, 1, 3 + 7 * (n - 1))
        (f_a, g_a), (f_b, g_b) = (
            solvers[k].get_function("nlp_grad_f")(z, par) for k in (True, False)
        )
        assert_allclose(float(f_a), float(f_b), rtol=1e-13)
        g_b = np.asarray(g_b).ravel()
        assert_allclose(np.asarray(g_a).ravel(), g_b, rtol=0, atol=1e-11 * np.abs(g_b).max())
        h_a, h_b = (
            ca.DM(solvers[k].get_function("nlp_hess_l")(z, par, 0.7, lam_g)).full()
            for k in (True, False)
        )
        assert np.abs(h_b).max() > 0
        assert_allclose(h_a, h_b, rtol=0, atol=1e-11 * np.abs(h_b).max())
