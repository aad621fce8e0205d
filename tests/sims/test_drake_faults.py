"""Injected Drake faults: a plan the motors cannot follow, absurd impedance
gains and a too-large time step each end the simulation as a recorded
``execution_failed`` outcome naming the fault, and the feedback loop goes on.

The faults are real: the plan, the gains or the time step go in through the executor's
ordinary inputs, and the executor's own checks find them. Each simulated run stops at the
fault, before the run's scheduled end. The plans here break the Panda's limits on
purpose (too fast, or cut short mid-motion), so the limit validation, which would refuse
them before simulating (the last tests), is turned off (``validate_limits=False``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from negfb_control.interfaces import Plan

pytestmark = pytest.mark.drake

PANDA_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)


def _executor(franka_scene, **config):
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor

    config.setdefault("validate_limits", False)
    return make_drake_executor(franka_scene, DrakeExecutorConfig(**config))


def _scene_config(**impedance_or_scene):
    from sims.drake_scene import DrakeSceneConfig
    from sims.impedance import ImpedanceConfig

    imp = {k: v for k, v in impedance_or_scene.items() if k.endswith("stiffness")}
    rest = {k: v for k, v in impedance_or_scene.items() if k not in imp}
    return DrakeSceneConfig(impedance=ImpedanceConfig(**imp), **rest)


@pytest.fixture(scope="module")
def left(demo_paths):
    """The verified 'left' demonstration: joint path (n, 7) and times from 0 (s)."""
    i = demo_paths.demos.labels.index("left")
    t = demo_paths.times[i]
    return demo_paths.joint_paths[i][:, :7], t - t[0]


def _start(left, fraction=0.125):
    """The demonstration's first ``fraction``: a short motion (about 0.7 s)."""
    q, t = left
    n = max(3, int(len(t) * fraction))
    return Plan(None, joint_path=q[:n], times=t[:n])


def _full_run_time(ex, plan) -> float:
    """Simulated time of a run that no fault stops: the plan, the hold, then the settling."""
    return float(plan.times[-1]) + ex.config.hold_time + ex.config.settle_time


def _assert_fault(out, kind, ex, plan):
    assert out.status == "execution_failed", out
    w = out.where
    assert w["kind"] == kind and isinstance(w["reason"], str) and w["reason"]
    assert out.details["drake"] == "simulated"
    # The fault stopped the run before its scheduled end. Not a tighter bound: when a
    # divergence crosses its threshold depends on the floating-point path, which differs
    # between CPUs and BLAS kernels (1.04 s on one AMD machine against under 1 s on an Intel
    # one for the same 0.7 s plan). The margin is 0.1 s of the 0.6 s of hold and settling,
    # ten control periods at the coarsest step used here.
    assert out.details["sim_time_s"] < _full_run_time(ex, plan) - 0.1
    json.dumps(out.where)  # recorded as it is


def test_a_plan_too_fast_for_the_motors_is_a_torque_limit_fault(scene, left):
    """The whole demonstration in 0.3 s instead of about 5: the FCL pre-check passes (the
    path is clear), but the impedance law asks for more than the Panda's torques."""
    q, t = left
    ex = _executor(scene)
    plan = Plan(None, joint_path=q, times=t * 0.3 / t[-1])
    out = ex.execute(plan)
    _assert_fault(out, "torque_limit", ex, plan)
    w = out.where
    assert out.details["fcl_status"] == "success"
    assert w["joint"].startswith("panda_joint") and w["limit_Nm"] in PANDA_LIMITS
    assert w["demanded_Nm"] > w["limit_Nm"] and w["joint"] in w["reason"] and "limit" in w["reason"]
    torque = out.details["torque"]
    assert torque["max_ratio"] == pytest.approx(w["ratio"]) and torque["max_ratio"] > 1.0
    assert torque["clipped_ticks"] >= 1 and torque["first_excess"]["limit"] in PANDA_LIMITS


def test_absurd_impedance_gains_exceed_the_torque_limits(scene, left):
    """250 times the default stiffness (1e5 N/m, 1e4 N m/rad) on a short, gentle motion."""
    ex = _executor(
        scene,
        precheck=False,
        scene=_scene_config(translational_stiffness=1e5, rotational_stiffness=1e4),
    )
    assert list(ex.simulator.controller.torque_limits) == list(PANDA_LIMITS)
    plan = _start(left)
    out = ex.execute(plan)
    _assert_fault(out, "torque_limit", ex, plan)
    assert out.where["demanded_Nm"] > out.where["limit_Nm"]


