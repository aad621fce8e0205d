"""The composition root's wiring: names given on the command line to objects.

Task names to scenes and demonstration pools, and generator/executor names to the classes
of ``planners`` and ``sims``. What differs between a point robot and the Franka is asked of
the scene's robot kind (:func:`negfb.robots.kind_of`), never told apart here.

With the robot kinds (``negfb.robots``), this is where the composition root imports the other
packages (``docs/architecture.md``).
Factories are module-level callables wrapped in ``functools.partial`` so that joblib can
send them to worker processes.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any, get_args, get_type_hints

from models.franka.arms import ROBOTS
from negfb.robots import FRANKA, POINT, ROBOT_KINDS, RobotKind, kind_of
from negfb_control.data import DemoSet, load_demos
from negfb_control.errors import InputError
from negfb_control.extras import require
from negfb_control.interfaces import Executor, Generator
from negfb_control.scene import Scene, check_settings, check_units, load_scene
from negfb_control.settings import PolicyConfig, SampleConfig, SettingError
from sims.judge import JUDGES

__all__ = [
    "TASKS",
    "GENERATORS",
    "EXECUTORS",
    "ROBOTS",
    "JUDGES",
    "task_scene_path",
    "load_task",
    "load_task_scene",
    "load_task_pool",
    "make_generator",
    "make_executor",
    "scene_policy_config",
    "bundled_pool",
    "colliding_note",
    "run_defaults",
    "ARM_RUN_DEFAULTS",
    "POINT_RUN_DEFAULTS",
]

TASKS = ("planar_simple", "planar_slalom", "franka_pick_place")
#: ``--generator``: how a path is drawn from the policy (``make_generator``)
GENERATORS = ("sample", "optimise")
#: ``--executor``: how a path is judged (``make_executor``)
EXECUTORS = ("check", "drake", "hil", "franka")


def task_scene_path(task: str) -> Path:
    """Return the scene file of a bundled task (one of :data:`TASKS`), shipped with ``models``."""
    if task not in TASKS:
        raise InputError(
            "--task", None, f"unknown task {task!r}; expected one of {', '.join(TASKS)}"
        )
    # from a module's file, not importlib.resources: a namespace 'models' folder elsewhere on
    # sys.path (tests/models under some pytest set-ups) must not shadow the package's data
    from models import point_world

    return Path(point_world.__file__).resolve().parent / "scenes" / f"{task}.toml"


#: How a robot arm's run goes by default, where a point robot's differ (``negfb.robots.FRANKA``:
#: the ``optimise`` generator and three demonstrations). Options given override.
ARM_RUN_DEFAULTS: Mapping[str, Any] = FRANKA.run_defaults
#: The point robots' defaults for the same settings (``negfb.robots.POINT``).
POINT_RUN_DEFAULTS: Mapping[str, Any] = POINT.run_defaults


def run_defaults(scene: Scene) -> dict[str, Any]:
    """The run settings a scene's robot takes when no option sets them (``generator``, ``n_demos``)."""
    return dict(kind_of(scene).run_defaults)


def _setting_kinds() -> dict[str, type]:
    """Each ``PolicyConfig`` field's type, ``int | None`` read as ``int`` (TOML has no null)."""
    hints = get_type_hints(PolicyConfig)
    return {
        f.name: next(
            t for t in (get_args(hints[f.name]) or (hints[f.name],)) if t is not type(None)
        )
        for f in fields(PolicyConfig)
    }


def scene_policy_config(scene: Scene) -> PolicyConfig:
    """Return the policy defaults, overridden by the scene's optional ``[policy]`` table.

    No bundled scene has one: the defaults are chosen on the tuning family of generated
    scenes (``negfb benchmark scenes --family tuning``) and need no per-task setting. A
    user's scene may still set any ``PolicyConfig`` field. An unknown key, a value of
    another type (a bool is not an integer) or out of its range is an ``InputError``
    naming ``policy.<key>``.
    """
    settings = check_settings(
        scene.extra.get("policy", {}), _setting_kinds(), "policy", scene.source
    )
    try:
        return PolicyConfig(**settings)
    except SettingError as exc:
        raise InputError(scene.source, f"policy.{exc.setting}", str(exc)) from None


