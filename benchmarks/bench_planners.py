"""Benchmark of the optimiser: solve time, IPOPT iterations, and the density's two forms.

    .venv/bin/python -m benchmarks.bench_planners --out docs/bench-planners.json [--repeats 20]

Cases (each solved ``--repeats`` times from different seeded draws of the policy):

- ``planar_2d_*``: planar_simple, 2 demonstrations (over, under), 100 knots; the PoE policy
  before feedback and after two failures (analytic density, and the grid B-spline for
  comparison), MoE after two failures (grid), NW after two failures (analytic);
- ``franka_joint_*``: franka_pick_place, 3 demonstrations (left, right, over), 50 knots in
  joint space (7 x 49 variables, exact Hessian), PoE before feedback and after two failures;
  ``warm_start_from_solution`` re-solves from each solution (what ``warm_start`` does when
  the policy has not changed);
- ``api_route``: ``optimise_density`` of a fitted ``PoE`` (the closed-form route) against
  ``optimise_path`` of its policy on the README quickstart's problem, wall time of each
  call (:func:`api_route`);
- ``plan_starts``: the wall time of a whole plan (``generate``: the draws, every start's
  solve, and for the Franka the IK guesses and the timing) with 1 start and with the
  default number, on both policies after two failures, interleaved so that both see the
  same load; the ratio of the medians is the number to quote.

The failures are the optimiser's own paths from a seeded draw, each taught as a failure
(the first is the collision of cycle 0; with the current defaults the second plan may
already succeed, and the timing needs a policy with two factors, not a realistic one). Times are
wall-clock seconds of the IPOPT call (``solve``; ``solve_cpu`` its CPU time, the number to
compare when the machine is shared) and of building or fetching the NLP
(``build``: the first build of a structure; later cycles reuse it). ``density_accuracy``
compares the grid B-spline with the closed form on the PoE policy: the log density at the
optimised paths' knots where the closed form is above 1e-3 of its peak, up to one constant
per phase (the normalisations differ).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "run_benchmark"]


def _stats(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, float)
    return {
        "median": float(np.median(v)),
        "p25": float(np.percentile(v, 25)),
        "p75": float(np.percentile(v, 75)),
        "min": float(v.min()),
        "max": float(v.max()),
        "n": int(len(v)),
    }


def _summarise(results: list[Any]) -> dict[str, Any]:
    return {
        "solve_s": _stats([r.solve_s for r in results]),
        "solve_cpu_s": _stats([r.stats.get("solve_cpu_s", np.nan) for r in results]),
        "build_s": _stats([r.build_s for r in results]),
        "iterations": _stats([r.iterations for r in results]),
        "converged": float(np.mean([r.success for r in results])),
        "statuses": sorted({r.status for r in results}),
    }


def _with_failures(policy: Any, generate: Any, n_fail: int, seed: int) -> Any:
    """``policy`` after learning ``n_fail`` of the generator's own plans as failures."""
    r = np.random.default_rng([seed, 99])
    while policy.version < n_fail:
        plan = generate(policy, r)
        if plan.trajectory is not None:
            policy.add_failure(plan.trajectory)
    return policy


def _planar_task(seed: int) -> tuple[Any, Any]:
    """planar_simple and one demonstration per behaviour."""
    from models.planar_demos import generate_planar_demos
    from negfb.wiring import task_scene_path
    from negfb_control.scene import load_scene

    scene = load_scene(task_scene_path("planar_simple"))
    return scene, generate_planar_demos(scene, 1, np.random.default_rng(seed))


def _franka_task(seed: int) -> tuple[Any, Any]:
    """franka_pick_place and one demonstration per behaviour."""
    from models.franka.demos import generate_franka_demos
    from models.franka.task import load_franka_task

    scene, _ = load_franka_task()
    return scene, generate_franka_demos(scene, 1, np.random.default_rng(seed))


