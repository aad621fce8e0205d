"""The arm a run planned for and ran on is part of its identity: another arm's trials are refused.

``--robot fr3`` plans with the FR3's limits and geometry, and ``--executor franka
--robot-ip`` runs on one arm; a resume under the Panda, or on another address, would mix
two robots' trials in one table, so it is refused naming the field and both values.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from negfb import main
from negfb_control.errors import InputError
from negfb_control.runs.config import ExperimentConfig, check_same_run
from negfb_control.settings import SettingError


def _identity(**settings) -> ExperimentConfig:
    return ExperimentConfig(scene_sha256="s" * 64, demos_sha256="d" * 64, **settings)


def test_the_panda_and_a_simulation_leave_config_json_as_before():
    settings = _identity(executor="drake").to_json()
    assert "arm" not in settings and "robot_address" not in settings
    assert "approach" not in _identity(executor="franka", robot_address="172.16.0.2").to_json()


def test_the_fr3_and_its_address_are_written():
    settings = _identity(executor="franka", arm="fr3", robot_address="172.16.0.2").to_json()
    assert settings["arm"] == "fr3" and settings["robot_address"] == "172.16.0.2"


@pytest.mark.parametrize(
    ("settings", "field"),
    [
        ({"robot_address": "172.16.0.2", "executor": "drake"}, "robot_address"),
        ({"arm": ""}, "arm"),
        ({"arm": 3}, "arm"),
        ({"approach": True, "executor": "drake"}, "approach"),
        ({"approach": 1, "executor": "franka"}, "approach"),
    ],
)
def test_a_malformed_arm_setting_is_refused_naming_it(settings, field):
    with pytest.raises(SettingError) as err:
        _identity(**settings)
    assert err.value.setting == field


def test_a_resume_on_another_address_is_refused_naming_both():
    saved = json.loads(
        json.dumps(_identity(executor="franka", arm="fr3", robot_address="172.16.0.2").to_json())
    )
    with pytest.raises(InputError) as err:
        check_same_run(
            saved,
            _identity(executor="franka", arm="fr3", robot_address="172.16.0.3"),
            "run/config.json",
        )
    message = str(err.value)
    assert 'robot_address differs: the run used "172.16.0.2", these settings give "172.16.0.3"' in (
        message
    )


def test_a_resume_with_or_without_approach_is_refused_naming_both():
    """``--approach`` moves the arm to each start where the run without it refused a mismatch."""
    arm = {"executor": "franka", "arm": "fr3", "robot_address": "172.16.0.2"}
    saved = json.loads(json.dumps(_identity(**arm, approach=True).to_json()))
    assert saved["approach"] is True
    with pytest.raises(InputError) as err:
        check_same_run(saved, _identity(**arm), "run/config.json")
    assert (
        "approach differs: the run used true, these settings give false (a start mismatch refused)"
        in str(err.value)
    )
    check_same_run(saved, _identity(**arm, approach=True), "run/config.json")  # the same: resumes


@pytest.mark.slow
def test_a_fr3_run_resumed_for_the_panda_is_refused_and_nothing_changes(tmp_path: Path, capsys):
    """A whole run through the command line: the FR3's one trial, then a resume without ``--robot``."""
    out = tmp_path / "out"
    base = ["feedback", "--task", "franka_pick_place", "--trials", "1", "--cycles", "0"]
    base += ["--quiet", "--out", str(out)]
    assert main([*base, "--robot", "fr3"]) == 0
    assert json.loads((out / "config.json").read_text())["arm"] == "fr3"
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    assert main([*base, "--resume"]) == 2
    err = capsys.readouterr().err
    assert 'arm differs: the run used "fr3", these settings give the Panda' in err, err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
