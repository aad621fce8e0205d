"""``negfb export``: write every path of a run as CSV."""

from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``export`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser("export", help="write every path of a run as CSV")
    p.set_defaults(func=lambda args: 2)
