"""Watching one Drake run of the Franka task, step by step.

:class:`ContactClassifier` says which of Drake's contacts are failures, by geometry id: a
robot link, a finger or the cube touching an obstacle (the table too, except the cube
resting on it and the base standing on it), the cube touching a link other than the hand
and fingers, or two links touching. :class:`RunMonitor` is the simulator's monitor,
called after every plant step: it records the first failing contact, stops the run at a
fault (``torque_limit``, ``diverged``; :class:`MonitorConfig` holds the bounds), samples
the recording and the tool's tracking error, and queries the clearance to the obstacles.
docs/drake_executor.md explains the verdicts and the bounds.

Arrays are time-first; positions in m, joint speeds in rad/s, torques in N m, times in s
from the start of the path.

Public API: :class:`ContactClassifier`, :class:`MonitorConfig`, :class:`RunMonitor`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import EventStatus

from sims.drake_scene import SimDiagram
from sims.replay import Recording

__all__ = ["ContactClassifier", "MonitorConfig", "RunMonitor"]

_UNSEEN: Any = object()  # a pair the classifier has not been asked about yet
_SUCCEEDED = EventStatus.Succeeded()  # the common step's status, made once

HAND_LINKS = frozenset({"panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_hand_tcp"})
SUPPORTS = frozenset({"table"})


class ContactClassifier:
    """Which contacts are failures, by geometry id (see the module docstring)."""

    def __init__(self, sim: SimDiagram) -> None:
        plant = sim.plant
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
        self.hand_links = set(HAND_LINKS)
        self.supports = set(SUPPORTS)
        self._memo: dict[tuple[Any, Any], tuple[str, str] | None] = {}

    def failing(self, id_a: Any, id_b: Any) -> tuple[str, str] | None:
        """``(body, other)`` for a failing contact, else ``None`` (memoised per pair)."""
        key = (id_a, id_b)
        hit = self._memo.get(key, _UNSEEN)
        if hit is _UNSEEN:
            hit = self._memo[key] = self._failing(id_a, id_b)
        return hit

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

    def clearance_pairs(self) -> list[tuple[Any, Any]]:
        """The (robot or cube geometry, obstacle geometry) pairs whose distance is the clearance.

        All such pairs but the cube on a support and the base on the table.
        """
        return [
            (g, o)
            for g, k in self.kind_of.items()
            if k in ("robot", "cube")
            for o, ko in self.kind_of.items()
            if ko == "obstacle"
            and not (k == "cube" and self.body_of[o] in self.supports)
            and not (self.body_of[g] == "panda_link0" and self.body_of[o] == "table")
        ]


@dataclass(frozen=True)
class MonitorConfig:
    """What a run is checked against.

    Parameters
    ----------
    speed_limits
        (7,) rad/s: an arm joint faster than this is a ``diverged`` fault.
    max_tool_error
        m: a tool farther than this from its reference is a ``diverged`` fault.
    max_torque_ratio
        A law demanding more than this times a joint's torque limit is a ``torque_limit``
        fault (``None``: only recorded).
    record_period, clearance_period
        s between recorded samples, and between clearance queries.
    stop_at_contact
        End the run at the first failing contact.
    """

    speed_limits: NDArray[np.float64]
    max_tool_error: float
    max_torque_ratio: float | None
    record_period: float
    clearance_period: float
    stop_at_contact: bool = True

    def __post_init__(self) -> None:
        limits = np.asarray(self.speed_limits)
        if limits.shape != (7,) or not np.all(limits > 0):
            raise ValueError(
                f"MonitorConfig.speed_limits must be 7 positive speeds, got {limits!r}"
            )
        for name in ("max_tool_error", "record_period", "clearance_period"):
            if not getattr(self, name) > 0:
                raise ValueError(
                    f"MonitorConfig.{name} must be positive, got {getattr(self, name)}"
                )
        if self.max_torque_ratio is not None and not self.max_torque_ratio > 0:
            raise ValueError(
                f"MonitorConfig.max_torque_ratio must be positive, got {self.max_torque_ratio}"
            )


class RunMonitor:
    """The simulator's monitor for one run of the timed path ``times`` (n,) s.

    Parameters
    ----------
    sim
        The diagram's handles (plant, scene graph, robot, cube, controller, reference).
    context
        The diagram's root context of this run.
    classifier
        Which contacts fail.
    times
        The plan's sample times (n,) s from 0 (to name the sample of a contact or fault).
    config
        :class:`MonitorConfig`.

    After the run: ``contact`` (the first failing contact's ``Outcome.where``) or
    ``None``, ``fault`` likewise, ``min_clearance`` (m), ``n_checks`` (steps watched),
    :meth:`tracking_errors` and :meth:`recording`.
    """

    def __init__(
        self,
        sim: SimDiagram,
        context: Any,
        classifier: ContactClassifier,
        times: NDArray,
        config: MonitorConfig,
    ) -> None:
        self.plant, self.sim, self.classifier, self.config = sim.plant, sim, classifier, config
        self.pc = sim.plant.GetMyContextFromRoot(context)
        self.sgc = sim.scene_graph.GetMyContextFromRoot(context)
        self.times, self.T = times, float(times[-1])
        self.tool = sim.plant.GetFrameByName("panda_hand_tcp", sim.robot)
        self.contact: dict[str, Any] | None = None
        self.fault: dict[str, Any] | None = None
        assert sim.controller is not None, "the monitor reads the impedance controller's log"
        self.torque_log = sim.controller.log
        self.arm_joints = [
            sim.plant.GetJointByName(f"panda_joint{i}", sim.robot).name() for i in range(1, 8)
        ]
        self.min_clearance = float("inf")
        self.n_checks = 0
        self._next_record = 0.0
        self._next_clear = 0.0
        self.rows: list[NDArray] = []
        self._pairs = classifier.clearance_pairs()
        self._contact_port = sim.plant.get_contact_results_output_port()
        self._nq = sim.plant.num_positions(sim.robot)
        # |x| within these bounds is a finite state with the arm's speeds within theirs (the
        # largest float, not inf, so that an infinite entry fails): the fault check's common case
        big = np.finfo(float).max
        nv = sim.plant.num_velocities(sim.robot)
        self._state_bounds = np.r_[
            np.full(self._nq, big), config.speed_limits, np.full(nv - len(config.speed_limits), big)
        ]
        self._query_port = sim.scene_graph.get_query_output_port()

    def __call__(self, context: Any) -> EventStatus:
        """Watch one simulator step: record failing contacts, faults and due samples.

        Called by the simulator as its monitor after every step.

        Parameters
        ----------
        context
            The diagram's root context at the step.

        Returns
        -------
        EventStatus
            ``ReachedTermination`` on a fault (named by its kind) or, with
            ``stop_at_contact``, on a failing contact; else ``Succeeded``.
        """
        self.n_checks += 1
        cr = self._contact_port.Eval(self.pc)
        cls = self.classifier
        for i in range(cr.num_point_pair_contacts()):
            info = cr.point_pair_contact_info(i)
            pp = info.point_pair()
            hit = cls.failing(pp.id_A, pp.id_B)
            if hit is not None and self.contact is None:
                self._record_contact(
                    context, hit, info.contact_point(), info.contact_force(), pp.depth
                )
        for i in range(cr.num_hydroelastic_contacts()):  # only with grasp = "friction"
            info = cr.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            hit = cls.failing(surface.id_M(), surface.id_N())
            if hit is not None and self.contact is None:
                self._record_contact(
                    context, hit, surface.centroid(), info.F_Ac_W().translational(), float("nan")
                )
        if self.fault is None:
            self.fault = self._check_fault(context)
        if self.fault is not None:
            return EventStatus.ReachedTermination(self.plant, self.fault["kind"])
        self.sample(context)
        if self.fault is not None:  # the tool error is checked on the recorded samples
            return EventStatus.ReachedTermination(self.plant, self.fault["kind"])
        if self.contact is not None and self.config.stop_at_contact:
            return EventStatus.ReachedTermination(self.plant, "contact")
        return _SUCCEEDED

    def _fault(self, context: Any, kind: str, reason: str, **extra: Any) -> dict[str, Any]:
        t = float(context.get_time())
        return {
            "kind": kind,
            "reason": reason,
            "t": t,
            "sample": int(np.argmin(np.abs(self.times - t))),
            **extra,
        }

    def _check_fault(self, context: Any) -> dict[str, Any] | None:
        """A ``torque_limit`` or ``diverged`` fault at this step, else ``None``.

        By exception: a finite state whose arm speeds are within their bounds, with no
        torque excess logged, is the common step and has no fault; any other step takes
        the checks below, in their order, which name the fault.
        """
        x = self.plant.GetPositionsAndVelocities(self.pc, self.sim.robot)
        if self.torque_log.first_excess is None and (np.abs(x) <= self._state_bounds).all():
            return None
        t = float(context.get_time())
        if not np.all(np.isfinite(x)):
            return self._fault(
                context, "diverged", f"the robot's state is not finite at t = {t:.3f} s"
            )
        log = self.torque_log
        max_ratio = self.config.max_torque_ratio
        if max_ratio is not None and log.first_excess is not None:
            j = int(np.argmax(log.peak_ratio))
            if not log.peak_ratio[j] <= max_ratio:
                limit = float(log.limits[j])
                demanded = float(log.peak_ratio[j] * limit)
                return self._fault(
                    context,
                    "torque_limit",
                    f"{self.arm_joints[j]} demanded {demanded:.1f} N m, {log.peak_ratio[j]:.1f} times its "
                    f"{limit:g} N m limit, by t = {t:.3f} s (first exceeded at t = {log.first_excess['t']:.3f} s)",
                    joint=self.arm_joints[j],
                    demanded_Nm=demanded,
                    limit_Nm=limit,
                    ratio=float(log.peak_ratio[j]),
                    clipped_ticks=log.clipped_ticks,
                )
        v = np.abs(x[self._nq :][:7])
        speed_limits = self.config.speed_limits
        ratio = v / speed_limits
        j = int(np.argmax(ratio))
        if ratio[j] > 1.0:
            return self._fault(
                context,
                "diverged",
                f"{self.arm_joints[j]} moves at {v[j]:.2f} rad/s, beyond its bound {speed_limits[j]:.3g} rad/s, "
                f"at t = {t:.3f} s",
                joint=self.arm_joints[j],
                speed=float(v[j]),
                bound=float(speed_limits[j]),
            )
        return None

    def _record_contact(
        self, context: Any, hit: tuple[str, str], point: Any, force: Any, depth: float
    ) -> None:
        t = float(context.get_time())
        p_WT = self.tool.CalcPoseInWorld(self.pc).translation()
        self.contact = {
            "obstacle": hit[1],
            "body": hit[0],
            "sample": int(np.argmin(np.abs(self.times - t))),
            "t": t,
            "point": p_WT.tolist(),
            "contact_point": np.asarray(point).tolist(),
            "force": float(np.linalg.norm(force)),
            "depth": float(depth),
            "kind": "drake_contact",
        }
        self.sample(context, force=True)

    def sample(self, context: Any, force: bool = False) -> None:
        """Record a sample if one is due (or ``force``), querying the clearance if due.

        A tool too far from its reference is a ``diverged`` fault.
        """
        t = float(context.get_time())
        if t + 1e-9 >= self._next_clear:
            self._next_clear = t + self.config.clearance_period
            self._clearance()
        if not force and t + 1e-9 < self._next_record:
            return
        self._next_record = t + self.config.record_period
        q = self.plant.GetPositions(self.pc, self.sim.robot)
        X_WC = self.plant.GetFreeBodyPose(self.pc, self.sim.cube)
        p_WT = self.tool.CalcPoseInWorld(self.pc).translation()
        reference = self.sim.reference
        assert reference is not None, "the monitor records the reference it is given"
        k = min(int(round(t / reference.period)), len(reference.table) - 1)
        p_ref = reference.table[k, :3]
        quat = X_WC.rotation().ToQuaternion()
        self.rows.append(np.r_[t, q, quat.wxyz(), X_WC.translation(), p_WT, p_ref])
        error = float(np.linalg.norm(p_WT - p_ref))
        max_error = self.config.max_tool_error
        if self.fault is None and not error <= max_error:
            self.fault = self._fault(
                context,
                "diverged",
                f"the tool is {error:.3f} m from its reference (bound {max_error:g} m) "
                f"at t = {t:.3f} s",
                tool_error=error,
                point=p_WT.tolist(),
            )

    def _clearance(self) -> None:
        qo = self._query_port.Eval(self.sgc)
        best = self.min_clearance
        for g, o in self._pairs:
            d = qo.ComputeSignedDistancePairClosestPoints(g, o).distance
            best = min(best, d)
        self.min_clearance = float(best)

    def tracking_errors(self) -> NDArray[np.float64]:
        """Distance (m) of the tool from its reference at the samples on the path, (n_samples,).

        The hold and release after the path are not included.
        """
        R = np.asarray(self.rows)
        if not len(R):
            return np.zeros(0)
        on_path = R[:, 0] <= self.T + 1e-9
        return np.linalg.norm(R[on_path, 17:20] - R[on_path, 20:23], axis=1)

    def recording(self, q_path: NDArray, times: NDArray, plan_p: NDArray, scene: str) -> Recording:
        """The run's :class:`sims.replay.Recording` (outcome left empty), with the plan.

        The plan is ``q_path`` (m, 7), ``times`` (m,) s and its tool positions ``plan_p``
        (m, 3).
        """
        R = np.asarray(self.rows)
        return Recording(
            t=R[:, 0],
            q=R[:, 1:10],
            cube_quat=R[:, 10:14],
            cube_p=R[:, 14:17],
            p_WT=R[:, 17:20],
            p_WT_ref=R[:, 20:23],
            plan_q=np.asarray(q_path),
            plan_times=np.asarray(times),
            plan_p=plan_p,
            contact_point=(
                np.asarray(self.contact["contact_point"]) if self.contact else np.full(3, np.nan)
            ),
            scene=scene,
            outcome={},
        )
