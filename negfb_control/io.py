"""Atomic file writes and JSON helpers: a reader never sees a half-written file.

:func:`read_json` reads back what the writers wrote, refusing a truncated or hand-edited
file with an :class:`negfb_control.errors.InputError` naming it.

Confinement: every file a run writes goes inside its output folder. The write helpers take
``root``, the output folder, from their caller (a run's
:class:`negfb_control.runs.folder.RunFolder` passes its own; the command line passes
``--out``): nothing is read from the environment or kept between calls, so a write is
confined the same way in any process, a worker's included. A path that resolves outside
the root, for instance through a symbolic link planted inside it (``out/state ->
/elsewhere``, ``out/results.json -> ../victim``), is refused with an
:class:`negfb_control.errors.InputError` naming it, before anything is written. Without a
``root`` nothing is checked. :func:`check_no_escaping_links` refuses such links in an
existing folder up front.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from negfb_control.errors import InputError

__all__ = [
    "read_json",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "append_jsonl",
    "to_jsonable",
    "confined",
    "check_no_escaping_links",
    "run_lock",
    "lock_holder",
    "LOCK_NAME",
    "RunLock",
]

#: The advisory lock file :func:`run_lock` keeps in an output folder while a command writes there.
LOCK_NAME = ".negfb.lock"
#: Longest file name (bytes) given a temporary name derived from it; longer ones get a short one.
_LONG_NAME = 255 - len("..12345678.tmp")


def confined(root: str | Path, path: str | Path) -> Path:
    """``path`` resolved (symbolic links followed), if that lies inside ``root`` resolved.

    Raises ``InputError`` naming ``path`` (and where it leads) otherwise.
    """
    top = Path(root).resolve()
    try:
        target = Path(path).resolve()
    except (RuntimeError, OSError) as exc:  # a loop of links (RuntimeError before Python 3.13)
        raise InputError(
            path, None, f"is a symbolic link that leads nowhere ({exc}); nothing was written"
        ) from None
    if target != top and top not in target.parents:
        raise InputError(
            path,
            None,
            f"resolves to {target}, outside the output folder {top}; nothing was written there",
        )
    return target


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
    """Check ``path`` and its folder against ``root`` (None: nothing to check)."""
    if root is not None:
        confined(root, path.parent)
        confined(root, path)


def atomic_write_bytes(path: str | Path, data: bytes, root: str | Path | None = None) -> None:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename over ``path``.

    ``path`` must resolve inside ``root``, if given.
    The temporary file is ``.NAME.XXXXXXXX.tmp``, or ``.negfb-XXXXXXXX.tmp`` when ``NAME`` is
    too long for that. An ``OSError`` (a full disk, a folder that cannot be written) leaves
    ``path`` as it was, no temporary file behind, and names ``path`` in its ``filename``.
    """
    path = Path(path)
    _confine(path, root)
    long_name = len(os.fsencode(path.name)) > _LONG_NAME
    with _naming(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            prefix=".negfb-" if long_name else f".{path.name}.", suffix=".tmp", dir=path.parent
        )
        try:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(
                tmp, 0o666 & ~umask
            )  # as an ordinary open() would create it, not mkstemp's 0600
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


@contextmanager
def _naming(path: Path) -> Iterator[None]:
    """Give an ``OSError`` raised inside the block ``path`` as its file name, if it names none.

    ``os.write`` and ``os.fsync`` failing on a full disk raise ``OSError(ENOSPC)`` without a
    file name; the command line's one-line error names the file being written.
    """
    try:
        yield
    except OSError as exc:
        if exc.filename is None and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror or os.strerror(exc.errno), str(path)) from None
        raise


def lock_holder(folder: str | Path) -> str | None:
    """Who holds the :func:`run_lock` of ``folder``: ``"pid N (command)"``, or None if nobody does.

    Tested with a shared lock, taken and dropped at once; the file is not written.
    """
    path = Path(folder) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _describe(os.pread(fd, 65536, 0))
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _describe(content: bytes) -> str:
    """``"pid N (command)"`` from a lock file's content (``pid N`` line, then the command line)."""
    lines = content.decode("utf-8", "replace").splitlines()
    pid = lines[0].strip() if lines else "pid unknown"
    return f"{pid} ({lines[1].strip()})" if len(lines) > 1 else pid


class RunLock:
    """The lock :func:`run_lock` holds; ``stale`` names the dead holder whose lock file it took over."""

    def __init__(self, folder: Path, stale: str | None) -> None:
        self.folder = folder
        self.stale = stale


