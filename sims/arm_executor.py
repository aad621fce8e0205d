"""The executor of the Franka task as a pipeline: pre-check, limits, simulator, recorder.

:class:`ArmExecutor` satisfies :class:`negfb_control.interfaces.Executor` by shape
(``execute(plan) -> Outcome``) and is built from four parts, of which only the third
differs between the executors:

1. :class:`PreCheck`: the plan to a joint path (:class:`models.franka.plan.JointPlanner`,
   IK of a Cartesian plan, a path without times timed within the arm's limits) and the FCL
   check of the arm's own geometry (:class:`models.franka.executor.FrankaCheckExecutor`).
   A plan the check cannot run gets its ``execution_failed`` or ``generator_failed``
   outcome (``details["drake"] = "skipped"``); a plan it finds colliding or missing is
   simulated too unless ``DrakeExecutorConfig.simulate_all`` is off, when its verdict is
   the check's and the plan is not run.
2. :class:`LimitsValidator`: the timed joint path against the arm's published limits
   (:func:`models.franka.timing.validate_timed_path`); a path whose own times break one is
   timed again within them (``details["retimed"]``), and one that still breaks one is
   refused as ``plan_limits`` (``details["drake"] = "refused"``).
3. a :class:`Simulator`: ``simulate(q_path, times) -> SimulationResult``, ``close()``.
   :class:`sims.drake_executor.DrakeSimulator` (Drake in process),
   :class:`sims.hil_executor.HilSimulator` (a robot process over ZeroMQ),
   :class:`sims.franka_link.FrankaLinkSimulator` (the arm through libfranka). Each one
   drives the same Cartesian impedance controller along the same reference
   (:func:`schedule_path`) and judges its run the same way (:func:`verdict`).
4. :class:`Recorder` (with ``record_dir``): the run as a :class:`sims.replay.Recording`
   with its outcome, or the planned motion of a plan the pre-check stopped.

The :class:`negfb_control.interfaces.Outcome` is built once, complete, by
:meth:`ArmExecutor.execute`. The factories compose the parts:
:func:`sims.drake_executor.make_drake_executor`, :func:`sims.hil_executor.make_hil_executor`,
:func:`sims.franka_link.make_franka_executor`. docs/drake_executor.md lists every
``where`` and ``details`` field.

Public API: :class:`DrakeExecutorConfig`, :class:`SimulationResult`, :class:`Simulator`,
:class:`ArmModel`, :class:`PreCheck`, :class:`LimitsValidator`, :class:`Recorder`,
:class:`ArmExecutor`, :func:`arm_diagram`, :func:`panda_pipeline`, :class:`PathSchedule`, :func:`schedule_path`,
:func:`verdict`, :func:`at_samples`, :func:`grasp_schedule`, :data:`FINGER_SQUEEZE`,
:data:`UNRUNNABLE`.
"""

from __future__ import annotations

import hashlib
import itertools
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Generic, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from models.franka.executor import FrankaCheckExecutor
from models.franka.fk import JointChain
from models.franka.limits import DEFAULT_FINGER_OPENING, PANDA_LIMITS, PandaLimits
from models.franka.plan import JointPlanner
from models.franka.robot import load_panda
from models.franka.task import FrankaTask
from models.franka.timing import TimingResult, time_joint_path, validate_timed_path
from models.franka.world import FrankaWorld
from negfb_control.interfaces import Outcome, Plan
from negfb_control.scene import Scene
from sims.drake_scene import DrakeSceneConfig, SimDiagram, build_diagram
from sims.impedance import PathReference
from sims.replay import Recording, save_recording

__all__ = [
    "DrakeExecutorConfig",
    "SimulationResult",
    "Simulator",
    "ArmModel",
    "PreCheck",
    "LimitsValidator",
    "Recorder",
    "ArmExecutor",
    "PathSchedule",
    "UNRUNNABLE",
    "arm_diagram",
    "panda_pipeline",
    "schedule_path",
    "verdict",
    "at_samples",
    "grasp_schedule",
    "FINGER_SQUEEZE",
]

_COUNTER = itertools.count()

#: The pre-check's outcomes of a plan it could not run (no joint path, IK, joint limits, no plan).
UNRUNNABLE = ("execution_failed", "generator_failed")

#: How far inside the cube's faces the fingers aim while holding it (m): the squeeze.
FINGER_SQUEEZE = 0.003


