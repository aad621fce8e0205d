"""The small Protocols the feedback loop speaks to, and the records they exchange.

The loop (``negfb_control.feedback``) only knows these shapes; ``planners`` and ``sims``
satisfy them without importing upwards (``docs/architecture.md``).

- A ``Generator`` turns a policy into a ``Plan`` (a Cartesian trajectory, and for a robot
  arm the joint path that realises it), with a seeded ``numpy.random.Generator``.
- An ``Executor`` runs or checks a plan and returns an ``Outcome``: success, or where and
  how it failed. For point robots the swept-disk collision check is the execution.
- A ``Learner`` is what the loop feeds failures to; a ``Policy`` is a learner over the
  discretised space whose density generators read, through its frozen
  :class:`negfb_control.view.PolicyView` (never through a policy class's own state).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import Trajectory
from negfb_control.space import Grid

if TYPE_CHECKING:  # annotations only: the view loads the learning stack (scikit-learn)
    from negfb_control.view import PolicyView

__all__ = [
    "Plan",
    "Outcome",
    "KnotDensity",
    "Generator",
    "Executor",
    "Learner",
    "Policy",
    "OUTCOME_STATUSES",
    "TEACHING_OUTCOMES",
    "NON_TEACHING_FAULTS",
    "OPTIMISE_STARTS",
]

#: The ``optimise`` generator's default number of starts per plan
#: (``planners.cartesian.OptimiseConfig.n_starts``), kept here so that a run's record can
#: name it without loading CasADi. Chosen on the tuning family (docs/tuning.md).
OPTIMISE_STARTS = 3

OUTCOME_STATUSES = ("success", "collision", "missed_goal", "generator_failed", "execution_failed")

#: The statuses a policy may learn from (``negfb_control.feedback``, "What a failure teaches").
TEACHING_OUTCOMES = ("collision", "execution_failed")

#: ``where["kind"]`` of an ``execution_failed`` outcome caused by the controller, the link
#: or the limits, not by the path's geometry: recorded, and teaching the policy nothing
#: (:attr:`Outcome.teaches`). A reflex on the torque limits, a diverged simulation or
#: controller, an error of the simulator, a plan timed beyond the arm's limits, and the
#: faults of a robot process: commands missing their deadlines, a torque-rate or torque
#: reflex on the commands received, a robot process that died or stopped answering (A
#: stalled controller shows as the missed deadlines it causes.); on the arm through
#: libfranka (``sims.franka_link``), a reflex other than a collision, a lost connection, any
#: other libfranka error, and an arm that is not at the plan's start.
NON_TEACHING_FAULTS = frozenset(
    {
        "torque_limit",
        "diverged",
        "drake_error",
        "plan_limits",
        "communication_constraints_violation",
        "torque_rate_limit",
        "robot_process_died",
        "robot_timeout",
        "robot_reflex",
        "robot_network",
        "robot_error",
        "start_mismatch",
    }
)


@dataclass(frozen=True)
class KnotDensity:
    """A density at fixed phases in the closed form a planner can build symbolically.

    ``log p(x | t_k) = log(rel_k(x) + floor Z_k) + log peak_k - log Z_k``, where ``rel_k``
    is the view's relative density at phase ``t_k`` (the positive expert times every factor
    and the mask, over its peak: what ``planners.density`` builds), ``log_peak`` and
    ``log_z`` are (n,) arrays at the phases asked for, and ``floor`` the density's floor.
    An estimator whose density is this form gives it (``knot_density(t)``), so that the
    optimiser needs no callback into Python per iteration.
    """

    view: PolicyView
    floor: float
    log_peak: NDArray[np.float64]
    log_z: NDArray[np.float64]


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
        """Whether there is a trajectory to execute and all its positions are finite."""
        return self.trajectory is not None and bool(np.all(np.isfinite(self.trajectory.x)))


@dataclass(frozen=True)
class Outcome:
    """The verdict on one plan.

    ``status`` is one of ``OUTCOME_STATUSES``. ``where`` says where a failure happened:
    for a collision ``{"obstacle", "body", "sample", "t", "point"}``; for a missed goal
    ``{"distance"}``. ``min_clearance`` is the smallest distance to any obstacle along the
    path (negative when penetrating), in scene units. ``manual_range`` is ``[start, stop)``
    sample indices of the plan's trajectory that a person named as the failed part (the
    ``manual`` selection), else ``None``.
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
        """Whether the plan succeeded."""
        return self.status == "success"

    @property
    def teaches(self) -> bool:
        """Whether a policy should learn from this outcome.

        A collision does, and an ``execution_failed`` does unless its ``where["kind"]`` is
        one of :data:`NON_TEACHING_FAULTS` (a fault of the controller, the link or the
        limits says nothing about where the path went).
        """
        if self.status not in TEACHING_OUTCOMES:
            return False
        return not (
            self.status == "execution_failed" and self.where.get("kind") in NON_TEACHING_FAULTS
        )


@runtime_checkable
class Learner(Protocol):
    """What the feedback loop needs of whatever it teaches.

    A name, a version that changes when it learns, a way to learn from one failure, and
    its stored size and state.
    """

    method: str
    config: Any  # its settings (a dataclass), saved beside its state

    @property
    def version(self) -> int:
        """Changes exactly when the learner learns (the number of failures given so far)."""
        ...

    def add_failure(
        self, failure: Trajectory, manual_range: tuple[int, int] | None = None
    ) -> dict[str, Any]:
        """Learn from one failed trajectory (the part ``manual_range`` if a person named one)."""
        ...

    def nbytes(self) -> dict[str, int]:
        """Stored bytes, part by part."""
        ...

    def state(self) -> dict[str, NDArray]:
        """Arrays that restore the learner exactly (``negfb_control.persist``)."""
        ...


@runtime_checkable
class Policy(Learner, Protocol):
    """A learner over the discretised space ``times`` x ``grid`` (``negfb_control.policies``)."""

    times: NDArray[np.float64]
    grid: Grid

    def density_grid(self) -> NDArray[np.float64]:
        """The policy on its grid, normalised per phase: shape (n_steps, n_cells)."""
        ...

    def view(self) -> PolicyView:
        """The frozen parameters of this version: what planners build their cost from."""
        ...


@runtime_checkable
class Generator(Protocol):
    """Turns a policy into a plan with a seeded random generator."""

    def generate(self, policy: Learner, rng: np.random.Generator) -> Plan:
        """One plan from ``policy`` (a :class:`Policy`, or the model a baseline generator reads)."""
        ...


@runtime_checkable
class Executor(Protocol):
    """Runs or checks a plan."""

    def execute(self, plan: Plan) -> Outcome:
        """The verdict on ``plan``."""
        ...
