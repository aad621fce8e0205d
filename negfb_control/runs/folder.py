"""A run's folder: the names of its files, its trial states, its checks and its cycle log.

:class:`RunFolder` is the one place that knows the layout (README, "File formats"):

- ``config.json``: the settings and the run's identity (:mod:`negfb_control.runs.config`),
  and ``code_version``, the code that wrote it (:data:`~negfb_control.runs.config.CODE_VERSION_FIELD`);
- ``state/trial_NNNNN.npz``: the trial so far, rewritten atomically after every cycle (the
  truth): the policy after its last completed cycle; the path generated at every cycle,
  ``cycle_K`` (n_steps, n_dims) with its phases ``cycle_K_phase`` (n_steps,), absent for a
  cycle whose generator gave no path (:data:`PATH_KEY`, read with :meth:`RunFolder.load_trial`);
  and in its header the trial's records, its number and ``run_sha256``
  (:func:`~negfb_control.runs.config.run_sha256`, the hash of ``config.json``'s contents).
  The paths live in the state file, not a file of their own, so that the one atomic write
  keeps them in step with the records: a kill leaves both at the same cycle, and a resumed
  trial continues both. Only the latest policy is kept, because resuming needs no other and
  the others are implied by what is kept: the policy after cycle c is the trial's fit
  (:func:`negfb_control.runs.draw.trial_draw`) with the failed paths of cycles 0..c-1 added
  in order (those whose outcome teaches, :data:`negfb_control.feedback.TEACHING_OUTCOMES`;
  a person's named range, under ``--judge human``, is the one thing not kept), so every
  state stays a few KB for PoE rather than growing with the cycles;
- ``cycles.jsonl``: one JSON line per completed cycle (appended after the state),
  :meth:`negfb_control.feedback.CycleRecord.to_json`, read back by :meth:`RunFolder.read_cycle_log`;
- ``results.json``: ``success_rate`` and ``solved_by`` indexed by cycle, and the settings
  (no timings, so the same seed gives the same file), and ``timings.json`` with the medians;
- ``recordings/``: the simulating executors' NPZ recordings (``sims.replay``);
- ``success.png`` and ``trial.png``, written by ``negfb feedback`` once the run has finished
  (:func:`negfb_control.report.plot_run`).

A fresh run refuses a folder that holds any of these (:meth:`RunFolder.check_fresh`),
naming what it found. A resume (:meth:`RunFolder.check_resume`) continues the run only if
``config.json`` holds the same settings and hashes, and only if every state file carries
this run's identity and its own trial number. The states are the truth: ``cycles.jsonl``,
``results.json`` and ``timings.json`` are rebuilt from them. Every write is confined to the
folder (a path that resolves outside it, through a symbolic link planted inside, is
refused: :func:`negfb_control.io.confined`), and :meth:`RunFolder.check_layout` refuses,
before anything is written, a path the run writes that is of another kind than the run's.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from negfb_control._version import __version__
from negfb_control.data import Trajectory
from negfb_control.errors import InputError
from negfb_control.feedback import CycleRecord
from negfb_control.identity import json_sha256, short
from negfb_control.interfaces import Learner
from negfb_control.io import (
    append_jsonl,
    atomic_write_json,
    atomic_write_text,
    check_no_escaping_links,
    read_json,
    to_jsonable,
)
from negfb_control.persist import load_state, save_policy
from negfb_control.runs.config import (
    CODE_VERSION_FIELD,
    MAX_TRIALS,
    ExperimentConfig,
    check_same_run,
    run_sha256,
)

__all__ = [
    "RunFolder",
    "TrialState",
    "RUN_FILES",
    "RUN_FOLDERS",
    "CONFIG_FILE",
    "RESULTS_FILE",
    "TIMINGS_FILE",
    "CYCLES_FILE",
    "STATE_FOLDER",
    "RECORDINGS_FOLDER",
    "PATH_KEY",
]

CONFIG_FILE = "config.json"
RESULTS_FILE = "results.json"
TIMINGS_FILE = "timings.json"
CYCLES_FILE = "cycles.jsonl"
STATE_FOLDER = "state"
RECORDINGS_FOLDER = "recordings"
#: What a run writes into its folder; a fresh run refuses a folder holding any of them.
#: (``negfb feedback`` adds its plots, ``success.png`` and ``trial.png``, once the run has finished.)
RUN_FILES: tuple[str, ...] = (
    CONFIG_FILE,
    RESULTS_FILE,
    TIMINGS_FILE,
    CYCLES_FILE,
    STATE_FOLDER,
    RECORDINGS_FOLDER,
    "success.png",
    "success.svg",
    "trial.png",
)
#: The paths of :data:`RUN_FILES` that are folders; every other one is a file.
RUN_FOLDERS: tuple[str, ...] = (STATE_FOLDER, RECORDINGS_FOLDER)
#: The name of cycle K's generated path in a trial's state file (its phases: the name + ``"_phase"``).
PATH_KEY = "cycle_{cycle}"


@dataclass(frozen=True)
class TrialState:
    """What a trial's state file holds: its latest policy, its records and every cycle's path.

    ``paths[c]`` is the path generated at cycle c (``None`` if the generator gave none);
    ``records[c]`` the line of ``cycles.jsonl`` for that cycle.
    """

    policy: Learner
    records: list[CycleRecord]
    paths: list[Trajectory | None]


def _path_arrays(paths: list[Trajectory | None]) -> dict[str, np.ndarray]:
    arrays = {}
    for cycle, traj in enumerate(paths):
        if traj is not None:
            arrays[PATH_KEY.format(cycle=cycle)] = traj.x
            arrays[PATH_KEY.format(cycle=cycle) + "_phase"] = traj.t
    return arrays


def _paths_from(
    arrays: dict[str, np.ndarray], n_cycles: int, path: Path
) -> list[Trajectory | None]:
    names = {PATH_KEY.format(cycle=c) for c in range(n_cycles)}
    stray = sorted(k for k in arrays if k.removesuffix("_phase") not in names)
    if stray:
        raise InputError(
            path,
            stray[0],
            f"is not a path of the trial's {n_cycles} recorded cycles: an inconsistent state",
        )
    paths: list[Trajectory | None] = []
    for c in range(n_cycles):
        key = PATH_KEY.format(cycle=c)
        if key not in arrays:
            paths.append(None)
            continue
        try:
            paths.append(Trajectory(arrays[key + "_phase"], arrays[key]))
        except (KeyError, ValueError) as exc:
            raise InputError(path, key, f"not a path with its phases ({exc})") from None
    return paths


def _is_tmp(path: Path) -> bool:
    """A temporary file of an atomic write (``.NAME.XXXX.tmp``), left behind if a kill interrupted it."""
    return path.name.startswith(".") and path.name.endswith(".tmp")


@dataclass(frozen=True)
class RunFolder:
    """A run's folder (``path``): where each of its files is, and every read and write of them.

    Every write goes through here with the folder as its confinement root (passed to
    :mod:`negfb_control.io`'s writers), so that it holds in any process that writes the
    folder, a worker's included, without anything inherited from the caller.
    """

    path: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))

    @property
    def config_file(self) -> Path:
        """``config.json``: the settings and the run's identity."""
        return self.path / CONFIG_FILE

    @property
    def results_file(self) -> Path:
        """``results.json``: the summary, written once every trial has finished."""
        return self.path / RESULTS_FILE

    @property
    def timings_file(self) -> Path:
        """``timings.json``: the medians of the cycles' timings."""
        return self.path / TIMINGS_FILE

    @property
    def cycles_file(self) -> Path:
        """``cycles.jsonl``: one record per completed cycle."""
        return self.path / CYCLES_FILE

    @property
    def state_folder(self) -> Path:
        """``state/``: one file per trial, the truth a resume continues from."""
        return self.path / STATE_FOLDER

    @property
    def recordings_folder(self) -> Path:
        """``recordings/``: the simulating executors' NPZ recordings."""
        return self.path / RECORDINGS_FOLDER

    def state_file(self, trial: int) -> Path:
        """Trial ``trial``'s state, ``state/trial_NNNNN.npz``."""
        return self.state_folder / f"trial_{trial:05d}.npz"

    def trial_of(self, name: str, trials: int) -> int | None:
        """The trial whose state file is called ``name``, or None if no trial of a run of ``trials``."""
        digits = name.removeprefix("trial_").removesuffix(".npz")
        if not (digits.isascii() and digits.isdigit()) or len(digits) > len(str(MAX_TRIALS)) + 1:
            return None
        trial = int(digits)
        return trial if trial < trials and name == self.state_file(trial).name else None

    # --- checks, before anything is written ---------------------------------------------

    def check_layout(self) -> None:
        """Refuse a folder where a path the run writes is of another kind than the run's.

        First any symbolic link inside the folder that leads out of it
        (:func:`negfb_control.io.check_no_escaping_links`). Then each file must be a regular
        file or absent, ``state/`` and ``recordings/`` folders or absent, and each trial
        state and leftover temporary file a file. Checked before anything is written or
        truncated, so that a run never stops half-way (a ``state`` file that no trial can be
        saved under, a ``results.json`` folder that the finished run cannot be written to)
        and a refused folder is left as it was.
        """
        out = self.path
        if (out.exists() or out.is_symlink()) and not out.is_dir():
            raise InputError(out, None, "is a file, not a run folder")
        if not out.is_dir():
            return
        check_no_escaping_links(out)
        for name in RUN_FILES:
            path = out / name
            if name in RUN_FOLDERS:
                if path.is_symlink() and not path.exists():
                    raise InputError(
                        path,
                        None,
                        "is a link to nothing, where the run keeps a folder; remove it "
                        "or choose another --out",
                    )
                if path.exists() and not path.is_dir():
                    raise InputError(
                        path,
                        None,
                        "is a file, where the run keeps a folder; move it away or choose another --out",
                    )
            elif path.exists() and not path.is_file():
                raise InputError(
                    path,
                    None,
                    f"is {'a folder' if path.is_dir() else 'not a regular file'}, where the "
                    "run writes a file; move it away or choose another --out",
                )
        state = self.state_folder
        entries = list(out.iterdir()) + (list(state.iterdir()) if state.is_dir() else [])
        for path in entries:
            if (_is_tmp(path) or path.parent == state) and path.exists() and not path.is_file():
                raise InputError(
                    path,
                    None,
                    "is a folder, where the run keeps a file (a trial's state or a "
                    "temporary one); move it away or choose another --out",
                )

    def found(self) -> list[str]:
        """The paths of :data:`RUN_FILES` the folder holds (a folder's with ``/``)."""
        out = self.path
        return [
            name + ("/" if (out / name).is_dir() else "")
            for name in RUN_FILES
            if (out / name).exists() or (out / name).is_symlink()
        ]

    def check_fresh(self) -> None:
        """Refuse a folder that holds anything of a run (:data:`RUN_FILES`), naming what is there."""
        found = self.found()
        if CONFIG_FILE in found:
            raise InputError(
                self.path,
                None,
                f"already holds a run ({', '.join(found)}); use --resume to continue it or "
                "choose another --out",
            )
        if found:
            raise InputError(
                self.path,
                None,
                f"holds parts of a run ({', '.join(found)}) but no config.json, so they can "
                "be neither resumed nor replaced; choose another --out or remove them",
            )

    def check_resume(self, config: ExperimentConfig) -> dict[int, list[CycleRecord]]:
        """Check the run here is this one and its states are its own; returns each state's records.

        The states are the truth that ``cycles.jsonl`` and ``results.json`` are rebuilt
        from. A folder holding ``results.json`` says the run finished, so every trial's
        state must be there, complete: otherwise the results cannot be rebuilt, and the run
        is refused.
        """
        saved = self.config_file
        if not saved.is_file():
            raise InputError(self.path, None, "nothing to resume: no config.json in this folder")
        check_same_run(read_json(saved, "the run's settings"), config, saved)
        run_id = run_sha256(config)
        n_cycles = config.cycles + 1
        records: dict[int, list[CycleRecord]] = {}
        if self.state_folder.is_dir():
            for path in sorted(self.state_folder.iterdir()):
                if _is_tmp(path):
                    continue  # a write a kill interrupted: removed when the run starts
                trial = self.trial_of(path.name, config.trials)
                if trial is None:
                    raise InputError(
                        path,
                        None,
                        f"is not the state of a trial of this run (trial_00000.npz to "
                        f"{self.state_file(config.trials - 1).name})",
                    )
                records[trial] = self._load_state(trial, run_id).records
                if len(records[trial]) > n_cycles:
                    raise InputError(
                        path,
                        "records",
                        f"holds {len(records[trial])} cycles, more than the run's "
                        f"{n_cycles} (cycles 0 to {config.cycles})",
                    )
        if self.results_file.exists():
            for trial in range(config.trials):
                if len(records.get(trial, ())) < n_cycles:
                    what = (
                        "is missing"
                        if trial not in records
                        else f"holds {len(records[trial])} of the run's {n_cycles} cycles"
                    )
                    raise InputError(
                        self.state_file(trial),
                        None,
                        f"{what}, but results.json says the run finished: "
                        "its results cannot be rebuilt from the trial states; remove results.json to run "
                        "the missing cycles",
                    )
        return records

    # --- writes, each confined to the folder --------------------------------------------

    def start(self, config: ExperimentConfig, records: dict[int, list[CycleRecord]] | None) -> None:
        """Write a fresh run's ``config.json`` (``records`` None), or a resumed run's ``cycles.jsonl``.

        The log is rebuilt from the states' ``records``: exactly their records, nothing lost
        or doubled. Also remove the temporary files that a kill left behind mid-write
        (checked to be files by :meth:`check_layout`).
        """
        out = self.path
        if records is None:
            stale = [p for name in RUN_FILES for p in out.glob(f".{name}.*.tmp")]
        else:
            stale = list(out.glob(".*.tmp")) + list(self.state_folder.glob(".*.tmp"))
        for path in stale:
            path.unlink(missing_ok=True)
        if records is None:
            out.mkdir(parents=True, exist_ok=True)
            atomic_write_json(
                self.config_file,
                dict(config.to_json(), **{CODE_VERSION_FIELD: __version__}),
                root=out,
            )
        else:
            log = [
                json.dumps(to_jsonable(r.to_json()), sort_keys=True)
                for trial in sorted(records)
                for r in records[trial]
            ]
            atomic_write_text(self.cycles_file, "".join(line + "\n" for line in log), root=out)

    def save_trial(
        self,
        trial: int,
        run_id: str,
        policy: Learner,
        records: list[CycleRecord],
        paths: list[Trajectory | None],
    ) -> None:
        """Rewrite trial ``trial``'s state: the policy, the records and the paths in one atomic write."""
        save_policy(
            policy,
            self.state_file(trial),
            {"trial": trial, "run_sha256": run_id, "records": [r.to_json() for r in records]},
            _path_arrays(paths),
            root=self.path,
        )

    def append_cycle(self, record: CycleRecord) -> None:
        """Append one completed cycle's record to ``cycles.jsonl`` (fsynced: it survives a kill)."""
        append_jsonl(self.cycles_file, record.to_json(), root=self.path)

    def write_results(self, results: dict[str, Any], timings: dict[str, Any]) -> None:
        """Write ``results.json`` and ``timings.json`` once every trial has finished."""
        atomic_write_json(self.results_file, results, root=self.path)
        atomic_write_json(self.timings_file, timings, root=self.path)

    # --- reads ----------------------------------------------------------------------------

    def rebuilt_note(self, results: dict[str, Any]) -> str | None:
        """What to say when the ``results.json`` found on resuming is not ``results``, rebuilt from the states."""
        path = self.results_file
        if not path.exists():
            return None
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError, RecursionError):
            return f"{path}: not readable JSON; rewritten from the trial states"
        new = json.loads(json.dumps(to_jsonable(results)))
        if old == new:
            return None
        if not isinstance(old, dict):
            return f"{path}: held a {type(old).__name__}, not the run's results; rewritten from the trial states"
        differ = sorted(
            k for k in set(old) | set(new) if old.get(k, "absent") != new.get(k, "absent")
        )
        shown = ", ".join(differ[:4]) + (f" and {len(differ) - 4} more" if len(differ) > 4 else "")
        return f"{path}: {shown} disagreed with the trial states; rewritten from them"

    def load_trial(self, config: ExperimentConfig, trial: int) -> TrialState:
        """Read trial ``trial`` (refused unless it is of the run ``config`` identifies).

        Parameters
        ----------
        config
            The run's settings with its hashes (:meth:`ExperimentConfig.identified`).
        trial
            The trial's index.

        Returns
        -------
        TrialState
            Its latest policy, its records and every completed cycle's path.
        """
        return self._load_state(trial, run_sha256(config))

    def read_trial(self, trial: int) -> TrialState:
        """Read trial ``trial`` of the run this folder holds, checked against its own ``config.json``.

        For tools that study a finished run (its paths, its policy's factors) without the
        inputs that made it; a state of another run, or a folder without ``config.json``,
        is refused naming the file.
        """
        saved = read_json(self.config_file, "the run's settings")
        saved.pop(CODE_VERSION_FIELD, None)
        return self._load_state(trial, json_sha256(saved))

    def has_state(self, trial: int) -> bool:
        """Whether trial ``trial`` has a state file (it has run at least one cycle)."""
        return self.state_file(trial).exists()

    def _load_state(self, trial: int, run_id: str) -> TrialState:
        """A trial's saved state, refused unless it carries this run's identity and trial."""
        path = self.state_file(trial)
        policy, extra, arrays = load_state(path)
        if extra.get("run_sha256") is None:
            raise InputError(
                path,
                "run_sha256",
                "missing: this state predates run identities or is not of a run; "
                "start a new run in another --out",
            )
        if extra["run_sha256"] != run_id:
            raise InputError(
                path,
                "run_sha256",
                f"is {short(extra['run_sha256'])}, but this run's is {short(run_id)}: "
                "the state belongs to another run",
            )
        if extra.get("trial") != trial:
            raise InputError(
                path,
                "trial",
                f"is {extra.get('trial')!r}: the state of another trial, not of trial {trial}",
            )
        lines = extra.get("records", [])
        if not isinstance(lines, list):
            raise InputError(
                path, "records", f"must be a list of the trial's cycles, got {type(lines).__name__}"
            )
        records = []
        for cycle, line in enumerate(lines):
            try:
                record = CycleRecord.from_json(line)
            except ValueError as exc:
                raise InputError(
                    path,
                    f"records[{cycle}]",
                    f"is not the record of cycle {cycle} of trial {trial} ({exc})",
                ) from None
            if record.cycle != cycle or record.trial != trial:
                raise InputError(
                    path,
                    f"records[{cycle}]",
                    f"is not the record of cycle {cycle} of trial {trial}",
                )
            records.append(record)
        return TrialState(policy, records, _paths_from(arrays, len(records), path))

    def read_cycle_log(self, warn: Callable[[str], None] | None = None) -> list[CycleRecord]:
        """The records of ``cycles.jsonl``, tolerating the half-written last line a kill leaves.

        :meth:`append_cycle` writes one line per completed cycle and fsyncs it, so a run
        killed mid-write can end in a partial line. That line is skipped, with ``warn`` told
        which (default: a ``RuntimeWarning``): the records before it are whole, and the
        cycle it was writing is still in the trial's state, which a resume rebuilds the log
        from. Any other line that is not a cycle record is corruption, not a kill: refused.

        Raises
        ------
        FileNotFoundError
            If the folder holds no ``cycles.jsonl``.
        ValueError
            Naming the line and what is wrong with it, for a malformed line other than the last.
        """
        log = self.cycles_file
        if not log.is_file():
            raise FileNotFoundError(f"{self.path}: no {CYCLES_FILE} (not a run folder)")
        raw = log.read_bytes()
        lines = raw.split(b"\n")
        records = []
        for k, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                value = json.loads(line.decode("utf-8"))
            except (ValueError, UnicodeDecodeError, RecursionError) as exc:
                if isinstance(exc, RecursionError):
                    exc = ValueError("JSON nested too deep")
                last = all(not rest.strip() for rest in lines[k:])
                if last and not raw.endswith(b"\n"):
                    message = (
                        f"{log}: line {k} is half-written (the run was stopped mid-write); skipped"
                    )
                    if warn is None:
                        warnings.warn(message, RuntimeWarning, stacklevel=2)
                    else:
                        warn(message)
                    continue
                raise ValueError(f"{log}: line {k} is not a cycle record ({exc})") from None
            try:
                records.append(CycleRecord.from_json(value))
            except ValueError as exc:
                raise ValueError(f"{log}: line {k} is not a cycle record ({exc})") from None
        return records
