"""Benchmarks of the learning core, side by side with the `gmr` package in one run.

    python -m benchmarks.bench_core --out docs/bench-core.json

Data: 10 demonstrations of 200 samples in (t, x, y, z), K = 8. Measured:
EM fit (ours: scikit-learn, standardised; gmr: ``GMM.from_samples``), GMR prediction of
200 steps (ours vectorised; gmr's ``predict``), and the feedback step of PoE (learn the
avoidance expert from one failure and add it to the policy) and of negative weighting
(refit on everything), plus the cost of folding one factor into the policy's 3-D grid
(which PoE does lazily, at the next generation). Medians over ``--repeats`` runs.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from negfb_control.data import DemoSet, Trajectory
from negfb_control.gmm import fit_gmm
from negfb_control.gmr import condition_on_time
from negfb_control.io import atomic_write_json
from negfb_control.policies import PolicyConfig, build_policy


def _demos(rng: np.random.Generator, n_demos: int = 10, n_steps: int = 200) -> DemoSet:
    demos = []
    for i in range(n_demos):
        t = np.linspace(0, 1, n_steps)
        side = 1.0 if i % 2 else -1.0
        x = np.column_stack(
            [0.6 * t, side * 0.2 * np.sin(np.pi * t), 0.1 + 0.1 * np.sin(np.pi * t)]
        )
        demos.append(Trajectory(t, x + rng.normal(0, 0.005, x.shape)))
    return DemoSet(tuple(demos))


def _time(fn: Callable[[], object], repeats: int) -> dict[str, float]:
    fn()  # warm up
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    q = np.quantile(samples, [0.25, 0.75])
    return {
        "median_s": statistics.median(samples),
        "q25_s": float(q[0]),
        "q75_s": float(q[1]),
        "n": repeats,
    }


def run(repeats: int = 20) -> dict[str, object]:
    from gmr import GMM as ReferenceGMM

    rng = np.random.default_rng(0)
    demos = _demos(rng)
    z = demos.stacked()
    t = np.linspace(0, 1, 200)
    ours_gmm = fit_gmm(z, 8, random_state=0)
    ref = ReferenceGMM(
        n_components=8,
        priors=ours_gmm.weights,
        means=ours_gmm.means,
        covariances=ours_gmm.covariances,
        random_state=0,
    )
    results: dict[str, object] = {}
    results["fit_ours"] = _time(lambda: fit_gmm(z, 8, random_state=0), repeats)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        results["fit_gmr"] = _time(
            lambda: ReferenceGMM(n_components=8, random_state=0).from_samples(z),
            max(3, repeats // 4),
        )
    results["gmr_predict_ours"] = _time(
        lambda: condition_on_time(ours_gmm, t).moment(), repeats * 5
    )
    results["gmr_predict_gmr"] = _time(lambda: ref.predict([0], t[:, None]), repeats)
    config = PolicyConfig(n_steps=100)
    failure = Trajectory(t, np.column_stack([0.6 * t, 0.0 * t, 0.1 + 0.05 * np.sin(np.pi * t)]))
    policy = build_policy("poe", demos, config, 0)

    def poe_step() -> None:
        policy.add_failure(failure)
        policy.factors.pop()  # keep the policy the same size between repeats
        policy.n_failures -= 1

    results["feedback_step_poe"] = _time(poe_step, repeats * 5)
    expert_policy = build_policy("poe", demos, config, 0)
    expert_policy.add_failure(failure)
    expert = expert_policy.factors[0]
    results["fold_factor_into_3d_grid"] = _time(
        lambda: expert_policy.factor_grid(expert), max(3, repeats // 4)
    )
    nw = build_policy("nw", demos, config, 0)
    results["feedback_step_nw"] = _time(lambda: nw.add_failure(failure), max(3, repeats // 4))
    results["ratios"] = {
        "fit_gmr_over_ours": results["fit_gmr"]["median_s"] / results["fit_ours"]["median_s"],
        "predict_gmr_over_ours": results["gmr_predict_gmr"]["median_s"]
        / results["gmr_predict_ours"]["median_s"],
        "feedback_nw_over_poe": results["feedback_step_nw"]["median_s"]
        / results["feedback_step_poe"]["median_s"],
    }
    results["targets"] = {"fit_s": 0.5, "gmr_predict_s": 0.002, "feedback_step_s": 0.005}
    results["machine"] = {
        "python": platform.python_version(),
        "processor": platform.machine(),
        "grid_cells": policy.grid.n_cells,
        "n_steps": config.n_steps,
    }
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/bench-core.json"))
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args(argv)
    results = run(args.repeats)
    atomic_write_json(args.out, results)
    for key, value in results.items():
        if isinstance(value, dict) and "median_s" in value:
            print(
                f"{key:28s} median {1e3 * value['median_s']:9.3f} ms  (IQR {1e3 * value['q25_s']:.3f}-{1e3 * value['q75_s']:.3f})"
            )
    for key, value in results["ratios"].items():
        print(f"{key:28s} {value:9.1f} x")
    print(f"written: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
