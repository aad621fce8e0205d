"""The settings a user picks, light to import: the policies' and the sampler's configurations.

The configurations of a policy and of the ``sample`` generator, and the names their options
choose among. They live apart from the classes they configure (``negfb_control.policies``,
``negfb_control.sampling``, ``negfb_control.gmr``), which load scikit-learn and SciPy, so that
the command line builds its parser, and prints every option's default in ``--help``, without
loading the learning stack. Those modules re-export each name from here: one source for each.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields

import numpy as np

from negfb_control.masks import MASK_THRESHOLD, SELECTIONS

__all__ = [
    "PolicyConfig",
    "SettingError",
    "SettingTypeError",
    "METHODS",
    "READOUTS",
    "SampleConfig",
    "MAX_WIDTH",
    "default_reach",
]

#: GMR readouts of the positive expert (``negfb_control.gmr``)
READOUTS = ("moment", "mixture")

#: how failures enter a policy (``negfb_control.policies``)
METHODS = ("poe", "moe", "nw", "none", "tlfsd")


class SettingError(ValueError):
    """A ``PolicyConfig`` setting out of its range; ``setting`` names the field, for the caller's message."""

    def __init__(self, setting: str, problem: str) -> None:
        super().__init__(problem)
        self.setting = setting

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        # so that it reaches the caller as itself from a worker process
        return (type(self), (self.setting, str(self)))


class SettingTypeError(SettingError, TypeError):
    """A ``PolicyConfig`` setting of the wrong type (a string, a float or a bool for an integer, ...).

    Both a ``SettingError`` (so the callers that name the setting catch it) and a
    ``TypeError``, as scikit-learn's ``InvalidParameterError`` is both.
    """


def default_reach(n_dims: int) -> float:
    """rho, the avoidance expert's reach when none is given: 0.6 in 2-D, 1.8 in 3-D.

    The demonstrations can disagree in one direction across a planar path and in two around a
    3-D one; the module docstring of ``negfb_control.experts`` derives both values.
    """
    return 0.6 if n_dims <= 2 else 1.8


@dataclass(frozen=True)
class PolicyConfig:
    """Settings of a policy; every field has the default used in the README's tables.

    n_components: K of the positive GMM. readout: ``moment`` (the paper's GMR output) or
    ``mixture``. n_steps: phases of the policy's time grid. n_cells: cells per axis of the
    density grid (``None``: 64 in 2-D, 24 in 3-D). margin: widening of the demonstrations'
    box (fraction of its largest extent). selection, threshold (percent), mask_cells: the
    region selection and the consensus mask. beta, avoid_components, avoid_reach,
    avoid_floor: the avoidance experts (reach in standard deviations of p+(x | t) at the
    failure's phase, ``None``: 0.6 in 2-D and 1.8 in 3-D, :meth:`reach_for`; floor in the
    demonstrations' overall standard deviations per axis, ``negfb_control.experts``). moe_weight: w of MoE. nw_weight: the
    negative weight of a failure sample, relative to a demonstration sample, and nw_cap:
    the most the failures' total |weight| may be, as a fraction of the demonstrations'
    (negative weighting, module docstring). tlfsd_push: lambda, the weight of TLFSD's push
    from the failure model, tlfsd_bound: the most the push's curvature may be, as a fraction
    of the pull's, and tlfsd_components: K of its GMMs (``negfb_control.policies.tlfsd``).
    """

    n_components: int = 8
    readout: str = "moment"
    n_steps: int = 100
    n_cells: int | None = None
    margin: float = 0.25
    selection: str = "mask"
    threshold: float = MASK_THRESHOLD
    mask_cells: int = 30
    beta: float = 1.0
    avoid_components: int = 3
    avoid_reach: float | None = None
    avoid_floor: float = 0.25
    moe_weight: float = 0.9
    nw_weight: float = 1.0
    nw_cap: float = 0.9
    tlfsd_push: float = 10.0
    tlfsd_components: int = 4
    tlfsd_bound: float = 0.999
    max_iter: int = 200
    reg_covar: float = 1e-4

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            kind = _KINDS[f.name]
            if value is None and f.name in _OPTIONAL:
                continue
            if kind is int and (
                isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral)
            ):
                raise SettingTypeError(
                    f.name,
                    f"{f.name} must be an integer, got {value.item() if isinstance(value, np.generic) else value!r}",
                )
            if kind is float and (
                isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real)
            ):
                raise SettingTypeError(
                    f.name,
                    f"{f.name} must be a real number, got {value.item() if isinstance(value, np.generic) else value!r}",
                )
            if kind is str and not isinstance(value, str):
                raise SettingTypeError(
                    f.name,
                    f"{f.name} must be a string, got {value.item() if isinstance(value, np.generic) else value!r}",
                )
            if kind is float and not math.isfinite(value):
                raise SettingError(f.name, f"{f.name} must be finite, got {value}")
        checks = [
            ("n_components", self.n_components >= 1, "n_components must be at least 1"),
            ("readout", self.readout in READOUTS, f"readout must be one of {READOUTS}"),
            ("n_steps", self.n_steps >= 3, "n_steps must be at least 3"),
            ("n_cells", self.n_cells is None or self.n_cells >= 4, "n_cells must be at least 4"),
            ("margin", self.margin >= 0, "margin must be non-negative"),
            ("selection", self.selection in SELECTIONS, f"selection must be one of {SELECTIONS}"),
            ("threshold", 0 <= self.threshold <= 100, "threshold is a percentage in [0, 100]"),
            ("mask_cells", self.mask_cells >= 2, "mask_cells must be at least 2"),
            ("beta", 0 < self.beta <= 1, "beta must be in (0, 1]"),
            ("avoid_components", self.avoid_components >= 1, "avoid_components must be at least 1"),
            (
                "avoid_reach",
                self.avoid_reach is None or self.avoid_reach > 0,
                "avoid_reach must be positive",
            ),
            ("avoid_floor", self.avoid_floor >= 0, "avoid_floor must be non-negative"),
            ("moe_weight", 0 < self.moe_weight < 1, "moe_weight must be in (0, 1)"),
            ("nw_weight", self.nw_weight > 0, "nw_weight must be positive"),
            (
                "nw_cap",
                0 < self.nw_cap < 1,
                "nw_cap must be in (0, 1): failures never outweigh the demonstrations",
            ),
            ("tlfsd_push", self.tlfsd_push >= 0, "tlfsd_push must be non-negative"),
            ("tlfsd_components", self.tlfsd_components >= 1, "tlfsd_components must be at least 1"),
            (
                "tlfsd_bound",
                0 < self.tlfsd_bound < 1,
                "tlfsd_bound must be in (0, 1): the push stays below the pull",
            ),
            (
                "max_iter",
                self.max_iter >= 1,
                f"max_iter must be at least 1 (EM iterations), got {self.max_iter}",
            ),
            (
                "reg_covar",
                self.reg_covar >= 0,
                f"reg_covar must be non-negative (EM's covariance regularisation), got {self.reg_covar}",
            ),
        ]
        for name, ok, message in checks:
            if not ok:
                raise SettingError(name, message)

    def cells_for(self, n_dims: int) -> int:
        """Cells per axis of the density grid in ``n_dims`` dimensions.

        ``n_cells`` when set, else 64 in 2-D and 24 otherwise.
        """
        return self.n_cells if self.n_cells is not None else (64 if n_dims == 2 else 24)

    def reach_for(self, n_dims: int) -> float:
        """The avoidance expert's reach in ``n_dims`` dimensions.

        ``avoid_reach`` when set, else :func:`default_reach` of the dimension.
        """
        return self.avoid_reach if self.avoid_reach is not None else default_reach(n_dims)


