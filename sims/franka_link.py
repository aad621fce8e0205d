"""The Franka task's plans on a real arm: libfranka's own protocol, through ``pylibfranka``.

:func:`make_franka_executor` (``--executor franka --robot fr3 --robot-ip IP``) composes the
pipeline of :mod:`sims.arm_executor` (the plan to a joint path, the FCL pre-check, the
timing and validation within the arm's published limits, the recorder, the same
``Outcome`` fields as ``--executor drake``) with :class:`FrankaLinkSimulator`, whose run is
the arm's. The Cartesian impedance controller (the same law, reference and checks as in
process, through :class:`sims.link_control.LinkTorque`) runs as libfranka's torque loop
(``Robot.start_torque_control``, then ``readOnce``/``writeOnce`` every 1 ms): it sends its
torque without gravity, rate-limited to 1 N m per tick, and the arm adds gravity itself.

Why ``pylibfranka`` and not ``franky``: it is Franka Robotics' own binding of libfranka
(Apache-2.0, libfranka 0.21 bundled), one-to-one with libfranka's C++ API and its
documentation (``RobotState``, ``Torques``, ``Errors``, the exceptions). Our controller
brings its own reference and law, so franky's motion generators (ruckig) would only stand
between our callback and libfranka. The two cannot be imported in one process.

Before it moves:

- it never connects without an address given explicitly (``FrankaLinkConfig.robot_ip``,
  ``--robot-ip``; there is no default), and it speaks to the FR3 only (libfranka 0.10 and
  later; the Panda needs libfranka 0.9);
- with the pre-check (the default), a plan the FCL check of the arm's own geometry finds
  colliding is not run (``DrakeExecutorConfig.simulate_all`` is off for a real arm): its
  verdict is the check's, and the arm stays where it is;
- the plan is timed again within the arm's limits if its own times break one, and refused
  (``plan_limits``) if it still breaks one;
- it refuses to start on a robot whose state does not match the plan's start: the
  measured joint positions must be within ``FrankaLinkConfig.start_tolerance`` of it, or
  the plan is refused as ``start_mismatch`` before any motion, naming the joint farthest
  from it, the difference and the tolerance. Only with ``approach`` on (``--approach``)
  and no joint farther than ``max_approach`` is the arm first brought there by the same
  controller: the tool raised to :data:`APPROACH_HEIGHT` m, moved over the start and
  lowered, along straight joint segments timed within the limits (no faster than
  ``approach_duration``) and checked by FCL without the cube (it was placed); if that way
  is blocked, or the arm still does not match, the plan is refused as ``start_mismatch``.

The outcome comes from libfranka's own errors and reflexes and from our checks:

- a ``ControlException`` whose errors hold a collision reflex (``cartesian_reflex``,
  ``joint_reflex``): ``"collision"``, ``where["kind"] = "robot_reflex"`` with the errors and
  the nearest obstacle (FCL at the last measured configuration);
- ``communication_constraints_violation``: ``"execution_failed"`` with that kind; any other
  reflex (a limit, a discontinuity): ``robot_reflex`` with the errors;
- a ``NetworkException`` (the robot stopped answering, or nothing listens at the address):
  ``robot_network``; any other libfranka error: ``robot_error``;
- our controller's ``torque_limit`` and ``diverged``, as in process;
- after the motion, the FCL path check of the measured joint path: a contact is a
  ``"collision"`` (``where["measured"] = True``). This is the contact check where the robot
  cannot tell (franky-sim simulates no collision);
- else the cube is taken to land on the table straight below the tool point measured at
  the release (the cube is not sensed; Drake's verdict is where the released cube comes
  to rest): ``"missed_goal"`` beyond the goal tolerance of the place pose, else
  ``"success"``.

None of the faults teaches the policy (:data:`negfb_control.interfaces.NON_TEACHING_FAULTS`).
A reflex is acknowledged (``automatic_error_recovery``) before the next plan, and a lost
connection is opened again for the next plan. The gripper is not commanded: the motion
is the arm's, and the grasp is assumed.

``details["franka"]`` holds the client's view of the loop: the loop rate (wall clock),
the robot ticks without a fresh command (libfranka's ``Duration`` since the last read,
beyond 1 ms), libfranka's command success rate, the latency from the state read to the
command written (our controller's time; median, p99, max ms) and the period between
reads. The recording (:class:`sims.replay.Recording`, for ``negfb replay``) holds the
measured joint positions.

Public API: :class:`FrankaLinkConfig`, :class:`FrankaLinkSimulator`,
:func:`make_franka_executor`, :data:`REFLEX_COLLISIONS`, :func:`error_names`,
:class:`FrankySim` (the protocol simulator as a child process, for tests and trials).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from models.franka.arms import franka_arm
from models.franka.demos import make_franka_world
from models.franka.limits import DEFAULT_FINGER_OPENING
from models.franka.world import FrankaWorld, WorldConfig
from negfb_control.scene import Scene
from sims.arm_executor import (
    ArmExecutor,
    ArmModel,
    DrakeExecutorConfig,
    LimitsValidator,
    PreCheck,
    Recorder,
    SimulationResult,
    arm_diagram,
    at_samples,
    grasp_schedule,
    schedule_path,
    verdict,
)
from sims.drake_scene import SimDiagram
from sims.link_control import LinkTorque
from sims.replay import Recording

__all__ = [
    "FrankaLinkConfig",
    "FrankaLinkSimulator",
    "make_franka_executor",
    "REFLEX_COLLISIONS",
    "error_names",
    "FrankySim",
]

#: libfranka's errors that mean the arm hit something (its collision reflexes).
REFLEX_COLLISIONS = frozenset({"cartesian_reflex", "joint_reflex"})
_PERIOD = 1e-3
#: How high above the table (m) the tool passes on the way back to a plan's start (the box is 0.18 m).
APPROACH_HEIGHT = 0.3


@dataclass(frozen=True)
class FrankaLinkConfig:
    """How to reach the arm, and the checks before it moves.

    Parameters
    ----------
    robot_ip
        The robot's address (the FCI's, or a simulator's): no default, never guessed.
    robot
        The arm (``"fr3"``: libfranka 0.21 speaks to the FR3 only).
    start_tolerance
        Largest difference (rad) of a measured joint from the plan's start.
    approach
        Bring the arm to the plan's start first when it is not there (``--approach``). Off
        by default: a robot whose joints do not match the plan's start is refused
        (``start_mismatch``) and does not move.
    max_approach
        Largest joint difference (rad) the approach may cover; beyond it the plan is refused.
    approach_duration
        Shortest duration (s) of the approach.
    realtime
        Ask libfranka for real-time scheduling (``RealtimeConfig.kEnforce``); off, as a
        kernel without real-time capabilities needs.
    connect_timeout
        Longest wait (s) for the robot to answer libfranka's connection.
    torque_thresholds, force_thresholds
        The collision reflex's thresholds (N m per joint, N and N m per Cartesian axis),
        lower and upper alike (``Robot.set_collision_behavior``); libfranka's examples'.
    """

    robot_ip: str
    robot: str = "fr3"
    start_tolerance: float = 0.15
    approach: bool = False
    max_approach: float = 2.0
    approach_duration: float = 3.0
    realtime: bool = False
    connect_timeout: float = 10.0
    torque_thresholds: tuple[float, ...] = (20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0)
    force_thresholds: tuple[float, ...] = (20.0, 20.0, 20.0, 25.0, 25.0, 25.0)

    def __post_init__(self) -> None:
        if not isinstance(self.robot_ip, str) or not self.robot_ip.strip():
            raise ValueError("FrankaLinkConfig.robot_ip must name the robot's address")
        if self.robot != "fr3":
            raise ValueError(
                f"the franka executor speaks libfranka 0.21, which the FR3 only understands "
                f"(the Panda needs libfranka 0.9); got robot {self.robot!r}"
            )
        for name in ("start_tolerance", "max_approach", "approach_duration", "connect_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FrankaLinkConfig.{name} must be positive")
        if len(self.torque_thresholds) != 7 or len(self.force_thresholds) != 6:
            raise ValueError("FrankaLinkConfig needs 7 torque and 6 force thresholds")


def error_names(errors: Any) -> list[str]:
    """The names of the flags set in a libfranka ``Errors`` (its ``bool`` properties)."""
    return sorted(
        n for n in dir(type(errors)) if not n.startswith("_") and getattr(errors, n) is True
    )


class _LinkFault(Exception):
    """A fault of the link or the robot before or during a motion (``where`` its outcome)."""

    def __init__(self, where: dict[str, Any]) -> None:
        super().__init__(where["reason"])
        self.where = where


class FrankaLinkSimulator:
    """Run timed joint paths of the Franka task on an arm through libfranka (see the module docstring).

    Parameters
    ----------
    sim
        The diagram (:func:`sims.arm_executor.arm_diagram`) whose controller (the Panda's
        inertias, the FR3's kinematics: the same chain) and reference drive the arm.
    arm
        :class:`sims.arm_executor.ArmModel` of the arm (``link.robot``): its model and limits.
    config
        :class:`sims.arm_executor.DrakeExecutorConfig` (the schedule, the fault bounds).
    link
        :class:`FrankaLinkConfig`: the address and the checks.
    world, free_world
        The arm's FCL world with the cube in the hand, and without it (the way back to
        the start carries no cube: it was placed).
    scene
        The scene's file, named in the recordings.
    """

    def __init__(
        self,
        sim: SimDiagram,
        arm: ArmModel,
        config: DrakeExecutorConfig,
        link: FrankaLinkConfig,
        world: FrankaWorld,
        free_world: FrankaWorld,
        scene: str,
    ) -> None:
        self.arm, self.config, self.link = arm, config, link
        self.world, self.free_world, self.scene = world, free_world, scene
        self.controller, self.reference = sim.control()
        # the gripper is not commanded and no cube is carried: no load to compensate
        self.controller.load_mass = 0.0
        self.robot: Any = None
        self._needs_recovery = False

    # ------------------------------------------------------------------ the robot
    def connect(self) -> Any:
        """The connected ``pylibfranka.Robot`` (connected once, again after a lost link)."""
        import pylibfranka as pf

        if self.robot is None:
            rt = pf.RealtimeConfig.kEnforce if self.link.realtime else pf.RealtimeConfig.kIgnore
            robot = _connect(self.link.robot_ip, rt, self.link.connect_timeout)
            t, f = list(self.link.torque_thresholds), list(self.link.force_thresholds)
            robot.set_collision_behavior(t, t, f, f)
            self.robot, self._needs_recovery = robot, False
        if self._needs_recovery:
            self.robot.automatic_error_recovery()
            self._needs_recovery = False
        return self.robot

    def close(self) -> None:
        """Drop the connection (libfranka closes it when the ``Robot`` is deleted)."""
        self.robot = None

    def measured_q(self) -> NDArray[np.float64]:
        """The arm's 7 joint positions now (rad)."""
        return np.asarray(self.connect().read_once().q, dtype=float)

    # ------------------------------------------------------------------ the start
    def start_mismatch(self, q: NDArray[np.float64], start: NDArray[np.float64]) -> str | None:
        """Why the measured ``q`` (7,) is not the plan's ``start`` (7,), or ``None`` if it is."""
        diff = np.asarray(q, dtype=float) - np.asarray(start, dtype=float)
        j = int(np.argmax(np.abs(diff)))
        if abs(diff[j]) <= self.link.start_tolerance:
            return None
        return (
            f"the robot's {self.arm.limits.names[j]} is at {q[j]:.4f} rad, {diff[j]:+.4f} rad from "
            f"the plan's start {start[j]:.4f} rad, the largest difference of its joints "
            f"(tolerance {self.link.start_tolerance:g} rad)"
        )

    def _to_start(self, start: NDArray[np.float64]) -> dict[str, Any] | None:
        """Bring the arm to ``start`` if needed and allowed; the approach's stats, or ``None``.

        Raises
        ------
        _LinkFault
            ``start_mismatch`` when the arm is not at the start and cannot be brought there.
        """
        q = self.measured_q()
        why = self.start_mismatch(q, start)
        if why is None:
            return None
        far = float(np.max(np.abs(q - start)))
        blocked = None
        if not self.link.approach:
            blocked = (
                "the arm is not brought there unasked: pass --approach "
                "(FrankaLinkConfig.approach) to let the controller bring it to the plan's start"
            )
        elif far > self.link.max_approach:
            blocked = f"the approach covers at most {self.link.max_approach:g} rad, not {far:.3f}"
        if blocked is None:
            path, blocked = self._approach_path(q, start)
        if blocked is None:
            times = np.asarray(
                self.arm.timing(path, self.link.approach_duration).times, dtype=float
            )
            check = self.free_world.check_path(path, times)
            if check.first_contact is not None:
                hit = check.first_contact.as_where()
                blocked = f"the way there meets {hit['obstacle']} ({hit['body']})"
            elif check.status in ("joint_limit", "check_error"):
                blocked = f"the way there fails its check: {check.message}"
        if blocked is None:
            _, _, end = grasp_schedule(times, self.arm.task.finger_opening, self.config)
            table = self.reference.set_path(
                times,
                path,
                DEFAULT_FINGER_OPENING,
                DEFAULT_FINGER_OPENING,
                0.0,
                end,
                self.arm.chain,
            )
            run = self._run(table, float(times[-1]), end)
            if run["fault"] is not None:
                fault = run["fault"]
                fault.pop("collision", None)  # a collision on the way teaches nothing of the plan
                raise _LinkFault(
                    dict(fault, reason="on the way to the plan's start: " + fault["reason"])
                )
            why = self.start_mismatch(self.measured_q(), start)
            if why is None:
                return {"duration_s": float(times[-1]), **run["stats"]}
            blocked = "the approach did not get there"
        raise _LinkFault({"kind": "start_mismatch", "reason": f"{why}; {blocked}", "t": 0.0})

    def _approach_path(
        self, q: NDArray[np.float64], start: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], str | None]:
        """The way from ``q`` to ``start`` (7,): up, across, down; or why there is none.

        Straight joint segments (10 samples each) through the configurations that put the
        tool :data:`APPROACH_HEIGHT` m above the table over where it is (when it is lower)
        and over the start (IK, the grasp's orientation).
        """
        from models.franka.ik import solve_ik

        p = self.world.tool_positions(np.vstack([q, start]))
        height = self.arm.task.table_height + APPROACH_HEIGHT
        vias = [q]
        for p_i, seed in ((p[0], q), (p[1], start)):
            if p_i[2] >= height:
                continue
            target = np.r_[p_i[:2], height]
            lift = solve_ik(
                self.arm.model,
                target,
                self.arm.task.R_WT,
                q_init=seed,
                finger_opening=self.arm.task.finger_opening,
            )
            if not lift.success:
                return q[None], f"no configuration puts the tool at {target.round(3).tolist()}"
            vias.append(lift.q)
        vias.append(start)
        segments = [
            np.linspace(a, b, 10, endpoint=False) for a, b in zip(vias[:-1], vias[1:], strict=True)
        ]
        return np.vstack([*segments, start[None]]), None

    # ------------------------------------------------------------------ the loop
    def _run(self, table: NDArray[np.float64], path_end: float, end: float) -> dict[str, Any]:
        """One torque-controlled motion through ``table`` until ``end`` s: measured rows, fault, stats."""
        import pylibfranka as pf

        robot = self.connect()
        torque = LinkTorque(
            self.controller,
            table,
            path_end,
            self.config.max_tool_error,
            self.config.max_torque_ratio,
            self.arm.limits.names,
        )
        n_max = len(table) + 1000
        Q = np.zeros((n_max, 7))
        T = np.zeros(n_max)
        latency, period = np.zeros(n_max), np.zeros(n_max)
        x = np.zeros(18)
        x[7:9] = self.arm.task.finger_opening
        t, k, missed, success = 0.0, 0, 0, 1.0
        fault: dict[str, Any] | None = None
        wall0 = last = time.perf_counter()
        try:
            control = robot.start_torque_control()
            while True:
                state, duration = control.readOnce()
                now = time.perf_counter()
                ticks = max(1, int(round(duration.to_sec() / _PERIOD))) if k else 0
                missed += max(0, ticks - 1)
                t += ticks * _PERIOD
                x[:7], x[9:16] = state.q, state.dq
                c = torque(t, x)
                finished = torque.fault is not None or t >= end - 1e-9 or k >= n_max - 1
                command = pf.Torques(c.tolist())
                command.motion_finished = finished
                control.writeOnce(command)
                done = time.perf_counter()
                Q[k], T[k], latency[k], period[k] = x[:7], t, done - now, now - last
                success = min(success, float(state.control_command_success_rate))
                last, k = now, k + 1
                if finished:
                    break
        except Exception as exc:  # noqa: BLE001 -- libfranka's are named, others raised
            fault = self._libfranka_fault(exc, t, Q[k - 1] if k else None)
        wall = time.perf_counter() - wall0
        if fault is None:
            fault = torque.fault
        lat_ms, per_ms = latency[:k] * 1e3, period[1:k] * 1e3
        stats = {
            "ticks": k,
            "loop_rate_hz": float(k / wall) if wall > 0 else None,
            "missed_ticks": int(missed),
            "command_success_rate_min": success,
            "latency_ms": _percentiles(lat_ms),
            "period_ms": _percentiles(per_ms),
        }
        return {
            "t": t,
            "q": Q[:k],
            "times": T[:k],
            "fault": fault,
            "stats": stats,
            "torque": torque,
            "wall": wall,
        }

    def _libfranka_fault(
        self, exc: Exception, t: float, q: NDArray[np.float64] | None
    ) -> dict[str, Any]:
        """The ``where`` of libfranka's exception ``exc`` at ``t`` s (``q`` the last measured joints).

        Raises
        ------
        Exception
            ``exc`` again if it is not libfranka's (pylibfranka's exceptions share no base).
        """
        import pylibfranka as pf

        text = str(exc)
        reason = text if text.startswith("libfranka") else f"libfranka: {text}"
        if isinstance(exc, pf.ControlException):
            return self._reflex(reason, t, q)
        if isinstance(exc, pf.NetworkException):
            self.close()
            return {"kind": "robot_network", "reason": reason, "t": t}
        others = (
            pf.FrankaException,
            pf.CommandException,
            pf.RealtimeException,
            pf.InvalidOperationException,
        )
        if isinstance(exc, others):
            self._needs_recovery = True
            return {"kind": "robot_error", "reason": reason, "t": t}
        raise exc

    def _reflex(self, reason: str, t: float, q: NDArray[np.float64] | None) -> dict[str, Any]:
        """The ``where`` of a libfranka ``ControlException`` from the errors it reports."""
        self._needs_recovery = True
        try:
            names = error_names(self.robot.read_once().last_motion_errors)
            if q is None:
                q = self.measured_q()
        except Exception:  # noqa: BLE001 -- the reflex is named from the message then
            names = []
        where: dict[str, Any] = {"reason": reason, "t": t, "errors": names}
        if REFLEX_COLLISIONS & set(names) and q is not None:
            near = self.world.check_configuration(q)
            where.update(
                kind="robot_reflex",
                body=near.min_pair[0],
                obstacle=near.min_pair[1],
                point=self.world.tool_positions(q[None])[0].tolist(),
                collision=True,
            )
        elif "communication_constraints_violation" in names or (
            not names and "communication_constraints_violation" in reason
        ):
            where["kind"] = "communication_constraints_violation"
        else:
            where["kind"] = "robot_reflex"
        return where

    # ------------------------------------------------------------------ execute
    def simulate(self, q_path: NDArray[np.float64], times: NDArray[np.float64]) -> SimulationResult:
        """Run the timed path ``q_path`` (n, 7) at ``times`` (n,) s on the arm."""
        task = self.arm.task
        schedule = schedule_path(self.reference, self.arm, q_path, times, self.config)
        table, release, end = schedule.table, schedule.release, schedule.end
        wall0 = time.perf_counter()
        approach: dict[str, Any] | None = None
        run: dict[str, Any] | None = None
        try:
            approach = self._to_start(np.asarray(q_path[0], dtype=float))
            run = self._run(table, float(times[-1]), end)
            fault = run["fault"]
        except _LinkFault as exc:
            fault = exc.where
        except Exception as exc:  # noqa: BLE001 -- libfranka's errors before the motion
            fault = self._libfranka_fault(exc, 0.0, None)
        wall = time.perf_counter() - wall0
        Qm = run["q"] if run is not None else np.zeros((0, 7))
        tm = run["times"] if run is not None else np.zeros(0)
        contact: dict[str, Any] | None = None
        if fault is not None and fault.pop("collision", False):
            contact, fault = fault, None
        elif fault is None and len(Qm) > 1:
            held = tm <= release + 1e-9
            check = self.world.check_path(Qm[held], tm[held])
            if check.first_contact is not None:
                contact = dict(check.first_contact.as_where(), measured=True)
        p_meas = self.world.tool_positions(Qm) if len(Qm) else np.zeros((0, 3))
        if len(Qm):
            # released there, the cube drops straight onto the table below (the place is on it)
            i_rel = int(np.searchsorted(tm, release))
            cube_final = p_meas[min(i_rel, len(p_meas) - 1)].copy()
            cube_final[2] = task.table_height + task.cube_extent[2] / 2
        else:
            cube_final = np.full(3, np.nan)
        goal_distance = float(np.linalg.norm(cube_final - task.place))
        at_samples(times, fault, contact)
        status = verdict(fault, contact, goal_distance, task.goal_tolerance)
        torque = run["torque"] if run is not None else None
        max_err, rms_err = torque.tracking() if torque is not None else (float("nan"),) * 2
        details = {"approach": approach, **(run["stats"] if run is not None else {})}
        rec = self._recording(tm, Qm, p_meas, table, q_path, times, release, contact)
        return SimulationResult(
            status,
            contact,
            cube_final,
            goal_distance,
            float("nan"),
            max_err,
            rms_err,
            float(run["t"]) if run is not None else 0.0,
            wall,
            rec,
            int(run["stats"]["ticks"]) if run is not None else 0,
            fault,
            self.controller.log.summary(self.controller.period) if run is not None else {},
            ran="franka",
            extra_details={"franka": details},
        )

    def _recording(
        self,
        tm: NDArray,
        Qm: NDArray,
        p_meas: NDArray,
        table: NDArray,
        q_path: NDArray,
        times: NDArray,
        release: float,
        contact: dict[str, Any] | None,
    ) -> Recording:
        """The measured motion at ``record_period``, the cube in the hand until the release."""
        keep = np.flatnonzero(np.diff(np.floor(tm / self.config.record_period), prepend=-1) > 0)
        t, Q, P = tm[keep], Qm[keep], p_meas[keep]
        Qf = self.arm.full(Q) if len(Q) else np.zeros((0, 9))
        X = self.arm.chain.frame_poses(Qf, ["tool"])[:, 0] if len(Q) else np.zeros((0, 4, 4))
        from scipy.spatial.transform import Rotation

        quat = (
            Rotation.from_matrix(X[:, :3, :3]).as_quat()[:, [3, 0, 1, 2]]
            if len(Q)
            else np.zeros((0, 4))
        )
        cube = P.copy()
        after = t > release
        if after.any() and (~after).any():
            cube[after] = P[~after][-1]
            quat[after] = quat[~after][-1]
        k = np.minimum(np.round(t / _PERIOD).astype(int), len(table) - 1)
        plan_p = self.arm.chain.frame_poses(self.arm.full(q_path), ["tool"])[:, 0, :3, 3]
        point = contact.get("witness", contact.get("point")) if contact else None
        return Recording(
            t=t,
            q=Qf,
            cube_quat=quat,
            cube_p=cube,
            p_WT=P,
            p_WT_ref=table[k, :3],
            plan_q=np.asarray(q_path),
            plan_times=np.asarray(times),
            plan_p=plan_p,
            contact_point=np.asarray(point if point is not None else [np.nan] * 3, dtype=float),
            scene=self.scene,
            outcome={},
        )