@dataclass(frozen=True)
class DrakeExecutorConfig:
    """Settings of the execution, shared by every simulator.

    Parameters
    ----------
    scene
        :class:`sims.drake_scene.DrakeSceneConfig` (time step, contact model, gains, grasp).
    precheck
        Run the FCL check first and record its verdict beside the simulator's.
    simulate_all
        Simulate every plan the arm can run, those the pre-check finds colliding included;
        the simulator's verdict is returned (the default, as the paper's robot ran its
        plans). ``False`` skips the simulation of a plan the pre-check rejects and returns
        the pre-check's verdict (``details["drake"] = "skipped"``): faster, and what a real
        arm that must not touch anything does.
    stop_at_contact
        End the simulation at the first failing contact (saves time in the loop).
    hold_time, settle_time
        Seconds the last pose is held before the release, and after it.
    record_period
        Sampling period (s) of the recording and of the tracking error.
    clearance_period
        Period (s) of the signed-distance query that gives ``min_clearance``.
    record_dir
        Where the NPZ recordings go (none if unset); each is written inside it.
    duration
        Path duration (s) when the plan has no times and no trajectory phase (default the
        task's nominal ``duration``).
    max_torque_ratio
        A run whose impedance law demands more than this times a joint's torque limit is a
        ``torque_limit`` fault (``None``: record the clipping only).
    max_speed_ratio
        A joint faster than this times its velocity limit is a ``diverged`` fault.
    max_tool_error
        A tool farther than this (m) from its reference is a ``diverged`` fault.
    validate_limits
        Refuse a plan whose timed path breaks the arm's limits (``plan_limits``). Off
        only to simulate such a plan on purpose, to see the arm's own faults.
    """

    scene: DrakeSceneConfig = field(default_factory=DrakeSceneConfig)
    precheck: bool = True
    simulate_all: bool = True
    stop_at_contact: bool = True
    hold_time: float = 0.2
    settle_time: float = 0.4
    record_period: float = 0.01
    clearance_period: float = 0.05
    record_dir: str | None = None
    duration: float | None = None
    max_torque_ratio: float | None = 1.0
    max_speed_ratio: float = 1.0
    max_tool_error: float = 0.1
    validate_limits: bool = True

    def __post_init__(self) -> None:
        for name in ("hold_time", "settle_time"):
            if getattr(self, name) < 0:
                raise ValueError(f"DrakeExecutorConfig.{name} must be non-negative")
        if not self.record_period > 0 or not self.clearance_period > 0:
            raise ValueError(
                "DrakeExecutorConfig.record_period and clearance_period must be positive"
            )
        if self.duration is not None and not self.duration > 0:
            raise ValueError("DrakeExecutorConfig.duration must be positive")
        for name in ("max_torque_ratio", "max_speed_ratio", "max_tool_error"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"DrakeExecutorConfig.{name} must be positive")

    def with_record_dir(self, record_dir: str | Path | None) -> DrakeExecutorConfig:
        """These settings with ``record_dir`` if it is given (the factories' override)."""
        return self if record_dir is None else replace(self, record_dir=str(record_dir))


@dataclass
class SimulationResult:
    """One simulated (or run) motion.

    ``status`` is ``"success"``, ``"collision"``, ``"missed_goal"`` or ``"execution_failed"``
    (a fault: ``fault`` says which, docs/drake_executor.md); ``contact`` the first failing
    contact (``None`` if none); ``torque`` the controller's :class:`sims.impedance.TorqueLog`
    summary; arrays of the recording are in ``recording``.
    """

    status: str
    contact: dict[str, Any] | None
    cube_final: NDArray[np.float64]
    goal_distance: float
    min_clearance: float
    max_tracking_error: float
    rms_tracking_error: float
    sim_time_s: float
    wall_time_s: float
    recording: Recording
    n_contact_checks: int = 0
    fault: dict[str, Any] | None = None
    torque: dict[str, Any] = field(default_factory=dict)
    #: how it ran, the record's ``details["drake"]``: ``"simulated"`` (Drake in process), ``"hil"`` or ``"franka"``
    ran: str = "simulated"
    #: what the simulator adds to the record's details (the robot link's timing as ``"hil"``)
    extra_details: dict[str, Any] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """Whether the run succeeded."""
        return self.status == "success"

    @property
    def realtime_factor(self) -> float:
        """Simulated time per wall-clock time: above 1 is faster than real time.

        Infinite when no wall time was measured.
        """
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    def where(self) -> dict[str, Any]:
        """The outcome's ``where``: the fault, the contact, the goal distance, or nothing."""
        if self.status == "execution_failed" and self.fault is not None:
            return dict(self.fault)
        if self.status == "collision" and self.contact is not None:
            return dict(self.contact)
        if self.status == "missed_goal":
            return {"distance": self.goal_distance}
        return {}

    def details(self) -> dict[str, Any]:
        """What every simulator's run puts in the outcome's ``details``."""
        return {
            "drake": self.ran,
            "max_tracking_error": self.max_tracking_error,
            "rms_tracking_error": self.rms_tracking_error,
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "realtime_factor": self.realtime_factor,
            "cube_final": self.cube_final.tolist(),
            "goal_distance": self.goal_distance,
            "torque": self.torque,
            **self.extra_details,
        }