def bundled_pool(scene: Scene, task: str | None, seed: int) -> DemoSet:
    """Draw the bundled generator's pool of demonstrations for a scene, seeded by ``seed``.

    The scene's robot kind draws it (``RobotKind.demonstration_pool``). A scene the
    generator cannot draw from is an ``InputError`` naming the scene file and its
    ``[demos]`` field (the planar generator, ``models.planar_demos``) or
    ``franka.behaviours`` (the Franka's, which found no collision-free, reachable
    demonstration).
    """
    return kind_of(scene).demonstration_pool(scene, task, seed)


def colliding_note(scene: Scene, pool: DemoSet) -> str | None:
    """A note if every demonstration collides with the scene (point robots), else None.

    The scene's own collision check (``models.point_world``, the robot's radius), stopping
    at the first demonstration that is free (``RobotKind.colliding_note``). Not done for the
    Franka: its check needs each demonstration's inverse kinematics, seconds per path.
    """
    return kind_of(scene).colliding_note(scene, pool)


def load_task(
    task: str | None, scene_file: str | None, demos_file: str | None, seed: int
) -> tuple[Scene, DemoSet, str]:
    """Resolve ``--task``/``--scene``/``--demos`` to a scene, a demonstration pool and a name.

    :func:`load_task_scene`, then :func:`load_task_pool`. A command whose options can be
    refused from the scene alone calls the two itself and checks its options between
    them, so that a mistyped option is refused before the Franka's bundled pool is drawn
    (its inverse kinematics take seconds).
    """
    scene, name = load_task_scene(task, scene_file)
    return scene, load_task_pool(scene, task, demos_file, seed), name


def load_task_scene(task: str | None, scene_file: str | None) -> tuple[Scene, str]:
    """Resolve ``--task``/``--scene`` to a checked scene and the task's name.

    Everything a scene's content can get wrong is found here, before a command writes
    anything (each an ``InputError`` naming the scene file and the field): the ``[policy]``
    table, and the ``[franka]`` table with its obstacles' names and the reach of its start
    and goal.
    """
    if (task is None) == (scene_file is None):
        raise InputError("--task/--scene", None, "give exactly one of --task NAME or --scene FILE")
    scene = load_scene(task_scene_path(task) if task else scene_file)  # type: ignore[arg-type]  # one of the two is given (checked above)
    # the tables only some commands read are checked here, so that every command refuses them before it writes
    scene_policy_config(scene)
    kind = kind_of(scene)
    kind.check_scene(scene, f"the {kind.label} task {task or scene_file}")
    return scene, task or scene.name


def load_task_pool(scene: Scene, task: str | None, demos_file: str | None, seed: int) -> DemoSet:
    """The demonstration pool of a scene from :func:`load_task_scene`: ``--demos``, or the bundled one.

    What the bundled generator cannot draw from is an ``InputError`` (:func:`bundled_pool`);
    the units are checked against the scene's. With ``--demos``, demonstrations that all
    collide with a point scene give one note on stderr (:func:`colliding_note`).
    """
    if demos_file is not None:
        pool = load_demos(demos_file, n_dims=scene.dim)
    else:
        pool = bundled_pool(scene, task, seed)
    check_units(scene, pool)
    if demos_file is not None:
        note = colliding_note(scene, pool)
        if note is not None:
            print(f"negfb: note: {note}", file=sys.stderr)
    return pool


def _sample_generator(
    scene: Scene,
    sample_config: SampleConfig | None = None,
    starts: int | None = None,
    compile: bool | None = None,
) -> Generator:
    del starts, compile  # a draw of the sampler is its plan
    from negfb_control.sampling import SampleGenerator

    # the protocol takes any Learner; the point-robot and Franka generators read a Policy,
    # which every method's learner is (a baseline's model has a generator of its own)
    return SampleGenerator(scene.start, sample_config, goal=scene.goal)  # type: ignore[return-value]


