"""The ``sample`` generator: a temporally coherent draw from pi* on the grid (the paper's).

The path is a draw from the hidden-Markov chain whose states are the grid cells, whose
emission at phase t_k is the policy's density pi*(cell | t_k), and whose transition is a
Gaussian random walk of ``step_sigma`` cells per axis between successive phases:

    p(c_0..c_T) ~ delta(c_0 = start) prod_k pi*(c_k | t_k) prod_k N(c_k - c_{k-1}; 0, s^2 I)

drawn exactly by forward filtering, backward sampling (FFBS; Frühwirth-Schnatter 1994,
Carter & Kohn 1994). The walk is the Gaussian truncated at :data:`WALK_TRUNCATE` widths per
axis (a step of at most :func:`walk_reach` cells), as ``scipy.ndimage.gaussian_filter``
applies it: the forward pass blurs the filtered density with that separable kernel, so one
step costs O(n_cells); the backward pass draws one cell per phase among the (2 r + 1)^d
cells the walk reaches from the next phase's cell, the same chain, so one step costs
O(r^d). Where the filtered density has no mass within reach of that cell (the forward
pass found the policy and the walk apart there and followed the policy alone, or the goal's
cell lies off the filtered density), the step weighs every cell by the untruncated Gaussian
instead, which draws the nearest mass. (Until
0.9.0 every step weighed every cell by the untruncated Gaussian: a few jumps the forward
pass never allows, at step_sigma = 1 in about one draw in ten, and O(n_cells) a step.)
Each cell is turned into a point by uniform jitter within it, the point sequence is
smoothed along time with a Gaussian of ``smooth_steps`` phases (so the path is
differentiable at the cell scale), and the first sample is the start.

Given a ``goal``, the draw is conditioned on the end as on the start: the backward pass
starts from the goal's cell (FFBS conditioned on c_T = goal cell is exactly the backward
pass from that cell), the last sample is the goal, and the smoothing's offsets are blended
out at both ends. Every demonstration ends at the goal, so a policy that reaches it must
not miss it by a jittered grid cell. The ``optimise`` generator draws its initial guess
without a goal and pins both ends itself.

Resolution rule (the defaults), with no per-task setting. The walk sets the path's
roughness: alone it moves a path by s sqrt(m) cells per axis in m phases. A corridor a few
cells wide (the slalom's gaps are 2.7 cells at 64 cells per axis; a post takes about 10
phases to pass) is wandered across at s = 1 (3.2 cells in 10 phases) but not at s = 0.5
(1.6 cells). Smaller is not better: a unit step costs exp(-1 / (2 s^2)) against staying,
e^-2 at s = 0.5 but e^-8 at s = 0.25, and the walk then outweighs the policy. The time
smoothing (sigma = 3 phases) averages the cell jitter out. The walk is set in cells, so it
follows the grid, which follows the demonstrations: the rule is scale-free. On the tuning
family of generated scenes (50 trials per kind, PoE, cycle 5), s = 1 with sigma = 1.5 gave
90 % (2-D) and 56 % (3-D); s = 0.5 with sigma = 3 gave 92 % and 74 % (docs/tuning.md).
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter, gaussian_filter1d

from negfb_control.data import Trajectory
from negfb_control.interfaces import Plan, Policy
from negfb_control.settings import MAX_WIDTH, SampleConfig
from negfb_control.space import Grid

__all__ = [
    "SampleConfig",
    "SampleGenerator",
    "MAX_WIDTH",
    "WALK_TRUNCATE",
    "categorical",
    "walk_reach",
]

#: The walk's Gaussian is cut at this many widths per axis (``gaussian_filter``'s ``truncate``).
WALK_TRUNCATE = 3.0


def walk_reach(step_sigma: float) -> int:
    """The longest step of the walk per axis, cells: ``gaussian_filter``'s radius for the width."""
    return int(WALK_TRUNCATE * step_sigma + 0.5)