class Simulator(Protocol):
    """What runs a timed joint path: Drake in process, the robot process, or the arm."""

    def simulate(self, q_path: NDArray[np.float64], times: NDArray[np.float64]) -> SimulationResult:
        """Run the timed path ``q_path`` (n, 7) at ``times`` (n,) s from 0."""
        ...

    def close(self) -> None:
        """Release what the simulator holds (a process, a connection); it may run again later."""
        ...


S = TypeVar("S", bound=Simulator)


@dataclass(frozen=True)
class ArmModel:
    """The arm every part plans, checks, times and records with.

    ``task`` the Franka task, ``model`` its Pinocchio model (the Panda's or the FR3's),
    ``limits`` its published limits; ``chain`` the model's forward kinematics.
    """

    task: FrankaTask
    model: Any
    limits: PandaLimits
    chain: JointChain = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "chain", JointChain(self.model))

    @property
    def duration(self) -> float:
        """The task's nominal duration (s)."""
        return self.task.duration

    def full(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Arm configurations (n, 7) with the fingers at the grasp opening, (n, 9)."""
        q = np.asarray(q, dtype=float)
        return np.hstack([q, np.full((len(q), self.chain.nq - 7), self.task.finger_opening)])

    def tool_path(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """The tool point (n, 3) m of the arm configurations ``q`` (n, 7)."""
        return self.chain.frame_poses(self.full(q), ["tool"])[:, 0, :3, 3]

    def timing(self, q: NDArray[np.float64], min_duration: float) -> TimingResult:
        """``q`` (n, 7) timed within the arm's limits, no faster than ``min_duration`` s."""
        return time_joint_path(
            q,
            limits=self.limits,
            min_duration=min_duration,
            model=self.model,
            finger_opening=self.task.finger_opening,
        )


def arm_diagram(scene: Scene, config: DrakeSceneConfig) -> SimDiagram:
    """The Drake diagram of ``scene`` whose controller and reference every simulator drives.

    Its controller compensates the cube's mass unless ``config.impedance.load_mass`` says
    otherwise.
    """
    if config.impedance.load_mass is None:
        config = replace(config, impedance=replace(config.impedance, load_mass=config.cube_mass))
    return build_diagram(scene, config)


@dataclass(frozen=True)
class PathSchedule:
    """A timed path's reference and its grasp.

    ``table`` (n_ticks, REF_SIZE), the finger target ``hold`` while the cube is held (m),
    the ``release`` and the ``end`` of the run (s).
    """

    table: NDArray[np.float64]
    hold: float
    release: float
    end: float


def grasp_schedule(
    times: NDArray[np.float64], finger_opening: float, config: DrakeExecutorConfig
) -> tuple[float, float, float]:
    """``(hold, release, end)`` of a run of the timed path ``times`` (s).

    ``hold`` is the finger target while the cube is held (m, :data:`FINGER_SQUEEZE` inside
    its faces); the fingers open at ``release``, ``config.hold_time`` after the path ends, and
    the run ends ``config.settle_time`` later. The same for every simulator.
    """
    release = float(times[-1]) + config.hold_time
    return finger_opening - FINGER_SQUEEZE, release, release + config.settle_time


def schedule_path(
    reference: PathReference,
    arm: ArmModel,
    q_path: NDArray[np.float64],
    times: NDArray[np.float64],
    config: DrakeExecutorConfig,
) -> PathSchedule:
    """Set ``reference`` to the timed path ``q_path`` (n, 7) at ``times`` (n,) s, with the grasp.

    The fingers squeeze the cube until the release, then open to
    :data:`models.franka.limits.DEFAULT_FINGER_OPENING`; see :func:`grasp_schedule`.
    """
    hold, release, end = grasp_schedule(times, arm.task.finger_opening, config)
    table = reference.set_path(
        times, q_path, hold, DEFAULT_FINGER_OPENING, release, end, chain=arm.chain
    )
    return PathSchedule(table, hold, release, end)


def at_samples(times: NDArray[np.float64], *wheres: dict[str, Any] | None) -> None:
    """Give each fault or contact ``where`` the path sample nearest its time (``"sample"``)."""
    for w in wheres:
        if w is not None:
            w["sample"] = int(np.argmin(np.abs(times - w.get("t", 0.0))))


def verdict(
    fault: dict[str, Any] | None,
    contact: dict[str, Any] | None,
    goal_distance: float,
    goal_tolerance: float,
) -> str:
    """The run's status from what ended it and where the cube is.

    A ``fault`` fails it, else a ``contact`` is a collision, else the cube's distance from
    the place (m, NaN when unknown) is checked against the tolerance.
    """
    if fault is not None:
        return "execution_failed"
    if contact is not None:
        return "collision"
    if not goal_distance <= goal_tolerance:
        return "missed_goal"
    return "success"


@dataclass
class PreCheck:
    """The plan to a timed joint path, and the FCL check before it runs.

    Parameters
    ----------
    arm
        :class:`ArmModel`.
    config
        :class:`DrakeExecutorConfig` (``duration``, ``simulate_all``).
    checker
        The FCL check (``None``: no pre-check).
    planner
        The plan-to-joint-path step (the checker's, when there is one).
    """

    arm: ArmModel
    config: DrakeExecutorConfig
    checker: FrankaCheckExecutor | None
    planner: JointPlanner

    @classmethod
    def build(
        cls,
        scene: Scene,
        config: DrakeExecutorConfig,
        task: FrankaTask,
        limits: PandaLimits,
        world: FrankaWorld | None = None,
    ) -> PreCheck:
        """The pre-check of ``scene`` on the arm of ``world`` (default: the Panda's).

        With ``config.precheck`` the FCL check is built on ``world`` (the Panda's world
        when it is ``None``) and its planner, and so its model, is the pipeline's; without
        it the planner is built on the world's model, or the Panda's.
        """
        checker = FrankaCheckExecutor(scene, world=world, task=task) if config.precheck else None
        if checker is not None:
            planner = checker.planner
        elif world is not None:
            planner = JointPlanner(task, world.model)
        else:
            planner = JointPlanner(task, load_panda()[0])
        return cls(ArmModel(task, planner.model, limits), config, checker, planner)

    def check(self, plan: Plan) -> Outcome | None:
        """The FCL check's outcome of ``plan``, or ``None`` without a checker."""
        return self.checker.execute(plan) if self.checker is not None else None

    def stops(self, fcl: Outcome) -> bool:
        """Whether the check's outcome ``fcl`` ends the plan before it is simulated.

        It does when the check could not run the plan, or rejected it and
        ``config.simulate_all`` is off.
        """
        return fcl.status in UNRUNNABLE or (not fcl.success and not self.config.simulate_all)

    def joint_path(
        self, plan: Plan
    ) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None, str]:
        """The plan's joint path (n, 7) and times (n,) in s from 0, or ``(None, None, reason)``.

        IK (:class:`models.franka.plan.JointPlanner`) gives the joint path where the plan
        has only a trajectory, and a path without times is timed within the arm's limits
        and no faster than the duration (:func:`models.franka.timing.time_joint_path`);
        ``(None, None, reason)`` if that is impossible. The reason is ``""`` on success.
        """
        duration = self.config.duration or self.arm.duration
        path = self.planner.joint_path(plan, duration)
        if path.failure is not None:
            return None, None, str(path.failure["reason"])
        q = np.asarray(path.q, dtype=float)[:, :7]
        if path.times is None:
            if len(q) < 2:
                return None, None, "a joint path needs at least two samples"
            times = np.asarray(self.arm.timing(q, duration).times, dtype=float)
        else:
            times = np.asarray(path.times, dtype=float)
        if times.shape != (len(q),) or np.any(np.diff(times) <= 0):
            return None, None, f"times must be strictly increasing, shape ({len(q)},)"
        return q, times - times[0], ""


