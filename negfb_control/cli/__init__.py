"""The ``negfb`` command line (the composition root).

    negfb feedback --task planar_simple --method poe --selection mask --threshold 50 \
                   --n-demos 2 --cycles 5 --trials 100 --out runs/simple

Every subcommand lives in a module of its own (:data:`COMMAND_MODULES`), which adds it to
the parser with ``register(sub)``.

Every problem with what the user gave is one line on stderr naming the file or option,
the field and the problem, exit status 2, and nothing written.

Commands with an output folder (:data:`OUTPUT_FOLDER_COMMANDS`) run inside
``negfb_control.io.output_root(--out)``: every file they write must resolve inside it, and
a folder holding a symbolic link that leads out of it is refused before anything is written.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from negfb_control.errors import InputError

__all__ = ["main", "build_parser", "COMMAND_MODULES", "OUTPUT_FOLDER_COMMANDS"]

#: Modules under ``negfb_control.cli`` that each add one subcommand with ``register(sub)``,
#: in the order ``negfb --help`` lists them.
COMMAND_MODULES: tuple[str, ...] = ("feedback_cmd", "experiment_cmd", "demo_cmd", "demos_cmd", "inspect_cmd",
                                    "replay_cmd", "benchmark_cmd")
#: Subcommands whose ``--out`` is a folder they fill with names of their own (confined to it).
OUTPUT_FOLDER_COMMANDS: tuple[str, ...] = ("feedback", "experiment", "demo")


def build_parser() -> argparse.ArgumentParser:
    """Build the ``negfb`` parser with every subcommand of :data:`COMMAND_MODULES`.

    Returns
    -------
    argparse.ArgumentParser
        Its parsed namespace holds ``command`` (the subcommand's name) and ``func``, the
        subcommand's handler, which takes the namespace and returns the exit status.
    """
    parser = argparse.ArgumentParser(prog="negfb", description="Learn motions from ambiguous demonstrations "
                                     "and from the robot's own failures (PoE negative feedback).")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"negfb_control.cli.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``negfb`` command line.

    Parameters
    ----------
    argv
        The arguments after the program name; None reads ``sys.argv``.

    Returns
    -------
    int
        The exit status: 0, 2 for bad input (one line on stderr), 130 when interrupted.
    """
    from negfb_control.io import output_root
    from negfb_control.threads import limit_blas_threads

    limit_blas_threads()
    parser = build_parser()
    args = parser.parse_args(argv)
    out = getattr(args, "out", None) if args.command in OUTPUT_FOLDER_COMMANDS else None
    try:
        with output_root(out):
            return args.func(args)
    except InputError as exc:
        print(f"negfb: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("negfb: interrupted; resume with --resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