class SampleGenerator:
    """Draws a trajectory from a grid policy with FFBS; satisfies ``interfaces.Generator``."""

    name = "sample"

    def __init__(
        self,
        start: NDArray[np.float64] | None,
        config: SampleConfig | None = None,
        goal: NDArray[np.float64] | None = None,
    ) -> None:
        self.start = None if start is None else np.asarray(start, dtype=float)
        self.goal = None if goal is None else np.asarray(goal, dtype=float)
        self.config = config or SampleConfig()
        self._kept_pass: tuple[Any, tuple, NDArray[np.float64]] | None = None
        self._kernels: dict[tuple, NDArray[np.float64]] = {}

    def generate(self, policy: Policy, rng: np.random.Generator) -> Plan:
        """One FFBS draw from ``policy``'s grid density (see the module docstring)."""
        grid = policy.grid
        density = policy.density_grid()  # (T, n_cells)
        n_steps = density.shape[0]
        shape = grid.shape
        s = self.config.step_sigma
        filtered = self._filtered(policy, density)
        cells = np.empty((n_steps, grid.n_dims), dtype=int)
        if (
            self.goal is not None
        ):  # conditioned on the end: the backward pass starts at the goal's cell
            cells[-1] = grid.cell_indices(self.goal[None])[0]
        else:
            cells[-1] = np.unravel_index(categorical(rng, filtered[-1]), shape)
        # the cells the walk reaches from the next phase's cell, then (apart) every cell, unless
        # the reach already spans the grid
        reach = tuple(min(walk_reach(s), n - 1) for n in shape)
        whole = tuple(n - 1 for n in shape)
        extents = (reach,) if reach == whole else (reach, whole)
        cell = tuple(int(c) for c in cells[-1])
        for k in range(n_steps - 2, -1, -1):
            cell = self._backward_step(filtered[k].reshape(shape), cell, extents, rng)
            cells[k] = cell
        points = grid.lower + (cells + rng.uniform(0.0, 1.0, size=cells.shape)) * grid.cell_size
        if self.start is not None:
            points[0] = self.start
        if self.goal is not None:
            points[-1] = self.goal
        if self.config.smooth_steps > 0:
            head, tail = points[0].copy(), points[-1].copy()
            points = gaussian_filter1d(points, self.config.smooth_steps, axis=0, mode="nearest")
            decay = np.exp(-np.arange(n_steps) / max(self.config.smooth_steps, 1e-9))
            if self.start is not None:
                # keep the start exact: blend the smoothing's offset out over the first steps
                points += decay[:, None] * (head - points[0])
            if self.goal is not None:  # and the goal, over the last steps
                points += decay[::-1, None] * (tail - points[-1])
            if self.start is not None:
                points[0] = self.start
            if self.goal is not None:
                points[-1] = self.goal
        return Plan(Trajectory(policy.times.copy(), points), stats={"generator": self.name})

    def _backward_step(
        self,
        filtered: NDArray[np.float64],
        next_cell: tuple[int, ...],
        extents: tuple[tuple[int, ...], ...],
        rng: np.random.Generator,
    ) -> tuple[int, ...]:
        """One backward draw: a cell with weight ``filtered`` (the grid's shape) times the walk to ``next_cell``.

        The walk's weight from the cell ``c`` drawn at the next phase, exp(-|i - c|^2 / (2
        s^2)), is the window at ``c`` of one kernel over every offset up to an extent
        (:meth:`_walk_kernel`): a view, no distances computed per phase, the same numbers
        as computing them cell by cell. The extents are tried in turn (the walk's reach,
        then the whole grid); with no weight in any, the filtered density alone. The index
        arithmetic is on Python integers: on a window of a few cells, numpy's calls would
        cost more than the weights.
        """
        shape = filtered.shape
        for extent in extents:
            lower = [max(c - h, 0) for c, h in zip(next_cell, extent, strict=True)]
            upper = [min(c + h + 1, n) for c, h, n in zip(next_cell, extent, shape, strict=True)]
            window = tuple(map(slice, lower, upper))
            offsets = tuple(
                slice(lo - c + h, hi - c + h)
                for lo, hi, c, h in zip(lower, upper, next_cell, extent, strict=True)
            )
            weights = filtered[window] * self._walk_kernel(extent)[offsets]
            total = weights.sum()
            if total > 0:
                return _unravel(categorical(rng, (weights / total).ravel()), weights.shape, lower)
        return _unravel(categorical(rng, filtered.ravel()), shape, [0] * len(shape))

    def _walk_kernel(self, extent: tuple[int, ...]) -> NDArray[np.float64]:
        """The walk's weight of every cell offset up to ``extent`` per axis, ``(2 h + 1, ...)``, kept.

        Entry ``o + h`` is ``exp(-|o|^2 / (2 s^2))``, taken from a table of the integer
        squared distances, so every weight is the one computed cell by cell.
        """
        step_sigma = self.config.step_sigma
        key = (extent, step_sigma)
        if key not in self._kernels:
            walk = np.exp(-0.5 * np.arange(int(sum(h**2 for h in extent)) + 1) / step_sigma**2)
            d2 = np.zeros([2 * h + 1 for h in extent], dtype=int)
            for j, h in enumerate(extent):
                offsets = np.arange(-h, h + 1) ** 2
                d2 += offsets.reshape([-1 if i == j else 1 for i in range(len(extent))])
            kernel = walk[d2]
            kernel.setflags(write=False)
            self._kernels[key] = kernel
        return self._kernels[key]

    def _filtered(self, policy: Policy, density: NDArray[np.float64]) -> NDArray[np.float64]:
        """The forward pass: the filtered density per phase, (n_steps, n_cells).

        It depends on the policy, the start and the walk alone, not on the draw, so it is
        kept for the policy's current view: the starts of one plan, and every plan until
        the policy learns, share one pass.
        """
        view = (
            policy.view() if hasattr(policy, "view") else None
        )  # a bare grid policy: nothing to key on
        key = (
            None if self.start is None else self.start.tobytes(),
            self.config.step_sigma,
            self.config.pin_start,
        )
        kept = self._kept_pass
        if (
            view is not None
            and kept is not None
            and kept[0]() is view
            and kept[1] == key
            and view.density is density
        ):
            return kept[2]
        filtered = _forward_pass(
            density,
            policy.grid,
            self.start if self.config.pin_start else None,
            self.config.step_sigma,
        )
        filtered.setflags(write=False)
        if view is not None:
            self._kept_pass = (weakref.ref(view), key, filtered)
        return filtered


