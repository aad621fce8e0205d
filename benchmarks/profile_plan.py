"""Where one plan's time goes: its phases, wall and CPU, for the 2-D, 3-D and Franka cases.

    .venv/bin/python -m benchmarks.profile_plan --out docs/profile-plan.json [--plans 5] [--candidates]
    .venv/bin/python -m benchmarks.profile_plan --compile off on --out docs/profile-plan-compiled.json

Cases (each a PoE policy after two failures, the failures being the optimiser's own first
plans taught as failures, as in :mod:`benchmarks.bench_planners`; ``n_starts=3``):

- ``planar_2d``: planar_simple, one demonstration per behaviour;
- ``point3d``: the generated point3d scene of seed 0 (:func:`models.scene_family.make_case`);
- ``franka``: franka_pick_place, one demonstration per behaviour (IK guesses and timing included).

One plan is ``OptimiseGenerator.generate`` followed by ``planners.api.check_plan`` (the
executor's check). Its phases are measured by wrapping the functions the generator calls
(nothing of the library is changed; the wrappers are removed afterwards), each inclusive:

- ``draw``: the draws of the starts (``SampleGenerator.generate``);
- ``guess``: the initial guesses (``guess_from_draw``: the resampling, and the IK for the Franka);
- ``solve``: each start's solve (``problem.solve``), which holds ``density`` (building the
  knot densities, memoised per view), ``nlp`` (building or fetching the NLP from the
  solver cache), ``ipopt`` (IPOPT's call: wall and CPU), and for the Franka before the
  timing was deferred, the timing too;
- ``ipopt_eval_*``: IPOPT's own timing of its function evaluations (``solver.stats()``:
  ``t_wall_nlp_f``, ``t_wall_nlp_grad_f``, ``t_wall_nlp_hess_l``, ``t_wall_nlp_g``,
  ``t_wall_nlp_jac_g``), summed over the starts, and ``ipopt_iterations``;
- ``timing``: ``planners.joint_space.time_path`` (TOPPRA and the limit validation), with
  ``toppra`` (TOPPRA itself), ``validation`` (``validate_timed_path`` and the stretch
  computation) and the number of times the reference's ratios were computed (``ratios_calls``);
- ``check``: ``check_plan`` (the swept collision check);
- ``plan``: the whole ``generate``, and ``total`` = plan + check.

The first plan of each case (building the NLP of the two-failure structure) is reported
apart (``first_plan``); then ``--plans`` plans per case, interleaved across the cases so
that all see the same load, and their medians. Times are seconds; ``*_cpu`` are process
CPU seconds (the number to compare on a shared machine). The plans' kept paths are
recorded by a hash of their bytes (``path_sha1``), so that two runs of different code can
be compared for identical results. ``--compile off on`` plans every case both in CasADi's
virtual machine and with the compiled knot functions (``OptimiseConfig.compile``), interleaved
in one run, and prints the comparison; the compiler runs in a child process, whose CPU is
``compiler_cpu`` (a plan's ``*_cpu`` does not hold it), and a compiling mode's first plan is
measured with an empty disk cache (``first_plan``) and again with the library on disk
(``first_plan_warm``). ``--candidates`` also measures a change that would alter
the numbers, and is not adopted: the point robots' NLP expanded to scalar expressions
(:func:`expand_candidate`).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import platform
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "run_profile", "CASES"]

CASES = ("planar_2d", "point3d", "franka")
_EVAL_KEYS = ("nlp_f", "nlp_grad_f", "nlp_hess_l", "nlp_g", "nlp_jac_g")
#: the phases of the table, in order
PHASES = (
    "draw",
    "guess",
    "density",
    "nlp",
    "ipopt",
    *(f"ipopt_eval_{k}" for k in _EVAL_KEYS),
    "solve",
    "timing",
    "toppra",
    "validation",
    "plan",
    "check",
    "total",
)


class _Clock:
    """Accumulated wall and CPU seconds per phase, and call counts, for the plan being timed."""

    def __init__(self) -> None:
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.extra: dict[str, Any] = {}

    def add(self, phase: str, wall: float, cpu: float) -> None:
        """Add one call's wall and CPU seconds to ``phase``."""
        self.wall[phase] = self.wall.get(phase, 0.0) + wall
        self.cpu[phase] = self.cpu.get(phase, 0.0) + cpu
        self.calls[phase] = self.calls.get(phase, 0) + 1

    def timed(self, phase: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` wrapped so that each call adds its times to ``phase``."""

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            w, c = time.perf_counter(), time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.add(phase, time.perf_counter() - w, time.process_time() - c)

        return wrapper


@contextlib.contextmanager
def _patched(patches: list[tuple[Any, str, Any]]) -> Iterator[None]:
    """Set each ``(object, attribute, value)`` for the block, and restore the originals after it."""
    saved = [
        (obj, name, obj.__dict__.get(name, _MISSING) if hasattr(obj, "__dict__") else _MISSING)
        for obj, name, _ in patches
    ]
    try:
        for obj, name, value in patches:
            object.__setattr__(obj, name, value)  # also on a frozen dataclass (CartesianProblem)
        yield
    finally:
        for obj, name, old in reversed(saved):
            if old is _MISSING:
                with contextlib.suppress(AttributeError):
                    object.__delattr__(obj, name)
            else:
                object.__setattr__(obj, name, old)


_MISSING = object()


def _load_case(name: str, seed: int) -> tuple[Any, Any]:
    """The scene and demonstrations of a case."""
    from benchmarks.bench_planners import _franka_task, _planar_task

    if name == "planar_2d":
        return _planar_task(seed)
    if name == "franka":
        return _franka_task(seed)
    from models.scene_family import make_case

    case = make_case("point3d", 0)
    return case.scene, case.demos


def _instrumented(clock: _Clock, gen: Any) -> list[tuple[Any, str, Any]]:
    """The wrappers that time one plan's phases (see the module docstring)."""
    import models.franka.timing as fl
    import planners.cartesian as cart
    import planners.joint_space as js

    problem = gen.problem
    cache = cart._CACHE
    ratios = "_compute_ratios" if hasattr(fl, "_compute_ratios") else "_ratios"
    last_solver: list[Any] = []
    get = cache.get

    def cache_get(key: Any, build: Any) -> Any:
        value, cached = clock.timed("nlp", get)(key, build)
        last_solver[:] = [value[0]]
        clock.extra["nlp_cached"] = clock.extra.get("nlp_cached", []) + [bool(cached)]
        return value, cached

    solve = problem.solve

    def timed_solve(view: Any, guess: Any) -> Any:
        last_solver.clear()
        result = clock.timed("solve", solve)(view, guess)
        clock.add("ipopt", float(result.solve_s), float(result.stats.get("solve_cpu_s", np.nan)))
        if last_solver:
            st = last_solver[0].stats()
            for k in _EVAL_KEYS:
                clock.add(
                    f"ipopt_eval_{k}",
                    float(st.get(f"t_wall_{k}", 0.0)),
                    float(st.get(f"t_proc_{k}", 0.0)),
                )
            clock.extra["ipopt_iterations"] = clock.extra.get("ipopt_iterations", 0) + int(
                st.get("iter_count", 0)
            )
        return result

    patches: list[tuple[Any, str, Any]] = [
        (gen.sampler, "generate", clock.timed("draw", gen.sampler.generate)),
        (problem, "guess_from_draw", clock.timed("guess", problem.guess_from_draw)),
        (problem, "solve", timed_solve),
        (cache, "get", cache_get),
        (cart, "build_knot_densities", clock.timed("density", cart.build_knot_densities)),
        (js, "build_knot_densities", clock.timed("density", js.build_knot_densities)),
        (js, "time_path", clock.timed("timing", js.time_path)),
        (fl, "_toppra_times", clock.timed("toppra", fl._toppra_times)),
        (fl, "validate_timed_path", clock.timed("validation", fl.validate_timed_path)),
        (fl, "_worst_stretch", clock.timed("validation", fl._worst_stretch)),
        # the reference's ratios actually computed (not those its memo served, where it has one)
        (fl, ratios, clock.timed("ratios", getattr(fl, ratios))),
    ]
    return patches


def _path_hash(plan: Any) -> str | None:
    """SHA-1 of the kept path's bytes (and the Franka's joint path and times), or None without a path."""
    if plan.trajectory is None:
        return None
    h = hashlib.sha1(np.ascontiguousarray(plan.trajectory.x, float).tobytes())
    for extra in (plan.joint_path, plan.times):
        if extra is not None:
            h.update(np.ascontiguousarray(extra, float).tobytes())
    return h.hexdigest()


def _one_plan(scene: Any, gen: Any, policy: Any, rng: np.random.Generator) -> dict[str, Any]:
    """One plan and its check, phase by phase."""
    import models.franka.timing as fl
    from negfb.robots import kind_of
    from planners.api import check_plan

    # the reference kept from the last timing is for the timing's own stretch: a plan of the
    # same path in another mode (interleaved, identical paths) would find it and skip the work
    fl._last_ratios = None
    clock = _Clock()
    children = _children_cpu()
    gen.forget()  # solved, not the kept plan of an earlier plan of the same stream
    with _patched(_instrumented(clock, gen)):
        w, c = time.perf_counter(), time.process_time()
        plan = gen.generate(policy, rng)
        clock.add("plan", time.perf_counter() - w, time.process_time() - c)
        # the C compiler runs in a child process, which process_time() does not count
        clock.extra["compiler_cpu"] = _children_cpu() - children
        w2, c2 = time.perf_counter(), time.process_time()
        outcome = check_plan(scene, plan, executor=kind_of(scene).check_executor)
        clock.add("check", time.perf_counter() - w2, time.process_time() - c2)
    clock.add("total", time.perf_counter() - w, time.process_time() - c)
    return {
        "wall": clock.wall,
        "cpu": clock.cpu,
        "calls": clock.calls,
        **clock.extra,
        "status": plan.status,
        "outcome": outcome.status,
        "chosen_start": plan.stats.get("chosen_start"),
        "path_sha1": _path_hash(plan),
    }


def _children_cpu() -> float:
    """CPU seconds of this process's finished child processes (the C compiler's)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _median(plans: list[dict[str, Any]], kind: str, phase: str) -> float:
    return float(np.median([p[kind].get(phase, 0.0) for p in plans]))


def _summary(plans: list[dict[str, Any]]) -> dict[str, Any]:
    """Per phase: the median wall and CPU seconds, quartiles of the wall time, and the share of the plan's."""
    total = _median(plans, "wall", "total")
    out: dict[str, Any] = {}
    for phase in PHASES:
        wall = [p["wall"].get(phase, 0.0) for p in plans]
        out[phase] = {
            "wall_median": float(np.median(wall)),
            "wall_p25": float(np.percentile(wall, 25)),
            "wall_p75": float(np.percentile(wall, 75)),
            "cpu_median": _median(plans, "cpu", phase),
            "share_of_total": float(np.median(wall)) / total if total > 0 else float("nan"),
            "calls_median": float(np.median([p["calls"].get(phase, 0) for p in plans])),
        }
    out["ratios_calls_median"] = float(np.median([p["calls"].get("ratios", 0) for p in plans]))
    out["ipopt_iterations_median"] = float(np.median([p.get("ipopt_iterations", 0) for p in plans]))
    return out


#: ``--routes``' settings (``OptimiseConfig`` fields): ``compile`` off, on or as the disk cache
#: holds (the default), and the blurred mask inside every knot's expression, never compiled
#: (0.7.0's default with an empty disk cache), or apart (``mask_apart``, the default;
#: ``mask-apart-vm`` never compiled)
COMPILE_MODES: dict[str, dict[str, Any]] = {
    "off": {"compile": False},
    "on": {"compile": True},
    "auto": {"compile": None},
    "mask-inside": {"mask_apart": False, "compile": False},
    "mask-apart": {"mask_apart": True},
    "mask-apart-vm": {"mask_apart": True, "compile": False},
}


def _config(scene: Any, compile_mode: str | None, compile_dir: str | None) -> Any:
    """The generator's settings for ``--compile`` (None: the defaults, untouched)."""
    from dataclasses import replace

    from planners.cartesian import OptimiseConfig
    from planners.joint_space import FRANKA_OPTIMISE_CONFIG

    if compile_mode is None:
        return None
    from negfb.robots import kind_of

    base = FRANKA_OPTIMISE_CONFIG if kind_of(scene).has_joints else OptimiseConfig()
    return replace(base, **COMPILE_MODES[compile_mode], compile_dir=compile_dir)


def _forget_builds() -> None:
    """Forget the built solvers and the last density builds (not the disk cache): a first plan again."""
    import planners.cartesian as cart
    import planners.density as dens

    cart._CACHE._items.clear()
    dens._last_builds.clear()


def run_profile(
    plans: int = 5,
    seed: int = 0,
    cases: tuple[str, ...] = CASES,
    compile_modes: tuple[str | None, ...] = (None,),
    compile_dir: str | None = None,
) -> dict[str, Any]:
    """Profile ``plans`` plans per case (interleaved), after one first plan each; JSON-ready results.

    With several ``compile_modes`` (``COMPILE_MODES``' names) every case is planned in each,
    interleaved plan by plan, and the results are ``{"by_compile": {mode: results}}``. A mode
    that compiles has two first plans: ``first_plan`` with the disk cache ``compile_dir``
    empty (the compile included) and ``first_plan_warm`` after the built solvers are
    forgotten, with the library on disk.
    """
    import tempfile

    import casadi

    import planners.cartesian as cart
    import planners.density as dens
    from benchmarks.bench_planners import _with_failures
    from negfb.robots import kind_of
    from negfb_control.policies import build_policy
    from planners.generator import make_optimise_generator

    t0 = time.perf_counter()
    # room for every case's structure in every mode in the library's small LRU caches (the
    # solvers, the density builds and their functions): interleaved, they would otherwise
    # push each other out, and every plan would build its NLP again, as no run does
    room = 4 * len(cases) * len(compile_modes)
    cart._CACHE.size = max(cart._CACHE.size, room)
    dens._LAST_BUILDS = max(dens._LAST_BUILDS, room)
    dens._FUNCTIONS_SIZE = max(dens._FUNCTIONS_SIZE, room)
    own_dir = None
    if compile_dir is None and any(
        m is not None and COMPILE_MODES[m].get("compile", None) is not False for m in compile_modes
    ):
        own_dir = tempfile.TemporaryDirectory(prefix="profile-plan-casadi-")
        compile_dir = own_dir.name
    setup: dict[str, Any] = {}
    for name in cases:
        s0 = time.perf_counter()
        scene, demos = _load_case(name, seed)
        problems = kind_of(scene).optimise_problems
        gens = {
            m: make_optimise_generator(
                scene, _config(scene, m, compile_dir), n_starts=3, problem_factory=problems
            )
            for m in compile_modes
        }
        # the failures are taught in the virtual machine: only the profiled structure compiles
        teach = make_optimise_generator(
            scene, _config(scene, "off", None), n_starts=1, problem_factory=problems
        )
        policy = _with_failures(build_policy("poe", demos), teach.generate, 2, seed)
        setup[name] = {
            "scene": scene,
            "gens": gens,
            "policy": policy,
            "setup_s": time.perf_counter() - s0,
        }
    first: dict[Any, dict[str, Any]] = {}
    for m in compile_modes:
        if len(compile_modes) > 1:  # each mode's first plan builds its density too
            _forget_builds()
        for name, s in setup.items():
            rng = np.random.default_rng([seed, 10**6])
            first[m, name] = _one_plan(s["scene"], s["gens"][m], s["policy"], rng)
        if m not in (None, "off"):
            _forget_builds()
            for name, s in setup.items():
                rng = np.random.default_rng([seed, 10**6])
                first[m, name, "warm"] = _one_plan(s["scene"], s["gens"][m], s["policy"], rng)
    if len(compile_modes) > 1:  # the built solvers were forgotten: built again, untimed
        for m in compile_modes:
            for s in setup.values():
                s["gens"][m].forget()
                s["gens"][m].generate(s["policy"], np.random.default_rng([seed, 10**6]))
    runs: dict[Any, list[dict[str, Any]]] = {(m, n): [] for m in compile_modes for n in cases}
    for i in range(plans):
        for name, s in setup.items():
            for m in compile_modes:
                runs[m, name].append(
                    _one_plan(
                        s["scene"], s["gens"][m], s["policy"], np.random.default_rng([seed, i])
                    )
                )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    if own_dir is not None:
        own_dir.cleanup()

    def results(m: str | None) -> dict[str, Any]:
        out = {
            "cases": {
                name: {
                    "median": _summary(runs[m, name]),
                    "first_plan": first[m, name],
                    **(
                        {"first_plan_warm": first[m, name, "warm"]}
                        if (m, name, "warm") in first
                        else {}
                    ),
                    "plans": runs[m, name],
                    "setup_s": setup[name]["setup_s"],
                    "n_starts": 3,
                    "n_failures": 2,
                }
                for name in cases
            },
            "phases": list(PHASES),
            "plans": plans,
            "seed": seed,
            "compile": m,
            "load_average_1min": load,
            "machine": {
                "python": platform.python_version(),
                "casadi": casadi.__version__,
                "cpus": os.cpu_count(),
                "platform": platform.platform(),
            },
            "total_s": time.perf_counter() - t0,
        }
        return out

    if len(compile_modes) == 1:
        return results(compile_modes[0])
    return {
        "by_compile": {str(m): results(m) for m in compile_modes},
        "total_s": time.perf_counter() - t0,
        "load_average_1min": load,
    }


def expand_candidate(
    plans: int = 3, seed: int = 0, cases: tuple[str, ...] = ("planar_2d", "point3d")
) -> dict[str, Any]:
    """A numerics-changing candidate, measured and left alone: the point robots' NLP expanded to scalars.

    ``OptimiseConfig(expand=True)`` (the Franka's default) against the default (MX) for the
    same policies and seeds: the first plan (which builds the NLP), the median IPOPT CPU of
    ``plans`` plans, and the largest difference of the kept paths (scene units; expanding
    changes the order of the floating-point operations, so the paths are not bitwise equal).
    """
    from benchmarks.bench_planners import _with_failures
    from negfb.robots import kind_of
    from negfb_control.policies import build_policy
    from planners.cartesian import OptimiseConfig
    from planners.generator import make_optimise_generator

    out: dict[str, Any] = {}
    for name in cases:
        scene, demos = _load_case(name, seed)
        problems = kind_of(scene).optimise_problems
        policy = _with_failures(
            build_policy("poe", demos),
            make_optimise_generator(scene, n_starts=1, problem_factory=problems).generate,
            2,
            seed,
        )
        routes = {
            "default": make_optimise_generator(scene, n_starts=3, problem_factory=problems),
            "expand": make_optimise_generator(
                scene, OptimiseConfig(expand=True), n_starts=3, problem_factory=problems
            ),
        }
        first = {
            k: _one_plan(scene, g, policy, np.random.default_rng([seed, 10**6]))
            for k, g in routes.items()
        }
        runs: dict[str, list[dict[str, Any]]] = {k: [] for k in routes}
        paths: dict[str, list[Any]] = {k: [] for k in routes}
        for i in range(plans):
            for k, g in routes.items():
                runs[k].append(_one_plan(scene, g, policy, np.random.default_rng([seed, i])))
                plan = g.generate(policy, np.random.default_rng([seed, i]))
                paths[k].append(None if plan.trajectory is None else plan.trajectory.x)
        diffs = [
            float(np.max(np.abs(a - b)))
            for a, b in zip(paths["default"], paths["expand"], strict=True)
            if a is not None and b is not None
        ]
        out[name] = {
            k: {
                "first_plan_nlp_s": first[k]["wall"].get("nlp", 0.0),
                "first_plan_total_s": first[k]["wall"]["total"],
                "ipopt_cpu_median_s": _median(runs[k], "cpu", "ipopt"),
                "plan_cpu_median_s": _median(runs[k], "cpu", "plan"),
                "plan_wall_median_s": _median(runs[k], "wall", "plan"),
            }
            for k in routes
        }
        out[name]["max_path_difference"] = max(diffs) if diffs else float("nan")
        out[name]["same_chosen_starts"] = [
            a.get("chosen_start") == b.get("chosen_start")
            for a, b in zip(runs["default"], runs["expand"], strict=True)
        ]
    return out


def trial_cycles(
    scene: Any, policy: Any, gen: Any, cycles: int, seed: int
) -> tuple[list[str], list[str | None]]:
    """One trial of ``cycles`` + 1 cycles of ``gen`` from ``policy`` (taught in place): outcomes and kept paths' hashes.

    Each cycle plans, checks, and teaches a failure, as the loop does (a success is kept: the
    next cycle draws with the success's stream, so it plans the same path again).
    """
    from negfb.robots import kind_of
    from planners.api import check_plan

    kind = kind_of(scene)
    outcomes, hashes, drawn_from = [], [], 0
    for cycle in range(cycles + 1):
        plan = gen.generate(policy, np.random.default_rng([seed, drawn_from]))
        outcome = check_plan(scene, plan, executor=kind.check_executor)
        outcomes.append(outcome.status)
        hashes.append(_path_hash(plan))
        if outcome.teaches and plan.trajectory is not None and plan.ok:
            policy.add_failure(plan.trajectory)
        drawn_from = drawn_from if outcome.status == "success" else cycle + 1
    return outcomes, hashes


def run_cycles(
    cycles: int = 5, seed: int = 0, cases: tuple[str, ...] = CASES
) -> dict[str, dict[str, Any]]:
    """Whole trials of ``cycles`` + 1 cycles from no failure (:func:`trial_cycles`), each case compiled and not.

    Each case runs in the virtual machine (``off``), compiling every structure into an empty
    disk cache (``on_cold``) and again with the libraries on disk (``on_warm``), with the
    built solvers forgotten in between. Per route: the trial's CPU seconds (this process, and the
    compiler's), the outcomes and the kept paths' hashes.
    """
    import tempfile

    from negfb.robots import kind_of
    from negfb_control.policies import build_policy
    from planners.generator import make_optimise_generator

    out: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="profile-plan-cycles-") as directory:
        for name in cases:
            scene, demos = _load_case(name, seed)
            out[name] = {}
            for route, mode in (("off", "off"), ("on_cold", "on"), ("on_warm", "on")):
                _forget_builds()
                policy = build_policy("poe", demos)
                kind = kind_of(scene)
                gen = make_optimise_generator(
                    scene,
                    _config(scene, mode, directory),
                    n_starts=3,
                    problem_factory=kind.optimise_problems,
                )
                w, c, k = time.perf_counter(), time.process_time(), _children_cpu()
                outcomes, hashes = trial_cycles(scene, policy, gen, cycles, seed)
                out[name][route] = {
                    "cpu_s": time.process_time() - c,
                    "compiler_cpu_s": _children_cpu() - k,
                    "wall_s": time.perf_counter() - w,
                    "outcomes": outcomes,
                    "path_sha1": hashes,
                    "n_failures": int(policy.version),
                }
    return out


def table(results: dict[str, Any]) -> str:
    """The medians as a text table: one row per phase, wall ms (CPU ms) per case."""
    names = list(results["cases"])
    lines = [f"{'phase (median ms, wall / CPU)':28s}" + "".join(f"{n:>22s}" for n in names)]
    for phase in results["phases"]:
        row = f"{phase:28s}"
        for n in names:
            m = results["cases"][n]["median"][phase]
            row += f"{1e3 * m['wall_median']:>13.1f} / {1e3 * m['cpu_median']:<6.0f}"
        lines.append(row)
    for key, label in (
        ("ipopt_iterations_median", "IPOPT iterations (3 starts)"),
        ("ratios_calls_median", "reference ratios computed"),
    ):
        lines.append(
            f"{label:28s}" + "".join(f"{results['cases'][n]['median'][key]:>22.0f}" for n in names)
        )
    lines.append(
        f"{'first plan total (ms)':28s}"
        + "".join(
            f"{1e3 * results['cases'][n]['first_plan']['wall']['total']:>22.0f}" for n in names
        )
    )
    return "\n".join(lines)


def compare_table(before: dict[str, Any], after: dict[str, Any]) -> str:
    """Markdown: per phase and case, the median CPU ms (wall in brackets) before, after, and their CPU ratio.

    ``before`` and ``after`` are two profiles' JSON results (two checkouts of the code, run
    one after the other on the same machine).
    """
    names = [n for n in after["cases"] if n in before["cases"]]
    head = "| phase (median of the plans, ms CPU; wall in brackets) |" + "".join(
        f" {n} before | after | ratio |" for n in names
    )
    lines = [head, "|---|" + "---|---|---|" * len(names)]

    def cell(result: dict[str, Any], name: str, phase: str) -> tuple[str, float]:
        m = result["cases"][name]["median"][phase]
        if m["wall_median"] == 0 and m["cpu_median"] == 0:
            return "–", 0.0
        if m["cpu_median"] < 5e-4:  # below a millisecond: no ratio worth printing
            return "< 1", 0.0
        return f"{1e3 * m['cpu_median']:.0f} ({1e3 * m['wall_median']:.0f})", m["cpu_median"]

    for phase in after["phases"]:
        row = f"| {phase} |"
        for n in names:
            (b, cb), (a, ca_) = cell(before, n, phase), cell(after, n, phase)
            ratio = f"{ca_ / cb:.2f}" if cb > 0 else "–"
            row += f" {b} | {a} | {ratio} |"
        lines.append(row)
    row = "| IPOPT iterations (3 starts) |"
    for n in names:
        row += (
            f" {before['cases'][n]['median']['ipopt_iterations_median']:.0f} |"
            f" {after['cases'][n]['median']['ipopt_iterations_median']:.0f} | |"
        )
    lines.append(row)
    row = "| first plan after the failures (builds the NLP), total ms CPU (wall) |"
    for n in names:
        fb, fa = before["cases"][n]["first_plan"], after["cases"][n]["first_plan"]
        row += (
            f" {1e3 * fb['cpu']['total']:.0f} ({1e3 * fb['wall']['total']:.0f}) |"
            f" {1e3 * fa['cpu']['total']:.0f} ({1e3 * fa['wall']['total']:.0f}) |"
            f" {fa['cpu']['total'] / fb['cpu']['total']:.2f} |"
        )
    lines.append(row)
    row = "| of which the NLP's build, ms CPU |"
    for n in names:
        nb = before["cases"][n]["first_plan"]["cpu"].get("nlp", 0.0)
        na = after["cases"][n]["first_plan"]["cpu"].get("nlp", 0.0)
        row += f" {1e3 * nb:.0f} | {1e3 * na:.0f} | {na / nb if nb else float('nan'):.2f} |"
    lines.append(row)
    return "\n".join(lines)


def compile_summary(by_compile: dict[str, Any]) -> str:
    """Per mode and case: the first plan (cold disk cache, and warm), the compiler's CPU, same paths."""
    lines = []
    modes = list(by_compile)
    for m, r in by_compile.items():
        for name, c in r["cases"].items():
            f = c["first_plan"]
            text = (
                f"{m} {name}: first plan {1e3 * f['cpu']['total']:.0f} ms CPU "
                f"({1e3 * f['wall']['total']:.0f} wall) + compiler {1e3 * f['compiler_cpu']:.0f} ms CPU"
            )
            if "first_plan_warm" in c:
                w = c["first_plan_warm"]
                text += (
                    f"; warm disk cache {1e3 * w['cpu']['total']:.0f} ms CPU "
                    f"({1e3 * w['wall']['total']:.0f} wall) + compiler {1e3 * w['compiler_cpu']:.0f}"
                )
            lines.append(text)
    base = by_compile[modes[0]]
    for m in modes[1:]:
        for name, c in by_compile[m]["cases"].items():
            a = [p["path_sha1"] for p in base["cases"][name]["plans"]]
            b = [p["path_sha1"] for p in c["plans"]]
            fa = base["cases"][name]["first_plan"]["path_sha1"]
            same = a == b and fa == c["first_plan"]["path_sha1"]
            outcomes = [p["outcome"] for p in c["plans"]] == [
                p["outcome"] for p in base["cases"][name]["plans"]
            ]
            lines.append(
                f"{modes[0]} vs {m}, {name}: kept paths identical (SHA-1, {len(a) + 1} plans) {same}, "
                f"same outcomes {outcomes}"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", default="docs/profile-plan.json", help="where to write the JSON results"
    )
    parser.add_argument("--plans", type=int, default=5, help="plans per case after the first")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    parser.add_argument(
        "--candidates",
        action="store_true",
        help="also measure the point robots with expand=True (numerics-changing, not adopted)",
    )
    parser.add_argument(
        "--routes",
        "--compile",
        dest="compile",
        nargs="+",
        choices=list(COMPILE_MODES),
        default=None,
        help="the plans' settings (unset: the defaults): compile off, on or auto (as the disk cache "
        "holds), the blurred mask inside the knots' expressions or apart (mask-inside, "
        "mask-apart, mask-apart-vm: apart and never compiled); two or more: each case planned "
        "in each, interleaved, and each compared with the first",
    )
    parser.add_argument(
        "--compile-dir",
        default=None,
        help="the compiled libraries' disk cache (default: a temporary directory, so the first "
        "plan compiles)",
    )
    parser.add_argument(
        "--cycles",
        type=int,
        default=0,
        help="also run whole trials of this many cycles per case, compiled and not (run_cycles)",
    )
    parser.add_argument(
        "--compare",
        nargs=2,
        metavar=("BEFORE", "AFTER"),
        default=None,
        help="print the markdown table of two profiles' JSON files, before and after (runs nothing)",
    )
    args = parser.parse_args(argv)
    if args.compare:
        before, after = (json.loads(Path(p).read_text()) for p in args.compare)
        print(compare_table(before, after))
        return 0
    if args.plans < 1:
        parser.error("--plans must be at least 1")
    modes = tuple(args.compile) if args.compile else (None,)
    results = run_profile(args.plans, args.seed, tuple(args.cases), modes, args.compile_dir)
    if args.cycles > 0 and "by_compile" in results:
        results["cycles"] = run_cycles(args.cycles, args.seed, tuple(args.cases))
    if "by_compile" in results:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2) + "\n")
        by = results["by_compile"]
        for m, r in by.items():
            print(f"--routes {m}")
            print(table(r))
        for m in modes[1:]:
            print(f"{modes[0]} (before) against {m} (after):")
            print(compare_table(by[modes[0]], by[m]))
        print(compile_summary(by))
        for name, routes in results.get("cycles", {}).items():
            for route, r in routes.items():
                print(
                    f"trial of {args.cycles} cycles, {name}, {route}: {r['cpu_s']:.2f} s CPU + "
                    f"compiler {r['compiler_cpu_s']:.2f} s ({r['wall_s']:.1f} s wall), "
                    f"{r['n_failures']} failures, outcomes {r['outcomes']}"
                )
            same = len({tuple(r["path_sha1"]) for r in routes.values()}) == 1
            print(
                f"trial of {args.cycles} cycles, {name}: kept paths identical in every route {same}"
            )
        print(f"load average {results['load_average_1min']:.2f}; total {results['total_s']:.0f} s")
        return 0
    if args.candidates:
        t0 = time.perf_counter()
        results["candidates"] = {
            "expand": expand_candidate(
                min(args.plans, 3), args.seed, tuple(c for c in args.cases if c != "franka")
            )
        }
        results["total_s"] += time.perf_counter() - t0
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(table(results))
    for name, c in results.get("candidates", {}).get("expand", {}).items():
        print(
            f"candidate expand=True, {name}: IPOPT CPU median {1e3 * c['default']['ipopt_cpu_median_s']:.0f} -> "
            f"{1e3 * c['expand']['ipopt_cpu_median_s']:.0f} ms per plan, NLP build "
            f"{1e3 * c['default']['first_plan_nlp_s']:.0f} -> {1e3 * c['expand']['first_plan_nlp_s']:.0f} ms, "
            f"paths differ by up to {c['max_path_difference']:.2g}"
        )
    print(
        f"load average {results['load_average_1min']:.2f}; total {results['total_s']:.0f} s; results: {out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
