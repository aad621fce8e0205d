"""Runs that cannot mix: ``config.json`` identifies a run's inputs by content hashes, a
resume refuses any difference (naming it), a fresh run refuses another run's leftovers,
every state file carries its run and trial, nothing is written before every check, and
``--jobs`` is bounded."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import joblib
import numpy as np
import pytest

from negfb import main
from negfb_control.data import load_demos, save_demos
from negfb_control.errors import InputError
from negfb_control.identity import demos_sha256, scene_sha256
from negfb_control.persist import load_policy, save_policy
from negfb_control.policies import PolicyConfig
from negfb_control.runs.config import ExperimentConfig
from negfb_control.runs.execute import run_experiment
from negfb_control.runs.folder import RUN_FILES
from negfb_control.sampling import SampleGenerator
from negfb_control.scene import load_scene
from tests.negfb_control.test_feedback import MiddleIsBlocked

SCENE = """name = "s"\ndim = 2\nstart = [0.0, 0.0]\ngoal = [2.0, 0.0]\ngoal_tolerance = 0.2\nrobot_radius = 0.1\n
[[obstacles]]\nshape = "sphere"\ncenter = [1.0, 0.0]\nradius = {radius}\n"""
DEMOS = "demo,t,x,y\n0,0.0,0,0\n0,0.5,1,1\n0,1.0,2,0\n1,0.0,0,0\n1,0.7,1,-1\n1,1.4,2,0\n"
OTHER_DEMOS = "demo,t,x,y\n0,0.0,0,0\n0,0.5,1,1.2\n0,1.0,2,0\n1,0.0,0,0\n1,0.7,1,-1\n1,1.4,2,0\n"
TRIALS = 2
SMALL = PolicyConfig(n_steps=20, n_cells=16, n_components=2)


def _files(folder: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} if folder.exists() else {}


@pytest.fixture
def inputs(tmp_path):
    """A scene, its demonstrations, and the ``negfb feedback`` arguments of a small run on them."""
    (tmp_path / "scene.toml").write_text(SCENE.format(radius=0.3))
    (tmp_path / "demos.csv").write_text(DEMOS)
    return tmp_path


def _args(
    folder: Path,
    out: Path,
    *extra: str,
    scene: str = "scene.toml",
    demos: str = "demos.csv",
    plots: bool = False,
) -> list[str]:
    """The run's arguments; without its plots (``--no-plots``) unless asked, as no test here looks at them."""
    return [
        "feedback",
        *([] if plots else ["--no-plots"]),
        "--scene",
        str(folder / scene),
        "--demos",
        str(folder / demos),
        "--n-demos",
        "2",
        "--trials",
        str(TRIALS),
        "--cycles",
        "1",
        "--out",
        str(out),
        "--quiet",
        *extra,
    ]


def _refused(args: list[str], capsys, *expected: str) -> str:
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("negfb: error: "), err
    for text in expected:
        assert text in err[0], err[0]
    return err[0]


# 1. config.json identifies the scene and the demonstrations by content


def test_resume_with_other_demonstrations_is_refused_naming_demos_sha256(inputs, capsys):
    out = inputs / "out"
    assert main(_args(inputs, out)) == 0
    (inputs / "other.csv").write_text(OTHER_DEMOS)
    before = _files(out)
    used = json.loads((out / "config.json").read_text())["demos_sha256"]
    these = demos_sha256(load_demos(inputs / "other.csv"))
    err = _refused(
        _args(inputs, out, "--resume", demos="other.csv"),
        capsys,
        str(out / "config.json"),
        f"demos_sha256 differs: the run used {used[:12]}…, these demonstrations are {these[:12]}…",
    )
    assert "scene_sha256" not in err  # only what differs is named
    assert _files(out) == before


def test_resume_with_another_scene_of_the_same_name_is_refused_naming_scene_sha256(inputs, capsys):
    out = inputs / "out"
    assert main(_args(inputs, out)) == 0
    (inputs / "moved.toml").write_text(SCENE.format(radius=0.35))  # name "s" still
    before = _files(out)
    _refused(
        _args(inputs, out, "--resume", scene="moved.toml"),
        capsys,
        "scene_sha256 differs: the run used ",
    )
    assert _files(out) == before


def test_every_differing_field_is_named(tmp_path, capsys):
    """Another --seed draws another bundled pool: both are named."""
    base = [
        "feedback",
        "--task",
        "planar_simple",
        "--trials",
        "1",
        "--cycles",
        "0",
        "--cells",
        "16",
        "--quiet",
        "--out",
        str(tmp_path / "out"),
    ]
    assert main([*base, "--seed", "1"]) == 0
    _refused(
        [*base, "--seed", "2", "--n-demos", "3", "--resume"],
        capsys,
        "demos_sha256 differs",
        "n_demos differs: the run used 2, these settings give 3",
        "seed differs: the run used 1, these settings give 2",
    )


