"""``negfb export RUN --out DIR``: every generated path of a run as CSV, with an index.

    negfb export runs/simple --out runs/simple-paths

A run keeps each cycle's path in its trial's state file (``state/trial_NNNNN.npz``,
``extra/cycle_K``; README, "File formats"), where only Python can read it. This writes
``DIR/trial_NNNNN_cycle_K.csv`` (header ``t,x,y`` or ``t,x,y,z``, ``t`` the phase in
[0, 1]: the demonstrations' columns but ``demo``, so that a file can be read back as a
failure by ``negfb plan --failures``) for every cycle whose generator gave a path, and
``DIR/index.csv`` with one row per completed cycle: ``trial, cycle, status, teaches,
where, file`` (``where`` a short summary of where it failed; ``file`` empty for a cycle
without a path).

The run is read as ``--resume`` reads it: ``config.json`` (:func:`negfb_control.io.read_json`)
gives the run's settings and identity, and each state is loaded with
:meth:`negfb_control.runs.folder.RunFolder.load_trial`, refused unless it carries that identity and
its own trial. The records come from the states, the truth that ``cycles.jsonl`` is
rebuilt from on ``--resume`` (after a kill the log may lack the last cycle). Every file is
written atomically, inside ``DIR``, and only after every state has been read.
"""

from __future__ import annotations

import argparse
import csv
import io
import re
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from negfb.help import DefaultsHelpFormatter
from negfb_control.data import AXES, Trajectory
from negfb_control.errors import InputError

if TYPE_CHECKING:
    from negfb_control.feedback import CycleRecord

__all__ = ["register", "RunData", "load_run", "where_summary", "path_csv", "teaches", "EXPORT_FILE"]

#: What an export names each cycle's path (and what ``--force`` may replace or remove).
EXPORT_FILE = "trial_{trial:05d}_cycle_{cycle}.csv"
_EXPORT_PATTERN = re.compile(r"trial_\d{5}_cycle_\d+\.csv")
_INDEX = "index.csv"


@dataclass(frozen=True)
class RunData:
    """A run folder as read back: its settings, and the state of every trial that has one.

    ``states`` maps a trial's index to its :class:`negfb_control.runs.folder.TrialState`;
    ``missing`` lists the trials without a state file yet (a run interrupted before them).
    """

    folder: Path
    config: Any
    states: dict[int, Any]
    missing: list[int]


def _config_from(saved: dict[str, Any], where: Path) -> Any:
    """The :class:`negfb_control.runs.config.ExperimentConfig` that ``config.json`` records.

    Refused (``InputError`` on ``where``) unless it is one this program writes: the settings
    rebuilt from it must hash to what the file holds, which is the run's identity that
    every state carries.
    """
    from negfb_control.identity import json_sha256
    from negfb_control.policies import PolicyConfig
    from negfb_control.runs.config import CODE_VERSION_FIELD, ExperimentConfig, run_sha256
    from negfb_control.sampling import SampleConfig

    saved = {
        k: v for k, v in saved.items() if k != CODE_VERSION_FIELD
    }  # the code's record, not a setting
    known = {f.name for f in fields(ExperimentConfig)}
    unknown = sorted(set(saved) - known)
    if unknown:
        raise InputError(
            where, unknown[0], "is not a setting of a run: not a config.json this program wrote"
        )
    try:
        settings = dict(saved)
        if not isinstance(settings.get("policy"), dict):
            raise TypeError("policy must be an object of policy settings")
        settings["policy"] = PolicyConfig(**settings["policy"])
        if "sample" in settings:
            if not isinstance(settings["sample"], dict):
                raise TypeError("sample must be an object of sampler settings")
            settings["sample"] = SampleConfig(**settings["sample"])
        # written only when true (ExperimentConfig.to_json): absent is the paper's protocol
        settings.setdefault("keep_success", False)
        config = ExperimentConfig(**settings)
        same = run_sha256(config) == json_sha256(saved)
    except (TypeError, ValueError, KeyError) as exc:
        raise InputError(where, None, f"not the settings of a run ({exc})") from None
    if not same:
        raise InputError(
            where,
            None,
            "its settings do not read back as written (edited by hand?): not a run's config.json",
        )
    return config