@pytest.mark.parametrize("bound", ["speed", "tool_error"])
def test_a_too_large_time_step_diverges(scene, left, bound):
    """A 10 ms plant and control step (ten times the Franka's 1 kHz): the arm oscillates out
    of control. The torque check is off (clipping only recorded), so that the divergence
    check is what stops it: by joint speed, or (speed bound lifted) by the tool error."""
    extra = {} if bound == "speed" else {"max_speed_ratio": 1e6}
    ex = _executor(
        scene,
        precheck=False,
        max_torque_ratio=None,
        scene=_scene_config(time_step=0.01, control_period=0.01),
        **extra,
    )
    # Half the demonstration (a 2.4 s plan, 3.0 s with hold and settling): the oscillation
    # grows from the first steps and crossed the tool-error bound at 0.56 s, inside the
    # motion. With an eighth (0.54 s, 1.14 s in all) it crossed during the settling, at
    # under 1 s on one CPU and 1.04 s on another, too close to the end to tell a stop from a run.
    plan = _start(left, fraction=0.5)
    out = ex.execute(plan)
    _assert_fault(out, "diverged", ex, plan)
    w = out.where
    if bound == "speed":
        assert w["speed"] > w["bound"] and w["joint"] in w["reason"]
    else:
        assert w["tool_error"] > ex.config.max_tool_error and "reference" in w["reason"]
    assert out.details["torque"]["clipped_ticks"] >= 1  # recorded, not judged: the law was clipped


def test_a_short_verified_motion_is_no_fault(scene, left):
    """The same short motion with the default gains and step: no fault, no clipping (the
    run misses the goal only because it stops a seventh of the way)."""
    ex = _executor(scene, precheck=False)
    out = ex.execute(_start(left))
    assert out.status == "missed_goal", out
    torque = out.details["torque"]
    assert (
        torque["max_ratio"] < 1.0
        and torque["clipped_ticks"] == 0
        and torque["first_excess"] is None
    )


def test_the_loop_records_the_fault_and_goes_on(scene, left):
    """Every cycle's plan is too fast: each becomes a recorded fault, none raises, and the
    loop runs all its cycles (nothing to learn: the plan has no Cartesian trajectory)."""
    from negfb_control.feedback import learn_until_success
    from negfb_control.policies import PolicyConfig, build_policy
    from tests.conftest import ambiguous_demos

    q, t = left

    class TooFast:
        def generate(self, policy, rng):  # noqa: ANN001, ANN202
            return Plan(None, joint_path=q, times=t * 0.3 / t[-1])

    policy = build_policy(
        "poe",
        ambiguous_demos(np.random.default_rng(0), 1),
        PolicyConfig(n_steps=20, n_cells=16, n_components=3),
        0,
    )
    result = learn_until_success(
        policy, TooFast(), _executor(scene), np.random.default_rng(0), max_cycles=2
    )
    assert not result.success and [r.cycle for r in result.records] == [0, 1, 2]
    for r in result.records:
        assert r.status == "execution_failed" and r.where["kind"] == "torque_limit"
        assert r.details["torque"]["max_ratio"] > 1.0
        json.dumps(r.to_json())
    assert policy.factors == []


def test_a_plan_too_fast_for_the_limits_is_timed_again_within_them(scene, left):
    """With the validation on, the too-fast plan (0.3 s) is not refused: its own times break
    a limit, so it is timed again within the Panda's limits, no faster than the task's
    duration, and the first violation of the original timing is kept."""
    from models.franka.timing import validate_timed_path

    q, t = left
    ex = _executor(scene, validate_limits=True)
    q2, times, note = ex.validator.within_limits(q, t * 0.3 / t[-1])
    assert (
        note is not None
        and note["given_duration_s"] == pytest.approx(0.3)
        and "limit" in note["reason"]
    )
    assert times[-1] >= ex.arm.task.duration and note["duration_s"] == pytest.approx(times[-1])
    assert (
        validate_timed_path(
            q2, times, model=ex.arm.model, finger_opening=ex.arm.task.finger_opening
        )
        is None
    )
    assert (
        ex.validator.within_limits(q2, times)[2] is None
    )  # a timing within the limits is kept as it is


def test_a_plan_beyond_the_joint_range_is_refused_and_teaches_nothing(scene, left):
    """A path no timing can fix (joint 4 past its upper position limit) is refused before
    Drake runs: the outcome names the joint, quantity, time, value and limit, and no policy
    learns from it."""
    from models.franka.limits import PANDA_LIMITS as TABLE

    q, t = left
    q = q.copy()
    s = np.linspace(0.0, 1.0, len(q))  # a smooth bump that takes joint 4 5 cm past its upper limit
    q[:, 3] += (TABLE.upper[3] + 0.05 - q[:, 3].min()) * np.sin(np.pi * s) ** 2
    assert q[:, 3].max() > TABLE.upper[3] + 0.04
    # (the FCL pre-check would stop it first, as a joint-limit failure: off, to reach the validator)
    out = _executor(scene, validate_limits=True, precheck=False).execute(
        Plan(None, joint_path=q, times=t)
    )
    assert out.status == "execution_failed" and out.details["drake"] == "refused"
    w = out.where
    assert (
        w["kind"] == "plan_limits" and w["joint"] == "panda_joint4" and "position" in w["quantity"]
    )
    assert w["limit"] == TABLE.upper[3] and w["value"] > w["limit"] and w["joint"] in w["reason"]
    assert not out.teaches
