"""The Panda's limits table, the validator of timed joint paths and the TOPPRA timing.

Violating plans are built by hand from closed forms: the profile
``q(t) = q0 + A (w t - sin(w t))`` starts and ends at rest with zero acceleration, and has
velocity ``A w (1 - cos w t)`` (peak ``2 A w``), acceleration ``A w^2 sin w t`` and jerk
``A w^3 cos w t``, so the first violation's joint, quantity, time and value are known.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_array_equal

from models.franka.limits import PANDA_LIMITS, PandaLimits
from models.franka.robot import READY_Q, joint_limits, load_panda
from models.franka.timing import time_joint_path, validate_timed_path


@pytest.fixture(scope="module")
def model():
    return load_panda()[0]


def _profile(joint: int, A: float, w: float, n: int = 400):
    """READY_Q with ``joint`` moving along A (w t - sin w t) over one period 2 pi / w."""
    T = 2 * np.pi / w
    t = np.linspace(0.0, T, n)
    q = np.repeat(READY_Q[None], n, axis=0)
    q[:, joint] += A * (w * t - np.sin(w * t))
    return q, t


def test_the_table_agrees_with_the_urdf(model):
    """Position, velocity and torque limits: the published table and example-robot-data's URDF."""
    urdf = joint_limits(model)
    np.testing.assert_allclose(PANDA_LIMITS.lower, urdf.lower, atol=1e-4)
    np.testing.assert_allclose(PANDA_LIMITS.upper, urdf.upper, atol=1e-4)
    np.testing.assert_allclose(PANDA_LIMITS.velocity, urdf.velocity, atol=1e-4)
    np.testing.assert_allclose(PANDA_LIMITS.torque, urdf.effort, atol=1e-9)
    np.testing.assert_allclose(urdf.acceleration, PANDA_LIMITS.acceleration)  # one table for both


def test_a_gentle_profile_passes(model):
    q, t = _profile(1, A=0.05, w=4.0)  # peak 0.4 rad/s, 0.8 rad/s^2, 3.2 rad/s^3
    assert validate_timed_path(q, t, model=model) is None


def test_velocity_violation_is_named_with_its_time_and_value(model):
    A, w = 0.313, 5.0  # joint 7: peak 2 A w = 3.13 > 2.61 rad/s; 7.8 rad/s^2 and 39 rad/s^3 within
    q, t = _profile(6, A, w)
    v = validate_timed_path(q, t, model=model)
    assert v is not None and (v.joint, v.quantity, v.limit) == ("panda_joint7", "velocity", 2.61)
    t_cross = np.arccos(1 - 2.61 / (A * w)) / w  # first time A w (1 - cos w t) = 2.61
    assert v.t == pytest.approx(t_cross, abs=2e-3)
    assert 2.61 < v.value < 2.61 * 1.01
    assert "panda_joint7" in v.describe() and v.as_where()["kind"] == "plan_limits"


def test_acceleration_violation(model):
    A, w = 0.09, 10.0  # joint 2: peak A w^2 = 9 > 7.5 rad/s^2; 1.8 rad/s and 90 rad/s^3 within
    q, t = _profile(1, A, w)
    v = validate_timed_path(q, t, model=model)
    assert v is not None and (v.joint, v.quantity, v.limit) == ("panda_joint2", "acceleration", 7.5)
    assert v.t == pytest.approx(np.arcsin(7.5 / (A * w**2)) / w, abs=3e-3)
    assert 7.5 < v.value < 7.5 * 1.02


def test_jerk_violation_at_an_acceleration_switch():
    """Bang-bang acceleration +-0.45 of joint 4's limit, sampled at the 1 kHz ticks: the
    switch is a jump of 0.9 * 12.5 rad/s^2 in one ms, 11250 rad/s^3 > 6250 (the start's
    jump, half of it, is within). Kinematics only: the torque rate would go first."""
    a, T, dt = 0.45 * 12.5, 0.4, 1e-3
    t = np.arange(0.0, T + dt / 2, dt)
    acc = np.where(t < T / 2, a, -a)
    vel = np.r_[0.0, np.cumsum(acc[:-1]) * dt]
    pos = np.r_[0.0, np.cumsum(vel[:-1]) * dt]
    q = np.repeat(READY_Q[None], len(t), axis=0)
    q[:, 3] += pos
    v = validate_timed_path(q, t, torques=False)
    assert v is not None and (v.joint, v.quantity, v.limit) == ("panda_joint4", "jerk", 6250.0)
    assert v.t == pytest.approx(T / 2, abs=3e-3) and abs(v.value) > 6250.0