@dataclass(frozen=True)
class LimitsValidator:
    """The timed joint path against the arm's published limits (``config.validate_limits``)."""

    arm: ArmModel
    config: DrakeExecutorConfig

    def violation(self, q: NDArray[np.float64], times: NDArray[np.float64]) -> Any:
        """The first :class:`models.franka.timing.LimitViolation` of the path, or ``None``."""
        return validate_timed_path(
            q,
            times,
            self.arm.limits,
            model=self.arm.model,
            finger_opening=self.arm.task.finger_opening,
        )

    def within_limits(
        self, q: NDArray[np.float64], times: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], dict[str, Any] | None]:
        """The path (n, 7) at ``times`` (s), timed again within the limits if its own times break one.

        Returns ``(q, times, retimed)``: ``retimed`` is ``None`` when the given times pass
        (or validation is off), else the first violation of the given times (``"reason"``),
        their duration and the new one (``"given_duration_s"``, ``"duration_s"``). The
        new timing (:func:`models.franka.timing.time_joint_path`) is never faster than the
        task's duration; if it cannot meet the limits either, :meth:`refuse` names its
        violation.
        """
        if not self.config.validate_limits:
            return q, times, None
        violation = self.violation(q, times)
        if violation is None:
            return q, times, None
        duration = self.config.duration or self.arm.duration
        timing = self.arm.timing(q, max(duration, float(times[-1])))
        retimed = {
            "reason": violation.describe(),
            "given_duration_s": float(times[-1]),
            "duration_s": float(timing.duration),
        }
        return q, np.asarray(timing.times, dtype=float), retimed

    def refuse(
        self, q: NDArray[np.float64], times: NDArray[np.float64], fcl: Outcome | None = None
    ) -> Outcome | None:
        """The ``plan_limits`` outcome of a timed path (n, 7) that breaks the limits, else ``None``.

        ``None`` too when ``config.validate_limits`` is off.
        """
        if not self.config.validate_limits:
            return None
        violation = self.violation(q, times)
        if violation is None:
            return None
        details: dict[str, Any] = {"drake": "refused"}
        if fcl is not None:
            details.update(fcl_status=fcl.status, fcl_min_clearance=fcl.min_clearance)
        return Outcome(
            "execution_failed",
            violation.as_where(),
            fcl.min_clearance if fcl is not None else float("nan"),
            details,
        )


