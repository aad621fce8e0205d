"""Jobs shared with forked copies of this process, giving the results a loop would.

A plan's optimiser starts are independent solves of one NLP: threads gain little there
(the mask's Python callback holds the GIL, and one CasADi ``nlpsol`` called from several
threads at once aborted the process), and a fresh process would have to build the NLP
again. A forked child has the parent's solvers, compiled functions and caches as they are:
it runs its share of the jobs and sends the results back through a pipe, and the parent
runs the first share meanwhile.

:func:`forked_map` is a loop in every way that matters: the results come in the items'
order and are the same in every bit (the child runs the same code on a copy of the same
memory). What a job changes in the process (a cache filled, a compile queued) stays in the
child and is lost, so a caller runs first, in the parent, the job that builds what the
others share. A child that fails in any way (an exception, a crash, no answer within
:data:`MIN_WAIT_S` seconds or :data:`WAIT_FACTOR` times the parent's own share) has its
share run again in the parent, so that an exception is raised as the loop would raise it;
a fork the system refuses (no process to be had) leaves the shares not forked to the parent.
After a child that did not answer, this process forks no more. Forking is used on Linux
only (elsewhere, and with ``processes=1``, it is the loop).

The bytes unpickled are the child's results written by this module to a pipe it opened:
never a file, never another process's data.
"""

from __future__ import annotations

import contextlib
import gc
import os
import pickle
import select
import signal
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

__all__ = ["forked_map", "can_fork", "MIN_WAIT_S", "WAIT_FACTOR"]

T = TypeVar("T")
R = TypeVar("R")

#: the least time (s) the parent waits for a child after its own share is done
MIN_WAIT_S = 60.0
#: and how many times its own share's duration it waits at least
WAIT_FACTOR = 20.0

#: why this process forks no more (a child that did not answer), or None
_stopped: str | None = None


def can_fork() -> bool:
    """Whether :func:`forked_map` forks here: Linux, and no child has failed to answer yet."""
    return hasattr(os, "fork") and sys.platform.startswith("linux") and _stopped is None


def forked_map(fn: Callable[[T], R], items: Sequence[T], processes: int) -> list[R]:
    """``[fn(x) for x in items]``, the items shared among this process and ``processes - 1`` forked children.

    Each process takes a contiguous share; the parent the first. See the module docstring
    for what a child keeps and what happens when one fails.
    """
    items = list(items)
    n = min(int(processes), len(items))
    if n <= 1 or not can_fork():
        return [fn(x) for x in items]
    bounds = [round(k * len(items) / n) for k in range(n + 1)]
    shares = [items[bounds[k] : bounds[k + 1]] for k in range(n)]
    children: list[tuple[int, int, list[T]]] = []
    try:
        for share in shares[1:]:
            try:
                children.append(_fork(fn, share, [fd for _, fd, _ in children]))
            except OSError:  # no process to be had (EAGAIN, ENOMEM): the rest run here
                break
        unforked = [x for share in shares[1 + len(children) :] for x in share]
        started = time.perf_counter()
        results = [fn(x) for x in shares[0]]
        deadline = time.monotonic() + max(MIN_WAIT_S, WAIT_FACTOR * (time.perf_counter() - started))
        while children:
            pid, fd, share = children.pop(0)
            try:
                got = _receive(pid, fd, deadline)  # closes fd
            except BaseException:
                _end(pid, None)
                raise
            results.extend(got if got is not None else [fn(x) for x in share])
        return results + [fn(x) for x in unforked]
    finally:
        for pid, fd, _ in children:  # an exception or an interrupt in the parent: no orphans
            _end(pid, fd)


def _fork(
    fn: Callable[[T], R], share: list[T], others: Sequence[int] = ()
) -> tuple[int, int, list[T]]:
    """A child running ``share`` and writing its pickled results to a pipe: (pid, read end, share).

    ``others`` are the read ends of the children forked before, which this one closes: each
    pipe's only reader is the parent, so a child whose parent died gets EPIPE, not a wait.
    """
    read_fd, write_fd = os.pipe()
    try:
        with warnings.catch_warnings():
            # Python 3.12 warns of a fork with threads alive (the background compile's, a
            # progress bar's): the child runs this module's code alone and never touches them
            warnings.simplefilter("ignore", DeprecationWarning)
            pid = os.fork()
    except OSError:
        os.close(read_fd)
        os.close(write_fd)
        raise
    if pid == 0:  # pragma: no cover - the child; its results are checked in the parent
        status = 1
        try:
            # the parent's handlers (a run's SIGTERM clean-up) are not the child's; Ctrl-C
            # reaches the parent, which ends its children
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            gc.disable()  # a collection would touch, and so copy, the parent's whole heap
            for fd in (read_fd, *others):
                os.close(fd)
            payload = pickle.dumps([fn(x) for x in share], protocol=pickle.HIGHEST_PROTOCOL)
            with os.fdopen(write_fd, "wb") as pipe:
                pipe.write(payload)
            status = 0
        finally:
            os._exit(status)  # never the parent's clean-up, buffers or atexit handlers
    os.close(write_fd)
    return pid, read_fd, share


def _receive(pid: int, fd: int, deadline: float) -> list[Any] | None:
    """The child's results, or None if it failed or has not answered by ``deadline``."""
    global _stopped
    chunks: list[bytes] = []
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                _stopped = f"a forked child (pid {pid}) did not answer in time"
                _end(pid, None)
                return None
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
    finally:
        os.close(fd)
    _, status = os.waitpid(pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        return None
    results = pickle.loads(b"".join(chunks))
    return results if isinstance(results, list) else None


def _end(pid: int, fd: int | None) -> None:
    """Kill and reap a child, closing its pipe's read end if still open."""
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)
    if fd is not None:
        with contextlib.suppress(OSError):
            os.close(fd)
