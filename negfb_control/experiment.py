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
  and is not recorded;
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
and its own trial number; it then rewrites ``cycles.jsonl`` from the states. Every input
is checked before the first file is written.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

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

__all__ = ["ExperimentConfig", "draw_demos", "trial_draw", "run_trial", "run_experiment", "summarise",
           "format_table", "MakePolicy", "RUN_FILES", "IDENTITY_FIELDS", "run_sha256", "check_same_run",
           "balance_note", "TrialState", "load_trial", "PATH_KEY"]

#: What a run writes into its folder; a fresh run refuses a folder holding any of them.
#: (``negfb feedback`` adds its plots, ``success.png`` and ``trial.png``, once the run has finished.)
RUN_FILES: tuple[str, ...] = ("config.json", "results.json", "timings.json", "cycles.jsonl", "state", "recordings",
                              "success.png", "success.svg", "trial.png")
#: The name of cycle K's generated path in a trial's state file (its phases: the name + ``"_phase"``).
PATH_KEY = "cycle_{cycle}"
#: The content hashes in ``config.json`` (absent from runs written before they were recorded).
IDENTITY_FIELDS: tuple[str, ...] = ("scene_sha256", "demos_sha256")

#: Fits a trial's learner to its demonstrations with its seed (default: :func:`build_policy` of the
#: run's method); a baseline passes ``functools.partial(negfb_control.baselines.fit_baseline, name, ...)``.
MakePolicy = Callable[[DemoSet, PolicyConfig, int], Learner]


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
        for name in ("n_demos", "trials"):
            if getattr(self, name) < 1:
                raise SettingError(name, f"{name} must be at least 1")
        if self.cycles < 0:
            raise SettingError("cycles", "cycles must be non-negative")
        if self.generator == "sample" and self.sample is None:
            object.__setattr__(self, "sample", SampleConfig())
        elif self.generator != "sample" and self.sample is not None:
            raise ValueError(f"sample settings belong to the sample generator, not to {self.generator!r}")
        if self.generator == "optimise" and self.starts is None:
            object.__setattr__(self, "starts", OPTIMISE_STARTS)
        elif self.generator != "optimise" and self.starts is not None:
            raise ValueError(f"starts belong to the optimise generator, not to {self.generator!r}")
        if self.starts is not None and (not isinstance(self.starts, int) or self.starts < 1):
            raise SettingError("starts", f"starts must be a whole number, at least 1, got {self.starts!r}")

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
                raise ValueError(f"{name} is {getattr(self, name)}, not that of the input given ({value})")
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


