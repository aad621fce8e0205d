"""The ``negfb`` command line (the composition root).

    negfb feedback --task planar_simple --method poe --selection mask --threshold 10 \
                   --n-demos 2 --cycles 5 --trials 100 --out runs/simple

Every subcommand lives in a module of its own (:data:`COMMAND_MODULES`), which adds it to
the parser with ``register(sub)``.

Every problem with what the user gave is one line on stderr naming the file or option,
the field and the problem, exit status 2, and nothing written: option values and output
paths are checked (:mod:`negfb.checks`) before a command starts. Ctrl-C and
SIGTERM end a command with a line saying how to resume it, exit status 130 or 143.

Commands with an output folder (:data:`OUTPUT_FOLDER_COMMANDS`) write only inside it: a
folder holding a symbolic link that leads out of it is refused before anything is written
(``negfb_control.io.check_no_escaping_links``), and each command passes ``--out`` down as
the root every one of its writes must resolve inside (a run's own files through its
``negfb_control.runs.folder.RunFolder``). Nothing is passed through the environment.
No setting is read from the environment: ``NEGFB_OUTPUT_ROOT`` and ``NEGFB_RECORD_DIR``,
which earlier versions read, are refused if set (:data:`RETIRED_ENVIRONMENT`).
They also hold ``negfb_control.io.run_lock(--out)``: one writer per run folder; a second
command writing the same folder (or one above or inside it) is refused naming the first's
pid and command line.

An output never replaces an input or another command's run: every output-file option
(:data:`OUTPUT_FILE_OPTIONS`) refuses a path that is one of the command's inputs or a run's
own file, and replaces an existing file or writes inside a run's folder only with
``--force`` (which every such command has). An empty path is refused for every path option.

A write that fails while a command runs (a full disk, a folder that became unwritable) ends
as one line, ``negfb: error: PATH: REASON (errno NAME)``, with the command that resumes a
run, exit status 2 (:data:`EXIT_WRITE_FAILED`); the trial states written before it stay
intact. Standard output closed early (``negfb ... | head -1``) is not an error: the command
still writes all of its files and exits 0, printing nothing more. Standard output that
cannot be written for another reason (``> /dev/full``) is one line on stderr, exit status
2, after the command has written its files. A character the output's encoding cannot
show (a scene named in Greek under ``PYTHONIOENCODING=ascii``) is printed as its
backslash escape, never a crash.

Global options: ``--version``; ``-v``/``--verbose`` (repeatable) and ``-q``/``--quiet``
set how much Python's logging shows (:data:`NOISY_LOGGERS`: the INFO lines of libraries,
such as Drake's ``Meshcat listening ...``, only with ``-v``; ``-q`` shows errors only and
no progress). The command's own ``negfb: note:`` lines are not logging and always show.
Building the parser (and ``--help``) loads no learning stack: each command imports what
it runs inside its handler.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import shlex
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from negfb_control import __version__
from negfb_control.errors import InputError

__all__ = [
    "main",
    "build_parser",
    "check_retired_environment",
    "RETIRED_ENVIRONMENT",
    "NOISY_LOGGERS",
    "log_threshold",
    "interrupted_message",
    "Terminated",
    "COMMAND_MODULES",
    "OUTPUT_FOLDER_COMMANDS",
    "OUTPUT_FOLDER_OPTIONS",
    "OUTPUT_FILE_OPTIONS",
    "EXIT_INTERRUPTED",
    "EXIT_WRITE_FAILED",
    "POSITIONAL_NAMES",
    "INPUT_PATH_OPTIONS",
    "write_failed_message",
]

#: Modules under ``negfb`` that each add one subcommand with ``register(sub)``,
#: in the order ``negfb --help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "feedback_cmd",
    "experiment_cmd",
    "demo_cmd",
    "demos_cmd",
    "inspect_cmd",
    "replay_cmd",
    "benchmark_cmd",
    "plan_cmd",
    "export_cmd",
)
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
    parser = argparse.ArgumentParser(
        prog="negfb",
        description="Learn motions from ambiguous demonstrations "
        "and from the robot's own failures (PoE negative feedback).",
    )
    parser.add_argument("--version", action="version", version=f"negfb {__version__}")
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        dest="verbosity",
        help="show more of the libraries' log: -v their INFO lines (Drake's meshcat URL, ...), "
        "-vv their DEBUG lines",
    )
    parser.add_argument(
        "-q",
        "--quiet",
        action="count",
        default=0,
        dest="quietness",
        help="show only errors of the libraries' log, and no progress",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"negfb.{name}").register(sub)
    for (
        command
    ) in OUTPUT_FILE_OPTIONS:  # every command writing a named file can be told to replace it
        p = sub.choices[command]
        if not any(action.dest == "force" for action in p._actions):
            p.add_argument(
                "--force",
                action="store_true",
                help="replace an existing output file, or write one inside a run's folder",
            )
    return parser


#: Options naming an output folder, per subcommand: checked writable before anything runs.
OUTPUT_FOLDER_OPTIONS: dict[str, tuple[str, ...]] = {
    "feedback": ("out",),
    "experiment": ("out",),
    "demo": ("out",),
    "benchmark": ("out", "write"),
}
#: Options naming an output file, per subcommand: its folder checked writable likewise.
OUTPUT_FILE_OPTIONS: dict[str, tuple[str, ...]] = {
    "inspect": ("out",),
    "demos": ("out",),
    "replay": ("html",),
}
#: Exit statuses when interrupted: 128 + the signal's number, as a shell reports it.
EXIT_INTERRUPTED = {"SIGINT": 130, "SIGTERM": 143}
#: Exit status when a write fails while the command runs (a full disk), as for bad input.
EXIT_WRITE_FAILED = 2
#: Options (and positionals) naming an input file or folder, in any subcommand: none may be empty.
INPUT_PATH_OPTIONS: tuple[str, ...] = ("run", "scene", "demos")
#: How an error names each positional argument (the others are named ``--option``).
POSITIONAL_NAMES = {"run": "RUN", "group": "GROUP"}


#: Libraries whose log speaks up below WARNING (pydrake sets its logger to INFO when imported, and
#: prints ``INFO:drake:Meshcat listening for connections at ...``): shown per :func:`log_threshold`.
NOISY_LOGGERS: tuple[str, ...] = ("drake", "matplotlib", "numba", "distributed", "PIL")


def log_threshold(verbosity: int, quietness: int) -> int:
    """The lowest level of the libraries' log shown: WARNING, INFO with ``-v``, DEBUG with ``-vv``, ERROR with ``-q``."""
    import logging

    step = verbosity - quietness
    return (
        logging.ERROR
        if step < 0
        else (logging.WARNING, logging.INFO)[step]
        if step < 2
        else logging.DEBUG
    )


