"""Bad input: one clear line naming the file, field and problem; exit 2; nothing written."""

from __future__ import annotations

import numpy as np
import pytest

from negfb import main
from negfb_control.data import load_demos
from negfb_control.errors import InputError
from negfb_control.scene import load_scene

GOOD_CSV = "demo,t,x,y\n0,0.0,0,0\n0,0.5,1,1\n0,1.0,2,0\n1,0.0,0,0\n1,0.7,1,-1\n1,1.4,2,0\n"
SCENE = """name = "s"\ndim = 2\nstart = [0.0, 0.0]\ngoal = [2.0, 0.0]\ngoal_tolerance = 0.2\nrobot_radius = 0.1\n
[[obstacles]]\nshape = "sphere"\ncenter = [1.0, 0.0]\nradius = {radius}\n"""

CSV_CASES = {
    "nan": ("demo,t,x,y\n0,0.0,0,0\n0,0.5,nan,1\n0,1.0,2,0\n", "NaN"),
    "missing column": ("demo,t,x\n0,0.0,0\n0,1.0,1\n", "field 'y': missing column"),
    "non-monotonic time": ("demo,t,x,y\n0,0.0,0,0\n0,0.5,1,1\n0,0.4,2,0\n", "time must increase"),
    "duplicate time": ("demo,t,x,y\n0,0.0,0,0\n0,0.5,1,1\n0,0.5,2,0\n", "time must increase"),
    "one sample": ("demo,t,x,y\n0,0.0,0,0\n", "at least two samples"),
    "not a number": ("demo,t,x,y\n0,0.0,0,zero\n0,1.0,1,1\n", "not a number"),
    "ragged row": ("demo,t,x,y\n0,0.0,0\n", "has 3 values"),
    "empty": ("", "is empty"),
    "header only": ("demo,t,x,y\n", "no samples"),
}


@pytest.mark.parametrize("case", sorted(CSV_CASES))
def test_bad_csv_is_a_named_input_error(case, tmp_path):
    text, expected = CSV_CASES[case]
    path = tmp_path / "demos.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_demos(path)
    assert expected in str(info.value) and str(path) in str(info.value)


