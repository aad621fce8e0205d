"""Robot and world models: everything the planners and executors know of a robot and its world.

Nothing here plans or simulates.

What it owns
------------
- The Franka arms, the Panda and the FR3 (the package :mod:`models.franka`): their models,
  kinematics, published limits and the timing within them, collision meshes, FCL world and
  path check; the ``franka_pick_place`` task (``models/scenes``), its demonstrations, the
  step from a plan to a joint path and the FCL check executor.
- The point robots: their collision world (:mod:`models.point_world`), whose swept
  distances to the primitive obstacles are closed forms (:mod:`models.primitives`), and the
  planar tasks' demonstrations (:mod:`models.planar_demos`, the scenes in ``models/scenes``).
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
    "franka",
    "motion",
    "planar_demos",
    "point_world",
    "primitives",
    "scene_family",
]