def _optimise_generator(
    scene: Scene,
    sample_config: SampleConfig | None = None,
    starts: int | None = None,
    compile: bool | None = None,
) -> Generator:
    del sample_config  # the optimiser draws its initial guess with its own settings
    from planners.generator import make_optimise_generator

    return make_optimise_generator(  # type: ignore[return-value]  # as above
        scene, n_starts=starts, problem_factory=kind_of(scene).optimise_problems, compile=compile
    )


def _check_executor(scene: Scene, robot: str = "panda") -> Executor:
    return kind_of(scene).check_executor(scene, robot)


def _drake_executor(scene: Scene, record_dir: Path | None = None, judge: str = "auto") -> Executor:
    from sims.judge import make_judged_executor

    return make_judged_executor(scene, judge, record_dir=record_dir)


def _hil_executor(scene: Scene, record_dir: Path | None = None) -> Executor:
    from sims.hil_executor import make_hil_executor

    return make_hil_executor(scene, record_dir=record_dir)


def _franka_executor(
    scene: Scene, robot_ip: str, robot: str, record_dir: Path | None = None, approach: bool = False
) -> Executor:
    from sims.franka_link import FrankaLinkConfig, make_franka_executor

    link = FrankaLinkConfig(robot_ip, robot, approach=approach)
    return make_franka_executor(scene, link, record_dir=record_dir)


_GENERATOR_FACTORIES: dict[str, Callable[..., Generator]] = dict(
    zip(GENERATORS, (_sample_generator, _optimise_generator), strict=True)
)
_EXECUTOR_FACTORIES: dict[str, Callable[..., Executor]] = dict(
    zip(
        EXECUTORS,
        (_check_executor, _drake_executor, _hil_executor, _franka_executor),
        strict=True,
    )
)


def make_generator(
    name: str,
    scene: Scene,
    sample_config: SampleConfig | None = None,
    starts: int | None = None,
    compile: bool | None = None,
) -> Callable[[], Generator]:
    """Return a factory of the named generator (one of :data:`GENERATORS`) for ``scene``.

    Parameters
    ----------
    name
        ``"sample"`` (:class:`negfb_control.sampling.SampleGenerator`) or ``"optimise"``
        (the CasADi optimiser of ``planners``).
    scene
        The task's scene (its start, and for the optimiser its bounds and robot).
    sample_config
        The ``sample`` generator's settings (default ``SampleConfig()``); the optimiser
        ignores them.
    starts
        The ``optimise`` generator's starts per plan (default: its settings'); the sampler
        ignores them.
    compile
        The ``optimise`` generator's compiled knot functions (``planners.compiled``; the
        same plans in every bit): ``True`` compiles a structure the disk cache lacks,
        ``False`` never uses one, ``None`` (default) uses only what the cache holds.

    Returns
    -------
    Callable[[], Generator]
        A picklable callable that builds a fresh generator (one per worker).
    """
    if name not in _GENERATOR_FACTORIES:
        raise InputError(
            "--generator",
            None,
            f"unknown generator {name!r}; expected one of {', '.join(GENERATORS)}",
        )
    return functools.partial(_GENERATOR_FACTORIES[name], scene, sample_config, starts, compile)


