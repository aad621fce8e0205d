"""The negative-feedback loop: the paper's Algorithm 1 over small Protocols.

    generate a trajectory from the policy
    while it is not successful:
        select the failed region, learn an avoidance expert from that ONE trajectory,
        multiply it in (PoE; or the baselines' update), generate again

``run_cycle`` is one pass (generate, execute, feed back on failure) and returns the
record the run log stores; ``learn_until_success`` is Algorithm 1 itself, stopping on the
first success or after ``max_cycles`` feedback steps.

What a failure teaches (:attr:`negfb_control.interfaces.Outcome.teaches`): a collision, and a
plan the robot could not execute along that path (out of its reach or its joint position
limits), teach the policy to avoid that path. A fault of the controller, the link or the
limits (:data:`negfb_control.interfaces.NON_TEACHING_FAULTS`: a torque-limit reflex, a
diverged run, a simulator error, a plan timed beyond the arm's limits, a missed deadline,
a killed robot process) is recorded and teaches nothing: it says nothing about where the
path went. A missed goal does not teach either: every demonstration ends at the goal, so a path that ends
elsewhere says the generator or the controller fell short, not that the policy is wrong
there, and an avoidance expert learned from it would carve a hole where all the
demonstrations agree. Nor does a plan without a path (``generator_failed``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from negfb_control.interfaces import TEACHING_OUTCOMES, Executor, Generator, Learner, Outcome, Plan

__all__ = [
    "CycleRecord",
    "run_cycle",
    "draw_cycle",
    "KEPT_FROM",
    "learn_until_success",
    "FeedbackResult",
    "TEACHING_OUTCOMES",
]

#: A record's ``generator`` key naming the cycle whose draw it repeated (:func:`draw_cycle`).
KEPT_FROM = "kept_from"


@dataclass(frozen=True)
class CycleRecord:
    """One cycle: the outcome of the policy after ``cycle`` feedback steps, and what it cost.

    ``trial`` is the trial of a run the cycle belongs to (None outside a run: ``run_cycle``
    knows no trial; the run sets it). A line of ``cycles.jsonl`` is :meth:`to_json`, read
    back by :meth:`from_json`.
    """

    cycle: int
    method: str
    status: str
    where: dict[str, Any]
    min_clearance: float
    timings: dict[str, float]
    policy_bytes: int
    policy_parts: dict[str, int]
    generator: dict[str, Any] = field(default_factory=dict)
    feedback: dict[str, Any] = field(default_factory=dict)
    details: dict[str, Any] = field(default_factory=dict)
    trial: int | None = None

    @property
    def success(self) -> bool:
        """Whether the cycle's plan succeeded."""
        return self.status == "success"

    def to_json(self) -> dict[str, Any]:
        """The record as a JSON-ready dict: a line of ``cycles.jsonl``.

        ``status`` is stored as ``outcome``, and ``success`` is added; ``trial`` only when set.
        """
        trial = {} if self.trial is None else {"trial": self.trial}
        return {
            "cycle": self.cycle,
            "method": self.method,
            "outcome": self.status,
            "success": self.success,
            "where": self.where,
            "min_clearance": self.min_clearance,
            "timings": self.timings,
            "policy_bytes": self.policy_bytes,
            "policy_parts": self.policy_parts,
            "generator": self.generator,
            "feedback": self.feedback,
            "details": self.details,
        } | trial

    @classmethod
    def from_json(cls, line: Any) -> CycleRecord:
        """The record :meth:`to_json` wrote, from its dict (a line of ``cycles.jsonl``).

        Raises
        ------
        ValueError
            Naming the first field that is missing or of the wrong type (``success`` must
            also agree with ``outcome``), so that a reader can say which line is bad.
        """
        if not isinstance(line, dict):
            raise ValueError(f"a JSON {type(line).__name__}, not an object")
        for name, kinds in _FIELD_TYPES.items():
            if name not in line:
                if name == "trial":
                    continue
                raise ValueError(f"no '{name}'")
            value = line[name]
            if isinstance(value, bool) and bool not in kinds:
                raise ValueError(f"'{name}' is {value!r}, not {_KIND_NAMES[kinds]}")
            if not isinstance(value, kinds):
                raise ValueError(f"'{name}' is {_shown(value)}, not {_KIND_NAMES[kinds]}")
        for name in ("cycle", "trial", "policy_bytes"):
            if line.get(name, 0) < 0:
                raise ValueError(f"'{name}' is {line[name]}, not an integer >= 0")
        if line["success"] != (line["outcome"] == "success"):
            raise ValueError(
                f"'success' is {json.dumps(line['success'])} but 'outcome' is {line['outcome']!r}"
            )
        return cls(
            cycle=line["cycle"],
            method=line["method"],
            status=line["outcome"],
            where=line["where"],
            min_clearance=float("nan")
            if line["min_clearance"] is None
            else float(line["min_clearance"]),
            timings=line["timings"],
            policy_bytes=line["policy_bytes"],
            policy_parts=line["policy_parts"],
            generator=line["generator"],
            feedback=line["feedback"],
            details=line["details"],
            trial=line.get("trial"),
        )


