"""The discretised policy space: ``n_steps`` phases times a regular grid of cells.

The policy is normalised per phase over this grid. Bounds come from the
positive demonstrations (their bounding box, widened by ``margin`` of its extent on each
side), never from the obstacles, which the learner does not see. Cells are indexed in C
order (the first axis slowest); ``centres`` has shape (n_cells_total, n_dims).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet

__all__ = ["Grid", "grid_from_demos", "BOUNDARY_NUDGE"]

#: Cells: how far below a cell boundary a point still counts as on it (see ``Grid.cell_indices``).
BOUNDARY_NUDGE = 1e-9


@dataclass(frozen=True)
class Grid:
    """A regular grid over the box [lower, upper] with ``n_per_axis`` cells on every axis."""

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    n_per_axis: int

    def __post_init__(self) -> None:
        if self.n_per_axis < 2:
            raise ValueError(f"a grid needs at least 2 cells per axis, got {self.n_per_axis}")
        if np.any(self.upper <= self.lower):
            raise ValueError("grid upper bounds must exceed lower bounds")

    @property
    def n_dims(self) -> int:
        """Number of axes of the grid."""
        return len(self.lower)

    @property
    def shape(self) -> tuple[int, ...]:
        """Cells per axis as an array shape: ``(n_per_axis,) * n_dims``."""
        return (self.n_per_axis,) * self.n_dims

    @property
    def n_cells(self) -> int:
        """Total number of cells, ``n_per_axis ** n_dims``."""
        return self.n_per_axis**self.n_dims

    @property
    def cell_size(self) -> NDArray[np.float64]:
        """Edge length of a cell along each axis, shape (n_dims,), in scene units."""
        return (self.upper - self.lower) / self.n_per_axis

    @cached_property
    def axes(self) -> list[NDArray[np.float64]]:
        """Cell-centre coordinates along each axis."""
        return [
            self.lower[j] + (np.arange(self.n_per_axis) + 0.5) * self.cell_size[j]
            for j in range(self.n_dims)
        ]

    @cached_property
    def centres(self) -> NDArray[np.float64]:
        """Centres of all cells in C order, shape (n_cells, n_dims), in scene units."""
        mesh = np.meshgrid(*self.axes, indexing="ij")
        return np.column_stack([m.ravel() for m in mesh])

    def cell_indices(self, points: NDArray[np.float64]) -> NDArray[np.int_]:
        """Multi-indices (n, n_dims) of the cells holding ``points``, clipped to the grid.

        A point on a cell boundary belongs to the upper cell, decided with a margin of
        ``BOUNDARY_NUDGE`` cells rather than by rounding: the demonstrations' extreme points
        (the start, the goal) lie exactly on boundaries of grids built from their bounding
        box (a 30-cell grid with a margin of 0.25 puts them 5 cells in), and rounding would
        decide their cell differently in other units.
        """
        idx = np.floor(
            (np.atleast_2d(points) - self.lower) / self.cell_size + BOUNDARY_NUDGE
        ).astype(int)
        return np.clip(idx, 0, self.n_per_axis - 1)

    def flat_indices(self, points: NDArray[np.float64]) -> NDArray[np.int_]:
        """Flat (C-order) cell indices (n,) of ``points``."""
        return np.ravel_multi_index(tuple(self.cell_indices(points).T), self.shape)

    def with_resolution(self, n_per_axis: int) -> Grid:
        """The same box with ``n_per_axis`` cells on every axis."""
        return Grid(self.lower, self.upper, n_per_axis)


def grid_from_demos(demos: DemoSet, n_per_axis: int, margin: float = 0.25) -> Grid:
    """The demonstrations' bounding box widened by ``margin`` of the largest extent on every side.

    The widening uses the largest extent on every axis, so that a flat axis (all
    demonstrations at one height, say) still gets room to move.
    """
    pts = np.vstack([d.x for d in demos.demos])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = margin * max(float(np.max(hi - lo)), 1e-9)
    return Grid(lo - pad, hi + pad, n_per_axis)
