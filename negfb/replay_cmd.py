"""``negfb replay RUN``: show a recorded Franka run on meshcat and write a standalone HTML.

    negfb replay runs/franka --trial 0 --cycle 2 --html replay.html --serve 60
    negfb replay runs/franka/recordings/drake_123_00004_ab12cd34ef.npz

``RUN`` is a run folder (its ``cycles.jsonl`` names the recordings the Drake executor
wrote, ``details.recording``) or one recording (``.npz``). A half-written last line of
``cycles.jsonl`` (a run killed mid-write) is skipped with a warning naming it; any other
malformed line is refused. The meshcat server listens on localhost only; its URL is
printed. ``--port`` is 1..65535, or 0 for any free port, and ``--serve`` -1 or 0 to
86400 s, both checked before Drake starts. Every recording read is checked
(:func:`sims.replay.load_recording`): one that is not a whole, finite, bounded recording is
refused naming the file and the array. The HTML's title and key name the task, trial,
cycle, method, executor and outcome, and whether the plan was simulated.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from negfb.help import DefaultsHelpFormatter
from negfb_control.errors import InputError
from negfb_control.extras import require

if TYPE_CHECKING:
    from sims.replay import Recording

__all__ = ["register", "run", "check_serve", "MAX_SERVE"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``replay`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser(
        "replay",
        help="replay a recorded Franka run on meshcat (localhost) and write a standalone HTML",
        description="Show a recorded Franka run on meshcat (served on localhost) and write a "
        "standalone HTML replay. RUN is a run folder, whose cycles.jsonl names the "
        "recordings the Drake executor wrote, or one recording (.npz).",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument(
        "run", metavar="RUN", help="a run folder (with cycles.jsonl) or a recording .npz"
    )
    p.add_argument(
        "--trial",
        type=int,
        default=None,
        help="which trial of the run (default: the first recorded)",
    )
    p.add_argument(
        "--cycle",
        type=int,
        default=None,
        help="which cycle of the trial (default: its last recorded)",
    )
    p.add_argument(
        "--html",
        metavar="FILE",
        default=None,
        help="where to write the HTML replay (default: beside RUN, replay_trial<T>_cycle<C>.html for a "
        "run folder, RECORDING.html for a recording; an existing one is replaced only with --force)",
    )
    p.add_argument(
        "--port",
        type=int,
        default=0,
        help="meshcat port on localhost, 1..65535 (default 0: a free one)",
    )
    p.add_argument(
        "--serve",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="keep the meshcat server up this long after drawing, at most 86400 "
        "(default 0; -1: until interrupted)",
    )
    p.add_argument(
        "--force", action="store_true", help="replace an existing --html file (or the default one)"
    )
    p.set_defaults(func=run)


#: Longest ``--serve`` (s): a day.
MAX_SERVE = 86400.0


def _load(path: Path) -> Recording:
    from sims.replay import load_recording

    try:
        return load_recording(path)
    except InputError:
        raise
    except ValueError as exc:
        raise InputError(
            path, None, f"not a recording ({str(exc).removeprefix(f'{path}: ')})"
        ) from None


def _run_config(run: Path) -> dict:
    """The run's ``config.json`` for the replay's title, or ``{}`` if it is missing or not a JSON object."""
    import json

    from negfb_control.runs.folder import RunFolder

    try:
        with open(RunFolder(run).config_file, "rb") as f:
            obj = json.loads(f.read(1 << 20).decode())
    except (OSError, ValueError, RecursionError):
        return {}
    return obj if isinstance(obj, dict) else {}


def check_serve(seconds: float) -> None:
    """Refuse a ``--serve`` that is not -1, nor a finite number of seconds in [0, :data:`MAX_SERVE`]."""
    import math

    if not (seconds == -1 or (math.isfinite(seconds) and 0 <= seconds <= MAX_SERVE)):
        raise InputError(
            "--serve",
            None,
            f"must be -1 (until interrupted) or 0 to {MAX_SERVE:g} s, got {seconds}",
        )


def run(args: argparse.Namespace) -> int:
    """Replay the run or recording ``args.run`` names (see the module); return the exit status."""
    from negfb.checks import check_port

    check_port(args.port)
    check_serve(args.serve)
    require("sim", "negfb replay")
    from negfb_control.runs.folder import RunFolder
    from sims.replay import find_recordings, replay

    path = Path(args.run)
    if path.is_file():
        if path.suffix != ".npz":
            raise InputError(
                path, None, "a recording is an .npz file written by the drake executor"
            )
        rec = _load(path)
        chosen_path = path
        failed = []
        html = Path(args.html) if args.html else path.with_suffix(".html")
        label = path.name
        record, run_config = None, None
    elif path.is_dir():
        try:
            entries = find_recordings(
                path, warn=lambda message: print(f"negfb: warning: {message}", file=sys.stderr)
            )
        except FileNotFoundError as exc:
            raise InputError(path, None, str(exc)) from None
        except ValueError as exc:
            log = RunFolder(path).cycles_file
            raise InputError(log, None, str(exc).removeprefix(f"{log}: ")) from None
        if not entries:
            raise InputError(
                path,
                None,
                "no recordings in this run (run with --executor drake and a recording folder)",
            )
        trial = args.trial if args.trial is not None else entries[0][0].trial
        mine = [(r, p) for r, p in entries if r.trial == trial]
        if not mine:
            raise InputError("--trial", None, f"trial {trial} has no recordings in {path}")
        if args.cycle is None:
            chosen = mine[-1]
        else:
            match = [(r, p) for r, p in mine if r.cycle == args.cycle]
            if not match:
                cycles = sorted({r.cycle for r, _ in mine})
                raise InputError(
                    "--cycle",
                    None,
                    f"trial {trial} has recordings for cycles {cycles}, not {args.cycle}",
                )
            chosen = match[0]
        rec = _load(chosen[1])
        chosen_path = chosen[1]
        failed = [_load(p) for r, p in mine if p != chosen[1] and not r.success]
        cycle = chosen[0].cycle
        html = Path(args.html) if args.html else path / f"replay_trial{trial}_cycle{cycle}.html"
        label = f"trial {trial}, cycle {cycle}"
        record, run_config = chosen[0], _run_config(path)
    else:
        raise InputError(path, None, "no such run folder or recording")
    if (
        not args.html
    ):  # the default file beside RUN: an earlier replay there is replaced only with --force
        from negfb.checks import check_output_file

        check_output_file(html, "--html", {"RUN": path}, args.force, beside_run=True)
    from negfb_control.scene import load_scene
    from sims.replay import make_meshcat

    if not rec.scene:
        raise InputError(chosen_path, "meta.scene", "names no scene file")
    scene = load_scene(
        rec.scene
    )  # before Drake starts: a missing or bad scene is an InputError naming it
    mc = make_meshcat(args.port)
    result = replay(
        rec,
        html,
        failed=failed,
        meshcat=mc,
        scene=scene,
        record=record,
        run_config=run_config,
        label=label,
    )
    where = rec.outcome.get("where", {})
    extra = ""
    if rec.status == "collision":  # where.t is a finite number or absent (check_recording)
        extra = (
            f" ({where.get('body')} on {where.get('obstacle')} at t = {where.get('t', 0):.2f} s)"
        )
    print(f"{label}: {rec.status}{extra}; {len(failed)} failed path(s) drawn")
    print(f"meshcat: {result.url}")
    print(f"html: {result.html}")
    if args.serve:
        try:
            if args.serve < 0:
                while True:
                    time.sleep(1.0)
            time.sleep(args.serve)
        except KeyboardInterrupt:
            pass
    return 0