class _AtLeast:
    """A logging filter passing records of ``level`` and above.

    A filter, not a level: pydrake sets its logger's level when it is imported, which may be
    after :func:`main` starts.
    """

    def __init__(self) -> None:
        self.level = 30

    def filter(self, record: Any) -> bool:
        return record.levelno >= self.level


_LOG_FILTER = _AtLeast()


def _set_verbosity(args: argparse.Namespace) -> Any:
    """Apply ``-v``/``-q`` to the libraries' log (and ``-q`` to the progress); return what undoes it."""
    import logging

    level = log_threshold(getattr(args, "verbosity", 0), getattr(args, "quietness", 0))
    _LOG_FILTER.level = level
    for name in NOISY_LOGGERS:
        logging.getLogger(name).addFilter(_LOG_FILTER)
    root = logging.getLogger()
    added, root_level = None, root.level
    if level < logging.WARNING:  # -v: the INFO (-vv: DEBUG) lines of any library, on stderr
        if not root.handlers:
            added = logging.StreamHandler(sys.stderr)
            added.setFormatter(logging.Formatter(logging.BASIC_FORMAT))
            root.addHandler(added)
        root.setLevel(level)
    if getattr(args, "quietness", 0) and hasattr(args, "quiet"):
        args.quiet = True  # the command's own --quiet: no progress

    def undo() -> None:
        for name in NOISY_LOGGERS:
            logging.getLogger(name).removeFilter(_LOG_FILTER)
        if added is not None:
            root.removeHandler(added)
        root.setLevel(root_level)

    return undo


def _escape_unencodable() -> None:
    """Print what the output's encoding cannot show as backslash escapes rather than fail on it."""
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            try:
                stream.reconfigure(errors="backslashreplace")
            except (ValueError, OSError, TypeError):  # closed, or a stream that cannot change
                pass


