"""MoE, the mixture-of-experts baseline: pi <- normalise((1 - w) pi + w normalise(U - mu pi_alpha / max)).

A weighted sum, which needs the accumulated grid (fixed size) as its state; w = 0.9 was
chosen on the tuning family (``docs/tuning.md``). It has no closed form: its view holds
the grid alone.

Reference: Jacobs et al. (1991), "Adaptive mixtures of local experts".
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import Trajectory
from negfb_control.experts import AvoidanceExpert, PositiveExpert
from negfb_control.masks import Mask
from negfb_control.policies.base import GridPolicy, normalise_rows
from negfb_control.settings import PolicyConfig
from negfb_control.space import Grid

__all__ = ["MoEPolicy"]


class MoEPolicy(GridPolicy):
    """pi <- normalise((1 - w) pi + w normalise(f)): the mixture-of-experts baseline."""

    method = "moe"

    def __init__(
        self,
        positive: PositiveExpert,
        grid: Grid,
        mask: Mask | None,
        config: PolicyConfig,
        accumulated: NDArray[np.float64] | None = None,
    ) -> None:
        super().__init__(positive, grid, mask, config)
        self.accumulated = accumulated

    def density_grid(self) -> NDArray[np.float64]:
        """The accumulated mixture on the grid: shape (n_steps, n_cells)."""
        if self.accumulated is None:
            self.accumulated = self.positive_grid().copy()
        return self.accumulated

    def _learn(self, segment: Trajectory) -> dict[str, Any]:
        current = self.density_grid()
        expert = self._avoidance_expert(segment)
        if expert is not None:
            avoid, _ = normalise_rows(self.factor_grid(expert))
            w = self.config.moe_weight
            self.accumulated, dead = normalise_rows((1.0 - w) * current + w * avoid)
            self.underflow_rows += dead
        return {"learned": expert is not None, "selected_samples": segment.n_steps}

    def _closed_form(self) -> tuple[PositiveExpert | None, tuple[AvoidanceExpert, ...]]:
        return None, ()

    def nbytes(self) -> dict[str, int]:
        """Stored bytes: the shared parts and the accumulated grid (fixed size)."""
        parts = super().nbytes()
        parts["accumulated_grid"] = int(self.density_grid().nbytes)
        return parts

    def state(self) -> dict[str, NDArray]:
        """The shared arrays and the accumulated grid."""
        arrays = super().state()
        arrays["accumulated"] = self.density_grid()
        return arrays

    @classmethod
    def from_state(
        cls,
        positive: PositiveExpert,
        grid: Grid,
        mask: Mask | None,
        config: PolicyConfig,
        arrays: dict[str, NDArray],
    ) -> MoEPolicy:
        """The MoE policy of :meth:`state` arrays, its accumulated grid included."""
        return cls(positive, grid, mask, config, np.asarray(arrays["accumulated"], float))
