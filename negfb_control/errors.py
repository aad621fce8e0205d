"""Errors that name the file, the field and the problem.

Every error a user can cause by what they hand the program is an ``InputError``: the
command line prints its message on one line and exits with status 2, before anything
is written.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad user input: ``source`` (a file or argument), ``field`` and ``problem``."""

    def __init__(self, source: str | Path | None, field: str | None, problem: str) -> None:
        self.source = str(source) if source is not None else None
        self.field = field
        self.problem = problem
        parts = []
        if self.source:
            parts.append(self.source)
        if field:
            parts.append(f"field '{field}'")
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {problem}" if prefix else problem)

    def __reduce__(self) -> tuple[type, tuple[str | None, str | None, str]]:
        # so that an InputError raised in a joblib or Dask worker reaches the caller as itself
        return (type(self), (self.source, self.field, self.problem))
