"""Where trials run besides this process: a Dask scheduler checked before use, and local workers that end with it.

:func:`check_scheduler_address` reads ``--scheduler``; :func:`dask_client` refuses a
scheduler that does not answer within :data:`SCHEDULER_TIMEOUT_S`;
:func:`worker_initializer` makes each local joblib worker end itself once the process
that started it has died (:data:`_WATCH_PARENT`).
"""

from __future__ import annotations

import re
from typing import Any

from negfb_control.errors import InputError
from negfb_control.extras import require

__all__ = [
    "SCHEDULER_TIMEOUT_S",
    "check_scheduler_address",
    "dask_client",
    "WATCH_PARENT_S",
    "worker_initializer",
]

#: Seconds to reach a Dask scheduler and hear it answer, before ``--scheduler`` is refused.
SCHEDULER_TIMEOUT_S = 10.0
_HOST_NAME = re.compile(
    r"[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?)*\.?"
)


def _shown(text: str) -> str:
    return repr(text if len(text) <= 80 else text[:77] + "...")


def check_scheduler_address(address: str) -> str:
    """A Dask scheduler's address as ``tcp://host:port``, from ``tcp://host:port`` or ``host:port``.

    The host is a name, an IPv4 address or a bracketed IPv6 one (``[::1]``), the port a
    number in 1..65535; nothing else (no other protocol, path or spaces). Anything else is
    an ``InputError`` naming ``--scheduler``, before anything runs.
    """
    import ipaddress

    if not isinstance(address, str):
        raise InputError(
            "--scheduler", None, f"must be an address tcp://host:port, got {type(address).__name__}"
        )
    bad = f"{_shown(address)} is not a Dask scheduler address: give tcp://host:port or host:port"
    rest = address.removeprefix("tcp://")
    if "://" in rest:
        raise InputError(
            "--scheduler",
            None,
            f"{_shown(address)}: only tcp:// scheduler addresses are supported "
            "(tcp://host:port or host:port)",
        )
    host, colon, port = rest.rpartition(":")
    if not colon or not host or not (port.isascii() and port.isdigit()) or len(port) > 5:
        raise InputError("--scheduler", None, bad)
    if not 1 <= int(port) <= 65535:
        raise InputError(
            "--scheduler", None, f"{_shown(address)}: the port must be in 1..65535, got {int(port)}"
        )
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            raise InputError("--scheduler", None, bad) from None
    elif len(host) > 253 or not _HOST_NAME.fullmatch(host):
        raise InputError("--scheduler", None, bad)
    return f"tcp://{host}:{int(port)}"


def _unreachable(address: str, why: str) -> InputError:
    return InputError("--scheduler", None, f"cannot reach the Dask scheduler at {address} ({why})")


def _probe_scheduler(address: str, timeout: float) -> None:
    """Refuse unless a Dask scheduler answers at ``address`` within ``timeout`` seconds.

    ``distributed.Client``'s own timeout covers the connection, not the handshake: a server
    that accepts the connection and never answers (an HTTP server, say) hangs it for good.
    So first a plain TCP connection (a refused or unknown address fails at once), then
    Dask's ``identity`` call under a hard deadline, in a thread of its own (so that it also
    works where the caller's thread runs an event loop).
    """
    import asyncio
    import socket
    import threading

    from distributed.comm import connect

    host, port = address.removeprefix("tcp://").rsplit(":", 1)
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise _unreachable(address, exc.strerror or type(exc).__name__) from None

    async def identity() -> Any:
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    answer: dict[str, Any] = {}

    def ask() -> None:
        try:
            answer["reply"] = asyncio.run(asyncio.wait_for(identity(), timeout))
        except BaseException as exc:  # noqa: BLE001 - every failure becomes one line below
            answer["error"] = exc

    thread = threading.Thread(target=ask, name="negfb-scheduler-probe", daemon=True)
    thread.start()
    thread.join(timeout + 5.0)
    if thread.is_alive() or isinstance(answer.get("error"), TimeoutError):
        raise _unreachable(address, f"nothing answered as a Dask scheduler within {timeout:g} s")
    if "error" in answer:
        error = answer["error"]
        first = str(error).splitlines()[0] if str(error) else ""
        raise _unreachable(address, f"{type(error).__name__}: {first}"[:200])
    reply = answer.get("reply")
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise _unreachable(address, "what answered is not a Dask scheduler")


def dask_client(scheduler: str, timeout: float | None = None) -> Any:
    """A client of the Dask scheduler at ``scheduler`` (joblib's dask backend uses it), within ``timeout``.

    ``timeout`` None: :data:`SCHEDULER_TIMEOUT_S`.
    """
    require("cluster", "--scheduler")
    from distributed import Client

    timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout
    _probe_scheduler(scheduler, timeout)
    try:
        return Client(scheduler, timeout=timeout)
    except Exception as exc:  # noqa: BLE001 - a failure to connect, whatever distributed raises, is one line
        raise _unreachable(
            scheduler, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"[:200]
        ) from None


#: Seconds between a worker's looks at its parent (:data:`_WATCH_PARENT`).
WATCH_PARENT_S = 0.2
#: What each local worker process runs first (loky's initializer): end the worker once the
#: process that started it (``{parent}``) has died. A loky worker outlives its parent when that
#: is killed with SIGKILL (no clean-up runs), holding a core and the pipes its resource
#: tracker waits on. Once the parent dies the worker is handed to another process (init or a
#: subreaper), so ``os.getppid()`` changes: checked at once (the parent may have died while the
#: worker started) and then every :data:`WATCH_PARENT_S` s by a daemon thread. It is code for
#: the built-in ``exec``, not a function of this package, so that the worker runs it before it
#: imports numpy and this package (20 s on a loaded machine), not after. Not
#: ``prctl(PR_SET_PDEATHSIG)``: that fires when the *thread* that started the worker ends, and
#: loky starts workers from whichever thread submits or resizes (its manager thread, a
#: caller's short-lived thread), so it would kill live workers of a live run.
_WATCH_PARENT = """
import os, threading, time
if os.getppid() != {parent}:
    os._exit(1)
def watch():
    while True:
        time.sleep({every})
        if os.getppid() != {parent}:
            os._exit(1)
threading.Thread(target=watch, name="negfb-parent-watch", daemon=True).start()
"""


def worker_initializer() -> dict[str, Any]:
    """The loky options that make each local worker die with this process (:data:`_WATCH_PARENT`)."""
    import os

    return {
        "initializer": exec,
        "initargs": (_WATCH_PARENT.format(parent=os.getpid(), every=WATCH_PARENT_S), {}),
    }
