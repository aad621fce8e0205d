"""The small Protocols the feedback loop speaks to, and the records they exchange.

The loop (``negfb_control.feedback``) only knows these shapes; ``planners`` and ``sims``
satisfy them without importing upwards (DESIGN.md "Packages").

- A ``Generator`` turns a policy into a ``Plan`` (a Cartesian trajectory, and for a robot
  arm the joint path that realises it), with a seeded ``numpy.random.Generator``.
- An ``Executor`` runs or checks a plan and returns an ``Outcome``: success, or where and
  how it failed. For point robots the swept-disk collision check is the execution.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import Trajectory

__all__ = ["Plan", "Outcome", "Generator", "Executor", "Policy", "OUTCOME_STATUSES"]

OUTCOME_STATUSES = ("success", "collision", "missed_goal", "generator_failed", "execution_failed")


@dataclass(frozen=True)
class Plan:
    """What a generator hands the executor.

    ``trajectory`` is the Cartesian path the policy speaks about (shape (n_steps, n_dims));
    ``joint_path`` (n_steps, n_joints) and ``times`` (n_steps,) in seconds are set by
    generators for robot arms. ``status`` is ``"ok"`` or the solver's word for what went
    wrong; ``stats`` holds solver statistics (iterations, time, cost) for the run record.
    """

    trajectory: Trajectory | None
    status: str = "ok"
    joint_path: NDArray[np.float64] | None = None
    times: NDArray[np.float64] | None = None
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.trajectory is not None and np.all(np.isfinite(self.trajectory.x))


@dataclass(frozen=True)
class Outcome:
    """The verdict on one plan.

    ``status`` is one of ``OUTCOME_STATUSES``. ``where`` says where a failure happened:
    for a collision ``{"obstacle", "body", "sample", "t", "point"}``; for a missed goal
    ``{"distance"}``. ``min_clearance`` is the smallest distance to any obstacle along the
    path (negative when penetrating), in scene units.
    """

    status: str
    where: dict[str, Any] = field(default_factory=dict)
    min_clearance: float = float("nan")
    details: dict[str, Any] = field(default_factory=dict)
    manual_range: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        if self.status not in OUTCOME_STATUSES:
            raise ValueError(f"unknown outcome status {self.status!r}")

    @property
    def success(self) -> bool:
        return self.status == "success"


@runtime_checkable
class Policy(Protocol):
    """A learned policy over a discretised space (see ``negfb_control.policies``)."""

    def density_on_grid(self, time_index: int) -> NDArray[np.float64]: ...

    def add_failure(self, failure: Trajectory) -> dict[str, Any]: ...

    def nbytes(self) -> dict[str, int]: ...


@runtime_checkable
class Generator(Protocol):
    def generate(self, policy: Policy, rng: np.random.Generator) -> Plan: ...


@runtime_checkable
class Executor(Protocol):
    def execute(self, plan: Plan) -> Outcome: ...
