"""Robot and world models: everything the planners and executors know of a robot and its world.

Nothing here plans or simulates.

What it owns
------------
- The Franka Panda, from ``example-robot-data`` (:mod:`models.franka`), its kinematics:
  numeric FK and the batched :class:`~models.fk.JointChain` (:mod:`models.fk`), the same
  FK as CasADi functions (:mod:`models.symbolic_fk`), IK (:mod:`models.ik`), and a
  Drake-ready copy of its URDF (:mod:`models.drake_urdf`); its published limits
  (:mod:`models.franka_limits`), the timing of joint paths within them and their validator
  (:mod:`models.franka_timing`).
- The FR3 beside it, from the description ``franky-sim`` ships (:mod:`models.fr3`), and
  the arms a Franka task runs on, by name (:mod:`models.arms`).
- Collision worlds on FCL: the Franka's (:mod:`models.franka_world`) with its path check
  (:mod:`models.franka_path_check`), and the point robots' (:mod:`models.point_world`),
  whose swept distances to the primitive obstacles are closed forms
  (:mod:`models.primitives`).
- The bundled task scenes (``models/scenes``): the ``franka_pick_place`` task
  (:mod:`models.franka_task`), its demonstrations (:mod:`models.franka_demos`), the step
  from a plan to a joint path (:mod:`models.franka_plan`) and the FCL check executor
  (:mod:`models.franka_executor`); the planar tasks' demonstrations
  (:mod:`models.planar_demos`).
- Generated scenes with their demonstrations, a tuning and a test family
  (:mod:`models.scene_family`); the timing profile both demonstration generators share
  (:mod:`models.motion`).

Notation
--------
Drake's monogram notation: ``p_AB`` (3,) is the position of frame B's origin in frame A,
``R_AB`` (3, 3) its rotation, ``X_AB`` (4, 4) its pose; ``W`` is the world (the robot's
base), ``T`` the tool frame (between the finger pads, where the cube's centre is held),
``O`` the carried object, ``J`` a joint frame and ``B`` a collision body (``X_JB``, the
body in its joint's frame). Lengths are in metres, angles and joint positions in radians
(the finger joints in metres), times in seconds. Arrays are time-first: a path is
(n_samples, 3) or (n_samples, n_joints).

Submodules are imported explicitly (``from models.point_world import PointWorld``) so that
importing ``models`` stays cheap; ``__all__`` names them.
"""

__all__ = [
    "arms",
    "drake_urdf",
    "fk",
    "franka",
    "franka_demos",
    "franka_executor",
    "franka_limits",
    "franka_path_check",
    "franka_plan",
    "franka_task",
    "franka_timing",
    "franka_world",
    "fr3",
    "ik",
    "motion",
    "planar_demos",
    "point_world",
    "primitives",
    "scene_family",
    "symbolic_fk",
]