#: Each ``PolicyConfig`` field's type (``int | None`` read as ``int``), checked in ``__post_init__``:
#: an integer is no float nor bool (``n_components="8"`` or ``8.0`` is refused), a float
#: field takes any real number but a bool.
_KINDS: dict[str, type] = {
    "n_components": int,
    "readout": str,
    "n_steps": int,
    "n_cells": int,
    "margin": float,
    "selection": str,
    "threshold": float,
    "mask_cells": int,
    "beta": float,
    "avoid_components": int,
    "avoid_reach": float,
    "avoid_floor": float,
    "moe_weight": float,
    "nw_weight": float,
    "nw_cap": float,
    "tlfsd_push": float,
    "tlfsd_components": int,
    "tlfsd_bound": float,
    "max_iter": int,
    "reg_covar": float,
}
#: the fields that may be ``None``
_OPTIONAL = frozenset({"n_cells", "avoid_reach"})


#: Largest ``step_sigma`` (cells) and ``smooth_steps`` (phases): each is the width of a Gaussian
#: kernel of 3 widths either side, which scipy builds as an array; wider than any grid the
#: memory budget allows, and far short of a kernel that cannot be allocated.
MAX_WIDTH = 1000.0


@dataclass(frozen=True)
class SampleConfig:
    """Settings of the ``sample`` generator.

    step_sigma: random-walk width in cells per phase step; smooth_steps: the time smoothing
    (phases); pin_start: condition the first phase on the start cell. The defaults are the
    resolution rule of ``negfb_control.sampling``'s docstring, chosen on the tuning family.
    """

    step_sigma: float = 0.5
    smooth_steps: float = 3.0
    pin_start: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.step_sigma <= MAX_WIDTH:
            raise ValueError(
                f"step_sigma must be positive and at most {MAX_WIDTH:g} cells, got {self.step_sigma}"
            )
        if not 0 <= self.smooth_steps <= MAX_WIDTH:
            raise ValueError(
                f"smooth_steps must be in [0, {MAX_WIDTH:g}] phases, got {self.smooth_steps}"
            )
