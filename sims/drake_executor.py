"""The simulated executor of the Franka task: the FCL pre-check, then Drake.

:class:`DrakeExecutor` satisfies :class:`negfb_control.interfaces.Executor` by shape:
``execute(plan) -> Outcome``. For one plan it

1. runs the FCL check (:class:`models.franka_executor.FrankaCheckExecutor`); if the check
   already fails, the simulation is skipped (``details["drake"] = "skipped"``) and the
   check's outcome is returned, unless ``DrakeExecutorConfig.simulate_all``;
2. simulates the plan (:mod:`sims.drake_scene`): the robot starts at the path's first
   configuration holding the cube on the table at the pick pose, the impedance controller
   tracks the timed path, holds the last pose for ``hold_time``, opens the fingers and
   releases the cube, and the scene settles for ``settle_time``;
3. judges from Drake's own contact results, checked after every plant step:
   any contact of a robot link, a finger or the cube with an obstacle (the box; the table
   too, except the cube resting on it and the base standing on it), of the cube with a link
   other than the hand and fingers, or between links the SRDF does not exempt, is a
   ``"collision"`` with ``where = {"obstacle", "body", "sample", "t", "point",
   "contact_point", "force", "kind": "drake_contact"}`` (``point`` is the tool position
   p_WT then, as the FCL check reports it; ``contact_point`` is Drake's contact point, m;
   ``t`` in s from the start of the path; ``sample`` the plan sample nearest in time);
   otherwise the cube's final centre farther than the scene's ``goal_tolerance`` from the
   place pose is ``"missed_goal"`` (``where = {"distance"}``); else ``"success"``;
4. stops the run as a fault, ``"execution_failed"`` with ``where = {"kind", "reason", "t",
   ...}``, when (whichever comes first, and before any failing contact):

   - ``kind = "torque_limit"``: the impedance law demanded more than
     ``max_torque_ratio`` times a joint's torque limit (the Panda's 87 / 12 N m). The
     controller clips its output to those limits, so the simulated arm never receives
     more; but a clipped law is no longer the impedance the plan was checked under (the
     arm lags and the path is not the one verified), and the real Franka stops with a
     reflex rather than run it. ``where`` names the joint, the demanded and the limit
     torque. ``max_torque_ratio=None`` only records the clipping (``details["torque"]``);
   - ``kind = "diverged"``: the state is not finite, an arm joint moves faster than
     ``max_speed_ratio`` times its velocity limit (2.175 / 2.61 rad/s; the real arm's
     reflex trips there), or the tool is farther than ``max_tool_error`` (0.1 m, twice
     the controller's 0.05 m error clip) from its reference: the simulation, or the
     controller, has lost the arm. A verified demonstration peaks at 0.7 of the torque
     limits, 0.6 of the velocity limits and 1 mm of tool error;
   - ``kind = "drake_error"``: Drake raised during the simulation (its message is kept).

``Outcome.details`` holds the FCL verdict (``fcl_status``, ``fcl_min_clearance``),
whether they agree, ``torque`` (:meth:`sims.impedance.TorqueLog.summary`: the law's peak
demand against the limits, and how long it was clipped), the tracking error of the tool against the reference (``max`` and
``rms``, m, over the path), timings (``sim_time_s``, ``wall_time_s``, ``realtime_factor``),
the cube's final position, and ``recording``: the path of the NPZ replay file
(:mod:`sims.replay`) when a recording directory is set (``DrakeExecutorConfig.record_dir``
or the environment variable ``NEGFB_RECORD_DIR``).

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
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from models.fk import JointChain
from models.franka import joint_limits, load_panda
from models.franka_executor import FrankaCheckExecutor
from models.franka_plan import JointPlanner
from negfb_control.interfaces import Outcome, Plan
from negfb_control.scene import Scene
from sims.drake_scene import DrakeSceneConfig, SimDiagram, build_diagram
from sims.replay import Recording, save_recording

__all__ = ["DrakeExecutorConfig", "DrakeExecutor", "SimulationResult", "make_drake_executor", "RECORD_DIR_ENV"]

RECORD_DIR_ENV = "NEGFB_RECORD_DIR"
_COUNTER = itertools.count()


@dataclass(frozen=True)
class DrakeExecutorConfig:
    """Settings of the simulated execution.

    Parameters
    ----------
    scene
        :class:`sims.drake_scene.DrakeSceneConfig` (time step, contact model, gains, grasp).
    precheck
        Run the FCL check first and skip the simulation when it fails.
    simulate_all
        Simulate even when the pre-check fails (to compare FCL and Drake); the Drake
        verdict is returned.
    stop_at_contact
        End the simulation at the first failing contact (saves time in the loop).
    hold_time, settle_time
        Seconds the last pose is held before the release, and after it.
    record_period
        Sampling period (s) of the recording and of the tracking error.
    clearance_period
        Period (s) of the signed-distance query that gives ``min_clearance``.
    record_dir
        Where the NPZ recordings go (default ``$NEGFB_RECORD_DIR``; none if unset).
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
    """

    scene: DrakeSceneConfig = field(default_factory=DrakeSceneConfig)
    precheck: bool = True
    simulate_all: bool = False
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

    def __post_init__(self) -> None:
        for name in ("hold_time", "settle_time"):
            if getattr(self, name) < 0:
                raise ValueError(f"DrakeExecutorConfig.{name} must be non-negative")
        if not self.record_period > 0 or not self.clearance_period > 0:
            raise ValueError("DrakeExecutorConfig.record_period and clearance_period must be positive")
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
    (a fault: ``fault`` says which, see the module docstring); ``contact`` the first failing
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

    @property
    def success(self) -> bool:
        return self.status == "success"

    @property
    def realtime_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")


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

            scene_cfg = replace(scene_cfg, impedance=replace(scene_cfg.impedance, load_mass=scene_cfg.cube_mass))
        self.sim = build_diagram(scene, scene_cfg)
        self.task = self.sim.task
        self.checker = FrankaCheckExecutor(scene) if cfg.precheck or cfg.simulate_all else None
        # one plan-to-joint-path step (and Pinocchio model, for the reference's FK too): the
        # checker's if there is one
        self.planner = (self.checker.planner if self.checker is not None
                        else JointPlanner(self.task, load_panda()[0]))
        self._model = self.planner.model
        self.chain = JointChain(self._model)
        rd = cfg.record_dir if cfg.record_dir is not None else os.environ.get(RECORD_DIR_ENV)
        self.record_dir = Path(rd) if rd else None
        self._classify = _ContactClassifier(self.sim)

    # ------------------------------------------------------------------ the plan
    def joint_path(self, plan: Plan) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None, str]:
        """The plan's joint path (n, 7) and times (n,) in s from 0, by IK
        (:class:`models.franka_plan.JointPlanner`) where the plan has only a trajectory and
        with the timing derived where it has none; ``(None, None, reason)`` if impossible."""
        duration = self.config.duration or self.task.duration
        path = self.planner.joint_path(plan, duration)
        if path.failure is not None:
            return None, None, path.failure["reason"]
        q, times = np.asarray(path.q, dtype=float)[:, :7], path.times
        if times is None:
            if plan.trajectory is not None and len(plan.trajectory.t) == len(q):
                times = plan.trajectory.t * duration
            else:
                times = np.linspace(0.0, duration, len(q))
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
                return Outcome(fcl.status, fcl.where, fcl.min_clearance, dict(fcl.details, drake="skipped"))
            if not fcl.success and cfg.precheck and not cfg.simulate_all:
                details = dict(fcl.details, drake="skipped", fcl_status=fcl.status)
                outcome = Outcome(fcl.status, fcl.where, fcl.min_clearance, details)
                if self.record_dir is not None:
                    self._record_unsimulated(plan, outcome)
                return outcome
        q, times, reason = self.joint_path(plan)
        if q is None:
            return Outcome("execution_failed", {"reason": reason}, details={"drake": "not run"})
        result = self.simulate(q, times)
        details: dict[str, Any] = {
            "drake": "simulated",
            "max_tracking_error": result.max_tracking_error,
            "rms_tracking_error": result.rms_tracking_error,
            "sim_time_s": result.sim_time_s, "wall_time_s": result.wall_time_s,
            "realtime_factor": result.realtime_factor,
            "cube_final": result.cube_final.tolist(), "goal_distance": result.goal_distance,
            "torque": result.torque,
        }
        if fcl is not None:
            details.update(fcl_status=fcl.status, fcl_min_clearance=fcl.min_clearance,
                           agree=fcl.status == result.status)
            if fcl.status == "collision":
                details["fcl_where"] = {k: fcl.where.get(k) for k in ("obstacle", "body", "t", "point")}
        if result.status == "execution_failed":
            where = dict(result.fault)
        elif result.status == "collision":
            where = dict(result.contact)
        elif result.status == "missed_goal":
            where = {"distance": result.goal_distance}
        else:
            where = {}
        outcome = Outcome(result.status, where, result.min_clearance, details)
        if self.record_dir is not None:
            path = self._record_path(q)
            result.recording.outcome = {"status": outcome.status, "where": outcome.where,
                                        "min_clearance": outcome.min_clearance,
                                        "details": {k: v for k, v in details.items() if k != "recording"}}
            save_recording(result.recording, path)
            details["recording"] = str(path)
        return outcome

    def _record_unsimulated(self, plan: Plan, outcome: Outcome) -> None:
        """Record a plan the pre-check rejected: the planned motion itself, the cube in the
        hand, and the FCL contact (its witness point on the body)."""
        q, times, _ = self.joint_path(plan)
        if q is None:
            return
        n = len(q)
        Q = np.hstack([q, np.full((n, 2), self.task.finger_opening)])
        X = self.chain.frame_poses(Q, ["tool"])[:, 0]
        from scipy.spatial.transform import Rotation

        quat = Rotation.from_matrix(X[:, :3, :3]).as_quat()[:, [3, 0, 1, 2]]
        witness = outcome.where.get("witness", outcome.where.get("point"))
        rec = Recording(t=times, q=Q, cube_quat=quat, cube_p=X[:, :3, 3], p_WT=X[:, :3, 3], p_WT_ref=X[:, :3, 3],
                        plan_q=q, plan_times=times, plan_p=X[:, :3, 3],
                        contact_point=np.asarray(witness if witness is not None else [np.nan] * 3, dtype=float),
                        scene=self.scene.source,
                        outcome={"status": outcome.status, "where": outcome.where, "min_clearance": outcome.min_clearance,
                                 "details": dict(outcome.details)})
        path = self._record_path(q)
        save_recording(rec, path)
        outcome.details["recording"] = str(path)

    def _record_path(self, q: NDArray) -> Path:
        assert self.record_dir is not None
        digest = hashlib.sha1(np.ascontiguousarray(q).tobytes()).hexdigest()[:10]
        return self.record_dir / f"drake_{os.getpid()}_{next(_COUNTER):05d}_{digest}.npz"

    # ------------------------------------------------------------------ simulate
    def simulate(self, q_path: NDArray[np.float64], times: NDArray[np.float64]) -> SimulationResult:
        """Simulate the timed joint path ``q_path`` (n, 7) at ``times`` (n,) s."""
        cfg, sim, task = self.config, self.sim, self.task
        plant = sim.plant
        T = float(times[-1])
        release = T + cfg.hold_time
        end = release + cfg.settle_time
        hold = task.finger_opening - 0.003  # squeeze: aim 3 mm inside the cube's faces
        table = sim.reference.set_path(times, q_path, hold, 0.04, release, end, chain=self.chain)
        context = sim.diagram.CreateDefaultContext()
        pc = plant.GetMyContextFromRoot(context)
        plant.SetPositions(pc, sim.robot, np.r_[q_path[0], task.finger_opening, task.finger_opening])
        X_WT0 = RigidTransform(RotationMatrix(table[0, 3:12].reshape(3, 3)), table[0, :3])
        plant.SetFreeBodyPose(pc, sim.cube, X_WT0)
        if sim.weld_id is not None:
            plant.SetConstraintActiveStatus(pc, sim.weld_id, True)
        simulator = Simulator(sim.diagram, context)
        monitor = _Monitor(self, context, times, T, cfg.stop_at_contact)
        simulator.set_monitor(monitor)
        sim.controller.log.reset()
        wall0 = time.perf_counter()
        try:
            simulator.Initialize()
            monitor.sample(context)
            simulator.AdvanceTo(release)  # returns early if the monitor stops at a contact or a fault
            if monitor.fault is None and (monitor.contact is None or not cfg.stop_at_contact):
                if sim.weld_id is not None:
                    plant.SetConstraintActiveStatus(pc, sim.weld_id, False)
                simulator.AdvanceTo(end)
        except RuntimeError as exc:  # e.g. the contact solver failing on a diverged state
            monitor.fault = {"kind": "drake_error", "reason": f"Drake: {exc}", "t": float(context.get_time())}
        wall = time.perf_counter() - wall0
        if monitor.fault is None:
            monitor.sample(context, force=True)
        cube_final = plant.GetFreeBodyPose(pc, sim.cube).translation().copy()
        goal_distance = float(np.linalg.norm(cube_final - task.place))
        if monitor.fault is not None and (monitor.contact is None or monitor.fault["t"] < monitor.contact["t"]):
            status = "execution_failed"
        elif monitor.contact is not None:
            status = "collision"
        elif goal_distance > task.goal_tolerance:
            status = "missed_goal"
        else:
            status = "success"
        rec = monitor.recording(q_path, times, table)
        err = monitor.tracking_errors()
        return SimulationResult(status, monitor.contact, cube_final, goal_distance, monitor.min_clearance,
                                float(err.max()) if len(err) else float("nan"),
                                float(np.sqrt(np.mean(err**2))) if len(err) else float("nan"),
                                float(context.get_time()), wall, rec, monitor.n_checks, monitor.fault,
                                sim.controller.log.summary(sim.controller.period))


class _ContactClassifier:
    """Which point-pair contacts are failures, by geometry id."""

    def __init__(self, sim: SimDiagram) -> None:
        plant = sim.plant
        inspector = sim.scene_graph.model_inspector()
        self.body_of: dict[Any, str] = {}
        self.kind_of: dict[Any, str] = {}  # "robot", "cube", "obstacle"
        for i in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(i))
            for g in plant.GetCollisionGeometriesForBody(body):
                if i in sim.obstacle_bodies:
                    self.body_of[g], self.kind_of[g] = sim.obstacle_bodies[i], "obstacle"
                elif body.index() == sim.cube.index():
                    self.body_of[g], self.kind_of[g] = "cube", "cube"
                else:
                    self.body_of[g], self.kind_of[g] = body.name(), "robot"
        del inspector
        self.hand_links = {"panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_hand_tcp"}
        self.supports = {"table"}
        self._memo: dict[tuple[Any, Any], tuple[str, str] | None] = {}

    def failing(self, id_a: Any, id_b: Any) -> tuple[str, str] | None:
        """``(body, other)`` for a failing contact, else ``None`` (memoised per pair)."""
        key = (id_a, id_b)
        if key not in self._memo:
            self._memo[key] = self._failing(id_a, id_b)
        return self._memo[key]

    def _failing(self, id_a: Any, id_b: Any) -> tuple[str, str] | None:
        ka, kb = self.kind_of.get(id_a), self.kind_of.get(id_b)
        a, b = self.body_of.get(id_a, "?"), self.body_of.get(id_b, "?")
        if kb in ("robot", "cube") and ka == "obstacle":
            ka, kb, a, b = kb, ka, b, a
        if kb == "obstacle":
            if ka == "cube" and b in self.supports:
                return None
            return a, b
        if {ka, kb} == {"cube", "robot"}:
            link = a if ka == "robot" else b
            return None if link in self.hand_links else ("cube", link)
        if ka == "robot" and kb == "robot":
            return a, b
        return None


class _Monitor:
    """Called by the simulator after every step: contact check, recording, clearance."""

    def __init__(self, executor: DrakeExecutor, context: Any, times: NDArray, T: float, stop: bool) -> None:
        self.ex = executor
        sim = executor.sim
        self.plant, self.sim = sim.plant, sim
        self.pc = sim.plant.GetMyContextFromRoot(context)
        self.sgc = sim.scene_graph.GetMyContextFromRoot(context)
        self.times, self.T, self.stop = times, T, stop
        self.tool = sim.plant.GetFrameByName("panda_hand_tcp", sim.robot)
        self.contact: dict[str, Any] | None = None
        self.fault: dict[str, Any] | None = None
        cfg = executor.config
        self.max_torque_ratio, self.max_tool_error = cfg.max_torque_ratio, cfg.max_tool_error
        self.speed_limits = cfg.max_speed_ratio * joint_limits(executor._model).velocity
        self.torque_log = sim.controller.log
        self.arm_joints = [sim.plant.GetJointByName(f"panda_joint{i}", sim.robot).name() for i in range(1, 8)]
        self.min_clearance = float("inf")
        self.n_checks = 0
        self._next_record = 0.0
        self._next_clear = 0.0
        self.rows: list[NDArray] = []
        cls = executor._classify
        self._pairs = [(g, o) for g, k in cls.kind_of.items() if k in ("robot", "cube")
                       for o, ko in cls.kind_of.items() if ko == "obstacle"
                       and not (k == "cube" and cls.body_of[o] in cls.supports)
                       and not (cls.body_of[g] == "panda_link0" and cls.body_of[o] == "table")]
        self._contact_port = sim.plant.get_contact_results_output_port()
        self._query_port = sim.scene_graph.get_query_output_port()

    def __call__(self, context: Any) -> EventStatus:
        self.n_checks += 1
        cr = self._contact_port.Eval(self.pc)
        cls = self.ex._classify
        for i in range(cr.num_point_pair_contacts()):
            info = cr.point_pair_contact_info(i)
            pp = info.point_pair()
            hit = cls.failing(pp.id_A, pp.id_B)
            if hit is not None and self.contact is None:
                self._record_contact(context, hit, info.contact_point(), info.contact_force(), pp.depth)
        for i in range(cr.num_hydroelastic_contacts()):  # only with grasp = "friction"
            info = cr.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            hit = cls.failing(surface.id_M(), surface.id_N())
            if hit is not None and self.contact is None:
                self._record_contact(context, hit, surface.centroid(), info.F_Ac_W().translational(), float("nan"))
        if self.fault is None:
            self.fault = self._check_fault(context)
        if self.fault is not None:
            return EventStatus.ReachedTermination(None, self.fault["kind"])
        self.sample(context)
        if self.fault is not None:  # the tool error is checked on the recorded samples
            return EventStatus.ReachedTermination(None, self.fault["kind"])
        if self.contact is not None and self.stop:
            return EventStatus.ReachedTermination(None, "contact")
        return EventStatus.Succeeded()

    def _fault(self, context: Any, kind: str, reason: str, **extra: Any) -> dict[str, Any]:
        t = float(context.get_time())
        return {"kind": kind, "reason": reason, "t": t, "sample": int(np.argmin(np.abs(self.times - t))), **extra}

    def _check_fault(self, context: Any) -> dict[str, Any] | None:
        """A ``torque_limit`` or ``diverged`` fault at this step (module docstring), else ``None``."""
        x = self.plant.GetPositionsAndVelocities(self.pc, self.sim.robot)
        t = float(context.get_time())
        if not np.all(np.isfinite(x)):
            return self._fault(context, "diverged", f"the robot's state is not finite at t = {t:.3f} s")
        log = self.torque_log
        if self.max_torque_ratio is not None and log.first_excess is not None:
            j = int(np.argmax(log.peak_ratio))
            if not log.peak_ratio[j] <= self.max_torque_ratio:
                limit = float(log.limits[j])
                demanded = float(log.peak_ratio[j] * limit)
                return self._fault(
                    context, "torque_limit",
                    f"{self.arm_joints[j]} demanded {demanded:.1f} N m, {log.peak_ratio[j]:.1f} times its "
                    f"{limit:g} N m limit, by t = {t:.3f} s (first exceeded at t = {log.first_excess['t']:.3f} s)",
                    joint=self.arm_joints[j], demanded_Nm=demanded, limit_Nm=limit,
                    ratio=float(log.peak_ratio[j]), clipped_ticks=log.clipped_ticks)
        v = np.abs(x[self.plant.num_positions(self.sim.robot):][:7])
        ratio = v / self.speed_limits
        j = int(np.argmax(ratio))
        if ratio[j] > 1.0:
            return self._fault(
                context, "diverged",
                f"{self.arm_joints[j]} moves at {v[j]:.2f} rad/s, beyond its bound {self.speed_limits[j]:.3g} rad/s, "
                f"at t = {t:.3f} s", joint=self.arm_joints[j], speed=float(v[j]), bound=float(self.speed_limits[j]))
        return None

    def _record_contact(self, context: Any, hit: tuple[str, str], point: Any, force: Any, depth: float) -> None:
        t = float(context.get_time())
        p_WT = self.tool.CalcPoseInWorld(self.pc).translation()
        self.contact = {
            "obstacle": hit[1], "body": hit[0],
            "sample": int(np.argmin(np.abs(self.times - t))), "t": t,
            "point": p_WT.tolist(), "contact_point": np.asarray(point).tolist(),
            "force": float(np.linalg.norm(force)), "depth": float(depth), "kind": "drake_contact",
        }
        self.sample(context, force=True)

    def sample(self, context: Any, force: bool = False) -> None:
        t = float(context.get_time())
        if t + 1e-9 >= self._next_clear:
            self._next_clear = t + self.ex.config.clearance_period
            self._clearance()
        if not force and t + 1e-9 < self._next_record:
            return
        self._next_record = t + self.ex.config.record_period
        q = self.plant.GetPositions(self.pc, self.sim.robot)
        X_WC = self.plant.GetFreeBodyPose(self.pc, self.sim.cube)
        p_WT = self.tool.CalcPoseInWorld(self.pc).translation()
        k = min(int(round(t / self.sim.reference.period)), len(self.sim.reference.table) - 1)
        p_ref = self.sim.reference.table[k, :3]
        quat = X_WC.rotation().ToQuaternion()
        self.rows.append(np.r_[t, q, quat.wxyz(), X_WC.translation(), p_WT, p_ref])
        error = float(np.linalg.norm(p_WT - p_ref))
        if self.fault is None and not error <= self.max_tool_error:
            self.fault = self._fault(context, "diverged",
                                     f"the tool is {error:.3f} m from its reference (bound {self.max_tool_error:g} m) "
                                     f"at t = {t:.3f} s", tool_error=error, point=p_WT.tolist())

    def _clearance(self) -> None:
        qo = self._query_port.Eval(self.sgc)
        best = self.min_clearance
        for g, o in self._pairs:
            d = qo.ComputeSignedDistancePairClosestPoints(g, o).distance
            best = min(best, d)
        self.min_clearance = float(best)

    def tracking_errors(self) -> NDArray[np.float64]:
        R = np.asarray(self.rows)
        if not len(R):
            return np.zeros(0)
        on_path = R[:, 0] <= self.T + 1e-9
        return np.linalg.norm(R[on_path, 17:20] - R[on_path, 20:23], axis=1)

    def recording(self, q_path: NDArray, times: NDArray, table: NDArray) -> Recording:
        R = np.asarray(self.rows)
        X = self.ex.chain.frame_poses(
            np.hstack([q_path, np.full((len(q_path), self.ex.chain.nq - 7), self.ex.task.finger_opening)]), ["tool"])
        return Recording(
            t=R[:, 0], q=R[:, 1:10], cube_quat=R[:, 10:14], cube_p=R[:, 14:17], p_WT=R[:, 17:20],
            p_WT_ref=R[:, 20:23], plan_q=np.asarray(q_path), plan_times=np.asarray(times),
            plan_p=X[:, 0, :3, 3], contact_point=(np.asarray(self.contact["contact_point"]) if self.contact
                                                  else np.full(3, np.nan)),
            scene=self.ex.scene.source, outcome={})


def make_drake_executor(scene: Scene, config: DrakeExecutorConfig | None = None,
                        record_dir: str | Path | None = None) -> DrakeExecutor:
    """The ``drake`` executor for ``scene`` (wired by ``negfb feedback --executor drake``).

    ``record_dir`` overrides ``config.record_dir`` (and ``$NEGFB_RECORD_DIR``).
    """
    cfg = config or DrakeExecutorConfig()
    if record_dir is not None:
        from dataclasses import replace

        cfg = replace(cfg, record_dir=str(record_dir))
    return DrakeExecutor(scene, cfg)