class Terminated(BaseException):
    """Raised in the main thread when the process receives SIGTERM (as Ctrl-C raises KeyboardInterrupt)."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


def _name(dest: str) -> str:
    return POSITIONAL_NAMES.get(dest, "--" + dest.replace("_", "-"))


def _inputs(args: argparse.Namespace) -> dict[str, Path]:
    """Every argument that names an existing file or folder other than an output: the command's inputs."""
    outputs = {
        *OUTPUT_FOLDER_OPTIONS.get(args.command, ()),
        *OUTPUT_FILE_OPTIONS.get(args.command, ()),
    }
    found = {}
    for dest, value in vars(args).items():
        if dest in outputs or dest == "command" or not isinstance(value, str):
            continue
        try:
            if Path(value).exists():
                found[_name(dest)] = Path(value)
        except OSError:  # a name too long to be a file: not an input
            continue
    return found


#: Environment variables earlier versions read, each with what replaced it. Settings reach the
#: code as arguments now, never through the environment, so one still set is refused rather
#: than silently ignored.
RETIRED_ENVIRONMENT: dict[str, str] = {
    "NEGFB_OUTPUT_ROOT": "every command confines its writes to its --out, passed down as an argument",
    "NEGFB_RECORD_DIR": "recordings go to --out's recordings/ (DrakeExecutorConfig.record_dir in Python)",
}


def check_retired_environment(environ: Mapping[str, str] | None = None) -> None:
    """Refuse (``InputError`` naming it) any variable of :data:`RETIRED_ENVIRONMENT` set in ``environ``.

    ``environ`` defaults to ``os.environ``; read here once, by the command line only.
    """
    seen: Mapping[str, str] = os.environ if environ is None else environ
    for name, instead in RETIRED_ENVIRONMENT.items():
        if name in seen:
            raise InputError(name, None, f"is no longer read ({instead}); unset it")


def _check_args(args: argparse.Namespace) -> None:
    from negfb.checks import (
        check_option_values,
        check_output_file,
        check_output_folder,
        check_path_given,
    )
    from negfb_control.threads import plan_processes

    check_retired_environment()
    plan_processes()  # a bad NEGFB_PLAN_PROCESSES is refused before anything runs
    check_option_values(args)
    for dest in sorted(
        {
            *INPUT_PATH_OPTIONS,
            *OUTPUT_FOLDER_OPTIONS.get(args.command, ()),
            *OUTPUT_FILE_OPTIONS.get(args.command, ()),
        }
    ):
        value = getattr(args, dest, None)
        if isinstance(value, str):
            check_path_given(value, _name(dest))
    inputs = _inputs(args)
    for dest in OUTPUT_FOLDER_OPTIONS.get(args.command, ()):
        if getattr(args, dest, None) is not None:
            check_output_folder(getattr(args, dest), "--" + dest, inputs)
    for dest in OUTPUT_FILE_OPTIONS.get(args.command, ()):
        if getattr(args, dest, None) is not None:
            check_output_file(
                getattr(args, dest), "--" + dest, inputs, bool(getattr(args, "force", False))
            )


def interrupted_message(args: argparse.Namespace, argv: Sequence[str]) -> str:
    """What to print when a command is interrupted: how to continue it, if it wrote anything.

    A run folder is resumable after an interrupt because each trial's state is written
    atomically after every cycle (``negfb_control.io``) and resuming rebuilds the cycle log
    from those states. ``--resume`` is offered only once the run's ``config.json`` exists.
    """
    return _stopped_message("interrupted", args, argv)


def _stopped_message(what: str, args: argparse.Namespace, argv: Sequence[str]) -> str:
    """``what`` ("interrupted", or why a write failed), then how to continue the command."""
    out = getattr(args, "out", None) if args.command in OUTPUT_FOLDER_COMMANDS else None
    if out is None:
        return what + ("; nothing was written (no --out)" if args.command == "feedback" else "")
    command = ["negfb", *argv]
    if args.command == "demo":  # the demo continues its runs by itself
        return f"{what}; continue with the same command: {shlex.join(command)}"
    started = (Path(out) / "config.json").exists() or args.command == "experiment"
    if not started:
        return f"{what} before the run started; nothing to resume; run again: {shlex.join(command)}"
    if "--resume" not in command:
        command.append("--resume")
    return f"{what}; resume with: {shlex.join(command)}"


