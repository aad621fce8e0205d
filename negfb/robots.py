"""The robot kinds: one object per kind of robot a scene can be for, registered once.

A scene is for a point robot (a disk or sphere, :data:`POINT`) or for the Franka arm
(:data:`FRANKA`); :func:`kind_of` names the one kind that claims it. Everything that
differs between the kinds is asked of that object, so no other module tells the kinds
apart:

- ``claims(scene)``: whether the scene is of this kind (the only reader of
  :attr:`negfb_control.scene.Scene.robot`'s value);
- ``units``: the length unit of its scenes when a scene names none;
- ``run_defaults``: the ``--generator`` and ``--n-demos`` a run takes unless set;
- ``check_scene(scene, what)``: what a scene of this kind must hold before anything is
  written (the Franka: its extra installed, the pick and place within reach);
- ``demonstration_pool(scene, task, seed)``: the bundled generator's pool;
- ``colliding_note(scene, pool)``: a note when every given demonstration collides;
- ``check_executor(scene, arm)``: the collision check that judges a plan (``--executor
  check``);
- ``optimise_problems(scene, config, n_starts, compile)``: the ``optimise`` generator's path
  problems (:class:`planners.generator.ProblemFactory`);
- ``simulation_executors``: the other ``--executor`` names it runs on (their factories
  are ``negfb.wiring``'s), ``arms`` the ``--robot`` names, ``has_joints`` whether its
  plans carry a joint path.

A kind owns its robot's model and one task per scene (the Franka's: each arm's Pinocchio
models loaded once, :meth:`FrankaKind.model`, and the scene's
:class:`models.franka.task.FrankaTask`, validated once and kept by the scene's content,
:meth:`FrankaKind.task`), which its reach check, pool, check executor and optimiser
share. Kinds name ``models``, ``planners`` and ``sims``, so they live here in the
composition root; the packages below are handed what they need (a problem factory, an
executor, a task, a model), never a kind.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from models.franka.arms import ROBOTS
from negfb_control.data import DemoSet
from negfb_control.errors import InputError
from negfb_control.extras import require
from negfb_control.interfaces import Executor
from negfb_control.scene import DEFAULT_UNITS, Scene

if TYPE_CHECKING:
    from models.franka.task import FrankaTask
    from planners.cartesian import OptimiseConfig
    from planners.generator import PathProblem

__all__ = ["RobotKind", "PointKind", "FrankaKind", "POINT", "FRANKA", "ROBOT_KINDS", "kind_of"]

#: demonstrations per route of a bundled point task's pool; 1 for any other scene
POINT_POOL_PER_ROUTE = {"planar_simple": 10, "planar_slalom": 1}
#: demonstrations per behaviour of the Franka's bundled pool
FRANKA_POOL_PER_BEHAVIOUR = 10
#: Franka tasks kept by scene content (:meth:`FrankaKind.task`): a run has one scene, a
#: benchmark a few
_TASKS_KEPT = 16


@dataclass(frozen=True, eq=False)
class RobotKind:
    """One kind of robot (see the module docstring); :class:`PointKind` and :class:`FrankaKind` are the two.

    Compared and hashed by identity: each kind is one object, registered in :data:`ROBOT_KINDS`.
    """

    #: the value of :attr:`Scene.robot` this kind claims
    name: str
    #: how messages name its tasks ("the drake executor runs the Franka task only")
    label: str
    #: the length unit of a scene of this kind that names none (``Scene.units``)
    units: str
    #: the run settings it takes when no option sets them (``generator``, ``n_demos``)
    run_defaults: Mapping[str, Any]
    #: the ``--executor`` names it runs on besides ``check`` (factories: ``negfb.wiring``)
    simulation_executors: tuple[str, ...] = ()
    #: the ``--robot`` arms it runs on (none: only the default, which it ignores)
    arms: tuple[str, ...] = ()
    #: whether its plans carry a joint path (``negfb plan`` writes the joints)
    has_joints: bool = False

    def claims(self, scene: Scene) -> bool:
        """Whether ``scene`` is for this kind of robot."""
        return scene.robot == self.name

    def check_scene(self, scene: Scene, what: str) -> None:
        """Refuse a scene of this kind that cannot be run (an ``InputError`` naming ``what`` or the field)."""

    def demonstration_pool(self, scene: Scene, task: str | None, seed: int) -> DemoSet:
        """The bundled generator's pool of demonstrations for ``scene``, seeded by ``seed``."""
        raise NotImplementedError

    def colliding_note(self, scene: Scene, pool: DemoSet) -> str | None:
        """A note if every demonstration of ``pool`` collides with ``scene``, else None."""
        return None

    def check_executor(self, scene: Scene, arm: str = "panda") -> Executor:
        """The collision check that judges a plan in ``scene`` (``--executor check``) for ``arm``."""
        raise NotImplementedError

    def optimise_problems(
        self,
        scene: Scene,
        config: OptimiseConfig | None = None,
        n_starts: int | None = None,
        compile: bool | None = None,
    ) -> tuple[PathProblem, Mapping[str, PathProblem]]:
        """The ``optimise`` generator's path problems for ``scene`` (``planners.generator.ProblemFactory``)."""
        raise NotImplementedError


