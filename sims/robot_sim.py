"""A robot process: the Drake plant of the Franka task alone, paced to the wall clock at 1 kHz.

    python -m sims.robot_sim --scene models/scenes/franka_pick_place.toml

It binds one ZeroMQ ``PAIR`` socket on the loopback address only (``tcp://127.0.0.1``, a
free port), prints ``READY tcp://127.0.0.1:PORT`` on stdout, and serves motions one after
another to the one client (:class:`sims.robot_client.RobotClient`), as the Franka's
control box serves libfranka:

- the client sends ``START`` (the arm's and fingers' start, the held cube's pose);
- every 1 ms tick of the wall clock the robot sends ``STATE`` (tick number, time, q and
  dq of the 9 joints, the joint torques tau_J applied in the last tick) and waits for the
  ``COMMAND`` of that tick: the 7 desired torques *without gravity* (the robot adds its
  own gravity compensation, as the real arm does), the gripper's target and whether it
  holds the cube, and "motion finished";
- a command that does not arrive within 1 ms of its state is a missed deadline: counted,
  and the last command is held. :data:`MAX_CONSECUTIVE_MISSES` (20) in a row stop the
  motion with a ``communication_constraints_violation`` fault: libfranka's documented
  behaviour (its troubleshooting page, "Motion stopped due to discontinuities or
  communication_constraints_violation": the arm stops when it does not receive a command
  packet in time for 20 cycles in a row). A command of an older tick is discarded (late);
- reflexes on the commands received: a torque (with gravity) beyond a joint's limit
  (``torque_limit``), a torque change beyond the 1000 N m/s torque rate, 1 N m per tick
  since the previous command received (``torque_rate_limit``, from the second command on), a joint faster than its velocity
  limit (``diverged``), all from :data:`models.franka.limits.PANDA_LIMITS`; and Drake's
  contacts, classified as the in-process executor does (:class:`sims.drake_monitor.ContactClassifier`),
  stop a motion as a ``collision``;
- at the end (the client's "motion finished", a fault, a contact, or ``max_time``) the
  robot sends ``RESULT``: JSON with the status, the fault or contact, the cube's final
  pose, the timing statistics of the run and a 100 Hz log of the state and the cube.

The process exits when the client sends ``QUIT``, when nothing starts a motion within
``--idle-timeout`` seconds, or when its parent process is gone, so that it never outlives
the executor that started it. Messages are fixed-layout little-endian float64 arrays (no
pickles); :func:`pack` and :func:`unpack` are shared with the client.

No message ends the process but ``QUIT``. A message that is malformed (too short, not whole
float64s, an unknown kind, the wrong number of values), or a ``START`` or ``COMMAND`` whose
values are not finite or out of range (:func:`check_start`, :func:`check_command`), stops
the motion if one is running and is answered with ``ERROR``: the ``RESULT`` JSON with
status ``"fault"`` and the fault's kind ``bad_message``, ``bad_start`` or ``bad_command``
(and the motion's log so far); the process then serves the next ``START``. ``RESULT`` and
``ERROR`` carry ``motion``, the tick number field of the ``START`` they answer (``None``
for an error outside a motion), so that a client can tell an answer to its motion from a
stale one. Well-formed commands that arrive between motions are stragglers of the last one
and are dropped silently. Messages over :data:`MAX_MESSAGE_BYTES` are refused by ZeroMQ
itself (it drops the connection, which the client's socket re-establishes), unanswered.
The command line checks every option, the scene and ``--scene-config`` before it binds a
socket: a bad one is one line on stderr naming it, and exit status 2.

Public API: :class:`RobotSimConfig`, :class:`RobotSim`, :func:`pack`, :func:`unpack`,
:func:`serve`, :func:`main`, the message kinds and :data:`MAX_CONSECUTIVE_MISSES`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import struct
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "RobotSimConfig",
    "RobotSim",
    "pack",
    "unpack",
    "serve",
    "main",
    "summarise_durations",
    "check_start",
    "check_command",
    "parse_scene_config",
    "MAX_CONSECUTIVE_MISSES",
    "MAX_MESSAGE_BYTES",
    "START",
    "STATE",
    "COMMAND",
    "RESULT",
    "ERROR",
    "QUIT",
    "LOOPBACK",
    "N_STATE",
    "N_COMMAND",
    "N_START",
]

#: Consecutive missed commands that stop a motion (libfranka's documented 20).
MAX_CONSECUTIVE_MISSES = 20
LOOPBACK = "127.0.0.1"
START, STATE, COMMAND, RESULT, QUIT, ERROR = b"S", b"T", b"C", b"R", b"Q", b"E"
#: Largest message the robot accepts (bytes; ZeroMQ's ``MAXMSGSIZE``): the longest valid
#: one, a ``START``, is 177 bytes.
MAX_MESSAGE_BYTES = 1 << 16
#: Slack on the START's joint positions beyond the Panda's limits (rad), and the range of
#: a finger's position or target (m; the Panda Hand's travel is 0 to 0.04 m a finger), of the
#: cube's position (m from the robot's base) and of a START's rotation's orthonormality.
START_JOINT_SLACK = 0.05
FINGER_RANGE = (-0.005, 0.045)
CUBE_REACH = 5.0
ROTATION_TOLERANCE = 1e-6
#: floats of each message after its kind and tick number
N_STATE = 1 + 9 + 9 + 7  # t, q, dq, tau_J
N_COMMAND = 7 + 3  # tau (no gravity), finger target, holding, motion finished
N_START = 9 + 3 + 9  # q (arm, fingers), p_WC, R_WC row-major
_HEAD = struct.Struct("<cq")


def pack(kind: bytes, seq: int, values: NDArray[np.float64] | None = None) -> bytes:
    """One message: its kind (one byte), tick number and float64 values (little-endian)."""
    body = b"" if values is None else np.asarray(values, dtype="<f8").tobytes()
    return _HEAD.pack(kind, seq) + body


def unpack(msg: bytes, n_values: int | None = None) -> tuple[bytes, int, NDArray[np.float64]]:
    """``(kind, seq, values)`` of a message; ``ValueError`` if it is malformed."""
    if len(msg) < _HEAD.size or (len(msg) - _HEAD.size) % 8:
        raise ValueError(f"malformed message of {len(msg)} bytes")
    kind, seq = _HEAD.unpack_from(msg)
    values = np.frombuffer(msg, dtype="<f8", offset=_HEAD.size)
    if n_values is not None and len(values) != n_values:
        raise ValueError(f"a {kind!r} message holds {n_values} values, got {len(values)}")
    return kind, seq, values


def check_start(values: NDArray[np.float64]) -> str | None:
    """What is wrong with a ``START``'s values (:data:`N_START`,), or ``None``.

    Finite; the arm within the Panda's joint limits (with :data:`START_JOINT_SLACK`), the
    fingers within :data:`FINGER_RANGE`, the cube within :data:`CUBE_REACH` of the base and
    its rotation a proper rotation matrix (to :data:`ROTATION_TOLERANCE`): what Drake needs
    to set the state without failing (a NaN or a 1e300 ends it otherwise).
    """
    from models.franka.limits import PANDA_LIMITS

    v = np.asarray(values, dtype=float)
    if v.shape != (N_START,):
        return f"a START holds {N_START} values, got {v.size}"
    bad = np.flatnonzero(~np.isfinite(v))
    if len(bad):
        return f"value {int(bad[0])} of the START is {float(v[bad[0]])}, not finite"
    q, fingers, p, R = v[:7], v[7:9], v[9:12], v[12:21].reshape(3, 3)
    lo, hi = PANDA_LIMITS.lower - START_JOINT_SLACK, PANDA_LIMITS.upper + START_JOINT_SLACK
    out = np.flatnonzero((q < lo) | (q > hi))
    if len(out):
        j = int(out[0])
        return (
            f"panda_joint{j + 1} starts at {q[j]:.4g} rad, outside its limits "
            f"[{PANDA_LIMITS.lower[j]:g}, {PANDA_LIMITS.upper[j]:g}] rad"
        )
    if not np.all((fingers >= FINGER_RANGE[0]) & (fingers <= FINGER_RANGE[1])):
        return f"the fingers start at {fingers.tolist()} m, outside [0, 0.04] m"
    if not np.linalg.norm(p) <= CUBE_REACH:
        return f"the cube starts {np.linalg.norm(p):.4g} m from the robot's base, beyond {CUBE_REACH:g} m"
    if not (np.abs(R @ R.T - np.eye(3)).max() <= ROTATION_TOLERANCE and np.linalg.det(R) > 0):
        return "the cube's start rotation is not a rotation matrix (orthonormal, determinant +1)"
    return None


def check_command(values: NDArray[np.float64]) -> str | None:
    """What is wrong with a ``COMMAND``'s values (:data:`N_COMMAND`,), or ``None``.

    Finite, and the finger target within :data:`FINGER_RANGE`. Finite torques beyond the
    limits are left to the torque reflex, which names the joint.
    """
    v = np.asarray(values, dtype=float)
    if v.shape != (N_COMMAND,):
        return f"a COMMAND holds {N_COMMAND} values, got {v.size}"
    bad = np.flatnonzero(~np.isfinite(v))
    if len(bad):
        return f"value {int(bad[0])} of the COMMAND is {float(v[bad[0]])}, not finite"
    if not FINGER_RANGE[0] <= v[7] <= FINGER_RANGE[1]:
        return f"the finger target {v[7]:.4g} m is outside [0, 0.04] m"
    return None


def _classify(msg: bytes) -> tuple[bytes, int, NDArray[np.float64]] | str:
    """``(kind, seq, values)`` of a well-formed message of a known kind the client sends, else the problem."""
    try:
        kind, seq, values = unpack(msg)
    except ValueError as exc:
        return str(exc)
    expected = {START: N_START, COMMAND: N_COMMAND, QUIT: 0}
    if kind not in expected:
        return f"a message of unknown kind {kind!r} ({len(msg)} bytes)"
    if len(values) != expected[kind]:
        return f"a {kind.decode()} message holds {expected[kind]} values, got {len(values)}"
    return kind, seq, values


@dataclass(frozen=True)
class RobotSimConfig:
    """Settings of the robot process.

    Parameters
    ----------
    period
        The control tick (s): the FCI's 1 ms.
    max_consecutive_misses
        Missed commands in a row that stop a motion (libfranka: 20).
    max_time
        Longest motion (s of simulated time) before the robot stops it.
    record_period
        Period (s) of the state log sent with the result.
    idle_timeout
        Seconds without a ``START`` after which the process exits.
    """

    period: float = 1e-3
    max_consecutive_misses: int = MAX_CONSECUTIVE_MISSES
    max_time: float = 60.0
    record_period: float = 0.01
    idle_timeout: float = 600.0

    def __post_init__(self) -> None:
        for name in ("period", "max_time", "record_period", "idle_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"RobotSimConfig.{name} must be positive")
        if self.max_consecutive_misses < 1:
            raise ValueError("RobotSimConfig.max_consecutive_misses must be at least 1")


def summarise_durations(x: list[float]) -> dict[str, float]:
    """Median, 99th percentile, maximum and standard deviation (ms) of durations in s, and their number.

    Parameters
    ----------
    x
        Durations (s).

    Returns
    -------
    dict
        ``median``, ``p99``, ``max``, ``std`` (ms; NaN when empty) and ``n``.
    """
    if not x:
        return {
            "median": float("nan"),
            "p99": float("nan"),
            "max": float("nan"),
            "std": float("nan"),
            "n": 0,
        }
    a = np.asarray(x) * 1e3
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "std": float(a.std()),
        "n": int(len(a)),
    }


@dataclass
class _Run:
    """Counters and logs of one motion."""

    ticks: int = 0
    missed: int = 0
    late: int = 0
    consecutive: int = 0
    max_consecutive: int = 0
    overruns: int = 0
    response: list[float] = field(default_factory=list)
    period: list[float] = field(default_factory=list)
    step: list[float] = field(default_factory=list)
    rows: list[list[float]] = field(default_factory=list)


class RobotSim:
    """The plant of ``scene`` with the arm's torque from outside (see the module docstring).

    Parameters
    ----------
    scene
        The Franka scene (obstacles, table, cube).
    scene_config
        :class:`sims.drake_scene.DrakeSceneConfig` (time step, cube, grasp); its impedance
        settings are not used here.
    config
        :class:`RobotSimConfig`.
    """

    def __init__(
        self, scene: Any, scene_config: Any = None, config: RobotSimConfig | None = None
    ) -> None:
        from pydrake.systems.analysis import Simulator

        from models.franka.limits import PANDA_LIMITS
        from sims.drake_monitor import ContactClassifier
        from sims.drake_scene import DrakeSceneConfig, build_diagram

        self.config = config or RobotSimConfig()
        self.sim = build_diagram(scene, scene_config or DrakeSceneConfig(), external_arm=True)
        self.plant = self.sim.plant
        self.context = self.sim.diagram.CreateDefaultContext()
        self.pc = self.plant.GetMyContextFromRoot(self.context)
        self.simulator = Simulator(self.sim.diagram, self.context)
        self.arm_port = self.sim.diagram.GetInputPort("arm_torque")
        self.hand_port = self.sim.diagram.GetInputPort("hand_reference")
        self.classifier = ContactClassifier(self.sim)
        self.limits = PANDA_LIMITS
        self.tool = self.plant.GetFrameByName("panda_hand_tcp", self.sim.robot)
        self._contact_port = self.plant.get_contact_results_output_port()
        self.arm_joints = [f"panda_joint{i}" for i in range(1, 8)]
        from sims.impedance import REF_FINGER, REF_SIZE

        self._ref = np.zeros(REF_SIZE)
        self._ref_finger = REF_FINGER

    def gravity(self) -> NDArray[np.float64]:
        """The arm's gravity torque (7,) N m at the current state (what it compensates itself)."""
        return -self.plant.CalcGravityGeneralizedForces(self.pc)[:7]

    def _reset(self, start: NDArray[np.float64]) -> None:
        from pydrake.math import RigidTransform, RotationMatrix

        q, p, R = start[:9], start[9:12], start[12:21].reshape(3, 3)
        self.context.SetTime(0.0)
        self.plant.SetPositions(self.pc, self.sim.robot, q)
        self.plant.SetVelocities(self.pc, self.sim.robot, np.zeros(9))
        self.plant.SetFreeBodyPose(self.pc, self.sim.cube, RigidTransform(RotationMatrix(R), p))
        self.plant.SetFreeBodySpatialVelocity(self.pc, self.sim.cube, _zero_velocity())
        if self.sim.weld_id is not None:
            self.plant.SetConstraintActiveStatus(self.pc, self.sim.weld_id, True)
        self._ref[self._ref_finger] = q[7]
        self.hand_port.FixValue(self.context, self._ref)
        self.arm_port.FixValue(self.context, self.gravity())
        self.simulator.Initialize()

    def _contact(self) -> dict[str, Any] | None:
        cr = self._contact_port.Eval(self.pc)
        for i in range(cr.num_point_pair_contacts()):
            info = cr.point_pair_contact_info(i)
            pp = info.point_pair()
            hit = self.classifier.failing(pp.id_A, pp.id_B)
            if hit is not None:
                return {
                    "obstacle": hit[1],
                    "body": hit[0],
                    "t": float(self.context.get_time()),
                    "point": self.tool.CalcPoseInWorld(self.pc).translation().tolist(),
                    "contact_point": np.asarray(info.contact_point()).tolist(),
                    "force": float(np.linalg.norm(info.contact_force())),
                    "depth": float(pp.depth),
                    "kind": "drake_contact",
                }
        for i in range(cr.num_hydroelastic_contacts()):
            info = cr.hydroelastic_contact_info(i)
            s = info.contact_surface()
            hit = self.classifier.failing(s.id_M(), s.id_N())
            if hit is not None:
                return {
                    "obstacle": hit[1],
                    "body": hit[0],
                    "t": float(self.context.get_time()),
                    "point": self.tool.CalcPoseInWorld(self.pc).translation().tolist(),
                    "contact_point": np.asarray(s.centroid()).tolist(),
                    "force": float(np.linalg.norm(info.F_Ac_W().translational())),
                    "depth": float("nan"),
                    "kind": "drake_contact",
                }
        return None

    def _fault(self, kind: str, reason: str, **extra: Any) -> dict[str, Any]:
        return {"kind": kind, "reason": reason, "t": float(self.context.get_time()), **extra}

    def _check_command(
        self, tau: NDArray, g: NDArray, prev: NDArray | None, ticks: int = 1
    ) -> dict[str, Any] | None:
        """A torque or torque-rate reflex on the command ``tau`` (7,) (without gravity ``g``).

        The rate is the change from the previous command received, ``prev``, over the
        ``ticks`` since it (more than one when commands were missed in between).
        """
        total = tau + g
        ratio = np.abs(total) / self.limits.torque
        j = int(np.argmax(ratio))
        if not ratio[j] <= 1.0 + 1e-9:
            return self._fault(
                "torque_limit",
                f"{self.arm_joints[j]} commanded {total[j]:.1f} N m, beyond its "
                f"{self.limits.torque[j]:g} N m limit (the arm's reflex)",
                joint=self.arm_joints[j],
                demanded_Nm=float(total[j]),
                limit_Nm=float(self.limits.torque[j]),
                ratio=float(ratio[j]),
            )
        if prev is not None:
            rate = np.abs(tau - prev) / (self.config.period * max(1, ticks))
            j = int(np.argmax(rate / self.limits.torque_rate))
            if not rate[j] <= self.limits.torque_rate[j] * (1 + 1e-6):
                return self._fault(
                    "torque_rate_limit",
                    f"{self.arm_joints[j]} torque changed at {rate[j]:.0f} N m/s, "
                    f"beyond its {self.limits.torque_rate[j]:g} N m/s limit (the arm's reflex)",
                    joint=self.arm_joints[j],
                    rate_Nm_s=float(rate[j]),
                    limit_Nm_s=float(self.limits.torque_rate[j]),
                )
        return None

    def run(self, sock: Any, start: NDArray[np.float64]) -> dict[str, Any]:
        """Serve one motion from ``start`` (:data:`N_START`,) on ``sock``; returns the result."""
        import zmq

        cfg, plant, pc = self.config, self.plant, self.pc
        dt = cfg.period
        self._reset(start)
        run = _Run()
        cmd = np.zeros(7)
        prev: NDArray | None = None
        prev_k = 0
        holding = True
        finished = False
        fault = contact = None
        next_record = 0.0
        wall0 = time.perf_counter()
        t_sched = wall0
        last_pub = None
        k = 0
        while True:
            now = time.perf_counter()
            if now < t_sched:
                time.sleep(t_sched - now)
                now = time.perf_counter()
            x = plant.GetPositionsAndVelocities(pc, self.sim.robot)
            tau_J = self.arm_port.Eval(self.context)
            t_sim = float(self.context.get_time())
            try:
                sock.send(pack(STATE, k, np.r_[t_sim, x, tau_J]), zmq.NOBLOCK)
            except zmq.Again:
                pass
            t_pub = time.perf_counter()
            if last_pub is not None:
                run.period.append(t_pub - last_pub)
            last_pub = t_pub
            if t_sim + 1e-9 >= next_record:
                next_record = t_sim + cfg.record_period
                X_WC = plant.GetFreeBodyPose(pc, self.sim.cube)
                run.rows.append(
                    [
                        t_sim,
                        *x[:9],
                        *X_WC.rotation().ToQuaternion().wxyz(),
                        *X_WC.translation(),
                        *self.tool.CalcPoseInWorld(pc).translation(),
                    ]
                )
            # wait for this tick's command, at most one period after its state went out
            deadline = t_pub + dt
            got = False
            while not got:
                remaining = deadline - time.perf_counter()
                if remaining <= 0 or not sock.poll(max(1, math.ceil(remaining * 1e3))):
                    break
                parsed = _classify(sock.recv())
                arrived = time.perf_counter()
                if isinstance(parsed, str):
                    fault = self._fault("bad_message", f"{parsed}, at tick {k}")
                    break
                kind, seq, values = parsed
                if kind == QUIT:
                    return {"status": "quit"}
                if kind == START:
                    fault = self._fault("bad_message", f"a START during a motion, at tick {k}")
                    break
                problem = check_command(values)
                if problem is not None:
                    fault = self._fault("bad_command", f"{problem}, at tick {k}")
                    break
                if seq != k or arrived > deadline:
                    run.late += 1
                    continue
                got = True
                run.response.append(arrived - t_pub)
                cmd = np.array(values[:7])
                self._ref[self._ref_finger] = values[7]
                holding, finished = values[8] > 0.5, values[9] > 0.5
            if fault is not None:  # a malformed or non-finite message: the motion stops
                break
            run.ticks += 1
            g = self.gravity()
            if got:
                run.consecutive = 0
                fault = self._check_command(cmd, g, prev, k - prev_k)
                prev, prev_k = cmd, k
            else:
                run.missed += 1
                run.consecutive += 1
                run.max_consecutive = max(run.max_consecutive, run.consecutive)
                if run.consecutive >= cfg.max_consecutive_misses:
                    fault = self._fault(
                        "communication_constraints_violation",
                        f"{run.consecutive} commands in a row missed their 1 ms deadline "
                        f"({run.missed} of {run.ticks} ticks missed)",
                        consecutive=run.consecutive,
                        missed=run.missed,
                    )
            if fault is not None or finished:
                break
            if (
                not holding
                and self.sim.weld_id is not None
                and plant.GetConstraintActiveStatus(pc, self.sim.weld_id)
            ):
                plant.SetConstraintActiveStatus(pc, self.sim.weld_id, False)
            self.arm_port.FixValue(self.context, cmd + g)
            self.hand_port.FixValue(self.context, self._ref)
            s0 = time.perf_counter()
            try:
                self.simulator.AdvanceTo(t_sim + dt)
            except RuntimeError as exc:
                fault = self._fault("drake_error", f"Drake: {exc}")
                break
            run.step.append(time.perf_counter() - s0)
            x = plant.GetPositionsAndVelocities(pc, self.sim.robot)
            v = np.abs(x[9:16])
            if not np.all(np.isfinite(x)):
                fault = self._fault("diverged", "the robot's state is not finite")
                break
            j = int(np.argmax(v / self.limits.velocity))
            if v[j] > self.limits.velocity[j]:
                fault = self._fault(
                    "diverged",
                    f"{self.arm_joints[j]} moves at {v[j]:.2f} rad/s, beyond its "
                    f"{self.limits.velocity[j]:.3g} rad/s limit (the arm's reflex)",
                    joint=self.arm_joints[j],
                    speed=float(v[j]),
                    bound=float(self.limits.velocity[j]),
                )
                break
            contact = self._contact()
            if contact is not None:
                break
            if self.context.get_time() >= cfg.max_time:
                fault = self._fault(
                    "robot_timeout", f"the motion ran past the robot's {cfg.max_time:g} s"
                )
                break
            k += 1
            t_sched += dt
            now = time.perf_counter()
            if now > t_sched + dt:  # the plant step and the wait overran the next tick
                run.overruns += 1
                t_sched = now
        wall = time.perf_counter() - wall0
        X_WC = plant.GetFreeBodyPose(pc, self.sim.cube)
        status = (
            "fault" if fault is not None else "collision" if contact is not None else "finished"
        )
        return {
            "error": fault is not None and fault["kind"] in ("bad_message", "bad_command"),
            "status": status,
            "fault": fault,
            "contact": contact,
            "t": float(self.context.get_time()),
            "cube_final": X_WC.translation().tolist(),
            "stats": {
                "ticks": run.ticks,
                "missed": run.missed,
                "late": run.late,
                "max_consecutive_missed": run.max_consecutive,
                "overruns": run.overruns,
                "wall_s": wall,
                "loop_rate_hz": run.ticks / wall if wall > 0 else float("nan"),
                "response_ms": summarise_durations(run.response),
                "period_ms": summarise_durations(run.period),
                "step_ms": summarise_durations(run.step),
            },
            "rows": run.rows,
        }


