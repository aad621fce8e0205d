"""The impedance controller as a robot link's 1 kHz torque callback, with the run's checks.

A robot that adds gravity itself (the real arm, the ``hil`` robot process, franky-sim)
takes the controller's torque without gravity. :class:`LinkTorque` turns the Cartesian
impedance law (:class:`sims.impedance.CartesianImpedanceController`, its reference table
from :class:`sims.impedance.PathReference`) into that command, tick by tick:

- the law at the measured state, logged against the torque limits (its ``TorqueLog``);
- gravity removed, the change since the last command limited to the torque rate
  (1 N m per 1 ms tick), and the torque with gravity clipped to the limits;
- the checks the in-process monitor makes (:mod:`sims.drake_monitor`): the tool more than
  ``max_tool_error`` from its reference is ``diverged``, and a law that demanded more than
  ``max_torque_ratio`` times a joint's limit is ``torque_limit``. The first fault is kept
  in ``fault`` (an ``Outcome.where``), and the caller ends the motion.

Used by :mod:`sims.hil_executor` (the ZeroMQ robot process) and :mod:`sims.franka_link`
(libfranka).

Public API: :class:`LinkTorque`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sims.impedance import CartesianImpedanceController

__all__ = ["LinkTorque"]


class LinkTorque:
    """One motion's torque callback (see the module docstring).

    Parameters
    ----------
    controller
        The impedance controller; its log is reset here.
    table
        Its reference at every tick, (n_ticks, REF_SIZE).
    path_end
        The planned path's last time (s): the tool error is checked up to it.
    max_tool_error
        m; ``None`` checks no tracking.
    max_torque_ratio
        ``None`` only logs the clipping.
    joint_names
        The 7 arm joints' names, for the messages.
    """

    def __init__(
        self,
        controller: CartesianImpedanceController,
        table: NDArray[np.float64],
        path_end: float,
        max_tool_error: float | None,
        max_torque_ratio: float | None,
        joint_names: tuple[str, ...],
    ) -> None:
        self.ctrl, self.table, self.path_end = controller, table, float(path_end)
        self.max_tool_error, self.max_torque_ratio = max_tool_error, max_torque_ratio
        self.joint_names = joint_names
        self.dt = controller.period
        self.step = controller.config.max_torque_rate * self.dt
        self.limits = controller.torque_limits
        self.prev: NDArray[np.float64] | None = None
        self.fault: dict[str, Any] | None = None
        self.errors: list[float] = []
        self.tool_position = np.full(3, np.nan)
        controller.log.reset()

    def reference(self, t: float) -> NDArray[np.float64]:
        """The reference vector of the tick at ``t`` s (the last one after the table ends)."""
        return self.table[min(int(round(t / self.dt)), len(self.table) - 1)]

    def __call__(self, t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The torque command (7,) N m, without gravity, at time ``t`` s and robot state ``x`` (18,)."""
        ctrl = self.ctrl
        law = ctrl.compute(x, self.reference(t))
        ctrl.log.record(t, law)
        g = ctrl.last_gravity
        c = law - g
        if self.prev is not None:
            c = self.prev + np.clip(c - self.prev, -self.step, self.step)
        c = np.clip(c + g, -self.limits, self.limits) - g
        self.prev = c
        self.tool_position = p = ctrl.last_tool_position
        if t <= self.path_end + 1e-9:
            self.errors.append(float(np.linalg.norm(p - self.reference(t)[:3])))
            self._check_tracking(t, p)
        self._check_torque(t)
        return c

    def _check_tracking(self, t: float, p: NDArray[np.float64]) -> None:
        bound = self.max_tool_error
        if bound is None or self.fault is not None or not self.errors[-1] > bound:
            return
        self.fault = {
            "kind": "diverged",
            "reason": f"the tool is {self.errors[-1]:.3f} m from its reference "
            f"(bound {bound:g} m) at t = {t:.3f} s",
            "t": t,
            "tool_error": self.errors[-1],
            "point": p.tolist(),
        }

    def _check_torque(self, t: float) -> None:
        log, max_ratio = self.ctrl.log, self.max_torque_ratio
        if max_ratio is None or log.first_excess is None or self.fault is not None:
            return
        j = int(np.argmax(log.peak_ratio))
        if log.peak_ratio[j] <= max_ratio:
            return
        lim = float(log.limits[j])
        self.fault = {
            "kind": "torque_limit",
            "reason": f"{self.joint_names[j]} demanded {log.peak_ratio[j] * lim:.1f} N m, "
            f"{log.peak_ratio[j]:.1f} times its {lim:g} N m limit, by t = {t:.3f} s",
            "t": t,
            "joint": self.joint_names[j],
            "demanded_Nm": float(log.peak_ratio[j] * lim),
            "limit_Nm": lim,
            "ratio": float(log.peak_ratio[j]),
            "clipped_ticks": log.clipped_ticks,
        }

    def tracking(self) -> tuple[float, float]:
        """The largest and the root-mean-square tool error on the path (m), NaN if none."""
        err = np.asarray(self.errors)
        if not len(err):
            return float("nan"), float("nan")
        return float(err.max()), float(np.sqrt(np.mean(err**2)))