def _unravel(index: int, shape: tuple[int, ...], offset: list[int]) -> tuple[int, ...]:
    """The cell (``offset`` plus the multi-index) of a flat C-order ``index`` into ``shape``."""
    cell = []
    for n, lo in zip(reversed(shape), reversed(offset), strict=True):
        index, i = divmod(index, n)
        cell.append(lo + i)
    return tuple(reversed(cell))


def categorical(rng: np.random.Generator, p: NDArray[np.float64]) -> int:
    """One index drawn with probabilities ``p`` (non-negative, summing to 1).

    numpy's ``Generator.choice(len(p), p=p)`` without its checks of ``p`` (half of a
    draw's backward pass): the same inverse-CDF step on one uniform, so the same index from
    the same stream (``tests/negfb_control/test_sampling_speed.py`` compares the two).
    """
    cdf = np.cumsum(p)
    cdf /= cdf[-1]
    return int(cdf.searchsorted(rng.random(), side="right"))


def _forward_pass(
    density: NDArray[np.float64], grid: Grid, start: NDArray[np.float64] | None, step_sigma: float
) -> NDArray[np.float64]:
    """FFBS's forward filtering: alpha_k = N_s * alpha_{k-1} . pi*(. | t_k), normalised per phase."""
    shape = grid.shape
    filtered = np.empty_like(density)
    alpha = density[0].copy()
    if start is not None:
        alpha = np.zeros(grid.n_cells)
        alpha[grid.flat_indices(start[None])[0]] = 1.0
    filtered[0] = alpha / alpha.sum()
    for k in range(1, density.shape[0]):
        predicted = gaussian_filter(
            filtered[k - 1].reshape(shape),
            step_sigma,
            mode="constant",
            radius=walk_reach(step_sigma),
        ).ravel()
        alpha = predicted * density[k]
        total = alpha.sum()
        if not total > 0:  # the policy and the walk do not meet: follow the policy alone
            alpha, total = density[k].copy(), density[k].sum()
        filtered[k] = alpha / total
    return filtered