class Recorder:
    """The recordings of one executor, written inside ``folder`` (for ``negfb replay``).

    Parameters
    ----------
    folder
        Where the NPZ files go; each is confined to it.
    arm
        :class:`ArmModel` (the planned tool path of an unsimulated plan).
    scene
        The scene's file, named in every recording.
    """

    def __init__(self, folder: str | Path, arm: ArmModel, scene: str) -> None:
        self.folder, self.arm, self.scene = Path(folder), arm, scene

    def path(self, q: NDArray[np.float64]) -> Path:
        """A new recording's path for the joint path ``q`` (unique in this process)."""
        digest = hashlib.sha1(np.ascontiguousarray(q).tobytes()).hexdigest()[:10]
        return self.folder / f"drake_{os.getpid()}_{next(_COUNTER):05d}_{digest}.npz"

    def save(self, recording: Recording, q: NDArray[np.float64], outcome: dict[str, Any]) -> str:
        """Write ``recording`` of the joint path ``q`` with its outcome; returns its path.

        ``outcome`` holds the status, where, min_clearance and details.
        """
        path = self.path(q)
        save_recording(replace(recording, outcome=outcome), path, root=self.folder)
        return str(path)

    def save_unsimulated(
        self,
        q: NDArray[np.float64],
        times: NDArray[np.float64],
        fcl: Outcome,
        details: dict[str, Any],
    ) -> str:
        """Record a plan the pre-check stopped (its outcome ``fcl``, the record's ``details``).

        The recording holds the planned motion itself, the cube in the hand, and the FCL
        contact (its witness point on the body). Returns the recording's path.
        """
        from scipy.spatial.transform import Rotation

        Q = self.arm.full(q)
        X = self.arm.chain.frame_poses(Q, ["tool"])[:, 0]
        quat = Rotation.from_matrix(X[:, :3, :3]).as_quat()[:, [3, 0, 1, 2]]
        witness = fcl.where.get("witness", fcl.where.get("point"))
        rec = Recording(
            t=times,
            q=Q,
            cube_quat=quat,
            cube_p=X[:, :3, 3],
            p_WT=X[:, :3, 3],
            p_WT_ref=X[:, :3, 3],
            plan_q=q,
            plan_times=times,
            plan_p=X[:, :3, 3],
            contact_point=np.asarray(witness if witness is not None else [np.nan] * 3, dtype=float),
            scene=self.scene,
            outcome={},
        )
        return self.save(rec, q, _outcome_fields(fcl.status, fcl.where, fcl.min_clearance, details))