def test_position_violation_and_torque_from_the_dynamics(model):
    from scipy.optimize import brentq

    A, w = 0.4, 2.0  # joint 4 rises 2 pi A = 2.5 rad from -2.356, past its -0.0698 rad limit
    q_bad, t_bad = _profile(3, A, w)
    v = validate_timed_path(q_bad, t_bad, model=model)
    assert (
        v is not None
        and (v.joint, v.quantity) == ("panda_joint4", "position")
        and v.limit == -0.0698
    )
    t_cross = brentq(lambda s: READY_Q[3] + A * (w * s - np.sin(w * s)) + 0.0698, 0, np.pi)
    assert v.t == pytest.approx(t_cross, abs=2e-3) and v.value > -0.0698
    q, t = _profile(0, A=0.05, w=4.0)
    # torque: with 1 N m limits the arm's weight breaks them before it moves; the value is
    # Pinocchio's gravity torque at the start, computed here directly
    weak = PandaLimits(
        PANDA_LIMITS.lower,
        PANDA_LIMITS.upper,
        PANDA_LIMITS.velocity,
        PANDA_LIMITS.acceleration,
        PANDA_LIMITS.jerk,
        np.full(7, 1.0),
        PANDA_LIMITS.torque_rate,
    )
    v = validate_timed_path(q, t, limits=weak, model=model)
    g = pin.computeGeneralizedGravity(model, model.createData(), np.r_[q[0], 0.04, 0.04])[:7]
    j = int(np.argmax(np.abs(g) / 1.0))
    assert v is not None and v.quantity == "torque" and v.t < 0
    assert v.joint == f"panda_joint{j + 1}" and v.value == pytest.approx(g[j], rel=1e-9)


def test_torque_rate_from_rest_and_its_cure_by_stretching(model):
    """A two-sample plan: the clamped cubic's acceleration jumps from rest at t = 0, a torque
    step of M(q) a(0) in one tick; stretching time by k divides it by k^2."""
    q = np.vstack([READY_Q, READY_Q + np.array([0.6, 0.3, 0, 0, 0, 0, 0])])
    t = np.array([0.0, 0.8])
    v = validate_timed_path(q, t, model=model)
    assert (
        v is not None
        and v.quantity == "torque_rate"
        and v.t == pytest.approx(1e-3)
        and abs(v.value) > 1000
    )
    assert validate_timed_path(q, 3 * t, model=model) is None


def test_input_errors():
    with pytest.raises(ValueError, match="increase"):
        validate_timed_path(np.zeros((3, 7)), np.array([0.0, 1.0, 1.0]), torques=False)
    with pytest.raises(ValueError, match="NaN"):
        validate_timed_path(np.full((2, 7), np.nan), np.array([0.0, 1.0]), torques=False)
    with pytest.raises(ValueError, match="7 finite"):
        PandaLimits(np.zeros(6), *[np.ones(7)] * 6)


def _uniform_duration(q, fraction):
    """The old uniform scaling's duration: finite-difference v and a (from, to rest) within fraction."""
    h = 1.0 / (len(q) - 1)
    dq = np.diff(q, axis=0)
    d2q = np.diff(np.vstack([np.zeros((1, 7)), dq, np.zeros((1, 7))]), axis=0)
    return max(
        np.max(np.abs(dq) / (fraction * PANDA_LIMITS.velocity)) / h,
        np.sqrt(np.max(np.abs(d2q) / (fraction * PANDA_LIMITS.acceleration))) / h,
    )


@pytest.mark.parametrize("seed", [0, 1])
def test_timing_is_within_every_limit_and_beats_the_uniform_scaling(model, seed):
    rng = np.random.default_rng(seed)
    knots = READY_Q + np.cumsum(rng.normal(0, 0.1, (6, 7)), axis=0)
    knots = np.clip(knots, PANDA_LIMITS.lower + 0.2, PANDA_LIMITS.upper - 0.2)
    s = np.linspace(0, 1, 50)
    from scipy.interpolate import CubicSpline

    q = CubicSpline(np.linspace(0, 1, 6), knots, bc_type="clamped")(s)
    r = time_joint_path(q, model=model)
    assert r.ok and validate_timed_path(q, r.times, model=model) is None
    assert (
        r.times[0] == 0
        and np.all(np.diff(r.times) > 0)
        and r.duration == pytest.approx(r.times[-1])
    )
    # TOPPRA, before the jerk stretches, is no slower than the uniform scaling at the same share
    assert r.toppra_s <= _uniform_duration(q, 0.8) * 1.001
    slow = time_joint_path(q, model=model, min_duration=2 * r.duration)
    assert slow.duration == pytest.approx(2 * r.duration, rel=1e-9) and slow.ok