def check_same_run(saved: Any, config: ExperimentConfig, where: str | Path, kept: str = "the run being resumed") -> None:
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
        run identities (it has no ``scene_sha256``/``demos_sha256``).
    """
    if not isinstance(saved, dict) or any(name not in saved for name in IDENTITY_FIELDS):
        raise InputError(where, None, f"{kept} predates run identities (no {' or '.join(IDENTITY_FIELDS)}), so "
                         "these inputs cannot be checked against it; start a new run in another --out")
    old, new = _flat(saved), _flat(_saved_form(config))
    differ = []
    for name in sorted(set(old) | set(new)):
        # compared as JSON text, so that a type counts too: 2.0 is not 2, true is not 1
        if json.dumps(old.get(name, "absent")) == json.dumps(new.get(name, "absent")):
            continue
        if name in _THESE:
            differ.append(f"{name} differs: the run used {short(old.get(name))}, {_THESE[name]} {short(new.get(name))}")
        else:
            differ.append(f"{name} differs: the run used {json.dumps(old.get(name, 'absent'))}, "
                          f"these settings give {json.dumps(new.get(name, 'absent'))}")
    if differ:
        raise InputError(where, None, f"the settings differ from {kept}: " + "; ".join(differ))


def draw_demos(pool: DemoSet, n_demos: int, rng: np.random.Generator) -> DemoSet:
    """``n_demos`` demonstrations without replacement, as balanced across labels as possible."""
    if n_demos > len(pool):
        raise InputError(pool.source, None, f"holds {len(pool)} demonstrations, fewer than the {n_demos} asked for")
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
        return (f"{pool.source}: not every demonstration has a label, so each trial draws {n_demos} of its "
                f"{len(pool)} at random, not balanced across behaviours")
    counts = {lab: labels.count(lab) for lab in sorted(set(labels))}
    if len(counts) == 1:
        return (f"{pool.source}: every demonstration has the label {next(iter(counts))!r}, so each trial draws "
                f"{n_demos} of its {len(pool)} from that one behaviour")
    share = n_demos // len(counts)
    short_of = [f"{lab} ({n})" for lab, n in counts.items() if n < share]
    if short_of:
        return (f"{pool.source}: each of its {len(counts)} labels would give {share} of the {n_demos} demonstrations "
                f"per trial, but {', '.join(short_of)} hold fewer; the others make up the rest")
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


def _paths_from(arrays: dict[str, np.ndarray], n_cycles: int, path: Path) -> list[Trajectory | None]:
    names = {PATH_KEY.format(cycle=c) for c in range(n_cycles)}
    stray = sorted(k for k in arrays if k.removesuffix("_phase") not in names)
    if stray:
        raise InputError(path, stray[0], f"is not a path of the trial's {n_cycles} recorded cycles: an inconsistent state")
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
        raise InputError(path, "run_sha256", "missing: this state predates run identities or is not of a run; "
                         "start a new run in another --out")
    if extra["run_sha256"] != run_id:
        raise InputError(path, "run_sha256", f"is {short(extra['run_sha256'])}, but this run's is {short(run_id)}: "
                         "the state belongs to another run")
    if extra.get("trial") != trial:
        raise InputError(path, "trial", f"is {extra.get('trial')!r}: the state of another trial, not of trial {trial}")
    records = extra.get("records", [])
    if not isinstance(records, list):
        raise InputError(path, "records", f"must be a list of the trial's cycles, got {type(records).__name__}")
    for cycle, record in enumerate(records):  # what summarise reads from each, so that a bad one stops us here
        ok = (isinstance(record, dict) and record.get("cycle") == cycle and record.get("trial") == trial
              and isinstance(record.get("success"), bool) and isinstance(record.get("outcome"), str)
              and isinstance(record.get("timings"), dict) and isinstance(record.get("feedback"), dict)
              and "policy_bytes" in record)
        if not ok:
            raise InputError(path, f"records[{cycle}]", f"is not the record of cycle {cycle} of trial {trial}")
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


def run_trial(trial: int, config: ExperimentConfig, pool: DemoSet,
              make_generator: Callable[[], Generator], make_executor: Callable[[], Executor],
              out: Path | None = None, progress: Callable[[int], None] | None = None,
              make_policy: MakePolicy | None = None) -> list[dict[str, Any]]:
    """Run (or resume) one trial; returns its records (one per cycle, cycle 0 first).

    Its writes are confined to ``out`` here, in the process that runs it: a worker process
    reused from an earlier run, or on another machine, does not carry the caller's
    :func:`negfb_control.io.output_root`.
    """
    with output_root(out):
        return _run_trial(trial, config, pool, make_generator, make_executor, out, progress, make_policy)


def _run_trial(trial: int, config: ExperimentConfig, pool: DemoSet, make_generator: Callable[[], Generator],
               make_executor: Callable[[], Executor], out: Path | None,
               progress: Callable[[int], None] | None, make_policy: MakePolicy | None) -> list[dict[str, Any]]:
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
        record, plan, _ = run_cycle(policy, generator, executor, rng, cycle, learn=cycle < config.cycles)
        line = dict(record.to_json(), trial=trial)
        records.append(line)
        paths.append(plan.trajectory)
        if out is not None:  # the policy, the records and the paths in one atomic write
            save_policy(policy, state, {"trial": trial, "run_sha256": run_id, "records": records},
                        _path_arrays(paths))
            append_jsonl(out / "cycles.jsonl", line)
        if progress is not None:
            progress(1)
    return records


def summarise(config: ExperimentConfig, per_trial: list[list[dict[str, Any]]]) -> dict[str, Any]:
    """Summarise a run: success per cycle, its interval, outcomes, and the generator's word.

    success_rate[c] with its 95 % Wilson interval, solved_by[c], outcome counts per cycle,
    and ``plans``: the generator's status over all cycles (``ok``, or IPOPT's word for a
    solve that did not converge, or an error), so a table can say how many solves failed.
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
    return {"config": config.to_json(), "n_trials": n,
            "success_rate": success.mean(axis=0).round(6).tolist(),
            "success_interval": [[round(v, 6) for v in wilson_interval(int(k), n)] for k in success.sum(axis=0)],
            "solved_by": solved.mean(axis=0).round(6).tolist(),
            "outcomes": statuses,
            "plans": dict(sorted(plans.items())),
            "policy_bytes_final": int(np.median([recs[-1]["policy_bytes"] for recs in per_trial]))}


