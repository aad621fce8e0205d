"""Parameter and array checks of the Python API, in scikit-learn's manner.

Shared by the estimators (:mod:`negfb_control.estimator`) and the optimiser
(``planners.api``). Each raises a ``TypeError`` for a value of the wrong type and a ``ValueError`` for one out
of its range, with a one-line message naming the argument; numpy scalars are printed as
the plain numbers they hold.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import MAX_ABS_POSITION
from negfb_control.errors import InputError

__all__ = [
    "plain",
    "real_array",
    "check_int",
    "check_real",
    "GRID_BUDGET_BYTES",
    "check_grid_budget",
]

#: Bytes one density grid (cells per axis ^ dim x phases x 8) or the mask's cell counts
#: (mask cells per axis ^ dim x 8) may take. The policy holds a few grids at once (the
#: positive expert's, the product, a factor being folded in), so a run needs a small
#: multiple of this.
GRID_BUDGET_BYTES = 256 << 20


def plain(value: Any) -> Any:
    """``value`` for a message: a numpy scalar as the plain number it holds (``3.0``, not ``np.float64(3.0)``)."""
    return value.item() if isinstance(value, np.generic) else value


def real_array(value: Any, name: str) -> NDArray[np.float64]:
    """``value`` as a float array, checked as scikit-learn's ``check_array`` does.

    Real numbers only: complex, bool, string, object and date arrays are a ``TypeError``
    (complex would lose its imaginary part in silence); a ragged sequence, NaN, infinity
    or a magnitude over :data:`negfb_control.data.MAX_ABS_POSITION` (the file readers'
    cap, so that squares stay finite) a ``ValueError``. Each message names ``name``.
    """
    try:
        a = np.asarray(value)
    except (ValueError, TypeError):
        raise ValueError(
            f"{name} must be an array of numbers; got a ragged or mixed sequence"
        ) from None
    if a.dtype.kind == "O":
        if any(isinstance(v, complex | np.complexfloating) for v in a.ravel()):
            raise TypeError(f"{name} holds complex numbers; positions and phases are real")
        if any(
            isinstance(v, bool | np.bool_) or not isinstance(v, numbers.Real) for v in a.ravel()
        ):
            raise TypeError(f"{name} must hold real numbers, got an array of Python objects")
        try:
            a = a.astype(float)
        except (OverflowError, ValueError, TypeError):
            raise ValueError(f"{name} holds numbers too large for a float") from None
    if a.dtype.kind == "c":
        raise TypeError(f"{name} holds complex numbers; positions and phases are real")
    if a.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {a.dtype}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinity")
    if np.any(np.abs(a) > MAX_ABS_POSITION):
        raise ValueError(
            f"{name} has values beyond {MAX_ABS_POSITION:g} in magnitude (squares must stay finite)"
        )
    return a.astype(float)


def check_int(value: Any, name: str, minimum: int, maximum: int | None = None) -> int:
    """An integer parameter: an ``Integral`` (not a bool, nor a float), at least ``minimum``, at most ``maximum``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {plain(value)!r}")
    number = int(value)  # exact for an Integral, and what the comparisons below are typed for
    if maximum is not None and not minimum <= number <= maximum:
        raise ValueError(f"{name} must be in [{minimum}, {maximum:,}], got {value}")
    if number < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    return number


def check_real(
    value: Any, name: str, positive: bool = False, minimum: float | None = None
) -> float:
    """A real parameter: a finite ``Real`` (not a bool), positive or at least ``minimum`` if asked."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {plain(value)!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    number = float(value)  # finite, so exact enough; what the comparisons below are typed for
    if positive and not number > 0:
        raise ValueError(f"{name} must be positive, got {value}")
    if minimum is not None and number < minimum:
        raise ValueError(f"{name} must be at least {minimum:g}, got {value}")
    return number


def _mib(n: int) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", 2**30)):
        if n >= size:
            return f"{n / size:,.1f} {unit}"
    return f"{n / 2**20:,.0f} MiB"


def check_grid_budget(
    cells: int,
    mask_cells: int,
    n_steps: int,
    dim: int,
    cells_name: str = "--cells",
    mask_name: str = "--mask-cells",
) -> None:
    """Refuse a density grid or a mask larger than :data:`GRID_BUDGET_BYTES`.

    Parameters
    ----------
    cells, mask_cells
        Cells per axis of the density grid and of the mask.
    n_steps
        Phases of the policy's time grid (rows of the density grid).
    dim
        Dimension of the scene.
    cells_name, mask_name
        What the error names as the source of each (the option, or a scene's setting).
    """
    grid = cells**dim * n_steps * 8
    if grid > GRID_BUDGET_BYTES:
        most = int((GRID_BUDGET_BYTES / (n_steps * 8)) ** (1 / dim))
        raise InputError(
            cells_name,
            None,
            f"{cells} cells per axis in {dim}-D need a density grid of {cells}^{dim} "
            f"cells x {n_steps} phases x 8 bytes = {_mib(grid)}, over the {_mib(GRID_BUDGET_BYTES)} "
            f"budget (at most {most} cells per axis here)",
        )
    mask = mask_cells**dim * 8
    if mask > GRID_BUDGET_BYTES:
        most = int((GRID_BUDGET_BYTES / 8) ** (1 / dim))
        raise InputError(
            mask_name,
            None,
            f"{mask_cells} cells per axis in {dim}-D need a mask of {mask_cells}^{dim} "
            f"cells x 8 bytes = {_mib(mask)}, over the {_mib(GRID_BUDGET_BYTES)} budget "
            f"(at most {most} cells per axis here)",
        )
