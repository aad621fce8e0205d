"""Checks of what the command line was given, made before anything runs or is written.

Each refuses with an :class:`negfb_control.errors.InputError` naming the option or path:

- :func:`check_option_values`: every float option finite, ``--seed`` non-negative (numpy's
  generators refuse negative seeds, deep inside a run);
- :func:`check_grid_budget`: the density grid (``--cells``) and the mask (``--mask-cells``)
  within :data:`GRID_BUDGET_BYTES` each;
- :func:`check_output_folder` and :func:`check_output_file`: an output that can be created
  and written (not a file where a folder is meant, nor under one, nor in a read-only folder);
- :func:`check_port`: a TCP port in 1..65535, or 0 for any free one.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path

from negfb_control.errors import InputError

__all__ = ["GRID_BUDGET_BYTES", "check_option_values", "check_grid_budget", "check_output_folder",
           "check_output_file", "check_port"]

#: Bytes one density grid (cells per axis ^ dim x phases x 8) or the mask's cell counts
#: (mask cells per axis ^ dim x 8) may take. The policy holds a few grids at once (the
#: positive expert's, the product, a factor being folded in), so a run needs a small
#: multiple of this.
GRID_BUDGET_BYTES = 256 << 20


def _option(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def check_option_values(args: argparse.Namespace) -> None:
    """Refuse a non-finite float option (``inf``, ``nan``) and a negative ``--seed``.

    Parameters
    ----------
    args
        The parsed command line; every attribute is looked at, so each subcommand's float
        options are covered without listing them.
    """
    for dest, value in sorted(vars(args).items()):
        values = value if isinstance(value, list | tuple) else [value]
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                raise InputError(_option(dest), None, f"must be a finite number, got {v}")
    seed = getattr(args, "seed", None)
    if isinstance(seed, int) and seed < 0:
        raise InputError("--seed", None, f"must be a non-negative integer, got {seed}")


def _mib(n: int) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", 2**30)):
        if n >= size:
            return f"{n / size:,.1f} {unit}"
    return f"{n / 2**20:,.0f} MiB"


def check_grid_budget(cells: int, mask_cells: int, n_steps: int, dim: int,
                      cells_name: str = "--cells", mask_name: str = "--mask-cells") -> None:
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
        raise InputError(cells_name, None, f"{cells} cells per axis in {dim}-D need a density grid of {cells}^{dim} "
                         f"cells x {n_steps} phases x 8 bytes = {_mib(grid)}, over the {_mib(GRID_BUDGET_BYTES)} "
                         f"budget (at most {most} cells per axis here)")
    mask = mask_cells**dim * 8
    if mask > GRID_BUDGET_BYTES:
        most = int((GRID_BUDGET_BYTES / 8) ** (1 / dim))
        raise InputError(mask_name, None, f"{mask_cells} cells per axis in {dim}-D need a mask of {mask_cells}^{dim} "
                         f"cells x 8 bytes = {_mib(mask)}, over the {_mib(GRID_BUDGET_BYTES)} budget "
                         f"(at most {most} cells per axis here)")


def _writable_folder(path: Path, named: Path, option: str) -> None:
    """Refuse unless ``path`` is, or can be created as, a folder this process can write in."""
    if path.exists() and not path.is_dir():
        if named == path:
            raise InputError(option, None, f"{path} is a file, not a folder")
        raise InputError(option, None, f"{named} cannot be created: {path} is a file, not a folder")
    ancestor = path
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(option, None, f"{named} cannot be created: {ancestor} is a file, not a folder")
    try:  # a real write, not os.access: a read-only file system, or root's view of a 0555 folder
        fd, probe = tempfile.mkstemp(prefix=".negfb-write-check-", dir=ancestor)
    except OSError as exc:
        raise InputError(option, None, f"{named} cannot be written: no writing in {ancestor} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def check_output_folder(path: str | Path, option: str = "--out") -> None:
    """Refuse an output folder that is a file, lies under a file, or cannot be written in.

    Nothing is left behind: writability is tried with a temporary file in the folder (or
    its nearest existing parent), removed at once.
    """
    _writable_folder(Path(path), Path(path), option)


def check_output_file(path: str | Path, option: str = "--out") -> None:
    """Refuse an output file that is a folder, or whose folder cannot be created or written in."""
    path = Path(path)
    if path.is_dir():
        raise InputError(option, None, f"{path} is a folder, not a file")
    _writable_folder(path.parent if str(path.parent) else Path("."), path, option)


def check_port(port: int | None, option: str = "--port") -> None:
    """Refuse a TCP port outside 1..65535 (0 or None: any free port)."""
    if port is not None and not 0 <= port <= 65535:
        raise InputError(option, None, f"must be a TCP port in 1..65535, or 0 for any free port; got {port}")
