"""A robot arm's run defaults, and the per-cycle count of how its plans were executed.

The Franka's obvious command (``--task franka_pick_place --executor drake``) must simulate
and learn: its defaults are the ``optimise`` generator and three demonstrations, while the
point robots keep theirs. The table and ``results.json`` say, per cycle, how many plans
were simulated, stopped by the pre-check, refused for the arm's limits, or had no plan.
"""

from __future__ import annotations

import argparse

import pytest

from negfb.feedback_cmd import generator_from_args, n_demos_from_args
from negfb.wiring import ARM_RUN_DEFAULTS, POINT_RUN_DEFAULTS, task_scene_path
from negfb_control.feedback import CycleRecord
from negfb_control.runs.config import ExperimentConfig
from negfb_control.runs.summary import execution_kind, execution_note, format_table, summarise
from negfb_control.scene import load_scene


def _args(**given) -> argparse.Namespace:
    base = {"generator": None, "n_demos": None, "demos": None}
    return argparse.Namespace(**{**base, **given})


@pytest.mark.parametrize(
    "task, expected",
    [
        ("franka_pick_place", ARM_RUN_DEFAULTS),
        ("planar_simple", POINT_RUN_DEFAULTS),
        ("planar_slalom", POINT_RUN_DEFAULTS),
    ],
)
def test_each_robot_takes_its_own_defaults_and_options_given_win(task, expected):
    scene = load_scene(task_scene_path(task))
    assert generator_from_args(_args(), scene) == expected["generator"]
    assert n_demos_from_args(_args(), 30, scene) == expected["n_demos"]
    assert generator_from_args(_args(generator="sample"), scene) == "sample"
    assert n_demos_from_args(_args(n_demos=4), 30, scene) == 4
    assert n_demos_from_args(_args(demos="mine.csv"), 7, scene) == 7  # a user's file is used whole


def test_the_arm_defaults_are_the_optimiser_and_three_demonstrations():
    assert ARM_RUN_DEFAULTS == {"generator": "optimise", "n_demos": 3}
    assert POINT_RUN_DEFAULTS == {"generator": "sample", "n_demos": 2}


def _record(cycle: int, outcome: str, drake: str | None) -> CycleRecord:
    details = {} if drake is None else {"drake": drake}
    return CycleRecord(
        cycle, "poe", outcome, {}, 0.0, {}, 10, {}, {"status": "ok"}, {}, details, trial=0
    )


def test_execution_kinds_from_the_records():
    assert execution_kind(_record(0, "collision", "simulated")) == "simulated"
    assert execution_kind(_record(0, "collision", "hil")) == "simulated"
    assert execution_kind(_record(0, "collision", "skipped")) == "precheck"
    assert execution_kind(_record(0, "execution_failed", "refused")) == "limits"
    assert execution_kind(_record(0, "execution_failed", "not run")) == "no_plan"
    assert execution_kind(_record(0, "generator_failed", None)) == "no_plan"
    assert execution_kind(_record(0, "collision", None)) is None  # the FCL or point check alone


def test_the_summary_and_table_count_each_cycles_plans():
    config = ExperimentConfig(trials=2, cycles=1)
    per_trial = [
        [_record(0, "collision", "simulated"), _record(1, "success", "simulated")],
        [_record(0, "collision", "skipped"), _record(1, "execution_failed", "refused")],
    ]
    results = summarise(config, per_trial)
    assert results["execution"] == [
        {"simulated": 1, "precheck": 1, "limits": 0, "no_plan": 0},
        {"simulated": 1, "precheck": 0, "limits": 1, "no_plan": 0},
    ]
    table = format_table(results)
    assert (
        "| plans simulated | 1 | 1 |" in table and "| stopped by the pre-check | 1 | 0 |" in table
    )
    assert "| refused for the arm's limits | 0 | 1 |" in table and "| no plan | 0 | 0 |" in table
    assert execution_note(results) is None


def test_a_run_that_simulated_nothing_says_so_and_a_check_run_has_no_counts():
    config = ExperimentConfig(trials=2, cycles=0)
    none = summarise(
        config, [[_record(0, "collision", "skipped")], [_record(0, "execution_failed", "refused")]]
    )
    assert execution_note(none) == (
        "no plan of this run was simulated (1 stopped by the FCL pre-check, "
        "1 refused for the arm's limits)"
    )
    checked = summarise(config, [[_record(0, "collision", None)], [_record(0, "success", None)]])
    assert "execution" not in checked and execution_note(checked) is None
    assert "plans simulated" not in format_table(checked)