def write_failed_message(exc: OSError, args: argparse.Namespace, argv: Sequence[str]) -> str:
    """The one line for a write that failed: ``PATH: REASON (errno NAME)``, then how to resume the run."""
    name = errno.errorcode.get(exc.errno, str(exc.errno)) if exc.errno is not None else "unknown"
    reason = exc.strerror or str(exc) or type(exc).__name__
    where = f"{exc.filename}: " if exc.filename is not None else ""
    return _stopped_message(f"{where}{reason} (errno {name})", args, argv)


class _GuardedStdout:
    """Standard output that a failed write cannot stop the command on.

    Once a write or flush fails (a reader that closed the pipe, ``/dev/full``), the rest is
    dropped: the command goes on to write its files. ``failure`` holds the first error.
    """

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.failure: OSError | None = None

    def _failed(self, exc: OSError) -> None:
        if self.failure is None:
            self.failure = exc
        try:  # as Python's documentation advises for SIGPIPE: point the descriptor at devnull,
            fd = self.stream.fileno()  # so that flushing the stream at exit does not fail again
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, fd)
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass
        self.stream = open(os.devnull, "w")  # noqa: SIM115 - lives as long as the process

    def write(self, text: str) -> int:
        if self.failure is None:
            try:
                return self.stream.write(text)
            except OSError as exc:
                self._failed(exc)
        return len(text)

    def flush(self) -> None:
        if self.failure is None:
            try:
                self.stream.flush()
            except OSError as exc:
                self._failed(exc)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.stream, name)


def _stdout_status(guard: _GuardedStdout, status: int) -> int:
    """Flush standard output; on a failure other than a closed pipe, one line on stderr and status 2."""
    guard.flush()
    exc = guard.failure
    if exc is None or isinstance(exc, BrokenPipeError) or status != 0:
        return status
    name = errno.errorcode.get(exc.errno, str(exc.errno)) if exc.errno is not None else "unknown"
    print(
        f"negfb: error: standard output: {exc.strerror or exc} (errno {name}); what the command printed was "
        "lost, the files it wrote are complete",
        file=sys.stderr,
    )
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``negfb`` command line.

    Parameters
    ----------
    argv
        The arguments after the program name; None reads ``sys.argv``.

    Returns
    -------
    int
        The exit status: 0 (also when standard output was closed early, ``| head``); 2 for
        bad input, for a write that failed (one line on stderr, with how to resume) and for
        standard output that could not be written (after every file was); 130 when
        interrupted (Ctrl-C) and 143 when terminated (SIGTERM), after a line saying how to
        resume.
    """
    import signal
    import threading

    from negfb_control.threads import limit_blas_threads

    limit_blas_threads()
    _escape_unencodable()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    undo_verbosity = _set_verbosity(args)
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if in_main else None
    guard = _GuardedStdout(sys.stdout)
    sys.stdout = guard
    try:
        return _stdout_status(guard, _run(args, argv))
    finally:
        if sys.stdout is guard:
            sys.stdout = guard.stream if guard.failure is None else sys.__stdout__
        if in_main:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
        undo_verbosity()


def _run(args: argparse.Namespace, argv: list[str]) -> int:
    """Check the arguments, then run the command (in its output folder, holding its lock)."""
    from contextlib import nullcontext

    from negfb_control.io import check_no_escaping_links, run_lock

    out = getattr(args, "out", None) if args.command in OUTPUT_FOLDER_COMMANDS else None
    lock = None
    try:
        _check_args(args)
        if out is not None:
            check_no_escaping_links(out)
        with (
            run_lock(out, shlex.join(["negfb", *argv])) if out is not None else nullcontext()
        ) as lock:
            status = args.func(args)
        if lock is not None and lock.stale:
            print(
                f"negfb: note: {out}: took over the lock file of {lock.stale}, which had ended without removing "
                "it",
                file=sys.stderr,
            )
        return status
    except InputError as exc:
        print(f"negfb: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"negfb: {interrupted_message(args, argv)}", file=sys.stderr)
        return EXIT_INTERRUPTED["SIGINT"]
    except Terminated:
        print(f"negfb: {interrupted_message(args, argv)}", file=sys.stderr)
        return EXIT_INTERRUPTED["SIGTERM"]
    except OSError as exc:  # a write failed as the command ran (checked writable before it started)
        print(f"negfb: error: {write_failed_message(exc, args, argv)}", file=sys.stderr)
        return EXIT_WRITE_FAILED


if __name__ == "__main__":
    sys.exit(main())
