"""Trials of the feedback loop, recorded so that a run can be resumed (README, "File formats").

A run of ``trials`` independent trials, each ``cycles`` feedback cycles long:

- a trial draws ``n_demos`` demonstrations from the pool (balanced by label where labels
  exist; the learner never sees them), fits the policy, and at every cycle c = 0..C
  generates one plan from the current policy and executes it; a failure updates the
  policy, a success keeps it. So ``success_rate[c]`` is the rate at which the policy after
  c cycles succeeds, and ``solved_by[c]`` the fraction of trials solved at least once by c.
- every random draw comes from ``numpy.random.default_rng([seed, trial, ...])``, so a trial
  is a pure function of the seed and its index: it can run in any order, in parallel, or
  resume from its last saved state and reach the same result.

Output folder (``out``):

- ``config.json``: the settings, and the run's identity: ``scene_sha256`` and
  ``demos_sha256``, content hashes of the scene (``None`` when the caller gave none) and
  of the demonstration pool the trials drew from (:mod:`negfb_control.identity`: of the
  data as loaded, not of the file's bytes), beside every option that changes results
  (method, ``n_demos``, cycles, trials, seed, task, generator and its ``sample`` settings,
  executor, judge, policy). Where trials run (``n_jobs``, ``scheduler``) changes nothing
  and is not recorded. ``code_version`` records the code that wrote it
  (:data:`CODE_VERSION_FIELD`);
- ``state/trial_NNNNN.npz``: the trial so far, rewritten atomically after every cycle (the
  truth): the policy after its last completed cycle; the path generated at every cycle,
  ``cycle_K`` (n_steps, n_dims) with its phases ``cycle_K_phase`` (n_steps,), absent for a
  cycle whose generator gave no path (:data:`PATH_KEY`, read with :func:`load_trial`); and
  in its header the trial's records, its number and ``run_sha256`` (:func:`run_sha256`,
  the hash of ``config.json``'s contents). The paths live in the state file, not a file of
  their own, so that the one atomic write keeps them in step with the records: a kill
  leaves both at the same cycle, and a resumed trial continues both. Only the latest
  policy is kept, because resuming needs no other and the others are implied by what is
  kept: the policy after cycle c is the trial's fit (:func:`trial_draw`) with the failed
  paths of cycles 0..c-1 added in order (those whose outcome teaches,
  :data:`negfb_control.feedback.TEACHING_OUTCOMES`; a person's named range, under
  ``--judge human``, is the one thing not kept), so every state stays a few KB for PoE
  rather than growing with the cycles;
- ``cycles.jsonl``: one JSON line per completed cycle (appended after the state);
- ``results.json``: ``success_rate`` and ``solved_by`` indexed by cycle, and the settings
  (no timings, so the same seed gives the same file), and ``timings.json`` with the medians;
- ``success.png`` and ``trial.png``, written by ``negfb feedback`` from the above once the
  run has finished (:func:`negfb_control.report.plot_run`).

A fresh run refuses a folder that holds any of these (or ``recordings/``), naming what it
found. ``resume`` continues the run only if ``config.json`` holds the same settings and
hashes (it names each field that differs; a folder written before runs recorded their
identity is refused as such), and only if every state file carries this run's identity
and its own trial number. The states are the truth: it rebuilds ``cycles.jsonl``,
``results.json`` and ``timings.json`` from them (a ``results.json`` that disagreed is named
in a note; a finished run whose states are missing or incomplete is refused). Every input
is checked before the first file is written: the run's size (:data:`MAX_TRIALS`,
:data:`MAX_CYCLES`, :data:`MAX_CYCLE_RECORDS`), the folder's layout (each path the run
writes a file or a folder as the run keeps it, or absent), the states, the scheduler's
address and that a scheduler answers there.
"""

from __future__ import annotations

import functools
import json
import re
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from negfb_control._version import __version__
from negfb_control.data import DemoSet, Trajectory
from negfb_control.errors import InputError
from negfb_control.extras import require
from negfb_control.feedback import run_cycle
from negfb_control.identity import demos_sha256, json_sha256, scene_sha256, short
from negfb_control.interfaces import OPTIMISE_STARTS, Executor, Generator, Learner
from negfb_control.io import (
    append_jsonl,
    atomic_write_json,
    atomic_write_text,
    output_root,
    read_json,
    to_jsonable,
)
from negfb_control.persist import LEARNERS, load_state, save_policy
from negfb_control.policies import PolicyConfig, SettingError, build_policy
from negfb_control.sampling import SampleConfig
from negfb_control.scene import Scene
from negfb_control.stats import wilson_interval

__all__ = [
    "ExperimentConfig",
    "draw_demos",
    "trial_draw",
    "run_trial",
    "run_experiment",
    "summarise",
    "format_table",
    "MakePolicy",
    "RUN_FILES",
    "IDENTITY_FIELDS",
    "run_sha256",
    "check_same_run",
    "CODE_VERSION_FIELD",
    "balance_note",
    "TrialState",
    "load_trial",
    "PATH_KEY",
    "MAX_TRIALS",
    "MAX_CYCLES",
    "MAX_CYCLE_RECORDS",
    "SCHEDULER_TIMEOUT_S",
    "check_scheduler_address",
    "check_run_size",
    "EXECUTION_KINDS",
    "execution_kind",
    "execution_note",
]

