"""Policies over the discretised space: PoE (the paper's method), MoE, negative weighting, none, TLFSD.

All five satisfy :class:`negfb_control.interfaces.Policy` (``times``, ``grid``,
``density_grid`` normalised per phase, ``add_failure``, ``version``, ``view``, ``nbytes``,
``state``) and share one positive expert, so they differ only in how a failure enters:

- ``PoEPolicy``:  pi*(x|t) = p+(x|t) prod_i f_i(t, x) / Z(t), with the avoidance factors
  f_i of ``negfb_control.experts``. It stores only parameters: the positive GMM, the
  mask bits and one small GMM per failure; never the data. The product on the grid is a
  cache (scratch, like Pinocchio's ``Data``), extended one factor at a time.
- ``MoEPolicy``:  pi <- normalise((1 - w) pi + w normalise(U - mu pi_alpha / max)), a
  weighted sum, which needs the accumulated grid (fixed size) as its state; w = 0.9 was
  chosen on the tuning family (``docs/tuning.md``).
- ``NegativeWeightingPolicy``: keeps every demonstration and every failure and refits the
  GMM over (t, x) at every cycle by weighted EM (``negfb_control.gmm.fit_weighted_gmm``),
  demonstration samples weighted +1 and failure samples negatively, then reads it out by
  GMR like p+; the density is clipped at zero and normalised. Its time and memory grow
  with the data. The formulation is the weighted GMM that learns from failed
  demonstrations (Argall et al. 2007; the GMM-wEM of Hertel & Ahmadzadeh 2021), in its
  strongest form that stays a valid mixture:

  - *weights normalised so failures never outweigh the demonstrations*: with P
    demonstration samples and n_f kept failure samples, every failure sample weighs
    ``-a`` with ``a = min(nw_weight, nw_cap P / n_f)``, so the failures' total |weight|
    ``a n_f`` is at most ``nw_cap`` (< 1) of the positive mass P, however many failures
    come (recomputed at every refit; earlier failures are never weighted more than later ones);
  - *a weighted EM that stays valid*: responsibilities come from the current positive
    mixture (in [0, 1]), each component's negative count is capped at ``nw_cap`` of its
    positive count (so no component is outweighed either), and covariances are
    projected to be positive definite (``gmm``); each refit is :data:`NW_EM_STEPS`
    signed EM steps from p+, not a run to convergence, which drifts (see there);
  - *a readout that lets the refit move its mean*: the refit is read out in the policy's
    ``readout``. Under ``mixture`` every refitted component is read on its own, so a
    component pushed off a failure carries the path with it; under ``moment`` (the
    paper's baseline output) the components are averaged again, so a failure on the mean
    of two symmetric behaviours moves the mean only as far as it unbalances their
    weights. The readout is every method's, not this baseline's: under ``mixture`` every
    method, no feedback included, solves the generated scenes before any failure.
    ``nw_weight``, ``nw_cap`` and :data:`NW_EM_STEPS` were chosen on the tuning family
    of generated scenes (``docs/tuning.md``).
- ``NoFeedbackPolicy``: the positive expert alone.
- ``TLFSDPolicy`` (``negfb_control.tlfsd``): learning from successful and failed
  demonstrations (Hertel & Ahmadzadeh 2021): GMM/GMR models of the demonstrations and of
  the failures, and a cost that pulls toward the first and pushes from the second.

References: Hinton (2002), "Training products of experts by minimizing contrastive
divergence"; Jacobs et al. (1991), "Adaptive mixtures of local experts"; Argall,
Browning, Veloso (2007), "Learning by demonstration with critique from a human teacher",
HRI; Hertel, Ahmadzadeh (2021), "Learning from successful and failed demonstrations via
optimization", IROS (arXiv 2107.11918); Bateman,
Tyrrell, Zhu, "Addressing ambiguity in imitation learning through product of experts
based negative feedback" (the paper this package implements).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet, Trajectory
from negfb_control.experts import (
    AvoidanceExpert,
    PositiveExpert,
    factors_from_arrays,
    factors_to_arrays,
    fit_avoidance_expert,
    fit_positive_expert,
)
from negfb_control.gmm import GMM, fit_weighted_gmm
from negfb_control.masks import Mask, consensus_mask, select_region
from negfb_control.settings import METHODS, PolicyConfig, SettingError, SettingTypeError
from negfb_control.space import Grid, grid_from_demos
from negfb_control.view import PolicyView

__all__ = [
    "PolicyConfig",
    "SettingError",
    "SettingTypeError",
    "METHODS",
    "build_policy",
    "PoEPolicy",
    "MoEPolicy",
    "NegativeWeightingPolicy",
    "NoFeedbackPolicy",
    "GridPolicy",
    "normalise_rows",
    "restore_policy",
]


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


class GridPolicy:
    """What every policy shares: the phases, the grid, the positive expert and the mask.

    Satisfies :class:`negfb_control.interfaces.Policy`. Subclasses say how a failure
    enters (:meth:`_learn`) and which experts their view holds in closed form (:meth:`_closed_form`).
    """

    method = "base"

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
            self.config.avoid_reach,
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
            self._view = PolicyView(
                self.times,
                self.grid,
                self.positive.scale,
                self.density_grid(),
                positive,
                factors,
                self.factor_mask,
                self.version,
            )
        return self._view

    def _closed_form(self) -> tuple[PositiveExpert | None, tuple[AvoidanceExpert, ...]]:
        """The experts of the view: (p+ or ``None`` if there is no closed form, the factors)."""
        return self.positive, ()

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


class NoFeedbackPolicy(GridPolicy):
    """The positive expert alone: failures are ignored."""

    method = "none"

    def density_grid(self) -> NDArray[np.float64]:
        """p+ on the grid, normalised per phase: shape (n_steps, n_cells)."""
        return self.positive_grid()

    def _learn(self, segment: Trajectory) -> dict[str, Any]:
        return {"learned": False}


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
        """Unnormalised log pi*(x | t) at any points (n_t, n_pts), analytic (no grid)."""
        out = self.positive.log_density(t, points)
        mu = self.mu(points)
        with np.errstate(divide="ignore"):
            for expert in self.factors:
                out = out + np.log(expert.factor(t, points, mu))
        return out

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


#: Signed EM steps of each refit, from p+ (the demonstrations' own fit). A few steps move the
#: components off the failures; run to convergence, the signed likelihood drifted to one
#: broad component over both behaviours and the failure (on two symmetric behaviours with a
#: failure on their mean, the mixture readout's density on the failure rose by four orders
#: of magnitude at mid-phase). 3 was chosen on the tuning family (``docs/tuning.md``):
#: 1 step learned too little, 10 drifted.
NW_EM_STEPS = 3


class NegativeWeightingPolicy(GridPolicy):
    """Keep all data; refit by weighted EM with failures weighted negatively."""

    method = "nw"

    def __init__(
        self,
        positive: PositiveExpert,
        grid: Grid,
        mask: Mask | None,
        config: PolicyConfig,
        samples: NDArray[np.float64],
        weights: NDArray[np.float64],
        current: PositiveExpert | None = None,
        random_state: int | None = None,
    ) -> None:
        super().__init__(positive, grid, mask, config)
        self.samples = samples
        self.weights = weights
        self.current = positive if current is None else current
        self.random_state = random_state
        self._grid: NDArray[np.float64] | None = None

    def density_grid(self) -> NDArray[np.float64]:
        """The current refit's density on the grid, clipped at zero and normalised per phase."""
        if self._grid is None:
            if self.current is self.positive:
                self._grid = self.positive_grid()
            else:
                log_p = self.current.log_density(self.times, self.grid.centres)
                log_p -= log_p.max(axis=1, keepdims=True)
                self._grid, dead = normalise_rows(np.clip(np.exp(log_p), 0.0, None))
                self.underflow_rows += dead
        return self._grid

    def failure_weight(self) -> float:
        """a, the |weight| of every kept failure sample: ``min(nw_weight, nw_cap P / n_f)``.

        P is the number of demonstration samples (each weighs 1) and n_f that of the
        failure samples, so the failures' total |weight| is at most ``nw_cap`` P.
        """
        n_pos, n_neg = int(np.sum(self.weights > 0)), int(np.sum(self.weights < 0))
        return (
            float(min(self.config.nw_weight, self.config.nw_cap * n_pos / n_neg)) if n_neg else 0.0
        )

    def sample_weights(self) -> NDArray[np.float64]:
        """The signed EM weights of the kept samples: +1 per demonstration sample, -a per failure sample."""
        return np.where(self.weights > 0, 1.0, -self.failure_weight())

    def _learn(self, segment: Trajectory) -> dict[str, Any]:
        if segment.n_steps > 0:
            z = np.column_stack([segment.t, segment.x])
            self.samples = np.vstack([self.samples, z])
            self.weights = np.concatenate(
                [self.weights, -np.ones(len(z))]
            )  # the sign; the size is failure_weight
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            gmm = fit_weighted_gmm(
                self.samples,
                self.sample_weights(),
                self.config.n_components,
                random_state=self.random_state,
                init=self.positive.gmm,
                reg_covar=self.config.reg_covar,
                max_iter=NW_EM_STEPS,
                max_negative_fraction=self.config.nw_cap,
            )
        self.current = PositiveExpert(gmm, self.positive.readout, self.positive.scale)
        self._grid = None
        return {
            "learned": segment.n_steps > 0,
            "selected_samples": segment.n_steps,
            "n_samples": len(self.samples),
            "failure_weight": self.failure_weight(),
        }

    def _closed_form(self) -> tuple[PositiveExpert | None, tuple[AvoidanceExpert, ...]]:
        return self.current, ()

    def nbytes(self) -> dict[str, int]:
        """Stored bytes: the shared parts, the current refit and the whole kept dataset."""
        parts = super().nbytes()
        parts["current_expert"] = self.current.nbytes()
        parts["dataset"] = int(self.samples.nbytes + self.weights.nbytes)
        return parts

    def state(self) -> dict[str, NDArray]:
        """The shared arrays, the current refit and the kept dataset with its weights."""
        arrays = super().state()
        arrays.update(self.current.gmm.to_arrays("current_"))
        arrays["samples"], arrays["sample_weights"] = self.samples, self.weights
        arrays["random_state"] = np.array(-1 if self.random_state is None else self.random_state)
        return arrays

    @classmethod
    def from_state(
        cls,
        positive: PositiveExpert,
        grid: Grid,
        mask: Mask | None,
        config: PolicyConfig,
        arrays: dict[str, NDArray],
    ) -> NegativeWeightingPolicy:
        """The negative-weighting policy of :meth:`state` arrays, its data and refit included."""
        current = PositiveExpert(
            GMM.from_arrays(arrays, "current_"), config.readout, positive.scale
        )
        seed = int(arrays.get("random_state", -1))
        return cls(
            positive,
            grid,
            mask,
            config,
            np.asarray(arrays["samples"], float),
            np.asarray(arrays["sample_weights"], float),
            current,
            None if seed < 0 else seed,
        )


