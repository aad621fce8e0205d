"""Atomic file writes and JSON helpers: a reader never sees a half-written file.

:func:`read_json` reads back what the writers wrote, refusing a truncated or hand-edited
file with an :class:`negfb_control.errors.InputError` naming it.

Confinement: every file a run writes goes inside its output folder. The write helpers take
``root`` (the output folder); without it they use the folder of the innermost
:func:`output_root` block, which the command line opens around every command that has an
output folder (it is kept in the environment variable :data:`OUTPUT_ROOT_ENV`, so that
worker processes started inside the block inherit it). A path that resolves outside the
root, for instance through a symbolic link planted inside it (``out/state ->
/elsewhere``, ``out/results.json -> ../victim``), is refused with an
:class:`negfb_control.errors.InputError` naming it, before anything is written.
:func:`check_no_escaping_links` refuses such links in an existing folder up front.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from negfb_control.errors import InputError

__all__ = ["read_json", "atomic_write_bytes", "atomic_write_text", "atomic_write_json", "append_jsonl", "to_jsonable",
           "confined", "output_root", "check_no_escaping_links", "OUTPUT_ROOT_ENV"]

#: The environment variable holding the active output folder (set by :func:`output_root`).
OUTPUT_ROOT_ENV = "NEGFB_OUTPUT_ROOT"


def confined(root: str | Path, path: str | Path) -> Path:
    """``path`` resolved (symbolic links followed), if that lies inside ``root`` resolved.

    Raises ``InputError`` naming ``path`` (and where it leads) otherwise.
    """
    top = Path(root).resolve()
    target = Path(path).resolve()
    if target != top and top not in target.parents:
        raise InputError(path, None, f"resolves to {target}, outside the output folder {top}; nothing was written there")
    return target


@contextmanager
def output_root(root: str | Path | None) -> Iterator[Path | None]:
    """Confine the write helpers to ``root`` inside the block (``None``: no change).

    Checks ``root`` first with :func:`check_no_escaping_links`.
    """
    if root is None:
        yield None
        return
    check_no_escaping_links(root)
    top = Path(root).resolve()
    previous = os.environ.get(OUTPUT_ROOT_ENV)
    os.environ[OUTPUT_ROOT_ENV] = str(top)
    try:
        yield top
    finally:
        if previous is None:
            os.environ.pop(OUTPUT_ROOT_ENV, None)
        else:
            os.environ[OUTPUT_ROOT_ENV] = previous


def check_no_escaping_links(root: str | Path) -> None:
    """Refuse (``InputError``) any symbolic link inside the folder ``root`` that leads out of it.

    Links are not followed. A missing ``root`` passes (nothing is in it yet).
    """
    top = Path(root)
    if not top.is_dir():
        return
    for folder, dirs, files in os.walk(top):
        for name in dirs + files:
            entry = Path(folder) / name
            if entry.is_symlink():
                confined(top, entry)


def _confine(path: Path, root: str | Path | None) -> None:
    """Check ``path`` and its folder against ``root``, or the active :func:`output_root`."""
    root = root if root is not None else os.environ.get(OUTPUT_ROOT_ENV)
    if root:
        confined(root, path.parent)
        confined(root, path)


def atomic_write_bytes(path: str | Path, data: bytes, root: str | Path | None = None) -> None:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename over ``path``.

    ``path`` must resolve inside ``root`` (default: the active :func:`output_root`, if any).
    """
    path = Path(path)
    _confine(path, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # as an ordinary open() would create it, not mkstemp's 0600
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str, root: str | Path | None = None) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"), root)


def read_json(path: str | Path, what: str, kind: type = dict) -> Any:
    """Read a JSON file the program wrote earlier (a run's ``config.json``, ``results.json``).

    Such a file may since have been truncated or edited by hand, so anything but valid
    UTF-8 JSON holding a ``kind`` (default: an object) is an ``InputError`` naming the file
    and ``what`` it should hold, never a traceback.

    Parameters
    ----------
    path
        The file.
    what
        What it holds, for the message ("the run's settings").
    kind
        The type the top-level value must have (``dict`` or ``list``).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(path, None, f"not UTF-8 text (should hold {what})") from None
    except OSError as exc:
        raise InputError(path, None, f"cannot be read ({exc.strerror}; should hold {what})") from None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(path, None, f"not valid JSON (truncated or edited?): {exc.msg} at line {exc.lineno} "
                         f"column {exc.colno}; should hold {what}") from None
    except RecursionError:  # arrays or objects nested deeper than the decoder goes
        raise InputError(path, None, f"not usable JSON: nested too deep; should hold {what}") from None
    if not isinstance(value, kind):
        raise InputError(path, None, f"holds a JSON {type(value).__name__}, not the {kind.__name__} of {what}")
    return value


def to_jsonable(obj: Any) -> Any:
    """Numpy scalars and arrays, and dataclasses (by field), to plain Python, recursively."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def atomic_write_json(path: str | Path, obj: Any, root: str | Path | None = None) -> None:
    """:func:`atomic_write_text` of ``obj`` as indented, key-sorted JSON."""
    atomic_write_text(path, json.dumps(to_jsonable(obj), indent=2, sort_keys=True) + "\n", root)


def append_jsonl(path: str | Path, record: dict[str, Any], root: str | Path | None = None) -> None:
    """Append one JSON line and fsync, so a completed cycle's record survives a kill.

    ``path`` must resolve inside ``root`` (default: the active :func:`output_root`, if any).
    """
    path = Path(path)
    _confine(path, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    line = json.dumps(to_jsonable(record), sort_keys=True) + "\n"
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(line)
        fh.flush()
        os.fsync(fh.fileno())