def _planar(repeats: int, seed: int) -> tuple[dict[str, Any], dict[str, Any]]:
    from negfb_control.policies import build_policy
    from planners.cartesian import OptimiseConfig
    from planners.density import build_knot_densities
    from planners.generator import make_optimise_generator

    scene, demos = _planar_task(seed)
    out: dict[str, Any] = {}
    gen = make_optimise_generator(scene, n_starts=1)

    def with_failures(method: str, n_fail: int):
        return _with_failures(build_policy(method, demos), gen.generate, n_fail, seed)

    cases = [
        ("planar_2d_poe_0_failures", "poe", 0, "analytic"),
        ("planar_2d_poe_2_failures", "poe", 2, "analytic"),
        ("planar_2d_poe_2_failures_grid", "poe", 2, "grid"),
        ("planar_2d_moe_2_failures", "moe", 2, "grid"),
        ("planar_2d_nw_2_failures", "nw", 2, "analytic"),
    ]
    accuracy: dict[str, Any] = {}
    for name, method, n_fail, density in cases:
        policy = with_failures(method, n_fail)
        g = make_optimise_generator(
            scene, OptimiseConfig(density=density, n_starts=1)
        )  # one solve per case
        results = [g.optimise(policy, np.random.default_rng([seed, i])) for i in range(repeats)]
        out[name] = dict(
            _summarise(results),
            n_knots=len(policy.times),
            n_variables=2 * (len(policy.times) - 2),
            density=density,
            method=method,
            n_failures=n_fail,
        )
        if name == "planar_2d_poe_2_failures":
            pts = np.vstack([r.x for r in results])
            t = np.tile(results[0].t, len(results))
            a = build_knot_densities(policy.view(), results[0].t, "analytic")
            gr = build_knot_densities(policy.view(), results[0].t, "grid")
            n = len(results[0].t)
            la = np.array([float(a.rel_density(i % n, p)) for i, p in enumerate(pts)])
            lg = np.array([float(gr.rel_density(i % n, p)) for i, p in enumerate(pts)])
            keep = la > 1e-3
            # both are relative to a per-phase peak (p+'s, or the grid's maximum of pi*): compare
            # log densities up to one constant per phase, the median offset at that phase
            knot = np.arange(len(pts)) % n
            diff = np.log(np.maximum(lg, 1e-300)) - np.log(np.maximum(la, 1e-300))
            offset = np.array(
                [
                    np.median(diff[(knot == k) & keep]) if np.any((knot == k) & keep) else 0.0
                    for k in range(n)
                ]
            )
            err = np.abs(diff - offset[knot])[keep]
            accuracy = {
                "points": int(keep.sum()),
                "median_abs_log_error": float(np.median(err)),
                "p95_abs_log_error": float(np.percentile(err, 95)),
                "max_abs_log_error": float(err.max()),
                "grid_cells_per_axis": policy.grid.n_per_axis,
                "phases": int(len(np.unique(t))),
            }
    return out, accuracy


def _franka(repeats: int, seed: int) -> dict[str, Any]:
    from negfb_control.policies import build_policy
    from planners.generator import make_optimise_generator
    from planners.joint_space import joint_space_problems

    scene, demos = _franka_task(seed)
    gen = make_optimise_generator(  # one solve per case
        scene, n_starts=1, problem_factory=joint_space_problems
    )
    out: dict[str, Any] = {}
    for n_fail in (0, 2):
        policy = _with_failures(build_policy("poe", demos), gen.generate, n_fail, seed)
        results = [gen.optimise(policy, np.random.default_rng([seed, i])) for i in range(repeats)]
        warm = [
            gen.problem.optimise(policy.view(), r.q) for r in results
        ]  # restart from each solution
        n = gen.problem.joint_config.n_knots
        out[f"franka_joint_poe_{n_fail}_failures"] = dict(
            _summarise(results),
            n_knots=n,
            n_variables=7 * (n - 1),
            density="analytic",
            method="poe",
            n_failures=n_fail,
            ik_guess_s=_stats([r.stats["ik_s"] for r in results]),
            duration_s=_stats([r.stats["duration_s"] for r in results]),
            warm_start_from_solution=_summarise(warm),
        )
    return out


def _plan_starts(repeats: int, seed: int, franka: bool) -> dict[str, Any]:
    """Plan wall time with one start and with the default ``n_starts``, interleaved."""
    from negfb.robots import kind_of
    from negfb_control.interfaces import OPTIMISE_STARTS
    from negfb_control.policies import build_policy
    from planners.generator import make_optimise_generator

    tasks = [("planar_2d_poe_2_failures", _planar_task)] + (
        [("franka_joint_poe_2_failures", _franka_task)] if franka else []
    )
    out: dict[str, Any] = {"default_starts": OPTIMISE_STARTS}
    for name, task in tasks:
        scene, demos = task(seed)
        problems = kind_of(scene).optimise_problems
        gens = {
            k: make_optimise_generator(scene, n_starts=k, problem_factory=problems)
            for k in (1, OPTIMISE_STARTS)
        }
        policy = _with_failures(build_policy("poe", demos), gens[1].generate, 2, seed)
        times: dict[int, list[float]] = {k: [] for k in gens}
        for i in range(repeats):
            for k, gen in gens.items():
                t0 = time.perf_counter()
                gen.generate(policy, np.random.default_rng([seed, i]))
                times[k].append(time.perf_counter() - t0)
        med = {k: float(np.median(v)) for k, v in times.items()}
        out[name] = {f"plan_s_{k}_starts": _stats(v) for k, v in times.items()}
        out[name]["median_ratio"] = med[OPTIMISE_STARTS] / med[1]
    return out


