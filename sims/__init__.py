"""Executors: what happens when a plan is run, judged as an ``Outcome``.

What it owns
------------
- The planar (point-robot) executor (:mod:`sims.planar`): the swept collision check is
  the execution.
- The Franka task's executors as one pipeline (:mod:`sims.arm_executor`): the FCL
  pre-check, the limits validation, a simulator and the recorder, of which only the
  simulator differs between them.
- The Drake simulation of the Franka task: the scene and its diagram
  (:mod:`sims.drake_scene`), the Cartesian impedance controller and its reference
  (:mod:`sims.impedance`), the in-process simulator (:mod:`sims.drake_executor`) and the
  monitor that judges a run step by step (:mod:`sims.drake_monitor`).
- Hardware in the loop: the plant alone in a robot process at 1 kHz with the FCI's
  deadlines (:mod:`sims.robot_sim`), its libfranka-shaped client (:mod:`sims.robot_client`)
  and the simulator whose controller talks to it (:mod:`sims.hil_executor`); the same
  controller on a real FR3 through libfranka (:mod:`sims.franka_link`); the torque
  callback both links share (:mod:`sims.link_control`).
- Recordings of simulated runs and their meshcat replay (:mod:`sims.replay`), and a
  person as the judge (:mod:`sims.judge`).

Notation
--------
As in :mod:`models`: Drake's monogram notation (``p_WT`` the tool's position in the
world, ``X_WC`` the cube's pose in the world); lengths in metres, angles and
joint positions in radians, times in seconds from the start of the path, torques in N m.
Arrays are time-first: a recording's ``q`` is (n_samples, 9). Drake orders spatial
vectors [angular; linear], Pinocchio [linear; angular]; each module says which it uses.

Submodules are imported explicitly (``from sims.drake_executor import make_drake_executor``) so
that importing ``sims`` loads no Drake; ``__all__`` names them.
"""

__all__ = [
    "arm_executor",
    "drake_executor",
    "drake_monitor",
    "drake_scene",
    "franka_link",
    "hil_executor",
    "impedance",
    "judge",
    "link_control",
    "planar",
    "replay",
    "robot_client",
    "robot_sim",
]