def test_the_same_data_gives_the_same_hashes_wherever_it_is_kept(inputs, capsys):
    """The demonstrations as NPZ, the scene moved and rewritten with comments: same hashes, so
    the resume is accepted; one changed value changes the hash."""
    out = inputs / "out"
    assert main(_args(inputs, out)) == 0
    save_demos(load_demos(inputs / "demos.csv"), inputs / "demos.npz")
    (inputs / "elsewhere").mkdir()
    text = "# the same scene, commented\n" + SCENE.format(radius=0.3).replace(
        "dim = 2\n", "dim = 2  # planar\n"
    )
    (inputs / "elsewhere" / "scene.toml").write_text(text)
    config = json.loads((out / "config.json").read_text())
    assert config["demos_sha256"] == demos_sha256(load_demos(inputs / "demos.npz"))
    assert config["scene_sha256"] == scene_sha256(load_scene(inputs / "elsewhere" / "scene.toml"))
    results = (out / "results.json").read_bytes()
    assert (
        main(_args(inputs, out, "--resume", scene="elsewhere/scene.toml", demos="demos.npz")) == 0
    )
    assert (out / "results.json").read_bytes() == results
    (inputs / "elsewhere" / "scene.toml").write_text(
        text.replace("robot_radius = 0.1", "robot_radius = 0.1000001")
    )
    assert scene_sha256(load_scene(inputs / "elsewhere" / "scene.toml")) != config["scene_sha256"]


def test_config_records_every_setting_that_changes_results(inputs):
    out = inputs / "out"
    assert main(_args(inputs, out, "--generator", "sample", "--sample-step", "0.5")) == 0
    config = json.loads((out / "config.json").read_text())
    for name in (
        "method",
        "n_demos",
        "cycles",
        "trials",
        "seed",
        "task",
        "generator",
        "executor",
        "judge",
        "policy",
        "sample",
        "scene_sha256",
        "demos_sha256",
    ):
        assert name in config, name
    assert (
        config["judge"] == "auto"
        and config["sample"]["step_sigma"] == 0.5
        and config["n_demos"] == 2
    )
    assert json.loads((out / "results.json").read_text())["config"] == config
    assert "code_version" in config  # recorded, though not a setting (test below)


def test_a_run_records_the_code_version_and_a_resume_by_another_is_refused(inputs, capsys):
    from negfb_control import __version__

    out = inputs / "out"
    assert main(_args(inputs, out)) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["code_version"] == __version__
    assert json.loads((out / "results.json").read_text())["config"]["code_version"] == __version__
    (out / "config.json").write_text(json.dumps(dict(config, code_version="0.0.1")))
    before = _files(out)
    _refused(
        _args(inputs, out, "--resume"),
        capsys,
        str(out / "config.json"),
        "field 'code_version'",
        'written by negfb_control "0.0.1"',
        f"this is {__version__}",
    )
    assert _files(out) == before
    del config["code_version"]  # a run written before versions were recorded: resumed as before
    (out / "config.json").write_text(json.dumps(config))
    assert main(_args(inputs, out, "--resume")) == 0


def test_resume_of_a_folder_that_predates_run_identities_is_refused(inputs, capsys):
    out = inputs / "out"
    assert main(_args(inputs, out)) == 0
    config = json.loads((out / "config.json").read_text())
    for name in ("scene_sha256", "demos_sha256", "judge"):
        del config[name]
    (out / "config.json").write_text(json.dumps(config))
    before = _files(out)
    _refused(_args(inputs, out, "--resume"), capsys, "predates run identities")
    assert _files(out) == before


