"""Numeric forward kinematics of the Panda: Pinocchio FK and Jacobians, and a numpy copy.

The numpy copy, :class:`JointChain`, composes the same FK vectorised over configurations.

Notation as in :mod:`models.franka.robot`: ``X_WT`` (4, 4) the pose of the tool frame in the
world, ``p_WT`` (3,) its position in metres, ``R_WT`` (3, 3) its rotation; joint angles in
radians, finger joints in metres. Jacobians ``J_WT`` are (6, nv) with rows [linear;
angular], expressed in world-aligned axes at the frame origin (Pinocchio's
``LOCAL_WORLD_ALIGNED``; Drake orders the rows the other way).

:class:`JointChain` composes, joint by joint, the parent's pose, the joint placement
(``model.jointPlacements``) and the joint motion about or along its axis (read from the
model by moving each joint alone, :func:`joint_specs`), exactly as Pinocchio does; the
collision checker's broad phase uses it on thousands of configurations at once, and
:mod:`models.franka.symbolic_fk` builds the same composition in CasADi.

Public API: :func:`forward_kinematics`, :func:`tool_position`, :func:`frame_jacobian`,
:class:`JointChain`, and the pieces the other kinematics modules share: :class:`JointSpec`,
:func:`joint_specs`, :func:`frame_id`, :func:`skew`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from models.franka.robot import TOOL_FRAME, ConfigurationError, full_configuration

__all__ = [
    "forward_kinematics",
    "tool_position",
    "frame_jacobian",
    "JointSpec",
    "JointChain",
    "joint_specs",
    "frame_id",
    "skew",
]


def frame_id(model: pin.Model, frame: str) -> int:
    """Index of ``frame`` in ``model.frames``; ``ValueError`` if the model has none."""
    fid = model.getFrameId(frame)
    if fid >= model.nframes:
        raise ValueError(f"the model has no frame {frame!r}")
    return fid


def forward_kinematics(
    model: pin.Model,
    q: NDArray[np.float64],
    frame: str = TOOL_FRAME,
    data: pin.Data | None = None,
) -> NDArray[np.float64]:
    """Pose ``X_WF`` (4, 4) of ``frame`` at configuration ``q`` ((7,) or (9,), rad/m)."""
    data = data or model.createData()
    qf = full_configuration(model, q)
    fid = frame_id(model, frame)
    pin.forwardKinematics(model, data, qf)
    return pin.updateFramePlacement(model, data, fid).homogeneous.copy()


def tool_position(
    model: pin.Model, q: NDArray[np.float64], data: pin.Data | None = None
) -> NDArray[np.float64]:
    """Position ``p_WT`` (3,) of the tool frame, in metres."""
    return forward_kinematics(model, q, TOOL_FRAME, data)[:3, 3]


def frame_jacobian(
    model: pin.Model,
    q: NDArray[np.float64],
    frame: str = TOOL_FRAME,
    data: pin.Data | None = None,
) -> NDArray[np.float64]:
    """Jacobian ``J_WF`` (6, nv), rows [linear; angular], world-aligned at the frame origin."""
    data = data or model.createData()
    qf = full_configuration(model, q)
    return pin.computeFrameJacobian(
        model, data, qf, frame_id(model, frame), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    ).copy()


@dataclass(frozen=True)
class JointSpec:
    """One 1-DoF joint, as :class:`JointChain` composes it.

    ``kind`` is ``"revolute"`` or ``"prismatic"``, ``axis`` (3,) the unit axis in the joint
    frame, ``placement`` (4, 4) the joint frame in the parent joint frame, ``parent`` the
    parent joint's index and ``idx_q`` the joint's index in the configuration vector.
    """

    name: str
    parent: int
    placement: NDArray[np.float64]
    kind: str
    axis: NDArray[np.float64]
    idx_q: int


def joint_specs(model: pin.Model) -> list[JointSpec]:
    """Each 1-DoF joint of ``model`` in order (index 0 is joint 1), as a :class:`JointSpec`.

    Its kind and axis are read by moving it alone (Pinocchio's own joint models); its
    placement is the one in the parent joint frame.

    Raises
    ------
    NotImplementedError
        For a joint with more than one degree of freedom.
    """
    specs = []
    data = model.createData()
    theta = 0.5
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq != 1 or jm.nv != 1:
            raise NotImplementedError(
                f"joint {model.names[j]} has nq={jm.nq}: only 1-DoF joints are supported"
            )
        q = pin.neutral(model)
        q[jm.idx_q] = theta
        pin.forwardKinematics(model, data, q)
        M = model.jointPlacements[j]
        motion = M.inverse() * data.liMi[j]
        rot_angle = np.linalg.norm(pin.log3(motion.rotation))
        if rot_angle > 1e-12:
            kind, axis = "revolute", pin.log3(motion.rotation) / theta
        else:
            kind, axis = "prismatic", motion.translation / theta
        axis = axis / np.linalg.norm(axis)
        # snap axis-aligned axes so that the symbolic FK is exact
        axis = np.where(np.abs(axis) < 1e-12, 0.0, axis)
        axis = np.where(np.abs(np.abs(axis) - 1.0) < 1e-12, np.sign(axis), axis)
        specs.append(
            JointSpec(
                model.names[j],
                int(model.parents[j]),
                M.homogeneous.copy(),
                kind,
                axis,
                int(jm.idx_q),
            )
        )
    return specs


def skew(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """The cross-product matrix (3, 3) of ``a`` (3,): ``skew(a) @ b == cross(a, b)``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class JointChain:
    """Pinocchio's forward kinematics in numpy, vectorised over configurations.

    ``joint_poses(Q)`` for ``Q`` of shape (n, nq) returns ``X_WJ`` (n, njoints, 4, 4) with
    index 0 the world; ``frame_poses(Q, frames)`` returns (n, len(frames), 4, 4).
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.specs = joint_specs(model)
        self.nq = model.nq
        self._K = [skew(s.axis) for s in self.specs]
        self._K2 = [k @ k for k in self._K]

    def joint_poses(self, Q: NDArray[np.float64]) -> NDArray[np.float64]:
        """The pose of every joint frame in the world for each configuration.

        Parameters
        ----------
        Q : ndarray, shape (n, nq) or (nq,)
            Configurations (rad; finger joints in m).

        Returns
        -------
        ndarray, shape (n, njoints, 4, 4)
            ``X_WJ``, index 0 the world (the identity), index j the model's joint j.

        Raises
        ------
        ConfigurationError
            If a configuration does not have ``nq`` entries.
        """
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        if Q.shape[1] != self.nq:
            raise ConfigurationError(
                f"JointChain needs configurations of length {self.nq}, got {Q.shape}"
            )
        n = len(Q)
        X = np.empty((n, len(self.specs) + 1, 4, 4))
        X[:, 0] = np.eye(4)
        for j, s in enumerate(self.specs, start=1):
            qj = Q[:, s.idx_q]
            motion = np.zeros((n, 4, 4))
            motion[:, 3, 3] = 1.0
            if s.kind == "revolute":
                sn, cs = np.sin(qj), np.cos(qj)
                motion[:, :3, :3] = (
                    np.eye(3)
                    + sn[:, None, None] * self._K[j - 1]
                    + (1.0 - cs)[:, None, None] * self._K2[j - 1]
                )
            else:
                motion[:, :3, :3] = np.eye(3)
                motion[:, :3, 3] = qj[:, None] * s.axis
            X[:, j] = X[:, s.parent] @ (s.placement @ motion)
        return X

    def frame_poses(
        self, Q: NDArray[np.float64], frames: list[str] | tuple[str, ...]
    ) -> NDArray[np.float64]:
        """The pose in the world of each named model frame for each configuration.

        Parameters
        ----------
        Q : ndarray, shape (n, nq) or (nq,)
            Configurations (rad; finger joints in m).
        frames : sequence of str
            Names of Pinocchio frames of the model.

        Returns
        -------
        ndarray, shape (n, len(frames), 4, 4)
            ``X_WF`` of each frame, in the order given.
        """
        X = self.joint_poses(Q)
        out = np.empty((len(X), len(frames), 4, 4))
        for i, name in enumerate(frames):
            f = self.model.frames[frame_id(self.model, name)]
            out[:, i] = X[:, f.parentJoint] @ f.placement.homogeneous
        return out
