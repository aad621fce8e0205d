"""The timing of the Panda's joint paths within its published limits, and their validator.

The limits are :data:`models.franka.limits.PANDA_LIMITS` (the published table).

What the arm executes is not the plan's samples but the reference the controller tracks
at 1 kHz: the clamped cubic spline through the samples (:func:`reference_spline`, the one
:class:`sims.impedance.PathReference` tabulates), at rest before the first and after the
last sample. :func:`validate_timed_path` samples that reference at every 1 ms tick and
differentiates it as the FCI does, by finite differences over one tick, so that the jump
from rest into the spline's first acceleration counts as jerk (and as torque rate) exactly
as on the robot. It checks position, velocity, acceleration, jerk, the inverse-dynamics
torque (with gravity: what the joint must produce) and the rate of the commanded torque
(without gravity, which the arm adds itself), and names the first violation in time.

:func:`time_joint_path` times a joint path: Drake's TOPPRA gives the time-optimal timing
within ``fraction`` of the velocity and acceleration limits; TOPPRA bounds no jerk, so the
reference through the retimed samples is then validated, and while it violates a limit
(jerk, most often) its times are stretched uniformly. A uniform stretch by ``k`` divides
velocity by ``k``, acceleration by ``k^2`` and jerk by ``k^3`` (and the inertial part of
the torque rate by ``k^3``), so the stretch ``k = max(v, a^(1/2), j^(1/3))`` of the worst
ratios over the limit removes the violation; it is repeated (at most ``max_stretches``
times) for the terms that do not scale (gravity, the one-tick jump from rest). Jerk is thus
bounded by a check of the executed reference and a stretch, not by the optimiser.

Public API: :class:`LimitViolation`, :func:`reference_spline`, :func:`sample_reference`,
:func:`validate_timed_path`, :func:`time_joint_path`, :class:`TimingResult`,
:data:`CONTROL_PERIOD`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from models.franka.limits import DEFAULT_FINGER_OPENING, PANDA_LIMITS, PandaLimits

__all__ = [
    "LimitViolation",
    "reference_spline",
    "sample_reference",
    "validate_timed_path",
    "time_joint_path",
    "TimingResult",
    "CONTROL_PERIOD",
    "QUANTITIES",
    "MAX_DURATION",
]

#: The FCI's control period (s): 1 kHz.
CONTROL_PERIOD = 1e-3
#: The longest timed path accepted (s). Not a limit of the arm: a task's motion that needs
#: longer has gone wrong (TOPPRA once timed an optimised path at 4 days, which it had timed
#: at 0.77 s a cycle before; such a result now falls back to the velocity timing), and
#: checking it tick by tick would need memory in proportion (7 floats per 1 ms tick).
MAX_DURATION = 120.0
#: What :func:`validate_timed_path` checks, in the order it reports ties.
QUANTITIES = ("duration", "position", "velocity", "acceleration", "jerk", "torque", "torque_rate")
_UNITS = {
    "duration": "s",
    "position": "rad",
    "velocity": "rad/s",
    "acceleration": "rad/s^2",
    "jerk": "rad/s^3",
    "torque": "N m",
    "torque_rate": "N m/s",
}


@dataclass(frozen=True)
class LimitViolation:
    """The first limit a timed path breaks.

    ``joint`` (name), ``quantity`` (one of :data:`QUANTITIES`), ``t`` (s from the path's
    start), ``value`` and ``limit`` (the bound it passed, in ``unit``).
    """

    joint: str
    quantity: str
    t: float
    value: float
    limit: float

    @property
    def unit(self) -> str:
        """The unit of ``value`` and ``limit``."""
        return _UNITS[self.quantity]

    def describe(self) -> str:
        """One line: which joint broke which limit, when, by how much."""
        return (
            f"{self.joint} {self.quantity} {self.value:.4g} {self.unit} beyond its limit {self.limit:.4g} "
            f"{self.unit} at t = {self.t:.3f} s"
        )

    def as_where(self) -> dict[str, Any]:
        """``Outcome.where`` of a refused plan: ``kind = "plan_limits"`` and the fields."""
        return {
            "kind": "plan_limits",
            "reason": self.describe(),
            "joint": self.joint,
            "quantity": self.quantity,
            "t": self.t,
            "value": self.value,
            "limit": self.limit,
            "unit": self.unit,
        }


def reference_spline(times: NDArray[np.float64], q: NDArray[np.float64]) -> Any:
    """The reference the arm tracks: a clamped cubic spline (zero end velocities) of ``q`` (n, m) at ``times`` (n,) s.

    Returns a ``scipy.interpolate.CubicSpline`` (call it with ``nu`` for derivatives).
    """
    from scipy.interpolate import CubicSpline

    times = np.asarray(times, dtype=float)
    return CubicSpline(times - times[0], np.asarray(q, dtype=float), axis=0, bc_type="clamped")


def sample_reference(
    times: NDArray[np.float64],
    q: NDArray[np.float64],
    period: float = CONTROL_PERIOD,
    rest_ticks: int = 3,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The reference at every tick, with ``rest_ticks`` ticks at rest before and after.

    Parameters
    ----------
    times
        Sample times (n,) s, strictly increasing.
    q
        Joint path (n, 7) rad.

    Returns
    -------
    t, Q
        Tick times (m,) s from the path's start (negative for the rest before) and
        positions (m, 7) rad.
    """
    times = np.asarray(times, dtype=float) - float(times[0])
    T = float(times[-1])
    n = int(np.ceil(T / period - 1e-9)) + 1
    t_path = np.minimum(np.arange(n) * period, T)
    Q = reference_spline(times, q)(t_path)
    before = np.repeat(Q[:1], rest_ticks, axis=0)
    after = np.repeat(Q[-1:], rest_ticks, axis=0)
    t = np.r_[
        -period * np.arange(rest_ticks, 0, -1),
        np.arange(n) * period,
        (n - 1 + np.arange(1, rest_ticks + 1)) * period,
    ]
    return t, np.vstack([before, Q, after])


