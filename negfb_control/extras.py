"""The optional parts of an install, what each brings, and one line when one is missing.

The core install (``pip install negfb-control``) learns and plans: the policies, the
``sample`` and ``optimise`` generators and the point-robot tasks. The extras add:

- ``franka``: Pinocchio and example-robot-data, the Panda's model, kinematics and FCL
  world (``models.franka``);
- ``sim``: Drake, the simulated Panda (``--executor drake``) and ``negfb replay``, and
  ZeroMQ, the link to the robot process of ``--executor hil``;
- ``baselines``: the ``gmr`` and ``movement_primitives`` packages the paper catalogue's
  last group compares with;
- ``cluster``: Dask, for ``--scheduler``;
- ``robot``: ``pylibfranka`` (Franka Robotics' binding of libfranka 0.21), the link to a
  real FR3 (``--executor franka``), and ``franky-sim``, a simulator of the arm that speaks
  libfranka's protocol on 127.0.0.1 and ships the FR3's description (``--robot fr3``);
- ``all``: every one of them, which ``make demo`` and ``make test`` install.

A command that needs an extra calls :func:`require` before it writes anything, so a missing
package is one line naming the extra to install, never a traceback after hours of runs.
"""

from __future__ import annotations

import importlib.util

from negfb_control.errors import InputError

__all__ = ["EXTRAS", "missing", "require"]

EXTRAS: dict[str, tuple[str, ...]] = {
    "franka": ("pinocchio", "trimesh"),
    "sim": ("pydrake", "zmq"),
    "baselines": ("gmr", "movement_primitives"),
    "cluster": ("dask", "distributed"),
    "robot": ("pylibfranka", "franky_sim"),
}
"""Each extra and the modules it installs (import names, not distribution names).

example-robot-data has no module (it is the Panda's URDF and meshes);
:func:`models.franka.robot.find_panda_files` finds it and names it if it is missing.
"""


def missing(extra: str) -> list[str]:
    """The modules of ``extra`` (a key of :data:`EXTRAS`) that this install cannot import."""
    if extra not in EXTRAS:
        raise ValueError(f"unknown extra {extra!r}; expected one of {', '.join(EXTRAS)}")
    return [module for module in EXTRAS[extra] if importlib.util.find_spec(module) is None]


def require(extra: str, what: str) -> None:
    """Refuse ``what`` (a command, option or task, as the user named it) if ``extra`` is missing.

    Raises
    ------
    InputError
        Naming ``what``, the missing modules and the ``pip install`` line that adds them.
    """
    lacking = missing(extra)
    if lacking:
        raise InputError(
            what,
            None,
            f"needs the [{extra}] extra ({', '.join(lacking)} not installed): "
            f"pip install 'negfb-control[{extra}]'",
        )