def api_route(repeats: int = 5, seed: int = 0) -> dict[str, Any]:
    """``optimise_density(estimator)`` against ``optimise_path(estimator.policy_, scene)``, wall time.

    The README quickstart's problem (examples/api_quickstart.py: six demonstrations over and
    under a disk at (5, 0), PoE after the average path's failure, 50 knots); interleaved, so
    both see the same load. The first calls (building the solvers) are timed apart; the
    callback route (the estimator's density called back per iterate, as a user's own
    density is) once, for scale::

        .venv/bin/python -c "from benchmarks.bench_planners import api_route; print(api_route())"
    """
    from negfb_control import PoE
    from negfb_control.scene import Obstacle, Scene
    from planners import optimise_density, optimise_path

    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 80)
    demos = []
    for k in range(6):
        x = np.column_stack(
            [
                10 * t,
                (1.0 if k % 2 == 0 else -1.0) * 2.5 * np.sin(np.pi * t) + rng.normal(0, 0.05, 80),
            ]
        )
        x[0], x[-1] = (0.0, 0.0), (10.0, 0.0)
        demos.append(x)
    est = PoE(n_components=8, threshold=10.0, random_state=seed).fit(demos)
    est.add_failure(np.mean(demos, axis=0))
    scene = Scene(
        "api_quickstart",
        2,
        np.array([0.0, 0.0]),
        np.array([10.0, 0.0]),
        0.3,
        0.0,
        (Obstacle("sphere", np.array([5.0, 0.0]), radius=1.2),),
    )
    kwargs = {"start": [0.0, 0.0], "goal": [10.0, 0.0], "n_knots": 50, "max_iter": 1000}

    class Callback:  # the same density as a user's own class
        log_density, grad_log_density = est.log_density, est.grad_log_density

    def timed(call: Any) -> tuple[float, Any]:
        t0 = time.perf_counter()
        out = call()
        return time.perf_counter() - t0, out

    first = {
        "optimise_density": timed(lambda: optimise_density(est, random_state=seed, **kwargs))[0],
        "optimise_path": timed(lambda: optimise_path(est.policy_, scene, rng=seed))[0],
    }
    times: dict[str, list[float]] = {"optimise_density": [], "optimise_path": []}
    results = []
    for i in range(repeats):
        dt, r = timed(
            lambda i=i: optimise_density(
                est, random_state=np.random.default_rng([seed, i]), **kwargs
            )
        )
        times["optimise_density"].append(dt)
        results.append(r)
        times["optimise_path"].append(
            timed(lambda i=i: optimise_path(est.policy_, scene, rng=[seed, i]))[0]
        )
    callback_s, callback = timed(lambda: optimise_density(Callback(), random_state=seed, **kwargs))
    med = {k: float(np.median(v)) for k, v in times.items()}
    return {
        "first_call_s": first,
        **{f"{k}_s": _stats(v) for k, v in times.items()},
        "median_ratio": med["optimise_density"] / med["optimise_path"],
        "optimise_density": _summarise(results),
        "callback_route_s": callback_s,
        "callback_route_converged": bool(callback.success),
    }


def run_benchmark(repeats: int = 20, seed: int = 0, franka: bool = True) -> dict[str, Any]:
    """Run every case; returns the JSON-ready results."""
    t0 = time.perf_counter()
    planar, accuracy = _planar(repeats, seed)
    cases = dict(planar)
    if franka:
        cases.update(_franka(repeats, seed))
    import casadi

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    starts = _plan_starts(repeats, seed, franka)
    api = api_route(min(repeats, 5), seed)
    return {
        "cases": cases,
        "density_accuracy": accuracy,
        "plan_starts": starts,
        "api_route": api,
        "repeats": repeats,
        "seed": seed,
        "load_average_1min": load,
        "machine": {
            "python": platform.python_version(),
            "casadi": casadi.__version__,
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
        },
        "total_s": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", default="docs/bench-planners.json", help="where to write the JSON results"
    )
    parser.add_argument("--repeats", type=int, default=20, help="solves per case")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-franka", action="store_true", help="only the planar cases")
    args = parser.parse_args(argv)
    results = run_benchmark(args.repeats, args.seed, not args.no_franka)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    for name, c in results["cases"].items():
        print(
            f"{name:34s} solve median {1e3 * c['solve_s']['median']:7.1f} ms "
            f"[{1e3 * c['solve_s']['p25']:.1f}, {1e3 * c['solve_s']['p75']:.1f}] "
            f"(CPU {1e3 * c['solve_cpu_s']['median']:.1f} ms)  "
            f"iterations median {c['iterations']['median']:.0f}  converged {100 * c['converged']:.0f} %"
        )
    print("density accuracy (grid vs closed form):", results["density_accuracy"])
    starts = results["plan_starts"]
    for name, c in starts.items():
        if isinstance(c, dict):
            k = starts["default_starts"]
            print(
                f"{name:34s} plan median 1 start {1e3 * c['plan_s_1_starts']['median']:.0f} ms, "
                f"{k} starts {1e3 * c[f'plan_s_{k}_starts']['median']:.0f} ms (ratio {c['median_ratio']:.2f})"
            )
    api = results["api_route"]
    print(
        f"{'api_quickstart':34s} optimise_density median {1e3 * api['optimise_density_s']['median']:.0f} ms, "
        f"optimise_path {1e3 * api['optimise_path_s']['median']:.0f} ms (ratio {api['median_ratio']:.2f}); "
        f"callback route {api['callback_route_s']:.1f} s"
    )
    print(f"results: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
