"""The client side of the robot process, shaped after libfranka's ``franka::Robot::control``.

:meth:`RobotClient.control` runs a control callback at the robot's pace: for every
:class:`RobotState` the robot sends (every 1 ms tick), the callback returns
:class:`Torques` (the 7 desired joint torques *without gravity*, which the arm adds
itself, and ``motion_finished``), as ``franka::Robot::control(std::function<franka::Torques(
const franka::RobotState&, franka::Duration)>)`` does; the gripper's target and hold are
non-real-time settings on the client (:attr:`RobotClient.gripper_target`,
:attr:`RobotClient.gripper_holding`), as ``franka::Gripper`` is its own connection on the
real arm (here they ride on each command). A real-robot adapter would be a class with the
same ``control`` around libfranka's; none is shipped, since none can be tested here.

The client keeps only the newest state (a late controller skips ticks rather than
answering old ones), and never waits without a bound: no state for ``state_timeout``
seconds is a ``robot_process_died`` fault if the process has exited, else
``robot_timeout`` (:class:`RobotFault`). It records, per motion, the callback's compute
time, the interval between states it received and the faults it was told to inject
(:class:`FaultInjection`: added latency, jitter, dropped commands, a stalled controller, a
killed robot process).

A robot that refuses a message (``ERROR``: a START or command it found malformed or not
finite) ends the motion as a ``fault`` result naming it (kind ``bad_start``,
``bad_command`` or ``bad_message``), which the executor records as ``execution_failed``;
the robot stays up for the next motion. Each ``START`` carries a fresh motion number, and
answers to another (stale ones, or errors outside a motion) are dropped.

Public API: :class:`RobotState`, :class:`Torques`, :class:`FaultInjection`,
:class:`RobotFault`, :class:`RobotClient`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from models.franka.limits import DEFAULT_FINGER_OPENING
from sims.robot_sim import (
    COMMAND,
    ERROR,
    N_STATE,
    QUIT,
    RESULT,
    START,
    STATE,
    pack,
    summarise_durations,
    unpack,
)

__all__ = ["RobotState", "Torques", "FaultInjection", "RobotFault", "RobotClient"]


@dataclass(frozen=True)
class RobotState:
    """One tick's state, as ``franka::RobotState`` (the fields this controller reads).

    ``seq`` the tick; ``time`` s since the motion started; ``q``, ``dq`` (7,) rad, rad/s
    of the arm; ``q_fingers``, ``dq_fingers`` (2,) m, m/s; ``tau_J`` (7,) N m the joint
    torques applied in the last tick (with gravity).
    """

    seq: int
    time: float
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    q_fingers: NDArray[np.float64]
    dq_fingers: NDArray[np.float64]
    tau_J: NDArray[np.float64]

    @classmethod
    def from_values(cls, seq: int, v: NDArray[np.float64]) -> RobotState:
        """The state of a ``STATE`` message's values (:data:`sims.robot_sim.N_STATE`,)."""
        return cls(
            seq,
            float(v[0]),
            v[1:8].copy(),
            v[10:17].copy(),
            v[8:10].copy(),
            v[17:19].copy(),
            v[19:26].copy(),
        )

    @property
    def x(self) -> NDArray[np.float64]:
        """Positions then velocities of the 9 joints (18,): the plant's state layout."""
        return np.r_[self.q, self.q_fingers, self.dq, self.dq_fingers]


@dataclass(frozen=True)
class Torques:
    """What the callback returns: ``tau_J`` (7,) N m without gravity, and ``motion_finished``."""

    tau_J: NDArray[np.float64]
    motion_finished: bool = False


@dataclass(frozen=True)
class FaultInjection:
    """Faults the client injects into a motion (all off by default).

    Parameters
    ----------
    latency
        Seconds added before every command is sent.
    jitter
        Up to this many seconds more, uniform, per command.
    drop_probability
        Probability that a command is not sent at all.
    stall_at, stall_for
        At ``stall_at`` s of robot time the controller stops for ``stall_for`` s.
    kill_at
        At this robot time (s) the client kills the robot process (SIGKILL).
    seed
        Seed of the jitter and drops.
    """

    latency: float = 0.0
    jitter: float = 0.0
    drop_probability: float = 0.0
    stall_at: float | None = None
    stall_for: float = 0.0
    kill_at: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("latency", "jitter", "stall_for"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"FaultInjection.{name} must be non-negative")
        if not 0 <= self.drop_probability <= 1:
            raise ValueError("FaultInjection.drop_probability must be in [0, 1]")

    @property
    def active(self) -> dict[str, Any]:
        """The injected faults that are on, by name (for the run record)."""
        d = {
            "latency": self.latency,
            "jitter": self.jitter,
            "drop_probability": self.drop_probability,
            "stall_at": self.stall_at,
            "stall_for": self.stall_for,
            "kill_at": self.kill_at,
        }
        return {k: v for k, v in d.items() if v not in (None, 0, 0.0)}


