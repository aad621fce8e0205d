"""The Franka Emika Panda, loaded from the installed ``example-robot-data`` (one source).

Everything the planner, the checker and the simulator know about the robot comes from
the URDF and SRDF shipped in ``example-robot-data`` 6.0 under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots/panda_description/``
(found through the package's installed metadata, never a machine path).

Notation (Drake monogram): ``W`` the world (= the robot base ``panda_link0``), ``T`` the
tool frame ``"tool"`` (the point between the finger pads, the frame of ``panda_hand_tcp``:
z along the approach direction, y along which the fingers close). ``X_WT`` is a pose,
``p_WT`` a position in metres.

Configurations: the Pinocchio model has ``nq = 9`` (7 arm joints, then the two finger
joints, each finger's distance from the centre in metres). Functions here and in
:mod:`models.franka.fk`, :mod:`models.franka.symbolic_fk` and :mod:`models.franka.ik` accept an arm
configuration of length 7 (the fingers are then at ``finger_opening``) or a full one of
length 9.

Public API
----------
- :func:`find_panda_files` -> :class:`PandaFiles` (URDF, SRDF and mesh paths);
  :class:`RobotDataNotFoundError` if ``example-robot-data`` is not installed.
- :func:`load_panda` -> ``(model, collision_model, visual_model)`` with the ``"tool"`` frame.
- :func:`joint_limits` -> :class:`JointLimits` (position, velocity, effort from the URDF;
  acceleration and jerk from the Franka datasheet), arrays of shape (7,) or (9,).
- :data:`READY_Q` (7,), :func:`ready_configuration` (9,): the standard ``ready`` posture.
- :func:`full_configuration`, :func:`validate_configuration` (clear ``ConfigurationError``).
- :func:`srdf_disabled_pairs`: the link pairs the SRDF excludes from self-collision (for
  Drake, which does not read SRDF); :func:`self_collision_pairs`: the geometry pairs left.
"""

from __future__ import annotations

import importlib.metadata
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from models.franka.limits import DEFAULT_FINGER_OPENING, PANDA_LIMITS

__all__ = [
    "ARM_JOINT_NAMES",
    "FINGER_JOINT_NAMES",
    "TOOL_FRAME",
    "HAND_TCP_FRAME",
    "N_ARM",
    "READY_Q",
    "ConfigurationError",
    "RobotDataNotFoundError",
    "PandaFiles",
    "JointLimits",
    "find_panda_files",
    "load_panda",
    "joint_limits",
    "ready_configuration",
    "full_configuration",
    "validate_configuration",
    "srdf_disabled_pairs",
    "self_collision_pairs",
    "link_of_geometry",
]

ROBOT_DATA_DISTRIBUTION = "example-robot-data"
PANDA_SUBDIR = Path("example-robot-data") / "robots" / "panda_description"
ARM_JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINT_NAMES = ("panda_finger_joint1", "panda_finger_joint2")
TOOL_FRAME = "tool"
HAND_TCP_FRAME = "panda_hand_tcp"
N_ARM = 7
#: The standard Franka ``ready`` posture (rad), also the SRDF ``default`` group state.
READY_Q = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
#: Joint acceleration limits (rad/s^2), from the published table (:data:`models.franka.limits.PANDA_LIMITS`).
ACCELERATION_LIMITS = PANDA_LIMITS.acceleration
#: Joint jerk limits (rad/s^3), from the same table.
JERK_LIMITS = PANDA_LIMITS.jerk


class RobotDataNotFoundError(FileNotFoundError):
    """``example-robot-data`` (or the Panda inside it) is not installed."""


class ConfigurationError(ValueError):
    """A joint configuration of the wrong length, not finite, or outside the joint limits."""


@dataclass(frozen=True)
class PandaFiles:
    """Where the Panda description lives inside the installed ``example-robot-data``.

    ``share_dir`` is the ``package://`` root (``.../cmeel.prefix/share``).
    """

    share_dir: Path
    robot_dir: Path
    urdf: Path
    srdf: Path
    collision_mesh_dir: Path
    visual_mesh_dir: Path