def _other_writer(folder: Path) -> tuple[Path, str] | None:
    """A live writer of a folder above ``folder`` or inside it: (its folder, who), or None."""
    top = Path(os.path.realpath(folder))
    for above in top.parents:
        who = lock_holder(above)
        if who is not None:
            return above, who
    if top.is_dir():
        for inner, _dirs, files in os.walk(top):
            if LOCK_NAME in files and Path(inner) != top:
                who = lock_holder(inner)
                if who is not None:
                    return Path(inner), who
    return None


def _busy(folder: Path, where: Path, who: str) -> InputError:
    place = "" if where == folder else f" (in {where})"
    return InputError(
        folder,
        None,
        f"is being written by another negfb process{place}: {who}; wait for it to "
        "end or choose another --out",
    )


def _take(path: Path, record: bytes, tries: int = 20) -> tuple[int, bytes | None]:
    """Open and lock ``path`` exclusively; returns (fd, what it held before, None if it was created).

    Retries a moment (another process may be testing the lock with :func:`lock_holder`),
    then raises ``InputError`` naming the holder.
    """
    import time

    created = False
    for attempt in range(tries):
        try:
            fd = os.open(
                path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644
            )
            created = True
        except FileExistsError:
            try:
                fd = os.open(path, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
            except FileNotFoundError:  # its holder removed it meanwhile
                continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            who = _describe(os.pread(fd, 65536, 0))
            os.close(fd)
            if attempt == tries - 1:
                raise _busy(path.parent, path.parent, who) from None
            time.sleep(0.025)
            continue
        try:
            same = os.fstat(fd).st_ino == os.stat(path, follow_symlinks=False).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # locked a file its holder removed as it ended: open the new one
            os.close(fd)
            continue
        before = None if created and not os.fstat(fd).st_size else os.pread(fd, 65536, 0)
        os.ftruncate(fd, 0)
        os.pwrite(fd, record, 0)
        return fd, before
    raise InputError(path, None, "could not be locked: it keeps being replaced by another process")


def _make_folders(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; returns those created, innermost first."""
    missing = []
    at = Path(os.path.abspath(folder))
    while not at.exists() and not at.is_symlink() and at != at.parent:
        missing.append(at)
        at = at.parent
    folder.mkdir(parents=True, exist_ok=True)
    return missing


@contextmanager
def run_lock(folder: str | Path, command: str) -> Iterator[RunLock]:
    """Hold the advisory write lock of ``folder`` (one writer per run folder) inside the block.

    ``folder`` (created if missing) gets :data:`LOCK_NAME` holding this process's pid and
    ``command``, locked with ``fcntl.flock``. Refused with an ``InputError`` naming the
    holder's pid and command when another process holds it, or holds the lock of a folder
    above ``folder`` or inside it (a run inside the other's). A lock file whose holder died
    is taken over (the kernel dropped its lock; :attr:`RunLock.stale` names it).

    On leaving the block the lock file is removed, and the folders created for it if they
    are still empty. If the block raised an ``InputError`` (refused: nothing written), the
    folder is left byte for byte as it was: a lock file that was there gets its content back.
    """
    folder = Path(folder)
    other = _other_writer(folder)
    if other is not None:
        raise _busy(folder, *other)
    created = _make_folders(folder)
    path = folder / LOCK_NAME
    record = f"pid {os.getpid()}\n{command}\n".encode()
    try:
        with _naming(path):
            fd, before = _take(path, record)
    except BaseException:
        _remove_empty(created)
        raise
    stale = _describe(before) if before else None
    refused = False
    try:
        yield RunLock(folder, stale)
    except InputError:
        refused = True
        raise
    finally:
        try:
            if refused and before is not None:
                os.ftruncate(fd, 0)
                os.pwrite(fd, before, 0)
            else:
                path.unlink(
                    missing_ok=True
                )  # while still locked: a waiting writer then opens a new file
        except OSError:
            pass
        finally:
            os.close(fd)
            _remove_empty(created)


def _remove_empty(folders: list[Path]) -> None:
    for f in folders:  # innermost first
        try:
            f.rmdir()
        except OSError:
            return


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
        raise InputError(
            path, None, f"cannot be read ({exc.strerror}; should hold {what})"
        ) from None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            path,
            None,
            f"not valid JSON (truncated or edited?): {exc.msg} at line {exc.lineno} "
            f"column {exc.colno}; should hold {what}",
        ) from None
    except RecursionError:  # arrays or objects nested deeper than the decoder goes
        raise InputError(
            path, None, f"not usable JSON: nested too deep; should hold {what}"
        ) from None
    if not isinstance(value, kind):
        raise InputError(
            path, None, f"holds a JSON {type(value).__name__}, not the {kind.__name__} of {what}"
        )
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

    ``path`` must resolve inside ``root``, if given.
    """
    path = Path(path)
    _confine(path, root)
    line = json.dumps(to_jsonable(record), sort_keys=True) + "\n"
    with _naming(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())
