"""Trials of the feedback loop, run in this process, in local worker processes or on a Dask cluster.

A run of ``trials`` independent trials, each ``cycles`` feedback cycles long:

- a trial draws ``n_demos`` demonstrations from the pool (:mod:`negfb_control.runs.draw`),
  fits the policy, and at every cycle c = 0..C generates one plan from the current policy
  and executes it; a failure updates the policy, a success keeps it. So
  ``success_rate[c]`` is the rate at which the policy after c cycles succeeds, and
  ``solved_by[c]`` the fraction of trials solved at least once by c.
- every random draw comes from ``numpy.random.default_rng([seed, trial, ...])``, so a trial
  is a pure function of the seed and its index: it can run in any order, in parallel, or
  resume from its last saved state and reach the same result.

What the run writes, and what a resume checks, is :class:`negfb_control.runs.folder.RunFolder`'s;
every input is checked before the first file is written: the run's size
(:func:`negfb_control.runs.config.check_run_size`), the folder's layout, the states, the
scheduler's address and that a scheduler answers there.
"""

from __future__ import annotations

import contextlib
import functools
import sys
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from negfb_control.data import DemoSet, Trajectory
from negfb_control.errors import InputError
from negfb_control.feedback import KEPT_FROM, CycleRecord, draw_cycle, run_cycle
from negfb_control.interfaces import Executor, Generator, Learner
from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.runs.cluster import check_scheduler_address, dask_client, worker_initializer
from negfb_control.runs.config import ExperimentConfig, run_sha256
from negfb_control.runs.draw import trial_draw
from negfb_control.runs.folder import RunFolder
from negfb_control.runs.summary import summarise, timings
from negfb_control.scene import Scene
from negfb_control.threads import set_plan_processes

__all__ = ["run_trial", "run_experiment", "MakePolicy"]

#: Fits a trial's learner to its demonstrations with its seed (default: :func:`build_policy` of the
#: run's method); a baseline passes ``functools.partial(negfb_control.baselines.fit_baseline, name, ...)``.
MakePolicy = Callable[[DemoSet, PolicyConfig, int], Learner]


def _build_method(method: str, demos: DemoSet, config: PolicyConfig, seed: int) -> Learner:
    return build_policy(method, demos, config, seed)


def run_trial(
    trial: int,
    config: ExperimentConfig,
    pool: DemoSet,
    make_generator: Callable[[], Generator],
    make_executor: Callable[[], Executor],
    folder: RunFolder | None = None,
    progress: Callable[[int], None] | None = None,
    make_policy: MakePolicy | None = None,
) -> list[CycleRecord]:
    """Run (or resume, from its state in ``folder``) one trial; returns its records, cycle 0 first.

    Its writes go through ``folder`` (None: nothing is written), confined to it in the
    process that runs it, a worker's included: nothing is inherited from the caller.
    """
    records: list[CycleRecord] = []
    paths: list[Trajectory | None] = []
    run_id = run_sha256(config)
    policy = None
    if folder is not None and folder.has_state(trial):
        saved = folder.load_trial(config, trial)
        policy, records, paths = saved.policy, saved.records, saved.paths
    if policy is None:
        demos, fit_seed = trial_draw(config, pool, trial)
        fit = make_policy or functools.partial(_build_method, config.method)
        policy = fit(demos, config.policy, fit_seed)
    generator, executor = make_generator(), make_executor()
    for cycle in range(len(records), config.cycles + 1):
        draw = draw_cycle(records, cycle, config.keep_success)
        rng = np.random.default_rng([config.seed, trial, draw, 1])
        record, plan, _ = run_cycle(
            policy, generator, executor, rng, cycle, learn=cycle < config.cycles
        )
        kept = {} if draw == cycle else {KEPT_FROM: draw}
        record = replace(record, trial=trial, generator=record.generator | kept)
        records.append(record)
        paths.append(plan.trajectory)
        if folder is not None:  # the policy, the records and the paths in one atomic write
            folder.save_trial(trial, run_id, policy, records, paths)
            folder.append_cycle(record)
        if progress is not None:
            progress(1)
    return records


