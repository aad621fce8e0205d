"""The benchmark script runs and writes its JSON (smoke test, one repeat)."""

from __future__ import annotations

import json

from benchmarks import bench_franka


def test_bench_writes_json(tmp_path):
    out = tmp_path / "bench.json"
    assert bench_franka.main(["--out", str(out), "--repeats", "1"]) == 0
    result = json.loads(out.read_text())
    assert result["path_check"]["over"]["status"] == "collision_free"
    assert result["path_check"]["average (collides)"]["status"] == "collision"
    assert result["ik_path"]["status"] == "ok" and result["ik_path"]["max_position_error_m"] <= 1e-4
    assert result["symbolic_fk"]["single_eval_us"] > 0