class RobotFault(RuntimeError):
    """The robot process died or stopped answering; ``kind`` names which."""

    def __init__(self, kind: str, reason: str, t: float) -> None:
        super().__init__(reason)
        self.kind, self.reason, self.t = kind, reason, t

    def as_fault(self) -> dict[str, Any]:
        """``Outcome.where`` of this fault."""
        return {"kind": self.kind, "reason": self.reason, "t": self.t}


@dataclass
class ClientLog:
    """What the client measured in one motion (s)."""

    compute: list[float] = field(default_factory=list)
    interval: list[float] = field(default_factory=list)
    skipped_states: int = 0
    dropped: int = 0

    def summary(self) -> dict[str, Any]:
        """JSON-ready: the callback's compute time and the state intervals (ms), skips and drops."""
        return {
            "compute_ms": summarise_durations(self.compute),
            "state_interval_ms": summarise_durations(self.interval),
            "skipped_states": self.skipped_states,
            "dropped_commands": self.dropped,
        }


class RobotClient:
    """A connection to a robot process at ``address`` (``tcp://127.0.0.1:PORT``).

    Parameters
    ----------
    address
        The robot's announced address.
    process
        The robot's ``subprocess.Popen`` (to tell a dead robot from a silent one, and for
        :attr:`FaultInjection.kill_at`), or ``None``.
    state_timeout
        Longest wait (s) for a state before the robot counts as gone.
    result_timeout
        Longest wait (s) for the result after the motion ends.
    """

    def __init__(
        self,
        address: str,
        process: Any = None,
        state_timeout: float = 0.5,
        result_timeout: float = 5.0,
    ) -> None:
        import zmq

        self.address, self.process = address, process
        self.state_timeout, self.result_timeout = state_timeout, result_timeout
        self._ctx = zmq.Context()
        self.sock = self._ctx.socket(zmq.PAIR)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.connect(address)
        self.gripper_target = DEFAULT_FINGER_OPENING  # open until the first callback sets it
        self.gripper_holding = True
        self.log = ClientLog()
        self._motion = 0

    def close(self) -> None:
        """Tell the robot to quit (if it still listens) and close the socket."""
        import zmq

        try:
            self.sock.send(pack(QUIT, 0), zmq.NOBLOCK)
        except zmq.ZMQError:
            pass
        self.sock.close(linger=100)
        self._ctx.term()

    def _wait(self, timeout: float, t: float) -> bytes:
        """The next message within ``timeout`` s; :class:`RobotFault` if none comes."""
        end = time.perf_counter() + timeout
        while True:
            left = end - time.perf_counter()
            if left <= 0:
                break
            if self.sock.poll(max(1, int(min(left, 0.05) * 1e3))):
                return self.sock.recv()
            if self.process is not None and self.process.poll() is not None:
                raise RobotFault(
                    "robot_process_died",
                    f"the robot process exited (status {self.process.returncode}) at t = {t:.3f} s",
                    t,
                )
        if self.process is not None and self.process.poll() is not None:
            raise RobotFault(
                "robot_process_died",
                f"the robot process exited (status {self.process.returncode}) at t = {t:.3f} s",
                t,
            )
        raise RobotFault(
            "robot_timeout", f"no message from the robot for {timeout:g} s at t = {t:.3f} s", t
        )

    def control(
        self,
        callback: Callable[[RobotState, float], Torques],
        start: NDArray[np.float64],
        faults: FaultInjection | None = None,
    ) -> dict[str, Any]:
        """Run ``callback`` at every state until it finishes the motion or the robot stops it.

        Parameters
        ----------
        callback
            ``(state, period_s) -> Torques``, the time since the previous state it saw.
        start
            The motion's start (:data:`sims.robot_sim.N_START`,): q (9), p_WC (3), R_WC (9).
        faults
            Faults to inject (:class:`FaultInjection`).

        Returns
        -------
        dict
            The robot's result (``status``, ``fault``, ``contact``, ``cube_final``,
            ``stats``, ``rows``; :mod:`sims.robot_sim`) with ``client``: this side's log.

        Raises
        ------
        RobotFault
            The robot process died or stopped answering.
        """
        import zmq

        faults = faults or FaultInjection()
        rng = np.random.default_rng(faults.seed)
        self.log = log = ClientLog()
        while self.sock.poll(0):  # what is left of an earlier motion: stragglers, stale answers
            self.sock.recv()
        self._motion += 1
        motion = self._motion
        self.sock.send(pack(START, motion, start))
        t, last, stalled, killed = 0.0, None, False, False
        while True:
            msg = self._wait(self.state_timeout, t)
            state_msg = None
            while True:  # keep the newest state only
                if msg[:1] in (RESULT, ERROR):
                    result = self._result(msg, log, motion)
                    if result is not None:
                        return result
                if msg[:1] == STATE:
                    if state_msg is not None:
                        log.skipped_states += 1
                    state_msg = msg
                if not self.sock.poll(0):
                    break
                msg = self.sock.recv()
            if state_msg is None:
                continue
            seq, values = unpack(state_msg, N_STATE)[1:]
            state = RobotState.from_values(seq, values)
            t = state.time
            now = time.perf_counter()
            period = 0.0 if last is None else now - last
            if last is not None:
                log.interval.append(period)
            last = now
            c0 = time.perf_counter()
            out = callback(state, period)
            log.compute.append(time.perf_counter() - c0)
            if (
                faults.kill_at is not None
                and not killed
                and t >= faults.kill_at
                and self.process is not None
            ):
                self.process.kill()
                killed = True
            if faults.stall_at is not None and not stalled and t >= faults.stall_at:
                stalled = True
                time.sleep(faults.stall_for)
            delay = faults.latency + (rng.uniform(0.0, faults.jitter) if faults.jitter > 0 else 0.0)
            if delay > 0:
                time.sleep(delay)
            if faults.drop_probability > 0 and rng.random() < faults.drop_probability:
                log.dropped += 1
                continue
            tau = np.asarray(out.tau_J, dtype=float)
            cmd = np.r_[
                tau, self.gripper_target, float(self.gripper_holding), float(out.motion_finished)
            ]
            try:
                self.sock.send(pack(COMMAND, seq, cmd), zmq.NOBLOCK)
            except zmq.Again:
                log.dropped += 1
            if out.motion_finished:
                end = time.perf_counter() + self.result_timeout
                while time.perf_counter() < end:
                    msg = self._wait(max(1e-3, end - time.perf_counter()), t)
                    if msg[:1] in (RESULT, ERROR):
                        result = self._result(msg, log, motion)
                        if result is not None:
                            return result
                raise RobotFault(
                    "robot_timeout",
                    f"no result within {self.result_timeout:g} s of the motion's end",
                    t,
                )

    @staticmethod
    def _result(msg: bytes, log: ClientLog, motion: int) -> dict[str, Any] | None:
        """The ``RESULT`` or ``ERROR`` ``msg`` of motion ``motion`` with this side's log; ``None`` if stale.

        An answer that names no motion is taken as this one's only if it is a ``RESULT``
        (a robot of before motion numbers); an ``ERROR`` without one answered a message
        outside any motion. An answer that is not a JSON object is a ``fault`` result of
        kind ``robot_protocol_error``.
        """
        try:
            result = json.loads(msg[1:].decode())
        except (ValueError, UnicodeDecodeError) as exc:
            result = None
            reason = f"the robot's answer is not JSON ({exc})"
        else:
            reason = "the robot's answer is not a JSON object"
        if not isinstance(result, dict):
            return {
                "status": "fault",
                "fault": {"kind": "robot_protocol_error", "reason": reason, "t": 0.0},
                "contact": None,
                "t": 0.0,
                "cube_final": [float("nan")] * 3,
                "stats": {},
                "rows": [],
                "client": log.summary(),
            }
        tag = result.get("motion")
        if tag != motion and (tag is not None or msg[:1] == ERROR):
            return None
        result["client"] = log.summary()
        return result
