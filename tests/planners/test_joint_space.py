"""The Franka's joint-space optimiser: endpoints, limits, grasp, timing, and its gradient."""

from __future__ import annotations

import sys

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from negfb_control.data import Trajectory
from negfb_control.policies import build_policy
from planners.compiled import find_compiler
from planners.generator import make_optimise_generator
from planners.joint_space import joint_space_problems, time_path

ENDPOINT_TOL = 1e-6  # m, the required accuracy at start and goal


@pytest.fixture(scope="module")
def franka():
    from models.franka.demos import generate_franka_demos
    from models.franka.task import load_franka_task

    scene, _ = load_franka_task()
    demos = generate_franka_demos(scene, 1, np.random.default_rng(3))  # left, right, over
    policy = build_policy("poe", demos)
    mean, _ = policy.positive.conditional(policy.times).moment()
    policy.add_failure(Trajectory(policy.times, mean))  # the mean runs into the box
    return scene, policy, make_optimise_generator(scene, problem_factory=joint_space_problems)


@pytest.fixture(scope="module")
def solved(franka):
    scene, policy, gen = franka
    result = gen.optimise(policy, np.random.default_rng(0))
    plan = gen.generate(policy, np.random.default_rng(0))
    return result, plan


def test_time_path_is_within_the_pandas_limits_and_the_demonstrations_pace(rng):
    from models.franka.robot import READY_Q
    from models.franka.timing import validate_timed_path

    q = READY_Q + np.cumsum(rng.normal(0, 0.02, (40, 7)), axis=0)
    times, T, info = time_path(q, fraction=0.8, min_duration=0.1)
    assert validate_timed_path(q, times) is None and info["timing_violation"] is None
    assert times[0] == 0 and times[-1] == pytest.approx(T) and np.all(np.diff(times) > 0)
    assert info["toppra_s"] <= T
    slow, T_slow, _ = time_path(q, fraction=0.8, min_duration=3 * T)
    assert T_slow == pytest.approx(3 * T) and validate_timed_path(q, slow) is None


@pytest.mark.slow  # the Panda, three verified demonstrations and one solve: about 10 s
def test_joint_path_keeps_start_goal_limits_and_the_grasp(franka, solved):
    scene, _, gen = franka
    result, _ = solved
    opt = gen.problem
    assert result.success, result.status
    assert_allclose(result.q[0], opt.q_start, atol=0)
    assert_allclose(opt.tool_positions(result.q[:1])[0], scene.start, atol=ENDPOINT_TOL)
    assert_allclose(opt.tool_positions(result.q[-1:])[0], scene.goal, atol=ENDPOINT_TOL)
    lim = opt.limits
    assert np.all(result.q >= lim.lower) and np.all(result.q <= lim.upper)
    from models.franka.timing import validate_timed_path

    _, plan = solved
    assert validate_timed_path(plan.joint_path, plan.times) is None  # what the executor runs
    assert result.stats["timing_violation"] is None and np.all(np.diff(result.times) > 0)
    # the grasp orientation is kept (a cost, not a constraint): within a few degrees
    from models.franka.fk import forward_kinematics

    for q in result.q[::7]:
        R = forward_kinematics(opt.model, q)[:3, :3]
        angle = np.arccos(np.clip((np.trace(opt.task.R_WT.T @ R) - 1) / 2, -1, 1))
        assert angle < np.radians(5.0)
    assert result.iterations > 0


@pytest.mark.slow  # the Panda, three verified demonstrations and one solve: about 10 s
def test_plan_is_at_the_policys_phases_with_times_in_seconds(franka, solved):
    _, policy, gen = franka
    _, plan = solved
    assert plan.status == "ok"
    n = len(policy.times)
    assert (
        plan.trajectory.x.shape == (n, 3)
        and plan.joint_path.shape == (n, 7)
        and plan.times.shape == (n,)
    )
    assert_allclose(plan.trajectory.t, policy.times)
    assert_allclose(plan.trajectory.x, gen.problem.tool_positions(plan.joint_path), atol=1e-12)
    assert plan.times[-1] == pytest.approx(plan.stats["duration_s"])
    for key in ("iterations", "solve_s", "cost", "success"):
        assert key in plan.stats