def _candidate_share_dirs() -> list[Path]:
    dirs: list[Path] = []
    try:
        dist = importlib.metadata.distribution(ROBOT_DATA_DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return dirs
    for f in dist.files or ():
        parts = Path(str(f)).parts
        if "panda.urdf" in parts[-1:] and "share" in parts:
            i = parts.index("share")
            dirs.append(Path(str(dist.locate_file(Path(*parts[: i + 1])))))
    dirs.append(Path(str(dist.locate_file("cmeel.prefix/share"))))
    return dirs


def find_panda_files(share_dir: str | Path | None = None) -> PandaFiles:
    """Locate the Panda URDF, SRDF and meshes of the installed ``example-robot-data``.

    Parameters
    ----------
    share_dir
        The directory holding ``example-robot-data/robots/...``; by default found from
        the installed distribution's metadata (``cmeel.prefix/share`` in site-packages).

    Raises
    ------
    RobotDataNotFoundError
        If the package, or the Panda's URDF/SRDF within it, is missing.
    """
    candidates = [Path(share_dir)] if share_dir is not None else _candidate_share_dirs()
    if not candidates:
        raise RobotDataNotFoundError(
            "the Panda model comes from the 'example-robot-data' package, which is not "
            "installed in this environment; install it with `pip install 'example-robot-data>=6.0'`"
        )
    for share in candidates:
        robot = share / PANDA_SUBDIR
        files = PandaFiles(
            share_dir=share,
            robot_dir=robot,
            urdf=robot / "urdf" / "panda.urdf",
            srdf=robot / "srdf" / "panda.srdf",
            collision_mesh_dir=robot / "meshes" / "collision",
            visual_mesh_dir=robot / "meshes" / "visual",
        )
        if files.urdf.is_file() and files.srdf.is_file():
            return files
    looked = ", ".join(str(c / PANDA_SUBDIR / "urdf" / "panda.urdf") for c in candidates)
    raise RobotDataNotFoundError(
        f"'example-robot-data' is installed but the Panda description is missing (looked for {looked}); "
        "reinstall it with `pip install --force-reinstall 'example-robot-data>=6.0'`"
    )


def load_panda(
    files: PandaFiles | None = None,
) -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel]:
    """Build the Pinocchio models of the Panda, with the ``"tool"`` frame added.

    Returns
    -------
    model, collision_model, visual_model
        ``model.nq == 9``; the collision model holds the 10 STL meshes and the 8 finger
        boxes (17 geometries) and, as collision pairs, the geometry pairs the SRDF does not
        disable (see :func:`self_collision_pairs`).
    """
    files = files or find_panda_files()
    model, collision_model, visual_model = pin.buildModelsFromUrdf(
        str(files.urdf), package_dirs=[str(files.share_dir)]
    )
    tcp = model.getFrameId(HAND_TCP_FRAME)
    if tcp >= model.nframes:
        raise RobotDataNotFoundError(f"{files.urdf} has no frame {HAND_TCP_FRAME!r}")
    f = model.frames[tcp]
    model.addFrame(pin.Frame(TOOL_FRAME, f.parentJoint, tcp, f.placement, pin.FrameType.OP_FRAME))
    collision_model.addAllCollisionPairs()
    pin.removeCollisionPairs(model, collision_model, str(files.srdf))
    return model, collision_model, visual_model


@dataclass(frozen=True)
class JointLimits:
    """Joint limits, arrays of shape (n_joints,).

    Position (rad or m), velocity (rad/s or m/s) and effort (N m or N) from the URDF;
    acceleration (rad/s^2) and jerk (rad/s^3) from the Franka datasheet (``nan`` for the
    fingers).
    """

    names: tuple[str, ...]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    jerk: NDArray[np.float64]


