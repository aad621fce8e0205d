"""The franka_pick_place scene file and its [franka] table; bad input is an InputError."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.franka.task import FRANKA_SCENE, franka_task, load_franka_task
from negfb_control.errors import InputError
from negfb_control.scene import parse_scene


def _raw():
    return tomllib.loads(FRANKA_SCENE.read_text())


def test_bundled_scene():
    scene, task = load_franka_task()
    assert scene.dim == 3 and scene.name == "franka_pick_place"
    names = {o.name for o in scene.obstacles}
    assert names == {"box", "table"}
    assert_allclose(task.pick, scene.start)
    assert_allclose(task.R_WT, np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    assert set(task.behaviours) == {"left", "right", "over"}
    # the cube rests on the table at pick and place
    assert task.pick[2] == pytest.approx(task.table_height + task.cube_size / 2)


def test_box_is_a_third_of_the_way_and_blocks_the_straight_line():
    scene, task = load_franka_task()
    box = next(o for o in scene.obstacles if o.name == "box")
    frac = np.dot(box.center - task.pick, task.place - task.pick) / np.sum(
        (task.place - task.pick) ** 2
    )
    assert frac == pytest.approx(1 / 3, abs=0.01)
    line = np.linspace(task.pick, task.place, 200)
    assert box.distance(line).min() < 0


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda r: r["franka"].pop("cube_size"), "franka.cube_size"),
        (lambda r: r["franka"].__setitem__("grasp_rpy", [0, 0]), "franka.grasp_rpy"),
        (lambda r: r["franka"].__setitem__("finger_opening", 0.2), "franka.finger_opening"),
        (
            lambda r: r["franka"]["behaviours"].__setitem__("left", [[0, 0]]),
            "franka.behaviours.left[0]",
        ),
        (lambda r: r.pop("franka"), "franka"),
    ],
)
def test_bad_franka_table(edit, field):
    """Refused when the scene is read (types, lengths) or when the task is made of it (ranges)."""
    raw = copy.deepcopy(_raw())
    edit(raw)
    with pytest.raises(InputError) as err:
        franka_task(parse_scene(raw, source="test.toml"))
    assert err.value.field == field


def test_unknown_obstacle_shape_in_the_file_is_an_input_error():
    raw = copy.deepcopy(_raw())
    raw["obstacles"][0]["shape"] = "cone"
    with pytest.raises(InputError, match="unknown shape 'cone'"):
        parse_scene(raw, source="test.toml")
