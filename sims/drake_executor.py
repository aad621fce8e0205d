"""The simulated executor of the Franka task: the FCL pre-check, then Drake.

:class:`DrakeExecutor` satisfies :class:`negfb_control.interfaces.Executor` by shape:
``execute(plan) -> Outcome``. For one plan it runs the FCL check
(:class:`models.franka.executor.FrankaCheckExecutor`) and records its verdict
(``details["fcl_status"]``); then it simulates the plan, colliding ones included, as the
paper's robot ran them (``DrakeExecutorConfig.simulate_all``, the default: a plan the FCL
check finds colliding is simulated too and judged by Drake; with it off, such a plan is
not simulated, ``details["drake"] = "skipped"``, which is faster): it simulates the plan (:mod:`sims.drake_scene`: the impedance controller tracks the timed
path holding the cube, holds the last pose, releases the cube, and the scene settles) and
judges it from Drake's own contacts, watched after every step
(:mod:`sims.drake_monitor`): ``"collision"``, ``"missed_goal"`` (the cube's final centre
beyond the scene's ``goal_tolerance``), ``"success"``, or ``"execution_failed"`` for a
fault (``torque_limit``, ``diverged``, ``drake_error``). Before it simulates, the timed
joint path is validated against the Panda's published limits
(:func:`models.franka.timing.validate_timed_path`: position, velocity, acceleration, jerk,
torque and torque rate of the 1 kHz reference). A plan whose own times break one (the
``sample`` generator's Cartesian paths are timed by their phase) is timed again within the
limits (:func:`models.franka.timing.time_joint_path`, never faster than the task's
duration; ``details["retimed"]`` names the first violation of the original timing); a plan
that still breaks one is refused, without simulation, as ``"execution_failed"`` with ``where["kind"] = "plan_limits"`` naming the
joint, quantity, time, value and limit (``details["drake"] = "refused"``). A plan without
times is timed first (:func:`models.franka.timing.time_joint_path`). Positions in m, times in s from
the start of the path; a Cartesian plan is turned into joints by
:class:`models.franka.plan.JointPlanner`, the step the FCL check shares.
docs/drake_executor.md lists every ``where`` and ``details`` field and why the fault
bounds are where they are.

Public API: :class:`DrakeExecutorConfig`, :class:`DrakeExecutor`,
:func:`make_drake_executor`, :class:`SimulationResult`.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from models.franka.executor import FrankaCheckExecutor
from models.franka.fk import JointChain
from models.franka.limits import DEFAULT_FINGER_OPENING, PANDA_LIMITS
from models.franka.plan import JointPlanner
from models.franka.robot import joint_limits, load_panda
from models.franka.timing import time_joint_path, validate_timed_path
from negfb_control.interfaces import Outcome, Plan
from negfb_control.scene import Scene
from sims.drake_monitor import ContactClassifier, MonitorConfig, RunMonitor
from sims.drake_scene import DrakeSceneConfig, build_diagram
from sims.replay import Recording, save_recording

__all__ = [
    "DrakeExecutorConfig",
    "DrakeExecutor",
    "SimulationResult",
    "make_drake_executor",
    "grasp_schedule",
    "FINGER_SQUEEZE",
]

_COUNTER = itertools.count()


@dataclass(frozen=True)
class DrakeExecutorConfig:
    """Settings of the simulated execution.

    Parameters
    ----------
    scene
        :class:`sims.drake_scene.DrakeSceneConfig` (time step, contact model, gains, grasp).
    precheck
        Run the FCL check first and record its verdict beside Drake's.
    simulate_all
        Simulate every plan the arm can run, those the pre-check finds colliding included;
        Drake's verdict is returned (the default, as the paper's robot ran its plans).
        ``False`` skips the simulation of a plan the pre-check rejects and returns the
        pre-check's verdict (``details["drake"] = "skipped"``): faster, and what a real arm
        that must not touch anything would do.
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
        Refuse a plan whose timed path breaks the Panda's limits (``plan_limits``). Off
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