def _zero_velocity() -> Any:
    from pydrake.multibody.math import SpatialVelocity

    return SpatialVelocity(np.zeros(3), np.zeros(3))


def _error_result(kind: str, reason: str, motion: int | None) -> dict[str, Any]:
    """The ``ERROR`` answer to a message outside a motion (or a START refused): no log."""
    return {
        "error": True,
        "status": "fault",
        "fault": {"kind": kind, "reason": reason, "t": 0.0},
        "contact": None,
        "t": 0.0,
        "cube_final": [float("nan")] * 3,
        "stats": {},
        "rows": [],
        "motion": motion,
    }


def _answer(sock: Any, result: dict[str, Any]) -> None:
    """Send ``result`` as ``ERROR`` if it reports a bad message, else as ``RESULT`` (never blocks)."""
    import zmq

    kind = ERROR if result.get("error") else RESULT
    try:
        sock.send(kind + json.dumps(result).encode(), zmq.NOBLOCK)
    except zmq.Again:
        pass


#: Drake's discrete contact approximations (``MultibodyPlantConfig``).
_APPROXIMATIONS = ("sap", "tamsi", "similar", "lagged")


def parse_scene_config(text: str, source: str = "--scene-config") -> dict[str, Any]:
    """The :class:`sims.drake_scene.DrakeSceneConfig` fields of the JSON ``text``, checked.

    A JSON object of known fields (``impedance`` is accepted and ignored), each of its
    default's type, the numbers finite and within what a 1 kHz robot can step: the plant's
    and controllers' periods in [1e-5, 0.01] s, the cube at most the Panda's 3 kg payload,
    friction in [0, 10], the finger force at most the Hand's 140 N peak.

    Raises
    ------
    negfb_control.errors.InputError
        Naming ``source``, the field and the problem.
    """
    import dataclasses

    from negfb_control.errors import InputError
    from sims.drake_scene import DrakeSceneConfig

    try:
        obj = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise InputError(source, None, f"not valid JSON ({exc})") from None
    if not isinstance(obj, dict):
        raise InputError(
            source,
            None,
            f"must be a JSON object of DrakeSceneConfig fields, got a {type(obj).__name__}",
        )
    known = {f.name: f for f in dataclasses.fields(DrakeSceneConfig)}
    ranges = {
        "time_step": (1e-5, 0.01),
        "control_period": (1e-5, 0.01),
        "cube_mass": (1e-3, 3.0),
        "friction": (0.0, 10.0),
        "finger_force": (1e-3, 140.0),
    }
    fields: dict[str, Any] = {}
    for key, value in obj.items():
        if key not in known:
            raise InputError(source, key, f"unknown field; known: {', '.join(sorted(known))}")
        if key == "impedance":
            continue
        if key in ranges:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(source, key, f"must be a number, got {value!r}")
            lo, hi = ranges[key]
            if not (math.isfinite(value) and lo <= value <= hi):
                raise InputError(source, key, f"must be in [{lo:g}, {hi:g}], got {value!r}")
            fields[key] = float(value)
        else:
            if not isinstance(value, str):
                raise InputError(source, key, f"must be a string, got {value!r}")
            if key == "discrete_contact_approximation" and value not in _APPROXIMATIONS:
                raise InputError(
                    source, key, f"must be one of {', '.join(_APPROXIMATIONS)}, got {value!r}"
                )
            fields[key] = value
    try:
        DrakeSceneConfig(**fields)
    except ValueError as exc:
        raise InputError(source, None, str(exc)) from None
    return fields


