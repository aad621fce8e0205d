"""Negative weighting: keep all data; refit by weighted EM with failures weighted negatively.

The policy keeps every demonstration and every failure and refits the GMM over (t, x)
at every cycle by weighted EM (``negfb_control.gmm.fit_weighted_gmm``), demonstration
samples weighted +1 and failure samples negatively, then reads it out by GMR like p+;
the density is clipped at zero and normalised. Its time and memory grow with the data.
The formulation is the weighted GMM that learns from failed demonstrations (Argall et al.
2007; the GMM-wEM of Hertel & Ahmadzadeh 2021), in its strongest form that stays a valid
mixture:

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

References: Argall, Browning, Veloso (2007), "Learning by demonstration with critique
from a human teacher", HRI; Hertel, Ahmadzadeh (2021), "Learning from successful and
failed demonstrations via optimization", IROS (arXiv 2107.11918).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet, Trajectory
from negfb_control.experts import AvoidanceExpert, PositiveExpert
from negfb_control.gmm import GMM, as_seed, fit_weighted_gmm
from negfb_control.masks import Mask
from negfb_control.policies.base import GridPolicy, fit_shared_parts, normalise_rows
from negfb_control.settings import PolicyConfig
from negfb_control.space import Grid

__all__ = ["NegativeWeightingPolicy", "NW_EM_STEPS"]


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

    @classmethod
    def from_demos(
        cls,
        demos: DemoSet,
        config: PolicyConfig | None = None,
        random_state: int | np.random.Generator | None = 0,
    ) -> NegativeWeightingPolicy:
        """The shared parts of ``demos`` and the demonstrations' samples, kept (weight +1 each).

        ``random_state`` seeds the positive expert's EM and every refit.
        """
        config = config or PolicyConfig()
        seed = as_seed(random_state)
        positive, grid, mask = fit_shared_parts(demos, config, seed)
        z = demos.stacked()
        return cls(positive, grid, mask, config, z, np.ones(len(z)), random_state=seed)