def _timings(per_trial: list[list[dict[str, Any]]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in ("generate", "execute", "feedback"):
        values = [r["timings"][key] for recs in per_trial for r in recs]
        out[f"{key}_median_s"] = float(np.median(values)) if values else None
    fb = [r["feedback"]["seconds"] for recs in per_trial for r in recs if r["feedback"].get("seconds")]
    out["feedback_step_median_s"] = float(np.median(fb)) if fb else None
    return out


def run_experiment(config: ExperimentConfig, pool: DemoSet, make_generator: Callable[[], Generator],
                   make_executor: Callable[[], Executor], out: Path | None = None, resume: bool = False,
                   n_jobs: int = 1, progress: Callable[[int], None] | None = None,
                   scheduler: str | None = None, make_policy: MakePolicy | None = None,
                   scene: Scene | None = None) -> dict[str, Any]:
    """Run every trial and write the results.

    Trials run in this process (``n_jobs`` = 1), in joblib worker processes on the local host
    (``n_jobs`` > 1, or -1 for one per CPU; never more than there are trials), or on a Dask
    distributed cluster when ``scheduler`` is its address (``tcp://host:8786``); the workers
    must see ``out`` (a shared file system). Every trial is seeded by its index, so all three
    give the same results. Every file it writes is confined to ``out``
    (:func:`negfb_control.io.output_root`), and none is written before every input has been
    checked (the folder, the states to resume, the pool's size, the scheduler).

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

    Returns
    -------
    dict
        What ``results.json`` holds (:func:`summarise`).
    """
    with output_root(out):
        return _run_experiment(config.identified(pool, scene), pool, make_generator, make_executor, out, resume,
                               n_jobs, progress, scheduler, make_policy)


def _n_workers(n_jobs: int, trials: int) -> int:
    if n_jobs == -1:
        from negfb_control.threads import available_cpus

        n_jobs = available_cpus()
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be at least 1, or -1 for one per CPU; got {n_jobs}")
    return min(n_jobs, trials)


def _run_experiment(config: ExperimentConfig, pool: DemoSet, make_generator: Callable[[], Generator],
                    make_executor: Callable[[], Executor], out: Path | None, resume: bool, n_jobs: int,
                    progress: Callable[[int], None] | None, scheduler: str | None,
                    make_policy: MakePolicy | None) -> dict[str, Any]:
    # every check first: nothing is written until all of them pass
    if config.n_demos > len(pool):
        raise InputError(pool.source, None, f"holds {len(pool)} demonstrations, fewer than the {config.n_demos} "
                         "each trial draws (n_demos)")
    n_workers = _n_workers(n_jobs, config.trials)
    log = None
    if out is not None:
        out = Path(out)
        log = _check_resume(out, config) if resume else _check_fresh(out)
    client = _dask_client(scheduler) if scheduler is not None else None
    try:
        if out is not None:
            _start_folder(out, config, log)
        if n_workers == 1 and client is None:
            per_trial = [run_trial(i, config, pool, make_generator, make_executor, out, progress, make_policy)
                         for i in range(config.trials)]
        else:
            per_trial = _run_parallel(config, pool, make_generator, make_executor, out, n_workers, progress,
                                      client is not None, make_policy)
    finally:
        if client is not None:
            client.close()
    results = summarise(config, per_trial)
    if out is not None:
        atomic_write_json(out / "results.json", results)
        atomic_write_json(out / "timings.json", _timings(per_trial))
    return results


def _check_fresh(out: Path) -> None:
    """Refuse a folder that holds anything of a run (:data:`RUN_FILES`), naming what is there."""
    found = [name + ("/" if (out / name).is_dir() else "") for name in RUN_FILES
             if (out / name).exists() or (out / name).is_symlink()]
    if "config.json" in found:
        raise InputError(out, None, f"already holds a run ({', '.join(found)}); use --resume to continue it or "
                         "choose another --out")
    if found:
        raise InputError(out, None, f"holds parts of a run ({', '.join(found)}) but no config.json, so they can "
                         "be neither resumed nor replaced; choose another --out or remove them")


def _check_resume(out: Path, config: ExperimentConfig) -> list[str]:
    """Check the run in ``out`` is this one and its states are its own; returns the log they hold.

    Returns the lines of ``cycles.jsonl`` rebuilt from the trial states: exactly their
    records, nothing lost or doubled.
    """
    saved = out / "config.json"
    if not saved.is_file():
        raise InputError(out, None, "nothing to resume: no config.json in this folder")
    check_same_run(read_json(saved, "the run's settings"), config, saved)
    run_id = run_sha256(config)
    states = {_state_path(out, trial).name: trial for trial in range(config.trials)}
    records: dict[int, list[dict[str, Any]]] = {}
    if (out / "state").is_dir():
        for path in sorted((out / "state").iterdir()):
            if path.name.startswith(".") and path.name.endswith(".tmp"):
                continue  # a write a kill interrupted: removed when the run starts
            if path.name not in states:
                raise InputError(path, None, f"is not the state of a trial of this run (trial_00000.npz to "
                                 f"{_state_path(out, config.trials - 1).name})")
            records[states[path.name]] = _load_state(path, states[path.name], run_id).records
    return [json.dumps(r, sort_keys=True) for trial in sorted(records) for r in records[trial]]


def _start_folder(out: Path, config: ExperimentConfig, log: list[str] | None) -> None:
    """Write a fresh run's ``config.json`` (``log`` None), or a resumed run's rebuilt ``cycles.jsonl``.

    Also remove the temporary files that a kill left behind mid-write.
    """
    if log is None:
        stale = [p for name in RUN_FILES for p in out.glob(f".{name}.*.tmp")]
    else:
        stale = list(out.glob(".*.tmp")) + list((out / "state").glob(".*.tmp"))
    for path in stale:
        path.unlink(missing_ok=True)
    if log is None:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / "config.json", config.to_json())
    else:
        atomic_write_text(out / "cycles.jsonl", "".join(line + "\n" for line in log))


def _dask_client(scheduler: str) -> Any:
    """A client of the Dask scheduler at ``scheduler`` (joblib's dask backend uses it)."""
    require("cluster", "--scheduler")
    from distributed import Client

    try:
        return Client(scheduler, timeout=10)
    except OSError as exc:
        raise InputError("--scheduler", None, f"cannot reach the Dask scheduler at {scheduler} ({exc})") from None


def _run_parallel(config: ExperimentConfig, pool: DemoSet, make_generator: Callable[[], Generator],
                  make_executor: Callable[[], Executor], out: Path | None, n_workers: int,
                  progress: Callable[[int], None] | None, on_dask: bool,
                  make_policy: MakePolicy | None) -> list[list[dict[str, Any]]]:
    import contextlib

    from joblib import Parallel, delayed, parallel_config

    context: contextlib.AbstractContextManager = contextlib.nullcontext()
    if on_dask:
        context = parallel_config(backend="dask")
        n_workers = -1  # the cluster's workers
    jobs = (delayed(run_trial)(i, config, pool, make_generator, make_executor, out, None, make_policy)
            for i in range(config.trials))
    per_trial = []
    with context:
        for recs in Parallel(n_jobs=n_workers, return_as="generator")(jobs):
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
        rows.append(f"| 95 % interval ({results['n_trials']} trials) | "
                    + " | ".join(f"{100 * lo:.0f} to {100 * hi:.0f}" for lo, hi in results["success_interval"]) + " |")
    rows.append("| solved by then | " + " | ".join(f"{100 * s:.0f} %" for s in solved) + " |")
    return "\n".join(rows)