def serve(
    scene_file: str,
    scene_config: dict[str, Any] | None = None,
    config: RobotSimConfig | None = None,
    out: Any = None,
) -> int:
    """Bind on the loopback address, announce the address on ``out``, serve motions until told to quit.

    The scene is loaded and the plant built before the socket is bound, so a bad scene
    binds nothing. No message but ``QUIT`` ends the loop (see the module docstring).

    Parameters
    ----------
    scene_file
        The Franka scene (TOML).
    scene_config
        :class:`sims.drake_scene.DrakeSceneConfig` fields (its impedance ignored).
    config
        :class:`RobotSimConfig`.
    out
        Where ``READY <address>`` is written (default stdout).

    Returns
    -------
    int
        The exit status: 0 when told to quit, 3 when idle too long or orphaned.

    Raises
    ------
    negfb_control.errors.InputError
        If the scene is missing, not valid, or not a Franka scene.
    """
    import zmq

    from models.franka.task import franka_task
    from negfb_control.errors import InputError
    from negfb_control.scene import load_scene
    from sims.drake_scene import DrakeSceneConfig

    config = config or RobotSimConfig()
    fields = {k: v for k, v in (scene_config or {}).items() if k != "impedance"}
    scene = load_scene(scene_file)
    franka_task(scene)  # an InputError naming the field for a planar or incomplete scene
    try:
        robot = RobotSim(scene, DrakeSceneConfig(**fields), config)
    except (RuntimeError, ValueError) as exc:  # Drake refusing a combination of settings
        raise InputError(
            "--scene-config", None, f"Drake cannot build the scene with it ({exc})"
        ) from None
    parent = os.getppid()
    ctx = zmq.Context()
    sock = ctx.socket(zmq.PAIR)
    sock.setsockopt(zmq.LINGER, 500)
    sock.setsockopt(zmq.MAXMSGSIZE, MAX_MESSAGE_BYTES)
    port = sock.bind_to_random_port(f"tcp://{LOOPBACK}")
    out = out or sys.stdout
    print(f"READY tcp://{LOOPBACK}:{port}", file=out, flush=True)
    status = 3
    try:
        idle_since = time.monotonic()
        while True:
            if os.getppid() != parent:  # orphaned: the executor is gone
                break
            if time.monotonic() - idle_since > config.idle_timeout:
                break
            if not sock.poll(200):
                continue
            parsed = _classify(sock.recv())
            if isinstance(parsed, str):
                _answer(sock, _error_result("bad_message", parsed, None))
                continue
            kind, seq, values = parsed
            if kind == QUIT:
                status = 0
                break
            if kind == COMMAND:  # a straggler of the last motion, unless it is not even a command
                problem = check_command(values)
                if problem is not None:
                    _answer(
                        sock,
                        _error_result("bad_command", f"{problem} (no motion is running)", None),
                    )
                continue
            problem = check_start(values)
            if problem is not None:
                _answer(sock, _error_result("bad_start", problem, seq))
                continue
            try:
                result = robot.run(sock, np.array(values))
            except (
                RuntimeError,
                ValueError,
            ) as exc:  # Drake refusing a state check_start let through
                result = _error_result("bad_start", f"Drake could not start the motion: {exc}", seq)
            if result["status"] == "quit":
                status = 0
                break
            result["motion"] = seq
            _answer(sock, result)
            idle_since = time.monotonic()
    finally:
        sock.close()
        ctx.term()
    return status


