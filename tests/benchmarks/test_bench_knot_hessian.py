"""The knot-Hessian benchmark measures what it says: both routes on the same points, agreeing."""

from __future__ import annotations

import json

from benchmarks.bench_knot_hessian import compare_case, main


def test_both_routes_agree_and_the_chain_rule_has_fewer_operations():
    r = compare_case("planar_2d", repeats=2)
    assert r["n_dims"] == 2 and r["repeats"] == 2
    assert r["hessian_max_difference_relative"] < 1e-10
    assert r["operations"]["chain_rule"] < r["operations"]["composition"]
    assert all(t > 0 for t in r["cpu_median_s"].values())


def test_main_writes_its_json(tmp_path, capsys):
    out = tmp_path / "knot.json"
    assert main(["--out", str(out), "--repeats", "1", "--cases", "planar_2d"]) == 0
    doc = json.loads(out.read_text())
    assert set(doc["cases"]) == {"planar_2d"} and "ratio" in doc["cases"]["planar_2d"]
    assert "planar_2d:" in capsys.readouterr().out
