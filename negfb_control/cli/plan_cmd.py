"""``negfb plan``: fit a policy on demonstrations and write one planned path as CSV."""

from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``plan`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser("plan", help="fit a policy on demonstrations and write one planned path as CSV")
    p.set_defaults(func=lambda args: 2)
