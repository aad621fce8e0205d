"""The Franka arms, the Panda and the FR3: model, kinematics, limits, collision world, task.

Each module imports only those above it in this list (no import circle, function bodies
included), from the published data up to the executor:

- :mod:`models.franka.limits`: the Panda's published joint limits and the open-finger
  default, as data (no Pinocchio);
- :mod:`models.franka.robot`: the Panda from ``example-robot-data`` (``load_panda``, its
  files, configurations, the SRDF's disabled pairs);
- :mod:`models.franka.fr3`: the FR3 from ``franky-sim`` and its published limits;
  :mod:`models.franka.arms`: the arms a Franka task runs on, by name (``--robot``);
- :mod:`models.franka.fk` (numeric FK and the batched ``JointChain``),
  :mod:`models.franka.symbolic_fk` (the same FK in CasADi), :mod:`models.franka.ik`;
- :mod:`models.franka.meshes`: the collision meshes as convex hulls, checked convex, for
  FCL and Drake; :mod:`models.franka.drake_urdf`: a Drake-ready copy of the Panda's URDF;
- :mod:`models.franka.timing`: the timing of joint paths within the limits (TOPPRA and
  uniform stretches) and the validator of the 1 kHz reference;
- :mod:`models.franka.path_check`: whether an interpolated joint path is free, with the
  spacing guarantee, on what it reads of a world (``CollisionWorld``);
- :mod:`models.franka.world`: the collision world on python-fcl (robot, obstacles, table,
  carried object), whose ``check_path`` is the path check;
- :mod:`models.franka.task`: the ``franka_pick_place`` task, the scene's ``[franka]``
  table; :mod:`models.franka.plan`: a plan to a joint path;
- :mod:`models.franka.demos`: the task's demonstrations; :mod:`models.franka.executor`:
  the FCL check executor.

Submodules are imported explicitly (``from models.franka.world import FrankaWorld``), so
that importing the package loads neither Pinocchio nor FCL; ``__all__`` names them.
"""

__all__ = [
    "limits",
    "robot",
    "fr3",
    "arms",
    "fk",
    "symbolic_fk",
    "ik",
    "meshes",
    "drake_urdf",
    "timing",
    "path_check",
    "world",
    "task",
    "plan",
    "demos",
    "executor",
]
