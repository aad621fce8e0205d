"""benchmarks.bench_starts: one and two processes side by side, the same plans, a JSON record."""

from __future__ import annotations

import json

from benchmarks import bench_starts


def test_bench_starts_writes_both_modes_and_the_same_paths(tmp_path, capsys):
    out = tmp_path / "starts.json"
    args = ["--out", str(out), "--plans", "1", "--trials", "1", "--cycles", "1"]
    assert bench_starts.main([*args, "--cases", "planar_2d"]) == 0
    got = json.loads(out.read_text())
    for part in ("plans", "trials"):
        case = got[part]["planar_2d"]
        assert set(case["median"]) == {"1", "2"} and case["same_paths"] is True
        assert case["wall_ratio"] > 0
    assert "| planar_2d, plan |" in capsys.readouterr().out
    assert not list(tmp_path.glob("*.tmp"))
