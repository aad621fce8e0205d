"""The plan's second round of speed-ups, each against an independent or the former computation.

- the blurred mask shares its cells' edges (``planners.density.smooth_mask``): the same value
  in every bit as the former box-by-box expression (reproduced here), and the closed form of a
  blurred box indicator evaluated in numpy with ``scipy.special.erf``;
- a knot's Hessian takes the blurred mask on its own, by the chain rule
  (``planners.density.knot_cost_derivatives``): against CasADi's Hessian of the composition,
  2-D and 3-D, with its value and gradient the composition's in every bit;
- IPOPT's gradient and exact Hessian are assembled knot by knot
  (``planners.cartesian.knot_derivatives``): against CasADi's own derivatives of the whole
  path's cost (``OptimiseConfig(knot_hessian=False)``, the former route) at random paths, and
  the plans of both routes side by side (the same up to rounding, not bitwise: the adjoints
  are summed in another order); the Franka's joint-space NLP likewise, the FK inside each knot.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.special import erf

from negfb_control.data import Trajectory
from planners.cartesian import OptimiseConfig, knot_times, nlp_parameters
from planners.density import (
    _runs,
    build_knot_densities,
    knot_cost_curvature,
    knot_cost_derivatives,
    smooth_mask,
)


def _former_smooth_mask(mask, sigma_cells):
    """The former expression: every box written alone, six erf per box."""
    grid = mask.grid
    d, cs = grid.n_dims, grid.cell_size
    s = np.maximum(sigma_cells, 1e-3) * cs * np.sqrt(2.0)
    x = ca.SX.sym("x", d)
    total = 0
    for lead, a, b in _runs(np.asarray(mask.protected, bool)):
        lo_idx, hi_idx = np.array([*lead, a], float), np.array([*lead, b], float)
        hi_idx[:-1] += 1
        lo, hi = grid.lower + lo_idx * cs, grid.lower + hi_idx * cs
        term = 1
        for j in range(d):
            term = term * 0.5 * (ca.erf((x[j] - lo[j]) / s[j]) - ca.erf((x[j] - hi[j]) / s[j]))
        total = total + term
    return ca.Function("protected", [x], [total])


def _blurred_cells(mask, sigma_cells, x):
    """sum over protected cells of prod_j [Phi((x_j - lo_j)/s_j) - Phi((x_j - hi_j)/s_j)], in numpy."""
    grid = mask.grid
    s = np.maximum(sigma_cells, 1e-3) * grid.cell_size * np.sqrt(2.0)
    total = np.zeros(len(x))
    for cell in np.argwhere(np.asarray(mask.protected, bool)):
        lo = grid.lower + cell * grid.cell_size
        total += np.prod(0.5 * (erf((x - lo) / s) - erf((x - lo - grid.cell_size) / s)), axis=1)
    return total


def test_the_mask_with_shared_edges_is_the_former_box_sum_in_every_bit(planar_policy):
    mask = planar_policy.view().mask
    centres = (
        mask.grid.lower
        + (np.argwhere(np.asarray(mask.protected, bool)) + 0.5) * mask.grid.cell_size
    )
    x = np.vstack(
        [
            centres,
            np.random.default_rng(2).uniform(
                mask.grid.lower, mask.grid.upper, (3000, mask.grid.n_dims)
            ),
        ]
    )
    for sigma in (0.5, 2.0):
        ours, former = smooth_mask(mask, sigma), _former_smooth_mask(mask, sigma)
        a = np.asarray(ours.map(len(x))(x.T)).ravel()
        assert_array_equal(a, np.asarray(former.map(len(x))(x.T)).ravel())
        assert a.max() > 0.2 and ours.n_instructions() < former.n_instructions()
        assert_allclose(a, _blurred_cells(mask, sigma, x), rtol=0, atol=1e-12)


def _the_nlp_functions(view, config):
    """IPOPT's gradient and Hessian of one built solver, as the solver itself evaluates them."""
    import planners.cartesian as cart

    cache = cart.SolverCache()
    old = cart._CACHE
    cart._CACHE = cache
    try:
        n = len(view.times)
        start, goal = view.grid.lower + 0.1, view.grid.upper - 0.1
        line = np.linspace(start, goal, n)
        cart.optimise_cartesian(view, start, goal, line, config=config)
        ((solver, _),) = cache._items.values()
    finally:
        cart._CACHE = old
    return solver.get_function("nlp_grad_f"), solver.get_function("nlp_hess_l"), n