@pytest.mark.slow  # the Panda, three verified demonstrations and one solve: about 10 s
def test_joint_cost_gradient_agrees_with_finite_differences(franka, solved, rng):
    _, policy, gen = franka
    result, _ = solved
    J, z0 = gen.problem.cost_function(policy.view(), result.q)
    z = ca.MX.sym("z", z0.size)
    grad = ca.Function("g", [z], [ca.gradient(J(z), z)])
    g = np.asarray(grad(z0)).ravel()
    h = 1e-6  # central differences along random directions
    for _ in range(5):
        u = rng.normal(size=z0.size)
        u /= np.linalg.norm(u)
        fd = (float(J(z0 + h * u)) - float(J(z0 - h * u))) / (2 * h)
        assert fd == pytest.approx(float(g @ u), rel=1e-5, abs=1e-7)


@pytest.mark.slow  # the Panda, three verified demonstrations and one solve: about 10 s
def test_the_check_judges_the_plan(franka, solved):
    from models.franka.executor import FrankaCheckExecutor

    scene, _, _ = franka
    _, plan = solved
    outcome = FrankaCheckExecutor(scene).execute(plan)
    assert outcome.status in ("success", "collision", "missed_goal")
    assert outcome.status != "missed_goal"  # the goal is a constraint


def test_the_nlp_expanded_to_scalars_gives_the_same_plan_in_every_bit(franka):
    """Why the knot-wise NLP is not expanded by default: expanded, it builds several times
    slower, and plans the same path, times and cost (one start)."""
    from dataclasses import replace

    from planners.joint_space import FRANKA_OPTIMISE_CONFIG

    scene, policy, _ = franka
    plans = []
    for expand in (None, True):  # the settings are part of the built solver's key: two builds
        plans.append(
            make_optimise_generator(
                scene,
                replace(FRANKA_OPTIMISE_CONFIG, expand=expand),
                n_starts=1,
                problem_factory=joint_space_problems,
            ).generate(policy, np.random.default_rng(4))
        )
    as_is, expanded = plans
    assert as_is.status == expanded.status == "ok"
    for name in ("joint_path", "times"):
        assert np.array_equal(getattr(as_is, name), getattr(expanded, name))
    assert as_is.stats["cost"] == expanded.stats["cost"]


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")
def test_the_compiled_knot_functions_give_the_same_plan_in_every_bit(franka, tmp_path):
    """The Franka's knot gradient and Hessian compiled: the plan's joint path, times and cost are
    the virtual machine's (one start, about 4 s of the compiler's CPU)."""
    from dataclasses import replace

    from planners.joint_space import FRANKA_OPTIMISE_CONFIG

    scene, policy, _ = franka
    plans = [
        make_optimise_generator(
            scene,
            replace(FRANKA_OPTIMISE_CONFIG, compile=c, compile_dir=str(tmp_path)),
            n_starts=1,
            problem_factory=joint_space_problems,
        ).generate(policy, np.random.default_rng(4))
        for c in (False, True)
    ]
    assert list(tmp_path.glob("*.so"))  # compiled, not the virtual machine twice
    vm, fast = plans
    assert vm.status == fast.status == "ok"
    for name in ("joint_path", "times"):
        assert np.array_equal(getattr(vm, name), getattr(fast, name))
    assert np.array_equal(vm.trajectory.x, fast.trajectory.x)
    assert vm.stats["cost"] == fast.stats["cost"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forks on Linux only")
def test_the_franka_starts_in_forked_processes_give_the_loops_plan_in_every_bit(
    franka, watched_forks
):
    """The IK guesses and solves of starts 2 and 3 in a child: the plan's joint path, times, tool
    path and choice are those of the three starts in this process."""
    scene, policy, _ = franka
    plans = []
    for processes in (1, 2):
        gen = make_optimise_generator(scene, n_starts=3, problem_factory=joint_space_problems)
        gen.processes = processes
        plans.append(gen.generate(policy, np.random.default_rng(6)))
    one, two = plans
    # one child, for the last start (the first two ran here)
    assert len(watched_forks["forks"]) == 1
    assert watched_forks["answers"][0] is not None  # the child's results, not its share again
    assert one.status == two.status == "ok"
    for name in ("joint_path", "times"):
        assert np.array_equal(getattr(one, name), getattr(two, name))
    assert np.array_equal(one.trajectory.x, two.trajectory.x)
    for key in ("start_costs", "chosen_start", "cost", "iterations", "ik_status"):
        assert one.stats[key] == two.stats[key], key
