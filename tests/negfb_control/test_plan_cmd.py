"""``negfb plan``: one path from the user's demonstrations and failures, checked, written as CSV."""

from __future__ import annotations

import csv
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from negfb import main
from negfb.export_cmd import teaches
from negfb.plan_cmd import EXIT_NO_PLAN, read_failure_csv, verdict
from negfb.wiring import task_scene_path
from negfb_control.errors import InputError
from negfb_control.extras import missing
from negfb_control.interfaces import Plan
from negfb_control.runs.folder import RunFolder
from negfb_control.scene import load_scene

FAST = ["--cells", "24"]  # a coarser density grid: the same command, a quicker fit


def _read(path: Path) -> tuple[list[str], np.ndarray]:
    rows = list(csv.reader(path.read_text().splitlines()))
    return rows[0], np.array(rows[1:], dtype=float)


def _one_line_error(capsys, code: int) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("negfb: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """The bundled planar_simple demonstrations as the user gets them, and a tiny run."""
    folder = tmp_path_factory.mktemp("plan")
    demos, run = folder / "demos.csv", folder / "run"
    assert main(["demos", "--task", "planar_simple", "--out", str(demos)]) == 0
    assert (
        main(
            [
                "feedback",
                "--task",
                "planar_simple",
                "--trials",
                "1",
                "--cycles",
                "2",
                *FAST,
                "--quiet",
                "--out",
                str(run),
            ]
        )
        == 0
    )
    return {"folder": folder, "demos": demos, "run": run}


@pytest.fixture(scope="module")
def first_plan(inputs) -> tuple[Path, str]:
    """A plan with no failures (it goes through the disk: both behaviours' mean does)."""
    out = inputs["folder"] / "plan.csv"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert (
            main(
                [
                    "plan",
                    "--task",
                    "planar_simple",
                    "--demos",
                    str(inputs["demos"]),
                    *FAST,
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
    return out, buf.getvalue()


def test_plan_reads_back_finite_from_the_scenes_start_to_its_goal(first_plan):
    out, printed = first_plan
    header, rows = _read(out)
    scene = load_scene(task_scene_path("planar_simple"))
    assert header == ["t", "x", "y"]
    assert np.all(np.isfinite(rows)) and len(rows) >= 2
    assert rows[0, 0] == 0.0 and rows[-1, 0] == 1.0 and np.all(np.diff(rows[:, 0]) > 0)  # phases
    np.testing.assert_allclose(rows[0, 1:], scene.start, atol=1e-6)
    np.testing.assert_allclose(rows[-1, 1:], scene.goal, atol=1e-6)
    lines = printed.strip().splitlines()
    assert len(lines) == 1 and str(out) in lines[0] and "no failures given" in lines[0]
    said = lines[0].split("check: ", 1)[1]
    assert said.startswith(("success", "collision with", "missed goal")), said
    if said.startswith("collision with"):
        assert "disk" in said  # the obstacle is named
    if said.startswith("success ("):  # the clearance in the scene's unit
        assert said.endswith(f" {scene.units})"), said


def test_failures_from_a_csv_are_learned_and_change_the_plan(inputs, first_plan, capsys):
    failed, _ = first_plan
    out = inputs["folder"] / "plan_after_csv.csv"
    capsys.readouterr()
    code = main(
        [
            "plan",
            "--task",
            "planar_simple",
            "--demos",
            str(inputs["demos"]),
            *FAST,
            "--failures",
            str(failed),
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0
    assert "1 failed path(s) learned" in printed and "check: " in printed
    _, before = _read(failed)
    _, after = _read(out)
    assert np.all(np.isfinite(after))
    assert not np.allclose(before, after)  # the failure taught the policy something


def test_failures_from_a_run_folder_are_its_teaching_paths(inputs, tmp_path, capsys):
    """A run folder gives the paths whose outcome taught; the same path exported as CSV plans the same."""
    run = inputs["run"]
    records = RunFolder(run).read_cycle_log()
    n_taught = sum(teaches(r, run) for r in records)
    from_run, from_csv = tmp_path / "from_run.csv", tmp_path / "from_csv.csv"
    capsys.readouterr()
    assert (
        main(
            [
                "plan",
                "--task",
                "planar_simple",
                "--demos",
                str(inputs["demos"]),
                *FAST,
                "--failures",
                str(run),
                "--trial",
                "0",
                "--out",
                str(from_run),
            ]
        )
        == 0
    )
    assert f"{n_taught} failed path(s) learned" in capsys.readouterr().out
    assert main(["export", str(run), "--out", str(tmp_path / "paths")]) == 0
    exported = [
        str(tmp_path / "paths" / f"trial_00000_cycle_{r.cycle}.csv")
        for r in records
        if teaches(r, run)
    ]
    args = ["--failures", *exported] if exported else []
    assert (
        main(
            [
                "plan",
                "--task",
                "planar_simple",
                "--demos",
                str(inputs["demos"]),
                *FAST,
                *args,
                "--out",
                str(from_csv),
            ]
        )
        == 0
    )
    assert from_run.read_text() == from_csv.read_text()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forks on Linux only")
def test_a_plan_with_its_starts_in_two_processes_is_the_same_file(
    inputs, first_plan, tmp_path, monkeypatch, watched_forks
):
    """``NEGFB_PLAN_PROCESSES=2`` (a user's default on two CPUs): the plan after a failure, byte for
    byte the one of a single process."""
    failed, _ = first_plan
    outs = []
    for processes in ("1", "2"):
        monkeypatch.setenv("NEGFB_PLAN_PROCESSES", processes)
        out = tmp_path / f"plan{processes}.csv"
        args = ["plan", "--task", "planar_simple", "--demos", str(inputs["demos"]), *FAST]
        assert main([*args, "--failures", str(failed), "--out", str(out)]) == 0
        outs.append(out.read_bytes())
    # the optimiser's last start in a child, with two processes only; its results used
    assert len(watched_forks["forks"]) == 1 and watched_forks["answers"][0] is not None
    assert outs[0] == outs[1]


def test_sample_generator_and_no_check(inputs, tmp_path, capsys):
    out = tmp_path / "drawn.csv"
    capsys.readouterr()
    assert (
        main(
            [
                "plan",
                "--task",
                "planar_simple",
                "--demos",
                str(inputs["demos"]),
                *FAST,
                "--generator",
                "sample",
                "--no-check",
                "--seed",
                "3",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "check: not checked" in capsys.readouterr().out
    header, rows = _read(out)
    assert header == ["t", "x", "y"] and np.all(np.isfinite(rows))


def test_force_replaces_an_existing_plan(inputs, tmp_path):
    out = tmp_path / "plan.csv"
    out.write_text("old\n")
    assert (
        main(
            [
                "plan",
                "--task",
                "planar_simple",
                "--demos",
                str(inputs["demos"]),
                *FAST,
                "--no-check",
                "--generator",
                "sample",
                "--out",
                str(out),
                "--force",
            ]
        )
        == 0
    )
    assert out.read_text().startswith("t,x,y\n")


def test_no_plan_is_exit_1_one_line_nothing_written(inputs, tmp_path, capsys, monkeypatch):
    """A solver that gives no path: exit status 1, one line naming its status, no file."""
    import functools

    from negfb import wiring

    class Failing:
        def generate(self, policy, rng):
            return Plan(None, status="Maximum_Iterations_Exceeded")

    monkeypatch.setattr(wiring, "make_generator", lambda *a, **k: functools.partial(Failing))
    out = tmp_path / "plan.csv"
    capsys.readouterr()
    code = main(
        [
            "plan",
            "--task",
            "planar_simple",
            "--demos",
            str(inputs["demos"]),
            *FAST,
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_NO_PLAN == 1
    assert len(err) == 1 and "no plan" in err[0] and "Maximum_Iterations_Exceeded" in err[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "case",
    [
        "missing demos file",
        "no --demos",
        "out is the demos",
        "out exists",
        "out is a failure",
        "out inside the run",
        "out not csv",
        "trial without run",
        "trial not in run",
        "failure with NaN",
        "failure missing y",
        "3-D failure",
        "out a link leading out",
    ],
)
def test_bad_input_is_one_line_exit_2_nothing_written(case, inputs, tmp_path, capsys):
    demos, run = str(inputs["demos"]), str(inputs["run"])
    out = tmp_path / "plan.csv"
    bad = tmp_path / "bad.csv"
    argv = ["plan", "--task", "planar_simple", "--demos", demos, *FAST, "--out", str(out)]
    expected = {
        "missing demos file": "nope.csv",
        "out is the demos": "--out",
        "out exists": "--force",
        "out is a failure": "--out",
        "out inside the run": "--out",
        "out not csv": ".csv",
        "trial without run": "--trial",
        "trial not in run": "--trial",
        "failure with NaN": "bad.csv",
        "failure missing y": "'y'",
        "3-D failure": "'z'",
        "out a link leading out": "resolves to",
    }
    if case == "missing demos file":
        argv[4] = str(tmp_path / "nope.csv")
    elif case == "no --demos":
        argv = ["plan", "--task", "planar_simple", "--out", str(out)]
    elif case == "out is the demos":
        argv[-1] = demos
        argv.append("--force")
    elif case == "out exists":
        out.write_text("mine\n")
    elif case == "out is a failure":
        bad.write_text("t,x,y\n0,0.5,3\n1,9.5,3\n")
        argv += ["--failures", str(bad), "--force"]
        argv[argv.index(str(out))] = str(bad)
    elif case == "out inside the run":
        argv[argv.index(str(out))] = str(Path(run) / "plan.csv")
        argv += ["--failures", run]
    elif case == "out not csv":
        argv[argv.index(str(out))] = str(tmp_path / "plan.txt")
    elif case == "out a link leading out":
        victim = tmp_path.parent / f"{tmp_path.name}-victim.txt"
        victim.write_text("victim\n")
        out.symlink_to(victim)
        argv.append("--force")
    elif case == "trial without run":
        argv += ["--trial", "0"]
    elif case == "trial not in run":
        argv += ["--failures", run, "--trial", "5"]
    else:
        bad.write_text(
            {
                "failure with NaN": "t,x,y\n0,0.5,3\n0.5,nan,3\n1,9.5,3\n",
                "failure missing y": "t,x\n0,0.5\n1,9.5\n",
                "3-D failure": "t,x,y,z\n0,0.5,3,0\n1,9.5,3,0\n",
            }[case]
        )
        argv += ["--failures", str(bad)]
    before = sorted(p.name for p in tmp_path.iterdir())
    run_before = sorted(p.name for p in Path(run).iterdir())
    capsys.readouterr()
    if case == "no --demos":
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2 and "--demos" in capsys.readouterr().err
    else:
        line = _one_line_error(capsys, main(argv))
        assert expected[case] in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written
    assert sorted(p.name for p in Path(run).iterdir()) == run_before
    if case == "out exists":
        assert out.read_text() == "mine\n"
    if case == "out a link leading out":
        assert victim.read_text() == "victim\n"


def test_failure_csv_forms(tmp_path):
    """t or t_s (time stamps normalised to phase), other columns ignored; the long form gives one per demo."""
    timed = tmp_path / "timed.csv"
    timed.write_text("t_s,x,y,q1\n0,0,0,9\n2,1,1,9\n4,2,0,9\n")
    (path,) = read_failure_csv(timed, 2)
    np.testing.assert_array_equal(path.t, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(path.x, [[0, 0], [1, 1], [2, 0]])
    long = tmp_path / "long.csv"
    long.write_text("demo,t,x,y\n0,0,0,0\n0,1,2,0\n1,0,0,0\n1,1,2,1\n")
    assert len(read_failure_csv(long, 2)) == 2
    both = tmp_path / "both.csv"
    both.write_text("t,t_s,x,y\n0,0,0,0\n1,1,2,0\n")
    with pytest.raises(InputError, match="not both"):
        read_failure_csv(both, 2)
    decreasing = tmp_path / "decreasing.csv"
    decreasing.write_text("t,x,y\n1,0,0\n0,2,0\n")
    with pytest.raises(InputError, match="decreasing.csv"):
        read_failure_csv(decreasing, 2)


@pytest.mark.slow
@pytest.mark.skipif(bool(missing("franka")), reason="needs the [franka] extra")
def test_franka_plan_has_the_joint_path_at_increasing_times(tmp_path, capsys):
    """The optimiser's joint path and its timing: t_s, x, y, z, q1..q7, from the pick pose."""
    demos, out = tmp_path / "demos.csv", tmp_path / "plan.csv"
    assert main(["demos", "--task", "franka_pick_place", "--out", str(demos)]) == 0
    capsys.readouterr()
    assert (
        main(
            [
                "plan",
                "--task",
                "franka_pick_place",
                "--demos",
                str(demos),
                "--starts",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "optimiser's joint path" in printed and "check: " in printed
    header, rows = _read(out)
    assert header == ["t_s", "x", "y", "z", *(f"q{j}" for j in range(1, 8))]
    assert np.all(np.isfinite(rows)) and rows[0, 0] == 0.0 and np.all(np.diff(rows[:, 0]) > 0)
    scene = load_scene(task_scene_path("franka_pick_place"))
    np.testing.assert_allclose(rows[0, 1:4], scene.start, atol=1e-3)
    np.testing.assert_allclose(rows[-1, 1:4], scene.goal, atol=1e-3)


def test_the_verdict_gives_the_clearance_in_the_scene_s_unit():
    success = SimpleNamespace(status="success", min_clearance=0.01528, where=None)
    assert verdict(success, "m") == "success (clearance 0.01528 m)"
    assert verdict(success, "scene units") == "success (clearance 0.01528 scene units)"
    assert (
        verdict(SimpleNamespace(status="success", min_clearance=float("inf"), where=None), "m")
        == "success"
    )
    assert verdict(None) == "not checked (--no-check)"
