"""What every policy shares: the phases, the grid, the positive expert, the mask, and their fit.

:class:`GridPolicy` is the base of every method's class (one module each in this
package); it satisfies :class:`negfb_control.interfaces.Policy`. Its
:meth:`GridPolicy.from_demos` fits the parts every method shares from the
demonstrations (p+, the grid, the consensus mask); a method that keeps more (negative
weighting's data, TLFSD's seed) overrides it.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet, Trajectory
from negfb_control.experts import (
    AvoidanceExpert,
    PositiveExpert,
    fit_avoidance_expert,
    fit_positive_expert,
)
from negfb_control.gmm import as_seed
from negfb_control.masks import Mask, consensus_mask, select_region
from negfb_control.settings import PolicyConfig
from negfb_control.space import Grid, grid_from_demos
from negfb_control.view import PolicyView

__all__ = ["GridPolicy", "normalise_rows", "fit_shared_parts"]


def normalise_rows(density: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """Normalise each phase's row to sum 1; rows with no mass become uniform.

    Returns the normalised array and the number of rows that underflowed.
    """
    sums = density.sum(axis=1, keepdims=True)
    dead = ~(sums[:, 0] > 0) | ~np.isfinite(sums[:, 0])
    out = np.where(
        dead[:, None], 1.0 / density.shape[1], density / np.where(dead[:, None], 1.0, sums)
    )
    return out, int(dead.sum())


def fit_shared_parts(
    demos: DemoSet, config: PolicyConfig, random_state: int | None
) -> tuple[PositiveExpert, Grid, Mask]:
    """p+, the density grid and the consensus mask of ``demos``: what every method fits.

    Parameters
    ----------
    demos
        The positive demonstrations.
    config
        The policy's settings.
    random_state
        Seed of the positive expert's EM.

    Returns
    -------
    tuple
        The positive expert, the grid around the demonstrations and the mask on its own
        resolution.
    """
    positive = fit_positive_expert(
        demos, config.n_components, config.readout, random_state, config.max_iter, config.reg_covar
    )
    grid = grid_from_demos(demos, config.cells_for(demos.n_dims), config.margin)
    mask = consensus_mask(demos, grid.with_resolution(config.mask_cells), config.threshold)
    return positive, grid, mask


class GridPolicy:
    """What every policy shares: the phases, the grid, the positive expert and the mask.

    Satisfies :class:`negfb_control.interfaces.Policy`. Subclasses say how a failure
    enters (:meth:`_learn`) and which experts their view holds in closed form (:meth:`_closed_form`).
    """

    method = "base"
    #: The class of :meth:`view`: a method whose cost is not the product has its own.
    view_class: type[PolicyView] = PolicyView

    def __init__(
        self, positive: PositiveExpert, grid: Grid, mask: Mask | None, config: PolicyConfig
    ) -> None:
        self.positive = positive
        self.grid = grid
        self.mask = mask
        self.config = config
        self.times = np.linspace(0.0, 1.0, config.n_steps)
        self.n_failures = 0
        self.underflow_rows = 0
        self._positive_grid: NDArray[np.float64] | None = None
        self._grid_mu: NDArray[np.float64] | None = None
        self._view: PolicyView | None = None

    @property
    def n_dims(self) -> int:
        """Dimension of the space (2 or 3)."""
        return self.grid.n_dims

    @property
    def version(self) -> int:
        """Changes exactly when the policy learns: the number of failures it was given."""
        return self.n_failures

    @property
    def factor_mask(self) -> Mask | None:
        """The mask mu of the avoidance factors: the consensus mask under the ``mask`` selection.

        Under any other selection there is none (mu = 1). This is the one place the
        selection decides mu.
        """
        return self.mask if self.config.selection == "mask" else None

    def positive_grid(self) -> NDArray[np.float64]:
        """p+ on the grid, normalised per phase: shape (n_steps, n_cells)."""
        if self._positive_grid is None:
            log_p = self.positive.log_density(self.times, self.grid.centres)
            log_p -= log_p.max(axis=1, keepdims=True)
            self._positive_grid, _ = normalise_rows(np.exp(log_p))
        return self._positive_grid

    def density_grid(self) -> NDArray[np.float64]:
        """The policy on the grid, normalised per phase: shape (n_steps, n_cells)."""
        raise NotImplementedError

    def mu(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """The mask value mu of the avoidance factors at ``points`` (n, n_dims): shape (n,)."""
        mask = self.factor_mask
        return mask.mu(points) if mask is not None else np.ones(len(points))

    def select(
        self, failure: Trajectory, manual_range: tuple[int, int] | None = None
    ) -> Trajectory:
        """The part of ``failure`` to learn from: a person's range if given, else the selection's."""
        selection = "manual" if manual_range is not None else self.config.selection
        return select_region(failure, selection, self.mask, manual_range)

    def add_failure(
        self, failure: Trajectory, manual_range: tuple[int, int] | None = None
    ) -> dict[str, Any]:
        """Learn from one failed trajectory.

        Parameters
        ----------
        failure
            The failed path (its phases and positions).
        manual_range
            ``[start, stop)`` sample indices a person named as the failed part; overrides
            the configured selection for this failure.

        Returns
        -------
        dict
            What was learned (``learned``, ``selected_samples``, ...) and ``seconds``.
        """
        t0 = time.perf_counter()
        info = self._learn(self.select(failure, manual_range))
        self.n_failures += 1
        self._view = None
        return dict(info, seconds=time.perf_counter() - t0)

    def _learn(self, segment: Trajectory) -> dict[str, Any]:
        raise NotImplementedError

    def _avoidance_expert(self, segment: Trajectory) -> AvoidanceExpert | None:
        """pi_alpha of one selected failed segment (shared by PoE and MoE)."""
        return fit_avoidance_expert(
            segment,
            self.positive,
            self.config.avoid_components,
            self.config.reach_for(self.n_dims),
            self.config.beta,
            floor=self.config.avoid_floor,
        )

    def factor_grid(self, expert: AvoidanceExpert) -> NDArray[np.float64]:
        """f(t, x) of one avoidance expert on the grid: shape (n_steps, n_cells).

        mu is averaged over each cell (:meth:`Mask.cell_average`), so the grid's sum is
        the cell quadrature of p+ f where a cell straddles the mask's edge.
        """
        mask = self.factor_mask
        if self._grid_mu is None:
            self._grid_mu = (
                mask.cell_average(self.grid) if mask is not None else np.ones(self.grid.n_cells)
            )
        return expert.factor(self.times, self.grid.centres, self._grid_mu)

    def view(self) -> PolicyView:
        """The frozen view of this version of the policy (cached until it learns)."""
        if self._view is None:
            positive, factors = self._closed_form()
            self._view = self.view_class(
                self.times,
                self.grid,
                self.positive.scale,
                self.density_grid(),
                positive,
                factors,
                self.factor_mask,
                self.version,
                **self._view_fields(),
            )
        return self._view

    def _closed_form(self) -> tuple[PositiveExpert | None, tuple[AvoidanceExpert, ...]]:
        """The experts of the view: (p+ or ``None`` if there is no closed form, the factors)."""
        return self.positive, ()

    def _view_fields(self) -> dict[str, Any]:
        """The fields a method's own view class adds to :class:`PolicyView`'s (none here)."""
        return {}

    def nbytes(self) -> dict[str, int]:
        """Stored bytes, part by part (what persistence writes, not the caches)."""
        parts = {"positive_expert": self.positive.nbytes()}
        if self.factor_mask is not None:
            parts["mask"] = self.factor_mask.nbytes()
        return parts

    def state(self) -> dict[str, NDArray]:
        """Arrays that, with ``config`` and ``method``, restore the policy exactly."""
        arrays = dict(self.positive.gmm.to_arrays("positive_"))
        arrays["positive_scale"] = self.positive.scale
        arrays["grid_lower"], arrays["grid_upper"] = self.grid.lower, self.grid.upper
        arrays["grid_n"] = np.array(self.grid.n_per_axis)
        arrays["n_failures"] = np.array(self.n_failures)
        if self.mask is not None:
            arrays.update(self.mask.to_arrays())
        return arrays

    @classmethod
    def from_state(
        cls,
        positive: PositiveExpert,
        grid: Grid,
        mask: Mask | None,
        config: PolicyConfig,
        arrays: dict[str, NDArray],
    ) -> GridPolicy:
        """The policy of :meth:`state` arrays, given the parts every policy shares."""
        return cls(positive, grid, mask, config)

    @classmethod
    def from_demos(
        cls,
        demos: DemoSet,
        config: PolicyConfig | None = None,
        random_state: int | np.random.Generator | None = 0,
    ) -> GridPolicy:
        """Fit the shared parts from ``demos`` (:func:`fit_shared_parts`) and wrap them as this method.

        Parameters
        ----------
        demos
            The positive demonstrations (never stored by PoE, MoE or no feedback).
        config
            The policy's settings (default ``PolicyConfig()``).
        random_state
            Seed of the positive expert's EM (a ``Generator`` gives one integer seed).

        Returns
        -------
        GridPolicy
            A policy of this class, before any failure.
        """
        config = config or PolicyConfig()
        return cls(*fit_shared_parts(demos, config, as_seed(random_state)), config)