class FrankySim:
    """franky-sim (the [robot] extra's MuJoCo FR3 speaking libfranka's protocol) as a child process.

    It binds TCP 1337 (the robot) and 1338 (the gripper) on ``host``, by default the first
    127.0.0.x where both are free: the loopback only. (Its state goes out over UDP from a
    socket bound to 0.0.0.0 at a free port, as libfranka's server does.) :meth:`stop`
    terminates it, kills it if it does not exit, and reaps it; so does leaving a ``with``.

    Raises
    ------
    RuntimeError
        If it exits or does not announce its address within ``timeout`` s.
    """

    def __init__(self, host: str | None = None, timeout: float = 90.0) -> None:
        import os
        import select
        import subprocess
        import sys
        import threading

        self.host = host or _free_loopback()
        exe = Path(sys.executable).with_name("franky-sim")
        self.proc = subprocess.Popen(
            [str(exe), "-s", "mujoco", "--hostname", self.host],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),  # its ready line, not a full buffer
        )
        stdout = self.proc.stdout
        assert stdout is not None, "Popen with stdout=PIPE gives franky-sim's output"
        end = time.monotonic() + timeout
        lines: list[bytes] = []
        while time.monotonic() < end:
            ready, _, _ = select.select([stdout], [], [], 0.5)
            line = stdout.readline() if ready else b""
            lines.append(line)
            if b"Connect to the server using" in line:
                break
            if self.proc.poll() is not None:
                raise RuntimeError(f"franky-sim exited: {b''.join(lines).decode().strip()}")
        else:
            self.stop()
            raise RuntimeError(f"franky-sim announced no address within {timeout:g} s")
        # drain its output so that it never blocks on a full pipe
        threading.Thread(target=stdout.read, daemon=True).start()

    def stop(self) -> None:
        """Terminate (then kill) the simulator and reap it."""
        import subprocess

        for signal_it in (self.proc.terminate, self.proc.kill):
            if self.proc.poll() is None:
                signal_it()
            try:
                self.proc.wait(5)
                return
            except subprocess.TimeoutExpired:
                continue

    def __enter__(self) -> FrankySim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _free_loopback() -> str:
    """The first 127.0.0.x whose TCP ports 1337 (robot) and 1338 (gripper) are free."""
    import socket

    for x in range(1, 255):
        host = f"127.0.0.{x}"
        try:
            for port in (1337, 1338):
                with socket.socket() as s:
                    s.bind((host, port))
        except OSError:
            continue
        return host
    raise RuntimeError("no loopback address has the ports 1337 and 1338 free")


