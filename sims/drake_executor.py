"""The Drake executor of the Franka task: the pipeline with Drake simulating in process.

:func:`make_drake_executor` composes :class:`sims.arm_executor.ArmExecutor` (the FCL
pre-check, the limits validation, the recorder: see :mod:`sims.arm_executor`) with
:class:`DrakeSimulator`. Every plan the arm can run is simulated, colliding ones included,
as the paper's robot ran them (``DrakeExecutorConfig.simulate_all``, the default: a plan
the FCL check finds colliding is simulated too and judged by Drake; with it off, such a
plan is not simulated, ``details["drake"] = "skipped"``, which is faster). The timed joint
path is validated against the Panda's published limits first
(:func:`models.franka.timing.validate_timed_path`: position, velocity, acceleration, jerk,
torque and torque rate of the 1 kHz reference); a plan whose own times break one is timed
again within them (``details["retimed"]``), and one that still breaks one is refused as
``"execution_failed"`` with ``where["kind"] = "plan_limits"`` (``details["drake"] =
"refused"``).

:class:`DrakeSimulator` simulates the timed path (:mod:`sims.drake_scene`: the impedance
controller tracks it holding the cube, holds the last pose, releases the cube, and the
scene settles) and judges it from Drake's own contacts, watched after every step
(:mod:`sims.drake_monitor`): ``"collision"``, ``"missed_goal"`` (the cube's final centre
beyond the scene's ``goal_tolerance``), ``"success"``, or ``"execution_failed"`` for a
fault (``torque_limit``, ``diverged``, ``drake_error``). Positions in m, times in s from
the start of the path. docs/drake_executor.md lists every ``where`` and ``details`` field
and why the fault bounds are where they are.

Public API: :class:`DrakeSimulator`, :func:`make_drake_executor`, and the pipeline's
:class:`sims.arm_executor.DrakeExecutorConfig` and :class:`sims.arm_executor.SimulationResult`,
named here too.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from models.franka.robot import joint_limits
from negfb_control.scene import Scene
from sims.arm_executor import (
    ArmExecutor,
    ArmModel,
    DrakeExecutorConfig,
    SimulationResult,
    panda_pipeline,
    schedule_path,
    verdict,
)
from sims.drake_monitor import ContactClassifier, MonitorConfig, RunMonitor
from sims.drake_scene import SimDiagram

__all__ = [
    "DrakeSimulator",
    "make_drake_executor",
    "DrakeExecutorConfig",
    "SimulationResult",
]


class DrakeSimulator:
    """Simulate timed joint paths of the Franka task in Drake, in this process.

    Parameters
    ----------
    sim
        The diagram (:func:`sims.arm_executor.arm_diagram`): plant, controller, reference.
    arm
        :class:`sims.arm_executor.ArmModel` (the Panda).
    config
        :class:`sims.arm_executor.DrakeExecutorConfig` (the schedule, the fault bounds).
    scene
        The scene's file, named in the recordings.
    """

    def __init__(
        self, sim: SimDiagram, arm: ArmModel, config: DrakeExecutorConfig, scene: str
    ) -> None:
        self.sim, self.arm, self.config, self.scene = sim, arm, config, scene
        self.controller, self.reference = sim.control()
        self._classify = ContactClassifier(sim)
        self._monitor_config = MonitorConfig(
            speed_limits=config.max_speed_ratio * joint_limits(arm.model).velocity,
            max_tool_error=config.max_tool_error,
            max_torque_ratio=config.max_torque_ratio,
            record_period=config.record_period,
            clearance_period=config.clearance_period,
            stop_at_contact=config.stop_at_contact,
        )

    def simulate(self, q_path: NDArray[np.float64], times: NDArray[np.float64]) -> SimulationResult:
        """Simulate the timed joint path ``q_path`` (n, 7) at ``times`` (n,) s."""
        cfg, sim, task = self.config, self.sim, self.arm.task
        plant = sim.plant
        schedule = schedule_path(self.reference, self.arm, q_path, times, cfg)
        table = schedule.table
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
        self.controller.log.reset()
        wall0 = time.perf_counter()
        try:
            simulator.Initialize()
            monitor.sample(context)
            # returns early if the monitor stops at a contact or a fault
            simulator.AdvanceTo(schedule.release)
            if monitor.fault is None and (monitor.contact is None or not cfg.stop_at_contact):
                if sim.weld_id is not None:
                    plant.SetConstraintActiveStatus(pc, sim.weld_id, False)
                simulator.AdvanceTo(schedule.end)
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
        fault, contact = monitor.fault, monitor.contact
        # a fault after the first failing contact (stop_at_contact off) does not hide it
        first_fault = (
            fault if contact is None or (fault is not None and fault["t"] < contact["t"]) else None
        )
        status = verdict(first_fault, contact, goal_distance, task.goal_tolerance)
        rec = monitor.recording(q_path, times, self.arm.tool_path(q_path), self.scene)
        err = monitor.tracking_errors()
        return SimulationResult(
            status,
            contact,
            cube_final,
            goal_distance,
            monitor.min_clearance,
            float(err.max()) if len(err) else float("nan"),
            float(np.sqrt(np.mean(err**2))) if len(err) else float("nan"),
            float(context.get_time()),
            wall,
            rec,
            monitor.n_checks,
            fault,
            self.controller.log.summary(self.controller.period),
        )

    def close(self) -> None:
        """Nothing to release: the diagram lives as long as the simulator."""


def make_drake_executor(
    scene: Scene, config: DrakeExecutorConfig | None = None, record_dir: str | Path | None = None
) -> ArmExecutor[DrakeSimulator]:
    """The ``drake`` executor for ``scene`` (wired by ``negfb feedback --executor drake``).

    The pipeline of :mod:`sims.arm_executor` with :class:`DrakeSimulator`, on the Panda.
    ``record_dir`` overrides ``config.record_dir``.
    """
    return panda_pipeline(
        "drake",
        scene,
        config,
        record_dir,
        lambda sim, arm, cfg: DrakeSimulator(sim, arm, cfg, scene.source),
    )
