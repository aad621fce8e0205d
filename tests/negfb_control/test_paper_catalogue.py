"""The paper's catalogue: run folder names stay what finished runs were written under, the
figures read only runs the catalogue lists, and each figure's arithmetic on known results."""

from __future__ import annotations

import pytest

from negfb.paper_catalogue import (
    GROUPS,
    METHOD_NAMES,
    PAPER_FIGURES,
    Group,
    RunSpec,
    method_label,
    run_name,
)
from negfb_control.feedback import CycleRecord
from negfb_control.policies import METHODS

#: The run folders ``negfb experiment`` has written since the groups were first named; a
#: change here orphans finished runs (``--resume`` would start them again).
FOLDERS = {
    "simple_methods": " ".join(
        f"{m}_{n}_demos"
        for n in (2, 4, 6, 8)
        for m in ("PoE", "MoE", "neg_weighting", "no_feedback", "TLFSD")
        if m != "TLFSD" or n == 2
    ),
    "simple_selection": "no_selection central mask_10_pct mask_25_pct mask_50_pct mask_75_pct",
    "simple_optimise_methods": "PoE MoE neg_weighting no_feedback TLFSD",
    "simple_optimise_selection": "no_selection central mask_10_pct mask_25_pct mask_50_pct mask_75_pct",
    "slalom_methods": "PoE MoE neg_weighting no_feedback TLFSD",
    "slalom_selection": "no_selection central mask_10_pct mask_25_pct mask_50_pct mask_75_pct",
    "slalom_optimise_methods": "PoE MoE neg_weighting no_feedback TLFSD",
    "slalom_optimise_selection": "no_selection central mask_10_pct mask_25_pct mask_50_pct mask_75_pct",
    "franka_methods": "PoE MoE neg_weighting no_feedback",
    "simple_baselines": " ".join(
        f"{b}_{n}_demos"
        for n in (2, 4, 6, 8)
        for b in ("gmr_package_(GMR_mean)", "movement_primitives_ProMP")
    ),
    "slalom_baselines": "gmr_package_(GMR_mean) movement_primitives_ProMP",
    "simple_readouts": " ".join(
        f"{m}_{r}"
        for r in ("moment", "mixture")
        for m in ("PoE", "MoE", "neg_weighting", "no_feedback", "TLFSD")
    ),
}


class Runs:
    """A RunReader over results given in memory, recording every run asked for."""

    def __init__(self, results=None, cycles=None):
        self._results, self._cycles, self.asked = results or {}, cycles or {}, set()

    def results(self, group, label):
        self.asked.add((group, label))
        return self._results.get((group, label))

    def cycles(self, group, label):
        self.asked.add((group, label))
        return self._cycles.get((group, label), [])


def test_run_folders_are_the_ones_finished_runs_live_in():
    assert {name: " ".join(r.run_name for r in g.runs) for name, g in GROUPS.items()} == FOLDERS
    assert (
        run_name("mask 50 %") == "mask_50_pct"
        and run_name("neg. weighting, 2 demos") == "neg_weighting_2_demos"
    )


def test_the_groups_compare_the_policy_methods():
    assert set(METHOD_NAMES) <= set(METHODS)
    assert {r.method for r in GROUPS["simple_methods"].runs} == set(METHOD_NAMES)
    assert [g.name for g in GROUPS.values() if g.robot] == ["franka_methods"]
    assert all(r.executor == "drake" for r in GROUPS["franka_methods"].runs)
    assert all(
        r.baseline is not None and r.method == "none" for r in GROUPS["simple_baselines"].runs
    )


def test_every_figure_reads_only_runs_in_the_catalogue_and_says_not_run_without_them():
    runs = Runs()
    for figure in PAPER_FIGURES:  # (the robot's span says it twice, "not run to not run")
        text = figure.ours(runs)
        assert "not run" in text and not any(ch.isdigit() for ch in text), figure.what
    listed = {(name, label) for name, g in GROUPS.items() for label in g.labels()}
    assert runs.asked and runs.asked <= listed, sorted(runs.asked - listed)


def _figure(what: str):
    return next(f for f in PAPER_FIGURES if f.what == what)


