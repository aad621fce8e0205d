"""What people use today for positive-only imitation, as no-feedback rows beside ours.

- ``gmr_mean``: the `gmr` package (Fabisch) fits a GMM over (t, x) by its own EM and
  predicts the mean path by GMR: what a user of that package executes.
- ``promp``: `movement_primitives`' ProMP (Paraschos et al. 2013) learns a Gaussian over
  basis-function weights; each attempt samples a trajectory, conditioned on the start.

Neither learns from failures: every cycle draws afresh from the same model. A trial draws
its demonstrations exactly as ``negfb_control.experiment.run_trial`` does (same seed, same
demonstrations), so the rows compare like with like. Both packages are dev dependencies,
imported only here.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from negfb_control.data import DemoSet, Trajectory
from negfb_control.experiment import ExperimentConfig, draw_demos, summarise
from negfb_control.interfaces import Executor, Plan

__all__ = ["BASELINES", "run_baseline"]

Sampler = Callable[[np.random.Generator], Trajectory]


def _gmr_mean(demos: DemoSet, n_steps: int, start: np.ndarray | None, seed: int) -> Sampler:
    from gmr import GMM

    z = demos.stacked()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gmm = GMM(n_components=8, random_state=seed).from_samples(z)
    t = np.linspace(0, 1, n_steps)
    path = Trajectory(t, gmm.predict([0], t[:, None]))
    return lambda rng: path


def _promp(demos: DemoSet, n_steps: int, start: np.ndarray | None, seed: int) -> Sampler:
    from movement_primitives.promp import ProMP

    promp = ProMP(n_dims=demos.n_dims, n_weights_per_dim=10)
    promp.imitate([d.t for d in demos.demos], [d.x for d in demos.demos])
    if start is not None:
        promp = promp.condition_position(np.asarray(start, float), t=0.0, t_max=1.0)
    t = np.linspace(0, 1, n_steps)

    def sample(rng: np.random.Generator) -> Trajectory:
        state = np.random.RandomState(int(rng.integers(2**31 - 1)))
        return Trajectory(t, promp.sample_trajectories(t, 1, state)[0])

    return sample


BASELINES: dict[str, Callable[..., Sampler]] = {"gmr_mean": _gmr_mean, "promp": _promp}


def run_baseline(name: str, config: ExperimentConfig, pool: DemoSet, make_executor: Callable[[], Executor],
                 start: np.ndarray | None = None, progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Success per cycle of a positive-only baseline, on the trials' own demonstrations."""
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; expected one of {', '.join(BASELINES)}")
    executor = make_executor()
    per_trial = []
    for trial in range(config.trials):
        rng = np.random.default_rng([config.seed, trial])
        demos = draw_demos(pool, config.n_demos, rng)
        sampler = BASELINES[name](demos, config.policy.n_steps, start, int(rng.integers(2**31 - 1)))
        records = []
        for cycle in range(config.cycles + 1):
            path = sampler(np.random.default_rng([config.seed, trial, cycle, 1]))
            outcome = executor.execute(Plan(path, stats={"generator": name}))
            records.append({"cycle": cycle, "outcome": outcome.status, "success": outcome.success,
                            "policy_bytes": 0})
            if progress is not None:
                progress(1)
        per_trial.append(records)
    results = summarise(config, per_trial)
    results["baseline"] = name
    return results
