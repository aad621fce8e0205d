"""``--executor franka`` and ``--robot``: what is refused before anything connects or moves."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from negfb_control.errors import InputError

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def franka_scene():
    from negfb.wiring import load_task

    return load_task("franka_pick_place", None, None, 0)[0]


def test_the_franka_executor_needs_the_fr3_and_an_explicit_address(franka_scene):
    from negfb.wiring import EXECUTORS, ROBOTS, make_executor

    assert "franka" in EXECUTORS and ROBOTS == ("panda", "fr3")
    with pytest.raises(InputError, match="only the FR3") as err:
        make_executor("franka", franka_scene, robot_ip="127.0.0.1")
    assert str(err.value).startswith("--robot:")
    with pytest.raises(InputError, match="no default") as err:
        make_executor("franka", franka_scene, robot="fr3")
    assert str(err.value).startswith("--robot-ip:")
    with pytest.raises(InputError, match="only the franka executor"):
        make_executor("drake", franka_scene, robot_ip="127.0.0.1")
    with pytest.raises(InputError, match="simulates the Panda"):
        make_executor("drake", franka_scene, robot="fr3")
    with pytest.raises(InputError, match="judge"):
        make_executor("franka", franka_scene, judge="human", robot="fr3", robot_ip="127.0.0.1")
    factory = make_executor("franka", franka_scene, robot="fr3", robot_ip="127.0.0.1")
    assert factory.func.__name__ == "_franka_executor"  # built, not connected: nothing listens
    assert factory.args[-1] is False  # no approach unless asked


def test_only_the_franka_executor_takes_the_approach(franka_scene):
    from negfb.wiring import make_executor

    for name in ("check", "drake", "hil"):
        with pytest.raises(InputError, match=f"only the franka executor .* not {name}") as err:
            make_executor(name, franka_scene, approach=True)
        assert str(err.value).startswith("--approach:")
    factory = make_executor(
        "franka", franka_scene, robot="fr3", robot_ip="127.0.0.1", approach=True
    )
    assert factory.func.__name__ == "_franka_executor" and factory.args[-1] is True


def test_point_robots_have_no_arm_to_choose():
    from negfb.wiring import load_task, make_executor

    planar = load_task("planar_simple", None, None, 0)[0]
    with pytest.raises(InputError, match="point robots have none"):
        make_executor("check", planar, robot="fr3")
    with pytest.raises(InputError, match="Franka task only"):
        make_executor("franka", planar, robot="fr3", robot_ip="127.0.0.1")


def test_the_link_settings_are_checked():
    pytest.importorskip("pydrake")
    from sims.franka_link import FrankaLinkConfig

    for bad in ("", "   "):
        with pytest.raises(ValueError, match="robot_ip"):
            FrankaLinkConfig(bad)
    with pytest.raises(ValueError, match="Panda needs libfranka 0.9"):
        FrankaLinkConfig("127.0.0.1", robot="panda")
    with pytest.raises(ValueError, match="start_tolerance"):
        FrankaLinkConfig("127.0.0.1", start_tolerance=0)
    # a robot away from the plan's start is refused, not moved there, unless asked
    assert FrankaLinkConfig("127.0.0.1").approach is False


@pytest.mark.parametrize(
    ("options", "error"),
    [
        (
            ["--executor", "franka", "--robot", "fr3"],
            "--robot-ip: the franka executor moves a real arm: give its address explicitly "
            "(there is no default)",
        ),
        (
            ["--executor", "check", "--approach"],
            "--approach: only the franka executor moves an arm to a start, not check",
        ),
    ],
    ids=["no-address", "approach-without-franka"],
)
def test_the_command_line_refuses_in_one_line_before_writing(tmp_path, options, error):
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "negfb", "feedback", "--task", "franka_pick_place"]
        + options
        + ["--trials", "1", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [f"negfb: error: {error}"]
    assert not out.exists()


def test_the_check_executor_runs_on_the_fr3(franka_scene, tmp_path):
    """``--robot fr3 --executor check``: the FR3's world and limits judge a plan."""
    pytest.importorskip("franky_sim", reason="the FR3's description comes with the [robot] extra")
    import numpy as np

    from models.franka.task import franka_task
    from negfb.wiring import make_executor
    from negfb_control.data import Trajectory
    from negfb_control.interfaces import Plan

    ex = make_executor("check", franka_scene, robot="fr3")()
    assert ex.world.model.names[1] == "fr3_joint1"
    task = franka_task(franka_scene)
    s = np.linspace(0.0, 1.0, 40)
    out = ex.execute(Plan(Trajectory(s, task.pick + s[:, None] * (task.place - task.pick))))
    assert out.status == "collision" and out.where["obstacle"] == "box"