def test_a_finished_benchmark_scene_that_predates_run_identities_is_not_reused(tmp_path, capsys):
    out = tmp_path / "bench"
    args = [
        "benchmark",
        "scenes",
        "--kind",
        "point2d",
        "--n-scenes",
        "1",
        "--trials",
        "1",
        "--cycles",
        "0",
        "--cells",
        "16",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(args) == 0
    finished = out / "point2d" / "0" / "results.json"
    results = json.loads(finished.read_text())
    # the finished results are not reused as they are: rebuilt from the trial states, with a note
    finished.write_text(
        json.dumps(
            {
                **results,
                "config": {k: v for k, v in results["config"].items() if k != "demos_sha256"},
            }
        )
    )
    capsys.readouterr()
    assert main([*args, "--resume"]) == 0
    assert (
        "negfb: note: " in capsys.readouterr().err and json.loads(finished.read_text()) == results
    )
    # and the run's own record of its settings, predating run identities, is refused
    saved = out / "point2d" / "0" / "config.json"
    saved.write_text(
        json.dumps({k: v for k, v in json.loads(saved.read_text()).items() if k != "demos_sha256"})
    )
    _refused([*args, "--resume"], capsys, str(saved), "predates run identities")


# 2 and 3. a fresh run refuses any leftover of a run; a resume rewrites the log


@pytest.mark.parametrize("name", [n for n in RUN_FILES if n != "config.json"])
def test_a_fresh_run_refuses_a_folder_holding_part_of_a_run(name, inputs, capsys):
    """Another run's state/ (or its log, results, recordings) without its config.json: not adopted."""
    first = inputs / "first"
    assert main(_args(inputs, first, plots=name.endswith((".png", ".svg")))) == 0
    out = inputs / "out"
    out.mkdir()
    if name == "recordings":
        (out / name).mkdir()
    elif (first / name).is_dir():
        shutil.copytree(first / name, out / name)
    else:
        shutil.copy(first / name, out / name)
    before = _files(out)
    shown = name + ("/" if (out / name).is_dir() else "")
    _refused(
        _args(inputs, out), capsys, str(out), f"holds parts of a run ({shown}) but no config.json"
    )
    assert _files(out) == before and not (out / "config.json").exists()


def test_a_fresh_run_refuses_a_finished_run_naming_what_it_holds(inputs, capsys):
    out = inputs / "out"
    assert main(_args(inputs, out, plots=True)) == 0
    _refused(
        _args(inputs, out),
        capsys,
        "already holds a run (config.json, results.json, timings.json, "
        "cycles.jsonl, state/, success.png, success.svg, trial.png)",
        "--resume",
    )


def test_a_resumed_run_rewrites_its_log_from_the_states(inputs):
    """A leftover cycles.jsonl holding extra and doubled lines is rebuilt, not appended to."""
    out = inputs / "out"
    assert main(_args(inputs, out)) == 0
    log = (out / "cycles.jsonl").read_text()
    assert len(log.splitlines()) == TRIALS * 2
    (out / "cycles.jsonl").write_text(log + log + '{"trial": 99, "cycle": 0}\n')
    assert main(_args(inputs, out, "--resume")) == 0
    assert (out / "cycles.jsonl").read_text() == log


# 4. each state file carries its run's identity and its trial number


def test_a_state_copied_over_another_trials_is_refused(inputs, capsys):
    out = inputs / "out"
    assert main(_args(inputs, out)) == 0
    victim = out / "state" / "trial_00001.npz"
    shutil.copy(out / "state" / "trial_00000.npz", victim)
    before = _files(out)
    _refused(
        _args(inputs, out, "--resume"),
        capsys,
        str(victim),
        "field 'trial'",
        "the state of another trial, not of trial 1",
    )
    assert _files(out) == before


def test_a_state_of_another_run_is_refused(inputs, capsys):
    """Trial 1's state from a run with another seed, copied in: its run_sha256 is not this run's."""
    other, out = inputs / "other", inputs / "out"
    assert main(_args(inputs, other, "--seed", "7")) == 0
    assert main(_args(inputs, out)) == 0
    shutil.copy(other / "state" / "trial_00001.npz", out / "state" / "trial_00001.npz")
    before = _files(out)
    _refused(
        _args(inputs, out, "--resume"),
        capsys,
        str(out / "state" / "trial_00001.npz"),
        "field 'run_sha256'",
        "belongs to another run",
    )
    assert _files(out) == before


def test_a_state_without_a_run_identity_or_of_no_trial_is_refused(inputs, capsys):
    out = inputs / "out"
    assert main(_args(inputs, out)) == 0
    state = out / "state" / "trial_00000.npz"
    policy, extra = load_policy(state)
    save_policy(
        policy, state, {"trial": 0, "records": extra["records"]}
    )  # as written before identities
    _refused(_args(inputs, out, "--resume"), capsys, str(state), "field 'run_sha256'", "missing")
    save_policy(policy, state, extra)
    stray = out / "state" / "trial_00005.npz"
    shutil.copy(state, stray)
    _refused(
        _args(inputs, out, "--resume"), capsys, str(stray), "not the state of a trial of this run"
    )
    stray.unlink()
    assert main(_args(inputs, out, "--resume")) == 0  # the control: its own states are accepted


# 5. nothing is written before every input has been checked


def test_too_few_demonstrations_through_the_api_writes_nothing(demos, tmp_path):
    config = ExperimentConfig(n_demos=len(demos) + 1, cycles=0, trials=1, policy=SMALL)
    with pytest.raises(
        InputError, match=f"holds {len(demos)} demonstrations, fewer than the {len(demos) + 1}"
    ):
        run_experiment(
            config, demos, lambda: SampleGenerator(np.zeros(2)), MiddleIsBlocked, tmp_path / "out"
        )
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_writes_nothing(inputs, capsys, monkeypatch):
    distributed = pytest.importorskip("distributed")

    def unreachable(address, timeout):  # noqa: ANN001, ANN202
        raise OSError(f"Timed out trying to connect to {address}")

    monkeypatch.setattr(distributed, "Client", unreachable)
    out = inputs / "out"
    _refused(
        _args(inputs, out, "--scheduler", "tcp://127.0.0.1:9"),
        capsys,
        "--scheduler",
        "cannot reach",
    )
    assert not out.exists()


def test_a_bad_state_on_resume_leaves_the_log_alone(inputs, capsys):
    out = inputs / "out"
    assert main(_args(inputs, out)) == 0
    (out / "results.json").unlink()
    (out / "cycles.jsonl").write_text("not the rebuilt log\n")
    (out / "state" / "trial_00001.npz").write_bytes(b"torn")
    _refused(
        _args(inputs, out, "--resume"), capsys, "trial_00001.npz", "not a readable policy state"
    )
    assert (out / "cycles.jsonl").read_text() == "not the rebuilt log\n" and not (
        out / "results.json"
    ).exists()


# 6. --jobs


@pytest.mark.parametrize("jobs", ["0", "-1", "-4"])
def test_jobs_below_one_is_refused_before_anything_is_written(jobs, inputs, capsys):
    out = inputs / "out"
    _refused(
        _args(inputs, out, "--jobs", jobs), capsys, "--jobs", f"must be at least 1, got {jobs}"
    )
    assert not out.exists()


class _Spy(joblib.Parallel):
    """Records the workers asked for, then runs the trials in this process."""

    asked: list[int] = []

    def __init__(self, n_jobs=None, **kwargs):  # noqa: ANN001, ANN003
        _Spy.asked.append(n_jobs)
        super().__init__(n_jobs=1, **kwargs)


@pytest.mark.parametrize(
    ("jobs", "trials", "extra", "workers", "note"),
    [
        (8, 8, (), 2, True),  # capped at the CPUs
        (8, 3, ("--oversubscribe",), 3, False),  # forced above them, but no more than the trials
        (8, 2, (), 2, True),
        (2, 8, (), 2, False),
    ],
)
def test_jobs_are_capped_at_the_cpus_and_the_trials(
    jobs, trials, extra, workers, note, tmp_path, capsys, monkeypatch
):
    monkeypatch.setattr("negfb_control.threads.available_cpus", lambda: 2)
    monkeypatch.setattr(joblib, "Parallel", _Spy)
    _Spy.asked = []
    assert (
        main(
            [
                "feedback",
                "--task",
                "planar_simple",
                "--trials",
                str(trials),
                "--cycles",
                "0",
                "--cells",
                "16",
                "--quiet",
                "--jobs",
                str(jobs),
                *extra,
            ]
        )
        == 0
    )
    assert _Spy.asked == [workers]
    err = capsys.readouterr().err
    assert (f"--jobs {jobs} lowered to 2" in err) == note


def test_one_job_runs_in_this_process(tmp_path, monkeypatch):
    monkeypatch.setattr(joblib, "Parallel", _Spy)
    _Spy.asked = []
    assert (
        main(
            [
                "feedback",
                "--task",
                "planar_simple",
                "--trials",
                "2",
                "--cycles",
                "0",
                "--cells",
                "16",
                "--quiet",
            ]
        )
        == 0
    )
    assert _Spy.asked == []


def test_a_setting_of_another_type_is_a_difference(inputs, capsys):
    """In an edited config.json, ``"trials": 2.0`` equals 2 and ``"cycles": true`` equals 1 in
    Python; neither is this run's setting."""
    out = inputs / "typed"
    assert main(_args(inputs, out)) == 0  # cycles 1
    saved = json.loads((out / "config.json").read_text())
    for name, value in (("trials", float(saved["trials"])), ("cycles", True)):
        (out / "config.json").write_text(json.dumps(dict(saved, **{name: value})))
        _refused([*_args(inputs, out), "--resume"], capsys, f"{name} differs")
