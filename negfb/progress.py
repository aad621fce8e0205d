"""One progress display for every command: a bar on a terminal, a few plain lines elsewhere.

On a terminal the bar is tqdm's, redrawn in place. Anywhere else (a log file, a pipe, a CI
job's output) a redrawn bar is a stream of carriage returns; instead one line is written
each time another tenth of the work is done, at most ten lines in all::

    feedback planar_simple poe: 30 % (18/60 cycles, 12 s)
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, TextIO

__all__ = ["Progress", "progress_bar", "is_terminal"]


def is_terminal(stream: TextIO) -> bool:
    """Whether ``stream`` is a terminal (False for a closed stream or one without ``isatty``)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class Progress:
    """Counts work done and writes a line at each tenth of ``total``; tqdm's ``update``/``close`` API.

    Parameters
    ----------
    total
        The units of work expected (a resumed run may end short of it: its last lines are
        then simply not written).
    desc
        What is being done; starts each line. :meth:`set_description` changes it.
    unit
        The unit counted, singular (``cycle``); the lines use its plural.
    stream
        Where the lines go (standard error when None).
    disable
        Write nothing (``--quiet``).
    """

    def __init__(
        self,
        total: int,
        desc: str,
        unit: str = "cycle",
        stream: TextIO | None = None,
        disable: bool = False,
    ) -> None:
        self.total, self.desc, self.unit, self.disable = int(total), desc, unit, disable
        self.stream = stream if stream is not None else sys.stderr
        self.n = 0
        self._tenths = 0  # tenths of the total already reported
        self._start = time.monotonic()
        self._lock = threading.Lock()

    def update(self, n: int = 1) -> None:
        """Count ``n`` more units; write a line for each tenth of the total newly reached."""
        with self._lock:
            self.n += n
            if self.disable or self.total <= 0:
                return
            tenths = min(10, self.n * 10 // self.total)
            if tenths > self._tenths:
                self._tenths = tenths
                elapsed = time.monotonic() - self._start
                try:
                    print(
                        f"{self.desc}: {tenths * 10} % ({self.n}/{self.total} {self.unit}s, {elapsed:.0f} s)",
                        file=self.stream,
                        flush=True,
                    )
                except (OSError, ValueError):  # progress is never worth stopping a run for
                    self.disable = True

    def set_description(self, desc: str) -> None:
        """Name what is being done from now on."""
        self.desc = desc

    def close(self) -> None:
        """Nothing to clear: every line written is complete."""

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress_bar(
    total: int, desc: str, unit: str = "cycle", disable: bool = False, stream: TextIO | None = None
) -> Any:
    """A progress display for ``total`` units: tqdm's bar on a terminal, else a :class:`Progress`.

    Parameters
    ----------
    total, desc, unit
        The work expected, what it is (starts each line) and the unit counted.
    disable
        Show nothing (``--quiet``).
    stream
        Where it goes; standard error when None. The bar is drawn only if it is a terminal.

    Returns
    -------
    tqdm.tqdm or Progress
        Either way with ``update(n)``, ``set_description(desc)`` and ``close()``.
    """
    stream = stream if stream is not None else sys.stderr
    if not disable and is_terminal(stream):
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=stream)
    return Progress(total, desc, unit, stream, disable)