def main(argv: list[str] | None = None) -> int:
    """``python -m sims.robot_sim --scene FILE [--scene-config JSON] [--idle-timeout S] [--max-misses N]``.

    Every option, the scene and ``--scene-config`` are checked before a socket is bound;
    a bad one is one line on stderr naming it, and exit status 2.
    """
    from negfb_control.errors import InputError

    p = argparse.ArgumentParser(prog="python -m sims.robot_sim", description=__doc__.split("\n")[0])
    p.add_argument("--scene", required=True, help="the Franka scene (TOML)")
    p.add_argument(
        "--scene-config", default="{}", help="DrakeSceneConfig fields as JSON (impedance ignored)"
    )
    p.add_argument(
        "--idle-timeout",
        type=float,
        default=600.0,
        help="exit after this many seconds without a motion (0 < S <= 86400)",
    )
    p.add_argument(
        "--max-misses",
        type=int,
        default=MAX_CONSECUTIVE_MISSES,
        help="missed commands in a row that stop a motion (1..1000)",
    )
    args = p.parse_args(argv)
    try:
        if not (math.isfinite(args.idle_timeout) and 0 < args.idle_timeout <= 86400):
            raise InputError(
                "--idle-timeout",
                None,
                f"must be a number of seconds in (0, 86400], got {args.idle_timeout}",
            )
        if not 1 <= args.max_misses <= 1000:
            raise InputError(
                "--max-misses", None, f"must be an integer in 1..1000, got {args.max_misses}"
            )
        fields = parse_scene_config(args.scene_config)
        cfg = RobotSimConfig(idle_timeout=args.idle_timeout, max_consecutive_misses=args.max_misses)
        return serve(args.scene, fields, cfg)
    except InputError as exc:
        print(f"python -m sims.robot_sim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
