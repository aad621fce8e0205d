"""benchmarks.compare_scenes: the pooled rates of several scene benchmarks, side by side."""

from __future__ import annotations

import json

import pytest

from benchmarks import compare_scenes


def _summary(folder, rates, n=10, seeds=None):
    """A ``summary.json`` of one kind, ``point3d``, with the pooled ``rates`` of ``n`` trials."""
    folder.mkdir()
    seeds = seeds or {0: rates}
    pooled = {
        "rate": rates,
        "n": [n] * len(rates),
        "wilson_low": [max(r - 0.2, 0.0) for r in rates],
        "wilson_high": [min(r + 0.2, 1.0) for r in rates],
    }
    scenes = [{"seed": s, "success_rate": r} for s, r in seeds.items()]
    kinds = {"point3d": {"pooled": pooled, "lost_successes": 0, "scenes": scenes}}
    (folder / "summary.json").write_text(json.dumps({"kinds": kinds}))


def test_the_table_gives_each_run_its_rates_and_the_seeds_that_differ(tmp_path, capsys):
    rates_a = [0.0, 0.5, 0.6, 0.7, 0.8, 0.9]
    rates_b = [0.0, 0.5, 0.9, 1.0, 1.0, 1.0]
    _summary(tmp_path / "a", rates_a, seeds={0: rates_a, 1: [0.0] * 6})
    _summary(tmp_path / "b", rates_b, seeds={0: rates_b, 1: [0.0] * 6})
    compare_scenes.main([f"reach 0.6={tmp_path / 'a'}", f"reach 1.8={tmp_path / 'b'}"])
    out = capsys.readouterr().out
    assert "| reach 0.6 | 10 | 0 | 50 | 60 | 70 [50, 90] | 80 | 90 [70, 100] | 0 |" in out
    assert "| reach 1.8 | 10 | 0 | 50 | 90 | 100 [80, 100] | 100 | 100 [80, 100] | 0 |" in out
    assert "differ between the runs: [0]" in out


def test_the_figure_is_drawn(tmp_path):
    _summary(tmp_path / "a", [0.0, 0.5, 1.0])
    _summary(tmp_path / "b", [0.0, 0.7, 1.0])
    out = tmp_path / "fig.png"
    compare_scenes.main([f"A={tmp_path / 'a'}", f"B={tmp_path / 'b'}", "--out", str(out)])
    assert out.stat().st_size > 1000 and out.with_suffix(".svg").is_file()


@pytest.mark.parametrize("spec", ["no-equals-sign", "=folder", "label="])
def test_a_malformed_argument_is_refused(spec):
    with pytest.raises(SystemExit, match="expected LABEL=DIR"):
        compare_scenes.main([spec])


def test_a_folder_without_a_summary_is_named(tmp_path):
    with pytest.raises(SystemExit, match="no summary.json"):
        compare_scenes.main([f"A={tmp_path}"])