def _connect(address: str, realtime: Any, timeout: float) -> Any:
    """``pylibfranka.Robot(address, realtime)``, or ``robot_network`` if it does not answer in ``timeout`` s.

    libfranka's connection waits without a bound for a robot that accepts the socket but
    never answers (franky-sim serving another client does so). The wait runs in a thread,
    left behind when it times out; the bound holds only if pylibfranka releases the GIL
    while it waits, which is not verified (a test of it hung once and was removed).
    """
    import threading

    import pylibfranka as pf

    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            box["robot"] = pf.Robot(address, realtime)
        except Exception as exc:  # noqa: BLE001 -- handed to the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=connect, name=f"libfranka-connect-{address}", daemon=True)
    thread.start()
    thread.join(timeout)
    if "error" in box:
        raise box["error"]
    if "robot" not in box:
        raise _LinkFault(
            {
                "kind": "robot_network",
                "reason": f"the robot at {address} accepted no libfranka connection within "
                f"{timeout:g} s (is another client connected?)",
                "t": 0.0,
            }
        )
    return box["robot"]


def _percentiles(values: NDArray[np.float64]) -> dict[str, float | None]:
    """Median, 99th percentile and maximum of ``values`` (ms), ``None`` for none."""
    if not len(values):
        return {"median": None, "p99": None, "max": None}
    p50, p99 = np.percentile(values, [50, 99])
    return {"median": float(p50), "p99": float(p99), "max": float(values.max())}


