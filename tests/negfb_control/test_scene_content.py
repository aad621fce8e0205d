"""Scene content the generators cannot use is refused by ``load_task``, before anything is written.

Each scene below passed the strict reader (``negfb_control.scene``) and then failed late:
scipy's "x must be strictly increasing" or "could not draw a collision-free demonstration
... in 200 tries" from the bundled planar generator, a ``ValueError`` or a Drake traceback
for the Franka's obstacle names, "could not draw a ... reachable demonstration" for a goal
out of reach, scikit-learn's ``InvalidParameterError`` for ``[policy] reg_covar = -1``.
Now each is one line naming the scene file and the field, exit 2, and ``--out`` is never
created (``load_task`` runs before the first write of every command).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from negfb import main

SCENES = Path(__file__).resolve().parents[2] / "models" / "scenes"
TINY = ["--trials", "1", "--cycles", "0", "--cells", "16", "--quiet"]


def _scene(
    tmp_path: Path, base: str, edits: tuple[tuple[str, str], ...] = (), extra: str = ""
) -> Path:
    text = (SCENES / f"{base}.toml").read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / f"{base}-edited.toml"
    path.write_text(text + extra)
    return path


def _refused(argv: list[str], capsys, *names: str) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("negfb: error: "), lines
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


LID = '\n[[obstacles]]\nname = "lid"\nshape = "box"\ncenter = [5.0, 5.0]\nsize = [1.0, 1.0]\n'
WALL = '\n[[obstacles]]\nname = "wall"\nshape = "box"\ncenter = [7.5, 3.0]\nsize = [0.2, 40.0]\n'

PLANAR = {
    "start = goal": ((("goal = [9.5, 3.0]", "goal = [0.5, 3.0]"),), "", "'goal'", "increasing x"),
    "goal left of the start": (
        (("goal = [9.5, 3.0]", "goal = [-4.0, 3.0]"),),
        "",
        "'goal'",
        "increasing x",
    ),
    "robot radius 2.5": (
        (("robot_radius = 0.15", "robot_radius = 2.5"),),
        "",
        "'demos.stages'",
        "'disk'",
    ),
    "a box over the over route": ((), LID, "'demos.stages'", "'lid'"),
    "a wall across every route": ((), WALL, "'demos.stages'", "'wall'"),
    "hold = 1e12": ((("hold = 1.2 ", "hold = 1e12 "),), "", "'demos.stages[0].x'", "x - hold"),
    "hold = 0": ((("hold = 1.2 ", "hold = 0.0 "),), "", "'demos.stages[0].hold'", "positive"),
    "a stage at x = 50": ((("x = 5.0", "x = 50.0"),), "", "'demos.stages[0].x'", "goal's x"),
}


@pytest.mark.parametrize("case", PLANAR, ids=list(PLANAR))
def test_planar_demos_table_the_generator_cannot_use_is_refused_before_any_write(
    case, tmp_path, capsys
):
    edits, extra, field, problem = PLANAR[case]
    scene = _scene(tmp_path, "planar_simple", edits, extra)
    out = tmp_path / "run"
    _refused(
        ["feedback", "--scene", str(scene), *TINY, "--out", str(out)],
        capsys,
        str(scene),
        field,
        problem,
    )
    assert not out.exists()


def test_slalom_stages_out_of_order_are_refused(tmp_path, capsys):
    text = (SCENES / "planar_slalom.toml").read_text()
    xs = re.findall(r"^x = ([0-9.]+)", text, flags=re.M)
    assert len(xs) >= 2
    text = re.sub(
        r"^x = " + re.escape(xs[1]), "x = " + xs[0], text, count=1, flags=re.M
    )  # stage 1 on stage 0
    scene = tmp_path / "slalom.toml"
    scene.write_text(text)
    out = tmp_path / "pool.csv"
    _refused(
        ["demos", "--scene", str(scene), "--out", str(out)],
        capsys,
        str(scene),
        "'demos.stages[1].x'",
        "stage 0's crossing",
    )
    assert not out.exists()


FRANKA = {
    "equal names": ((('name = "box"', 'name = "table"'),), "'obstacles[1].name'", "unique"),
    "an empty name": ((('name = "box"', 'name = ""'),), "'obstacles[0].name'", "must not be empty"),
    "a goal out of reach": (
        (("goal = [0.5, 0.35, 0.025]", "goal = [1.5, 0.35, 0.025]"),),
        "'goal'",
        "reach",
    ),
    "a start out of reach": (
        (("start = [0.5, -0.35, 0.025]", "start = [0.5, -0.35, 1.5]"),),
        "'start'",
        "reach",
    ),
}


@pytest.mark.parametrize("case", FRANKA, ids=list(FRANKA))
def test_franka_scene_content_is_refused_before_any_write(case, tmp_path, capsys):
    edits, field, problem = FRANKA[case]
    scene = _scene(tmp_path, "franka_pick_place", edits)
    out = tmp_path / "run"
    _refused(
        ["feedback", "--scene", str(scene), *TINY, "--executor", "drake", "--out", str(out)],
        capsys,
        str(scene),
        field,
        problem,
    )
    assert not out.exists()


@pytest.mark.parametrize("setting", ["reg_covar = -1.0", "max_iter = 0"])
def test_policy_table_out_of_range_names_the_scene_and_the_field(setting, tmp_path, capsys):
    scene = _scene(tmp_path, "planar_simple", extra=f"\n[policy]\n{setting}\n")
    out = tmp_path / "run"
    key = setting.split()[0]
    _refused(
        ["feedback", "--scene", str(scene), *TINY, "--out", str(out)],
        capsys,
        str(scene),
        f"'policy.{key}'",
    )
    assert not out.exists()


def _csv(path: Path, paths: list[np.ndarray]) -> Path:
    rows = ["demo,t,x,y"]
    t = np.linspace(0.0, 1.0, len(paths[0]))
    for k, x in enumerate(paths):
        rows += [
            f"{k},{float(a)!r},{float(b)!r},{float(c)!r}" for a, (b, c) in zip(t, x, strict=True)
        ]
    path.write_text("\n".join(rows) + "\n")
    return path


def _straight(offset: float) -> np.ndarray:
    s = np.linspace(0.0, 1.0, 40)
    return np.column_stack([0.5 + 9.0 * s, 3.0 + offset * np.sin(np.pi * s)])


def test_demonstrations_that_all_collide_give_one_note_and_the_run_goes_on(tmp_path, capsys):
    demos = _csv(
        tmp_path / "through.csv", [_straight(0.0), _straight(0.1)]
    )  # straight through the disk
    capsys.readouterr()
    assert main(["feedback", "--task", "planar_simple", "--demos", str(demos), *TINY]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    notes = [line for line in err if "collides" in line]
    assert len(notes) == 1 and notes[0].startswith(
        "negfb: note: every one of the 2 demonstrations"
    ), err
    assert str(demos) in notes[0] and "'disk'" in notes[0]


def test_no_note_when_one_demonstration_is_free(tmp_path, capsys):
    demos = _csv(
        tmp_path / "mixed.csv", [_straight(0.0), _straight(2.5)]
    )  # the second passes over the disk
    capsys.readouterr()
    assert main(["feedback", "--task", "planar_simple", "--demos", str(demos), *TINY]) == 0
    assert "collides" not in capsys.readouterr().err