def load_run(folder: str | Path, trials: list[int] | None = None) -> RunData:
    """Read a run folder: its settings from ``config.json`` and its trials' states.

    Parameters
    ----------
    folder
        The run folder (``negfb feedback --out``).
    trials
        The trials to read (default: every trial of the run that has a state file). A trial
        asked for that the run does not have, or has no state of yet, is an ``InputError``.

    Returns
    -------
    RunData
        The settings and the states read.
    """
    from negfb_control.io import read_json
    from negfb_control.runs.folder import RunFolder

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, None, "no such run folder")
    run = RunFolder(folder)
    saved = run.config_file
    if not saved.is_file():
        raise InputError(
            folder,
            None,
            "not a run folder: it holds no config.json (written by negfb feedback --out)",
        )
    config = _config_from(read_json(saved, "the run's settings"), saved)
    exists = [t for t in range(config.trials) if run.state_file(t).is_file()]
    if trials is None:
        wanted, missing = exists, [t for t in range(config.trials) if t not in exists]
        if not wanted:
            raise InputError(
                folder, None, "holds no trial states yet (state/trial_NNNNN.npz): nothing was run"
            )
    else:
        for t in trials:
            if not 0 <= t < config.trials:
                raise InputError(
                    "--trial",
                    None,
                    f"the run in {folder} has trials 0 to {config.trials - 1}, not {t}",
                )
            if t not in exists:
                raise InputError(
                    "--trial",
                    None,
                    f"trial {t} of the run in {folder} has no state yet "
                    "(the run stopped before it)",
                )
        wanted, missing = list(trials), []
    states = {t: run.load_trial(config, t) for t in wanted}
    return RunData(folder, config, states, missing)


def teaches(record: CycleRecord, source: str | Path) -> bool:
    """Whether the cycle ``record`` (a line of ``cycles.jsonl``) failed in a way a policy learns from.

    :attr:`negfb_control.interfaces.Outcome.teaches` of its outcome and ``where``.
    """
    from negfb_control.interfaces import Outcome

    try:
        return Outcome(record.status, record.where).teaches
    except ValueError as exc:
        raise InputError(source, f"records[{record.cycle}]", str(exc)) from None


def _number(value: Any) -> str:
    return (
        f"{value:.4g}"
        if isinstance(value, int | float) and not isinstance(value, bool)
        else str(value)
    )


def where_summary(status: str, where: dict[str, Any]) -> str:
    """Where and how a cycle failed, in a few words ("disk (robot) at sample 34, t = 0.343").

    Empty for a success. A collision names the obstacle, the body that touched it, the
    sample and its phase (or time); a missed goal the distance; a failed execution its
    reason; a plan the generator could not make the solver's status.
    """
    if not isinstance(where, dict) or status == "success":
        return ""
    if status == "collision":
        text = str(where.get("obstacle", "an obstacle"))
        if where.get("body") is not None:
            text += f" ({where['body']})"
        if where.get("sample") is not None:
            text += f" at sample {where['sample']}"
        if where.get("t") is not None:
            text += f", t = {_number(where['t'])}"
        return text
    if status == "missed_goal":
        return f"by {_number(where.get('distance'))}" if "distance" in where else ""
    if status == "execution_failed":
        return str(where.get("kind") or where.get("reason") or "")
    if status == "generator_failed":
        return str(where.get("status", ""))
    return ""


def path_csv(traj: Trajectory, times: Any = None, time_column: str = "t") -> str:
    """The CSV text of a path: header ``t,x,y(,z)``, one row per sample.

    ``times`` (n_steps,) replaces the phases (seconds, say, under ``time_column``). Numbers
    are written with ``repr``, so they read back exactly.
    """
    stamps = traj.t if times is None else times
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([time_column, *AXES[: traj.n_dims]])
    for k in range(traj.n_steps):
        writer.writerow([repr(float(stamps[k])), *(repr(float(v)) for v in traj.x[k])])
    return out.getvalue()