def _point3d_policy():
    """PoE on the generated point3d scene of seed 0 after two failures: three factors' worth of mask."""
    from models.scene_family import make_case
    from negfb_control.policies import build_policy

    policy = build_policy("poe", make_case("point3d", 0).demos)
    mean, _ = policy.positive.conditional(policy.times).moment()
    policy.add_failure(Trajectory(policy.times, mean))
    policy.add_failure(Trajectory(policy.times, mean + np.array([0.0, 0.2, 0.1])))
    return policy


@pytest.mark.parametrize("dims", [2, 3])
def test_the_mask_taken_apart_gives_the_compositions_hessian(dims, planar_policy):
    view = (planar_policy if dims == 2 else _point3d_policy()).view()
    density = build_knot_densities(view, knot_times(40))
    assert density.protected is not None and density.given_mask is not None
    gradient, hessian = knot_cost_derivatives(density, 1e-6)
    curvature = knot_cost_curvature(density, 1e-6)
    x = ca.SX.sym("x", dims)
    th = ca.SX.sym("theta", density.theta.shape[0])
    c = -ca.log(density.function(x, th) + 1e-6)
    H, g = ca.hessian(c, x)
    composition = ca.Function("composition", [x, th], [c, g, H])
    assert hessian.n_instructions() < 0.8 * composition.n_instructions()
    rng = np.random.default_rng(3)
    lo, hi = view.grid.lower, view.grid.upper
    X = lo[:, None] + rng.random((dims, 40)) * (hi - lo)[:, None]  # one point per knot
    c_a, g_a = (np.asarray(v) for v in gradient.map(40)(X, density.theta))
    H_a = np.asarray(hessian.map(40)(X, density.theta))
    c_b, g_b, H_b = (np.asarray(v) for v in composition.map(40)(X, density.theta))
    assert_array_equal(c_a, c_b)
    assert_array_equal(g_a, g_b)
    assert np.abs(H_b).max() > 0
    assert_allclose(H_a, H_b, rtol=1e-10, atol=1e-12 * np.abs(H_b).max())
    g_c, H_c = (np.asarray(v) for v in curvature.map(40)(X, density.theta))
    assert_array_equal(H_c, H_a)
    assert_allclose(g_c, g_b, rtol=1e-10, atol=1e-12 * np.abs(g_b).max())


def test_without_factors_the_hessian_is_the_compositions(planar_demos):
    from negfb_control.policies import build_policy

    density = build_knot_densities(build_policy("poe", planar_demos).view(), knot_times(10))
    assert density.given_mask is None  # no factor: the mask plays no part
    _, hessian = knot_cost_derivatives(density, 1e-6)
    x = ca.SX.sym("x", 2)
    th = ca.SX.sym("theta", density.theta.shape[0])
    composition = ca.Function(
        "h", [x, th], [ca.hessian(-ca.log(density.function(x, th) + 1e-6), x)[0]]
    )
    X = np.random.default_rng(4).normal(size=(2, 10))
    assert_array_equal(
        np.asarray(hessian.map(10)(X, density.theta)),
        np.asarray(composition.map(10)(X, density.theta)),
    )


