"""The robot kinds (``negfb.robots``): every scene claimed by exactly one, each asked what differs."""

from __future__ import annotations

from pathlib import Path

import pytest

from negfb.robots import FRANKA, POINT, ROBOT_KINDS, kind_of
from negfb_control.errors import InputError
from negfb_control.scene import ROBOT_KINDS as SCENE_ROBOTS
from negfb_control.scene import Scene, load_scene

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = sorted((ROOT / "models" / "scenes").glob("*.toml"))


def test_the_bundled_scenes_are_there():
    assert {p.stem for p in BUNDLED} >= {"planar_simple", "planar_slalom", "franka_pick_place"}


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
def test_every_bundled_scene_is_claimed_by_exactly_one_kind(path):
    scene = load_scene(path)
    claimed = [kind for kind in ROBOT_KINDS if kind.claims(scene)]
    assert len(claimed) == 1
    assert kind_of(scene) is claimed[0]
    assert kind_of(scene) is (FRANKA if path.stem.startswith("franka") else POINT)
    # a scene that names no unit is labelled in its kind's
    assert "units" not in scene.extra and scene.units == kind_of(scene).units


def test_the_kinds_are_the_scene_formats_robots_registered_once():
    assert [kind.name for kind in ROBOT_KINDS] == list(SCENE_ROBOTS)
    assert len({id(kind) for kind in ROBOT_KINDS}) == len(ROBOT_KINDS)
    assert POINT.simulation_executors == () and POINT.arms == () and not POINT.has_joints
    assert set(FRANKA.simulation_executors) == {"drake", "hil", "franka"} and FRANKA.has_joints


def test_a_scene_no_kind_claims_is_refused_naming_its_file(monkeypatch):
    scene = load_scene(ROOT / "models" / "scenes" / "planar_simple.toml")
    monkeypatch.setattr(Scene, "robot", property(lambda self: "hexapod"))
    with pytest.raises(InputError, match="no robot kind claims it") as err:
        kind_of(scene)
    assert str(err.value).startswith(scene.source) and "'hexapod'" in str(err.value)


def test_a_kind_left_out_of_the_registry_claims_nothing():
    franka = load_scene(ROOT / "models" / "scenes" / "franka_pick_place.toml")
    with pytest.raises(InputError, match=f"^{franka.source}: no robot kind claims it"):
        kind_of(franka, (POINT,))
    with pytest.raises(InputError, match="all claim it"):
        kind_of(franka, (FRANKA, FRANKA))


def test_the_franka_task_is_kept_by_the_scenes_content(tmp_path):
    path = ROOT / "models" / "scenes" / "franka_pick_place.toml"
    scene = load_scene(path)
    copy = tmp_path / "copy.toml"
    copy.write_text(path.read_text())
    assert FRANKA.task(load_scene(copy)) is FRANKA.task(scene)
    moved = tmp_path / "moved.toml"
    moved.write_text(path.read_text().replace("lift_height", "# lift_height", 1))
    assert FRANKA.task(load_scene(moved)) is not FRANKA.task(scene)


def test_the_franka_task_and_model_are_made_once_for_the_check_and_optimiser(monkeypatch):
    pytest.importorskip("pinocchio")
    import models.franka.demos
    import models.franka.executor
    import models.franka.robot
    import models.franka.task
    import planners.joint_space

    validate, load = models.franka.task.franka_task, models.franka.robot.load_panda
    validated, loaded = [], []

    def counted_validate(scene):
        validated.append(scene.source)
        return validate(scene)

    def counted_load(*args):
        loaded.append(args)
        return load(*args)

    for module in (models.franka.task, models.franka.demos, models.franka.executor):
        monkeypatch.setattr(module, "franka_task", counted_validate)
    monkeypatch.setattr(models.franka.robot, "load_panda", counted_load)
    monkeypatch.setattr(planners.joint_space, "_OPTIMISERS", {})
    FRANKA._tasks.clear()
    FRANKA._models.clear()
    scene = load_scene(ROOT / "models" / "scenes" / "franka_pick_place.toml")
    FRANKA.check_scene(scene, "the Franka task")
    executor = FRANKA.check_executor(scene)
    problem, others = FRANKA.optimise_problems(scene, n_starts=1)
    assert validated == [scene.source] and len(loaded) == 1
    task, (model, collision, _) = FRANKA.task(scene), FRANKA.model()
    assert problem.task is task and problem.model is model and others == {}  # type: ignore[attr-defined]
    assert executor.task is task and executor.world.model is model  # type: ignore[attr-defined]
    assert executor.world.collision_model is collision  # type: ignore[attr-defined]


def test_a_franka_scene_handed_to_the_point_robots_problem_or_check_is_refused():
    """The planners' API defaults to a point robot's problem and check: a Franka scene is refused, not planned."""
    from models.point_world import PointWorld
    from planners.generator import cartesian_problems

    path = ROOT / "models" / "scenes" / "franka_pick_place.toml"
    scene = load_scene(path)
    for build, what in ((cartesian_problems, "a Cartesian path problem"), (PointWorld, "check")):
        with pytest.raises(InputError) as err:
            build(scene)
        message = str(err.value)
        assert str(path) in message and what in message and "franka robot" in message, message
    planar = load_scene(ROOT / "models" / "scenes" / "planar_simple.toml")
    cartesian_problems(planar)  # the point robot's own: no refusal
    PointWorld(planar)