@functools.lru_cache(maxsize=1)
def _panda_model() -> Any:
    from models.franka.robot import load_panda

    return load_panda()[0]


def _torques(
    Q: NDArray, V: NDArray, A: NDArray, model: Any, finger: float
) -> tuple[NDArray, NDArray]:
    """Inverse-dynamics torque (with gravity) and gravity (m, 7) of the arm along (Q, V, A) (m, 7)."""
    import pinocchio as pin

    data = model.createData()
    m = len(Q)
    # the arm's rows with the fingers appended (at ``finger``, at rest), built once rather
    # than per tick: the same numbers reach the dynamics, without a concatenation per call
    Qf, Vf, Af = np.zeros((m, model.nq)), np.zeros((m, model.nq)), np.zeros((m, model.nq))
    Qf[:, :7], Qf[:, 7:] = Q, finger
    Vf[:, :7], Af[:, :7] = V, A
    tau = np.empty_like(Q)
    g = np.empty_like(Q)
    rnea, gravity = pin.rnea, pin.computeGeneralizedGravity
    for k in range(m):
        qk = Qf[k]
        tau[k] = rnea(model, data, qk, Vf[k], Af[k])[:7]
        g[k] = gravity(model, data, qk)[:7]
    return tau, g


#: the last :func:`_ratios` computed: (its key, the model it used, its result)
_last_ratios: tuple[tuple, Any, tuple[NDArray, dict[str, tuple[NDArray, NDArray]]]] | None = None


def _ratios(
    times: NDArray,
    q: NDArray,
    limits: PandaLimits,
    period: float,
    model: Any,
    finger: float,
    torques: bool,
) -> tuple[NDArray, dict[str, tuple[NDArray, NDArray]]]:
    """Per quantity: (tick times (m,), |value| (m, 7)) and the bound they are checked against.

    The last result is kept (read-only) for the same path, times and settings: the timing
    validates a path and then computes its stretch from the same reference, and the
    dynamics along every tick are most of that time.
    """
    global _last_ratios
    times, q = np.asarray(times, dtype=float), np.asarray(q, dtype=float)
    key = (
        times.shape,
        q.shape,
        times.tobytes(),
        q.tobytes(),
        float(period),
        float(finger),
        bool(torques),
    )
    last = _last_ratios
    if last is not None and last[0] == key and last[1] is model:
        return last[2]
    result = _compute_ratios(times, q, period, model, finger, torques)
    for arrays in result[1].values():
        for a in arrays:
            a.setflags(write=False)
    result[0].setflags(write=False)
    _last_ratios = (key, model, result)
    return result


