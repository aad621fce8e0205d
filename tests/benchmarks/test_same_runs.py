"""``benchmarks.same_runs`` counts what differs between two runs, and refuses other runs."""

from __future__ import annotations

import json

import pytest

from benchmarks.same_runs import compare_runs, main


def _run(folder, outcomes, clearance=0.5, cost=1.0):
    folder.mkdir(parents=True)
    lines = [
        json.dumps(
            {
                "trial": t,
                "cycle": c,
                "outcome": o,
                "min_clearance": clearance + t,
                "generator": {"cost": cost},
            }
        )
        for t, row in enumerate(outcomes)
        for c, o in enumerate(row)
    ]
    (folder / "cycles.jsonl").write_text("\n".join(lines) + "\n")


def test_the_same_and_the_different_are_counted(tmp_path, capsys):
    _run(tmp_path / "a" / "s0", [["collision", "success"], ["success", "success"]])
    _run(
        tmp_path / "b" / "s0",
        [["collision", "success"], ["collision", "success"]],
        0.5 + 1e-9,
        1.0 + 1e-12,
    )
    r = compare_runs(tmp_path / "a", tmp_path / "b")
    assert (r["runs"], r["records"], r["same_outcome"]) == (1, 4, 3)
    assert r["different"] == [
        {"run": "s0", "trial": 1, "cycle": 0, "before": "success", "after": "collision"}
    ]
    assert r["max_clearance_difference"] == pytest.approx(1e-9, rel=1e-3)
    assert r["max_relative_cost_difference"] == pytest.approx(1e-12, rel=1e-3)
    assert main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "r.json")]) == 0
    assert "4 cycle records, the same outcome in 3" in capsys.readouterr().out
    assert json.loads((tmp_path / "r.json").read_text())["same_outcome"] == 3


def test_other_runs_are_refused_naming_them(tmp_path, capsys):
    _run(tmp_path / "a" / "s0", [["success"]])
    _run(tmp_path / "b" / "s1", [["success"]])
    assert main([str(tmp_path / "a"), str(tmp_path / "b")]) == 2
    assert "hold other runs: s0/cycles.jsonl, s1/cycles.jsonl" in capsys.readouterr().out
    _run(tmp_path / "c" / "s0", [["success", "success"]])
    with pytest.raises(ValueError, match="other \\(trial, cycle\\) records"):
        compare_runs(tmp_path / "a", tmp_path / "c")
    with pytest.raises(ValueError, match="holds no cycles.jsonl"):
        compare_runs(tmp_path / "nothing", tmp_path / "a")