#: What a run writes into its folder; a fresh run refuses a folder holding any of them.
#: (``negfb feedback`` adds its plots, ``success.png`` and ``trial.png``, once the run has finished.)
RUN_FILES: tuple[str, ...] = (
    "config.json",
    "results.json",
    "timings.json",
    "cycles.jsonl",
    "state",
    "recordings",
    "success.png",
    "success.svg",
    "trial.png",
)
#: The name of cycle K's generated path in a trial's state file (its phases: the name + ``"_phase"``).
PATH_KEY = "cycle_{cycle}"
#: The largest run a config may ask for, checked in :class:`ExperimentConfig` before anything is
#: allocated or written. A cycle record is about 0.5 KB in ``cycles.jsonl`` and a few KB as the
#: Python dict that :func:`summarise` holds, and a cycle takes 0.05 to 1 s; so
#: :data:`MAX_CYCLE_RECORDS` (trials x (cycles + 1)) bounds a run to about 0.5 GB of log, a few GB
#: of memory and a day or more of one core, some 2,000 times the paper's 100 trials x 6 cycles.
#: :data:`MAX_TRIALS` bounds the state files of one folder; :data:`MAX_CYCLES` a state file's
#: header, which holds every cycle's record and path (the paper runs 5 cycles, 10 at most).
MAX_TRIALS = 100_000
MAX_CYCLES = 1_000
MAX_CYCLE_RECORDS = 1_000_000
#: The content hashes in ``config.json`` (absent from runs written before they were recorded).
IDENTITY_FIELDS: tuple[str, ...] = ("scene_sha256", "demos_sha256")

#: Fits a trial's learner to its demonstrations with its seed (default: :func:`build_policy` of the
#: run's method); a baseline passes ``functools.partial(negfb_control.baselines.fit_baseline, name, ...)``.
MakePolicy = Callable[[DemoSet, PolicyConfig, int], Learner]


