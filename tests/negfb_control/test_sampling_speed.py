"""The draw's speed-ups change no number: a plain FFBS draw (reproduced here, every cell
weighed one by one) against ``SampleGenerator.generate``, and the index step against numpy's
``Generator.choice``.

- the forward pass is kept for the policy's view (the starts of one plan share it) and
  recomputed when the policy learns;
- the backward step weighs the cells the walk reaches from the next cell (the forward
  pass's Gaussian, truncated at ``WALK_TRUNCATE`` widths per axis), read as the window at
  the next cell of one kernel over every offset, and every cell by the untruncated walk
  where none of them has mass;
- one index is drawn by :func:`negfb_control.sampling.categorical`, ``choice`` without its
  checks.

The reference sums a step's weights over the whole grid, the generator over the walk's
reach: their totals may differ in the last bit, which moves a drawn cell only when a
uniform falls within that of a boundary of the cumulative weights (about 1e-16 per step).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from scipy.ndimage import gaussian_filter, gaussian_filter1d

from negfb_control.data import Trajectory
from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.sampling import SampleConfig, SampleGenerator, categorical, walk_reach
from tests.conftest import ambiguous_demos


def _reference_generate(gen: SampleGenerator, policy, rng) -> np.ndarray:
    """FFBS written plainly: the forward pass recomputed, every cell's weight computed (the points only)."""
    grid, density = policy.grid, policy.density_grid()
    n_steps, shape, s = density.shape[0], grid.shape, gen.config.step_sigma
    filtered = np.empty_like(density)
    alpha = density[0].copy()
    if gen.config.pin_start and gen.start is not None:
        alpha = np.zeros(grid.n_cells)
        alpha[grid.flat_indices(gen.start[None])[0]] = 1.0
    filtered[0] = alpha / alpha.sum()
    for k in range(1, n_steps):
        predicted = gaussian_filter(
            filtered[k - 1].reshape(shape), s, mode="constant", truncate=3.0
        ).ravel()  # the walk truncated at 3 widths, as scipy does
        alpha = predicted * density[k]
        total = alpha.sum()
        if not total > 0:
            alpha, total = density[k].copy(), density[k].sum()
        filtered[k] = alpha / total
    cells = np.empty((n_steps, grid.n_dims), dtype=int)
    if gen.goal is not None:
        cells[-1] = grid.cell_indices(gen.goal[None])[0]
    else:
        cells[-1] = np.unravel_index(rng.choice(grid.n_cells, p=filtered[-1]), shape)
    all_idx = np.indices(shape).reshape(grid.n_dims, -1).T
    for k in range(n_steps - 2, -1, -1):
        offsets = all_idx - cells[k + 1]
        untruncated = filtered[k] * np.exp(-0.5 * np.sum(offsets**2, axis=1) / s**2)
        # the same walk as the forward pass's: no step longer than its radius on any axis
        weights = untruncated * (np.abs(offsets).max(axis=1) <= walk_reach(s))
        if not weights.sum() > 0:  # out of the walk's reach: the untruncated walk
            weights = untruncated
        total = weights.sum()
        p = weights / total if total > 0 else filtered[k]
        cells[k] = np.unravel_index(rng.choice(grid.n_cells, p=p), shape)
    points = grid.lower + (cells + rng.uniform(0.0, 1.0, size=cells.shape)) * grid.cell_size
    if gen.start is not None:
        points[0] = gen.start
    if gen.goal is not None:
        points[-1] = gen.goal
    if gen.config.smooth_steps > 0:
        head, tail = points[0].copy(), points[-1].copy()
        points = gaussian_filter1d(points, gen.config.smooth_steps, axis=0, mode="nearest")
        decay = np.exp(-np.arange(n_steps) / max(gen.config.smooth_steps, 1e-9))
        if gen.start is not None:
            points += decay[:, None] * (head - points[0])
        if gen.goal is not None:
            points += decay[::-1, None] * (tail - points[-1])
        if gen.start is not None:
            points[0] = gen.start
        if gen.goal is not None:
            points[-1] = gen.goal
    return points


@pytest.mark.parametrize("dims", [2, 3])
def test_draws_are_the_plain_ffbs_draws_before_and_after_learning(dims):
    demos = ambiguous_demos(np.random.default_rng(dims))
    if dims == 3:  # lift the demonstrations into 3-D with a spread in z
        from negfb_control.data import DemoSet

        z = np.random.default_rng(1)
        demos = DemoSet(
            tuple(
                Trajectory(d.t, np.column_stack([d.x, z.normal(0, 0.3) + 0 * d.t]))
                for d in demos.demos
            )
        )
    policy = build_policy(
        "poe", demos, PolicyConfig(n_steps=30, n_cells=16 if dims == 3 else 32, n_components=4)
    )
    start = policy.positive.conditional(policy.times[:1]).moment()[0][0]
    for goal in (None, policy.positive.conditional(policy.times[-1:]).moment()[0][0]):
        gen = SampleGenerator(start, SampleConfig(), goal=goal)
        for learned in range(3):
            for seed in range(3):  # the later draws reuse the kept forward pass
                ours = gen.generate(policy, np.random.default_rng([seed, learned])).trajectory.x
                assert_array_equal(
                    ours, _reference_generate(gen, policy, np.random.default_rng([seed, learned]))
                )
            policy.add_failure(Trajectory(policy.times, ours))


def test_the_kept_forward_pass_is_read_only_and_belongs_to_one_view():
    policy = build_policy(
        "poe", ambiguous_demos(np.random.default_rng(0)), PolicyConfig(n_steps=30, n_cells=24)
    )
    gen = SampleGenerator(np.zeros(2))
    gen.generate(policy, np.random.default_rng(0))
    kept = gen._kept_pass[2]
    assert not kept.flags.writeable
    gen.generate(policy, np.random.default_rng(1))
    assert gen._kept_pass[2] is kept
    policy.add_failure(gen.generate(policy, np.random.default_rng(2)).trajectory)
    gen.generate(policy, np.random.default_rng(3))
    assert gen._kept_pass[2] is not kept


def test_categorical_draws_what_choice_draws_from_the_same_stream():
    g = np.random.default_rng(11)
    ours, numpy_choice = np.random.default_rng(4), np.random.default_rng(4)
    for _ in range(500):
        n = int(g.integers(1, 5000))
        p = g.random(n) ** 6
        p[g.random(n) < 0.4] = 0.0
        if p.sum() == 0:
            p[0] = 1.0
        p /= p.sum()
        assert categorical(ours, p) == numpy_choice.choice(n, p=p)
    assert ours.random() == numpy_choice.random()  # the same number of uniforms consumed
