"""The plan's speed-ups change no number: each faster route against the former one, bitwise.

- the Franka's timing (TOPPRA and the limit validation) runs once per plan, for the kept
  start, not for every start (``FrankaOptimiser.finish``); the former route is kept behind
  ``FrankaOptimiser._time_every_start``;
- the validation's dynamics are computed once per (path, times): the stretch reuses the
  reference the validation just computed (``models.franka.timing._ratios``' memo);
- the inverse dynamics along the ticks no longer concatenate the fingers per tick.

Each is compared with the former computation run in this session (the former code is
reproduced here, or reached through the private flag), never with numbers pasted from a run.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_array_equal

import models.franka.timing as fl
from models.franka.limits import PANDA_LIMITS
from negfb_control.data import Trajectory
from negfb_control.view import PolicyView
from planners.generator import OptimiseGenerator


@pytest.fixture(scope="module")
def model() -> Any:
    return fl._panda_model()


def _jerky_path(seed: int, n: int = 40) -> np.ndarray:
    """A joint path from rest to rest near the ready pose, bent enough that its timing needs stretches."""
    from models.franka.robot import READY_Q

    r = np.random.default_rng([seed, 7])
    s = np.linspace(0.0, 1.0, n)[:, None]
    bump = np.sin(np.pi * s) ** 2 * r.normal(0, 0.2, 7) + np.sin(3 * np.pi * s) * r.normal(
        0, 0.05, 7
    )
    return READY_Q[:7] + bump


def _former_torques(
    Q: np.ndarray, V: np.ndarray, A: np.ndarray, model: Any, finger: float
) -> tuple[Any, Any]:
    """The former ``_torques``: the fingers concatenated per tick."""
    import pinocchio as pin

    data = model.createData()
    nf = model.nq - 7
    qf, zf = np.full(nf, finger), np.zeros(nf)
    tau, g = np.empty_like(Q), np.empty_like(Q)
    for k in range(len(Q)):
        qk = np.r_[Q[k], qf]
        tau[k] = pin.rnea(model, data, qk, np.r_[V[k], zf], np.r_[A[k], zf])[:7]
        g[k] = pin.computeGeneralizedGravity(model, data, qk)[:7]
    return tau, g


def test_torques_are_bitwise_the_per_tick_concatenations(model):
    r = np.random.default_rng(3)
    Q = _jerky_path(1, 300) + r.normal(0, 1e-3, (300, 7))
    V, A = r.normal(0, 0.5, (300, 7)), r.normal(0, 3.0, (300, 7))
    tau, g = fl._torques(Q, V, A, model, 0.04)
    tau0, g0 = _former_torques(Q, V, A, model, 0.04)
    assert_array_equal(tau, tau0)
    assert_array_equal(g, g0)


def test_the_ratios_memo_serves_the_same_reference_and_recomputes_for_new_times(model):
    q = _jerky_path(2)
    times = np.linspace(0.0, 2.0, len(q))
    first = fl._ratios(times, q, PANDA_LIMITS, fl.CONTROL_PERIOD, model, 0.04, True)
    again = fl._ratios(times.copy(), q.copy(), PANDA_LIMITS, fl.CONTROL_PERIOD, model, 0.04, True)
    assert again is first  # equal bytes: the memo's
    fresh = fl._compute_ratios(times, q, fl.CONTROL_PERIOD, model, 0.04, True)
    assert set(first[1]) == set(fresh[1])
    for name, (t, X) in fresh[1].items():
        assert_array_equal(first[1][name][0], t)
        assert_array_equal(first[1][name][1], X)
        assert not first[1][name][1].flags.writeable  # a caller cannot change what the memo serves
    slower = fl._ratios(times * 1.5, q, PANDA_LIMITS, fl.CONTROL_PERIOD, model, 0.04, True)
    assert slower is not first and slower[1]["velocity"][1].max() < first[1]["velocity"][1].max()
    no_torques = fl._ratios(times * 1.5, q, PANDA_LIMITS, fl.CONTROL_PERIOD, model, 0.04, False)
    assert "torque" not in no_torques[1]  # the settings are part of the key


@pytest.mark.parametrize("seed", [1, 2])  # two to three stretches each
def test_timing_with_the_memo_is_the_former_timing_with_fewer_dynamics(model, monkeypatch, seed):
    q = _jerky_path(seed)
    calls = {"n": 0}
    compute = fl._compute_ratios

    def counted(*args: Any) -> Any:
        calls["n"] += 1
        return compute(*args)

    monkeypatch.setattr(fl, "_compute_ratios", counted)
    new = fl.time_joint_path(q, model=model, min_duration=0.0)
    n_new = calls["n"]
    calls["n"] = 0
    # the former route: every call computes the reference afresh
    monkeypatch.setattr(
        fl,
        "_ratios",
        lambda times, q, limits, period, model, finger, torques: counted(
            np.asarray(times, float), np.asarray(q, float), period, model, finger, torques
        ),
    )
    monkeypatch.setattr(fl, "_torques", _former_torques)
    old = fl.time_joint_path(q, model=model, min_duration=0.0)
    assert (
        new.stretches >= 1
    )  # the case the memo is for: validation, then the stretch of the same times
    assert_array_equal(new.times, old.times)
    assert (new.duration, new.toppra_s, new.stretches, new.violation) == (
        old.duration,
        old.toppra_s,
        old.stretches,
        old.violation,
    )
    assert calls["n"] == 2 * new.stretches + 1 and n_new == new.stretches + 1


class _Problem:
    """A path problem whose solves are numbers, with a ``finish`` that counts its calls."""

    def __init__(self, costs: list[float]) -> None:
        from planners.cartesian import OptimiseConfig

        self.config = OptimiseConfig(n_starts=len(costs))
        self.costs = list(costs)
        self.finished: list[Any] = []

    def guess_from_draw(self, draw: Trajectory) -> tuple[Any, dict[str, Any]]:
        return draw, {}

    def guess_from_result(self, result: Any) -> Any:
        return result

    def solve(self, view: PolicyView, guess: Any) -> Any:
        from types import SimpleNamespace

        return SimpleNamespace(
            success=True, cost=self.costs.pop(0), stats={}, status="Solve_Succeeded"
        )

    def finite(self, result: Any) -> bool:
        return True

    def finish(self, result: Any, view: PolicyView) -> Any:
        self.finished.append(result)
        result.stats["finished"] = True
        return result


def test_the_generator_finishes_only_the_kept_start(planar_demos):
    from negfb_control.policies import build_policy

    problem = _Problem([3.0, 1.0, 2.0])
    gen = OptimiseGenerator(problem)
    result = gen.optimise(build_policy("poe", planar_demos), np.random.default_rng(0))
    assert result.cost == 1.0 and result.stats["chosen_start"] == 1
    assert problem.finished == [result] and result.stats["finished"]


_WALL_CLOCK = ("solve_s", "build_s", "solve_cpu_s", "ik_s", "solver_cached")


@pytest.fixture(scope="module")
def franka_policy():
    from models.franka.demos import generate_franka_demos
    from models.franka.task import load_franka_task
    from negfb_control.policies import build_policy
    from planners.generator import make_optimise_generator
    from planners.joint_space import joint_space_problems

    scene, _ = load_franka_task()
    demos = generate_franka_demos(scene, 1, np.random.default_rng(3))  # left, right, over
    policy = build_policy("poe", demos)
    mean, _ = policy.positive.conditional(policy.times).moment()
    policy.add_failure(Trajectory(policy.times, mean))  # the mean runs into the box
    return (
        scene,
        policy,
        make_optimise_generator(scene, n_starts=3, problem_factory=joint_space_problems),
    )


@pytest.mark.slow  # the Panda, three demonstrations and 12 joint-space solves: about 30 s
@pytest.mark.parametrize("seed", [0, 1])
def test_franka_plans_are_identical_when_only_the_kept_start_is_timed(
    franka_policy, monkeypatch, seed
):
    import planners.joint_space as js

    scene, policy, gen = franka_policy
    timed: list[int] = []
    time_path = js.time_path
    monkeypatch.setattr(js, "time_path", lambda *a, **k: (timed.append(1), time_path(*a, **k))[1])
    plans, results = {}, {}
    for every in (True, False):  # the former route first: its arrays are the reference
        monkeypatch.setattr(gen.problem, "_time_every_start", every)
        timed.clear()
        results[every] = gen.optimise(policy, np.random.default_rng([seed, 1]))
        gen.forget()  # solved in each route, not the kept plan of the same stream
        plans[every] = gen.generate(policy, np.random.default_rng([seed, 2]))
        plans[every, "timings"] = len(timed)
    old, new = plans[True], plans[False]
    assert new.ok and old.ok, (old.status, new.status)
    assert (
        plans[False, "timings"] == 2 < plans[True, "timings"]
    )  # once per plan, against once per finite start
    assert_array_equal(new.trajectory.x, old.trajectory.x)
    assert_array_equal(new.trajectory.t, old.trajectory.t)
    assert_array_equal(new.joint_path, old.joint_path)
    assert_array_equal(new.times, old.times)
    for r_old, r_new in ((results[True], results[False]), (old, new)):
        keep_old = {k: v for k, v in r_old.stats.items() if k not in _WALL_CLOCK}
        keep_new = {k: v for k, v in r_new.stats.items() if k not in _WALL_CLOCK}
        assert list(r_new.stats) == list(r_old.stats)  # the same record, in the same order
        assert repr(keep_new) == repr(
            keep_old
        )  # repr: every float to the last bit, and NaN equal to NaN
    assert_array_equal(results[False].plan_times, results[True].plan_times)
    assert_array_equal(results[False].times, results[True].times)
    assert_array_equal(results[False].q, results[True].q)


def test_kept_density_functions_evaluate_bitwise_as_fresh_builds(planar_policy, monkeypatch):
    import planners.density as pd

    view = planar_policy.view()
    t = np.linspace(0.0, 1.0, 30)
    pd._clear_memos()
    fresh = pd.build_knot_densities(view, t)
    built = {"n": 0}
    smooth_mask = pd.smooth_mask

    def counted(*args: Any) -> Any:
        built["n"] += 1
        return smooth_mask(*args)

    monkeypatch.setattr(pd, "smooth_mask", counted)
    pd._last_builds.clear()  # a new build of the same view: the functions come from the memo
    kept = pd.build_knot_densities(view, t)
    assert kept is not fresh and built["n"] == 0 and kept.function is fresh.function
    pd._clear_memos()
    again = pd.build_knot_densities(view, t)  # everything afresh, as before the memo
    assert built["n"] == 1 and again.function is not fresh.function
    assert again.key == kept.key and again.info == kept.info
    assert_array_equal(again.theta, kept.theta)
    x = np.random.default_rng(4).uniform(view.grid.lower, view.grid.upper, (200, 2))
    for k in (0, 7, 29):
        a = np.asarray(
            again.function(x.T, np.repeat(again.theta[:, k : k + 1], 200, axis=1))
        ).ravel()
        b = np.asarray(kept.function(x.T, np.repeat(kept.theta[:, k : k + 1], 200, axis=1))).ravel()
        assert_array_equal(a, b)
        assert np.any(a > 0)


def test_the_density_memo_keeps_a_few_views_and_only_the_same_settings(planar_policy, planar_demos):
    import planners.density as pd
    from negfb_control.policies import build_policy

    t = np.linspace(0.0, 1.0, 30)
    other = build_policy("poe", planar_demos).view()
    a = pd.build_knot_densities(planar_policy.view(), t)
    b = pd.build_knot_densities(other, t)
    assert pd.build_knot_densities(planar_policy.view(), t) is a  # planned in turn: both kept
    assert pd.build_knot_densities(other, t) is b
    assert (
        pd.build_knot_densities(other, t, mask_sigma=2.0) is not b
    )  # other settings: another build
    assert pd.build_knot_densities(other, np.linspace(0.0, 1.0, 31)) is not b


@pytest.mark.parametrize("seed", [0, 1])
def test_planar_plans_are_identical_to_plans_built_afresh(
    planar_scene, planar_policy, monkeypatch, seed
):
    """Every density, mask function and solver built anew per plan (the former route at a new view) gives the same path."""
    import planners.cartesian as cart
    import planners.density as pd
    from planners.generator import make_optimise_generator

    gen = make_optimise_generator(planar_scene, n_starts=3)
    fresh = []
    for _ in range(2):
        pd._clear_memos()
        cache = cart.SolverCache()
        monkeypatch.setattr(cart, "_CACHE", cache)
        gen.forget()  # solved, not the kept plan of the same stream
        fresh.append(gen.generate(planar_policy, np.random.default_rng([seed, 3])))
        assert cache.hits == 2  # built by the first start, fetched by the other two
    kept = []
    for _ in range(2):
        gen.forget()
        kept.append(gen.generate(planar_policy, np.random.default_rng([seed, 3])))
    assert fresh[0].ok, fresh[0].status
    for plan in fresh[1:] + kept:
        assert_array_equal(plan.trajectory.x, fresh[0].trajectory.x)
        assert_array_equal(plan.trajectory.t, fresh[0].trajectory.t)
        assert plan.stats["start_costs"] == fresh[0].stats["start_costs"]


def test_the_profile_times_a_plans_phases_and_leaves_the_library_as_it_was(
    planar_scene, planar_policy
):
    """benchmarks.profile_plan wraps what the generator calls for one plan, and unwraps it after."""
    import planners.cartesian as cart
    import planners.density as pd
    from benchmarks.profile_plan import PHASES, _one_plan, _summary, table
    from planners.generator import make_optimise_generator

    gen = make_optimise_generator(planar_scene, n_starts=3)
    build, get, solve = cart.build_knot_densities, cart._CACHE.get, gen.problem.solve
    one = _one_plan(planar_scene, gen, planar_policy, np.random.default_rng(0))
    assert one["calls"]["solve"] == one["calls"]["draw"] == one["calls"]["ipopt"] == 3
    assert one["ipopt_iterations"] > 0 and one["wall"]["ipopt_eval_nlp_hess_l"] > 0
    assert (
        one["wall"]["solve"] >= one["wall"]["ipopt"] and one["wall"]["total"] >= one["wall"]["plan"]
    )
    assert one["outcome"] in ("success", "collision", "missed_goal") and len(one["path_sha1"]) == 40
    assert cart.build_knot_densities is build is pd.build_knot_densities and cart._CACHE.get == get
    assert gen.problem.solve == solve and "solve" not in vars(gen.problem)
    results = {
        "cases": {"planar_2d": {"median": _summary([one]), "first_plan": one}},
        "phases": list(PHASES),
    }
    assert "ipopt_eval_nlp_hess_l" in table(results)
    from benchmarks.profile_plan import compare_table

    rows = {
        line.split(" | ")[0].lstrip("| "): line
        for line in compare_table(results, results).splitlines()
    }
    assert rows["plan"].endswith("| 1.00 |") and rows["ipopt"].count("| 1.00 |") == 1
    n = one["ipopt_iterations"]
    assert rows["IPOPT iterations (3 starts)"] == f"| IPOPT iterations (3 starts) | {n} | {n} | |"