_CLASSES: dict[str, type[GridPolicy]] = {
    "poe": PoEPolicy,
    "moe": MoEPolicy,
    "nw": NegativeWeightingPolicy,
    "none": NoFeedbackPolicy,
}


def _policy_class(method: str) -> type[GridPolicy]:
    """The class of ``method``; TLFSD's lives in its own module, which imports this one."""
    if method == "tlfsd":
        from negfb_control.tlfsd import TLFSDPolicy

        return TLFSDPolicy
    if method not in _CLASSES:
        raise ValueError(f"unknown method {method!r}")
    return _CLASSES[method]


def build_policy(
    method: str,
    demos: DemoSet,
    config: PolicyConfig | None = None,
    random_state: int | np.random.Generator | None = 0,
) -> GridPolicy:
    """Fit the positive expert and the mask from ``demos`` and wrap them as ``method``.

    Parameters
    ----------
    method
        One of :data:`METHODS`.
    demos
        The positive demonstrations (never stored by PoE, MoE or no feedback).
    config
        The policy's settings (default ``PolicyConfig()``).
    random_state
        Seed of the positive expert's EM (and of negative weighting's refits).

    Returns
    -------
    GridPolicy
        A policy satisfying :class:`negfb_control.interfaces.Policy`.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    config = config or PolicyConfig()
    if isinstance(random_state, np.random.Generator):
        random_state = int(random_state.integers(2**31 - 1))
    positive = fit_positive_expert(
        demos, config.n_components, config.readout, random_state, config.max_iter, config.reg_covar
    )
    grid = grid_from_demos(demos, config.cells_for(demos.n_dims), config.margin)
    mask = consensus_mask(demos, grid.with_resolution(config.mask_cells), config.threshold)
    if method == "nw":
        z = demos.stacked()
        return NegativeWeightingPolicy(
            positive, grid, mask, config, z, np.ones(len(z)), random_state=random_state
        )
    if method == "tlfsd":
        return _policy_class(method)(positive, grid, mask, config, random_state=random_state)
    return _policy_class(method)(positive, grid, mask, config)


def restore_policy(method: str, config: PolicyConfig, arrays: dict[str, NDArray]) -> GridPolicy:
    """Rebuild a policy from ``state()`` arrays (see ``negfb_control.persist``)."""
    cls = _policy_class(method)
    positive = PositiveExpert(
        GMM.from_arrays(arrays, "positive_"),
        config.readout,
        np.asarray(arrays["positive_scale"], float),
    )
    grid = Grid(
        np.asarray(arrays["grid_lower"], float),
        np.asarray(arrays["grid_upper"], float),
        int(arrays["grid_n"]),
    )
    mask = Mask.from_arrays(arrays, grid, config.threshold) if "mask_bits" in arrays else None
    policy = cls.from_state(positive, grid, mask, config, arrays)
    policy.n_failures = int(arrays["n_failures"])
    return policy