def check_run_size(trials: int, cycles: int) -> None:
    """Refuse a run larger than :data:`MAX_TRIALS`, :data:`MAX_CYCLES` or :data:`MAX_CYCLE_RECORDS`.

    Raises a ``SettingError`` naming ``trials`` or ``cycles`` (the command line names the
    option); :class:`ExperimentConfig` calls it, and the commands call it before loading
    anything.
    """
    if trials > MAX_TRIALS:
        raise SettingError(
            "trials",
            f"trials must be at most {MAX_TRIALS:,} (experiment.MAX_TRIALS), got {trials:,}",
        )
    if cycles > MAX_CYCLES:
        raise SettingError(
            "cycles",
            f"cycles must be at most {MAX_CYCLES:,} (experiment.MAX_CYCLES), got {cycles:,}",
        )
    if trials * (cycles + 1) > MAX_CYCLE_RECORDS:
        raise SettingError(
            "trials",
            f"trials x (cycles + 1) = {trials:,} x {cycles + 1:,} = {trials * (cycles + 1):,} "
            f"cycle records, over the {MAX_CYCLE_RECORDS:,} a run may hold "
            "(experiment.MAX_CYCLE_RECORDS); use fewer trials or cycles",
        )


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings of one run; ``task`` and ``generator``/``executor``/``judge`` are names for the record.

    ``sample`` holds the ``sample`` generator's settings, part of the run's identity; it is
    None for every other generator (the ``optimise`` generator draws its initial guess with
    its own, fixed settings) and then left out of ``config.json``. ``starts`` is the
    ``optimise`` generator's number of starts per plan (default
    :data:`negfb_control.interfaces.OPTIMISE_STARTS`), None for every other generator. ``scene_sha256`` and
    ``demos_sha256`` identify the inputs (:meth:`identified` fills them in;
    ``run_experiment`` does so itself).

    ``method`` is one of the policies' :data:`negfb_control.policies.METHODS` or a baseline
    of :data:`negfb_control.baselines.BASELINES` (a positive-only model of another package).
    ``trials``, ``cycles`` and trials x (cycles + 1) are bounded by :data:`MAX_TRIALS`,
    :data:`MAX_CYCLES` and :data:`MAX_CYCLE_RECORDS` (a ``SettingError`` naming the field).
    """

    method: str = "poe"
    n_demos: int = 2
    cycles: int = 5
    trials: int = 100
    seed: int = 0
    task: str = ""
    generator: str = "sample"
    executor: str = "check"
    judge: str = "auto"
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    sample: SampleConfig | None = None
    starts: int | None = None
    scene_sha256: str | None = None
    demos_sha256: str | None = None

    def __post_init__(self) -> None:
        if self.method not in LEARNERS:
            raise ValueError(f"method must be one of {', '.join(LEARNERS)}, got {self.method!r}")
        for name in ("n_demos", "trials", "cycles"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise SettingError(name, f"{name} must be a whole number, got {value!r}")
        for name in ("n_demos", "trials"):
            if getattr(self, name) < 1:
                raise SettingError(name, f"{name} must be at least 1")
        if self.cycles < 0:
            raise SettingError("cycles", "cycles must be non-negative")
        # run sizes bounded here, before a state name, a progress bar or a record is allocated
        check_run_size(self.trials, self.cycles)
        if self.generator == "sample" and self.sample is None:
            object.__setattr__(self, "sample", SampleConfig())
        elif self.generator != "sample" and self.sample is not None:
            raise ValueError(
                f"sample settings belong to the sample generator, not to {self.generator!r}"
            )
        if self.generator == "optimise" and self.starts is None:
            object.__setattr__(self, "starts", OPTIMISE_STARTS)
        elif self.generator != "optimise" and self.starts is not None:
            raise ValueError(f"starts belong to the optimise generator, not to {self.generator!r}")
        if self.starts is not None and (not isinstance(self.starts, int) or self.starts < 1):
            raise SettingError(
                "starts", f"starts must be a whole number, at least 1, got {self.starts!r}"
            )

    def to_json(self) -> dict[str, Any]:
        """The settings as a JSON-ready dict (the policy's settings nested), for ``config.json``."""
        settings = asdict(self)
        for name in ("sample", "starts"):
            if settings[name] is None:
                del settings[name]
        return settings

    def identified(self, pool: DemoSet, scene: Scene | None = None) -> ExperimentConfig:
        """These settings with the content hashes of ``pool`` and ``scene`` (if given) filled in.

        Parameters
        ----------
        pool
            The demonstrations the trials draw from.
        scene
            The task's scene; ``None`` keeps ``scene_sha256`` as it is.

        Returns
        -------
        ExperimentConfig
            A copy; raises ``ValueError`` if a hash already set is not that of the input given.
        """
        hashes = {"demos_sha256": demos_sha256(pool)}
        if scene is not None:
            hashes["scene_sha256"] = scene_sha256(scene)
        for name, value in hashes.items():
            if getattr(self, name) not in (None, value):
                raise ValueError(
                    f"{name} is {getattr(self, name)}, not that of the input given ({value})"
                )
        return replace(self, **hashes)


def _saved_form(config: ExperimentConfig) -> dict[str, Any]:
    """The settings as ``config.json`` holds them once read back."""
    return json.loads(json.dumps(to_jsonable(config.to_json())))


def run_sha256(config: ExperimentConfig) -> str:
    """The run's identity: SHA-256 of ``config.json``'s contents (canonical JSON), kept in every state."""
    return json_sha256(_saved_form(config))


def _flat(settings: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in settings.items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


_THESE = {"scene_sha256": "this scene is", "demos_sha256": "these demonstrations are"}
#: ``config.json``'s record of the code that wrote the run (``negfb_control.__version__``): not a
#: setting and not part of the run's identity, but a resume by another version is refused.
#: Runs written before it was recorded have none, and are resumed as before.
CODE_VERSION_FIELD = "code_version"


def check_same_run(
    saved: Any, config: ExperimentConfig, where: str | Path, kept: str = "the run being resumed"
) -> None:
    """Refuse (``InputError`` on ``where``) settings ``saved`` by a run unless they are ``config``'s.

    Parameters
    ----------
    saved
        What the run recorded (``config.json``, or ``results.json``'s ``config``).
    config
        This run's settings, identified (:meth:`ExperimentConfig.identified`).
    where
        The file ``saved`` was read from, for the message.
    kept
        What the folder holds, for the message.

    Raises
    ------
    InputError
        Naming every field that differs with both values, or saying that ``saved`` predates
        run identities (it has no ``scene_sha256``/``demos_sha256``), or naming the version
        of the code that wrote it (:data:`CODE_VERSION_FIELD`) if it is not this one.
    """
    recorded = None
    if isinstance(saved, dict):
        saved = dict(saved)
        recorded = saved.pop(CODE_VERSION_FIELD, None)
    if not isinstance(saved, dict) or any(name not in saved for name in IDENTITY_FIELDS):
        raise InputError(
            where,
            None,
            f"{kept} predates run identities (no {' or '.join(IDENTITY_FIELDS)}), so "
            "these inputs cannot be checked against it; start a new run in another --out",
        )
    old, new = _flat(saved), _flat(_saved_form(config))
    differ = []
    for name in sorted(set(old) | set(new)):
        # compared as JSON text, so that a type counts too: 2.0 is not 2, true is not 1
        if json.dumps(old.get(name, "absent")) == json.dumps(new.get(name, "absent")):
            continue
        if name in _THESE:
            differ.append(
                f"{name} differs: the run used {short(old.get(name))}, {_THESE[name]} {short(new.get(name))}"
            )
        else:
            differ.append(
                f"{name} differs: the run used {json.dumps(old.get(name, 'absent'))}, "
                f"these settings give {json.dumps(new.get(name, 'absent'))}"
            )
    if differ:
        raise InputError(where, None, f"the settings differ from {kept}: " + "; ".join(differ))
    if recorded is not None and recorded != __version__:
        raise InputError(
            where,
            CODE_VERSION_FIELD,
            f"{kept} was written by negfb_control {json.dumps(recorded)}, this "
            f"is {__version__}: its trials would mix two versions of the code; continue it with "
            f"{json.dumps(recorded)}, or start a new run in another --out",
        )


def draw_demos(pool: DemoSet, n_demos: int, rng: np.random.Generator) -> DemoSet:
    """``n_demos`` demonstrations without replacement, as balanced across labels as possible."""
    if n_demos > len(pool):
        raise InputError(
            pool.source,
            None,
            f"holds {len(pool)} demonstrations, fewer than the {n_demos} asked for",
        )
    labels = pool.labels
    if all(lab is None for lab in labels):
        return pool.subset(rng.choice(len(pool), n_demos, replace=False))
    groups: dict[str, list[int]] = {}
    for i, lab in enumerate(labels):
        groups.setdefault(str(lab), []).append(i)
    order = [sorted(groups)[j] for j in rng.permutation(len(groups))]
    remaining = {g: list(rng.permutation(groups[g])) for g in order}
    picked: list[int] = []
    while len(picked) < n_demos:
        for g in order:
            if remaining[g] and len(picked) < n_demos:
                picked.append(int(remaining[g].pop()))
    return pool.subset(sorted(picked))


def balance_note(pool: DemoSet, n_demos: int) -> str | None:
    """Why a draw of ``n_demos`` from ``pool`` cannot be balanced across labels, or None if it can.

    :func:`draw_demos` takes the labels in turn; that is balanced when every label can give
    its share. Not so when the pool has no labels (the draw is uniform), only one label, or
    a label with fewer demonstrations than its share. Drawing the whole pool is never a
    subsample, so it is always None then.
    """
    if n_demos >= len(pool):
        return None
    labels = [str(lab) for lab in pool.labels if lab is not None]
    if len(labels) < len(pool):
        return (
            f"{pool.source}: not every demonstration has a label, so each trial draws {n_demos} of its "
            f"{len(pool)} at random, not balanced across behaviours"
        )
    counts = {lab: labels.count(lab) for lab in sorted(set(labels))}
    if len(counts) == 1:
        return (
            f"{pool.source}: every demonstration has the label {next(iter(counts))!r}, so each trial draws "
            f"{n_demos} of its {len(pool)} from that one behaviour"
        )
    share = n_demos // len(counts)
    short_of = [f"{lab} ({n})" for lab, n in counts.items() if n < share]
    if short_of:
        return (
            f"{pool.source}: each of its {len(counts)} labels would give {share} of the {n_demos} demonstrations "
            f"per trial, but {', '.join(short_of)} hold fewer; the others make up the rest"
        )
    return None


def trial_draw(config: ExperimentConfig, pool: DemoSet, trial: int) -> tuple[DemoSet, int]:
    """A trial's demonstrations and the seed its policy is fitted with: a function of (seed, trial)."""
    rng = np.random.default_rng([config.seed, trial])
    demos = draw_demos(pool, config.n_demos, rng)
    return demos, int(rng.integers(2**31 - 1))


@dataclass(frozen=True)
class TrialState:
    """What a trial's state file holds: its latest policy, its records and every cycle's path.

    ``paths[c]`` is the path generated at cycle c (``None`` if the generator gave none);
    ``records[c]`` the line of ``cycles.jsonl`` for that cycle.
    """

    policy: Learner
    records: list[dict[str, Any]]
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


def _state_path(out: Path, trial: int) -> Path:
    return out / "state" / f"trial_{trial:05d}.npz"


def _load_state(path: Path, trial: int, run_id: str) -> TrialState:
    """A trial's saved state, refused unless it carries this run's identity and trial."""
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
    records = extra.get("records", [])
    if not isinstance(records, list):
        raise InputError(
            path, "records", f"must be a list of the trial's cycles, got {type(records).__name__}"
        )
    for cycle, record in enumerate(
        records
    ):  # what summarise reads from each, so that a bad one stops us here
        ok = (
            isinstance(record, dict)
            and record.get("cycle") == cycle
            and record.get("trial") == trial
            and isinstance(record.get("success"), bool)
            and isinstance(record.get("outcome"), str)
            and isinstance(record.get("timings"), dict)
            and isinstance(record.get("feedback"), dict)
            and "policy_bytes" in record
        )
        if not ok:
            raise InputError(
                path, f"records[{cycle}]", f"is not the record of cycle {cycle} of trial {trial}"
            )
    return TrialState(policy, list(records), _paths_from(arrays, len(records), path))


def load_trial(out: str | Path, config: ExperimentConfig, trial: int) -> TrialState:
    """Read trial ``trial`` of the run in ``out`` (refused unless it is of the run ``config`` identifies).

    Parameters
    ----------
    out
        The run folder.
    config
        The run's settings with its hashes (:meth:`ExperimentConfig.identified`).
    trial
        The trial's index.

    Returns
    -------
    TrialState
        Its latest policy, its records and every completed cycle's path.
    """
    return _load_state(_state_path(Path(out), trial), trial, run_sha256(config))


def _build_method(method: str, demos: DemoSet, config: PolicyConfig, seed: int) -> Learner:
    return build_policy(method, demos, config, seed)


def run_trial(
    trial: int,
    config: ExperimentConfig,
    pool: DemoSet,
    make_generator: Callable[[], Generator],
    make_executor: Callable[[], Executor],
    out: Path | None = None,
    progress: Callable[[int], None] | None = None,
    make_policy: MakePolicy | None = None,
) -> list[dict[str, Any]]:
    """Run (or resume) one trial; returns its records (one per cycle, cycle 0 first).

    Its writes are confined to ``out`` here, in the process that runs it: a worker process
    reused from an earlier run, or on another machine, does not carry the caller's
    :func:`negfb_control.io.output_root`.
    """
    with output_root(out):
        return _run_trial(
            trial, config, pool, make_generator, make_executor, out, progress, make_policy
        )


def _run_trial(
    trial: int,
    config: ExperimentConfig,
    pool: DemoSet,
    make_generator: Callable[[], Generator],
    make_executor: Callable[[], Executor],
    out: Path | None,
    progress: Callable[[int], None] | None,
    make_policy: MakePolicy | None,
) -> list[dict[str, Any]]:
    records: list[dict[str, Any]] = []
    paths: list[Trajectory | None] = []
    state = None if out is None else _state_path(out, trial)
    run_id = run_sha256(config)
    policy = None
    if state is not None and state.exists():
        saved = _load_state(state, trial, run_id)
        policy, records, paths = saved.policy, saved.records, saved.paths
    if policy is None:
        demos, fit_seed = trial_draw(config, pool, trial)
        fit = make_policy or functools.partial(_build_method, config.method)
        policy = fit(demos, config.policy, fit_seed)
    generator, executor = make_generator(), make_executor()
    for cycle in range(len(records), config.cycles + 1):
        rng = np.random.default_rng([config.seed, trial, cycle, 1])
        record, plan, _ = run_cycle(
            policy, generator, executor, rng, cycle, learn=cycle < config.cycles
        )
        line = dict(record.to_json(), trial=trial)
        records.append(line)
        paths.append(plan.trajectory)
        if out is not None:  # the policy, the records and the paths in one atomic write
            save_policy(
                policy,
                state,
                {"trial": trial, "run_sha256": run_id, "records": records},
                _path_arrays(paths),
            )
            append_jsonl(out / "cycles.jsonl", line)
        if progress is not None:
            progress(1)
    return records


#: How a simulating executor (Drake in process, the robot process, or the arm through
#: libfranka) dealt with a plan, by its record's ``details["drake"]``: the name each is
#: counted under in ``execution`` (a plan run on the arm counts as simulated).
EXECUTION_KINDS: dict[str, str] = {
    "simulated": "simulated",
    "hil": "simulated",
    "franka": "simulated",
    "skipped": "precheck",
    "refused": "limits",
    "not run": "no_plan",
}


def execution_kind(record: dict[str, Any]) -> str | None:
    """How a cycle's plan was executed, from its record.

    ``simulated``, stopped by the ``precheck``, refused for the arm's ``limits``, or
    ``no_plan`` (the generator or IK gave none); ``None`` for an executor that does not
    simulate (the point robots' and the Franka's FCL check).
    """
    if record.get("outcome") == "generator_failed":
        return "no_plan"
    drake = (record.get("details") or {}).get("drake")
    return EXECUTION_KINDS.get(drake) if isinstance(drake, str) else None


def summarise(config: ExperimentConfig, per_trial: list[list[dict[str, Any]]]) -> dict[str, Any]:
    """Summarise a run: success per cycle, its interval, outcomes, and the generator's word.

    success_rate[c] with its 95 % Wilson interval, solved_by[c], outcome counts per cycle,
    and ``plans``: the generator's status over all cycles (``ok``, or IPOPT's word for a
    solve that did not converge, or an error), so a table can say how many solves failed.
    With a simulating executor, ``execution[c]`` counts cycle c's plans by
    :func:`execution_kind` (``simulated``, ``precheck``, ``limits``, ``no_plan``).
    """
    n_cycles = config.cycles + 1
    success = np.array([[r["success"] for r in recs] for recs in per_trial], dtype=bool)
    statuses: list[dict[str, int]] = [{} for _ in range(n_cycles)]
    plans: dict[str, int] = {}  # the generator's word on every plan: "ok", or why there is none
    for recs in per_trial:
        for r in recs:
            statuses[r["cycle"]][r["outcome"]] = statuses[r["cycle"]].get(r["outcome"], 0) + 1
            status = str(r.get("generator", {}).get("status", "ok"))
            plans[status] = plans.get(status, 0) + 1
    solved = np.logical_or.accumulate(success, axis=1)
    n = len(per_trial)
    kinds = [[execution_kind(r) for r in recs] for recs in per_trial]
    execution = None
    if any(k is not None and k != "no_plan" for ks in kinds for k in ks):
        execution = [
            {name: 0 for name in ("simulated", "precheck", "limits", "no_plan")}
            for _ in range(n_cycles)
        ]
        for recs, ks in zip(per_trial, kinds, strict=True):
            for r, k in zip(recs, ks, strict=True):
                if k is not None:
                    execution[r["cycle"]][k] += 1
    extra = {"execution": execution} if execution is not None else {}
    return {
        "config": dict(config.to_json(), **{CODE_VERSION_FIELD: __version__}),
        "n_trials": n,
        **extra,
        "success_rate": success.mean(axis=0).round(6).tolist(),
        "success_interval": [
            [round(v, 6) for v in wilson_interval(int(k), n)] for k in success.sum(axis=0)
        ],
        "solved_by": solved.mean(axis=0).round(6).tolist(),
        "outcomes": statuses,
        "plans": dict(sorted(plans.items())),
        "policy_bytes_final": int(np.median([recs[-1]["policy_bytes"] for recs in per_trial])),
    }


def _timings(per_trial: list[list[dict[str, Any]]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in ("generate", "execute", "feedback"):
        values = [r["timings"][key] for recs in per_trial for r in recs]
        out[f"{key}_median_s"] = float(np.median(values)) if values else None
    fb = [
        r["feedback"]["seconds"] for recs in per_trial for r in recs if r["feedback"].get("seconds")
    ]
    out["feedback_step_median_s"] = float(np.median(fb)) if fb else None
    return out


def run_experiment(
    config: ExperimentConfig,
    pool: DemoSet,
    make_generator: Callable[[], Generator],
    make_executor: Callable[[], Executor],
    out: Path | None = None,
    resume: bool = False,
    n_jobs: int = 1,
    progress: Callable[[int], None] | None = None,
    scheduler: str | None = None,
    make_policy: MakePolicy | None = None,
    scene: Scene | None = None,
    notes: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run every trial and write the results.

    Trials run in this process (``n_jobs`` = 1), in joblib worker processes on the local host
    (``n_jobs`` > 1, or -1 for one per CPU; never more than there are trials to run; each
    worker ends itself when this process dies, even by ``kill -9``: :data:`_WATCH_PARENT`), or on a Dask
    distributed cluster when ``scheduler`` is its address (``tcp://host:8786``,
    :func:`check_scheduler_address`); the workers must see ``out`` (a shared file system).
    Every trial is seeded by its index, so all three give the same results. Every file it
    writes is confined to ``out`` (:func:`negfb_control.io.output_root`), and none is
    written before every input has been checked (the run's size, the folder's layout, the
    states to resume, the pool's size, the scheduler).

    On ``resume`` the trial states are the truth: ``cycles.jsonl``, ``results.json`` and
    ``timings.json`` are rebuilt from them (a finished run's states must all be there and
    complete), and a ``results.json`` that disagreed is named in one note.

    Parameters
    ----------
    config
        The run's settings; with the hashes of ``pool`` and ``scene`` (:meth:`ExperimentConfig.identified`)
        its identity for ``resume``.
    pool
        The demonstrations each trial draws ``config.n_demos`` from.
    make_generator, make_executor
        Factories (picklable, for worker processes) of the trial's generator and executor.
    out
        The run folder (``None``: nothing is written).
    resume
        Continue the run in ``out`` (refused if its settings or inputs differ).
    n_jobs, scheduler
        Where trials run (see above).
    progress
        Called with the number of cycles completed.
    make_policy
        Fits a trial's learner (default: ``build_policy`` of ``config.method``).
    scene
        The task's scene, hashed into the run's identity (``None``: ``config.scene_sha256`` as given).
    notes
        Called with each one-line note (a rewritten ``results.json``); default: a line on stderr.

    Returns
    -------
    dict
        What ``results.json`` holds (:func:`summarise`).
    """
    with output_root(out):
        return _run_experiment(
            config.identified(pool, scene),
            pool,
            make_generator,
            make_executor,
            out,
            resume,
            n_jobs,
            progress,
            scheduler,
            make_policy,
            notes,
        )


def _n_workers(n_jobs: int, trials: int) -> int:
    if n_jobs == -1:
        from negfb_control.threads import available_cpus

        n_jobs = available_cpus()
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be at least 1, or -1 for one per CPU; got {n_jobs}")
    return min(n_jobs, trials)


def _stderr_note(message: str) -> None:
    print(f"note: {message}", file=sys.stderr)


def _run_experiment(
    config: ExperimentConfig,
    pool: DemoSet,
    make_generator: Callable[[], Generator],
    make_executor: Callable[[], Executor],
    out: Path | None,
    resume: bool,
    n_jobs: int,
    progress: Callable[[int], None] | None,
    scheduler: str | None,
    make_policy: MakePolicy | None,
    notes: Callable[[str], None] | None,
) -> dict[str, Any]:
    # every check first: nothing is written until all of them pass
    if config.n_demos > len(pool):
        raise InputError(
            pool.source,
            None,
            f"holds {len(pool)} demonstrations, fewer than the {config.n_demos} "
            "each trial draws (n_demos)",
        )
    n_workers = _n_workers(n_jobs, config.trials)
    if scheduler is not None:
        scheduler = check_scheduler_address(scheduler)
    done: dict[int, list[dict[str, Any]]] = {}  # each resumed trial's records, from its state
    if out is not None:
        out = Path(out)
        if resume:
            _check_layout(out)
            done = _check_resume(out, config)
        else:
            _check_fresh(out)
            _check_layout(out)
    client = _dask_client(scheduler) if scheduler is not None else None
    per_trial = dict(done)
    try:
        if out is not None:
            _start_folder(out, config, done if resume else None)
        todo = [i for i in range(config.trials) if len(done.get(i, ())) < config.cycles + 1]
        if progress is not None and len(todo) < config.trials:
            progress(sum(len(recs) for i, recs in done.items() if i not in todo))
        if client is None and min(n_workers, len(todo)) <= 1:
            for i in todo:
                per_trial[i] = run_trial(
                    i, config, pool, make_generator, make_executor, out, progress, make_policy
                )
        elif todo:
            per_trial.update(
                zip(
                    todo,
                    _run_parallel(
                        config,
                        todo,
                        pool,
                        make_generator,
                        make_executor,
                        out,
                        min(n_workers, len(todo)),
                        progress,
                        client is not None,
                        make_policy,
                    ),
                    strict=True,
                )
            )
    finally:
        if client is not None:
            client.close()
    ordered = [per_trial[i] for i in range(config.trials)]
    results = summarise(config, ordered)
    if out is not None:
        if resume:
            note = _rebuilt_note(out / "results.json", results)
            if note is not None:
                (notes or _stderr_note)(note)
        atomic_write_json(out / "results.json", results)
        atomic_write_json(out / "timings.json", _timings(ordered))
    return results


def _rebuilt_note(path: Path, results: dict[str, Any]) -> str | None:
    """What to say when the ``results.json`` found on resuming is not the one rebuilt from the states."""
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
    differ = sorted(k for k in set(old) | set(new) if old.get(k, "absent") != new.get(k, "absent"))
    shown = ", ".join(differ[:4]) + (f" and {len(differ) - 4} more" if len(differ) > 4 else "")
    return f"{path}: {shown} disagreed with the trial states; rewritten from them"


#: The paths of :data:`RUN_FILES` that are folders; every other one is a file.
_RUN_FOLDERS = ("state", "recordings")


def _is_tmp(path: Path) -> bool:
    """A temporary file of an atomic write (``.NAME.XXXX.tmp``), left behind if a kill interrupted it."""
    return path.name.startswith(".") and path.name.endswith(".tmp")


def _check_layout(out: Path) -> None:
    """Refuse a folder where a path the run writes is of another kind than the run's.

    Each file must be a regular file or absent, ``state/`` and ``recordings/`` folders or
    absent, and each trial state and leftover temporary file a file. Checked before anything is written or truncated, so that a run never stops half-way (a
    ``state`` file that no trial can be saved under, a ``results.json`` folder that the
    finished run cannot be written to) and a refused folder is left as it was.
    """
    if (out.exists() or out.is_symlink()) and not out.is_dir():
        raise InputError(out, None, "is a file, not a run folder")
    if not out.is_dir():
        return
    for name in RUN_FILES:
        path = out / name
        if name in _RUN_FOLDERS:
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
    state = out / "state"
    entries = list(out.iterdir()) + (list(state.iterdir()) if state.is_dir() else [])
    for path in entries:
        if (_is_tmp(path) or path.parent == state) and path.exists() and not path.is_file():
            raise InputError(
                path,
                None,
                "is a folder, where the run keeps a file (a trial's state or a "
                "temporary one); move it away or choose another --out",
            )


def _check_fresh(out: Path) -> None:
    """Refuse a folder that holds anything of a run (:data:`RUN_FILES`), naming what is there."""
    found = [
        name + ("/" if (out / name).is_dir() else "")
        for name in RUN_FILES
        if (out / name).exists() or (out / name).is_symlink()
    ]
    if "config.json" in found:
        raise InputError(
            out,
            None,
            f"already holds a run ({', '.join(found)}); use --resume to continue it or "
            "choose another --out",
        )
    if found:
        raise InputError(
            out,
            None,
            f"holds parts of a run ({', '.join(found)}) but no config.json, so they can "
            "be neither resumed nor replaced; choose another --out or remove them",
        )


def _trial_of(name: str, trials: int) -> int | None:
    """The trial whose state file is called ``name`` (``trial_NNNNN.npz``), or None if no trial of the run's."""
    digits = name.removeprefix("trial_").removesuffix(".npz")
    if not (digits.isascii() and digits.isdigit()) or len(digits) > len(str(MAX_TRIALS)) + 1:
        return None
    trial = int(digits)
    return trial if trial < trials and name == f"trial_{trial:05d}.npz" else None


def _check_resume(out: Path, config: ExperimentConfig) -> dict[int, list[dict[str, Any]]]:
    """Check the run in ``out`` is this one and its states are its own; returns each state's records.

    The states are the truth that ``cycles.jsonl`` and ``results.json`` are rebuilt from. A
    folder holding ``results.json`` says the run finished, so every trial's state must be
    there, complete: otherwise the results cannot be rebuilt, and the run is refused.
    """
    saved = out / "config.json"
    if not saved.is_file():
        raise InputError(out, None, "nothing to resume: no config.json in this folder")
    check_same_run(read_json(saved, "the run's settings"), config, saved)
    run_id = run_sha256(config)
    n_cycles = config.cycles + 1
    records: dict[int, list[dict[str, Any]]] = {}
    if (out / "state").is_dir():
        for path in sorted((out / "state").iterdir()):
            if _is_tmp(path):
                continue  # a write a kill interrupted: removed when the run starts
            trial = _trial_of(path.name, config.trials)
            if trial is None:
                raise InputError(
                    path,
                    None,
                    f"is not the state of a trial of this run (trial_00000.npz to "
                    f"{_state_path(out, config.trials - 1).name})",
                )
            records[trial] = _load_state(path, trial, run_id).records
            if len(records[trial]) > n_cycles:
                raise InputError(
                    path,
                    "records",
                    f"holds {len(records[trial])} cycles, more than the run's "
                    f"{n_cycles} (cycles 0 to {config.cycles})",
                )
    if (out / "results.json").exists():
        for trial in range(config.trials):
            if len(records.get(trial, ())) < n_cycles:
                what = (
                    "is missing"
                    if trial not in records
                    else f"holds {len(records[trial])} of the run's {n_cycles} cycles"
                )
                raise InputError(
                    _state_path(out, trial),
                    None,
                    f"{what}, but results.json says the run finished: "
                    "its results cannot be rebuilt from the trial states; remove results.json to run "
                    "the missing cycles",
                )
    return records


def _start_folder(
    out: Path, config: ExperimentConfig, records: dict[int, list[dict[str, Any]]] | None
) -> None:
    """Write a fresh run's ``config.json`` (``records`` None), or a resumed run's ``cycles.jsonl``.

    The log is rebuilt from the states' ``records``: exactly their records, nothing lost or doubled.

    Also remove the temporary files that a kill left behind mid-write (checked to be files).
    """
    if records is None:
        stale = [p for name in RUN_FILES for p in out.glob(f".{name}.*.tmp")]
    else:
        stale = list(out.glob(".*.tmp")) + list((out / "state").glob(".*.tmp"))
    for path in stale:
        path.unlink(missing_ok=True)
    if records is None:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(
            out / "config.json", dict(config.to_json(), **{CODE_VERSION_FIELD: __version__})
        )
    else:
        log = [json.dumps(r, sort_keys=True) for trial in sorted(records) for r in records[trial]]
        atomic_write_text(out / "cycles.jsonl", "".join(line + "\n" for line in log))


#: Seconds to reach a Dask scheduler and hear it answer, before ``--scheduler`` is refused.
SCHEDULER_TIMEOUT_S = 10.0
_HOST_NAME = re.compile(
    r"[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?)*\.?"
)


def _shown(text: str) -> str:
    return repr(text if len(text) <= 80 else text[:77] + "...")


def check_scheduler_address(address: str) -> str:
    """A Dask scheduler's address as ``tcp://host:port``, from ``tcp://host:port`` or ``host:port``.

    The host is a name, an IPv4 address or a bracketed IPv6 one (``[::1]``), the port a
    number in 1..65535; nothing else (no other protocol, path or spaces). Anything else is
    an ``InputError`` naming ``--scheduler``, before anything runs.
    """
    import ipaddress

    if not isinstance(address, str):
        raise InputError(
            "--scheduler", None, f"must be an address tcp://host:port, got {type(address).__name__}"
        )
    bad = f"{_shown(address)} is not a Dask scheduler address: give tcp://host:port or host:port"
    rest = address.removeprefix("tcp://")
    if "://" in rest:
        raise InputError(
            "--scheduler",
            None,
            f"{_shown(address)}: only tcp:// scheduler addresses are supported "
            "(tcp://host:port or host:port)",
        )
    host, colon, port = rest.rpartition(":")
    if not colon or not host or not (port.isascii() and port.isdigit()) or len(port) > 5:
        raise InputError("--scheduler", None, bad)
    if not 1 <= int(port) <= 65535:
        raise InputError(
            "--scheduler", None, f"{_shown(address)}: the port must be in 1..65535, got {int(port)}"
        )
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            raise InputError("--scheduler", None, bad) from None
    elif len(host) > 253 or not _HOST_NAME.fullmatch(host):
        raise InputError("--scheduler", None, bad)
    return f"tcp://{host}:{int(port)}"


def _unreachable(address: str, why: str) -> InputError:
    return InputError("--scheduler", None, f"cannot reach the Dask scheduler at {address} ({why})")


def _probe_scheduler(address: str, timeout: float) -> None:
    """Refuse unless a Dask scheduler answers at ``address`` within ``timeout`` seconds.

    ``distributed.Client``'s own timeout covers the connection, not the handshake: a server
    that accepts the connection and never answers (an HTTP server, say) hangs it for good.
    So first a plain TCP connection (a refused or unknown address fails at once), then
    Dask's ``identity`` call under a hard deadline, in a thread of its own (so that it also
    works where the caller's thread runs an event loop).
    """
    import asyncio
    import socket
    import threading

    from distributed.comm import connect

    host, port = address.removeprefix("tcp://").rsplit(":", 1)
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise _unreachable(address, exc.strerror or type(exc).__name__) from None

    async def identity() -> Any:
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    answer: dict[str, Any] = {}

    def ask() -> None:
        try:
            answer["reply"] = asyncio.run(asyncio.wait_for(identity(), timeout))
        except BaseException as exc:  # noqa: BLE001 - every failure becomes one line below
            answer["error"] = exc

    thread = threading.Thread(target=ask, name="negfb-scheduler-probe", daemon=True)
    thread.start()
    thread.join(timeout + 5.0)
    if thread.is_alive() or isinstance(answer.get("error"), TimeoutError):
        raise _unreachable(address, f"nothing answered as a Dask scheduler within {timeout:g} s")
    if "error" in answer:
        exc = answer["error"]
        raise _unreachable(
            address, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"[:200]
        )
    reply = answer.get("reply")
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise _unreachable(address, "what answered is not a Dask scheduler")


def _dask_client(scheduler: str, timeout: float | None = None) -> Any:
    """A client of the Dask scheduler at ``scheduler`` (joblib's dask backend uses it), within ``timeout``.

    ``timeout`` None: :data:`SCHEDULER_TIMEOUT_S`.
    """
    require("cluster", "--scheduler")
    from distributed import Client

    timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout
    _probe_scheduler(scheduler, timeout)
    try:
        return Client(scheduler, timeout=timeout)
    except Exception as exc:  # noqa: BLE001 - a failure to connect, whatever distributed raises, is one line
        raise _unreachable(
            scheduler, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"[:200]
        ) from None


#: Seconds between a worker's looks at its parent (:data:`_WATCH_PARENT`).
WATCH_PARENT_S = 0.2
#: What each local worker process runs first (loky's initializer): end the worker once the
#: process that started it (``{parent}``) has died. A loky worker outlives its parent when that
#: is killed with SIGKILL (no clean-up runs), holding a core and the pipes its resource
#: tracker waits on. Once the parent dies the worker is handed to another process (init or a
#: subreaper), so ``os.getppid()`` changes: checked at once (the parent may have died while the
#: worker started) and then every :data:`WATCH_PARENT_S` s by a daemon thread. It is code for
#: the built-in ``exec``, not a function of this package, so that the worker runs it before it
#: imports numpy and this package (20 s on a loaded machine), not after. Not
#: ``prctl(PR_SET_PDEATHSIG)``: that fires when the *thread* that started the worker ends, and
#: loky starts workers from whichever thread submits or resizes (its manager thread, a
#: caller's short-lived thread), so it would kill live workers of a live run.
_WATCH_PARENT = """
import os, threading, time
if os.getppid() != {parent}:
    os._exit(1)
def watch():
    while True:
        time.sleep({every})
        if os.getppid() != {parent}:
            os._exit(1)
threading.Thread(target=watch, name="negfb-parent-watch", daemon=True).start()
"""


def _worker_initializer() -> dict[str, Any]:
    """The loky options that make each local worker die with this process (:data:`_WATCH_PARENT`)."""
    import os

    return {
        "initializer": exec,
        "initargs": (_WATCH_PARENT.format(parent=os.getpid(), every=WATCH_PARENT_S), {}),
    }


def _run_parallel(
    config: ExperimentConfig,
    trials: list[int],
    pool: DemoSet,
    make_generator: Callable[[], Generator],
    make_executor: Callable[[], Executor],
    out: Path | None,
    n_workers: int,
    progress: Callable[[int], None] | None,
    on_dask: bool,
    make_policy: MakePolicy | None,
) -> list[list[dict[str, Any]]]:
    import contextlib

    from joblib import Parallel, delayed, parallel_config
    from joblib._parallel_backends import LokyBackend
    from joblib.parallel import get_active_backend

    context: contextlib.AbstractContextManager = contextlib.nullcontext()
    backend_args: dict[str, Any] = {}
    if on_dask:
        context = parallel_config(backend="dask")
        n_workers = -1  # the cluster's workers
    elif isinstance(
        get_active_backend()[0], LokyBackend
    ):  # joblib's default: local worker processes
        backend_args = _worker_initializer()
    jobs = (
        delayed(run_trial)(i, config, pool, make_generator, make_executor, out, None, make_policy)
        for i in trials
    )
    per_trial = []
    with context:
        for recs in Parallel(n_jobs=n_workers, return_as="generator", **backend_args)(jobs):
            per_trial.append(recs)
            if progress is not None:
                progress(len(recs))
    return per_trial


def format_table(results: dict[str, Any]) -> str:
    """A markdown table of success rate (with its 95 % Wilson interval) and solved-by per cycle."""
    rate, solved = results["success_rate"], results["solved_by"]
    head = "| cycle | " + " | ".join(str(c) for c in range(len(rate))) + " |"
    sep = "|---|" + "---|" * len(rate)
    row1 = "| success rate | " + " | ".join(f"{100 * r:.0f} %" for r in rate) + " |"
    rows = [head, sep, row1]
    if "success_interval" in results:
        rows.append(
            f"| 95 % interval ({results['n_trials']} trials) | "
            + " | ".join(
                f"{100 * lo:.0f} to {100 * hi:.0f}" for lo, hi in results["success_interval"]
            )
            + " |"
        )
    rows.append("| solved by then | " + " | ".join(f"{100 * s:.0f} %" for s in solved) + " |")
    for key, label in (
        ("simulated", "plans simulated"),
        ("precheck", "stopped by the pre-check"),
        ("limits", "refused for the arm's limits"),
        ("no_plan", "no plan"),
    ):
        if results.get("execution"):
            rows.append(
                f"| {label} | " + " | ".join(str(c[key]) for c in results["execution"]) + " |"
            )
    return "\n".join(rows)


def execution_note(results: dict[str, Any]) -> str | None:
    """One line when a simulating executor simulated none of the run's plans, saying why; else None."""
    execution = results.get("execution")
    if not execution or any(c["simulated"] for c in execution):
        return None
    labels = {
        "precheck": "stopped by the FCL pre-check",
        "limits": "refused for the arm's limits",
        "no_plan": "without a plan",
    }
    counts = {k: sum(c[k] for c in execution) for k in labels}
    why = ", ".join(f"{n} {labels[k]}" for k, n in counts.items() if n)
    return f"no plan of this run was simulated ({why})"