def _n_workers(n_jobs: int, trials: int) -> int:
    if n_jobs == -1:
        from negfb_control.threads import available_cpus

        n_jobs = available_cpus()
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be at least 1, or -1 for one per CPU; got {n_jobs}")
    return min(n_jobs, trials)


def _stderr_note(message: str) -> None:
    print(f"note: {message}", file=sys.stderr)


def run_experiment(
    config: ExperimentConfig,
    pool: DemoSet,
    make_generator: Callable[[], Generator],
    make_executor: Callable[[], Executor],
    out: str | Path | RunFolder | None = None,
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
    worker ends itself when this process dies, even by ``kill -9``:
    :func:`negfb_control.runs.cluster.worker_initializer`), or on a Dask distributed cluster
    when ``scheduler`` is its address (``tcp://host:8786``,
    :func:`negfb_control.runs.cluster.check_scheduler_address`); the workers must see ``out``
    (a shared file system). Every trial is seeded by its index, so all three give the same
    results. Every file it writes is confined to ``out`` (:class:`RunFolder`), and none is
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
        The run folder, or its path (``None``: nothing is written).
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
        What ``results.json`` holds (:func:`negfb_control.runs.summary.summarise`).
    """
    config = config.identified(pool, scene)
    folder = out if isinstance(out, RunFolder) or out is None else RunFolder(Path(out))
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
    done: dict[int, list[CycleRecord]] = {}  # each resumed trial's records, from its state
    if folder is not None:
        if resume:
            folder.check_layout()
            done = folder.check_resume(config)
        else:
            folder.check_fresh()
            folder.check_layout()
    client = dask_client(scheduler) if scheduler is not None else None
    per_trial = dict(done)
    try:
        if folder is not None:
            folder.start(config, done if resume else None)
        todo = [i for i in range(config.trials) if len(done.get(i, ())) < config.cycles + 1]
        if progress is not None and len(todo) < config.trials:
            progress(sum(len(recs) for i, recs in done.items() if i not in todo))
        if client is None and min(n_workers, len(todo)) <= 1:
            for i in todo:
                per_trial[i] = run_trial(
                    i, config, pool, make_generator, make_executor, folder, progress, make_policy
                )
        elif todo:
            jobs = functools.partial(
                run_trial,
                config=config,
                pool=pool,
                make_generator=make_generator,
                make_executor=make_executor,
                folder=folder,
                make_policy=make_policy,
            )
            ran = _run_parallel(jobs, todo, min(n_workers, len(todo)), progress, client is not None)
            per_trial.update(zip(todo, ran, strict=True))
    finally:
        if client is not None:
            client.close()
    ordered = [per_trial[i] for i in range(config.trials)]
    results = summarise(config, ordered)
    if folder is not None:
        if resume:
            note = folder.rebuilt_note(results)
            if note is not None:
                (notes or _stderr_note)(note)
        folder.write_results(results, timings(ordered))
    return results


def _trial_in_worker(trial: Callable[[int], list[CycleRecord]], i: int) -> list[CycleRecord]:
    """``trial(i)`` in a worker: its plans' starts in the worker alone, as the trials share the CPUs."""
    set_plan_processes(1)
    return trial(i)


def _run_parallel(
    trial: Callable[[int], list[CycleRecord]],
    trials: Iterable[int],
    n_workers: int,
    progress: Callable[[int], None] | None,
    on_dask: bool,
) -> list[list[CycleRecord]]:
    """``trial(i)`` for each of ``trials`` in joblib workers (local ones, or Dask's), in order."""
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
        backend_args = worker_initializer()
    jobs = (delayed(_trial_in_worker)(trial, i) for i in trials)
    per_trial = []
    with context:
        for recs in Parallel(n_jobs=n_workers, return_as="generator", **backend_args)(jobs):
            per_trial.append(recs)
            if progress is not None:
                progress(len(recs))
    return per_trial
