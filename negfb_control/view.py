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

A policy whose cost is not that product says so in data: :class:`TLFSDView` (TLFSD's,
``cost_model = "tlfsd"``) holds its pull (the success model) and its push (the failure
model, :class:`negfb_control.experts.TLFSDPush`), from which :meth:`TLFSDView.knot_terms`
gives its cost's pieces in closed form at any phases; its ``positive`` is ``None`` (p+
alone is not that policy), so a planner without a problem for its cost model solves its
grid. ``cost_model`` is what a generator looks its path problem up by.

A view is immutable and serialises to plain arrays (:meth:`PolicyView.to_arrays`,
:func:`view_from_arrays`, which reads back the view class its ``cost_model`` names), so
it can be stored or sent to another process.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from negfb_control.experts import (
    AvoidanceExpert,
    PositiveExpert,
    TLFSDPush,
    factors_from_arrays,
    factors_to_arrays,
)
from negfb_control.gmm import GMM
from negfb_control.masks import Mask
from negfb_control.space import Grid

__all__ = ["PolicyView", "TLFSDView", "view_from_arrays"]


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
    cost_model : str
        Which cost the view gives (a class constant): ``"density"``, the product above
        (or its grid).
    """

    cost_model: ClassVar[str] = "density"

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

    def log_density(
        self, t: NDArray[np.float64], points: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The product's log, log p+(x | t) + sum_i log f_i(t, x), each phase at each point: (n_t, n_pts).

        The product of the module docstring up to its per-phase normaliser, in closed form
        (no grid), the mask sharp: the definition the policy's grid (a cell quadrature of
        it), the estimators' paired points and the planners' CasADi expressions evaluate
        (``tests/planners/test_density.py`` holds the four equal). ``-inf`` where a
        factor is 0; only for a view with a closed form.
        """
        if self.positive is None:
            raise ValueError("this view has no closed form (its policy is its grid alone)")
        points = np.atleast_2d(points)
        out = self.positive.log_density(t, points)
        mu = self.mu(points)
        with np.errstate(divide="ignore"):
            for expert in self.factors:
                out = out + np.log(expert.factor(t, points, mu))
        return out

    def to_arrays(self) -> dict[str, NDArray]:
        """Plain arrays that :meth:`from_arrays` turns back into an equal view."""
        arrays: dict[str, NDArray] = {
            "cost_model": np.array(self.cost_model),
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


@dataclass(frozen=True, eq=False)
class TLFSDView(PolicyView):
    """A TLFSD policy's view: its grid and its cost's two models (see the module docstring).

    Attributes
    ----------
    pull : PositiveExpert
        The success model in the policy's readout: the pull ``-2 log p_s(x | t)``.
    push : TLFSDPush
        The failure model and its bounded push.
    """

    cost_model: ClassVar[str] = "tlfsd"

    pull: PositiveExpert | None = None
    push: TLFSDPush | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.pull is None or self.push is None:
            raise ValueError("a TLFSD view needs its pull and its push")

    def knot_terms(self, t: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """The closed-form pieces of the per-phase cost at phases ``t`` (n,), for an optimiser.

        Returns
        -------
        dict of str to ndarray
            The pull's conditional mixture in the policy's readout: ``weights`` (n, K),
            ``means`` (n, K, d), ``covariances`` (n, K, d, d); the push: ``push_mean``
            m_f (n, d) and ``push_precision`` A S_f^-1 (n, d, d) (:meth:`TLFSDPush.terms`).
        """
        assert self.pull is not None and self.push is not None  # __post_init__
        cm = self.pull.conditional(np.atleast_1d(np.asarray(t, float)))
        m_f, a_p = self.push.terms(self.pull, t)
        return {
            "weights": cm.weights,
            "means": cm.means,
            "covariances": cm.covariances,
            "push_mean": m_f,
            "push_precision": a_p,
        }

    def to_arrays(self) -> dict[str, NDArray]:
        """The view's arrays with the pull's (``pull_*``) and the push's (``push_*``)."""
        assert self.pull is not None and self.push is not None  # __post_init__
        arrays = super().to_arrays()
        arrays.update(self.pull.gmm.to_arrays("pull_"))
        arrays["pull_readout"] = np.array(self.pull.readout)
        arrays.update(self.push.to_arrays("push_"))
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray]) -> TLFSDView:
        """The TLFSD view that :meth:`to_arrays` wrote."""
        base = PolicyView.from_arrays(arrays)
        pull = PositiveExpert(
            GMM.from_arrays(arrays, "pull_"), str(arrays["pull_readout"]), base.scale
        )
        return cls(
            **{f.name: getattr(base, f.name) for f in fields(PolicyView)},
            pull=pull,
            push=TLFSDPush.from_arrays(arrays, "push_"),
        )


#: The view class of each cost model (what :func:`view_from_arrays` builds).
VIEW_CLASSES: dict[str, type[PolicyView]] = {cls.cost_model: cls for cls in (PolicyView, TLFSDView)}


def view_from_arrays(arrays: dict[str, NDArray]) -> PolicyView:
    """The view that ``to_arrays`` wrote, of the class its ``cost_model`` names."""
    return VIEW_CLASSES[str(arrays.get("cost_model", PolicyView.cost_model))].from_arrays(arrays)