def _rng(seed: int) -> np.random.Generator:
    """The bundled pool's random stream of a run's ``seed``."""
    return np.random.default_rng([seed, 7919])


@dataclass(frozen=True, eq=False)
class PointKind(RobotKind):
    """A disk (2-D) or sphere (3-D) robot: the swept check is its execution, its path is Cartesian."""

    def demonstration_pool(self, scene: Scene, task: str | None, seed: int) -> DemoSet:
        """The planar generator's pool (``models.planar_demos``); a ``[demos]`` table it cannot draw from is an ``InputError``."""
        from models.planar_demos import check_demos_table, generate_planar_demos

        check_demos_table(scene)
        per_route = POINT_POOL_PER_ROUTE.get(task or scene.name, 1)
        return generate_planar_demos(scene, per_route, _rng(seed))

    def colliding_note(self, scene: Scene, pool: DemoSet) -> str | None:
        """The scene's own collision check (``models.point_world``, the robot's radius), stopping at the first free demonstration."""
        if not scene.obstacles:
            return None
        from models.point_world import PointWorld

        world = PointWorld(scene)
        hits: dict[str, int] = {}
        for demo in pool.demos:
            check = world.check_path(demo.t, demo.x)
            if not check.collided:
                return None
            hits[str(check.obstacle)] = hits.get(str(check.obstacle), 0) + 1
        name = max(hits, key=hits.__getitem__)
        return (
            f"every one of the {len(pool)} demonstrations of {pool.source} collides with the scene {scene.source} "
            f"({hits[name]} with the obstacle {name!r}); the policy learns them as they are"
        )

    def check_executor(self, scene: Scene, arm: str = "panda") -> Executor:
        """``sims.planar.PointCheckExecutor``: the swept-disk check and the goal tolerance (a point robot has no arm)."""
        from sims.planar import PointCheckExecutor

        return PointCheckExecutor(scene)

    def optimise_problems(
        self,
        scene: Scene,
        config: OptimiseConfig | None = None,
        n_starts: int | None = None,
        compile: bool | None = None,
    ) -> tuple[PathProblem, Mapping[str, PathProblem]]:
        """The Cartesian problem, and TLFSD's own for TLFSD's views (``planners.generator.cartesian_problems``)."""
        from planners.generator import cartesian_problems

        return cartesian_problems(scene, config, n_starts, compile)


