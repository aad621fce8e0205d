"""No feedback: the positive expert alone, failures ignored (the paper's lower baseline)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import Trajectory
from negfb_control.policies.base import GridPolicy

__all__ = ["NoFeedbackPolicy"]


class NoFeedbackPolicy(GridPolicy):
    """The positive expert alone: failures are ignored."""

    method = "none"

    def density_grid(self) -> NDArray[np.float64]:
        """p+ on the grid, normalised per phase: shape (n_steps, n_cells)."""
        return self.positive_grid()

    def _learn(self, segment: Trajectory) -> dict[str, Any]:
        return {"learned": False}