#: Each field of a ``cycles.jsonl`` line and the JSON types it may hold (``trial`` may be absent;
#: ``min_clearance`` is null when not finite, as :func:`negfb_control.io.to_jsonable` writes it).
_FIELD_TYPES: dict[str, tuple[type, ...]] = {
    "cycle": (int,),
    "trial": (int,),
    "method": (str,),
    "outcome": (str,),
    "success": (bool,),
    "where": (dict,),
    "min_clearance": (int, float, type(None)),
    "timings": (dict,),
    "policy_bytes": (int,),
    "policy_parts": (dict,),
    "generator": (dict,),
    "feedback": (dict,),
    "details": (dict,),
}
_KIND_NAMES = {
    (int,): "an integer",
    (str,): "a string",
    (bool,): "true or false",
    (dict,): "an object",
    (int, float, type(None)): "a number or null",
}


def _shown(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, float) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def run_cycle(
    policy: Learner,
    generator: Generator,
    executor: Executor,
    rng: np.random.Generator,
    cycle: int,
    learn: bool = True,
) -> tuple[CycleRecord, Plan, Outcome]:
    """Generate from ``policy``, execute, and on failure feed the trajectory back (if ``learn``)."""
    t0 = time.perf_counter()
    plan = generator.generate(policy, rng)
    t1 = time.perf_counter()
    outcome = executor.execute(plan)
    t2 = time.perf_counter()
    feedback: dict[str, Any] = {}
    if learn and outcome.teaches and plan.trajectory is not None and plan.ok:
        # a person judging the run may have named the part that failed (manual selection)
        feedback = policy.add_failure(plan.trajectory, outcome.manual_range)
    t3 = time.perf_counter()
    parts = policy.nbytes()
    record = CycleRecord(
        cycle,
        policy.method,
        outcome.status,
        outcome.where,
        outcome.min_clearance,
        {"generate": t1 - t0, "execute": t2 - t1, "feedback": t3 - t2},
        int(sum(parts.values())),
        parts,
        dict(plan.stats, status=plan.status),
        feedback,
        outcome.details,
    )
    return record, plan, outcome


def draw_cycle(previous: Sequence[CycleRecord], cycle: int, keep_success: bool) -> int:
    """The cycle whose random stream draws the plan of ``cycle``: ``cycle`` itself, or a kept success.

    With ``keep_success``, a plan that succeeded is planned again as long as the policy has
    not changed since: when the record before ``cycle`` is a success that taught nothing
    (a success never does), the plan of ``cycle`` is drawn with that success's stream, so a
    deterministic generator returns the same path (the random stream is all a plan draws;
    the generators' caches hold structure only). Nothing is stored but the cycle's number
    (:data:`KEPT_FROM` in the record's ``generator``), so a resumed trial keeps it too.
    Without it (the paper's protocol), every cycle draws afresh.

    Parameters
    ----------
    previous
        The trial's records so far, cycle 0 first.
    cycle
        The cycle about to run.
    keep_success
        Whether a success is kept.
    """
    if not keep_success or not previous:
        return cycle
    last = previous[-1]
    if not last.success or last.feedback:
        return cycle
    return int(last.generator.get(KEPT_FROM, last.cycle))


@dataclass(frozen=True)
class FeedbackResult:
    """What ``learn_until_success`` did: its records, and the successful plan if any."""

    success: bool
    records: list[CycleRecord]
    plan: Plan | None


def learn_until_success(
    policy: Learner,
    generator: Generator,
    executor: Executor,
    rng: np.random.Generator,
    max_cycles: int = 10,
) -> FeedbackResult:
    """Algorithm 1: generate, and while unsuccessful feed back and generate again."""
    records = []
    for cycle in range(max_cycles + 1):
        record, plan, outcome = run_cycle(
            policy, generator, executor, rng, cycle, learn=cycle < max_cycles
        )
        records.append(record)
        if outcome.success:
            return FeedbackResult(True, records, plan)
    return FeedbackResult(False, records, None)