def joint_limits(model: pin.Model, include_fingers: bool = False) -> JointLimits:
    """Joint limits of the 7 arm joints (or all 9 with ``include_fingers``)."""
    n = model.nq if include_fingers else N_ARM
    names = tuple(model.names[1 : 1 + n])
    acc = np.full(n, np.nan)
    jerk = np.full(n, np.nan)
    acc[:N_ARM] = ACCELERATION_LIMITS
    jerk[:N_ARM] = JERK_LIMITS
    return JointLimits(
        names=names,
        lower=np.array(model.lowerPositionLimit[:n]),
        upper=np.array(model.upperPositionLimit[:n]),
        velocity=np.array(model.velocityLimit[:n]),
        effort=np.array(model.effortLimit[:n]),
        acceleration=acc,
        jerk=jerk,
    )


def ready_configuration(finger_opening: float = DEFAULT_FINGER_OPENING) -> NDArray[np.float64]:
    """The ``ready`` posture as a full configuration (shape (9,))."""
    return np.concatenate([READY_Q, [finger_opening, finger_opening]])


def full_configuration(
    model: pin.Model, q: NDArray[np.float64], finger_opening: float = DEFAULT_FINGER_OPENING
) -> NDArray[np.float64]:
    """A full configuration (nq,) from an arm one (7,) or a full one (nq,); no limit check.

    Raises
    ------
    ConfigurationError
        If ``q`` has another length or is not finite.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 1 or q.shape[0] not in (N_ARM, model.nq):
        raise ConfigurationError(
            f"a Panda configuration has {N_ARM} (arm) or {model.nq} (arm and fingers) entries; got shape {q.shape}"
        )
    if not np.all(np.isfinite(q)):
        raise ConfigurationError(f"configuration contains NaN or infinity: {q.tolist()}")
    if q.shape[0] == model.nq:
        return q.copy()
    return np.concatenate([q, np.full(model.nq - N_ARM, finger_opening)])


def validate_configuration(
    model: pin.Model,
    q: NDArray[np.float64],
    finger_opening: float = DEFAULT_FINGER_OPENING,
    tolerance: float = 1e-9,
) -> NDArray[np.float64]:
    """:func:`full_configuration`, and check the joint limits (within ``tolerance``).

    Raises
    ------
    ConfigurationError
        Naming the first joint outside its limits, with the value and the limits.
    """
    qf = full_configuration(model, q, finger_opening)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    bad = np.flatnonzero((qf < lo - tolerance) | (qf > hi + tolerance))
    if bad.size:
        j = int(bad[0])
        raise ConfigurationError(
            f"joint {model.names[j + 1]} = {qf[j]:.6g} is outside its limits [{lo[j]:.6g}, {hi[j]:.6g}]"
        )
    return qf


def srdf_disabled_pairs(files: PandaFiles | None = None) -> tuple[tuple[str, str], ...]:
    """The link pairs whose collisions the Panda SRDF disables (35 pairs), sorted."""
    files = files or find_panda_files()
    root = ET.parse(files.srdf).getroot()
    pairs = {
        tuple(sorted((e.attrib["link1"], e.attrib["link2"])))
        for e in root.iter("disable_collisions")
    }
    return tuple(sorted(pairs))  # type: ignore[arg-type]


def link_of_geometry(model: pin.Model, collision_model: pin.GeometryModel, index: int) -> str:
    """The link (body frame) name a collision geometry belongs to."""
    return model.frames[collision_model.geometryObjects[index].parentFrame].name


def self_collision_pairs(
    model: pin.Model, collision_model: pin.GeometryModel
) -> list[tuple[int, int]]:
    """Geometry index pairs checked for self-collision (44 for the Panda).

    All pairs on different joints minus those whose links the SRDF disables (as loaded by
    :func:`load_panda`).
    """
    return [(int(p.first), int(p.second)) for p in collision_model.collisionPairs]
