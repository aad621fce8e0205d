"""What a failure teaches: a collision does; a fault of the controller, link or limits does not."""

from __future__ import annotations

import numpy as np
import pytest

from negfb_control.feedback import run_cycle
from negfb_control.interfaces import NON_TEACHING_FAULTS, Outcome, Plan
from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.sampling import SampleGenerator

SMALL = PolicyConfig(n_steps=30, n_cells=24, n_components=4)


class Says:
    """An executor that returns one fixed outcome."""

    def __init__(self, outcome: Outcome) -> None:
        self.outcome = outcome

    def execute(self, plan: Plan) -> Outcome:
        return self.outcome


def _cycle(demos, outcome: Outcome) -> tuple[int, int, dict]:
    policy = build_policy("poe", demos, SMALL, 0)
    before = policy.version
    record, plan, _ = run_cycle(
        policy, SampleGenerator(np.zeros(2)), Says(outcome), np.random.default_rng(0), 0
    )
    assert plan.ok
    return before, policy.version, record.feedback


def test_a_torque_limit_reflex_leaves_the_policy_unchanged(demos):
    fault = Outcome(
        "execution_failed", {"kind": "torque_limit", "joint": "panda_joint2", "reason": "87 N m"}
    )
    before, after, feedback = _cycle(demos, fault)
    assert after == before and feedback == {} and not fault.teaches


def test_a_collision_teaches(demos):
    hit = Outcome("collision", {"obstacle": "box", "sample": 10})
    before, after, feedback = _cycle(demos, hit)
    assert after == before + 1 and feedback and hit.teaches


@pytest.mark.parametrize("kind", sorted(NON_TEACHING_FAULTS))
def test_no_fault_of_the_controller_link_or_limits_teaches(kind):
    assert not Outcome("execution_failed", {"kind": kind}).teaches


def test_what_teaches_by_status():
    # a path the arm cannot reach (IK or position limits of the FCL check, no fault kind) teaches
    assert Outcome("execution_failed", {"reason": "joint 4 outside its limits"}).teaches
    assert Outcome("collision").teaches
    for status in ("success", "missed_goal", "generator_failed"):
        assert not Outcome(status).teaches