def make_franka_executor(
    scene: Scene,
    link: FrankaLinkConfig,
    config: DrakeExecutorConfig | None = None,
    record_dir: str | Path | None = None,
) -> ArmExecutor[FrankaLinkSimulator]:
    """The ``franka`` executor for ``scene`` on the arm ``link`` names (``negfb feedback --executor franka``).

    The pipeline of :mod:`sims.arm_executor` with :class:`FrankaLinkSimulator`: the plan,
    the FCL pre-check, the timing and the validation are the arm's (its model, geometry and
    published limits). The default ``config`` runs no plan the pre-check rejects
    (``simulate_all`` off). ``record_dir`` overrides ``config.record_dir``.
    """
    cfg = (config or DrakeExecutorConfig(simulate_all=False)).with_record_dir(record_dir)
    sim = arm_diagram(scene, cfg.scene)
    kind = franka_arm(link.robot)
    world_cfg = kind.world_config(
        WorldConfig(finger_opening=sim.task.finger_opening, stop_at_first_contact=True)
    )
    robot_models = kind.load()
    world = make_franka_world(scene, sim.task, world_cfg, robot_models)
    free_world = FrankaWorld.from_scene(scene, world_cfg, robot_models)
    precheck = PreCheck.build(scene, cfg, sim.task, kind.limits, world=world)
    arm = precheck.arm
    recorder = Recorder(cfg.record_dir, arm, scene.source) if cfg.record_dir else None
    simulator = FrankaLinkSimulator(sim, arm, cfg, link, world, free_world, scene.source)
    return ArmExecutor(
        "franka", scene, cfg, precheck, LimitsValidator(arm, cfg), simulator, recorder
    )
