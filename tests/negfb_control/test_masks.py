"""The consensus mask and the selections."""

from __future__ import annotations

import numpy as np
import pytest

from negfb_control.data import DemoSet, Trajectory
from negfb_control.masks import Mask, consensus_mask, select_region
from negfb_control.space import Grid


def _line(y0: float, y1: float) -> Trajectory:
    t = np.linspace(0, 1, 5)
    return Trajectory(t, np.column_stack([10 * t, y0 + (y1 - y0) * t]))


def test_cells_crossed_by_more_than_the_threshold_are_protected():
    grid = Grid(np.array([0.0, -5.0]), np.array([10.0, 5.0]), 10)
    demos = DemoSet((_line(0.5, 0.5), _line(0.5, 0.5), _line(-3.5, -3.5)))
    mask = consensus_mask(demos, grid, 50.0)
    row_shared, row_alone = 5, 1  # y in [0, 1) and y in [-4, -3)
    assert mask.protected[:, row_shared].all()  # 2 of 3 > 50 %
    assert not mask.protected[:, row_alone].any()  # 1 of 3 is not
    assert mask.protected.sum() == 10
    assert not consensus_mask(demos, grid, 70.0).protected.any()


def test_no_crossed_cell_is_missed_between_distant_samples():
    grid = Grid(np.array([0.0, 0.0]), np.array([10.0, 10.0]), 20)
    t = np.array([0.0, 1.0])
    demo = Trajectory(t, np.array([[0.1, 0.1], [9.9, 9.9]]))  # two samples, a long diagonal
    mask = consensus_mask(DemoSet((demo,)), grid, 0.0)
    assert all(mask.protected[i, i] for i in range(20))


def test_selections():
    failure = _line(0.0, 0.0).resampled(60)
    assert select_region(failure, "none").n_steps == 60
    assert select_region(failure, "central").n_steps == 40
    manual = select_region(failure, "manual", manual_range=(10, 20))
    assert manual.n_steps == 10 and manual.t[0] == failure.t[10]
    grid = Grid(np.array([0.0, -5.0]), np.array([10.0, 5.0]), 10)
    mask = consensus_mask(DemoSet((_line(0.5, 0.5).segment(0, 3),)), grid, 0.0)  # protects x < 5.5
    kept = select_region(failure, "mask", mask)
    assert np.all(kept.x[:, 0] >= 5.0)


def test_the_cell_average_of_mu_is_the_protected_area_each_cell_leaves():
    """Exact against a fine supersampling of mu, on a grid whose cells straddle the mask's."""
    rng = np.random.default_rng(3)
    for n_dims, n_grid in ((2, 7), (3, 5)):
        box = Grid(np.zeros(n_dims), np.r_[2.0, 1.0, 3.0][:n_dims], 3)
        mask = Mask(box, rng.uniform(size=box.shape) < 0.5, 50.0)
        fine = box.with_resolution(
            n_grid * 3 * 8
        )  # every cell of both grids is whole cells of this one
        mu_fine = mask.mu(fine.centres).reshape(fine.shape)
        k = 3 * 8
        expected = mu_fine.reshape(*[s for _ in range(n_dims) for s in (n_grid, k)]).mean(
            axis=tuple(range(1, 2 * n_dims, 2))
        )
        np.testing.assert_allclose(
            mask.cell_average(box.with_resolution(n_grid)), expected.ravel(), atol=1e-12
        )
        np.testing.assert_array_equal(
            mask.cell_average(box), 1.0 - mask.protected.ravel()
        )  # its own grid: mu itself
    with pytest.raises(ValueError, match="box"):
        mask.cell_average(Grid(np.zeros(3), np.ones(3), 4))


def test_the_blurred_mask_tends_to_mu_and_its_gradient_is_exact():
    rng = np.random.default_rng(5)
    for n_dims in (2, 3):
        box = Grid(np.zeros(n_dims), np.r_[2.0, 1.0, 3.0][:n_dims], 6)
        mask = Mask(box, rng.uniform(size=box.shape) < 0.4, 50.0)
        # cell centres: a sharp blur gives mu itself
        np.testing.assert_allclose(
            mask.blurred_mu(box.centres, 1e-3)[0], mask.mu(box.centres), atol=1e-12
        )
        x = box.lower + rng.uniform(size=(40, n_dims)) * (box.upper - box.lower)
        mu, grad = mask.blurred_mu(x, 0.5)
        assert np.all((mu >= -1e-12) & (mu <= 1 + 1e-12))
        h = 1e-6
        for j in range(n_dims):
            e = np.zeros(n_dims)
            e[j] = h
            fd = (mask.blurred_mu(x + e, 0.5)[0] - mask.blurred_mu(x - e, 0.5)[0]) / (2 * h)
            np.testing.assert_allclose(grad[:, j], fd, atol=1e-6)
        # far outside the box nothing is protected
        np.testing.assert_allclose(mask.blurred_mu(box.upper[None] + 10.0, 0.5)[0], 1.0)
