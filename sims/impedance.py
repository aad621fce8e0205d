"""The Franka's Cartesian impedance controller (Drake), its reference and the finger controller.

The law (Drake's spatial vectors, rows [angular; linear], world-aligned at the tool point):

    e       = clip([log(R_WTd R_WT^T); p_WTd - p_WT], +-[rot_clip; trans_clip])   (6,)
    F       = K e + D (V_d - V),       V = J q_dot  (V_d = 0 without velocity feed-forward)
    tau     = J^T F + N (k_ns (q_ns - q) - d_ns q_dot) + C(q, q_dot) q_dot + g(q) + J_v^T m_load g_up
              + M(q) q_dd_plan                 (the planned path's inertial feed-forward, optional)
    N       = I - J^T pinv(J^T)        (the null space of the task, as franka_ros)

then the torque rate is limited to ``max_torque_rate`` (the Franka's 1000 N m/s, i.e. 1 N m
per 1 kHz tick, as franka_ros' ``saturateTorqueRate``) and the torque to the joints'
effort limits (87 / 12 N m). ``K``, ``D`` are diagonal. The controller keeps a
:class:`TorqueLog` of what the law demanded against those limits (peak ratio per joint,
clipped ticks, the first excess), so that the executor can tell a clipped run from a
faithful one (:mod:`sims.drake_executor` fails a run whose law exceeded the limits). The real robot adds gravity
itself; the simulation must, hence ``g(q)`` (and the held cube's weight, the Franka's
"load" setting, while the cube is held).

Defaults in the style of the human-friendly controllers of Franzese et al. (TU Delft,
``franka_human_friendly_controllers``): 400 N/m translational and 30 N m/rad rotational
stiffness, critical damping ``D = 2 sqrt(K)``, pose error clipped to 0.05 m and 0.15 rad
per axis; nullspace stiffness 10 N m/rad (our choice) towards the planned joint posture.
franka_ros' ``cartesian_impedance_example_controller`` uses the same structure with 200 N/m
and 10 N m/rad.

Public API: :class:`ImpedanceConfig`, :func:`impedance_torque` (the law, pure),
:func:`rotation_error`, :func:`solve_small`, :class:`CartesianImpedanceController`,
:class:`TorqueLog`, :func:`finger_controller`, :class:`PathReference`, :data:`REF_SIZE` and
the slices of the reference vector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, ModelInstanceIndex
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial
from scipy.linalg.lapack import dgesv

__all__ = [
    "ImpedanceConfig",
    "impedance_torque",
    "rotation_error",
    "solve_small",
    "CartesianImpedanceController",
    "TorqueLog",
    "finger_controller",
    "PathReference",
    "REF_SIZE",
    "REF_P",
    "REF_R",
    "REF_W",
    "REF_V",
    "REF_QNS",
    "REF_FINGER",
    "REF_HOLD",
    "REF_QDD",
]

# layout of the reference vector (one input port, to keep the per-tick Python cost low)
REF_P = slice(0, 3)  # p_WTd (m)
REF_R = slice(3, 12)  # R_WTd row-major
REF_W = slice(12, 15)  # w_WTd (rad/s)
REF_V = slice(15, 18)  # v_WTd (m/s)
REF_QNS = slice(18, 25)  # nullspace posture (rad)
REF_FINGER = 25  # finger target (m, each finger)
REF_HOLD = 26  # 1 while the cube is held (load compensation), else 0
REF_QDD = slice(27, 34)  # planned joint accelerations (rad/s^2), for the optional feed-forward
REF_SIZE = 34
GRAVITY = 9.81


@dataclass(frozen=True)
class ImpedanceConfig:
    """Gains and limits of the Cartesian impedance controller.

    Parameters
    ----------
    translational_stiffness, rotational_stiffness
        Diagonal of K (N/m, N m/rad): Franzese's human-friendly defaults 400 and 30.
    translational_damping, rotational_damping
        Diagonal of D (N s/m, N m s/rad); ``None`` gives critical damping ``2 sqrt(K)``.
    nullspace_stiffness
        Joint stiffness towards the nullspace posture (N m/rad); damping ``2 sqrt(k_ns)``.
    translational_clip, rotational_clip
        Per-axis clipping of the pose error (m, rad): 0.05 and 0.15 as Franzese.
    max_torque_rate
        Largest torque change (N m/s): the Franka's 1000.
    torque_limits
        Joint effort limits (N m), shape (7,); ``None`` takes the plant's actuator limits.
    velocity_feedforward
        Damp the velocity error ``V_d - V`` instead of ``-V`` (tracks a moving reference
        without the lag ``D v / K``).
    load_mass
        Mass (kg) compensated at the tool point while the cube is held (``None``: the
        scene's cube mass, set by :func:`sims.arm_executor.arm_diagram`).
    acceleration_feedforward
        Add ``M(q) q_dd_plan``, the planned path's inertial torque. Without it the
        reflected inertia lags the reference by ``Lambda a / K``: up to 46 mm on a 5 s
        demonstration at 400 N/m (0.7 mm with it), so the run would be a different path
        from the one the FCL check verified. ``velocity_feedforward=False,
        acceleration_feedforward=False`` is the plain law.
    """

    translational_stiffness: float = 400.0
    rotational_stiffness: float = 30.0
    translational_damping: float | None = None
    rotational_damping: float | None = None
    nullspace_stiffness: float = 10.0
    translational_clip: float = 0.05
    rotational_clip: float = 0.15
    max_torque_rate: float = 1000.0
    torque_limits: tuple[float, ...] | None = None
    velocity_feedforward: bool = True
    load_mass: float | None = None
    acceleration_feedforward: bool = True

    def __post_init__(self) -> None:
        for name in (
            "translational_stiffness",
            "rotational_stiffness",
            "translational_clip",
            "rotational_clip",
            "max_torque_rate",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"ImpedanceConfig.{name} must be positive")
        if self.nullspace_stiffness < 0:
            raise ValueError("ImpedanceConfig.nullspace_stiffness must be non-negative")
        for name in ("translational_damping", "rotational_damping", "load_mass"):
            v = getattr(self, name)
            if v is not None and v < 0:
                raise ValueError(f"ImpedanceConfig.{name} must be non-negative")
        if self.torque_limits is not None and len(self.torque_limits) != 7:
            raise ValueError("ImpedanceConfig.torque_limits needs 7 values")

    @property
    def stiffness(self) -> NDArray[np.float64]:
        """Diagonal of K, (6,), [rotational; translational]."""
        return np.r_[
            np.full(3, self.rotational_stiffness), np.full(3, self.translational_stiffness)
        ]

    @property
    def damping(self) -> NDArray[np.float64]:
        """Diagonal of D, (6,), [rotational; translational]."""
        dr = (
            self.rotational_damping
            if self.rotational_damping is not None
            else 2 * np.sqrt(self.rotational_stiffness)
        )
        dt = (
            self.translational_damping
            if self.translational_damping is not None
            else 2 * np.sqrt(self.translational_stiffness)
        )
        return np.r_[np.full(3, dr), np.full(3, dt)]

    @property
    def clip(self) -> NDArray[np.float64]:
        """Per-axis bound of the pose error, (6,), [rotational (rad); translational (m)]."""
        return np.r_[np.full(3, self.rotational_clip), np.full(3, self.translational_clip)]


def rotation_error(R_desired: NDArray[np.float64], R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vector (3,) of ``R_desired R^T`` (rad, world axes).

    It is the rotation that takes ``R`` onto ``R_desired`` (the logarithm of SO(3),
    accurate near 0 and near pi).
    """
    E = R_desired @ R.T
    # the entries as Python floats: the same IEEE operations as on numpy's scalars, at a
    # third of the cost (this runs at every 1 kHz controller tick)
    (e00, e01, e02), (e10, e11, e12), (e20, e21, e22) = E.tolist()
    c = min(1.0, max(-1.0, 0.5 * (e00 + e11 + e22 - 1.0)))
    s = np.array([e21 - e12, e02 - e20, e10 - e01])  # 2 sin(a) axis
    angle = math.acos(c)
    if angle < 1e-6:
        return 0.5 * s
    if angle < np.pi - 1e-4:
        return (angle / (2.0 * math.sin(angle))) * s
    # near pi: the axis from the symmetric part, its sign from the skew part
    d = np.sqrt(np.maximum((np.diag(E) + 1.0) / 2.0, 0.0))
    i = int(np.argmax(d))
    axis = (E[:, i] + E[i, :]) / (4.0 * d[i])
    axis[i] = d[i]
    if float(axis @ s) < 0:
        axis = -axis
    return angle * axis / np.linalg.norm(axis)


def solve_small(A: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``A^-1 b`` for a small square ``A`` (n, n) and ``b`` (n,): ``np.linalg.solve``'s result.

    Both call LAPACK's ``gesv``; this calls it directly, without ``np.linalg.solve``'s
    per-call checks and error-state context (about 12 of its 15 us at the controller's
    6x6 system, which is solved at every 1 kHz tick); the same bits. A singular ``A``
    raises ``np.linalg.LinAlgError``, as ``np.linalg.solve`` does.
    """
    _, _, x, info = dgesv(A, b)
    if info != 0:
        raise np.linalg.LinAlgError("Singular matrix")  # np.linalg.solve's error
    return x


def impedance_torque(
    J: NDArray[np.float64],
    p: NDArray[np.float64],
    R: NDArray[np.float64],
    v: NDArray[np.float64],
    q: NDArray[np.float64],
    reference: NDArray[np.float64],
    bias: NDArray[np.float64],
    gravity: NDArray[np.float64],
    config: ImpedanceConfig,
    load_mass: float = 0.0,
    gains: tuple[NDArray, NDArray, NDArray] | None = None,
    mass_matrix: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """The unsaturated torque (7,) of the law in the module docstring.

    Parameters
    ----------
    J
        Spatial Jacobian of the tool, (6, 7), rows [angular; linear] (Drake's order).
    p, R
        Tool position (3,) and rotation (3, 3) in the world.
    v, q
        Arm joint velocities and positions (7,).
    reference
        The reference vector (:data:`REF_SIZE`,).
    bias, gravity
        ``C(q, v) v`` and ``g(q)`` (7,): the torques that compensate them are ``+bias``
        and ``+gravity``.
    gains
        ``(K, D, clip)`` diagonals (6,) precomputed from ``config`` (speed only).
    mass_matrix
        ``M(q)`` (7, 7), needed only with ``config.acceleration_feedforward``.
    """
    K, D, lim = gains if gains is not None else (config.stiffness, config.damping, config.clip)
    e = np.empty(6)
    e[:3] = rotation_error(reference[REF_R].reshape(3, 3), R)
    e[3:] = reference[REF_P] - p
    e = np.minimum(np.maximum(e, -lim), lim)  # np.clip's dispatch costs more than the maths here
    V = J @ v
    if config.velocity_feedforward:
        F = K * e + D * (reference[12:18] - V)  # REF_W then REF_V: [w_d; v_d]
    else:
        F = K * e - D * V
    tau = J.T @ F
    k_ns = config.nullspace_stiffness
    if k_ns > 0:
        # N = I - J^T pinv(J^T), pinv(J^T) = (J J^T)^-1 J for a full-rank J (6, 7)
        tau_0 = k_ns * (reference[REF_QNS] - q) - 2.0 * np.sqrt(k_ns) * v
        tau += tau_0 - J.T @ solve_small(J @ J.T, J @ tau_0)
    tau += bias + gravity
    if load_mass > 0 and reference[REF_HOLD] > 0.5:
        tau += J[5] * (load_mass * GRAVITY)  # J_v^T [0, 0, m g]
    if config.acceleration_feedforward:
        if mass_matrix is None:
            raise ValueError("the acceleration feed-forward needs the mass matrix M(q)")
        tau += mass_matrix @ reference[REF_QDD]
    return tau


class TorqueLog:
    """What the impedance law demanded against the joints' torque limits, tick by tick.

    ``peak_ratio`` (7,) is the largest ``|tau_law| / limit`` per joint; ``clipped_ticks``
    the ticks at which some joint's demand exceeded its limit (and was clipped);
    ``first_excess`` the first such tick (``t`` s, ``joint`` index, ``demanded`` and
    ``limit`` N m), else ``None``. :meth:`reset` before each simulation.
    """

    def __init__(self, limits: NDArray[np.float64]) -> None:
        self.limits = np.asarray(limits, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Forget every tick logged so far: no peak, no clipped tick, no first excess."""
        self.peak_ratio = np.zeros(len(self.limits))
        self.clipped_ticks = 0
        self.first_excess: dict[str, float | int] | None = None

    def record(self, t: float, tau: NDArray[np.float64]) -> None:
        """Log the unsaturated torque ``tau`` (7,) of the tick at ``t`` s."""
        ratio = np.abs(tau) / self.limits
        np.maximum(self.peak_ratio, ratio, out=self.peak_ratio)
        if ratio.max() <= 1.0:  # the common tick: nothing clipped (a NaN fails the test)
            return
        j = int(np.argmax(ratio))
        if ratio[j] > 1.0 or not np.isfinite(ratio[j]):
            self.clipped_ticks += 1
            if self.first_excess is None:
                self.first_excess = {
                    "t": float(t),
                    "joint": j,
                    "demanded": float(tau[j]),
                    "limit": float(self.limits[j]),
                }

    def summary(self, period: float) -> dict[str, object]:
        """JSON-ready: peak ratio per joint, the largest, clipped ticks and seconds, first excess."""
        return {
            "peak_ratio": self.peak_ratio.round(4).tolist(),
            "max_ratio": float(self.peak_ratio.max()),
            "clipped_ticks": self.clipped_ticks,
            "clipped_s": self.clipped_ticks * period,
            "first_excess": self.first_excess,
        }


class CartesianImpedanceController(LeafSystem):
    """Drake system of the impedance law: robot state and reference in, arm torque out.

    Inputs ``robot_state`` (18: q then v of the 9 robot joints) and ``reference``
    (:data:`REF_SIZE`), output ``arm_torque`` (7), updated every ``period`` s.

    The torque is a discrete state (one tick of delay, as on the real robot) so that its
    rate can be limited; it is initialised at the first state to the unsaturated law.
    ``log`` (:class:`TorqueLog`) records every tick's unsaturated torque against the limits.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        robot: ModelInstanceIndex,
        config: ImpedanceConfig | None = None,
        period: float = 1e-3,
        tool_frame: str = "panda_hand_tcp",
    ) -> None:
        super().__init__()
        self.config = config or ImpedanceConfig()
        self.period = period
        self._plant = plant
        self._robot = robot
        self._ctx = plant.CreateDefaultContext()
        self._tool = plant.GetFrameByName(tool_frame, robot)
        self._world = plant.world_frame()
        joints = [plant.GetJointByName(f"panda_joint{i}", robot) for i in range(1, 8)]
        self._iv = np.array([j.velocity_start() for j in joints])
        if self.config.torque_limits is not None:
            self.torque_limits = np.asarray(self.config.torque_limits, dtype=float)
        else:
            self.torque_limits = np.array(
                [plant.get_joint_actuator(_actuator_of(plant, j)).effort_limit() for j in joints]
            )
        self.log = TorqueLog(self.torque_limits)
        self.load_mass = float(self.config.load_mass or 0.0)
        self._gains = (self.config.stiffness, self.config.damping, self.config.clip)
        self._nq = plant.num_positions(robot)
        self._state_port = self.DeclareVectorInputPort("robot_state", 2 * self._nq)
        self._ref_port = self.DeclareVectorInputPort("reference", REF_SIZE)
        self._ix = np.ix_(self._iv, self._iv)
        self._origin = np.zeros(3)  # the tool point in the tool frame, for the Jacobian
        self._neg_limits = -self.torque_limits
        self._state = self.DeclareDiscreteState(7)
        self.DeclareStateOutputPort("arm_torque", self._state)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialise)
        self.n_updates = 0

    # -- the law with this plant's kinematics and dynamics
    def compute(
        self, x: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Unsaturated torque (7,) at robot state ``x`` (18,) for ``reference``.

        It also leaves, for a caller that sends torques without gravity to a robot that
        adds its own (:mod:`sims.hil_executor`), the arm's gravity torque at ``x`` in
        ``last_gravity`` (7,) N m and the tool's position in ``last_tool_position`` (3,) m.
        """
        plant, ctx = self._plant, self._ctx
        nq = self._nq
        plant.SetPositionsAndVelocities(ctx, self._robot, x)
        X = self._tool.CalcPoseInWorld(ctx)
        J = plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, self._tool, self._origin, self._world, self._world
        )[:, self._iv]
        bias = plant.CalcBiasTerm(ctx)[self._iv]
        gravity = -plant.CalcGravityGeneralizedForces(ctx)[self._iv]
        p = X.translation()
        self.last_gravity, self.last_tool_position = gravity, p
        q, v = x[:7], x[nq : nq + 7]
        M = plant.CalcMassMatrix(ctx)[self._ix] if self.config.acceleration_feedforward else None
        return impedance_torque(
            J,
            p,
            X.rotation().matrix(),
            v,
            q,
            reference,
            bias,
            gravity,
            self.config,
            self.load_mass,
            self._gains,
            M,
        )

    def saturate(
        self, tau: NDArray[np.float64], tau_prev: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Torque-rate then torque limits."""
        step = self.config.max_torque_rate * self.period
        tau = tau_prev + np.minimum(np.maximum(tau - tau_prev, -step), step)
        return np.minimum(np.maximum(tau, self._neg_limits), self.torque_limits)

    def _initialise(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = self.get_input_port(0).Eval(context)
        ref = self.get_input_port(1).Eval(context)
        tau = self.compute(x, ref)
        self.log.record(context.get_time(), tau)
        discrete_state.set_value(np.clip(tau, -self.torque_limits, self.torque_limits))

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = self._state_port.Eval(context)
        ref = self._ref_port.Eval(context)
        tau_prev = context.get_discrete_state_vector().get_value()
        tau = self.compute(x, ref)
        self.log.record(context.get_time(), tau)
        discrete_state.set_value(self.saturate(tau, tau_prev))
        self.n_updates += 1


def _actuator_of(plant: MultibodyPlant, joint) -> object:  # noqa: ANN001
    from pydrake.multibody.tree import JointActuatorIndex

    for i in range(plant.num_actuators()):
        a = plant.get_joint_actuator(JointActuatorIndex(i))
        if a.joint().index() == joint.index():
            return a.index()
    raise ValueError(f"joint {joint.name()} has no actuator")


def finger_controller(max_force: float = 20.0, kp: float = 2000.0, kd: float = 40.0):  # noqa: ANN201
    """PD on the two finger joints towards the reference's finger target, force-limited.

    ``f = clip(kp (target - q_f) - kd v_f, +-max_force)`` (N), built from Drake's C++
    primitives (no Python per step).

    Returns a ``Diagram`` with inputs ``robot_state`` (18) and ``reference``
    (:data:`REF_SIZE`) and output ``finger_force`` (2).
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder, MatrixGain, Saturation

    b = DiagramBuilder()
    G_x = np.zeros((2, 18))
    G_x[0, 7], G_x[1, 8], G_x[0, 16], G_x[1, 17] = -kp, -kp, -kd, -kd
    G_r = np.zeros((2, REF_SIZE))
    G_r[:, REF_FINGER] = kp
    gx, gr = b.AddSystem(MatrixGain(G_x)), b.AddSystem(MatrixGain(G_r))
    add = b.AddSystem(Adder(2, 2))
    sat = b.AddSystem(Saturation(np.full(2, -max_force), np.full(2, max_force)))
    b.Connect(gx.get_output_port(0), add.get_input_port(0))
    b.Connect(gr.get_output_port(0), add.get_input_port(1))
    b.Connect(add.get_output_port(0), sat.get_input_port(0))
    b.ExportInput(gx.get_input_port(0), "robot_state")
    b.ExportInput(gr.get_input_port(0), "reference")
    b.ExportOutput(sat.get_output_port(0), "finger_force")
    diagram = b.Build()
    diagram.set_name("finger_controller")
    return diagram


class PathReference(TrajectorySource):
    """The reference of the controllers from a planned, timed joint path.

    :meth:`set_path` samples, at every control tick, a clamped cubic spline of the joint
    path (zero velocity at both ends, :func:`models.franka.timing.reference_spline`), and from it the tool pose (forward kinematics of
    the same robot, :class:`models.franka.fk.JointChain`) and velocity (finite
    differences); after the last time the final sample is held. The finger target and the
    "held" flag follow a schedule (:meth:`set_path` arguments). Output ``reference``
    (:data:`REF_SIZE`) is the table's nearest tick, a Drake ``TrajectorySource`` (C++) of
    a zero-order hold whose breaks sit half a tick early.
    """

    def __init__(self, period: float = 1e-3) -> None:
        self.period = period
        self._table = np.zeros((2, REF_SIZE))
        super().__init__(self._hold(self._table))

    def _hold(self, table: NDArray[np.float64]) -> PiecewisePolynomial:
        breaks = (np.arange(len(table)) - 0.5) * self.period
        return PiecewisePolynomial.ZeroOrderHold(breaks, table.T)

    def set_path(
        self,
        times: NDArray[np.float64],
        q_path: NDArray[np.float64],
        finger_hold: float,
        finger_open: float,
        release_time: float,
        end_time: float,
        chain=None,
    ) -> NDArray[np.float64]:  # noqa: ANN001
        """Tabulate the reference from ``q_path`` (n, 7) at ``times`` (n,) s.

        Until ``release_time`` the fingers aim at ``finger_hold`` and the cube counts as
        held; after it they aim at ``finger_open``. The table runs to ``end_time``.
        Returns the table (n_ticks, :data:`REF_SIZE`).
        """
        from scipy.spatial.transform import Rotation

        from models.franka.timing import reference_spline

        if chain is None:
            from models.franka.fk import JointChain
            from models.franka.robot import load_panda

            chain = JointChain(load_panda()[0])
        times = np.asarray(times, dtype=float) - float(times[0])
        Q = np.asarray(q_path, dtype=float)[:, :7]
        n_ticks = int(np.ceil(end_time / self.period)) + 2
        t = np.arange(n_ticks) * self.period
        if len(Q) > 1:
            spline = reference_spline(times, Q)
            Qt = spline(np.minimum(t, times[-1]))
            Qdd = np.where((t <= times[-1])[:, None], spline(np.minimum(t, times[-1]), 2), 0.0)
        else:
            Qt = np.repeat(Q, n_ticks, axis=0)
            Qdd = np.zeros_like(Qt)
        Qfull = np.hstack([Qt, np.full((n_ticks, chain.nq - 7), finger_hold)])
        X = chain.frame_poses(Qfull, ["tool"])[:, 0]
        table = np.zeros((n_ticks, REF_SIZE))
        table[:, REF_P] = X[:, :3, 3]
        table[:, REF_R] = X[:, :3, :3].reshape(n_ticks, 9)
        v = np.zeros((n_ticks, 3))
        w = np.zeros((n_ticks, 3))
        v[:-1] = np.diff(X[:, :3, 3], axis=0) / self.period
        r = Rotation.from_matrix(X[:, :3, :3])
        w[:-1] = (r[1:] * r[:-1].inv()).as_rotvec() / self.period
        table[:, REF_V] = v
        table[:, REF_W] = w
        table[:, REF_QNS] = Qt
        held = t < release_time
        table[:, REF_FINGER] = np.where(held, finger_hold, finger_open)
        table[:, REF_HOLD] = held.astype(float)
        table[:, REF_QDD] = Qdd
        self._table = table
        self.UpdateTrajectory(self._hold(table))
        return table

    @property
    def table(self) -> NDArray[np.float64]:
        """The reference vector at every controller tick, (n_ticks, REF_SIZE), as last set."""
        return self._table
