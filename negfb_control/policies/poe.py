"""PoE, the paper's method: pi*(x|t) = p+(x|t) prod_i f_i(t, x) / Z(t).

The avoidance factors f_i are those of ``negfb_control.experts``. The policy stores only
parameters: the positive GMM, the mask bits and one small GMM per failure; never the
data. The product on the grid is a cache (scratch, like Pinocchio's ``Data``), extended
one factor at a time.

References: Hinton (2002), "Training products of experts by minimizing contrastive
divergence"; Bateman, Tyrrell, Zhu, "Addressing ambiguity in imitation learning through
product of experts based negative feedback" (the paper this package implements).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import Trajectory
from negfb_control.experts import (
    AvoidanceExpert,
    PositiveExpert,
    factors_from_arrays,
    factors_to_arrays,
)
from negfb_control.masks import Mask
from negfb_control.policies.base import GridPolicy, normalise_rows
from negfb_control.settings import PolicyConfig
from negfb_control.space import Grid

__all__ = ["PoEPolicy"]


class PoEPolicy(GridPolicy):
    """pi* = p+ prod_i f_i / Z: the paper's product-of-experts negative feedback."""

    method = "poe"

    def __init__(
        self,
        positive: PositiveExpert,
        grid: Grid,
        mask: Mask | None,
        config: PolicyConfig,
        factors: list[AvoidanceExpert] | None = None,
    ) -> None:
        super().__init__(positive, grid, mask, config)
        self.factors: list[AvoidanceExpert] = list(factors or [])
        self._product: NDArray[np.float64] | None = None
        self._n_in_product = 0

    def add_factor(self, expert: AvoidanceExpert) -> None:
        """Multiply one avoidance expert into the product (factors commute)."""
        self.factors.append(expert)
        self._view = None

    def _learn(self, segment: Trajectory) -> dict[str, Any]:
        expert = self._avoidance_expert(segment)
        if expert is not None:
            self.add_factor(expert)
        return {"learned": expert is not None, "selected_samples": segment.n_steps}

    def density_grid(self) -> NDArray[np.float64]:
        """The normalised product on the grid, extended one factor at a time: (n_steps, n_cells)."""
        if self._product is None:
            self._product, self._n_in_product = self.positive_grid().copy(), 0
        if self._n_in_product < len(self.factors):
            product = self._product
            for expert in self.factors[self._n_in_product :]:
                product = product * self.factor_grid(expert)
            self._product, dead = normalise_rows(product)
            self.underflow_rows += dead
            self._n_in_product = len(self.factors)
        return self._product

    def log_density(
        self, t: NDArray[np.float64], points: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Unnormalised log pi*(x | t) at any points (n_t, n_pts), analytic (no grid).

        The view's :meth:`~negfb_control.view.PolicyView.log_density`: the one definition.
        """
        return self.view().log_density(t, points)

    def _closed_form(self) -> tuple[PositiveExpert | None, tuple[AvoidanceExpert, ...]]:
        return self.positive, tuple(self.factors)

    def nbytes(self) -> dict[str, int]:
        """Stored bytes: the shared parts and one small GMM per avoidance expert."""
        parts = super().nbytes()
        for i, expert in enumerate(self.factors):
            parts[f"avoidance_{i}"] = expert.nbytes()
        return parts

    def state(self) -> dict[str, NDArray]:
        """The shared arrays and every avoidance expert's GMM, peak and beta."""
        arrays = super().state()
        arrays.update(factors_to_arrays(self.factors))
        arrays["n_factors"] = np.array(len(self.factors))
        return arrays

    @classmethod
    def from_state(
        cls,
        positive: PositiveExpert,
        grid: Grid,
        mask: Mask | None,
        config: PolicyConfig,
        arrays: dict[str, NDArray],
    ) -> PoEPolicy:
        """The PoE policy of :meth:`state` arrays, its factors included."""
        return cls(
            positive, grid, mask, config, factors_from_arrays(arrays, int(arrays["n_factors"]))
        )