def test_a_path_longer_than_the_bound_is_refused_without_checking_every_tick(model):
    """One optimised path was stretched to 396,325,872 ticks; checking it asked for 20.7 GiB."""
    from models.franka.timing import MAX_DURATION

    q, t = _profile(1, A=0.05, w=4.0)
    v = validate_timed_path(q, t * (4 * 86400 / t[-1]), model=model)  # four days
    assert (
        v is not None
        and v.quantity == "duration"
        and v.limit == MAX_DURATION
        and v.value == pytest.approx(4 * 86400)
    )
    assert "duration" in v.describe() and validate_timed_path(q, t, model=model) is None


def test_a_stretch_that_cures_nothing_stops_at_the_bound(model, monkeypatch):
    """A violation stretching cannot remove ends the stretches at the bound, not in a huge plan."""
    import models.franka.timing as fl

    q, _ = _profile(1, A=0.3, w=2.0, n=60)
    monkeypatch.setattr(fl, "_worst_stretch", lambda *a: 50.0)  # every stretch by 50
    monkeypatch.setattr(
        fl,
        "validate_timed_path",
        lambda q, times, *a, **k: (
            fl.LimitViolation("path", "duration", times[-1], times[-1], fl.MAX_DURATION)
            if times[-1] > fl.MAX_DURATION
            else fl.LimitViolation("panda_joint1", "torque_rate", 0.001, 2000.0, 1000.0)
        ),
    )
    r = fl.time_joint_path(q, model=model)
    assert r.violation.quantity == "duration" and r.stretches <= 3 and not r.ok


def test_when_toppra_fails_the_path_is_timed_by_the_velocity_limits(model, monkeypatch):
    import models.franka.timing as fl

    def fail(*a, **k):
        raise fl._ToppraFailed("a parameterisation with unordered segment times")

    monkeypatch.setattr(fl, "_toppra_times", fail)
    q, _ = _profile(3, A=0.2, w=2.0, n=80)
    r = fl.time_joint_path(q, model=model)
    assert (
        "failed" in r.info["toppra"]
        and r.ok
        and validate_timed_path(q, r.times, model=model) is None
    )
    seg = np.diff(r.times)
    need = np.max(np.abs(np.diff(q, axis=0)) / (0.8 * PANDA_LIMITS.velocity), axis=1)
    assert np.all(seg >= need - 1e-12)  # no segment faster than 0.8 of a velocity limit


def test_a_toppra_result_beyond_the_bound_falls_back_to_the_velocity_timing(model, monkeypatch):
    """TOPPRA once gave 396,326 s for a path it had timed at 0.77 s a cycle before."""
    import models.franka.timing as fl

    q, _ = _profile(3, A=0.2, w=2.0, n=80)
    good = fl._toppra_times(q, PANDA_LIMITS, 0.8, 0.04)
    assert good[-1] < fl.MAX_DURATION
    from pydrake.multibody.optimization import Toppra

    real = Toppra.SolvePathParameterization

    class Slowed:
        """TOPPRA's trajectory, played 1e6 times slower."""

        def __init__(self, st):
            self.st = st

        def get_segment_times(self):
            return [1e6 * t for t in self.st.get_segment_times()]

        def value(self, t):
            return self.st.value(t / 1e6)

    monkeypatch.setattr(Toppra, "SolvePathParameterization", lambda self: Slowed(real(self)))
    with pytest.raises(fl._ToppraFailed, match="beyond"):
        fl._toppra_times(q, PANDA_LIMITS, 0.8, 0.04)
    r = fl.time_joint_path(q, model=model)
    assert "beyond" in r.info["toppra"] and r.ok and r.duration < fl.MAX_DURATION


def test_toppras_dense_samples_are_its_values_at_each_instant(monkeypatch):
    """``_toppra_times`` reads the parameterisation at every instant in one call: the same bits as one call per instant."""
    from pydrake.trajectories import PiecewisePolynomial

    import models.franka.timing as timing

    seen = []
    original = PiecewisePolynomial.vector_values

    def recording(self, t):
        out = original(self, t)
        seen.append((self, np.array(t), out))
        return out

    monkeypatch.setattr(PiecewisePolynomial, "vector_values", recording)
    q = np.linspace(READY_Q, READY_Q + np.array([0.4, -0.3, 0.2, -0.4, 0.3, 0.5, -0.2]), 20)
    timing._toppra_times(q, PANDA_LIMITS, 0.8, 0.04)
    (st, t_dense, values), *_ = seen
    assert_array_equal(values[0], [st.value(t)[0, 0] for t in t_dense])
