"""The ``negfb`` command line (the composition root).

    negfb feedback --task planar_simple --method poe --selection mask --threshold 10 \
                   --n-demos 2 --cycles 5 --trials 100 --out runs/simple

Every subcommand lives in a module of its own (:data:`COMMAND_MODULES`), which adds it to
the parser with ``register(sub)``.

Every problem with what the user gave is one line on stderr naming the file or option,
the field and the problem, exit status 2, and nothing written: option values and output
paths are checked (:mod:`negfb_control.cli.checks`) before a command starts. Ctrl-C and
SIGTERM end a command with a line saying how to resume it, exit status 130 or 143.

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

__all__ = ["main", "build_parser", "interrupted_message", "Terminated", "COMMAND_MODULES", "OUTPUT_FOLDER_COMMANDS",
           "OUTPUT_FOLDER_OPTIONS", "OUTPUT_FILE_OPTIONS", "EXIT_INTERRUPTED"]

#: Modules under ``negfb_control.cli`` that each add one subcommand with ``register(sub)``,
#: in the order ``negfb --help`` lists them.
COMMAND_MODULES: tuple[str, ...] = ("feedback_cmd", "experiment_cmd", "demo_cmd", "demos_cmd", "inspect_cmd",
                                    "replay_cmd", "benchmark_cmd", "plan_cmd", "export_cmd")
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


#: Options naming an output folder, per subcommand: checked writable before anything runs.
OUTPUT_FOLDER_OPTIONS: dict[str, tuple[str, ...]] = {"feedback": ("out",), "experiment": ("out",), "demo": ("out",),
                                                     "benchmark": ("out", "write")}
#: Options naming an output file, per subcommand: its folder checked writable likewise.
OUTPUT_FILE_OPTIONS: dict[str, tuple[str, ...]] = {"inspect": ("out",), "demos": ("out",), "replay": ("html",)}
#: Exit statuses when interrupted: 128 + the signal's number, as a shell reports it.
EXIT_INTERRUPTED = {"SIGINT": 130, "SIGTERM": 143}


class Terminated(BaseException):
    """Raised in the main thread when the process receives SIGTERM (as Ctrl-C raises KeyboardInterrupt)."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


def _check_args(args: argparse.Namespace) -> None:
    from negfb_control.cli.checks import check_option_values, check_output_file, check_output_folder

    check_option_values(args)
    for dest in OUTPUT_FOLDER_OPTIONS.get(args.command, ()):
        if getattr(args, dest, None) is not None:
            check_output_folder(getattr(args, dest), "--" + dest)
    for dest in OUTPUT_FILE_OPTIONS.get(args.command, ()):
        if getattr(args, dest, None) is not None:
            check_output_file(getattr(args, dest), "--" + dest)


def interrupted_message(args: argparse.Namespace, argv: Sequence[str]) -> str:
    """What to print when a command is interrupted: how to continue it, if it wrote anything.

    A run folder is resumable after an interrupt because each trial's state is written
    atomically after every cycle (``negfb_control.io``) and resuming rebuilds the cycle log
    from those states. ``--resume`` is offered only once the run's ``config.json`` exists.
    """
    import shlex
    from pathlib import Path

    out = getattr(args, "out", None) if args.command in OUTPUT_FOLDER_COMMANDS else None
    if out is None:
        return "interrupted" + ("; nothing was written (no --out)" if args.command == "feedback" else "")
    command = ["negfb", *argv]
    if args.command == "demo":  # the demo continues its runs by itself
        return f"interrupted; continue with the same command: {shlex.join(command)}"
    started = (Path(out) / "config.json").exists() or args.command == "experiment"
    if not started:
        return f"interrupted before the run started; nothing to resume; run again: {shlex.join(command)}"
    if "--resume" not in command:
        command.append("--resume")
    return f"interrupted; resume with: {shlex.join(command)}"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``negfb`` command line.

    Parameters
    ----------
    argv
        The arguments after the program name; None reads ``sys.argv``.

    Returns
    -------
    int
        The exit status: 0; 2 for bad input (one line on stderr); 130 when interrupted
        (Ctrl-C) and 143 when terminated (SIGTERM), after a line saying how to resume.
    """
    import signal
    import threading

    from negfb_control.io import output_root
    from negfb_control.threads import limit_blas_threads

    limit_blas_threads()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    out = getattr(args, "out", None) if args.command in OUTPUT_FOLDER_COMMANDS else None
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if in_main else None
    try:
        _check_args(args)
        with output_root(out):
            return args.func(args)
    except InputError as exc:
        print(f"negfb: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"negfb: {interrupted_message(args, argv)}", file=sys.stderr)
        return EXIT_INTERRUPTED["SIGINT"]
    except Terminated:
        print(f"negfb: {interrupted_message(args, argv)}", file=sys.stderr)
        return EXIT_INTERRUPTED["SIGTERM"]
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


if __name__ == "__main__":
    sys.exit(main())