def _check_out(out: Path, run: Path, force: bool) -> None:
    """Refuse ``--out`` where an export does not belong (see :func:`register`'s help)."""
    from negfb.checks import check_output_folder

    check_output_folder(out, "--out")
    top, target = run.resolve(), out.resolve()
    if target == top:
        raise InputError(
            "--out", None, f"{out} is the run folder itself; export into a folder of its own"
        )
    if top in target.parents and not force:
        raise InputError(
            "--out",
            None,
            f"{out} is inside the run folder {run}; choose a folder outside it, or pass --force",
        )
    if out.is_dir() and not force:
        held = sorted(p.name for p in out.iterdir())
        if held:
            shown = ", ".join(held[:3]) + (", ..." if len(held) > 3 else "")
            raise InputError(
                "--out",
                None,
                f"{out} already holds files ({shown}); choose an empty or new folder, "
                "or pass --force to write over an earlier export there",
            )


def _cmd(args: argparse.Namespace) -> int:
    from negfb_control.io import atomic_write_text, confined
    from negfb_control.runs.folder import RunFolder

    run, out = Path(args.run), Path(args.out)
    data = load_run(run)
    _check_out(out, run, args.force)
    files: dict[str, str] = {}
    index = io.StringIO()
    writer = csv.writer(index, lineterminator="\n")
    writer.writerow(["trial", "cycle", "status", "teaches", "where", "file"])
    n_cycles = 0
    for trial, state in data.states.items():
        source = RunFolder(run).state_file(trial)
        for cycle, (record, path) in enumerate(zip(state.records, state.paths, strict=True)):
            name = ""
            if path is not None:
                name = EXPORT_FILE.format(trial=trial, cycle=cycle)
                files[name] = path_csv(path)
            status, where = record.status, record.where
            writer.writerow(
                [
                    trial,
                    cycle,
                    status,
                    str(teaches(record, source)).lower(),
                    where_summary(status, where),
                    name,
                ]
            )
            n_cycles += 1
    for name in [
        *files,
        _INDEX,
    ]:  # a link planted there that leads out: refused before anything is written
        confined(out, out / name)
    for name, text in files.items():
        atomic_write_text(out / name, text, root=out)
    atomic_write_text(out / _INDEX, index.getvalue(), root=out)
    stale = [p for p in out.iterdir() if _EXPORT_PATTERN.fullmatch(p.name) and p.name not in files]
    for p in stale:  # an earlier export's paths (--force): the folder must agree with its index
        p.unlink()
    if data.missing:
        print(
            f"negfb: note: trials {', '.join(map(str, data.missing))} of {run} have no state yet "
            "(the run stopped before them)",
            file=sys.stderr,
        )
    print(
        f"{run}: {len(data.states)} trial(s), {n_cycles} cycle(s), {len(files)} path(s) written to {out} "
        f"(index: {out / _INDEX})"
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``export`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser(
        "export",
        help="write every generated path of a run as CSV, with an index",
        description="Write every trial's and cycle's generated path of a run (kept in its state "
        "files) as CSV, DIR/trial_NNNNN_cycle_K.csv with columns t,x,y(,z), t the "
        "phase in [0, 1], and DIR/index.csv with each cycle's trial, cycle, status, "
        "whether it teaches, where it failed, and its file. Exit status 0, or 2 with "
        "one line when RUN is not a run or DIR is refused; nothing is written then.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("run", metavar="RUN", help="a run folder written by negfb feedback --out")
    p.add_argument(
        "--out",
        metavar="DIR",
        required=True,
        help="the folder to write into: new or empty, and outside RUN (unless --force)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write into a folder that holds files or lies inside RUN; the files of an earlier export "
        "there (index.csv, trial_NNNNN_cycle_K.csv) are replaced or removed, others left",
    )
    p.set_defaults(func=_cmd)
