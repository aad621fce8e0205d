"""Scene files read strictly: unknown keys, wrong types and sizes are named errors; [policy] is honoured."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from models.scene_family import scene_toml
from negfb import build_parser, main
from negfb.feedback_cmd import policy_config_from_args
from negfb.wiring import scene_policy_config, task_scene_path
from negfb_control.errors import InputError
from negfb_control.policies import PolicyConfig
from negfb_control.scene import MAX_FILE_BYTES, MAX_OBSTACLES, load_scene

BASE = """name = "s"
dim = 2
start = [0.0, 0.0]
goal = [2.0, 0.0]
goal_tolerance = 0.2
robot_radius = 0.1

[[obstacles]]
shape = "sphere"
center = [1.0, 0.0]
radius = 0.3

[[obstacles]]
shape = "box"
center = [1.0, 3.0]
size = [0.2, 0.2]

[[obstacles]]
shape = "cylinder"
center = [1.0, -3.0]
radius = 0.2
"""
GOOD_CSV = "demo,t,x,y\n0,0.0,0,0\n0,0.5,1,1\n0,1.0,2,0\n1,0.0,0,0\n1,0.7,1,-1\n1,1.4,2,0\n"
OBSTACLE = '\n[[obstacles]]\nshape = "sphere"\ncenter = [9.0, 9.0]\nradius = 0.1\n'
SCENE_POLICY = {
    "n_components": 3,
    "n_cells": 16,
    "threshold": 30.0,
    "selection": "central",
    "readout": "mixture",
    "mask_cells": 10,
    "beta": 0.5,
    "avoid_reach": 0.8,
    "avoid_components": 2,
    "avoid_floor": 0.1,
}


def _policy_table(settings: dict) -> str:
    return "\n[policy]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in settings.items())


def _write(tmp_path, text: str):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    return path


def _refused(tmp_path, text: str) -> InputError:
    """The error of reading ``text`` as a scene file: it names the file and fits on one line."""
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as info:
        scene_policy_config(load_scene(path))
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    return info.value


# --------------------------------------------------------------------------- 1: typos

TYPOS = {
    "misspelt robot_radius": (
        BASE.replace("robot_radius", "robot_raduis"),
        "robot_raduis",
        "did you mean robot_radius?",
    ),
    "singular [[obstacle]]": (
        BASE + OBSTACLE.replace("[[obstacles]]", "[[obstacle]]"),
        "obstacle",
        "did you mean obstacles?",
    ),
    "obstacle rotation": (BASE + "rotation = 45\n", "obstacles[2].rotation", "unknown key"),
    "radius of a box": (
        BASE.replace("size = [0.2, 0.2]", "size = [0.2, 0.2]\nradius = 1.0"),
        "obstacles[1].radius",
        "a 2-D box has no radius",
    ),
    "height of a 2-D cylinder": (
        BASE + "height = 1.0\n",
        "obstacles[2].height",
        "a 2-D cylinder has no height",
    ),
    "unknown table": (BASE + "\n[robot]\nmass = 1.0\n", "robot", "unknown key"),
    "franka typo": (
        BASE + "\n[franka]\ncube_sise = 0.05\n",
        "franka.cube_sise",
        "did you mean cube_size?",
    ),
    "demos stage typo": (
        BASE + '\n[demos]\n[[demos.stages]]\nx = 1.0\ngap = [1.0]\nlabels = ["a"]\n',
        "demos.stages[0].gap",
        "did you mean gaps?",
    ),
    "generated typo": (
        BASE + '\n[generated]\nkinds = "point2d"\n',
        "generated.kinds",
        "did you mean kind?",
    ),
    "policy typo": (
        BASE + _policy_table({"n_componets": 3}),
        "policy.n_componets",
        "did you mean n_components?",
    ),
    "key with a newline": (
        BASE + '"rot\\nation" = 1\n',
        'obstacles[2]."rot\\nation"',
        "unknown key",
    ),
}


@pytest.mark.parametrize("case", sorted(TYPOS))
def test_unknown_keys_are_refused_naming_the_dotted_field(case, tmp_path):
    text, field, problem = TYPOS[case]
    error = _refused(tmp_path, text)
    assert error.field == field and problem in error.problem


@pytest.mark.parametrize("task", ["planar_simple", "planar_slalom", "franka_pick_place"])
def test_bundled_scenes_and_their_written_copies_are_accepted(task, tmp_path):
    scene = load_scene(task_scene_path(task))
    assert scene_policy_config(scene) == PolicyConfig()
    copy = load_scene(
        _write(tmp_path, scene_toml(scene))
    )  # what models.scene_family writes reads back
    assert copy.extra == scene.extra and len(copy.obstacles) == len(scene.obstacles)


# --------------------------------------------------------------------------- 2: types, ranges, sizes

DEEP = "a = " + "[" * 3000 + "]" * 3000 + "\n"
BAD_VALUES = {
    "float dim": (
        BASE.replace("dim = 2", "dim = 2.0"),
        "dim",
        "must be 2 or 3 (an integer), got 2.0",
    ),
    "bool dim": (BASE.replace("dim = 2", "dim = true"), "dim", "must be 2 or 3"),
    "bool tolerance": (
        BASE.replace("goal_tolerance = 0.2", "goal_tolerance = true"),
        "goal_tolerance",
        "must be a number, got True",
    ),
    "bool coordinate": (
        BASE.replace("start = [0.0, 0.0]", "start = [false, 0.0]"),
        "start[0]",
        "must be a number",
    ),
    "400-digit radius": (
        BASE.replace("robot_radius = 0.1", "robot_radius = " + "9" * 400),
        "robot_radius",
        "at most 1e+12 in magnitude",
    ),
    "NaN coordinate": (
        BASE.replace("center = [1.0, 3.0]", "center = [nan, 3.0]"),
        "obstacles[1].center[0]",
        "must be finite",
    ),
    "infinite goal": (
        BASE.replace("goal = [2.0, 0.0]", "goal = [inf, 0.0]"),
        "goal[0]",
        "must be finite",
    ),
    "zero radius": (
        BASE.replace("radius = 0.3", "radius = 0"),
        "obstacles[0].radius",
        "must be positive",
    ),
    "negative size": (
        BASE.replace("size = [0.2, 0.2]", "size = [0.2, -0.2]"),
        "obstacles[1].size[1]",
        "must be positive",
    ),
    "negative robot radius": (
        BASE.replace("robot_radius = 0.1", "robot_radius = -0.1"),
        "robot_radius",
        "must be non-negative",
    ),
    "3-vector in 2-D": (
        BASE.replace("goal = [2.0, 0.0]", "goal = [2.0, 0.0, 1.0]"),
        "goal",
        "must have 2 entries (dim = 2), got 3",
    ),
    "long name": (
        BASE.replace('name = "s"', f'name = "{"x" * 300}"'),
        "name",
        "at most 256 characters",
    ),
    "control character in a name": (
        BASE.replace('name = "s"', 'name = "a\\u0007b"'),
        "name",
        "printable",
    ),
    "too many obstacles": (
        BASE + OBSTACLE * MAX_OBSTACLES,
        "obstacles",
        f"at most {MAX_OBSTACLES} obstacles",
    ),
    "franka float n_samples": (
        BASE + "\n[franka]\nn_samples = 100.0\n",
        "franka.n_samples",
        "must be an integer",
    ),
    "franka rpy of 2": (
        BASE + "\n[franka]\ngrasp_rpy = [0.0, 0.0]\n",
        "franka.grasp_rpy",
        "must have 3 entries",
    ),
    "demos labels and gaps": (
        BASE + '\n[demos]\n[[demos.stages]]\nx = 1.0\ngaps = [1.0, 2.0]\nlabels = ["a"]\n',
        "demos.stages[0].labels",
        "must name each of the 2 gaps",
    ),
    "demos routes": (
        BASE + "\n[demos]\n" + "[[demos.stages]]\nx = 1.0\ngaps = [1.0, 2.0, 3.0, 4.0]\n"
        'labels = ["a", "b", "c", "d"]\n' * 5,
        "demos.stages",
        "1024 routes",
    ),
    "policy not a table": (
        BASE.replace('name = "s"', 'name = "s"\npolicy = 3'),
        "policy",
        "must be a table",
    ),
    "policy string for an int": (
        BASE + _policy_table({"n_components": "8"}),
        "policy.n_components",
        "must be an integer, got '8'",
    ),
    "policy bool for an int": (
        BASE + _policy_table({"n_components": True}),
        "policy.n_components",
        "must be an integer, got True",
    ),
    "policy float for an int": (
        BASE + _policy_table({"n_cells": 16.0}),
        "policy.n_cells",
        "must be an integer",
    ),
    "policy negative beta": (
        BASE + _policy_table({"beta": -1}),
        "policy.beta",
        "beta must be in (0, 1]",
    ),
    "policy threshold 150": (
        BASE + _policy_table({"threshold": 150}),
        "policy.threshold",
        "a percentage in [0, 100]",
    ),
    "policy unknown selection": (
        BASE + _policy_table({"selection": "manual!"}),
        "policy.selection",
        "selection must be one of",
    ),
    "policy infinite reach": (
        BASE + _policy_table({"avoid_reach": "inf"}).replace('"inf"', "inf"),
        "policy.avoid_reach",
        "must be finite",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_VALUES))
def test_wrong_types_ranges_and_sizes_are_named(case, tmp_path):
    text, field, problem = BAD_VALUES[case]
    error = _refused(tmp_path, text)
    assert error.field == field and problem in error.problem


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        (DEEP, "nested too deep"),
        ("a = " + "{b = " * 3000 + "1" + "}" * 3000 + "\n", "nested too deep"),
        ("name = " + "1" * 5000 + "\n", "not valid TOML"),
        ("# padding\n" * (MAX_FILE_BYTES // 10 + 1), f"a scene file is at most {MAX_FILE_BYTES}"),
    ],
)
def test_files_that_break_the_toml_reader_are_refused(text, problem, tmp_path):
    error = _refused(tmp_path, text)
    assert error.field is None and problem in error.problem


def test_an_integer_setting_of_a_float_field_reads_as_a_float(tmp_path):
    config = scene_policy_config(
        load_scene(_write(tmp_path, BASE + _policy_table({"beta": 1, "threshold": 40})))
    )
    assert config == replace(PolicyConfig(), threshold=40.0) and isinstance(config.beta, float)


# --------------------------------------------------------------------------- 3: [policy] precedence


def _policy_from_command_line(tmp_path, settings: dict, *options: str) -> PolicyConfig:
    path = _write(tmp_path, BASE + (_policy_table(settings) if settings else ""))
    args = build_parser().parse_args(["feedback", "--scene", str(path), *options])
    return policy_config_from_args(args, load_scene(path))


def test_every_scene_policy_setting_is_honoured_when_no_option_is_given(tmp_path):
    assert _policy_from_command_line(tmp_path, SCENE_POLICY) == PolicyConfig(**SCENE_POLICY)


def test_options_given_override_the_scene_and_only_those(tmp_path):
    config = _policy_from_command_line(
        tmp_path,
        SCENE_POLICY,
        "--components",
        "5",
        "--selection",
        "mask",
        "--beta",
        "0.9",
        "--cells",
        "20",
    )
    assert config == PolicyConfig(
        **dict(SCENE_POLICY, n_components=5, selection="mask", beta=0.9, n_cells=20)
    )


def test_no_table_and_no_option_give_the_defaults(tmp_path):
    assert _policy_from_command_line(tmp_path, {}) == PolicyConfig()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--threshold", "150"], "--threshold: threshold is a percentage in [0, 100]"),
        (["--avoid-reach", "inf"], "--avoid-reach: avoid_reach must be finite, got inf"),
        (["--mask-cells", "1"], "--mask-cells: mask_cells must be at least 2"),
    ],
)
def test_a_bad_policy_option_is_named(options, message, tmp_path):
    with pytest.raises(InputError) as info:
        _policy_from_command_line(tmp_path, SCENE_POLICY, *options)
    assert str(info.value) == message


def test_a_run_records_the_scene_policy(tmp_path, capsys):
    scene = _write(tmp_path, BASE + _policy_table(SCENE_POLICY))
    (tmp_path / "demos.csv").write_text(GOOD_CSV)
    out = tmp_path / "out"
    assert (
        main(
            [
                "feedback",
                "--scene",
                str(scene),
                "--demos",
                str(tmp_path / "demos.csv"),
                "--n-demos",
                "2",
                "--trials",
                "1",
                "--cycles",
                "1",
                "--beta",
                "0.7",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    assert "selection central" in capsys.readouterr().out
    recorded = json.loads((out / "config.json").read_text())["policy"]
    assert {k: recorded[k] for k in SCENE_POLICY} == dict(SCENE_POLICY, beta=0.7)


# --------------------------------------------------------------------------- 4: nothing written


def _franka_scene(edit: tuple[str, str]) -> str:
    text = task_scene_path("franka_pick_place").read_text()
    assert edit[0] in text
    return text.replace(*edit)


@pytest.mark.parametrize("case", ["typo", "policy", "franka range", "franka type"])
def test_a_bad_scene_is_refused_before_the_run_folder_exists(case, tmp_path, capsys):
    text = {
        "typo": BASE.replace("robot_radius", "robot_raduis"),
        "policy": BASE + _policy_table({"beta": -1}),
        "franka range": _franka_scene(("finger_opening = 0.025", "finger_opening = 0.2")),
        "franka type": _franka_scene(("n_samples = 100", "n_samples = true")),
    }[case]
    scene = _write(tmp_path, text)
    demos = tmp_path / "demos.csv"
    demos.write_text(
        GOOD_CSV
        if case in ("typo", "policy")
        else "demo,t,x,y,z\n0,0,0.5,-0.35,0.025\n0,1,0.5,0.35,0.025\n"
    )
    out = tmp_path / "out"
    code = main(
        [
            "feedback",
            "--scene",
            str(scene),
            "--demos",
            str(demos),
            "--n-demos",
            "1",
            "--trials",
            "1",
            "--cycles",
            "1",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith(f"negfb: error: {scene}: field ")
    assert not out.exists()
