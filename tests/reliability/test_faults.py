"""Faults become recorded outcomes, and the loop goes on."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from negfb_control.experts import AvoidanceExpert
from negfb_control.feedback import run_cycle
from negfb_control.interfaces import Outcome, Plan
from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.sampling import SampleGenerator
from tests.conftest import ambiguous_demos

SMALL = PolicyConfig(n_steps=20, n_cells=16, n_components=3)


class ZeroEverywhere(AvoidanceExpert):
    """A factor that removes all mass: the product underflows to zero at every phase."""

    def factor(self, t, points, mu):  # noqa: ANN001, ANN201
        return np.zeros((len(t), len(points)))


class FailingGenerator:
    def generate(self, policy, rng):  # noqa: ANN001, ANN201
        return Plan(None, status="Infeasible_Problem_Detected", stats={"iterations": 3000})


class Always:
    def __init__(self, status: str) -> None:
        self.status = status

    def execute(self, plan: Plan) -> Outcome:
        return Outcome(self.status)


def test_underflowing_density_falls_back_to_uniform_and_is_counted(rng):
    policy = build_policy("poe", ambiguous_demos(rng, 1), SMALL, 0)
    # no selection: a demonstration given as the failure lies in protected cells throughout
    template = build_policy("poe", ambiguous_demos(rng, 1), replace(SMALL, selection="none"), 0)
    template.add_failure(ambiguous_demos(rng, 1).demos[0])
    e = template.factors[0]
    policy.add_factor(ZeroEverywhere(e.gmm, e.peak, e.beta))
    grid = policy.density_grid()
    np.testing.assert_allclose(grid, 1.0 / grid.shape[1])
    assert policy.underflow_rows == SMALL.n_steps
    record, plan, outcome = run_cycle(
        policy, SampleGenerator(np.zeros(2)), Always("collision"), rng, 0
    )
    assert plan.ok and record.status == "collision"  # still draws a path, and learns from it


def test_a_failed_solve_is_a_recorded_outcome_not_an_exception(rng):
    policy = build_policy("poe", ambiguous_demos(rng, 1), SMALL, 0)
    executor_sees_nothing = Always("success")

    class Judge:
        def execute(self, plan: Plan) -> Outcome:
            return (
                Outcome("generator_failed", {"status": plan.status})
                if not plan.ok
                else executor_sees_nothing.execute(plan)
            )

    record, _, _ = run_cycle(policy, FailingGenerator(), Judge(), rng, 0)
    assert (
        record.status == "generator_failed"
        and record.where["status"] == "Infeasible_Problem_Detected"
    )
    assert record.feedback == {}  # nothing to learn from: the policy is unchanged
    assert policy.factors == []