def _compute_ratios(
    times: NDArray, q: NDArray, period: float, model: Any, finger: float, torques: bool
) -> tuple[NDArray, dict[str, tuple[NDArray, NDArray]]]:
    """:func:`_ratios` without the memo of the last one."""
    t, Q = sample_reference(times, q, period)
    V = np.diff(Q, axis=0) / period
    A = np.diff(V, axis=0) / period
    J = np.diff(A, axis=0) / period
    out = {
        "position": (t, Q),
        "velocity": (t[1:], V),
        "acceleration": (t[2:], A),
        "jerk": (t[3:], J),
    }
    if torques:
        # the dynamics at the ticks, with the differences' velocity and acceleration (backward, as measured)
        Vt = np.vstack([np.zeros((1, 7)), V])
        At = np.vstack([np.zeros((2, 7)), A])
        tau, g = _torques(Q, Vt, At, model, finger)
        out["torque"] = (t, tau)
        out["torque_rate"] = (t[1:], np.diff(tau - g, axis=0) / period)
    return t, out


def validate_timed_path(
    q: NDArray[np.float64],
    times: NDArray[np.float64],
    limits: PandaLimits = PANDA_LIMITS,
    period: float = CONTROL_PERIOD,
    model: Any = None,
    finger_opening: float = DEFAULT_FINGER_OPENING,
    torques: bool = True,
    tolerance: float = 1e-9,
) -> LimitViolation | None:
    """The first violation of ``limits`` by the reference of ``q`` at ``times``, else ``None``.

    Parameters
    ----------
    q
        Joint path (n, 7) rad (or (n, 9): the fingers are dropped).
    times
        Its sample times (n,) s, strictly increasing.
    limits
        The table (default the Panda's).
    period
        The tick (s) at which the reference is sampled and differentiated.
    model
        Pinocchio model of the Panda for the torques (default ``models.franka.robot.load_panda``).
    finger_opening
        Finger position (m) used in the dynamics.
    torques
        Check torque and torque rate too (needs the dynamics; about 30 ms per 5 s path).
    tolerance
        Relative slack on every bound.

    Returns
    -------
    LimitViolation or None
        The earliest violating tick's worst ratio; ties in time go to the order of
        :data:`QUANTITIES`, then the joint order.

    Raises
    ------
    ValueError
        If the shapes do not match, a value is not finite or the times do not increase.
    """
    q = np.asarray(q, dtype=float)
    times = np.asarray(times, dtype=float)
    if q.ndim != 2 or q.shape[1] not in (7, 9) or times.shape != (len(q),) or len(q) < 2:
        raise ValueError(
            f"a timed path is q (n, 7) and times (n,), n >= 2; got {q.shape} and {times.shape}"
        )
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(times))):
        raise ValueError("the timed path holds NaN or infinity")
    if np.any(np.diff(times) <= 0):
        raise ValueError("the times of a timed path must increase strictly")
    if times[-1] - times[0] > MAX_DURATION:
        return LimitViolation(
            "path", "duration", float(times[-1]), float(times[-1] - times[0]), MAX_DURATION
        )
    q = q[:, :7]
    if torques and model is None:
        model = _panda_model()
    _, parts = _ratios(times, q, limits, period, model, finger_opening, torques)
    best: tuple[float, int, float, int, float, float] | None = (
        None  # (t, quantity index, -ratio, joint, value, bound)
    )
    for qi, name in enumerate(QUANTITIES):
        if name not in parts:
            continue
        t, X = parts[name]
        if name == "position":
            over_hi = X - limits.upper * (1 + tolerance * np.sign(limits.upper)) - tolerance
            over_lo = limits.lower * (1 - tolerance * np.sign(limits.lower)) - tolerance - X
            bad = (over_hi > 0) | (over_lo > 0)
            bound = np.where(over_hi > 0, limits.upper, limits.lower)
            ratio = np.where(bad, 1.0 + np.maximum(over_hi, over_lo), 0.0)
        else:
            lim = limits.limit(name)
            ratio = np.abs(X) / lim
            bad = ratio > 1.0 + tolerance
            bound = np.broadcast_to(lim, X.shape)
        rows = np.flatnonzero(bad.any(axis=1))
        if not rows.size:
            continue
        k = int(rows[0])
        j = int(np.argmax(np.where(bad[k], ratio[k], -np.inf)))
        cand = (float(t[k]), qi, -float(ratio[k, j]), j, float(X[k, j]), float(bound[k, j]))
        if best is None or cand[:2] < best[:2]:
            best = cand
    if best is None:
        return None
    at, qi, _, j, value, limit = best
    return LimitViolation(limits.names[j], QUANTITIES[qi], at, value, limit)


