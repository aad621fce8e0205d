"""``--jobs``: trials in parallel processes, at most one per CPU unless ``--oversubscribe``.

Shared by ``negfb feedback``, ``negfb benchmark scenes`` and ``negfb experiment``. More
processes than CPUs only share the CPUs (each trial is one process's work), so ``--jobs``
above the CPUs this process may use is lowered to them, with a note on stderr, unless
``--oversubscribe`` is given; ``run_experiment`` then starts no more workers than trials.
"""

from __future__ import annotations

import argparse
import sys

from negfb_control.errors import InputError

__all__ = ["add_jobs_options", "jobs_from_args"]


def add_jobs_options(group: argparse._ActionsContainer) -> None:
    """Add ``--jobs`` and ``--oversubscribe`` to ``group``."""
    group.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="J",
        help="trials run in parallel processes (joblib): at most one per CPU this process may use "
        "(unless --oversubscribe) and one per trial",
    )
    group.add_argument(
        "--oversubscribe",
        action="store_true",
        help="allow --jobs above the CPUs this process may use",
    )


def jobs_from_args(args: argparse.Namespace, scheduler: str | None = None) -> int:
    """The worker processes to ask for: ``--jobs``, lowered to the CPUs unless ``--oversubscribe``.

    Parameters
    ----------
    args
        The parsed options, with ``jobs`` and ``oversubscribe``.
    scheduler
        A Dask scheduler's address: its cluster decides, so ``--jobs`` is only checked.

    Returns
    -------
    int
        At least 1; raises ``InputError`` naming ``--jobs`` if it is 0 or negative.
    """
    from negfb_control.threads import available_cpus

    if args.jobs < 1:
        raise InputError("--jobs", None, f"must be at least 1, got {args.jobs}")
    cpus = available_cpus()
    if args.jobs > cpus and not args.oversubscribe and scheduler is None:
        print(
            f"negfb: --jobs {args.jobs} lowered to {cpus}, the CPUs this process may use "
            f"(--oversubscribe keeps {args.jobs})",
            file=sys.stderr,
        )
        return cpus
    return args.jobs
