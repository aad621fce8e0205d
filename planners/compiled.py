"""CasADi functions compiled by the system C compiler, kept on disk between runs.

The optimisers' per-knot functions (a knot's cost, gradient and exact Hessian, SX) run in
CasADi's virtual machine by default. :func:`compiled_functions` generates their C source
(``casadi.CodeGenerator``), compiles it into a shared library with the system C compiler
and loads the functions back (``casadi.external``), to be used in their place in the NLP.

The library is kept in a cache directory (:func:`default_cache_dir`:
``$XDG_CACHE_HOME/negfb_control/casadi``, else ``~/.cache/negfb_control/casadi``), named
by the SHA-256 of everything it is a function of: the generated source (which holds the
functions' structure and every constant baked into it, such as the blurred mask's cell
edges), CasADi's version, the compiler's identity and the flags. A structure is compiled
once per machine, not once per run; a library is written to a temporary name and renamed
into place, so a process never loads a half-written one, and two processes compiling the
same source at once both end with the same complete file.

The flags keep the numbers: no ``-ffast-math``, and ``-ffp-contract=off`` so that the
compiler fuses no multiply-add into one rounding. The compiled functions evaluate the same
operations in the same order as the virtual machine, with the same ``libm``, so their
results are the same in every bit (``tests/planners/test_compiled.py``).

Without a C compiler (:func:`find_compiler` finds none), or if compiling fails, the
functions are returned as they were: a plan is then only slower, never different. Every
lookup is recorded in :data:`COMPILE_LOG` (for the benchmarks: hits, compile times).

A library can also be compiled in the background (``background=True``): it is queued, and a
thread of this process compiles the queue one library after another, each in a child process
at low priority, while the caller goes on with the functions as they are; the next lookup of
the same structure loads the library. As
the compiled functions give the same numbers, what a run computes does not depend on when
the library arrives, only how fast.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import queue
import resource
import shlex
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import casadi as ca

__all__ = [
    "COMPILE_FLAGS",
    "COMPILE_LOG",
    "compiled_functions",
    "default_cache_dir",
    "find_compiler",
    "library_path",
    "wait_for_background",
]

#: -O1: as fast as -O2 on the knot functions (3-D Hessian 3.4 ms per 100 knots at both,
#: 13.6 in the virtual machine) in about two thirds of the compile time (docs/benchmarks.md)
COMPILE_FLAGS = ("-O1", "-ffp-contract=off", "-fPIC", "-shared")
#: what each call of :func:`compiled_functions` did, in order (cleared by nobody; small dicts)
COMPILE_LOG: list[dict[str, Any]] = []
#: libraries (by path: source, compiler and flags) that failed to compile in this process: not tried again
_FAILED: set[Path] = set()


@functools.lru_cache(maxsize=1)
def find_compiler() -> tuple[str, str] | None:
    """The system C compiler as ``(path, its --version's first line)``, or None without one.

    Looked up once per process: ``gcc``, then ``cc``, on the ``PATH``.
    """
    for name in ("gcc", "cc"):
        path = shutil.which(name)
        if path is None:
            continue
        try:
            out = subprocess.run(
                [path, "--version"], capture_output=True, text=True, timeout=30, check=True
            )
        except (OSError, subprocess.SubprocessError):
            continue
        return path, (out.stdout.splitlines() or [name])[0]
    return None


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/negfb_control/casadi`` (``~/.cache`` when it is unset or empty)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "negfb_control" / "casadi"


def _source(functions: Sequence[ca.Function]) -> str:
    cg = ca.CodeGenerator("negfb_compiled", {"with_header": False})
    for f in functions:
        cg.add(f)
    return str(cg.dump())


def library_path(
    source: str,
    compiler: tuple[str, str],
    cache_dir: Path,
    flags: Sequence[str] = COMPILE_FLAGS,
) -> Path:
    """Where the library of ``source`` built by ``compiler`` with ``flags`` is kept."""
    h = hashlib.sha256()
    for part in (source, str(ca.CasadiMeta.version()), compiler[1], platform.machine(), *flags):
        h.update(part.encode())
        h.update(b"\0")
    return cache_dir / f"{h.hexdigest()}.so"


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _compile(
    source: str, target: Path, compiler: str, flags: Sequence[str], low_priority: bool = False
) -> None:
    """Compile ``source`` into ``target``: written under a temporary name, then renamed.

    A shell script in a child process compiles and renames, so that a library is complete
    even if this process ends while it runs (a background compile); ``low_priority`` runs
    the compiler under ``nice`` where it exists, so that it yields to the planning. Raises
    ``subprocess.CalledProcessError`` when the compiler fails.
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=target.parent, prefix=".build-"))
    try:
        c_file = tmp / "negfb_compiled.c"
        c_file.write_text(source)
        so_file = tmp / target.name
        command = " ".join(
            shlex.quote(a) for a in [compiler, *flags, str(c_file), "-o", str(so_file), "-lm"]
        )
        nice = "if command -v nice >/dev/null 2>&1; then N='nice -n 10'; else N=; fi; "
        # the rename is atomic on one file system: the temporary is beside the library
        script = (
            f"{nice if low_priority else 'N=; '}$N {command} && "
            f"mv -f {shlex.quote(str(so_file))} {shlex.quote(str(target))}; "
            f"status=$?; rm -rf {shlex.quote(str(tmp))}; exit $status"
        )
        subprocess.run(
            ["/bin/sh", "-c", script],
            stdin=subprocess.DEVNULL,
            check=True,
            capture_output=True,
            timeout=600,
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


#: libraries waiting for or in the background compile of this process, in order
_QUEUE: queue.Queue[tuple[str, Path, str, tuple[str, ...]]] = queue.Queue()
#: the libraries queued and not yet finished (so that none is queued twice)
_PENDING: set[Path] = set()
_WORKER: list[threading.Thread] = []
_WORKER_LOCK = threading.Lock()


def _forget_background_in_child() -> None:  # pragma: no cover - runs in a forked child
    """A forked child has no worker thread and a copy of the lock: it starts its own afresh."""
    global _QUEUE, _WORKER_LOCK
    _QUEUE = queue.Queue()
    _PENDING.clear()
    _WORKER.clear()
    _WORKER_LOCK = threading.Lock()


os.register_at_fork(after_in_child=_forget_background_in_child)


def _background_worker() -> None:
    """Compile the queued libraries one after another, each in a child process (a daemon thread)."""
    while True:
        source, target, compiler, flags = _QUEUE.get()
        try:
            _compile(source, target, compiler, flags, low_priority=True)
        except (OSError, subprocess.SubprocessError):
            _FAILED.add(target)
        finally:
            _PENDING.discard(target)
            _QUEUE.task_done()


def _compile_in_background(source: str, target: Path, compiler: str, flags: Sequence[str]) -> bool:
    """Queue ``source`` for the background compile into ``target``; False if it is already queued."""
    with _WORKER_LOCK:
        if target in _PENDING:
            return False
        _PENDING.add(target)
        if not _WORKER:
            worker = threading.Thread(target=_background_worker, name="negfb-compile", daemon=True)
            worker.start()
            _WORKER.append(worker)
    _QUEUE.put((source, target, compiler, tuple(flags)))
    return True


def wait_for_background() -> None:
    """Wait until this process's background compiles are done (tests, benchmarks)."""
    _QUEUE.join()


def compiled_functions(
    functions: Sequence[ca.Function],
    compile_missing: bool = True,
    cache_dir: Path | None = None,
    flags: Sequence[str] = COMPILE_FLAGS,
    background: bool = False,
) -> tuple[list[ca.Function], bool]:
    """``functions`` compiled (loaded from the disk cache, or compiled into it), and whether they are.

    Parameters
    ----------
    functions
        CasADi functions with distinct names (SX or MX; code generation must support them).
    compile_missing
        Compile when the cache does not hold the library; ``False`` only loads a library
        already there (the functions are returned as they are otherwise).
    cache_dir
        The libraries' directory (default :func:`default_cache_dir`).
    flags
        The compiler's flags (part of the library's name).
    background
        With ``compile_missing=False``: on a miss, start compiling the library in a child
        process (unless one is still running) and return the functions as they are.

    Returns
    -------
    (functions, compiled)
        The compiled functions, same names and signatures, and True; or the given functions
        and False (no compiler, a failed compile, or a miss with ``compile_missing=False``).
    """
    functions = list(functions)
    record: dict[str, Any] = {"names": [f.name() for f in functions], "compiled": False}
    COMPILE_LOG.append(record)
    compiler = find_compiler()
    if compiler is None:
        record["outcome"] = "no compiler"
        return functions, False
    directory = cache_dir or default_cache_dir()
    if not compile_missing and not background and not any(directory.glob("*.so")):
        # nothing was ever compiled here: spare the code generation (about 80 ms for a
        # 3-D knot's three functions) that could only find a miss
        record["outcome"] = "miss"
        return functions, False
    t0 = time.perf_counter()
    source = _source(functions)
    record["codegen_s"] = time.perf_counter() - t0
    target = library_path(source, compiler, directory, flags)
    record["library"] = str(target)
    if not target.exists():
        if not compile_missing or target in _FAILED:
            record["outcome"] = "miss"
            if background and target not in _FAILED:
                queued = _compile_in_background(source, target, compiler[0], flags)
                record["outcome"] = (
                    "miss, compiling in the background" if queued else "miss, queued"
                )
            return functions, False
        w, c = time.perf_counter(), _children_cpu()
        try:
            _compile(source, target, compiler[0], flags)
        except (OSError, subprocess.SubprocessError) as exc:
            _FAILED.add(target)
            record.update(outcome=f"failed: {type(exc).__name__}")
            return functions, False
        finally:
            record.update(compile_s=time.perf_counter() - w, compile_cpu_s=_children_cpu() - c)
        record["outcome"] = "compiled"
    else:
        record["outcome"] = "hit"
    try:
        loaded = [ca.external(f.name(), str(target)) for f in functions]
    except RuntimeError as exc:  # a library that does not load: the functions as they are
        record["outcome"] = f"failed to load: {exc}"
        return functions, False
    record["compiled"] = True
    return loaded, True
