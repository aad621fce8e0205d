"""Policies over the discretised space: PoE (the paper's method), MoE, negative weighting, none.

All four share one interface (``density_grid`` normalised per phase, ``add_failure``,
``nbytes``, ``state``) and one positive expert, so they differ only in how a failure
enters (DESIGN.md "The mathematics"):

- ``PoEPolicy``:  pi*(x|t) = p+(x|t) prod_i f_i(t, x) / Z(t), with the avoidance factors
  f_i of ``negfb_control.experts``. It stores only parameters: the positive GMM, the
  mask bits and one small GMM per failure; never the data. The product on the grid is a
  cache (scratch, like Pinocchio's ``Data``), extended one factor at a time.
- ``MoEPolicy``:  pi <- normalise((1 - w) pi + w normalise(U - mu pi_alpha / max)), a
  weighted sum, which needs the accumulated grid (fixed size) as its state.
- ``NegativeWeightingPolicy``: keeps every demonstration and every failure and refits a
  GMM by weighted EM (``negfb_control.gmm.fit_weighted_gmm``) with failure samples
  weighted ``-nw_weight`` at every cycle; the GMR density is clipped at zero and
  normalised. Its time and memory grow with the data.
- ``NoFeedbackPolicy``: the positive expert alone.

References: Hinton (2002), "Training products of experts by minimizing contrastive
divergence"; Jacobs et al. (1991), "Adaptive mixtures of local experts"; Bateman,
Tyrrell, Zhu, "Addressing ambiguity in imitation learning through product of experts
based negative feedback" (the paper in shared/paper).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import asdict, dataclass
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
from negfb_control.gmm import GMM, fit_weighted_gmm
from negfb_control.gmr import READOUTS
from negfb_control.masks import SELECTIONS, Mask, consensus_mask, select_region
from negfb_control.space import Grid, grid_from_demos

__all__ = ["PolicyConfig", "METHODS", "build_policy", "PoEPolicy", "MoEPolicy",
           "NegativeWeightingPolicy", "NoFeedbackPolicy", "GridPolicy", "normalise_rows", "restore_policy"]

METHODS = ("poe", "moe", "nw", "none")


@dataclass(frozen=True)
class PolicyConfig:
    """Settings of a policy; every field has the default used in the README's tables.

    n_components: K of the positive GMM. readout: ``moment`` (the paper's GMR output) or
    ``mixture``. n_steps: phases of the policy's time grid. n_cells: cells per axis of the
    density grid (``None``: 64 in 2-D, 24 in 3-D). margin: widening of the demonstrations'
    box (fraction of its largest extent). selection, threshold (percent), mask_cells: the
    region selection and the consensus mask. beta, avoid_components, avoid_width: the
    avoidance experts (width in standardised units). moe_weight: w of MoE. nw_weight: the
    negative weight of a failure sample, relative to a demonstration sample.
    """

    n_components: int = 8
    readout: str = "moment"
    n_steps: int = 100
    n_cells: int | None = None
    margin: float = 0.25
    selection: str = "mask"
    threshold: float = 50.0
    mask_cells: int = 30
    beta: float = 1.0
    avoid_components: int = 3
    avoid_width: float = 0.25
    moe_weight: float = 0.5
    nw_weight: float = 1.0
    max_iter: int = 200
    reg_covar: float = 1e-4

    def __post_init__(self) -> None:
        checks = [
            (self.n_components >= 1, "n_components must be at least 1"),
            (self.readout in READOUTS, f"readout must be one of {READOUTS}"),
            (self.n_steps >= 3, "n_steps must be at least 3"),
            (self.n_cells is None or self.n_cells >= 4, "n_cells must be at least 4"),
            (self.margin >= 0, "margin must be non-negative"),
            (self.selection in SELECTIONS, f"selection must be one of {SELECTIONS}"),
            (0 <= self.threshold <= 100, "threshold is a percentage in [0, 100]"),
            (self.mask_cells >= 2, "mask_cells must be at least 2"),
            (0 < self.beta <= 1, "beta must be in (0, 1]"),
            (self.avoid_components >= 1, "avoid_components must be at least 1"),
            (self.avoid_width > 0, "avoid_width must be positive"),
            (0 < self.moe_weight < 1, "moe_weight must be in (0, 1)"),
            (self.nw_weight > 0, "nw_weight must be positive"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)

    def cells_for(self, n_dims: int) -> int:
        return self.n_cells if self.n_cells is not None else (64 if n_dims == 2 else 24)


def normalise_rows(density: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """Normalise each phase's row to sum 1; rows with no mass become uniform.

    Returns the normalised array and the number of rows that underflowed.
    """
    sums = density.sum(axis=1, keepdims=True)
    dead = ~(sums[:, 0] > 0) | ~np.isfinite(sums[:, 0])
    out = np.where(dead[:, None], 1.0 / density.shape[1], density / np.where(dead[:, None], 1.0, sums))
    return out, int(dead.sum())


class GridPolicy:
    """What every policy shares: the phases, the grid, the positive expert and the mask."""

    method = "base"

    def __init__(self, positive: PositiveExpert, grid: Grid, mask: Mask | None, config: PolicyConfig) -> None:
        self.positive = positive
        self.grid = grid
        self.mask = mask
        self.config = config
        self.times = np.linspace(0.0, 1.0, config.n_steps)
        self.n_failures = 0
        self.underflow_rows = 0
        self._positive_grid: NDArray[np.float64] | None = None

    @property
    def n_dims(self) -> int:
        return self.grid.n_dims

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

    def density_on_grid(self, time_index: int) -> NDArray[np.float64]:
        return self.density_grid()[time_index]

    def mu(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.config.selection == "mask" and self.mask is not None:
            return self.mask.mu(points)
        return np.ones(len(points))

    def select(self, failure: Trajectory, manual_range: tuple[int, int] | None = None) -> Trajectory:
        selection = "manual" if manual_range is not None else self.config.selection
        return select_region(failure, selection, self.mask, manual_range)

    def add_failure(self, failure: Trajectory, manual_range: tuple[int, int] | None = None) -> dict[str, Any]:
        """Learn from one failed trajectory; returns what was done and how long it took."""
        raise NotImplementedError

    def nbytes(self) -> dict[str, int]:
        """Stored bytes, part by part (what persistence writes, not the caches)."""
        parts = {"positive_expert": self.positive.nbytes()}
        if self.mask is not None and self.config.selection == "mask":
            parts["mask"] = self.mask.nbytes()
        return parts

    def state(self) -> dict[str, NDArray]:
        """Arrays that, with ``config`` and ``method``, restore the policy exactly."""
        arrays = dict(self.positive.gmm.to_arrays("positive_"))
        arrays["positive_scale"] = self.positive.scale
        arrays["grid_lower"], arrays["grid_upper"] = self.grid.lower, self.grid.upper
        arrays["grid_n"] = np.array(self.grid.n_per_axis)
        arrays["n_failures"] = np.array(self.n_failures)
        if self.mask is not None:
            arrays["mask_bits"] = np.packbits(self.mask.protected.ravel())
            arrays["mask_n"] = np.array(self.mask.grid.n_per_axis)
        return arrays

    def describe(self) -> dict[str, Any]:
        return {"method": self.method, "config": asdict(self.config)}


class NoFeedbackPolicy(GridPolicy):
    """The positive expert alone: failures are ignored."""

    method = "none"

    def density_grid(self) -> NDArray[np.float64]:
        return self.positive_grid()

    def add_failure(self, failure: Trajectory, manual_range: tuple[int, int] | None = None) -> dict[str, Any]:
        self.n_failures += 1
        return {"learned": False, "seconds": 0.0}


class PoEPolicy(GridPolicy):
    """pi* = p+ prod_i f_i / Z: the paper's product-of-experts negative feedback."""

    method = "poe"

    def __init__(self, positive: PositiveExpert, grid: Grid, mask: Mask | None, config: PolicyConfig,
                 factors: list[AvoidanceExpert] | None = None) -> None:
        super().__init__(positive, grid, mask, config)
        self.factors: list[AvoidanceExpert] = list(factors or [])
        self._product: NDArray[np.float64] | None = None
        self._n_in_product = 0

    def add_factor(self, expert: AvoidanceExpert) -> None:
        self.factors.append(expert)

    def add_failure(self, failure: Trajectory, manual_range: tuple[int, int] | None = None) -> dict[str, Any]:
        t0 = time.perf_counter()
        segment = self.select(failure, manual_range)
        expert = fit_avoidance_expert(segment, self.positive.scale, self.config.avoid_components,
                                      self.config.avoid_width, self.config.beta)
        self.n_failures += 1
        if expert is not None:
            self.add_factor(expert)
        return {"learned": expert is not None, "selected_samples": segment.n_steps,
                "seconds": time.perf_counter() - t0}

    def factor_grid(self, expert: AvoidanceExpert) -> NDArray[np.float64]:
        centres = self.grid.centres
        return expert.factor(self.times, centres, self.mu(centres))

    def density_grid(self) -> NDArray[np.float64]:
        if self._product is None:
            self._product, self._n_in_product = self.positive_grid().copy(), 0
        if self._n_in_product < len(self.factors):
            product = self._product
            for expert in self.factors[self._n_in_product:]:
                product = product * self.factor_grid(expert)
            self._product, dead = normalise_rows(product)
            self.underflow_rows += dead
            self._n_in_product = len(self.factors)
        return self._product

    def log_density(self, t: NDArray[np.float64], points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unnormalised log pi*(x | t) at any points (n_t, n_pts), analytic (no grid)."""
        out = self.positive.log_density(t, points)
        mu = self.mu(points)
        with np.errstate(divide="ignore"):
            for expert in self.factors:
                out = out + np.log(expert.factor(t, points, mu))
        return out

    def nbytes(self) -> dict[str, int]:
        parts = super().nbytes()
        for i, expert in enumerate(self.factors):
            parts[f"avoidance_{i}"] = expert.nbytes()
        return parts

    def state(self) -> dict[str, NDArray]:
        arrays = super().state()
        for i, expert in enumerate(self.factors):
            arrays.update(expert.gmm.to_arrays(f"avoid{i}_"))
            arrays[f"avoid{i}_peak_beta"] = np.array([expert.peak, expert.beta])
        arrays["n_factors"] = np.array(len(self.factors))
        return arrays


class MoEPolicy(GridPolicy):
    """pi <- normalise((1 - w) pi + w normalise(f)): the mixture-of-experts baseline."""

    method = "moe"

    def __init__(self, positive: PositiveExpert, grid: Grid, mask: Mask | None, config: PolicyConfig,
                 accumulated: NDArray[np.float64] | None = None) -> None:
        super().__init__(positive, grid, mask, config)
        self.accumulated = accumulated

    def density_grid(self) -> NDArray[np.float64]:
        if self.accumulated is None:
            self.accumulated = self.positive_grid().copy()
        return self.accumulated

    def add_failure(self, failure: Trajectory, manual_range: tuple[int, int] | None = None) -> dict[str, Any]:
        t0 = time.perf_counter()
        current = self.density_grid()
        segment = self.select(failure, manual_range)
        expert = fit_avoidance_expert(segment, self.positive.scale, self.config.avoid_components,
                                      self.config.avoid_width, self.config.beta)
        self.n_failures += 1
        if expert is not None:
            centres = self.grid.centres
            avoid, _ = normalise_rows(expert.factor(self.times, centres, self.mu(centres)))
            w = self.config.moe_weight
            self.accumulated, dead = normalise_rows((1.0 - w) * current + w * avoid)
            self.underflow_rows += dead
        return {"learned": expert is not None, "selected_samples": segment.n_steps,
                "seconds": time.perf_counter() - t0}

    def nbytes(self) -> dict[str, int]:
        parts = super().nbytes()
        parts["accumulated_grid"] = int(self.density_grid().nbytes)
        return parts

    def state(self) -> dict[str, NDArray]:
        arrays = super().state()
        arrays["accumulated"] = self.density_grid()
        return arrays


class NegativeWeightingPolicy(GridPolicy):
    """Keep all data; refit by weighted EM with failures weighted negatively."""

    method = "nw"

    def __init__(self, positive: PositiveExpert, grid: Grid, mask: Mask | None, config: PolicyConfig,
                 samples: NDArray[np.float64], weights: NDArray[np.float64]) -> None:
        super().__init__(positive, grid, mask, config)
        self.samples = samples
        self.weights = weights
        self.current = positive
        self._grid: NDArray[np.float64] | None = None

    def density_grid(self) -> NDArray[np.float64]:
        if self._grid is None:
            if self.current is self.positive:
                self._grid = self.positive_grid()
            else:
                log_p = self.current.log_density(self.times, self.grid.centres)
                log_p -= log_p.max(axis=1, keepdims=True)
                self._grid, dead = normalise_rows(np.clip(np.exp(log_p), 0.0, None))
                self.underflow_rows += dead
        return self._grid

    def add_failure(self, failure: Trajectory, manual_range: tuple[int, int] | None = None) -> dict[str, Any]:
        t0 = time.perf_counter()
        segment = self.select(failure, manual_range)
        self.n_failures += 1
        if segment.n_steps > 0:
            z = np.column_stack([segment.t, segment.x])
            self.samples = np.vstack([self.samples, z])
            self.weights = np.concatenate([self.weights, np.full(len(z), -self.config.nw_weight)])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            gmm = fit_weighted_gmm(self.samples, self.weights, self.config.n_components,
                                   random_state=0, init=self.positive.gmm, reg_covar=self.config.reg_covar)
        self.current = PositiveExpert(gmm, self.positive.readout, self.positive.scale)
        self._grid = None
        return {"learned": segment.n_steps > 0, "selected_samples": segment.n_steps,
                "n_samples": len(self.samples), "seconds": time.perf_counter() - t0}

    def nbytes(self) -> dict[str, int]:
        parts = super().nbytes()
        parts["current_expert"] = self.current.nbytes()
        parts["dataset"] = int(self.samples.nbytes + self.weights.nbytes)
        return parts

    def state(self) -> dict[str, NDArray]:
        arrays = super().state()
        arrays.update(self.current.gmm.to_arrays("current_"))
        arrays["samples"], arrays["sample_weights"] = self.samples, self.weights
        return arrays


_CLASSES: dict[str, type[GridPolicy]] = {"poe": PoEPolicy, "moe": MoEPolicy,
                                         "nw": NegativeWeightingPolicy, "none": NoFeedbackPolicy}


def build_policy(method: str, demos: DemoSet, config: PolicyConfig | None = None,
                 random_state: int | np.random.Generator | None = 0) -> GridPolicy:
    """Fit the positive expert and the mask from ``demos`` and wrap them as ``method``."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    config = config or PolicyConfig()
    positive = fit_positive_expert(demos, config.n_components, config.readout, random_state,
                                   config.max_iter, config.reg_covar)
    grid = grid_from_demos(demos, config.cells_for(demos.n_dims), config.margin)
    mask = consensus_mask(demos, grid.with_resolution(config.mask_cells), config.threshold)
    if method == "nw":
        z = demos.stacked()
        return NegativeWeightingPolicy(positive, grid, mask, config, z, np.ones(len(z)))
    return _CLASSES[method](positive, grid, mask, config)


def restore_policy(method: str, config: PolicyConfig, arrays: dict[str, NDArray]) -> GridPolicy:
    """Rebuild a policy from ``state()`` arrays (see ``negfb_control.persist``)."""
    positive = PositiveExpert(GMM.from_arrays(arrays, "positive_"), config.readout,
                              np.asarray(arrays["positive_scale"], float))
    grid = Grid(np.asarray(arrays["grid_lower"], float), np.asarray(arrays["grid_upper"], float),
                int(arrays["grid_n"]))
    mask = None
    if "mask_bits" in arrays:
        mgrid = grid.with_resolution(int(arrays["mask_n"]))
        bits = np.unpackbits(np.asarray(arrays["mask_bits"], np.uint8))[: mgrid.n_cells].astype(bool)
        mask = Mask(mgrid, bits.reshape(mgrid.shape), config.threshold)
    if method == "poe":
        factors = []
        for i in range(int(arrays["n_factors"])):
            peak, beta = np.asarray(arrays[f"avoid{i}_peak_beta"], float)
            factors.append(AvoidanceExpert(GMM.from_arrays(arrays, f"avoid{i}_"), float(peak), float(beta)))
        policy: GridPolicy = PoEPolicy(positive, grid, mask, config, factors)
    elif method == "moe":
        policy = MoEPolicy(positive, grid, mask, config, np.asarray(arrays["accumulated"], float))
    elif method == "nw":
        policy = NegativeWeightingPolicy(positive, grid, mask, config, np.asarray(arrays["samples"], float),
                                         np.asarray(arrays["sample_weights"], float))
        policy.current = PositiveExpert(GMM.from_arrays(arrays, "current_"), config.readout, positive.scale)
    elif method == "none":
        policy = NoFeedbackPolicy(positive, grid, mask, config)
    else:
        raise ValueError(f"unknown method {method!r}")
    policy.n_failures = int(arrays["n_failures"])
    return policy


