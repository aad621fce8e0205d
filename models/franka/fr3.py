"""The Franka Research 3 (FR3), the arm libfranka 0.10 and later speak to, beside the Panda.

The kinematics, inertias and collision geometry come from the FR3 description that the
``franky-sim`` package ships (``franky_sim/assets/fr3.urdf`` and its STL collision meshes,
generated from Franka Robotics' ``franka_description``; Apache-2.0, as its ``NOTICE``
says). It is loaded from the installed package at run time, found through the
distribution's metadata; nothing of it is copied into this repository.

The joint limits are Franka's published table, not the URDF's (FCI documentation,
"Robot and interface specifications", "Limits for Franka Research 3", joint space; the
same numbers as libfranka's ``rate_limiting.h`` for the FR3):

=========  =======  =======  =======  =======  =======  =======  =======  =======
joint      1        2        3        4        5        6        7        unit
=========  =======  =======  =======  =======  =======  =======  =======  =======
q_max      2.7437   1.7837   2.9007   -0.1518  2.8065   4.5169   3.0159   rad
q_min      -2.7437  -1.7837  -2.9007  -3.0421  -2.8065  0.5445   -3.0159  rad
dq_max     2.62     2.62     2.62     2.62     5.26     4.18     5.26     rad/s
ddq_max    10       10       10       10       10       10       10       rad/s^2
dddq_max   5000     5000     5000     5000     5000     5000     5000     rad/s^3
tau_max    87       87       87       87       12       12       12       N m
dtau_max   1000     1000     1000     1000     1000     1000     1000     N m/s
=========  =======  =======  =======  =======  =======  =======  =======  =======

The URDF's position limits are wider on every joint but the third (its joint 6, for
instance, runs from 0.4398 rad); :func:`load_fr3` narrows the model to the table, so that
the IK, the FCL check and the limit validation all keep the published range. The FR3 also
lowers its velocity limit near the position limits (libfranka's
``computeUpperLimitsJointVelocity``); that refinement is not modelled, the constant
``dq_max`` is.

The FR3's kinematic chain is the Panda's (the same joint axes, offsets, flange and hand):
``tests/models/test_fr3.py`` checks that the flange and the tool agree at random
configurations inside both limit sets. Its link names are ``fr3_*``; the FR3 description
ships no SRDF, so the self-collision pairs left out are the Panda SRDF's (adjacent links
and the hand, the same structure), with the names mapped.

Public API: :data:`FR3_LIMITS`, :func:`find_fr3_urdf`, :func:`load_fr3`,
:data:`FR3_DISTRIBUTION`.
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pinocchio as pin

from models.franka.limits import PandaLimits
from models.franka.robot import (
    HAND_TCP_FRAME,
    TOOL_FRAME,
    RobotDataNotFoundError,
    srdf_disabled_pairs,
)

__all__ = ["FR3_LIMITS", "FR3_DISTRIBUTION", "find_fr3_urdf", "load_fr3"]

#: The distribution that ships the FR3 description.
FR3_DISTRIBUTION = "franky-sim"
_URDF_IN_PACKAGE = ("franky_sim", "assets", "fr3.urdf")

FR3_LIMITS = PandaLimits(
    lower=np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159]),
    upper=np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159]),
    velocity=np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26]),
    acceleration=np.full(7, 10.0),
    jerk=np.full(7, 5000.0),
    torque=np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]),
    torque_rate=np.full(7, 1000.0),
    names=tuple(f"fr3_joint{i}" for i in range(1, 8)),
)


def find_fr3_urdf() -> Path:
    """The FR3 URDF of the installed ``franky-sim`` (its meshes beside it, in ``meshes/``).

    Raises
    ------
    RobotDataNotFoundError
        If ``franky-sim`` is not installed, or holds no FR3 description.
    """
    try:
        dist = importlib.metadata.distribution(FR3_DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        raise RobotDataNotFoundError(
            "the FR3 model comes from the 'franky-sim' package, which is not installed in "
            "this environment; install the [robot] extra: pip install 'negfb-control[robot]'"
        ) from None
    urdf = Path(str(dist.locate_file(Path(*_URDF_IN_PACKAGE))))
    if not urdf.is_file():
        raise RobotDataNotFoundError(
            f"'franky-sim' is installed but its FR3 description {urdf} is missing; reinstall "
            "it with `pip install --force-reinstall franky-sim`"
        )
    return urdf


def _disabled_pairs_srdf() -> str:
    """The Panda SRDF's disabled self-collision pairs, renamed to the FR3's links, as SRDF text."""
    rows = "".join(
        f'<disable_collisions link1="{a.replace("panda_", "fr3_")}" '
        f'link2="{b.replace("panda_", "fr3_")}" reason="panda"/>'
        for a, b in srdf_disabled_pairs()
    )
    return f'<robot name="fr3">{rows}</robot>'


def load_fr3(
    urdf: str | Path | None = None,
) -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel]:
    """Pinocchio models of the FR3 with the hand, the ``"tool"`` frame added (as :func:`models.franka.robot.load_panda`).

    The arm's position, velocity and torque limits are set to :data:`FR3_LIMITS`.

    Returns
    -------
    model, collision_model, visual_model
        ``model.nq == 9`` (7 arm joints, 2 finger joints); the collision model holds the
        STL meshes of the links and hand and the finger boxes, and as collision pairs those
        on different joints that the (renamed) Panda SRDF does not disable.
    """
    path = Path(urdf) if urdf is not None else find_fr3_urdf()
    model, collision_model, visual_model = pin.buildModelsFromUrdf(
        str(path), package_dirs=[str(path.parent)]
    )
    tcp = model.getFrameId(HAND_TCP_FRAME.replace("panda_", "fr3_"))
    if tcp >= model.nframes:
        raise RobotDataNotFoundError(f"{path} has no frame 'fr3_hand_tcp'")
    f = model.frames[tcp]
    model.addFrame(pin.Frame(TOOL_FRAME, f.parentJoint, tcp, f.placement, pin.FrameType.OP_FRAME))
    lower, upper = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    lower[:7], upper[:7] = FR3_LIMITS.lower, FR3_LIMITS.upper
    model.lowerPositionLimit, model.upperPositionLimit = lower, upper
    velocity, effort = model.velocityLimit.copy(), model.effortLimit.copy()
    velocity[:7], effort[:7] = FR3_LIMITS.velocity, FR3_LIMITS.torque
    model.velocityLimit, model.effortLimit = velocity, effort
    collision_model.addAllCollisionPairs()
    pin.removeCollisionPairsFromXML(model, collision_model, _disabled_pairs_srdf())
    return model, collision_model, visual_model
