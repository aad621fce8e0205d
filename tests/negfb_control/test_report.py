"""Every success rate carries its trial count and 95 % Wilson interval: in results, tables and plots."""

from __future__ import annotations

from negfb_control.feedback import CycleRecord
from negfb_control.report import comparison_table, plot_success
from negfb_control.runs.config import ExperimentConfig
from negfb_control.runs.summary import format_table, summarise
from negfb_control.stats import wilson_interval


def _records(successes: list[bool]) -> list[CycleRecord]:
    return [
        CycleRecord(c, "poe", "success" if s else "collision", {}, 0.0, {}, 10, {}, trial=0)
        for c, s in enumerate(successes)
    ]


def test_results_hold_the_wilson_interval_of_each_cycle():
    per_trial = [_records([False, True]), _records([False, True]), _records([False, False])]
    results = summarise(ExperimentConfig(cycles=1, trials=3), per_trial)
    assert results["n_trials"] == 3 and results["success_rate"] == [0.0, round(2 / 3, 6)]
    for (lo, hi), k in zip(results["success_interval"], (0, 2), strict=True):
        ref = wilson_interval(k, 3)
        assert abs(lo - ref[0]) < 1e-6 and abs(hi - ref[1]) < 1e-6
    assert (
        results["success_interval"][0][0] == 0.0 and results["success_interval"][0][1] > 0.5
    )  # 0 of 3 is no proof
    text = format_table(results)
    assert "95 % interval (3 trials)" in text and "0 to 56" in text


def test_tables_and_plots_show_the_interval(tmp_path):
    per_trial = [_records([False, True])] * 9 + [_records([False, False])]
    results = summarise(ExperimentConfig(cycles=1, trials=10), per_trial)
    lo, hi = wilson_interval(9, 10)
    table = comparison_table([("PoE", results)])
    assert f"| 90 ({100 * lo:.0f}-{100 * hi:.0f}) |" in table
    plot_success([("PoE", results)], tmp_path / "s.png", "t")
    assert (tmp_path / "s.png").stat().st_size > 1000


def test_runs_of_several_variants_get_a_panel_each_with_the_trial_count(tmp_path):
    per_trial = [_records([False, True])] * 4
    results = summarise(ExperimentConfig(cycles=1, trials=4), per_trial)
    rows = [(f"{m}, {k} demos", results) for k in (2, 4, 6) for m in ("PoE", "MoE")]
    plot_success(rows, tmp_path / "s.png", "Simple task")
    svg = (tmp_path / "s.svg").read_text()
    assert all(f"{k} demos" in svg for k in (2, 4, 6))  # one panel title per variant
    assert "4 trials per line" in svg and "95 % Wilson" in svg
    assert svg.count(">PoE<") == 1 and svg.count(">MoE<") == 1  # one shared legend
    assert (tmp_path / "s.png").stat().st_size > 1000
