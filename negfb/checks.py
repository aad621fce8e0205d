"""Checks of what the command line was given, made before anything runs or is written.

Each refuses with an :class:`negfb_control.errors.InputError` naming the option or path:

- :func:`check_option_values`: every float option finite, ``--seed`` non-negative (numpy's
  generators refuse negative seeds, deep inside a run);
- :func:`check_grid_budget`: the density grid (``--cells``) and the mask (``--mask-cells``)
  within :data:`GRID_BUDGET_BYTES` each;
- :func:`check_output_folder` and :func:`check_output_file`: an output that can be created
  and written (not a file where a folder is meant, nor under one, nor in a read-only folder;
  not an empty path, a name too long for the file system, nor a link to nothing or to
  itself), that is none of the command's inputs and no run's own file (:func:`run_folder_of`
  says what a run is), and for a file, that is replaced, or written inside a run's folder,
  only with ``--force``;
- :func:`check_path_given`: no empty path (``--out ""`` would otherwise mean the working folder);
- :func:`check_port`: a TCP port in 1..65535, or 0 for any free one.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path

from negfb_control.errors import InputError
from negfb_control.validation import (  # re-exported: the core checks its own grids
    GRID_BUDGET_BYTES,
    check_grid_budget,
)

__all__ = [
    "GRID_BUDGET_BYTES",
    "check_option_values",
    "check_grid_budget",
    "check_output_folder",
    "check_output_file",
    "check_port",
    "check_path_given",
    "run_folder_of",
    "run_own_file",
    "RUN_MARKERS",
]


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
        raise InputError(
            option, None, f"{named} cannot be created: {ancestor} is a file, not a folder"
        )
    try:  # a real write, not os.access: a read-only file system, or root's view of a 0555 folder
        fd, probe = tempfile.mkstemp(prefix=".negfb-write-check-", dir=ancestor)
    except OSError as exc:
        raise InputError(
            option, None, f"{named} cannot be written: no writing in {ancestor} ({exc.strerror})"
        ) from None
    os.close(fd)
    os.unlink(probe)


#: What makes a folder hold a run (:func:`run_folder_of`): a run's settings, states or
#: records, or a report a command wrote (``report.md`` whose first line starts ``# negfb``).
RUN_MARKERS: tuple[str, ...] = ("config.json", "state", "results.json", "cycles.jsonl", "report.md")
#: Folders of a run whose every file is the run's own.
_RUN_SUBFOLDERS = ("state", "recordings")


def check_path_given(value: str | Path, option: str) -> None:
    """Refuse an empty path: ``--out ""`` names no file, and would mean the working folder."""
    if not str(value) or (isinstance(value, str) and not value.strip()):
        raise InputError(option, None, f"is an empty path ({value!r}); give a file or folder name")


def _holds_run(folder: Path) -> bool:
    """Whether ``folder`` holds a run or a command's report (:data:`RUN_MARKERS`)."""
    for name in RUN_MARKERS:
        entry = folder / name
        if name == "report.md":
            if entry.is_file():
                with open(entry, "rb") as fh:
                    if fh.read(8) == b"# negfb ":
                        return True
        elif entry.exists() or entry.is_symlink():
            return True
    return False


def run_folder_of(path: str | Path) -> Path | None:
    """The folder holding a run that ``path`` lies in (its folder or the one above), or None.

    A folder holds a run if it has a ``config.json``, a ``state/`` folder, a
    ``results.json``, a ``cycles.jsonl``, or a ``report.md`` a command wrote (first line
    ``# negfb ...``: a demo's or an experiment's). Two levels are looked at, as deep as a
    command puts files of its own (``DEMO/franka/replay.html``, ``OUT/GROUP/table.md``);
    anything deeper in a run's ``state/`` or ``recordings/`` is :func:`run_own_file`.
    """
    target = Path(os.path.abspath(path))
    for folder in list(target.parents)[:2]:
        if _holds_run(folder):
            return folder
    return None


def run_own_file(path: str | Path) -> Path | None:
    """The run whose own file ``path`` is (one of its files, or anything in its ``state/`` or ``recordings/``)."""
    from negfb_control.runs.folder import RUN_FILES

    target = Path(os.path.abspath(path))
    if _holds_run(target.parent) and target.name in (*RUN_FILES, "report.md", "table.md"):
        return target.parent
    for folder in target.parents:
        if folder.name in _RUN_SUBFOLDERS and _holds_run(folder.parent):
            return folder.parent
    return None