def test_the_knot_wise_gradient_and_hessian_are_casadis_own(planar_policy):
    view = planar_policy.view()
    fast = _the_nlp_functions(view, OptimiseConfig())
    former = _the_nlp_functions(view, OptimiseConfig(knot_hessian=False))
    n, d = fast[2], view.n_dims
    density = build_knot_densities(view, knot_times(n))
    par = nlp_parameters(view, density, view.grid.lower + 0.1, view.grid.upper - 0.1)
    rng = np.random.default_rng(5)
    for _ in range(4):
        z = rng.uniform(-1.0, 1.0, d * (n - 2)) * 0.8
        f_a, g_a = (np.asarray(v) for v in fast[0](z, par))
        f_b, g_b = (np.asarray(v) for v in former[0](z, par))
        assert_allclose(f_a, f_b, rtol=1e-14)
        assert_allclose(g_a, g_b, rtol=1e-9, atol=1e-12 * np.abs(g_b).max())
        h_a = np.asarray(ca.DM(fast[1](z, par, 1.0, [])).full())
        h_b = np.asarray(ca.DM(former[1](z, par, 1.0, [])).full())
        assert_allclose(h_a, h_b, rtol=1e-9, atol=1e-10 * np.abs(h_b).max())
        assert np.abs(np.diag(h_b)).max() > 0


@pytest.mark.parametrize("seed", [0, 1])
def test_plans_of_both_routes_agree_to_rounding(planar_scene, planar_policy, seed):
    from planners.generator import make_optimise_generator

    gen = make_optimise_generator(planar_scene, n_starts=3)
    former = make_optimise_generator(planar_scene, n_starts=3)
    former.problem = replace(
        former.problem, config=replace(former.problem.config, knot_hessian=False)
    )
    a = gen.generate(planar_policy, np.random.default_rng([seed, 9]))
    b = former.generate(planar_policy, np.random.default_rng([seed, 9]))
    assert a.ok and b.ok, (a.status, b.status)
    # the kept start may differ where starts reach the same optimum, their costs tied to the
    # last bits (here all three, within 1e-15): the kept costs agree, and so do the paths
    kept_a, kept_b = (p.stats["start_costs"][p.stats["chosen_start"]] for p in (a, b))
    assert kept_a == pytest.approx(kept_b, rel=1e-12, abs=0)
    span = float(np.max(planar_policy.grid.upper - planar_policy.grid.lower))
    assert_allclose(a.trajectory.x, b.trajectory.x, rtol=0, atol=1e-8 * span)


@pytest.mark.slow  # the Panda and two builds of its NLP: about 20 s
def test_the_franka_knot_wise_gradient_and_hessian_are_casadis_own():
    """The joint-space NLP's derivatives (policy through the FK, orientation, both smoothness
    terms, the goal constraint's curvature) against CasADi's derivatives of the whole path."""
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
    for knot_wise in (True, False):
        opt.config = replace(opt.config, knot_hessian=knot_wise)
        solvers[knot_wise], _ = opt._build(density, n, density.theta.shape[0])
    par = opt._parameters(view, density)
    rng = np.random.default_rng(0)
    for _ in range(2):
        z = (opt.q_start + rng.normal(0, 0.2, (n - 1, 7))).ravel()
        lam_g = rng.normal(0, 1, 3 + 7 * (n - 1))
        (f_a, g_a), (f_b, g_b) = (
            solvers[k].get_function("nlp_grad_f")(z, par) for k in (True, False)
        )
        assert_allclose(float(f_a), float(f_b), rtol=1e-14)
        g_b = np.asarray(g_b).ravel()
        assert_allclose(np.asarray(g_a).ravel(), g_b, rtol=0, atol=1e-12 * np.abs(g_b).max())
        h_a, h_b = (
            ca.DM(solvers[k].get_function("nlp_hess_l")(z, par, 0.7, lam_g)).full()
            for k in (True, False)
        )
        assert np.abs(h_b).max() > 0
        assert_allclose(h_a, h_b, rtol=0, atol=1e-12 * np.abs(h_b).max())
