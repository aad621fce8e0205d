"""The human judge, with scripted answers and a stand-in executor."""

from __future__ import annotations

import numpy as np
import pytest

from negfb_control.data import Trajectory
from negfb_control.interfaces import Outcome, Plan
from sims.judge import HumanJudgeExecutor, parse_phase_range


class _Fixed:
    def __init__(self, outcome: Outcome) -> None:
        self.outcome = outcome

    def execute(self, plan: Plan) -> Outcome:
        return self.outcome


def _plan(n: int = 11) -> Plan:
    t = np.linspace(0, 1, n)
    return Plan(Trajectory(t, np.zeros((n, 3))))


def _judge(outcome: Outcome, answers: list[str]):
    said: list[str] = []
    it = iter(answers)
    return HumanJudgeExecutor(
        _Fixed(outcome), ask=lambda _: next(it), say=said.append, write_html=False
    ), said


def test_phase_range():
    assert parse_phase_range("", 11) is None
    assert parse_phase_range("0.2-0.5", 11) == (2, 6)
    assert parse_phase_range("0-1", 11) == (0, 11)
    for bad in ("0.5", "0.6-0.2", "x-y", "0-1.5"):
        with pytest.raises(ValueError):
            parse_phase_range(bad, 11)


def test_person_overrules_a_success_and_names_the_part():
    judge, said = _judge(
        Outcome("success", details={"recording": "r.npz"}), ["maybe", "n", "0.9-0.2", "0.3-0.6"]
    )
    out = judge.execute(_plan())
    assert out.status == "execution_failed" and out.manual_range == (3, 7)
    assert "manual_range" not in out.where  # the learning instruction is a field, not a place
    assert out.details["auto_status"] == "success" and out.where["judge"] == "human"
    assert any("y or n" in s for s in said)


def test_person_accepts_a_collision():
    judge, _ = _judge(
        Outcome("collision", {"body": "panda_hand"}, details={"recording": "r.npz"}), ["y"]
    )
    out = judge.execute(_plan())
    assert out.success and out.details["auto_status"] == "collision" and out.manual_range is None


def test_failure_without_a_part_keeps_the_automatic_status():
    judge, _ = _judge(
        Outcome("collision", {"body": "cube"}, details={"recording": "r.npz"}), ["no", ""]
    )
    out = judge.execute(_plan())
    assert (
        out.status == "collision" and out.manual_range is None and "manual_range" not in out.where
    )
    assert out.where == {"body": "cube", "judge": "human"}
