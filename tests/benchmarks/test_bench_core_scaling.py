"""The learning core's benchmarks run from their new home and write what docs/benchmarks.md
reads: timings that are positive and ordered, and stored bytes that add up part by part."""

from __future__ import annotations

import json

import pytest

from benchmarks import bench_core, bench_scaling


def test_scaling_bench_writes_rows_whose_bytes_add_up(tmp_path):
    out, png = tmp_path / "scaling.json", tmp_path / "scaling.png"
    assert (
        bench_scaling.main(
            ["--out", str(out), "--plot", str(png), "--sizes", "10", "--repeats", "1"]
        )
        == 0
    )
    (row,) = json.loads(out.read_text())["rows"]
    assert row["n_demos"] == 10 and row["poe_step_s"] > 0 and row["nw_step_s"] > 0
    assert row["poe_bytes"] == sum(row["poe_parts"].values())
    assert row["nw_bytes"] == sum(row["nw_parts"].values())
    # negative weighting keeps the dataset: 10 demonstrations of 100 (t, x, y) samples in float64
    assert row["dataset_bytes"] == 10 * 100 * 3 * 8 and row["nw_bytes"] >= row["dataset_bytes"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_core_bench_writes_every_timing_and_its_ratios(tmp_path):
    out = tmp_path / "core.json"
    assert bench_core.main(["--out", str(out), "--repeats", "1"]) == 0
    results = json.loads(out.read_text())
    timed = {k: v for k, v in results.items() if isinstance(v, dict) and "median_s" in v}
    assert set(timed) == {
        "fit_ours",
        "fit_gmr",
        "gmr_predict_ours",
        "gmr_predict_gmr",
        "feedback_step_poe",
        "fold_factor_into_3d_grid",
        "feedback_step_nw",
    }
    for name, t in timed.items():
        assert 0 < t["q25_s"] <= t["median_s"] <= t["q75_s"], name
    assert results["ratios"]["feedback_nw_over_poe"] == pytest.approx(
        timed["feedback_step_nw"]["median_s"] / timed["feedback_step_poe"]["median_s"]
    )