def _worst_stretch(
    q: NDArray, times: NDArray, limits: PandaLimits, period: float, model: Any, finger: float
) -> float:
    """The uniform stretch ``max(v, a^(1/2), j^(1/3), dtau^(1/3), tau^(1/2))`` of the worst ratios (1 if none over)."""
    _, parts = _ratios(times, q, limits, period, model, finger, True)
    k = 1.0
    for name, power in (
        ("velocity", 1.0),
        ("acceleration", 0.5),
        ("jerk", 1 / 3),
        ("torque", 0.5),
        ("torque_rate", 1 / 3),
    ):
        r = float(np.max(np.abs(parts[name][1]) / limits.limit(name)))
        k = max(k, r**power)
    return k


@dataclass(frozen=True)
class TimingResult:
    """What :func:`time_joint_path` found.

    ``times`` (n,) s, ``duration`` s, the TOPPRA duration before any stretch
    (``toppra_s``), the stretches applied, and the remaining ``violation`` (``None`` when
    the timed path is within the limits).
    """

    times: NDArray[np.float64]
    duration: float
    toppra_s: float
    stretches: int
    violation: LimitViolation | None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Whether the timed path is within the limits."""
        return self.violation is None


class _ToppraFailed(RuntimeError):
    """TOPPRA gave no usable parameterisation; :func:`time_joint_path` falls back to :func:`_velocity_times`."""


def _velocity_times(q: NDArray, limits: PandaLimits, fraction: float) -> NDArray:
    """Times (n,) s of the knots of ``q`` (n, 7) at ``fraction`` of the velocity limits: TOPPRA's fallback.

    Each segment is as long as its slowest joint needs (at least one tick); the stretches
    of :func:`time_joint_path` then bring the path within every other limit.
    """
    seg = np.max(np.abs(np.diff(q, axis=0)) / (fraction * np.asarray(limits.velocity)), axis=1)
    return np.concatenate([[0.0], np.cumsum(np.maximum(seg, CONTROL_PERIOD))])


def _toppra_times(q: NDArray, limits: PandaLimits, fraction: float, finger: float) -> NDArray:
    """Times (n,) s of the knots of ``q`` (n, 7) under TOPPRA, within ``fraction`` of v and a limits."""
    from pydrake.multibody.optimization import CalcGridPointsOptions, Toppra
    from pydrake.trajectories import PiecewisePolynomial

    plant = _drake_arm_plant()
    n = len(q)
    s = np.linspace(0.0, 1.0, n)
    Q9 = np.hstack([q, np.full((n, plant.num_positions() - 7), finger)])
    path = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        s, Q9.T, np.zeros(Q9.shape[1]), np.zeros(Q9.shape[1])
    )
    opts = CalcGridPointsOptions()
    opts.min_points = max(2 * n, 100)
    grid = Toppra.CalcGridPoints(path, opts)
    toppra = Toppra(path, plant, grid)
    big = np.full(Q9.shape[1] - 7, 1e3)
    vmax = np.r_[fraction * limits.velocity, big]
    amax = np.r_[fraction * limits.acceleration, big]
    toppra.AddJointVelocityLimit(-vmax, vmax)
    toppra.AddJointAccelerationLimit(-amax, amax)
    st = toppra.SolvePathParameterization()
    if st is None:
        raise _ToppraFailed("no parameterisation of the path")
    breaks = np.asarray(st.get_segment_times(), dtype=float)
    if not (np.all(np.isfinite(breaks)) and np.all(np.diff(breaks) > 0)):
        # seen on an optimised path: evaluating such a trajectory fails a Drake assertion,
        # which pydrake raises as SystemExit
        raise _ToppraFailed(
            f"a parameterisation with {'non-finite' if not np.all(np.isfinite(breaks)) else 'unordered'} "
            "segment times"
        )
    if breaks[-1] - breaks[0] > MAX_DURATION:
        # seen twice on optimised Franka paths (60 s, then 396 326 s for the same path to
        # 1e-10 of its cost): the validator would refuse it, where the velocity timing and
        # its stretches give a path within the limits
        raise _ToppraFailed(
            f"a parameterisation {breaks[-1] - breaks[0]:.4g} s long, beyond {MAX_DURATION:g} s"
        )
    t_dense = np.linspace(breaks[0], breaks[-1], 20 * n)
    # one call for every instant: value(t)'s numbers, in the same bits, without a Python loop
    s_dense = st.vector_values(t_dense)[0]
    s_dense = np.maximum.accumulate(np.clip(s_dense, 0.0, 1.0))
    times = np.interp(s, s_dense, t_dense)
    times[0], times[-1] = t_dense[0], t_dense[-1]
    # knots TOPPRA passes in the same instant (a path standing still) get a tick apart
    for i in range(1, n):
        times[i] = max(times[i], times[i - 1] + CONTROL_PERIOD)
    return times - times[0]


@functools.lru_cache(maxsize=1)
def _drake_arm_plant() -> Any:
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    from models.franka.drake_urdf import drake_ready_urdf

    plant = MultibodyPlant(0.0)
    (robot,) = Parser(plant).AddModels(str(drake_ready_urdf()))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", robot))
    plant.Finalize()
    return plant


def time_joint_path(
    q: NDArray[np.float64],
    limits: PandaLimits = PANDA_LIMITS,
    fraction: float = 0.8,
    min_duration: float = 0.0,
    period: float = CONTROL_PERIOD,
    model: Any = None,
    finger_opening: float = DEFAULT_FINGER_OPENING,
    max_stretches: int = 20,
) -> TimingResult:
    """Time the joint path ``q`` (n, 7) within ``limits`` (see the module docstring).

    Parameters
    ----------
    q
        Joint path (n, 7) rad, n >= 2, starting and ending at rest.
    limits
        The table; TOPPRA uses ``fraction`` of its velocity and acceleration limits.
    fraction
        Share (0, 1] of the velocity and acceleration limits TOPPRA may use (a margin for
        the tracking controller); the validation uses the full table.
    min_duration
        The shortest duration (s): a faster optimum is stretched uniformly to it.
    period, model, finger_opening
        As :func:`validate_timed_path`.
    max_stretches
        Uniform stretches tried before giving up (the violation is then returned).

    Returns
    -------
    TimingResult
        The times (n,) s from 0 and the remaining violation, if any.
    """
    q = np.asarray(q, dtype=float)[:, :7]
    if q.ndim != 2 or len(q) < 2 or not np.all(np.isfinite(q)):
        raise ValueError(
            f"time_joint_path needs a finite joint path (n >= 2, 7), got shape {q.shape}"
        )
    if not 0 < fraction <= 1:
        raise ValueError("fraction must be in (0, 1]")
    model = model if model is not None else _panda_model()
    if np.allclose(q, q[0], atol=1e-12, rtol=0):  # standing still: any duration will do
        times = np.linspace(0.0, max(min_duration, period * (len(q) - 1)), len(q))
        return TimingResult(
            times,
            float(times[-1]),
            0.0,
            0,
            validate_timed_path(q, times, limits, period, model, finger_opening),
        )
    info: dict[str, Any] = {}
    try:
        times = _toppra_times(q, limits, fraction, finger_opening)
    except _ToppraFailed as exc:
        times, info["toppra"] = (
            _velocity_times(q, limits, fraction),
            f"failed ({exc}); timed by the velocity limits",
        )
    toppra_s = float(times[-1])
    if toppra_s < min_duration:
        times = times * (min_duration / toppra_s)
    stretches = 0
    violation = validate_timed_path(q, times, limits, period, model, finger_opening)
    while (
        violation is not None
        and violation.quantity not in ("position", "duration")
        and stretches < max_stretches
    ):
        k = max(1.02, _worst_stretch(q, times, limits, period, model, finger_opening) * 1.01)
        times = times * k
        stretches += 1
        violation = validate_timed_path(q, times, limits, period, model, finger_opening)
    return TimingResult(times, float(times[-1]), toppra_s, stretches, violation, info)
