"""The optimise generator behind the loop's Generator protocol, and on the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from negfb_control.data import Trajectory
from negfb_control.interfaces import Generator
from negfb_control.policies import PolicyConfig, build_policy
from planners import forked, generator
from planners.cartesian import CartesianProblem, OptimiseConfig, OptimiseResult
from planners.generator import OptimiseGenerator, best_start, make_optimise_generator


def test_the_generator_satisfies_the_protocol_and_records_solver_stats(
    planar_scene, planar_demos, rng
):
    gen = make_optimise_generator(planar_scene)
    assert isinstance(gen, Generator) and isinstance(gen, OptimiseGenerator)
    policy = build_policy("poe", planar_demos)
    plan = gen.generate(policy, rng)
    assert plan.ok and plan.status == "ok"
    assert_allclose(plan.trajectory.x[0], planar_scene.start, atol=1e-6)
    assert_allclose(plan.trajectory.t, policy.times)
    for key in ("iterations", "solve_s", "cost", "success", "status"):
        assert key in plan.stats
    assert plan.stats["success"] is True


def test_the_same_seed_gives_the_same_path(planar_scene, planar_demos):
    policy = build_policy("poe", planar_demos)
    gen = make_optimise_generator(planar_scene)
    a = gen.generate(policy, np.random.default_rng(7)).trajectory.x
    gen.forget()  # solved again, not the kept plan
    b = gen.generate(policy, np.random.default_rng(7)).trajectory.x
    assert np.array_equal(a, b)  # what makes the kept plan of the next test the solve's


def test_the_same_view_and_stream_give_the_kept_plan_without_solving(
    planar_scene, planar_demos, monkeypatch
):
    policy = build_policy("poe", planar_demos)
    gen = make_optimise_generator(planar_scene)
    solves = []
    solve = gen._solve
    monkeypatch.setattr(gen, "_solve", lambda *a: solves.append(1) or solve(*a))
    rng = np.random.default_rng(7)
    first = gen.generate(policy, rng)
    after_first = rng.bit_generator.state
    assert len(solves) == 3 and generator.REUSED not in first.stats
    again_rng = np.random.default_rng(7)
    again = gen.generate(policy, again_rng)
    assert len(solves) == 3  # nothing solved
    assert again.stats[generator.REUSED] is True and again.status == first.status
    assert np.array_equal(again.trajectory.x, first.trajectory.x)
    assert again.trajectory is not first.trajectory  # a copy: the kept plan stays as it was
    assert again_rng.bit_generator.state == after_first  # the stream left where planning leaves it
    gen.generate(policy, np.random.default_rng(8))  # another stream: solved
    assert len(solves) == 6
    policy.add_failure(first.trajectory)  # the policy learned: a new view, solved
    gen.generate(policy, np.random.default_rng(8))
    assert len(solves) == 9


def test_warm_started_plans_are_never_reused(planar_scene, planar_demos):
    policy = build_policy("poe", planar_demos)
    gen = make_optimise_generator(planar_scene, OptimiseConfig(warm_start=True))
    gen.generate(policy, np.random.default_rng(7))
    assert generator.REUSED not in gen.generate(policy, np.random.default_rng(7)).stats


def test_warm_start_reuses_the_solution_while_the_policy_is_unchanged(
    planar_scene, planar_demos, rng
):
    policy = build_policy("poe", planar_demos)
    gen = make_optimise_generator(planar_scene, OptimiseConfig(warm_start=True))
    first = gen.optimise(policy, rng)
    again = gen.optimise(policy, rng)
    assert first.stats["initial_guess"] == "sample" and again.stats["initial_guess"] == "previous"
    assert_allclose(again.x, first.x, atol=1e-4)  # it starts at the optimum and stays there
    policy.add_failure(Trajectory(first.t, first.x))  # the policy changes: draw afresh
    assert gen.optimise(policy, rng).stats["initial_guess"] == "sample"


def test_more_starts_keep_the_lowest_cost_and_never_a_worse_one_than_the_first(
    planar_scene, planar_demos
):
    policy = build_policy("poe", planar_demos)
    one = make_optimise_generator(planar_scene, n_starts=1).optimise(
        policy, np.random.default_rng(3)
    )
    three = make_optimise_generator(planar_scene, n_starts=3).optimise(
        policy, np.random.default_rng(3)
    )
    assert one.stats["n_starts"] == 1 and three.stats["n_starts"] == 3
    costs = three.stats["start_costs"]
    assert len(costs) == 3 and costs[0] == pytest.approx(
        one.cost, rel=1e-9
    )  # the first draw is K = 1's
    assert three.cost == min(costs) and three.stats["chosen_start"] == int(np.argmin(costs))
    assert three.cost <= one.cost


def _result(success, cost, finite=True):
    x = np.zeros((3, 2)) if finite else np.full((3, 2), np.nan)
    return OptimiseResult(
        success,
        "ok" if success else "Maximum_Iterations_Exceeded",
        x,
        np.linspace(0, 1, 3),
        cost,
        1,
        0.0,
        0.0,
        x,
    )


def test_best_start_prefers_a_converged_finite_solve_then_the_lowest_cost():
    finite = CartesianProblem(np.zeros(2), np.ones(2), OptimiseConfig()).finite
    assert best_start([_result(False, 0.1), _result(True, 0.9), _result(True, 0.5)], finite) == 2
    assert best_start([_result(True, 0.5, finite=False), _result(True, 0.7)], finite) == 1
    assert (
        best_start([_result(False, 0.4), _result(False, float("nan")), _result(False, 0.2)], finite)
        == 2
    )
    assert (
        best_start([_result(True, 0.5), _result(True, 0.5)], finite) == 0
    )  # a tie keeps the first


def test_starts_must_be_a_whole_number_of_at_least_one():
    for bad in (0, -1, 2.5):
        with pytest.raises(ValueError, match="n_starts"):
            OptimiseConfig(n_starts=bad)


class _NanProblem(CartesianProblem):
    """A solve that ends in NaN (as IPOPT's last iterate can), to see what the generator hands on."""

    def solve(self, view, guess):
        t = np.linspace(0, 1, 5)
        x = np.full((5, 2), np.nan)
        return OptimiseResult(False, "nan", x, t, float("nan"), 3, 0.01, 0.01, x)


def test_a_nan_solution_becomes_a_plan_without_trajectory(planar_scene, planar_demos, rng):
    for unconverged in ("execute", "discard"):
        problem = _NanProblem(
            planar_scene.start, planar_scene.goal, OptimiseConfig(unconverged=unconverged)
        )
        plan = OptimiseGenerator(problem).generate(build_policy("poe", planar_demos), rng)
        assert plan.trajectory is None and not plan.ok
        assert plan.status == "nan" and plan.stats["iterations"] == 3


def test_optimise_on_the_command_line_records_the_solver_statistics(
    tmp_path, capsys, planar_scene_file
):
    from negfb import main

    out = tmp_path / "run"
    code = main(
        [
            "feedback",
            "--scene",
            str(planar_scene_file),
            "--method",
            "poe",
            "--generator",
            "optimise",
            "--n-demos",
            "2",
            "--cycles",
            "1",
            "--trials",
            "2",
            "--quiet",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    assert "success rate" in capsys.readouterr().out
    records = [json.loads(line) for line in (out / "cycles.jsonl").read_text().splitlines()]
    assert len(records) == 4
    for r in records:
        g = r["generator"]
        assert g["generator"] == "optimise"
        assert (
            g["iterations"] >= 1
            and g["solve_s"] > 0
            and "cost" in g
            and isinstance(g["status"], str)
        )


def test_every_method_runs_through_the_generator(planar_scene, planar_demos, rng):
    gen = make_optimise_generator(planar_scene)
    for method in ("poe", "moe", "nw", "none"):
        policy = build_policy(method, planar_demos, PolicyConfig(n_cells=32))
        plan = gen.generate(policy, rng)
        assert plan.ok, (method, plan.status)


@pytest.mark.skipif(not forked.can_fork(), reason="forks on Linux only")
def test_starts_shared_with_forked_processes_give_the_loops_plan_in_every_bit(
    planar_scene, planar_demos, watched_forks
):
    """Three starts, the last two in a forked child beside the parent: the same draws, solves,
    choice and path as all three in this process."""
    policy = build_policy("poe", planar_demos)
    policy.add_failure(
        make_optimise_generator(planar_scene, n_starts=1)
        .generate(policy, np.random.default_rng(5))
        .trajectory
    )
    plans = {}
    for processes in (1, 2):
        gen = make_optimise_generator(planar_scene, n_starts=3)
        gen.processes = processes
        assert gen.start_processes() == processes
        plans[processes] = gen.generate(policy, np.random.default_rng(11))
    one, two = plans[1], plans[2]
    # one child, for the last start (the first two ran here)
    assert len(watched_forks["forks"]) == 1
    assert watched_forks["answers"][0] is not None  # the child's results, not its share again
    assert one.status == two.status == "ok"
    assert np.array_equal(one.trajectory.x, two.trajectory.x)
    for key in ("start_costs", "chosen_start", "cost", "iterations", "n_starts"):
        assert one.stats[key] == two.stats[key], key


def test_the_processes_of_a_plan_are_a_whole_number_of_at_least_one(planar_scene):
    problem = make_optimise_generator(planar_scene).problem
    for bad in (0, -1, 1.5, "2"):
        with pytest.raises(ValueError, match="processes must be a whole number"):
            OptimiseGenerator(problem, processes=bad)  # type: ignore[arg-type]


def test_quick_starts_stay_in_this_process(planar_scene, planar_demos, monkeypatch):
    """A first start quicker than FORK_MIN_START_S: a fork would cost more than it gains."""
    forks = []
    monkeypatch.setattr(forked, "_fork", lambda *a: forks.append(1))  # never called
    monkeypatch.setattr(generator, "FORK_MIN_START_S", 3600.0)
    gen = make_optimise_generator(planar_scene, n_starts=3)
    gen.processes = 2
    plan = gen.generate(build_policy("poe", planar_demos), np.random.default_rng(2))
    assert plan.ok and plan.stats["n_starts"] == 3 and forks == []