@dataclass(frozen=True, eq=False)
class FrankaKind(RobotKind):
    """The Franka arm (Panda or FR3) carrying a cube: joint paths, an FCL check, Drake and the real arm.

    Its arms' models (:meth:`model`) are loaded once and its task per scene (:meth:`task`)
    validated once, both shared by the reach check, the pool, the check executor and the
    optimiser.
    """

    _tasks: dict[str, FrankaTask] = field(default_factory=dict, repr=False)
    _models: dict[str, tuple[Any, Any, Any]] = field(default_factory=dict, repr=False)

    def model(self, arm: str = "panda") -> tuple[Any, Any, Any]:
        """``(model, collision_model, visual_model)`` of ``arm`` (``models.franka.arms.FrankaArm.load``), loaded once per process.

        Shared, so read only: every world and optimiser makes its own data from them. The
        planners plan on the Panda's, whichever arm runs the plan.
        """
        found = self._models.get(arm)
        if found is None:
            from models.franka.arms import franka_arm

            found = self._models[arm] = franka_arm(arm).load()
        return found

    def task(self, scene: Scene) -> FrankaTask:
        """The scene's ``[franka]`` table validated (``models.franka.task.franka_task``), kept by the scene's content."""
        from negfb_control.identity import scene_sha256

        key = scene_sha256(scene)
        found = self._tasks.get(key)
        if found is None:
            from models.franka.task import franka_task

            found = franka_task(scene)  # an InputError naming the scene file and the field
            if len(self._tasks) >= _TASKS_KEPT:
                del self._tasks[next(iter(self._tasks))]
            self._tasks[key] = found
        return found

    def check_scene(self, scene: Scene, what: str) -> None:
        """The ``franka`` extra installed, the ``[franka]`` table valid, and its pick and place within the arm's reach."""
        require("franka", what)
        from models.franka.task import check_reachable

        check_reachable(scene, self.task(scene), self.model()[0])

    def demonstration_pool(self, scene: Scene, task: str | None, seed: int) -> DemoSet:
        """The Franka's verified demonstrations (``models.franka.demos``), the cube's paths.

        A scene it cannot find a collision-free, reachable demonstration in is an
        ``InputError`` naming the scene file and ``franka.behaviours``.
        """
        from models.franka.demos import generate_franka_demo_paths, make_franka_world

        del task  # one pool size for every Franka scene
        franka = self.task(scene)
        world = make_franka_world(scene, franka, robot=self.model())
        try:
            return generate_franka_demo_paths(
                scene, FRANKA_POOL_PER_BEHAVIOUR, _rng(seed), world=world, task=franka
            ).demos
        except RuntimeError as exc:
            raise InputError(scene.source, "franka.behaviours", str(exc).splitlines()[0]) from None

    def check_executor(self, scene: Scene, arm: str = "panda") -> Executor:
        """``models.franka.executor.FrankaCheckExecutor`` in the world of ``arm`` (one of ``ROBOTS``): its limits and geometry."""
        from models.franka.arms import franka_arm
        from models.franka.demos import make_franka_world
        from models.franka.executor import FrankaCheckExecutor
        from models.franka.world import WorldConfig

        robot, task = franka_arm(arm), self.task(scene)
        config = robot.world_config(
            WorldConfig(finger_opening=task.finger_opening, stop_at_first_contact=True)
        )
        world = make_franka_world(scene, task, config, self.model(arm))
        return FrankaCheckExecutor(scene, world=world, task=task)

    def optimise_problems(
        self,
        scene: Scene,
        config: OptimiseConfig | None = None,
        n_starts: int | None = None,
        compile: bool | None = None,
    ) -> tuple[PathProblem, Mapping[str, PathProblem]]:
        """The joint-space problem (``planners.joint_space.joint_space_problems``), which solves every view."""
        from planners.joint_space import joint_space_problems

        return joint_space_problems(
            scene, config, n_starts, compile, task=self.task(scene), model=self.model()[0]
        )


#: A disk or sphere robot.
POINT = PointKind(
    name="point",
    label="point robot",
    units=DEFAULT_UNITS,
    run_defaults=MappingProxyType({"generator": "sample", "n_demos": 2}),
)
#: The Franka arm. Its runs default to the ``optimise`` generator (the ``sample`` generator's
#: random walk in Cartesian space hands the arm paths it can hardly follow and that the FCL
#: check mostly rejects) and three demonstrations, one per behaviour of the bundled pool, as
#: the paper's robot had.
FRANKA = FrankaKind(
    name="franka",
    label="Franka",
    units="m",
    run_defaults=MappingProxyType({"generator": "optimise", "n_demos": 3}),
    simulation_executors=("drake", "hil", "franka"),
    arms=ROBOTS,
    has_joints=True,
)
#: Every robot kind; each scene is claimed by exactly one (:func:`kind_of`).
ROBOT_KINDS: tuple[RobotKind, ...] = (POINT, FRANKA)


def kind_of(scene: Scene, kinds: tuple[RobotKind, ...] = ROBOT_KINDS) -> RobotKind:
    """The one kind among ``kinds`` that claims ``scene``.

    Raises
    ------
    InputError
        Naming the scene's file, if no kind claims it or more than one does.
    """
    claimed = [kind for kind in kinds if kind.claims(scene)]
    if len(claimed) != 1:
        names = ", ".join(kind.name for kind in kinds)
        which = (
            "no robot kind claims it"
            if not claimed
            else f"the robot kinds {', '.join(k.name for k in claimed)} all claim it"
        )
        raise InputError(
            scene.source, None, f"{which} (its robot is {scene.robot!r}; kinds: {names})"
        )
    return claimed[0]
