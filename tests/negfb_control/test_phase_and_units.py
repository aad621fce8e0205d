"""Time stamps are not phases, and demonstrations must be in the scene's units.

A trajectory given seconds as phases, or demonstrations in metres for a scene in
centimetres, used to learn a silently wrong policy; both are now refused with a message
saying what to do.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from negfb import main
from negfb.wiring import load_task, task_scene_path
from negfb_control import Trajectory
from negfb_control.data import DemoSet, load_demos, save_demos
from negfb_control.errors import InputError
from negfb_control.scene import UNIT_TOLERANCE, check_units, load_scene, parse_scene

SECONDS = np.linspace(0.0, 5.0, 50)
PATH = np.column_stack([np.linspace(0.0, 2.0, 50), np.sin(np.linspace(0.0, 3.0, 50))])


def test_seconds_given_as_phases_are_refused_with_the_way_out():
    with pytest.raises(InputError, match=r"looks like seconds: use Trajectory\.from_times\(t, x\)"):
        Trajectory(SECONDS, PATH)


@pytest.mark.parametrize(
    ("t", "expected"),
    [
        (np.r_[0.0, 0.5, 0.4, 1.0], "must not decrease"),
        (np.r_[0.0, np.nan, 0.5, 1.0], "NaN"),
        (np.r_[-0.1, 0.2, 0.5, 1.0], "below 0"),
    ],
)
def test_phases_must_be_finite_non_decreasing_and_in_the_unit_interval(t, expected):
    with pytest.raises(InputError, match=expected):
        Trajectory(t, np.zeros((4, 2)))


def test_phases_may_repeat_and_a_trajectory_may_be_empty():
    assert Trajectory(np.r_[0.0, 0.5, 0.5, 1.0], np.zeros((4, 2))).n_steps == 4
    assert Trajectory(np.zeros(0), np.zeros((0, 2))).n_steps == 0


def test_from_times_normalises_exactly_as_the_file_reader(tmp_path):
    stamps = 3.0 + SECONDS**1.5  # an offset, and uneven steps
    path = tmp_path / "demos.csv"
    save_demos(DemoSet((Trajectory(np.linspace(0.0, 1.0, 50), PATH),)), path, times=[stamps])
    from_file = load_demos(path).demos[0]
    from_api = Trajectory.from_times(stamps, PATH, label="a")
    assert from_api.t[0] == 0.0 and from_api.t[-1] == 1.0
    np.testing.assert_array_equal(from_api.t, from_file.t)
    assert from_api.label == "a"


@pytest.mark.parametrize(
    ("t", "expected"),
    [
        (np.r_[0.0, 1.0, 1.0, 2.0], "time must increase strictly"),
        (np.r_[0.0, 1.0, np.inf, 2.0], "NaN or infinity"),
        (np.r_[-1e308, -5e307, 5e307, 1e308], None),  # a huge span still gives finite phases
    ],
)
def test_from_times_has_the_readers_checks(t, expected):
    if expected is None:
        assert np.all(np.isfinite(Trajectory.from_times(t, np.zeros((4, 2))).t))
    else:
        with pytest.raises(InputError, match=expected):
            Trajectory.from_times(t, np.zeros((4, 2)))


# planar_simple in centimetres
SCENE_CM = {
    "name": "simple_cm",
    "dim": 2,
    "start": [50.0, 300.0],
    "goal": [950.0, 300.0],
    "goal_tolerance": 40.0,
    "robot_radius": 15.0,
    "obstacles": [{"shape": "sphere", "center": [500.0, 300.0], "radius": 100.0}],
}
SCENE_TOML = """name = "simple_cm"\ndim = 2\nstart = [50.0, 300.0]\ngoal = [950.0, 300.0]\ngoal_tolerance = 40.0
robot_radius = 15.0\n[[obstacles]]\nshape = "sphere"\ncenter = [500.0, 300.0]\nradius = 100.0\n"""


def _demos_in_metres() -> DemoSet:
    _, pool, _ = load_task("planar_simple", None, None, seed=0)
    return pool


def test_demonstrations_in_metres_for_a_scene_in_centimetres_are_refused():
    with pytest.raises(InputError) as info:
        check_units(parse_scene(SCENE_CM, "scene_cm.toml"), _demos_in_metres())
    message = str(info.value)
    assert "multiply them by 100" in message and "start-to-goal distance 900" in message


def test_the_command_line_refuses_them_naming_the_file(tmp_path, capsys):
    scene_file, demos_file = tmp_path / "scene_cm.toml", tmp_path / "demos_m.csv"
    scene_file.write_text(SCENE_TOML)
    save_demos(_demos_in_metres(), demos_file)
    with pytest.raises(
        InputError,
        match="^" + re.escape(f"{demos_file}: demonstration 0 ends 986 from the scene's goal"),
    ):
        load_task(None, str(scene_file), str(demos_file), seed=0)
    assert (
        main(
            [
                "feedback",
                "--scene",
                str(scene_file),
                "--demos",
                str(demos_file),
                "--out",
                str(tmp_path / "run"),
                "--trials",
                "1",
                "--cycles",
                "0",
                "--quiet",
            ]
        )
        == 2
    )
    assert "multiply them by 100" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("factor", "named"), [(0.01, "100"), (1000.0, "0.001"), (1 / 2.54, "2.54"), (0.1, "10")]
)
def test_the_likely_unit_factor_is_named(factor, named):
    scene = load_scene(task_scene_path("planar_simple"))
    pool = _demos_in_metres()
    scaled = DemoSet(tuple(Trajectory(d.t, d.x * factor) for d in pool.demos), "scaled.csv")
    with pytest.raises(InputError, match=f"multiply them by {named}\\)"):
        check_units(scene, scaled)


def test_demonstrations_in_another_frame_are_named_as_such():
    scene = parse_scene(SCENE_CM, "scene_cm.toml")
    shifted = DemoSet(
        tuple(Trajectory(d.t, 100.0 * d.x + [0.0, 500.0]) for d in _demos_in_metres().demos),
        "f.csv",
    )
    with pytest.raises(InputError, match="another frame"):
        check_units(scene, shifted)


def test_the_tolerance_leaves_demonstrations_a_little_off_alone():
    pool = _demos_in_metres()
    scene = parse_scene(dict(SCENE_CM, start=[0.5, 3.0], goal=[9.5, 3.0], obstacles=[]), "s.toml")
    off = 0.9 * UNIT_TOLERANCE * 9.0
    check_units(
        scene, DemoSet(tuple(Trajectory(d.t, d.x + [0.0, off]) for d in pool.demos), "off.csv")
    )
    with pytest.raises(InputError):
        check_units(
            scene,
            DemoSet(tuple(Trajectory(d.t, d.x + [0.0, off / 0.8]) for d in pool.demos), "off.csv"),
        )


@pytest.mark.parametrize("task", ["planar_simple", "planar_slalom"])
def test_bundled_tasks_pass(task):
    scene, pool, _ = load_task(task, None, None, seed=3)  # load_task runs the check
    check_units(scene, pool)


@pytest.mark.parametrize("kind", ["point2d", "point3d", "gates2d", "franka"])
def test_generated_scenes_pass_in_every_unit(kind, tmp_path):
    from models.scene_family import family_seeds, make_case, write_case

    for seed in family_seeds("test", 3):
        case = make_case(kind, seed)
        scene_file, demos_file = write_case(case, tmp_path / str(seed))
        load_task(None, str(scene_file), str(demos_file), seed=0)