def _same(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name the same file (links followed) or the same path."""
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve() or Path(os.path.abspath(a)) == Path(os.path.abspath(b))


def _no_broken_link(path: Path, option: str) -> None:
    """Refuse ``path`` if it is a symbolic link to nothing, or one that loops."""
    if path.is_symlink() and not path.exists():
        try:
            path.stat()
            why: str | None = "nothing"
        except OSError as exc:
            why = exc.strerror
        raise InputError(
            option,
            None,
            f"{path} is a symbolic link to {os.readlink(path)}, which leads nowhere "
            f"({why}); give a real path",
        )


def _os_checked(check: Callable[[], None], path: Path, option: str) -> None:
    """Run ``check``, turning an ``OSError`` of the path itself (a name too long) into an ``InputError``."""
    try:
        check()
    except OSError as exc:
        raise InputError(option, None, f"{path} cannot be used: {exc.strerror}") from None


def check_output_folder(
    path: str | Path, option: str = "--out", inputs: Mapping[str, Path] | None = None
) -> None:
    """Refuse an output folder that is a file, lies under a file, or cannot be written in.

    Also refused: an empty path, a link to nothing, a name too long, a folder that is one of
    the command's ``inputs`` (option -> path) or lies in a run's ``state/`` or ``recordings/``.
    Nothing is left behind: writability is tried with a temporary file in the folder (or
    its nearest existing parent), removed at once.
    """
    check_path_given(path, option)
    path = Path(path)

    def check() -> None:
        _no_broken_link(path, option)
        for name, given in (inputs or {}).items():
            if _same(path, given):
                raise InputError(
                    option, None, f"{path} is this command's input ({name}); choose another folder"
                )
        real = Path(os.path.realpath(path))  # a link to a run's state/ writes into it
        run = run_own_file(real / "x")
        if run is not None and run != real:
            raise InputError(
                option,
                None,
                f"{path} lies among the files of the run in {run}; choose another folder",
            )
        _writable_folder(path, path, option)

    _os_checked(check, path, option)


def check_output_file(
    path: str | Path,
    option: str = "--out",
    inputs: Mapping[str, Path] | None = None,
    force: bool = False,
    beside_run: bool = False,
) -> None:
    """Refuse an output file that would overwrite what it must not, or cannot be written.

    Refused always: an empty path, a folder, a link to nothing or looping, a name too long,
    one of the command's ``inputs`` (option -> path; links followed), a run's own file
    (:func:`run_own_file`), or a file whose folder cannot be created or written in. Refused
    unless ``force``: an existing file, and a new file inside a run's folder
    (:func:`run_folder_of`).

    ``beside_run``: ``path`` is a command's default file of a name of its own put beside its
    input run (``negfb replay RUN``'s HTML): lying inside that run (its folder, its
    ``recordings/``) is then no reason to refuse it, replacing an existing file still is.
    """
    check_path_given(path, option)
    path = Path(path)

    def check() -> None:
        _no_broken_link(path, option)
        if path.is_dir():
            raise InputError(option, None, f"{path} is a folder, not a file")
        for name, given in (inputs or {}).items():
            if _same(path, given):
                raise InputError(
                    option, None, f"{path} is this command's input ({name}); choose another file"
                )
        run = None if beside_run else run_own_file(path)
        if run is not None:
            raise InputError(
                option, None, f"{path} is a file of the run in {run}; choose another file"
            )
        run = None if beside_run else run_folder_of(path)
        if run is not None and not force:
            raise InputError(
                option,
                None,
                f"{path} lies inside the run in {run}; pass --force to write there "
                "or choose another file",
            )
        if (path.exists() or path.is_symlink()) and not force:
            raise InputError(option, None, f"{path} exists; pass --force to replace it")
        _writable_folder(path.parent if str(path.parent) else Path("."), path, option)

    _os_checked(check, path, option)


def check_port(port: int | None, option: str = "--port") -> None:
    """Refuse a TCP port outside 1..65535 (0 or None: any free port)."""
    if port is not None and not 0 <= port <= 65535:
        raise InputError(
            option, None, f"must be a TCP port in 1..65535, or 0 for any free port; got {port}"
        )
