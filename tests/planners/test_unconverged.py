"""IPOPT non-convergence forced on purpose: ``max_iter=1`` ends every solve at
``Maximum_Iterations_Exceeded``. The status is in the record; by default
(``unconverged="discard"``) the cycle is ``generator_failed``, nothing is learned, and the
loop goes on to its next cycle; with ``unconverged="execute"`` the last iterate is judged."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from negfb_control.feedback import learn_until_success, run_cycle
from negfb_control.policies import build_policy
from planners.cartesian import OptimiseConfig
from planners.generator import make_optimise_generator

MAX_ITER = "Maximum_Iterations_Exceeded"


@pytest.fixture
def checker(planar_scene):
    from sims.planar import PointCheckExecutor

    return PointCheckExecutor(planar_scene)


def test_an_unconverged_solve_is_executed_when_asked_with_its_status_recorded(
    planar_scene, planar_demos, checker, rng
):
    policy = build_policy("poe", planar_demos)
    gen = make_optimise_generator(planar_scene, OptimiseConfig(max_iter=1, unconverged="execute"))
    record, plan, outcome = run_cycle(policy, gen, checker, rng, 0)
    assert plan.ok and plan.status == MAX_ITER  # the last iterate, judged by the checker
    assert record.generator["ipopt_status"] == MAX_ITER and record.generator["iterations"] == 1
    assert record.generator["success"] is False and outcome.status != "generator_failed"


def test_an_unconverged_solve_is_generator_failed_by_default_and_nothing_is_learned(
    planar_scene, planar_demos, checker, rng
):
    policy = build_policy("poe", planar_demos)
    gen = make_optimise_generator(planar_scene, OptimiseConfig(max_iter=1))
    result = learn_until_success(policy, gen, checker, rng, max_cycles=2)
    assert not result.success and [r.cycle for r in result.records] == [0, 1, 2]  # the loop went on
    for r in result.records:
        assert r.status == "generator_failed" and r.where == {"status": MAX_ITER}
        assert r.generator["ipopt_status"] == MAX_ITER and r.feedback == {}
    assert policy.factors == [] and policy.n_failures == 0


def test_a_run_records_the_status_in_cycles_jsonl(planar_scene, planar_demos, checker, tmp_path):
    """Through ``run_experiment``, as ``negfb feedback --generator optimise`` runs it."""
    from negfb_control.runs.config import ExperimentConfig
    from negfb_control.runs.execute import run_experiment

    config = ExperimentConfig(n_demos=2, cycles=1, trials=2, generator="optimise")
    make_gen = functools.partial(
        make_optimise_generator, planar_scene, OptimiseConfig(max_iter=1, unconverged="discard")
    )
    results = run_experiment(config, planar_demos, make_gen, lambda: checker, tmp_path)
    assert results["success_rate"] == [0.0, 0.0]
    assert results["outcomes"] == [{"generator_failed": 2}, {"generator_failed": 2}]
    assert results["plans"] == {MAX_ITER: 4}  # what a table reports as solves without a plan
    from negfb.experiment_cmd import plans_note

    assert "PoE 4 of 4 (4 Maximum_Iterations_Exceeded)" in plans_note([("PoE", results)])
    lines = [json.loads(line) for line in (tmp_path / "cycles.jsonl").read_text().splitlines()]
    assert len(lines) == 4
    assert all(
        r["outcome"] == "generator_failed" and r["generator"]["ipopt_status"] == MAX_ITER
        for r in lines
    )
    assert all(r["feedback"] == {} for r in lines)


def test_unconverged_must_be_execute_or_discard():
    with pytest.raises(ValueError, match="unconverged"):
        OptimiseConfig(unconverged="ignore")


@pytest.mark.slow  # the Panda, three verified demonstrations and one joint-space build: about 10 s
def test_the_franka_generator_discards_an_unconverged_solve(rng):
    from models.franka.demos import generate_franka_demos
    from models.franka.executor import FrankaCheckExecutor
    from models.franka.task import load_franka_task
    from planners.generator import make_optimise_generator
    from planners.joint_space import joint_space_problems

    scene, _ = load_franka_task()
    policy = build_policy("poe", generate_franka_demos(scene, 1, np.random.default_rng(3)))
    gen = make_optimise_generator(
        scene,
        OptimiseConfig(smoothness=1e-4, max_iter=1, unconverged="discard"),
        problem_factory=joint_space_problems,
    )
    record, plan, _ = run_cycle(policy, gen, FrankaCheckExecutor(scene), rng, 0)
    assert plan.trajectory is None and plan.status == MAX_ITER
    assert record.status == "generator_failed" and record.where == {"status": MAX_ITER}
    assert record.generator["iterations"] == 1 and record.feedback == {} and policy.factors == []
