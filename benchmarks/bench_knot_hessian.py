"""A knot's Hessian: the blurred mask on its own (the planners' route) against the composition.

For the three cases of :mod:`benchmarks.profile_plan` (planar_simple, the point3d scene of
seed 0, the Franka task; each a PoE policy after two of the optimiser's own plans taught
as failures), the density at 100 knots and one point per knot drawn uniformly in the
policy's grid, this times, interleaved in one process:

- ``composition``: CasADi's Hessian of the composed knot cost ``-log(pi* + eps)``, the mask
  inside every factor (the planners' route until 2026-12-25);
- ``chain_rule``: :func:`planners.density.knot_cost_derivatives`, the mask differentiated
  on its own (for the Franka :func:`planners.density.knot_cost_curvature`, the gradient and Hessian the
  joint-space knot uses; for the point robots its ``hessian``).

Each is evaluated over the 100 knots by ``Function.map``; CPU medians of ``--repeats``
evaluations each, their ratio, the operation counts, and the largest difference relative
to the composition's largest entry are written as JSON.

    PYTHONPATH=. .venv/bin/python -m benchmarks.bench_knot_hessian --out docs/bench-knot-hessian.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "compare_case"]

CASES = ("planar_2d", "point3d", "franka")
N_KNOTS = 100
EPS = 1e-6


def compare_case(name: str, repeats: int, seed: int = 0) -> dict[str, Any]:
    """Both routes' evaluation times, operation counts and agreement for one case."""
    import casadi as ca

    from benchmarks.bench_planners import _with_failures
    from benchmarks.profile_plan import _load_case
    from negfb.robots import kind_of
    from negfb_control.policies import build_policy
    from planners.cartesian import knot_times
    from planners.density import build_knot_densities, knot_cost_curvature, knot_cost_derivatives
    from planners.generator import make_optimise_generator

    scene, demos = _load_case(name, seed)
    teach = make_optimise_generator(
        scene, None, n_starts=1, problem_factory=kind_of(scene).optimise_problems
    )
    view = _with_failures(build_policy("poe", demos), teach.generate, 2, seed).view()
    density = build_knot_densities(view, knot_times(N_KNOTS))
    f = density.function
    assert f is not None, "the cases' densities are analytic"
    d = f.size1_in(0)
    x, th = ca.SX.sym("x", d), ca.SX.sym("theta", f.size1_in(1))
    H, g = ca.hessian(-ca.log(f(x, th) + EPS), x)
    _, hessian = knot_cost_derivatives(density, EPS)
    curvature = knot_cost_curvature(density, EPS)
    joint = name == "franka"  # the Franka's knot takes the gradient and the Hessian at once
    routes = {
        "composition": ca.Function("composition", [x, th], [g, H] if joint else [H]),
        "chain_rule": curvature if joint else hessian,
    }
    mapped = {k: v.map(N_KNOTS) for k, v in routes.items()}
    lo, hi = np.asarray(view.grid.lower), np.asarray(view.grid.upper)
    X = lo[:, None] + np.random.default_rng(seed).random((d, N_KNOTS)) * (hi - lo)[:, None]
    out = {}
    for k, m in mapped.items():
        res = m(X, density.theta)  # a DM for one output, a tuple for two
        out[k] = [np.asarray(v) for v in (res if isinstance(res, (tuple, list)) else (res,))]
    times: dict[str, list[float]] = {k: [] for k in routes}
    for _ in range(repeats):
        for k, m in mapped.items():
            c0 = time.process_time()
            m(X, density.theta)
            times[k].append(time.process_time() - c0)
    med = {k: float(np.median(v)) for k, v in times.items()}
    reference = out["composition"][-1]
    return {
        "n_dims": d,
        "n_knots": N_KNOTS,
        "operations": {k: int(v.n_instructions()) for k, v in routes.items()},
        "cpu_median_s": med,
        "ratio": med["chain_rule"] / med["composition"],
        "hessian_max_difference_relative": float(
            np.max(np.abs(out["chain_rule"][-1] - reference)) / np.max(np.abs(reference))
        ),
        "repeats": repeats,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="the JSON file to write")
    parser.add_argument("--repeats", type=int, default=150, help="evaluations per route")
    parser.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    t0 = time.perf_counter()
    results = {name: compare_case(name, args.repeats) for name in args.cases}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    doc = {"cases": results, "load_average_1min": load, "total_s": time.perf_counter() - t0}
    for name, r in results.items():
        ops = r["operations"]
        print(
            f"{name}: {ops['composition']} -> {ops['chain_rule']} operations; "
            f"{1e3 * r['cpu_median_s']['composition']:.2f} -> "
            f"{1e3 * r['cpu_median_s']['chain_rule']:.2f} ms per {N_KNOTS} knots "
            f"(ratio {r['ratio']:.2f}); largest difference "
            f"{r['hessian_max_difference_relative']:.1e} of the largest entry"
        )
    from negfb_control.io import atomic_write_text

    atomic_write_text(Path(args.out), json.dumps(doc, indent=1) + "\n")
    print(f"results: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
