"""Hardware in the loop: the Franka task's plans run on a separate robot process at 1 kHz.

:func:`make_hil_executor` composes the pipeline of :mod:`sims.arm_executor` (the FCL
pre-check, the limit validation, the recorder, the same verdicts and ``Outcome`` fields as
``--executor drake``) with :class:`HilSimulator`, whose simulation is not stepped in this
process: the plant runs alone in a robot process
(:mod:`sims.robot_sim`, started once per simulator, restarted after it dies), paced to the
wall clock, and the Cartesian impedance controller (:class:`sims.impedance.CartesianImpedanceController`,
the same law and reference) is the client's control callback here
(:meth:`sims.robot_client.RobotClient.control`), sending torques over a ZeroMQ socket on
the loopback address every 1 ms. The controller sends its torque without gravity, rate
limited to 1 N m per tick, and the robot adds gravity, as on the real arm.

Faults end a run as ``"execution_failed"`` with ``where["kind"]`` naming them, and none
teaches the policy (:data:`negfb_control.interfaces.NON_TEACHING_FAULTS`):

- from the robot: ``communication_constraints_violation`` (20 commands in a row missed
  their 1 ms deadline), ``torque_limit`` and ``torque_rate_limit`` reflexes on the
  commands, ``diverged`` (a joint beyond its velocity limit), ``drake_error``;
- from the controller, as in process: ``torque_limit`` (the law demanded more than the
  limits) and ``diverged`` (the tool 0.1 m from its reference);
- from the link: ``robot_process_died`` and ``robot_timeout``.

``details["hil"]`` holds the run's timing: the robot's loop rate, the response latency
(state sent to command received, median and 99th percentile, ms), the jitter (standard
deviation and 99th percentile of the robot's tick period, ms), missed and late commands,
the longest run of misses, the robot's overruns (ticks its own step made late), and the
controller's compute time; and the injected faults (:class:`sims.robot_client.FaultInjection`).
``min_clearance`` is the FCL check's (the robot process queries no distances).

Public API: :class:`HilConfig`, :class:`HilSimulator`, :func:`make_hil_executor`.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import tempfile
import time
import weakref
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.errors import InputError
from negfb_control.scene import Scene
from sims.arm_executor import (
    ArmExecutor,
    ArmModel,
    DrakeExecutorConfig,
    SimulationResult,
    at_samples,
    panda_pipeline,
    schedule_path,
    verdict,
)
from sims.drake_scene import ARM_JOINTS, SimDiagram
from sims.impedance import REF_FINGER, REF_HOLD
from sims.link_control import LinkTorque
from sims.replay import Recording
from sims.robot_client import FaultInjection, RobotClient, RobotFault, RobotState, Torques

__all__ = ["HilConfig", "HilSimulator", "make_hil_executor"]

_PACKAGE_ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class HilConfig:
    """Settings of the link to the robot process.

    Parameters
    ----------
    start_timeout
        Longest wait (s) for the robot process to announce its address (it loads Drake).
    state_timeout
        Longest wait (s) for a state during a motion.
    result_timeout
        Longest wait (s) for the robot's result after a motion.
    stop_timeout
        Longest wait (s) for the robot process to exit when told to, before it is killed.
    faults
        Faults to inject into every motion.
    """

    start_timeout: float = 120.0
    state_timeout: float = 0.5
    result_timeout: float = 5.0
    stop_timeout: float = 2.0
    faults: FaultInjection = field(default_factory=FaultInjection)

    def __post_init__(self) -> None:
        for name in ("start_timeout", "state_timeout", "result_timeout", "stop_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"HilConfig.{name} must be positive")


def _stop(proc: subprocess.Popen[bytes] | None, client: RobotClient | None, timeout: float) -> None:
    """Close the link, then make sure the robot process has exited (and is reaped)."""
    if client is not None:
        try:
            client.close()
        except Exception:  # noqa: BLE001 -- closing must not raise on the way out
            pass
    if proc is None:
        return
    for signal_it in (None, proc.terminate, proc.kill):
        if signal_it is not None:
            signal_it()
        try:
            proc.wait(timeout)
            return
        except subprocess.TimeoutExpired:
            continue


class HilSimulator:
    """Run timed joint paths of the Franka task on a robot process (see the module docstring).

    Parameters
    ----------
    scene
        The Franka scene; it must come from a file (the robot process loads it).
    sim
        The diagram (:func:`sims.arm_executor.arm_diagram`) whose controller and reference
        drive the robot.
    arm
        :class:`sims.arm_executor.ArmModel` (the Panda).
    config
        :class:`sims.arm_executor.DrakeExecutorConfig` (the schedule, the fault bounds, the
        robot's scene settings).
    hil
        :class:`HilConfig`.
    """

    def __init__(
        self,
        scene: Scene,
        sim: SimDiagram,
        arm: ArmModel,
        config: DrakeExecutorConfig,
        hil: HilConfig | None = None,
    ) -> None:
        if not Path(scene.source).is_file():
            raise InputError(
                scene.source, None, "the hil executor's robot process loads the scene from its file"
            )
        self.scene, self.arm, self.config = scene, arm, config
        self.controller, self.reference = sim.control()
        self.hil = hil or HilConfig()
        self.process: subprocess.Popen[bytes] | None = None
        self.client: RobotClient | None = None
        self.address: str | None = None
        self._stderr: Any = None
        # stops the robot process when the simulator is collected, or at exit at the latest
        self._finalizer = weakref.finalize(self, _stop, None, None, 1.0)

    # ------------------------------------------------------------------ the robot process
    def start_robot(self) -> str:
        """Start the robot process if it is not running; returns its address.

        Raises
        ------
        RobotFault
            ``robot_timeout`` if it announces no address within ``start_timeout``, or
            ``robot_process_died`` if it exits first.
        """
        return self._connected().address

    def _connected(self) -> RobotClient:
        """The client of the running robot process, started first if it is not running."""
        if self.process is not None and self.process.poll() is None and self.client is not None:
            return self.client
        self.close()
        scene_cfg = {k: v for k, v in asdict(self.config.scene).items() if k != "impedance"}
        env = dict(
            os.environ,
            PYTHONPATH=os.pathsep.join([str(_PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")]),
        )
        self._stderr = tempfile.TemporaryFile()
        proc = self.process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sims.robot_sim",
                "--scene",
                str(self.scene.source),
                "--scene-config",
                json.dumps(scene_cfg),
            ],
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            stdin=subprocess.DEVNULL,
            env=env,
            cwd=str(_PACKAGE_ROOT),
        )
        stdout = proc.stdout
        assert stdout is not None, "Popen with stdout=PIPE gives the robot process's stdout"
        self._finalizer.detach()
        self._finalizer = weakref.finalize(self, _stop, proc, None, self.hil.stop_timeout)
        end = time.monotonic() + self.hil.start_timeout
        line = b""
        while time.monotonic() < end:
            ready, _, _ = select.select([stdout], [], [], 0.2)
            if ready:
                line = stdout.readline()
                if line.startswith(b"READY "):
                    break
            if proc.poll() is not None:
                reason = self._stderr_tail()
                self.close()
                raise RobotFault(
                    "robot_process_died",
                    f"the robot process exited before it was ready: {reason}",
                    0.0,
                )
        else:
            self.close()
            raise RobotFault(
                "robot_timeout",
                f"the robot process was not ready within {self.hil.start_timeout:g} s",
                0.0,
            )
        self.address = line.decode().split()[1]
        self.client = RobotClient(
            self.address, proc, self.hil.state_timeout, self.hil.result_timeout
        )
        return self.client

    def _stderr_tail(self) -> str:
        """The last line the robot process wrote on stderr (its error), or ``""``."""
        if self._stderr is None:
            return ""
        self._stderr.seek(0)
        lines = self._stderr.read().decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else ""

    def close(self) -> None:
        """Stop the robot process (asked, then terminated, then killed) and reap it."""
        proc, client = self.process, self.client
        self.process = self.client = None
        self._finalizer.detach()
        _stop(proc, client, self.hil.stop_timeout)
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    # ------------------------------------------------------------------ simulate
    def simulate(self, q_path: NDArray[np.float64], times: NDArray[np.float64]) -> SimulationResult:
        """Run the timed path ``q_path`` (n, 7) at ``times`` (n,) s on the robot process."""
        cfg, task, ctrl = self.config, self.arm.task, self.controller
        schedule = schedule_path(self.reference, self.arm, q_path, times, cfg)
        table, end = schedule.table, schedule.end
        start = np.r_[
            q_path[0], task.finger_opening, task.finger_opening, table[0, :3], table[0, 3:12]
        ]
        torque = LinkTorque(
            ctrl, table, float(times[-1]), cfg.max_tool_error, cfg.max_torque_ratio, ARM_JOINTS
        )
        wall0 = time.perf_counter()
        result: dict[str, Any]
        try:
            client = self._connected()

            def callback(state: RobotState, period: float) -> Torques:
                c = torque(state.time, state.x)
                ref = torque.reference(state.time)
                client.gripper_target = float(ref[REF_FINGER])
                client.gripper_holding = bool(ref[REF_HOLD] > 0.5)
                finished = torque.fault is not None or state.time >= end - 1e-9
                return Torques(c, motion_finished=finished)

            result = client.control(callback, start, self.hil.faults)
        except RobotFault as exc:
            self.close()  # a dead or silent robot is restarted for the next plan
            result = {
                "status": "fault",
                "fault": exc.as_fault(),
                "contact": None,
                "t": exc.t,
                "cube_final": [float("nan")] * 3,
                "stats": {},
                "rows": [],
                "client": {},
            }
        wall = time.perf_counter() - wall0
        fault, contact = result.get("fault"), result.get("contact")
        if torque.fault is not None and fault is None:
            fault = torque.fault
        cube_final = np.asarray(result["cube_final"], dtype=float)
        goal_distance = float(np.linalg.norm(cube_final - task.place))
        at_samples(times, fault, contact)
        rec = self._recording(result.get("rows", []), table, q_path, times, contact)
        max_error, rms_error = torque.tracking()
        return SimulationResult(
            verdict(fault, contact, goal_distance, task.goal_tolerance),
            contact,
            cube_final,
            goal_distance,
            float("nan"),
            max_error,
            rms_error,
            float(result.get("t", 0.0)),
            wall,
            rec,
            int(result.get("stats", {}).get("ticks", 0)),
            fault,
            ctrl.log.summary(ctrl.period),
            ran="hil",
            extra_details={"hil": self._timing(result)},
        )

    def _timing(self, result: dict[str, Any]) -> dict[str, Any]:
        s = result.get("stats", {})
        period = s.get("period_ms", {})
        return {
            "loop_rate_hz": s.get("loop_rate_hz"),
            "ticks": s.get("ticks"),
            "latency_ms": {k: s.get("response_ms", {}).get(k) for k in ("median", "p99", "max")},
            "jitter_ms": {
                "std": period.get("std"),
                "p99_period": period.get("p99"),
                "median_period": period.get("median"),
            },
            "missed_deadlines": s.get("missed"),
            "late_commands": s.get("late"),
            "max_consecutive_missed": s.get("max_consecutive_missed"),
            "robot_overruns": s.get("overruns"),
            "robot_step_ms": s.get("step_ms"),
            "client": result.get("client", {}),
            "injected": self.hil.faults.active,
        }

    def _recording(
        self,
        rows: list[list[float]],
        table: NDArray,
        q_path: NDArray,
        times: NDArray,
        contact: dict[str, Any] | None,
    ) -> Recording:
        R = np.asarray(rows, dtype=float).reshape(-1, 20)
        k = np.minimum(np.round(R[:, 0] / self.controller.period).astype(int), len(table) - 1)
        return Recording(
            t=R[:, 0],
            q=R[:, 1:10],
            cube_quat=R[:, 10:14],
            cube_p=R[:, 14:17],
            p_WT=R[:, 17:20],
            p_WT_ref=table[k, :3],
            plan_q=np.asarray(q_path),
            plan_times=np.asarray(times),
            plan_p=self.arm.tool_path(q_path),
            contact_point=np.asarray(contact["contact_point"]) if contact else np.full(3, np.nan),
            scene=self.scene.source,
            outcome={},
        )


def make_hil_executor(
    scene: Scene,
    config: DrakeExecutorConfig | None = None,
    record_dir: str | Path | None = None,
    hil: HilConfig | None = None,
) -> ArmExecutor[HilSimulator]:
    """The ``hil`` executor for ``scene`` (wired by ``negfb feedback --executor hil``).

    The pipeline of :mod:`sims.arm_executor` with :class:`HilSimulator`, on the Panda.
    ``record_dir`` overrides ``config.record_dir``.
    """
    return panda_pipeline(
        "hil",
        scene,
        config,
        record_dir,
        lambda sim, arm, cfg: HilSimulator(scene, sim, arm, cfg, hil),
    )
