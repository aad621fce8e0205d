"""``negfb demos``: write a task's bundled demonstrations to CSV or NPZ, to inspect or edit."""

from __future__ import annotations

import argparse
from pathlib import Path

from negfb.help import DefaultsHelpFormatter
from negfb.wiring import TASKS
from negfb_control.errors import InputError

__all__ = ["register"]


def _cmd(args: argparse.Namespace) -> int:
    from negfb.wiring import load_task
    from negfb_control.data import save_demos

    out = Path(args.out)
    if out.suffix.lower() not in (".csv", ".npz"):
        raise InputError(out, None, "must end in .csv or .npz")
    if out.exists() and not args.force:
        raise InputError(out, None, "exists; pass --force to replace it")
    _, pool, task = load_task(args.task, args.scene, None, args.seed)
    save_demos(pool, out)
    labels = sorted({str(lab) for lab in pool.labels})
    print(f"{task}: {len(pool)} demonstrations ({', '.join(labels)}) written to {out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demos`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser(
        "demos",
        help="write a task's bundled demonstrations to CSV or NPZ",
        description="Write the demonstrations a bundled task (or a scene with a [demos] route "
        "table) generates to CSV or NPZ, with their labels, to inspect or edit and "
        "give back with --demos.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--task", choices=TASKS, help="a bundled task; give --task or --scene")
    p.add_argument(
        "--scene", metavar="FILE", help="a scene TOML with a [demos] route table, instead of --task"
    )
    p.add_argument(
        "--out", metavar="FILE", required=True, help="demonstrations file (.csv or .npz)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the demonstration generator")
    p.add_argument("--force", action="store_true", help="replace an existing file")
    p.set_defaults(func=_cmd)
