"""The mask mu and the selection of the failed region (the paper, Sec. III).

The mask is the paper's "ant colony" consensus: the space is cut into cells (30 per axis
by default); a cell through which more than ``threshold`` percent of the positive
demonstrations pass is protected (mu = 0), every other cell has mu = 1. It is computed
once from the demonstrations and stored as one bit per cell.

A demonstration "passes through" every cell its polyline crosses: it is resampled so that
consecutive points are at most a quarter of a cell apart on every axis, so no crossed cell
is missed.

Selections say which part of a failed trajectory the avoidance expert learns from:

- ``mask``: the samples in unprotected cells (and mu multiplies the factor, so the
  expert's tails never reach protected cells either);
- ``central``: drop the first and last sixth of the trajectory (mu = 1 everywhere);
- ``none``: the whole trajectory (mu = 1);
- ``manual``: an index range ``[start, stop)`` (mu = 1), as chosen by a person.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet, Trajectory
from negfb_control.space import Grid

__all__ = ["Mask", "consensus_mask", "select_region", "SELECTIONS", "MASK_THRESHOLD", "MASK_BLUR"]

SELECTIONS = ("mask", "central", "none", "manual")
#: The default threshold (percent): a cell more than a tenth of the demonstrations cross is
#: protected, so with fewer than ten demonstrations every cell one of them crosses. The
#: failure that feedback corrects, the average of the behaviours, lies between them, off
#: the cells they cross; what the paper's 50 % leaves unprotected are the cells of a single
#: behaviour, which an avoidance expert as wide as the demonstrations' disagreement then
#: carves away (most on a course of many ways through, like the slalom, where each way has
#: one demonstration). Chosen among 10, 25 and 50 % on the tuning family of generated
#: scenes, gate courses included (docs/tuning.md); a tenth rather than none, so that one
#: stray demonstration among many does not protect its cells alone.
MASK_THRESHOLD = 10.0
#: Width (mask cells) of the blur of mu where a density must be differentiable: the
#: estimators' ``log_density`` here, and the ``optimise`` generator's ``mask_sigma``.
MASK_BLUR = 0.5


@dataclass(frozen=True)
class Mask:
    """``protected`` is a boolean array of the grid's shape; mu = 1 - protected."""

    grid: Grid
    protected: NDArray[np.bool_]
    threshold: float

    def mu(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """The mask value mu at ``points`` (n, n_dims), shape (n,): 0 in protected cells, else 1."""
        flat = self.grid.flat_indices(points)
        return 1.0 - self.protected.ravel()[flat].astype(float)

    def cell_average(self, grid: Grid) -> NDArray[np.float64]:
        """The mean of mu over each cell of ``grid`` (same box, any resolution): shape (n_cells,).

        Exact, from the overlap of the two grids' intervals per axis. Sampling mu at the
        cells' centres instead makes a cell that straddles a protected cell's edge all or
        nothing, and on a 64-cell grid over a 30-cell mask that alone shifted the
        normaliser of pi* by 7 %.
        """
        if not (
            np.allclose(grid.lower, self.grid.lower) and np.allclose(grid.upper, self.grid.upper)
        ):
            raise ValueError("the grid must span the mask's box")
        weights = []
        for j in range(grid.n_dims):
            a = np.linspace(grid.lower[j], grid.upper[j], grid.n_per_axis + 1)
            b = np.linspace(self.grid.lower[j], self.grid.upper[j], self.grid.n_per_axis + 1)
            overlap = np.clip(
                np.minimum(a[1:, None], b[None, 1:]) - np.maximum(a[:-1, None], b[None, :-1]),
                0,
                None,
            )
            weights.append(
                overlap / overlap.sum(axis=1, keepdims=True)
            )  # (n_grid, n_mask) per axis
        free = 1.0 - self.protected.astype(float)
        for j, w in enumerate(weights):  # contract axis j of the mask with its weights
            free = np.moveaxis(np.tensordot(w, free, axes=([1], [j])), 0, j)
        return free.ravel()

    def blurred_mu(
        self, points: NDArray[np.float64], sigma_cells: float = MASK_BLUR
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mu with the protected cells blurred by a Gaussian of ``sigma_cells`` cells, and its gradient.

        mu_s(x) = 1 - sum_c prod_j [Phi((x_j - lo_cj) / s_j) - Phi((x_j - hi_cj) / s_j)] over
        the protected cells c (disjoint, so mu_s stays in [0, 1]), in closed form and
        separable: a sum over the cells of products per axis. It is what a gradient-based
        optimiser needs of mu, which is a step at every protected edge; the CasADi form
        the ``optimise`` generator uses is ``planners.density.smooth_mask``.

        Returns
        -------
        (ndarray (n,), ndarray (n, n_dims))
            mu_s at ``points`` (n, n_dims) and its gradient.
        """
        from scipy.special import erf

        x = np.atleast_2d(np.asarray(points, dtype=float))
        grid = self.grid
        s = max(float(sigma_cells), 1e-3) * grid.cell_size * np.sqrt(2.0)
        phi, dphi = [], []
        for j in range(grid.n_dims):
            edges = grid.lower[j] + np.arange(grid.n_per_axis + 1) * grid.cell_size[j]
            u = (x[:, j : j + 1] - edges[None, :]) / s[j]  # (n, n_cells + 1)
            phi.append(0.5 * (erf(u[:, :-1]) - erf(u[:, 1:])))
            g = np.exp(-(u**2)) / (np.sqrt(np.pi) * s[j])
            dphi.append(g[:, :-1] - g[:, 1:])
        bits = self.protected.astype(float)
        letters = "ijk"[: grid.n_dims]
        spec = ",".join(f"n{c}" for c in letters) + f",{letters}->n"
        protected = np.einsum(spec, *phi, bits)
        grad = np.column_stack(
            [
                np.einsum(spec, *[dphi[a] if a == j else phi[a] for a in range(grid.n_dims)], bits)
                for j in range(grid.n_dims)
            ]
        )
        return 1.0 - protected, -grad

    def nbytes(self) -> int:
        """Stored size: one bit per cell, packed."""
        return int(np.packbits(self.protected.ravel()).nbytes)

    def to_arrays(self) -> dict[str, NDArray]:
        """The protected bits, packed, and the mask grid's cells per axis."""
        return {
            "mask_bits": np.packbits(self.protected.ravel()),
            "mask_n": np.array(self.grid.n_per_axis),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray], grid: Grid, threshold: float) -> Mask:
        """The mask that :meth:`to_arrays` wrote, on ``grid``'s box at its own resolution."""
        mgrid = grid.with_resolution(int(arrays["mask_n"]))
        bits = np.unpackbits(np.asarray(arrays["mask_bits"], np.uint8))[: mgrid.n_cells].astype(
            bool
        )
        return cls(mgrid, bits.reshape(mgrid.shape), threshold)


def _visited_cells(x: NDArray[np.float64], grid: Grid) -> NDArray[np.int_]:
    steps = np.abs(np.diff(x, axis=0)) / (0.25 * grid.cell_size)
    n_sub = np.maximum(1, np.ceil(steps.max(axis=1)).astype(int))
    pts = [x[:1]]
    for k, m in enumerate(n_sub):
        s = (np.arange(1, m + 1) / m)[:, None]
        pts.append(x[k] + s * (x[k + 1] - x[k]))
    return np.unique(grid.flat_indices(np.vstack(pts)))


def consensus_mask(demos: DemoSet, grid: Grid, threshold: float) -> Mask:
    """Protect the cells crossed by more than ``threshold`` percent of the demonstrations."""
    if not 0.0 <= threshold <= 100.0:
        raise ValueError(f"threshold is a percentage in [0, 100], got {threshold}")
    counts = np.zeros(grid.n_cells, dtype=int)
    for d in demos.demos:
        counts[_visited_cells(d.x, grid)] += 1
    protected = counts > (threshold / 100.0) * len(demos)
    return Mask(grid, protected.reshape(grid.shape), float(threshold))


def select_region(
    failure: Trajectory,
    selection: str,
    mask: Mask | None = None,
    manual_range: tuple[int, int] | None = None,
) -> Trajectory:
    """The part of ``failure`` to learn the avoidance expert from (may be empty)."""
    n = failure.n_steps
    if selection == "none":
        return failure
    if selection == "central":
        return failure.segment(n // 6, n - n // 6)
    if selection == "manual":
        if manual_range is None:
            raise ValueError("manual selection needs an index range")
        start, stop = manual_range
        if not 0 <= start < stop <= n:
            raise ValueError(
                f"manual range [{start}, {stop}) is outside the trajectory's {n} samples"
            )
        return failure.segment(start, stop)
    if selection == "mask":
        if mask is None:
            raise ValueError("mask selection needs a mask")
        keep = mask.mu(failure.x) > 0
        return Trajectory(failure.t[keep], failure.x[keep], failure.label)
    raise ValueError(f"unknown selection {selection!r}; expected one of {', '.join(SELECTIONS)}")
