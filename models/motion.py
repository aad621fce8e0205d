"""Timing profiles shared by the demonstration generators (point robots and the Franka)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["min_jerk"]


def min_jerk(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """The minimum-jerk progress 10 s^3 - 15 s^4 + 6 s^5 of a normalised time ``s`` in [0, 1].

    It goes from 0 to 1 with zero velocity and acceleration at both ends: a person's
    point-to-point reach (Flash and Hogan 1985).
    """
    return 10 * s**3 - 15 * s**4 + 6 * s**5