def make_executor(
    name: str,
    scene: Scene,
    record_dir: Path | None = None,
    judge: str = "auto",
    robot: str = "panda",
    robot_ip: str | None = None,
    approach: bool = False,
) -> Callable[[], Executor]:
    """Return a factory of the named executor (one of :data:`EXECUTORS`) for ``scene``.

    Parameters
    ----------
    name
        ``"check"`` (the collision check, no simulation: ``models.franka.executor`` for the
        Franka, ``sims.planar`` for point robots) or ``"drake"`` (the Drake simulation,
        Franka only).
    scene
        The task's scene.
    record_dir
        Where the Drake executor keeps its recordings (for ``negfb replay``); None keeps none.
    judge
        One of :data:`JUDGES`: ``"auto"`` (the executor decides) or ``"human"`` (a person
        is asked after each Drake run).
    robot
        One of :data:`ROBOTS`, the arm of a Franka task: ``"panda"`` (every executor) or
        ``"fr3"`` (``check``, with the FR3's limits and geometry, and ``franka``).
    robot_ip
        The arm's address, which ``"franka"`` (the arm through libfranka) needs and no
        other executor takes: never a default, so that nothing moves unasked.
    approach
        ``"franka"`` only: bring the arm to each plan's start first (else a robot away from
        it is refused, ``start_mismatch``).

    Returns
    -------
    Callable[[], Executor]
        A picklable callable that builds a fresh executor (one per worker).
    """
    if name not in _EXECUTOR_FACTORIES:
        raise InputError(
            "--executor", None, f"unknown executor {name!r}; expected one of {', '.join(EXECUTORS)}"
        )
    kind = kind_of(scene)
    if name != "check" and name not in kind.simulation_executors:
        raise InputError("--executor", None, _executor_refusal(name, kind))
    if judge not in JUDGES:
        raise InputError("--judge", None, f"unknown judge {judge!r}; expected auto or human")
    _check_robot(name, scene, robot, robot_ip)
    if approach and name != "franka":
        raise InputError(
            "--approach", None, f"only the franka executor moves an arm to a start, not {name}"
        )
    if name == "drake":
        require("sim", "--executor drake")
        return functools.partial(_drake_executor, scene, record_dir, judge)
    if judge == "human":
        raise InputError(
            "--judge", None, "a person judges Drake runs (with their replay): use --executor drake"
        )
    if name == "hil":
        require("sim", "--executor hil")
        return functools.partial(_hil_executor, scene, record_dir)
    if name == "franka":
        assert robot_ip is not None  # _check_robot refuses the franka executor without one
        return functools.partial(_franka_executor, scene, robot_ip, robot, record_dir, approach)
    return functools.partial(_check_executor, scene, robot)


def _executor_refusal(name: str, kind: RobotKind) -> str:
    """Why the executor ``name`` does not run a scene of ``kind``: the kinds it runs, and the kind's own."""
    runs = [k.label for k in ROBOT_KINDS if name in k.simulation_executors]
    takes = ", ".join(repr(n) for n in ("check", *kind.simulation_executors))
    return f"the {name} executor runs the {' or '.join(runs)} task only; {kind.label}s use {takes}"


def _check_robot(name: str, scene: Scene, robot: str, robot_ip: str | None) -> None:
    """Refuse a ``--robot``/``--robot-ip`` the executor ``name`` cannot take, in one line."""
    if robot not in ROBOTS:
        raise InputError(
            "--robot", None, f"unknown robot {robot!r}; expected one of {', '.join(ROBOTS)}"
        )
    kind = kind_of(scene)
    if robot != "panda" and robot not in kind.arms:
        arms = [k.label for k in ROBOT_KINDS if robot in k.arms]
        raise InputError(
            "--robot",
            None,
            f"chooses the arm of a {' or '.join(arms)} task; {kind.label}s have none",
        )
    if name == "franka":
        if robot != "fr3":
            raise InputError(
                "--robot",
                None,
                "the franka executor speaks libfranka 0.21, which only the FR3 understands "
                "(the Panda needs libfranka 0.9): give --robot fr3",
            )
        if not robot_ip:
            raise InputError(
                "--robot-ip",
                None,
                "the franka executor moves a real arm: give its address explicitly "
                "(there is no default)",
            )
        require("sim", "--executor franka")
        require("robot", "--executor franka")
        return
    if robot_ip is not None:
        raise InputError(
            "--robot-ip", None, f"only the franka executor takes an address, not {name}"
        )
    if robot == "fr3":
        if name != "check":
            raise InputError(
                "--robot",
                None,
                f"the {name} executor simulates the Panda; the FR3 runs on --executor check or franka",
            )
        require("robot", "--robot fr3")
