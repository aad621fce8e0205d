"""The frozen view of a policy: what a generator may read, and nothing else.

A planner builds its cost from a :class:`PolicyView` alone, so it never branches on a
method's name nor reads a policy class's private state, and a new policy type needs no
change in the optimiser. The view holds the experts' parameters in closed form where
one exists, else the policy's accumulated grid:

    pi*(x | t)  ~  p+(x | t) * prod_i f_i(t, x),    f_i = clip(1 - beta_i mu(x) pi_alpha_i / peak_i, 0, 1)

- ``positive``: p+ (a GMM over (t, x) and its GMR readout; for negative weighting, the
  current refit);
- ``factors``: the avoidance experts multiplied in (empty for every method but PoE);
- ``mask``: the mask mu applied to the factors, already resolved from the policy's
  selection (``None``: mu = 1 everywhere); the selection rule lives in the policy alone;
- ``density``: the policy on its grid (n_steps, n_cells), normalised per phase: every
  policy has one, and it is the whole policy where no closed form exists (the mixture of
  experts, whose ``positive`` is then ``None``).

A view is immutable and serialises to plain arrays (:meth:`PolicyView.to_arrays`,
:meth:`PolicyView.from_arrays`), so it can be stored or sent to another process.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from negfb_control.experts import (
    AvoidanceExpert,
    PositiveExpert,
    factors_from_arrays,
    factors_to_arrays,
)
from negfb_control.gmm import GMM
from negfb_control.masks import Mask
from negfb_control.space import Grid

__all__ = ["PolicyView"]


@dataclass(frozen=True, eq=False)
class PolicyView:
    """The parameters of a policy at one version (see the module docstring).

    Attributes
    ----------
    times : ndarray, shape (n_steps,)
        The policy's phases in [0, 1].
    grid : Grid
        The discretised space the policy is normalised over.
    scale : ndarray, shape (1 + n_dims,)
        The demonstrations' standard deviation per (t, x) axis: the task's own units.
    positive : PositiveExpert or None
        p+ in closed form (``None``: the policy has no closed form; use ``density``).
    factors : tuple of AvoidanceExpert
        The avoidance factors of the product, in the order they were learned.
    mask : Mask or None
        mu of the factors (``None``: mu = 1).
    density : ndarray, shape (n_steps, n_cells)
        The policy on its grid, normalised per phase.
    version : int
        How many failures the policy had been given when the view was taken.
    """

    times: NDArray[np.float64]
    grid: Grid
    scale: NDArray[np.float64]
    density: NDArray[np.float64]
    positive: PositiveExpert | None = None
    factors: tuple[AvoidanceExpert, ...] = ()
    mask: Mask | None = None
    version: int = 0

    def __post_init__(self) -> None:
        expected = (len(self.times), self.grid.n_cells)
        if np.shape(self.density) != expected:
            raise ValueError(
                f"density must have shape {expected} (phases, cells), got {np.shape(self.density)}"
            )
        if self.factors and self.positive is None:
            raise ValueError(
                "avoidance factors multiply a closed-form positive expert; this view has none"
            )

    @property
    def n_dims(self) -> int:
        """Dimension of the space (2 or 3)."""
        return self.grid.n_dims

    @property
    def closed_form(self) -> bool:
        """Whether the policy has a closed form (experts' parameters), not only its grid."""
        return self.positive is not None

    def mu(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """The mask mu of the factors at ``points`` (n, n_dims): shape (n,), 0 or 1."""
        points = np.atleast_2d(points)
        return np.ones(len(points)) if self.mask is None else self.mask.mu(points)

    def to_arrays(self) -> dict[str, NDArray]:
        """Plain arrays that :meth:`from_arrays` turns back into an equal view."""
        arrays: dict[str, NDArray] = {
            "times": self.times,
            "grid_lower": self.grid.lower,
            "grid_upper": self.grid.upper,
            "grid_n": np.array(self.grid.n_per_axis),
            "scale": self.scale,
            "version": np.array(self.version),
            "n_factors": np.array(len(self.factors)),
            "density": self.density,
        }
        if self.positive is not None:
            arrays.update(self.positive.gmm.to_arrays("positive_"))
            arrays["positive_readout"] = np.array(self.positive.readout)
        arrays.update(factors_to_arrays(self.factors))
        if self.mask is not None:
            arrays.update(self.mask.to_arrays())
            arrays["mask_threshold"] = np.array(self.mask.threshold)
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray]) -> PolicyView:
        """The view that :meth:`to_arrays` wrote."""
        grid = Grid(
            np.asarray(arrays["grid_lower"], float),
            np.asarray(arrays["grid_upper"], float),
            int(arrays["grid_n"]),
        )
        scale = np.asarray(arrays["scale"], float)
        positive = None
        if "positive_readout" in arrays:
            positive = PositiveExpert(
                GMM.from_arrays(arrays, "positive_"), str(arrays["positive_readout"]), scale
            )
        factors = factors_from_arrays(arrays, int(arrays["n_factors"]))
        mask = None
        if "mask_bits" in arrays:
            mask = Mask.from_arrays(arrays, grid, float(arrays["mask_threshold"]))
        return cls(
            np.asarray(arrays["times"], float),
            grid,
            scale,
            np.asarray(arrays["density"], float),
            positive,
            tuple(factors),
            mask,
            int(arrays["version"]),
        )