@dataclass
class SimulationResult:
    """One simulated run.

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
    #: how it ran, the record's ``details["drake"]``: ``"simulated"`` (Drake in process) or ``"hil"``
    ran: str = "simulated"
    #: what the simulator adds to the record's details (the robot link's timing as ``"hil"``)
    extra_details: dict[str, Any] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """Whether the simulated run succeeded."""
        return self.status == "success"

    @property
    def realtime_factor(self) -> float:
        """Simulated time per wall-clock time: above 1 is faster than real time.

        Infinite when no wall time was measured.
        """
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")


#: How far inside the cube's faces the fingers aim while holding it (m): the squeeze.
FINGER_SQUEEZE = 0.003


def grasp_schedule(
    times: NDArray[np.float64], finger_opening: float, config: DrakeExecutorConfig
) -> tuple[float, float, float]:
    """``(hold, release, end)`` of a run of the timed path ``times`` (s).

    ``hold`` is the finger target while the cube is held (m, :data:`FINGER_SQUEEZE` inside
    its faces); the fingers open at ``release``, ``config.hold_time`` after the path ends, and
    the run ends ``config.settle_time`` later. The same for Drake and for the robot link.
    """
    release = float(times[-1]) + config.hold_time
    return finger_opening - FINGER_SQUEEZE, release, release + config.settle_time


class DrakeExecutor:
    """Execute plans of the Franka task in Drake (see the module docstring).

    Parameters
    ----------
    scene
        The ``franka_pick_place`` scene or one like it.
    config
        :class:`DrakeExecutorConfig`.
    """

    name = "drake"

    def __init__(self, scene: Scene, config: DrakeExecutorConfig | None = None) -> None:
        self.scene = scene
        self.config = config or DrakeExecutorConfig()
        cfg = self.config
        scene_cfg = cfg.scene
        if scene_cfg.impedance.load_mass is None:
            from dataclasses import replace

            scene_cfg = replace(
                scene_cfg, impedance=replace(scene_cfg.impedance, load_mass=scene_cfg.cube_mass)
            )
        self.sim = build_diagram(scene, scene_cfg)
        self.task = self.sim.task
        self.checker = FrankaCheckExecutor(scene) if cfg.precheck else None
        # one plan-to-joint-path step (and Pinocchio model, for the reference's FK too): the
        # checker's if there is one
        self.planner = (
            self.checker.planner
            if self.checker is not None
            else JointPlanner(self.task, load_panda()[0])
        )
        self._model = self.planner.model
        self.chain = JointChain(self._model)
        #: the published limits plans are timed and validated against (an executor of another arm sets its own)
        self.limits = PANDA_LIMITS
        self.record_dir = Path(cfg.record_dir) if cfg.record_dir else None
        self._classify = ContactClassifier(self.sim)
        self._monitor_config = MonitorConfig(
            speed_limits=cfg.max_speed_ratio * joint_limits(self._model).velocity,
            max_tool_error=cfg.max_tool_error,
            max_torque_ratio=cfg.max_torque_ratio,
            record_period=cfg.record_period,
            clearance_period=cfg.clearance_period,
            stop_at_contact=cfg.stop_at_contact,
        )

    # ------------------------------------------------------------------ the plan
    def joint_path(
        self, plan: Plan
    ) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None, str]:
        """The plan's joint path (n, 7) and times (n,) in s from 0, or ``(None, None, reason)``.

        IK (:class:`models.franka.plan.JointPlanner`) gives the joint path where the plan
        has only a trajectory, and a path without times is timed within the Panda's limits
        and no faster than the duration (:func:`models.franka.timing.time_joint_path`);
        ``(None, None, reason)`` if that is impossible. The reason is ``""`` on success.
        """
        duration = self.config.duration or self.task.duration
        path = self.planner.joint_path(plan, duration)
        if path.failure is not None:
            return None, None, path.failure["reason"]
        q, times = np.asarray(path.q, dtype=float)[:, :7], path.times
        if times is None:
            if len(q) < 2:
                return None, None, "a joint path needs at least two samples"
            times = time_joint_path(
                q,
                limits=self.limits,
                min_duration=duration,
                model=self._model,
                finger_opening=self.task.finger_opening,
            ).times
        times = np.asarray(times, dtype=float)
        if times.shape != (len(q),) or np.any(np.diff(times) <= 0):
            return None, None, f"times must be strictly increasing, shape ({len(q)},)"
        return q, times - times[0], ""

    # ------------------------------------------------------------------ execute
    def execute(self, plan: Plan) -> Outcome:
        """FCL pre-check, then the simulation; see the module docstring."""
        cfg = self.config
        fcl: Outcome | None = None
        if self.checker is not None:
            fcl = self.checker.execute(plan)
            if fcl.status in ("execution_failed", "generator_failed"):
                return Outcome(
                    fcl.status, fcl.where, fcl.min_clearance, dict(fcl.details, drake="skipped")
                )
            if not fcl.success and not cfg.simulate_all:
                details = dict(fcl.details, drake="skipped", fcl_status=fcl.status)
                if self.record_dir is not None:
                    recorded = self._record_unsimulated(plan, fcl, details)
                    if recorded is not None:
                        details["recording"] = recorded
                return Outcome(fcl.status, fcl.where, fcl.min_clearance, details)
        q, times, reason = self.joint_path(plan)
        if q is None:
            return Outcome("execution_failed", {"reason": reason}, details={"drake": "not run"})
        q, times, retimed = self.within_limits(q, times)
        refused = self.refuse(q, times, fcl)
        if refused is not None:
            return refused
        result = self.simulate(q, times)
        details: dict[str, Any] = {
            "drake": result.ran,
            "max_tracking_error": result.max_tracking_error,
            "rms_tracking_error": result.rms_tracking_error,
            "sim_time_s": result.sim_time_s,
            "wall_time_s": result.wall_time_s,
            "realtime_factor": result.realtime_factor,
            "cube_final": result.cube_final.tolist(),
            "goal_distance": result.goal_distance,
            "torque": result.torque,
        }
        details.update(result.extra_details)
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
        if result.status == "execution_failed":
            where = dict(result.fault)
        elif result.status == "collision":
            where = dict(result.contact)
        elif result.status == "missed_goal":
            where = {"distance": result.goal_distance}
        else:
            where = {}
        if self.record_dir is not None:
            path = self._record_path(q)
            result.recording.outcome = {
                "status": result.status,
                "where": where,
                "min_clearance": result.min_clearance,
                "details": dict(details),
            }
            save_recording(result.recording, path, root=self.record_dir)
            details["recording"] = str(path)
        return Outcome(result.status, where, result.min_clearance, details)  # built once, complete

    def within_limits(
        self, q: NDArray[np.float64], times: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], dict[str, Any] | None]:
        """The path (n, 7) at ``times`` (s), timed again within the Panda's limits if its own times break one.

        Returns ``(q, times, retimed)``: ``retimed`` is ``None`` when the given times pass
        (or validation is off), else the first violation of the given times (``"reason"``),
        their duration and the new one (``"given_duration_s"``, ``"duration_s"``). The
        new timing (:func:`models.franka.timing.time_joint_path`) is never faster than the
        task's duration; if it cannot meet the limits either, :meth:`refuse` names its
        violation.
        """
        if not self.config.validate_limits:
            return q, times, None
        violation = validate_timed_path(
            q, times, self.limits, model=self._model, finger_opening=self.task.finger_opening
        )
        if violation is None:
            return q, times, None
        duration = self.config.duration or self.task.duration
        timing = time_joint_path(
            q,
            limits=self.limits,
            min_duration=max(duration, float(times[-1])),
            model=self._model,
            finger_opening=self.task.finger_opening,
        )
        retimed = {
            "reason": violation.describe(),
            "given_duration_s": float(times[-1]),
            "duration_s": float(timing.duration),
        }
        return q, np.asarray(timing.times, dtype=float), retimed

    def refuse(
        self, q: NDArray[np.float64], times: NDArray[np.float64], fcl: Outcome | None = None
    ) -> Outcome | None:
        """The ``plan_limits`` outcome of a timed path (n, 7) that breaks the Panda's limits, else ``None``.

        ``None`` too when ``config.validate_limits`` is off.
        """
        if not self.config.validate_limits:
            return None
        violation = validate_timed_path(
            q, times, self.limits, model=self._model, finger_opening=self.task.finger_opening
        )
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

    def _record_unsimulated(
        self, plan: Plan, outcome: Outcome, details: dict[str, Any]
    ) -> str | None:
        """Record a plan the pre-check rejected (its ``outcome``, the record's ``details``), without simulating it.

        The recording holds the planned motion itself, the cube in the hand, and the FCL
        contact (its witness point on the body). Returns the recording's path, or ``None``
        for a plan without a joint path.
        """
        q, times, _ = self.joint_path(plan)
        if q is None:
            return None
        Q = self._full(q)
        X = self.chain.frame_poses(Q, ["tool"])[:, 0]
        from scipy.spatial.transform import Rotation

        quat = Rotation.from_matrix(X[:, :3, :3]).as_quat()[:, [3, 0, 1, 2]]
        witness = outcome.where.get("witness", outcome.where.get("point"))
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
            scene=self.scene.source,
            outcome={
                "status": outcome.status,
                "where": outcome.where,
                "min_clearance": outcome.min_clearance,
                "details": dict(details),
            },
        )
        path = self._record_path(q)
        save_recording(rec, path, root=self.record_dir)
        return str(path)

    def _full(self, q: NDArray) -> NDArray:
        """Arm configurations (n, 7) with the fingers at the grasp opening, (n, 9)."""
        return np.hstack([q, np.full((len(q), self.chain.nq - 7), self.task.finger_opening)])

    def _record_path(self, q: NDArray) -> Path:
        assert self.record_dir is not None
        digest = hashlib.sha1(np.ascontiguousarray(q).tobytes()).hexdigest()[:10]
        return self.record_dir / f"drake_{os.getpid()}_{next(_COUNTER):05d}_{digest}.npz"

    # ------------------------------------------------------------------ simulate
    def simulate(self, q_path: NDArray[np.float64], times: NDArray[np.float64]) -> SimulationResult:
        """Simulate the timed joint path ``q_path`` (n, 7) at ``times`` (n,) s."""
        cfg, sim, task = self.config, self.sim, self.task
        plant = sim.plant
        hold, release, end = grasp_schedule(times, task.finger_opening, cfg)
        table = sim.reference.set_path(
            times, q_path, hold, DEFAULT_FINGER_OPENING, release, end, chain=self.chain
        )
        context = sim.diagram.CreateDefaultContext()
        pc = plant.GetMyContextFromRoot(context)
        plant.SetPositions(
            pc, sim.robot, np.r_[q_path[0], task.finger_opening, task.finger_opening]
        )
        X_WT0 = RigidTransform(RotationMatrix(table[0, 3:12].reshape(3, 3)), table[0, :3])
        plant.SetFreeBodyPose(pc, sim.cube, X_WT0)
        if sim.weld_id is not None:
            plant.SetConstraintActiveStatus(pc, sim.weld_id, True)
        simulator = Simulator(sim.diagram, context)
        monitor = RunMonitor(sim, context, self._classify, times, self._monitor_config)
        simulator.set_monitor(monitor)
        sim.controller.log.reset()
        wall0 = time.perf_counter()
        try:
            simulator.Initialize()
            monitor.sample(context)
            simulator.AdvanceTo(
                release
            )  # returns early if the monitor stops at a contact or a fault
            if monitor.fault is None and (monitor.contact is None or not cfg.stop_at_contact):
                if sim.weld_id is not None:
                    plant.SetConstraintActiveStatus(pc, sim.weld_id, False)
                simulator.AdvanceTo(end)
        except RuntimeError as exc:  # e.g. the contact solver failing on a diverged state
            monitor.fault = {
                "kind": "drake_error",
                "reason": f"Drake: {exc}",
                "t": float(context.get_time()),
            }
        wall = time.perf_counter() - wall0
        if monitor.fault is None:
            monitor.sample(context, force=True)
        cube_final = plant.GetFreeBodyPose(pc, sim.cube).translation().copy()
        goal_distance = float(np.linalg.norm(cube_final - task.place))
        if monitor.fault is not None and (
            monitor.contact is None or monitor.fault["t"] < monitor.contact["t"]
        ):
            status = "execution_failed"
        elif monitor.contact is not None:
            status = "collision"
        elif goal_distance > task.goal_tolerance:
            status = "missed_goal"
        else:
            status = "success"
        plan_p = self.chain.frame_poses(self._full(q_path), ["tool"])[:, 0, :3, 3]
        rec = monitor.recording(q_path, times, plan_p, self.scene.source)
        err = monitor.tracking_errors()
        return SimulationResult(
            status,
            monitor.contact,
            cube_final,
            goal_distance,
            monitor.min_clearance,
            float(err.max()) if len(err) else float("nan"),
            float(np.sqrt(np.mean(err**2))) if len(err) else float("nan"),
            float(context.get_time()),
            wall,
            rec,
            monitor.n_checks,
            monitor.fault,
            sim.controller.log.summary(sim.controller.period),
        )


def make_drake_executor(
    scene: Scene, config: DrakeExecutorConfig | None = None, record_dir: str | Path | None = None
) -> DrakeExecutor:
    """The ``drake`` executor for ``scene`` (wired by ``negfb feedback --executor drake``).

    ``record_dir`` overrides ``config.record_dir``.
    """
    cfg = config or DrakeExecutorConfig()
    if record_dir is not None:
        from dataclasses import replace

        cfg = replace(cfg, record_dir=str(record_dir))
    return DrakeExecutor(scene, cfg)
