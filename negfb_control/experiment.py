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

Files in the run folder:

- ``config.json``: the settings;
- ``state/trial_NNNNN.npz``: the policy after the trial's last completed cycle, with that
  trial's records in its header (written atomically after every cycle: the truth);
- ``cycles.jsonl``: one JSON line per completed cycle (appended after the state);
- ``results.json``: ``success_rate`` and ``solved_by`` indexed by cycle (no timings, so the
  same seed gives the same file), and ``timings.json`` with the medians.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from negfb_control.data import DemoSet
from negfb_control.errors import InputError
from negfb_control.feedback import run_cycle
from negfb_control.interfaces import Executor, Generator, Learner
from negfb_control.io import append_jsonl, atomic_write_json, atomic_write_text, output_root
from negfb_control.persist import LEARNERS, load_policy, save_policy
from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.sampling import SampleConfig
from negfb_control.stats import wilson_interval

__all__ = ["ExperimentConfig", "draw_demos", "run_trial", "run_experiment", "summarise", "format_table",
           "MakePolicy"]

#: Fits a trial's learner to its demonstrations with its seed (default: :func:`build_policy` of the
#: run's method); a baseline passes ``functools.partial(negfb_control.baselines.fit_baseline, name, ...)``.
MakePolicy = Callable[[DemoSet, PolicyConfig, int], Learner]


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings of one run; ``task`` and ``generator``/``executor`` are names for the record.

    ``sample`` holds the ``sample`` generator's settings (the ``optimise`` generator draws its
    initial guess with its own, fixed ones); they are part of the run's identity.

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
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    sample: SampleConfig = field(default_factory=SampleConfig)

    def __post_init__(self) -> None:
        if self.method not in LEARNERS:
            raise ValueError(f"method must be one of {', '.join(LEARNERS)}, got {self.method!r}")
        for name in ("n_demos", "trials"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1")
        if self.cycles < 0:
            raise ValueError("cycles must be non-negative")

    def to_json(self) -> dict[str, Any]:
        """The settings as a JSON-ready dict (the policy's settings nested), for ``config.json``."""
        return asdict(self)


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


def _state_path(out: Path, trial: int) -> Path:
    return out / "state" / f"trial_{trial:05d}.npz"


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
    state = None if out is None else _state_path(out, trial)
    policy = None
    if state is not None and state.exists():
        policy, extra = load_policy(state)
        records = list(extra.get("records", []))
    if policy is None:
        rng = np.random.default_rng([config.seed, trial])
        demos = draw_demos(pool, config.n_demos, rng)
        fit = make_policy or functools.partial(_build_method, config.method)
        policy = fit(demos, config.policy, int(rng.integers(2**31 - 1)))
    generator, executor = make_generator(), make_executor()
    for cycle in range(len(records), config.cycles + 1):
        rng = np.random.default_rng([config.seed, trial, cycle, 1])
        record, _, _ = run_cycle(policy, generator, executor, rng, cycle, learn=cycle < config.cycles)
        line = dict(record.to_json(), trial=trial)
        records.append(line)
        if out is not None:
            save_policy(policy, state, {"trial": trial, "records": records})
            append_jsonl(out / "cycles.jsonl", line)
        if progress is not None:
            progress(1)
    return records


def summarise(config: ExperimentConfig, per_trial: list[list[dict[str, Any]]]) -> dict[str, Any]:
    """success_rate[c] with its 95 % Wilson interval, solved_by[c] and outcome counts per cycle."""
    n_cycles = config.cycles + 1
    success = np.array([[r["success"] for r in recs] for recs in per_trial], dtype=bool)
    statuses = [{} for _ in range(n_cycles)]
    for recs in per_trial:
        for r in recs:
            statuses[r["cycle"]][r["outcome"]] = statuses[r["cycle"]].get(r["outcome"], 0) + 1
    solved = np.logical_or.accumulate(success, axis=1)
    n = len(per_trial)
    return {"config": config.to_json(), "n_trials": n,
            "success_rate": success.mean(axis=0).round(6).tolist(),
            "success_interval": [[round(v, 6) for v in wilson_interval(int(k), n)] for k in success.sum(axis=0)],
            "solved_by": solved.mean(axis=0).round(6).tolist(),
            "outcomes": statuses,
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
                   scheduler: str | None = None, make_policy: MakePolicy | None = None) -> dict[str, Any]:
    """Run every trial and write the results.

    Trials run in this process (``n_jobs`` = 1), in joblib worker processes on the local host
    (``n_jobs`` > 1 or -1), or on a Dask distributed cluster when ``scheduler`` is its
    address (``tcp://host:8786``); the workers must see ``out`` (a shared file system).
    Every trial is seeded by its index, so all three give the same results. Every file it
    writes is confined to ``out`` (:func:`negfb_control.io.output_root`).

    Parameters
    ----------
    config
        The run's settings (its identity for ``resume``).
    pool
        The demonstrations each trial draws ``config.n_demos`` from.
    make_generator, make_executor
        Factories (picklable, for worker processes) of the trial's generator and executor.
    out
        The run folder (``None``: nothing is written).
    resume
        Continue the run in ``out`` (refused if its settings differ).
    n_jobs, scheduler
        Where trials run (see above).
    progress
        Called with the number of cycles completed.
    make_policy
        Fits a trial's learner (default: ``build_policy`` of ``config.method``).

    Returns
    -------
    dict
        What ``results.json`` holds (:func:`summarise`).
    """
    with output_root(out):
        return _run_experiment(config, pool, make_generator, make_executor, out, resume, n_jobs, progress, scheduler,
                               make_policy)


def _run_experiment(config: ExperimentConfig, pool: DemoSet, make_generator: Callable[[], Generator],
                    make_executor: Callable[[], Executor], out: Path | None, resume: bool, n_jobs: int,
                    progress: Callable[[int], None] | None, scheduler: str | None,
                    make_policy: MakePolicy | None) -> dict[str, Any]:
    if out is not None:
        out = Path(out)
        if resume:
            # a truncated or edited config.json is a named error, not a traceback
            from negfb_control.io import read_json

            saved = out / "config.json"
            if not saved.is_file():
                raise InputError(out, None, "nothing to resume: no config.json in this folder")
            if read_json(saved, "the run's settings") != json.loads(json.dumps(config.to_json())):
                raise InputError(saved, None, "the settings differ from the run being resumed")
            _rebuild_log(out, config)
        else:
            if (out / "config.json").exists() or (out / "results.json").exists():
                raise InputError(out, None, "already holds a run; use --resume to continue it or choose another --out")
            out.mkdir(parents=True, exist_ok=True)
            atomic_write_json(out / "config.json", config.to_json())
    if n_jobs == 1 and scheduler is None:
        per_trial = [run_trial(i, config, pool, make_generator, make_executor, out, progress, make_policy)
                     for i in range(config.trials)]
    else:
        per_trial = _run_parallel(config, pool, make_generator, make_executor, out, n_jobs, progress, scheduler,
                                  make_policy)
    results = summarise(config, per_trial)
    if out is not None:
        atomic_write_json(out / "results.json", results)
        atomic_write_json(out / "timings.json", _timings(per_trial))
    return results


def _run_parallel(config: ExperimentConfig, pool: DemoSet, make_generator: Callable[[], Generator],
                  make_executor: Callable[[], Executor], out: Path | None, n_jobs: int,
                  progress: Callable[[int], None] | None, scheduler: str | None,
                  make_policy: MakePolicy | None) -> list[list[dict[str, Any]]]:
    import contextlib

    from joblib import Parallel, delayed, parallel_config

    context: contextlib.AbstractContextManager = contextlib.nullcontext()
    client = None
    if scheduler is not None:
        try:
            from distributed import Client
        except ImportError:
            raise InputError("--scheduler", None, "needs dask.distributed: pip install 'negfb-control[cluster]'") from None
        try:
            client = Client(scheduler, timeout=10)
        except OSError as exc:
            raise InputError("--scheduler", None, f"cannot reach the Dask scheduler at {scheduler} ({exc})") from None
        context = parallel_config(backend="dask")
        n_jobs = -1
    jobs = (delayed(run_trial)(i, config, pool, make_generator, make_executor, out, None, make_policy)
            for i in range(config.trials))
    per_trial = []
    try:
        with context:
            for recs in Parallel(n_jobs=n_jobs, return_as="generator")(jobs):
                per_trial.append(recs)
                if progress is not None:
                    progress(len(recs))
    finally:
        if client is not None:
            client.close()
    return per_trial


def _rebuild_log(out: Path, config: ExperimentConfig) -> None:
    """Make cycles.jsonl exactly the records held by the trial states, nothing lost or doubled.

    Also remove the temporary files that a kill left behind mid-write.
    """
    for stale in list(out.glob(".*.tmp")) + list((out / "state").glob(".*.tmp")):
        stale.unlink(missing_ok=True)
    lines = []
    for trial in range(config.trials):
        state = _state_path(out, trial)
        if state.exists():
            _, extra = load_policy(state)
            lines.extend(json.dumps(r, sort_keys=True) for r in extra.get("records", []))
    atomic_write_text(out / "cycles.jsonl", "".join(line + "\n" for line in lines))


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
