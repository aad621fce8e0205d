"""``negfb export``: every kept path of a run as CSV, with an index matching its cycle log."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from negfb import main
from negfb.export_cmd import load_run, teaches, where_summary
from negfb_control.errors import InputError
from negfb_control.feedback import CycleRecord


def _one_line_error(capsys, code: int) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("negfb: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("export") / "run"
    assert (
        main(
            [
                "feedback",
                "--task",
                "planar_simple",
                "--trials",
                "2",
                "--cycles",
                "2",
                "--cells",
                "24",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    return out


def _index(folder: Path) -> list[dict[str, str]]:
    return list(csv.DictReader((folder / "index.csv").read_text().splitlines()))


def test_export_writes_one_csv_per_cycle_and_an_index_matching_the_log(run, tmp_path, capsys):
    out = tmp_path / "paths"
    capsys.readouterr()
    assert main(["export", str(run), "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    log = [json.loads(line) for line in (run / "cycles.jsonl").read_text().splitlines()]
    index = _index(out)
    assert sorted((int(r["trial"]), int(r["cycle"]), r["status"]) for r in index) == sorted(
        (r["trial"], r["cycle"], r["outcome"]) for r in log
    )
    by_key = {(r["trial"], r["cycle"]): r for r in log}
    data = load_run(run)
    written = set()
    for row in index:
        trial, cycle = int(row["trial"]), int(row["cycle"])
        record = CycleRecord.from_json(by_key[(trial, cycle)])
        assert row["teaches"] == str(teaches(record, run)).lower()
        assert row["where"] == where_summary(record.status, record.where)
        path = data.states[trial].paths[cycle]
        assert path is not None and row["file"] == f"trial_{trial:05d}_cycle_{cycle}.csv"
        rows = list(csv.reader((out / row["file"]).read_text().splitlines()))
        assert rows[0] == ["t", "x", "y"]
        values = np.array(rows[1:], dtype=float)
        np.testing.assert_array_equal(values[:, 0], path.t)  # exactly: written with repr
        np.testing.assert_array_equal(values[:, 1:], path.x)
        written.add(row["file"])
    assert {p.name for p in out.iterdir()} == written | {"index.csv"}


def test_force_writes_beside_other_files_and_removes_a_stale_export(run, tmp_path):
    out = tmp_path / "paths"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "trial_00009_cycle_0.csv").write_text("t,x,y\n")  # an earlier export of a bigger run
    assert main(["export", str(run), "--out", str(out), "--force"]) == 0
    names = {p.name for p in out.iterdir()}
    assert "notes.txt" in names and "trial_00009_cycle_0.csv" not in names
    assert names - {"notes.txt"} == {"index.csv"} | {r["file"] for r in _index(out)}


def test_a_trial_without_a_state_is_noted_and_left_out(run, tmp_path, capsys):
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    (copy / "state" / "trial_00001.npz").unlink()
    capsys.readouterr()
    assert main(["export", str(copy), "--out", str(tmp_path / "paths")]) == 0
    assert "trials 1" in capsys.readouterr().err
    assert {r["trial"] for r in _index(tmp_path / "paths")} == {"0"}


@pytest.mark.parametrize(
    "case",
    [
        "not a run",
        "no such folder",
        "inside the run",
        "the run itself",
        "holds other files",
        "edited config",
        "retyped config",
        "truncated config",
        "foreign state",
        "a link leading out",
    ],
)
def test_bad_input_is_one_line_exit_2_nothing_written(case, run, tmp_path, capsys):
    source, out = run, tmp_path / "paths"
    expected = {
        "not a run": "config.json",
        "no such folder": "no such run folder",
        "inside the run": "--out",
        "the run itself": "--out",
        "holds other files": "--force",
        "edited config": "run_sha256",
        "retyped config": "config.json",
        "truncated config": "config.json",
        "foreign state": "trial_00000.npz",
        "a link leading out": "resolves to",
    }[case]
    force = []
    if case == "not a run":
        source = tmp_path / "plain"
        source.mkdir()
        (source / "demos.csv").write_text("demo,t,x,y\n")
    elif case == "no such folder":
        source = tmp_path / "missing"
    elif case == "inside the run":
        out = run / "paths"
    elif case == "the run itself":
        out = run
    elif case == "a link leading out":
        victim = tmp_path / "victim.csv"
        victim.write_text("victim\n")
        out.mkdir()
        (out / "trial_00000_cycle_0.csv").symlink_to(victim)
        force = ["--force"]
    elif case == "holds other files":
        out.mkdir()
        (out / "notes.txt").write_text("mine")
    else:
        source = tmp_path / "run"
        shutil.copytree(run, source)
        config = json.loads((source / "config.json").read_text())
        if (
            case == "edited config"
        ):  # the states carry the run's identity: they are not this config's
            (source / "config.json").write_text(json.dumps(dict(config, cycles=7)))
        elif case == "retyped config":
            (source / "config.json").write_text(json.dumps(dict(config, cycles="two")))
        elif case == "truncated config":
            (source / "config.json").write_text((run / "config.json").read_text()[:50])
        else:  # trial 1's state copied over trial 0's
            shutil.copy(source / "state" / "trial_00001.npz", source / "state" / "trial_00000.npz")
    before = {p: sorted(q.name for q in p.iterdir()) for p in (tmp_path, run, out) if p.is_dir()}
    line = _one_line_error(capsys, main(["export", str(source), "--out", str(out), *force]))
    assert expected in line, line
    assert {
        p: sorted(q.name for q in p.iterdir()) for p in (tmp_path, run, out) if p.is_dir()
    } == before  # nothing written
    if case == "holds other files":
        assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    if case == "a link leading out":
        assert victim.read_text() == "victim\n"


def test_load_run_refuses_a_config_with_an_unknown_setting(run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    config = json.loads((copy / "config.json").read_text())
    (copy / "config.json").write_text(json.dumps(dict(config, speed=2)))
    with pytest.raises(InputError, match="speed"):
        load_run(copy)


def test_where_summary_names_what_failed():
    assert (
        where_summary(
            "collision", {"obstacle": "disk", "body": "robot", "sample": 34, "t": 0.3434343}
        )
        == "disk (robot) at sample 34, t = 0.3434"
    )
    assert where_summary("missed_goal", {"distance": 0.25}) == "by 0.25"
    assert where_summary("execution_failed", {"reason": "IK: unreachable"}) == "IK: unreachable"
    assert (
        where_summary("generator_failed", {"status": "Maximum_Iterations_Exceeded"})
        == "Maximum_Iterations_Exceeded"
    )
    assert where_summary("success", {}) == ""


class _NoPath:
    """A generator whose solver never gives a path (each cycle ``generator_failed``)."""

    def generate(self, policy, rng):
        from negfb_control.interfaces import Plan

        return Plan(None, status="Maximum_Iterations_Exceeded")


def test_a_cycle_without_a_path_has_an_index_row_and_no_file(tmp_path):
    import functools

    from negfb.wiring import load_task, make_executor
    from negfb_control.policies import PolicyConfig
    from negfb_control.runs.config import ExperimentConfig
    from negfb_control.runs.execute import run_experiment

    scene, pool, _ = load_task("planar_simple", None, None, 0)
    config = ExperimentConfig(
        method="poe",
        n_demos=2,
        cycles=1,
        trials=1,
        task="planar_simple",
        generator="optimise",
        policy=PolicyConfig(n_cells=24),
    )
    run_experiment(
        config,
        pool,
        functools.partial(_NoPath),
        make_executor("check", scene),
        tmp_path / "run",
        scene=scene,
    )
    assert main(["export", str(tmp_path / "run"), "--out", str(tmp_path / "paths")]) == 0
    index = _index(tmp_path / "paths")
    assert [(r["status"], r["teaches"], r["where"], r["file"]) for r in index] == [
        ("generator_failed", "false", "Maximum_Iterations_Exceeded", "")
    ] * 2
    assert [p.name for p in (tmp_path / "paths").iterdir()] == ["index.csv"]