def _outcome_fields(
    status: str, where: dict[str, Any], min_clearance: float, details: dict[str, Any]
) -> dict[str, Any]:
    return {
        "status": status,
        "where": where,
        "min_clearance": min_clearance,
        "details": dict(details),
    }


class ArmExecutor(Generic[S]):
    """Execute plans of the Franka task: pre-check, limits, ``simulator``, recorder.

    See the module docstring. Built by the factories
    (:func:`sims.drake_executor.make_drake_executor` and the others).

    Parameters
    ----------
    name
        The executor's name (``"drake"``, ``"hil"``, ``"franka"``).
    scene
        The Franka scene.
    config
        :class:`DrakeExecutorConfig`.
    precheck, validator, simulator, recorder
        The parts; ``recorder`` ``None`` records nothing.
    """

    def __init__(
        self,
        name: str,
        scene: Scene,
        config: DrakeExecutorConfig,
        precheck: PreCheck,
        validator: LimitsValidator,
        simulator: S,
        recorder: Recorder | None = None,
    ) -> None:
        self.name, self.scene, self.config = name, scene, config
        self.precheck, self.validator = precheck, validator
        self.simulator, self.recorder = simulator, recorder

    @property
    def arm(self) -> ArmModel:
        """The arm the parts share."""
        return self.precheck.arm

    @property
    def task(self) -> FrankaTask:
        """The Franka task the plans are of."""
        return self.precheck.arm.task

    def execute(self, plan: Plan) -> Outcome:
        """Pre-check, limits, simulation, recording; see the module docstring."""
        fcl = self.precheck.check(plan)
        if fcl is not None and self.precheck.stops(fcl):
            return self._stopped(plan, fcl)
        q, times, reason = self.precheck.joint_path(plan)
        if q is None or times is None:
            return Outcome("execution_failed", {"reason": reason}, details={"drake": "not run"})
        q, times, retimed = self.validator.within_limits(q, times)
        refused = self.validator.refuse(q, times, fcl)
        if refused is not None:
            return refused
        result = self.simulator.simulate(q, times)
        details = result.details()
        if retimed is not None:
            details["retimed"] = retimed
        if fcl is not None:
            details.update(
                fcl_status=fcl.status,
                fcl_min_clearance=fcl.min_clearance,
                agree=fcl.status == result.status,
            )
            if fcl.status == "collision":
                details["fcl_where"] = {
                    k: fcl.where.get(k) for k in ("obstacle", "body", "t", "point")
                }
        where = result.where()
        if self.recorder is not None:
            fields = _outcome_fields(result.status, where, result.min_clearance, details)
            details["recording"] = self.recorder.save(result.recording, q, fields)
        return Outcome(result.status, where, result.min_clearance, details)  # built once, complete

    def _stopped(self, plan: Plan, fcl: Outcome) -> Outcome:
        """The outcome of a plan the pre-check stopped: the check's, recorded if it was rejected."""
        if fcl.status in UNRUNNABLE:
            return Outcome(
                fcl.status, fcl.where, fcl.min_clearance, dict(fcl.details, drake="skipped")
            )
        details = dict(fcl.details, drake="skipped", fcl_status=fcl.status)
        if self.recorder is not None:
            q, times, _ = self.precheck.joint_path(plan)
            if q is not None and times is not None:
                details["recording"] = self.recorder.save_unsimulated(q, times, fcl, details)
        return Outcome(fcl.status, fcl.where, fcl.min_clearance, details)

    def close(self) -> None:
        """Close the simulator (a robot process or a connection)."""
        self.simulator.close()


def panda_pipeline(
    name: str,
    scene: Scene,
    config: DrakeExecutorConfig | None,
    record_dir: str | Path | None,
    make_simulator: Callable[[Any, ArmModel, DrakeExecutorConfig], S],
) -> ArmExecutor[S]:
    """The pipeline on the Panda with the simulator ``make_simulator(diagram, arm, config)`` gives.

    What the ``drake`` and ``hil`` factories share; ``record_dir`` overrides
    ``config.record_dir``.
    """
    cfg = (config or DrakeExecutorConfig()).with_record_dir(record_dir)
    sim = arm_diagram(scene, cfg.scene)
    precheck = PreCheck.build(scene, cfg, sim.task, PANDA_LIMITS)
    arm = precheck.arm
    recorder = Recorder(cfg.record_dir, arm, scene.source) if cfg.record_dir else None
    return ArmExecutor(
        name,
        scene,
        cfg,
        precheck,
        LimitsValidator(arm, cfg),
        make_simulator(sim, arm, cfg),
        recorder,
    )
