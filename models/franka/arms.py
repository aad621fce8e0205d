"""The Franka arms a Franka task can run on: the Panda and the FR3, by name (``--robot``).

Both have the same kinematic chain and differ in their limits, inertias, collision
meshes and link names (``panda_*``, ``fr3_*``). :class:`FrankaArm` holds what the
executors need to know of one of them: its published limits, its Pinocchio models and
the link names its collision world must know (the base on the table, the hand that holds
the cube). The planners plan on the Panda's model whichever arm runs the plan: the
kinematics are the same, and an executor of the FR3 checks the plan against the FR3's
own limits and geometry.

Public API: :data:`ROBOTS`, :class:`FrankaArm`, :func:`franka_arm`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from models.franka.limits import PANDA_LIMITS, PandaLimits

__all__ = ["ROBOTS", "FrankaArm", "franka_arm"]

#: ``--robot``: the arms a Franka task runs on.
ROBOTS = ("panda", "fr3")


@dataclass(frozen=True)
class FrankaArm:
    """One Franka arm: its name, its published limits and its link-name prefix (``panda_`` or ``fr3_``)."""

    name: str
    limits: PandaLimits
    prefix: str

    def load(self) -> tuple[Any, Any, Any]:
        """``(model, collision_model, visual_model)``: :func:`models.franka.robot.load_panda` or :func:`models.franka.fr3.load_fr3`."""
        if self.name == "fr3":
            from models.franka.fr3 import load_fr3

            return load_fr3()
        from models.franka.robot import load_panda

        return load_panda()

    def link(self, panda_name: str) -> str:
        """The name on this arm of the Panda's link ``panda_name`` (``panda_hand`` -> ``fr3_hand``)."""
        return self.prefix + panda_name.removeprefix("panda_")

    def world_config(self, config: Any) -> Any:
        """``config`` (:class:`models.franka.world.WorldConfig`) with this arm's link names.

        The FR3's collision meshes are not convex: its world takes their convex hulls.
        """
        return replace(
            config,
            allowed=tuple((self.link(a), b) for a, b in config.allowed),
            object_ignored_links=tuple(self.link(n) for n in config.object_ignored_links),
            convex_hulls=config.convex_hulls or self.name == "fr3",
        )


_ARMS = {
    "panda": FrankaArm("panda", PANDA_LIMITS, "panda_"),
}


def franka_arm(name: str) -> FrankaArm:
    """The arm named ``name`` (one of :data:`ROBOTS`).

    Raises
    ------
    ValueError
        For another name.
    """
    if name == "fr3" and "fr3" not in _ARMS:
        from models.franka.fr3 import FR3_LIMITS

        _ARMS["fr3"] = FrankaArm("fr3", FR3_LIMITS, "fr3_")
    if name not in ROBOTS:
        raise ValueError(f"unknown robot {name!r}; expected one of {', '.join(ROBOTS)}")
    return _ARMS[name]
