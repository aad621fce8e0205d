"""The sample generator: both ends exact when a goal is given, and an exact FFBS draw."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.sampling import SampleConfig, SampleGenerator, walk_reach
from tests.conftest import ambiguous_demos

SMALL = PolicyConfig(n_steps=30, n_cells=24, n_components=4)


@pytest.mark.parametrize("seed", range(5))
def test_a_draw_starts_at_the_start_and_ends_at_the_goal(seed):
    demos = ambiguous_demos(np.random.default_rng(seed))
    policy = build_policy("poe", demos, SMALL)
    start, goal = np.array([0.0, 0.0]), np.array([10.0, 0.0])
    for smooth in (0.0, 1.5, 4.0):
        gen = SampleGenerator(start, SampleConfig(smooth_steps=smooth), goal=goal)
        x = gen.generate(policy, np.random.default_rng(seed)).trajectory.x
        assert_array_equal(x[0], start)
        assert_array_equal(x[-1], goal)
        assert np.all(np.isfinite(x))


def test_without_a_goal_the_end_is_drawn_from_the_policy(rng):
    policy = build_policy("poe", ambiguous_demos(rng), SMALL)
    ends = {
        tuple(
            SampleGenerator(np.zeros(2)).generate(policy, np.random.default_rng(s)).trajectory.x[-1]
        )
        for s in range(5)
    }
    assert len(ends) > 1  # jittered within the end cells, not pinned


class _TinyPolicy:
    """A 1-D policy over cells of width 1 (default: 5 cells over 4 phases, for the exact posterior by enumeration)."""

    def __init__(self, density: np.ndarray | None = None) -> None:
        from negfb_control.space import Grid

        if density is None:
            d = np.random.default_rng(3).uniform(0.05, 1.0, (4, 5))
            density = d / d.sum(axis=1, keepdims=True)
        n_phases, n_cells = density.shape
        self.grid = Grid(np.array([0.0]), np.array([float(n_cells)]), n_cells)
        self._density = density
        self.times = np.linspace(0, 1, n_phases)

    def density_grid(self):
        return self._density


def test_the_draw_conditioned_on_both_ends_is_the_exact_posterior():
    """Marginal of the cell at phase 1 and 2 against brute-force enumeration of every path."""
    import itertools

    policy = _TinyPolicy()
    s = 1.0
    start, goal = 0, 4
    weights, paths = [], []
    for mid in itertools.product(range(5), repeat=2):
        path = (start, *mid, goal)
        w = np.prod([policy._density[k, path[k]] for k in (1, 2)])
        steps = np.diff(path)
        # the walk is the Gaussian the forward filter applies, truncated at 3 sigma (3 cells)
        w *= np.prod(np.exp(-0.5 * steps**2 / s**2) * (np.abs(steps) <= walk_reach(s)))
        weights.append(w)
        paths.append(path)
    weights = np.array(weights) / np.sum(weights)
    exact = np.zeros((2, 5))
    for w, path in zip(weights, paths, strict=True):
        exact[0, path[1]] += w
        exact[1, path[2]] += w
    gen = SampleGenerator(
        np.array([0.5]), SampleConfig(step_sigma=s, smooth_steps=0.0), goal=np.array([4.5])
    )
    n = 4000
    counts = np.zeros((2, 5))
    for i in range(n):
        x = gen.generate(policy, np.random.default_rng(i)).trajectory.x[:, 0]
        cells = np.floor(x).astype(int)
        assert cells[0] == start and cells[-1] == goal
        counts[0, cells[1]] += 1
        counts[1, cells[2]] += 1
    sd = np.sqrt(exact * (1 - exact) / n)
    assert np.all(np.abs(counts / n - exact) <= 4 * sd + 1e-9)


def _drawn_cells(gen: SampleGenerator, policy, seed: int) -> np.ndarray:
    """The cells of a draw without time smoothing (its points are the cells, jittered)."""
    x = gen.generate(policy, np.random.default_rng(seed)).trajectory.x
    return policy.grid.cell_indices(x)


@pytest.mark.parametrize("step_sigma", [0.5, 1.2])
def test_every_step_of_a_draw_is_one_the_walk_can_take(step_sigma):
    policy = build_policy("poe", ambiguous_demos(np.random.default_rng(2)), SMALL)
    cfg = SampleConfig(step_sigma=step_sigma, smooth_steps=0.0)
    gen = SampleGenerator(np.array([0.0, 0.0]), cfg, goal=np.array([10.0, 0.0]))
    for seed in range(20):
        cells = _drawn_cells(gen, policy, seed)
        assert np.abs(np.diff(cells, axis=0)).max() <= walk_reach(step_sigma)


def test_out_of_the_walks_reach_the_step_draws_the_nearest_mass():
    # phase 2 puts all its mass 10 cells beyond any of phase 1's (at 0 and 5), so the forward
    # pass follows the policy alone there; the backward step from the goal's cell then finds no
    # mass within the walk's reach (2 cells) and weighs every cell by the untruncated walk:
    # cell 5, exp(-200) against exp(-450) for cell 0, rather than either at random
    density = np.zeros((3, 20))
    density[:2, [0, 5]] = 0.5
    density[2, 15] = 1.0
    policy = _TinyPolicy(density)
    cfg = SampleConfig(smooth_steps=0.0, pin_start=False)
    gen = SampleGenerator(None, cfg, goal=np.array([15.5]))
    for seed in range(30):
        assert _drawn_cells(gen, policy, seed)[:, 0].tolist() == [5, 5, 15]
