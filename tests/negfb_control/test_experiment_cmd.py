"""``negfb experiment``: groups run end to end on tiny trial counts, the report's paper
section reads the runs it sits beside, ``--quick`` sizes, and finished runs are never
overwritten."""

from __future__ import annotations

import json

import pytest

from negfb import main
from negfb.paper_catalogue import GROUPS


def _rates(out, group):
    return {
        spec.label: json.loads((out / group / spec.run_name / "results.json").read_text())[
            "success_rate"
        ]
        for spec in GROUPS[group].runs
    }


def test_selection_group_writes_table_plot_and_paper_section(tmp_path, capsys):
    out = tmp_path / "paper"
    assert (
        main(
            [
                "experiment",
                "simple_selection",
                "--out",
                str(out),
                "--trials",
                "2",
                "--cycles",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    assert (out / "simple_selection" / "table.md").exists()
    assert (out / "simple_selection" / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rates = _rates(out, "simple_selection")
    best = max(r[-1] for r in rates.values())
    winners = " and ".join(label for label, r in rates.items() if r[-1] == best)
    report = (out / "report.md").read_text()
    assert (
        f"| simple task: best selection at the last cycle | mask 50 % | {winners} ({100 * best:.0f} %) |"
        in report
    )
    # the groups not run say so instead of inventing a figure
    assert "| slalom, PoE, after 3 cycles (c3) | 50 % | not run |" in report
    for label, r in rates.items():
        assert len(r) == 2, label
    assert "Simple task: selection methods" in capsys.readouterr().out


def test_finished_group_is_not_overwritten_without_resume(tmp_path):
    out = tmp_path / "paper"
    args = [
        "experiment",
        "slalom_methods",
        "--out",
        str(out),
        "--trials",
        "1",
        "--cycles",
        "0",
        "--quiet",
    ]
    assert main(args) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert main(args) == 2
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    # a finished run with other settings is not passed off as this one
    assert (
        main(
            [
                "experiment",
                "slalom_methods",
                "--out",
                str(out),
                "--trials",
                "2",
                "--cycles",
                "0",
                "--quiet",
                "--resume",
            ]
        )
        == 2
    )
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert main([*args, "--resume"]) == 0


def test_quick_runs_ten_planar_trials_on_two_workers(tmp_path):
    """Also the five runs of the group on one pool of joblib workers, kept from run to run."""
    out = tmp_path / "quick"
    assert (
        main(
            [
                "experiment",
                "simple_selection",
                "--out",
                str(out),
                "--quick",
                "--cycles",
                "0",
                "--jobs",
                "2",
                "--quiet",
            ]
        )
        == 0
    )
    for spec in GROUPS["simple_selection"].runs:
        results = json.loads(
            (out / "simple_selection" / spec.run_name / "results.json").read_text()
        )
        assert results["n_trials"] == 10


@pytest.mark.slow
@pytest.mark.drake
def test_franka_group_runs_in_drake_with_the_scene_defaults(tmp_path):
    out = tmp_path / "paper"
    assert (
        main(
            [
                "experiment",
                "franka_methods",
                "--out",
                str(out),
                "--robot-trials",
                "1",
                "--cycles",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    config = json.loads((out / "franka_methods" / "PoE" / "config.json").read_text())
    assert (
        config["executor"] == "drake"
        and config["generator"] == "optimise"
        and config["trials"] == 1
    )
    from dataclasses import asdict

    from negfb_control.policies import PolicyConfig

    assert config["policy"] == json.loads(
        json.dumps(asdict(PolicyConfig()))
    )  # no per-task settings
    nw_cycle0 = [
        json.loads(line)
        for line in (out / "franka_methods" / "neg_weighting" / "cycles.jsonl")
        .read_text()
        .splitlines()
        if json.loads(line)["cycle"] == 0
    ]
    report = (out / "report.md").read_text()
    assert f"{nw_cycle0[0]['policy_parts']['dataset']} B of demonstrations" in report


def test_a_missing_baseline_package_is_refused_before_any_group_runs(tmp_path, capsys, monkeypatch):
    """Without gmr, ``experiment paper`` used to crash at its last group, after every other had run."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "gmr" else real(name, *a)
    )
    out = tmp_path / "paper"
    assert main(["experiment", "paper", "--out", str(out), "--quick", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        len(err.splitlines()) == 1
        and "gmr not installed" in err
        and "negfb-control[baselines]" in err
    )
    assert not out.exists()  # nothing ran, nothing written
