"""``negfb replay RUN``: show a recorded Franka run on meshcat and write a standalone HTML.

    negfb replay runs/franka --trial 0 --cycle 2 --html replay.html --serve 60
    negfb replay runs/franka/recordings/drake_123_00004_ab12cd34ef.npz

``RUN`` is a run folder (its ``cycles.jsonl`` names the recordings the Drake executor
wrote, ``details.recording``) or one recording (``.npz``). The meshcat server listens on
localhost only; its URL is printed.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from negfb_control.errors import InputError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``replay`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser("replay", help="replay a recorded Franka run on meshcat (localhost) and write a standalone HTML",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("run", metavar="RUN", help="a run folder (with cycles.jsonl) or a recording .npz")
    p.add_argument("--trial", type=int, default=None, help="which trial of the run (default: the first recorded)")
    p.add_argument("--cycle", type=int, default=None, help="which cycle of the trial (default: its last recorded)")
    p.add_argument("--html", metavar="FILE", default=None,
                   help="where to write the HTML replay (default: beside RUN, replay_trial<T>_cycle<C>.html)")
    p.add_argument("--port", type=int, default=0, help="meshcat port on localhost (default 0: a free one)")
    p.add_argument("--serve", type=float, default=0.0, metavar="SECONDS",
                   help="keep the meshcat server up this long after drawing (default 0; -1: until interrupted)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Replay the run or recording ``args.run`` names (see the module); return the exit status."""
    from sims.replay import find_recordings, load_recording, replay

    path = Path(args.run)
    if path.is_file():
        if path.suffix != ".npz":
            raise InputError(path, None, "a recording is an .npz file written by the drake executor")
        try:
            rec = load_recording(path)
        except (ValueError, KeyError, OSError) as exc:
            raise InputError(path, None, f"not a recording ({exc})") from None
        failed = []
        html = Path(args.html) if args.html else path.with_suffix(".html")
        label = path.name
    elif path.is_dir():
        try:
            entries = find_recordings(path)
        except FileNotFoundError as exc:
            raise InputError(path, None, str(exc)) from None
        if not entries:
            raise InputError(path, None, "no recordings in this run (run with --executor drake and a recording folder)")
        trial = args.trial if args.trial is not None else int(entries[0][0].get("trial", 0))
        mine = [(r, p) for r, p in entries if int(r.get("trial", 0)) == trial]
        if not mine:
            raise InputError("--trial", None, f"trial {trial} has no recordings in {path}")
        if args.cycle is None:
            chosen = mine[-1]
        else:
            match = [(r, p) for r, p in mine if int(r.get("cycle", -1)) == args.cycle]
            if not match:
                cycles = sorted({int(r.get("cycle", -1)) for r, _ in mine})
                raise InputError("--cycle", None, f"trial {trial} has recordings for cycles {cycles}, not {args.cycle}")
            chosen = match[0]
        rec = load_recording(chosen[1])
        failed = [load_recording(p) for r, p in mine if p != chosen[1] and not r.get("success", False)]
        cycle = int(chosen[0].get("cycle", 0))
        html = Path(args.html) if args.html else path / f"replay_trial{trial}_cycle{cycle}.html"
        label = f"trial {trial}, cycle {cycle}"
    else:
        raise InputError(path, None, "no such run folder or recording")
    from sims.replay import make_meshcat

    mc = make_meshcat(args.port)
    result = replay(rec, html, failed=failed, meshcat=mc)
    where = rec.outcome.get("where", {})
    extra = f" ({where.get('body')} on {where.get('obstacle')} at t = {where.get('t', 0):.2f} s)" if rec.status == "collision" else ""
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
