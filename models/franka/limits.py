"""The Panda's published limits, as data: no timing, no dynamics, no Pinocchio.

Source of :data:`PANDA_LIMITS`: Franka Emika, *Franka Control Interface documentation*,
"Robot and interface specifications", table "Limits for Panda", joint space (the same
numbers are libfranka's ``rate_limiting.h`` constants for the Panda):

=========  ======  ======  ======  =======  ======  ======  ======  =======
joint      1       2       3       4        5       6       7       unit
=========  ======  ======  ======  =======  ======  ======  ======  =======
q_max      2.8973  1.7628  2.8973  -0.0698  2.8973  3.7525  2.8973  rad
q_min      -2.8973 -1.7628 -2.8973 -3.0718  -2.8973 -0.0175 -2.8973  rad
dq_max     2.1750  2.1750  2.1750  2.1750   2.6100  2.6100  2.6100  rad/s
ddq_max    15      7.5     10      12.5     15      20      20      rad/s^2
dddq_max   7500    3750    5000    6250     7500    10000   10000   rad/s^3
tau_max    87      87      87      87       12      12      12      N m
dtau_max   1000    1000    1000    1000     1000    1000    1000    N m/s
=========  ======  ======  ======  =======  ======  ======  ======  =======

The timing of joint paths within these limits, and their validator, are
:mod:`models.franka.timing`; the FR3's table is :data:`models.franka.fr3.FR3_LIMITS`.

Public API: :class:`PandaLimits`, :data:`PANDA_LIMITS`, :data:`DEFAULT_FINGER_OPENING`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["PandaLimits", "PANDA_LIMITS", "DEFAULT_FINGER_OPENING"]

#: Finger opening (m, each finger from the centre): the fingers open, and the default when a
#: 7-vector of arm joints is given.
DEFAULT_FINGER_OPENING = 0.04


@dataclass(frozen=True)
class PandaLimits:
    """Joint limits of the 7 arm joints, arrays of shape (7,) (see the module docstring).

    Parameters
    ----------
    lower, upper
        Position limits (rad).
    velocity, acceleration, jerk
        rad/s, rad/s^2, rad/s^3.
    torque, torque_rate
        N m and N m/s.
    """

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    jerk: NDArray[np.float64]
    torque: NDArray[np.float64]
    torque_rate: NDArray[np.float64]
    names: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))

    def __post_init__(self) -> None:
        for name in ("lower", "upper", "velocity", "acceleration", "jerk", "torque", "torque_rate"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (7,) or not np.all(np.isfinite(v)):
                raise ValueError(f"PandaLimits.{name} must be 7 finite numbers, got {v!r}")
            if name not in ("lower", "upper") and not np.all(v > 0):
                raise ValueError(f"PandaLimits.{name} must be positive")
            object.__setattr__(self, name, v)
        if not np.all(self.lower < self.upper):
            raise ValueError("PandaLimits.lower must be below upper")

    def limit(self, quantity: str) -> NDArray[np.float64]:
        """The bound (7,) on ``|quantity|`` (``position`` is checked against lower/upper instead)."""
        return getattr(self, quantity)

    def scaled(self, fraction: float) -> PandaLimits:
        """These limits with velocity, acceleration and jerk times ``fraction`` (a margin)."""
        if not 0 < fraction <= 1:
            raise ValueError("fraction must be in (0, 1]")
        return PandaLimits(
            self.lower,
            self.upper,
            fraction * self.velocity,
            fraction * self.acceleration,
            fraction * self.jerk,
            self.torque,
            self.torque_rate,
            self.names,
        )


PANDA_LIMITS = PandaLimits(
    lower=np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]),
    upper=np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]),
    velocity=np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100]),
    acceleration=np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]),
    jerk=np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]),
    torque=np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]),
    torque_rate=np.full(7, 1000.0),
)