def test_npz_with_pickled_objects_is_refused_unopened(tmp_path):
    path = tmp_path / "demos.npz"
    np.savez(path, x_0=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(InputError, match="without unpickling"):
        load_demos(path)


def test_npz_without_arrays_and_truncated_npz(tmp_path):
    np.savez(tmp_path / "empty.npz", y=np.zeros(3))
    with pytest.raises(InputError, match="x_0"):
        load_demos(tmp_path / "empty.npz")
    good = tmp_path / "good.npz"
    np.savez(good, x_0=np.zeros((5, 2)))
    (tmp_path / "cut.npz").write_bytes(good.read_bytes()[:40])
    with pytest.raises(InputError, match="not a readable NPZ"):
        load_demos(tmp_path / "cut.npz")


def test_dimension_mismatch_between_scene_and_demos(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("demo,t,x,y,z\n0,0,0,0,0\n0,1,1,1,1\n")
    with pytest.raises(InputError, match="3 dimensions but the scene has dim = 2"):
        load_demos(path, n_dims=2)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (SCENE.format(radius=-0.5), "obstacles[0].radius': must be positive"),
        (SCENE.format(radius=0.5).replace('"sphere"', '"torus"'), "unknown shape 'torus'"),
        (
            SCENE.format(radius=0.5).replace("goal = [2.0, 0.0]", "goal = [1.1, 0.0]"),
            "'goal': [1.1, 0.0] is inside an obstacle",
        ),
        (SCENE.format(radius=0.5).replace("dim = 2", "dim = 4"), "'dim': must be 2 or 3"),
        (
            SCENE.format(radius=0.5).replace("start = [0.0, 0.0]", "start = [0.0]"),
            "'start': must have 2 entries",
        ),
        ("name = [", "not valid TOML"),
    ],
)
def test_bad_scene_is_a_named_input_error(text, expected, tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_scene(path)
    assert expected in str(info.value)


def _cli(tmp_path, capsys, *args):
    out = tmp_path / "out"
    code = main(["feedback", *args, "--trials", "1", "--cycles", "1", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    return code, err, out


@pytest.mark.parametrize(
    "case", ["missing demos", "nan demos", "negative radius", "too many demos", "mismatch"]
)
def test_cli_reports_bad_input_in_one_line_and_writes_nothing(case, tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE.format(radius=-1.0 if case == "negative radius" else 0.3))
    demos = tmp_path / "demos.csv"
    demos.write_text(
        {"nan demos": CSV_CASES["nan"][0], "mismatch": "demo,t,x,y,z\n0,0,0,0,0\n0,1,1,1,1\n"}.get(
            case, GOOD_CSV
        )
    )
    args = [
        "--scene",
        str(scene),
        "--demos",
        str(tmp_path / "nope.csv" if case == "missing demos" else demos),
    ]
    if case == "too many demos":
        args += ["--n-demos", "5"]
    code, err, out = _cli(tmp_path, capsys, *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("negfb: error: ")
    assert not out.exists()


def test_cli_refuses_to_overwrite_a_finished_run(tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE.format(radius=0.3))
    demos = tmp_path / "demos.csv"
    demos.write_text(GOOD_CSV)
    args = ["--scene", str(scene), "--demos", str(demos), "--n-demos", "2"]
    assert _cli(tmp_path, capsys, *args)[0] == 0
    before = (tmp_path / "out" / "results.json").read_bytes()
    code, err, _ = _cli(tmp_path, capsys, *args)
    assert code == 2 and "already holds a run" in err
    assert (tmp_path / "out" / "results.json").read_bytes() == before


def test_unknown_option_value_exits_non_zero(capsys):
    with pytest.raises(SystemExit) as info:
        main(["feedback", "--task", "planar_simple", "--method", "magic"])
    assert info.value.code == 2


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--threshold", "150"], "threshold is a percentage"),
        (["--beta", "0"], "beta must be in (0, 1]"),
        (["--cycles", "-1"], "cycles must be non-negative"),
        (["--trials", "0"], "trials must be at least 1"),
        (["--components", "0"], "n_components must be at least 1"),
        (["--resume"], "nothing to resume"),
    ],
)
def test_cli_bad_option_values_are_named(args, expected, tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE.format(radius=0.3))
    demos = tmp_path / "demos.csv"
    demos.write_text(GOOD_CSV)
    out = tmp_path / "out"
    base = [
        "feedback",
        "--scene",
        str(scene),
        "--demos",
        str(demos),
        "--n-demos",
        "2",
        "--out",
        str(out),
        "--quiet",
    ]
    if "--trials" not in args:
        base += ["--trials", "1"]
    if "--cycles" not in args:
        base += ["--cycles", "1"]
    code = main(base + args)
    err = capsys.readouterr().err
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1
    assert not (out / "results.json").exists()


def test_resume_with_other_settings_is_refused(tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE.format(radius=0.3))
    demos = tmp_path / "demos.csv"
    demos.write_text(GOOD_CSV)
    base = [
        "feedback",
        "--scene",
        str(scene),
        "--demos",
        str(demos),
        "--n-demos",
        "2",
        "--trials",
        "1",
        "--out",
        str(tmp_path / "out"),
        "--quiet",
    ]
    assert main(base + ["--cycles", "1"]) == 0
    before = (tmp_path / "out" / "results.json").read_bytes()
    assert main(base + ["--cycles", "2", "--resume"]) == 2
    assert "settings differ" in capsys.readouterr().err
    assert (tmp_path / "out" / "results.json").read_bytes() == before


@pytest.mark.parametrize(
    ("arrays", "expected"),
    [
        ({"x_0": np.zeros(5)}, "must have shape (n_steps, n_dims)"),
        ({"x_0": np.array([["a", "b"], ["c", "d"]])}, "must be numeric"),
        ({"x_0": np.zeros((4, 2)), "t_0": np.array([0.0, 1.0, 1.0, 2.0])}, "time must increase"),
        ({"x_0": np.full((3, 2), np.inf)}, "NaN or infinity"),
    ],
)
def test_bad_npz_arrays(arrays, expected, tmp_path):
    path = tmp_path / "d.npz"
    np.savez(path, **arrays)
    with pytest.raises(InputError, match=expected.replace("(", r"\(").replace(")", r"\)")):
        load_demos(path)


def test_unknown_demonstration_format(tmp_path):
    path = tmp_path / "d.json"
    path.write_text("[]")
    with pytest.raises(InputError, match="unknown demonstrations format"):
        load_demos(path)