def test_rates_ties_and_the_poe_lead_count_from_known_results():
    poe2 = {"success_rate": [0.0, 0.2, 0.3, 0.4, 0.5, 0.6]}
    runs = Runs(
        {
            ("simple_methods", "PoE, 2 demos"): poe2,
            ("simple_selection", "central"): {"success_rate": [0.0, 0.7]},
            ("simple_selection", "mask 50 %"): {"success_rate": [0.1, 0.7]},
            ("simple_selection", "none"): {"success_rate": [0.0, 0.9]},  # not a label of the group
            ("simple_selection", "mask 25 %"): {"success_rate": [0.0, 0.2]},
        }
    )
    assert _figure("simple task, 2 demos, PoE, before feedback (c0)").ours(runs) == "0 %"
    assert _figure("simple task, 2 demos, PoE, after 5 cycles (c5)").ours(runs) == "60 %"
    assert (
        _figure("simple task: best selection at the last cycle").ours(runs)
        == "central and mask 50 % (70 %)"
    )
    short = Runs({("slalom_methods", "PoE"): {"success_rate": [0.0, 0.5]}})
    assert _figure("slalom, PoE, after 3 cycles (c3)").ours(short) == "(no c3)"
    # PoE against MoE and negative weighting at cycles 1 and 2 of 2 demonstrations: 1 and 0 ahead
    # (a tie counts as at or above); the other demonstration counts have not run
    lead = Runs(
        {
            ("simple_methods", "PoE, 2 demos"): {"success_rate": [0.0, 0.5, 0.2]},
            ("simple_methods", "MoE, 2 demos"): {"success_rate": [0.0, 0.5, 0.3]},
            ("simple_methods", "neg. weighting, 2 demos"): {"success_rate": [0.0, 0.1, 0.1]},
        }
    )
    assert (
        _figure("simple task: PoE at or above MoE and neg. weighting after c0").ours(lead)
        == "1 of 2 (demonstrations, cycle) cells"
    )


def _cycle(cycle: int, method: str, parts: dict[str, int]) -> CycleRecord:
    """A record with its cycle and stored parts, the rest of no interest here."""
    return CycleRecord(cycle, method, "success", {}, 0.0, {}, sum(parts.values()), parts)


def test_robot_memory_reads_the_dataset_and_the_largest_poe_state():
    poe = [
        _cycle(0, "poe", {"mask": 100, "positive_expert": 800}),
        _cycle(1, "poe", {"avoidance_0": 328, "mask": 100, "positive_expert": 800}),
    ]
    nw = [
        _cycle(0, "nw", {"dataset": 8000}),
        _cycle(0, "nw", {"dataset": 9000}),
        _cycle(1, "nw", {"dataset": 99999}),
    ]
    runs = Runs(cycles={("franka_methods", "PoE"): poe, ("franka_methods", "neg. weighting"): nw})
    figure = _figure("robot: stored dataset against the PoE state")
    assert figure.paper == "8768 B against 512 B"
    assert figure.ours(runs) == (
        "8000 to 9000 B of demonstrations (the trials' draws differ in length) against "
        "1228 B of PoE state at most (avoidance_0 328, mask 100, positive_expert 800)"
    )


def test_a_run_spec_refuses_what_the_runner_could_not_run():
    with pytest.raises(ValueError, match="method"):
        RunSpec("x", "planar_simple", "pca", 2)
    with pytest.raises(ValueError, match="task"):
        RunSpec("x", "nowhere", "poe", 2)
    with pytest.raises(ValueError, match="baseline"):
        RunSpec("x", "planar_simple", "none", 2, baseline="gpr")
    with pytest.raises(ValueError, match="method must be 'none'"):
        RunSpec("x", "planar_simple", "poe", 2, baseline="promp")
    with pytest.raises(ValueError, match="share a folder"):
        Group(
            "g",
            "title",
            (RunSpec("a b", "planar_simple", "poe", 2), RunSpec("a_b", "planar_simple", "moe", 2)),
        )
    assert method_label("nw", 4) == "neg. weighting, 4 demos" and method_label("poe") == "PoE"


def test_the_mission_table_reads_runs_the_groups_make():
    from negfb.paper_catalogue import MISSION_ROWS

    for label, _, where in MISSION_ROWS:
        for w in where:
            if w is not None:
                group, run = w
                assert run in GROUPS[group].labels(), (label, w)


def test_a_run_names_a_known_readout():
    import pytest

    from negfb.paper_catalogue import RunSpec

    with pytest.raises(ValueError, match="readout must be one of moment, mixture"):
        RunSpec("PoE, mode", "planar_simple", "poe", 2, readout="mode")
    assert {r.readout for r in GROUPS["simple_readouts"].runs} == {"moment", "mixture"}
