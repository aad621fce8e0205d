"""Resuming trusts the trial states, not the summaries: ``results.json`` is rebuilt from the
states (a disagreeing one rewritten, with a note); a folder whose paths are of the wrong kind
is refused before anything is written; run sizes are bounded before anything is allocated;
``--scheduler`` is parsed and reached under a deadline; ``--demos`` runs default to a few trials."""

from __future__ import annotations

import argparse
import hashlib
import http.server
import json
import re
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from negfb import main
from negfb_control.errors import InputError
from negfb_control.policies import PolicyConfig, SettingError
from negfb_control.runs.cluster import check_scheduler_address
from negfb_control.runs.config import MAX_CYCLE_RECORDS, MAX_CYCLES, MAX_TRIALS, ExperimentConfig
from negfb_control.runs.execute import run_experiment
from negfb_control.sampling import SampleGenerator
from tests.negfb_control.test_feedback import MiddleIsBlocked

SMALL = PolicyConfig(n_steps=30, n_cells=24, n_components=4)
CONFIG = ExperimentConfig(method="poe", n_demos=2, cycles=2, trials=3, seed=4, policy=SMALL)


def _generator() -> SampleGenerator:
    return SampleGenerator(np.zeros(2))


def _tree(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): (
            "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
        )
        for p in sorted(folder.rglob("*"))
    }


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, dict]:
    from tests.conftest import ambiguous_demos

    pool = ambiguous_demos(np.random.default_rng(0))
    out = tmp_path_factory.mktemp("trust") / "run"
    results = run_experiment(CONFIG, pool, _generator, MiddleIsBlocked, out)
    return out, {"pool": pool, "results": results}


def _copy(finished, tmp_path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(finished[0], run)
    return run


def _resume(finished, run: Path, notes: list[str] | None = None) -> dict:
    return run_experiment(
        CONFIG,
        finished[1]["pool"],
        _generator,
        MiddleIsBlocked,
        run,
        resume=True,
        notes=None if notes is None else notes.append,
    )


def test_an_edited_success_rate_is_rebuilt_from_the_states_and_said_so(finished, tmp_path):
    run = _copy(finished, tmp_path)
    edited = json.loads((run / "results.json").read_text())
    edited["success_rate"][0] = 0.77
    (run / "results.json").write_text(json.dumps(edited))
    notes: list[str] = []
    assert _resume(finished, run, notes) == finished[1]["results"]
    assert (
        json.loads((run / "results.json").read_text())["success_rate"]
        == finished[1]["results"]["success_rate"]
    )
    assert len(notes) == 1 and "success_rate disagreed with the trial states; rewritten" in notes[0]


def test_an_unchanged_results_json_gets_no_note(finished, tmp_path):
    notes: list[str] = []
    assert _resume(finished, _copy(finished, tmp_path), notes) == finished[1]["results"]
    assert notes == []


@pytest.mark.parametrize(
    "content", ['{"config": {}}', '{"success_rate": "0.77"}', "[1, 2]", "{not json"]
)
def test_a_results_json_missing_or_mangling_its_rates_is_rebuilt(content, finished, tmp_path):
    run = _copy(finished, tmp_path)
    (run / "results.json").write_text(content)
    notes: list[str] = []
    assert _resume(finished, run, notes) == finished[1]["results"] and len(notes) == 1


@pytest.mark.parametrize("name", ["state/trial_00001.npz", "state"])
def test_a_finished_run_whose_states_are_missing_is_refused(name, finished, tmp_path):
    run = _copy(finished, tmp_path)
    shutil.rmtree(run / name) if (run / name).is_dir() else (run / name).unlink()
    before = _tree(run)
    with pytest.raises(InputError, match="results.json says the run finished") as err:
        _resume(finished, run)
    assert "\n" not in str(err.value) and "trial_0000" in str(err.value)
    assert _tree(run) == before


@pytest.mark.parametrize(
    "name, make",
    [
        ("state", "file"),
        ("cycles.jsonl", "folder"),
        ("results.json", "folder"),
        ("timings.json", "folder"),
        ("config.json", "folder"),
        ("state/trial_00002.npz", "folder"),
        ("recordings", "file"),
        (".results.json.abc.tmp", "folder"),
        ("state/.x.npz.tmp", "folder"),
    ],
)
def test_a_path_of_the_wrong_kind_is_refused_before_anything_is_written(
    name, make, finished, tmp_path
):
    run = _copy(finished, tmp_path)
    path = run / name
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()
    path.mkdir() if make == "folder" else path.write_text("x")
    before = _tree(run)
    with pytest.raises(InputError) as err:
        _resume(finished, run)
    assert str(err.value).startswith(str(path) + ": ") and "\n" not in str(err.value)
    assert _tree(run) == before  # cycles.jsonl not truncated, nothing rewritten


def test_state_replaced_by_a_file_on_the_command_line_keeps_the_log(tmp_path, capsys):
    out = tmp_path / "run"
    args = [
        "feedback",
        "--task",
        "planar_simple",
        "--trials",
        "2",
        "--cycles",
        "1",
        "--cells",
        "16",
        "--quiet",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    shutil.rmtree(out / "state")
    (out / "state").write_text("not a folder")
    before = _tree(out)
    capsys.readouterr()
    assert main([*args, "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{out / 'state'}: is a file" in err[0]
    assert _tree(out) == before and len((out / "cycles.jsonl").read_text().splitlines()) == 2 * 2


def test_experiment_resume_rebuilds_a_mangled_results_json(tmp_path, capsys):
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
    runs = sorted((out / "slalom_methods").glob("*/results.json"))
    good = json.loads(runs[0].read_text())
    runs[0].write_text(json.dumps({**good, "success_rate": [0.77]}))
    runs[1].write_text(json.dumps({k: v for k, v in good.items() if k != "success_rate"}))
    capsys.readouterr()
    assert main([*args, "--resume"]) == 0
    captured = capsys.readouterr()
    # the table's rows show the states' rates, not the mangled 77 % (the folder's path, printed
    # below the table, may hold a 77 of its own: pytest-177)
    rows = [line for line in captured.out.splitlines() if line.startswith("| ")]
    assert len(rows) >= 3 and not any(re.search(r"(?<![\d.])77(?![\d.])", row) for row in rows), (
        rows
    )
    assert (
        sum(
            "rewritten from the trial states" in line or "rewritten from them" in line
            for line in captured.err.splitlines()
        )
        == 2
    )
    for path in runs[:2]:
        assert isinstance(json.loads(path.read_text())["success_rate"], list)


# --- run sizes --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "trials, cycles, field",
    [
        (MAX_TRIALS + 1, 0, "trials"),
        (1, MAX_CYCLES + 1, "cycles"),
        (MAX_CYCLE_RECORDS // 10 + 1, 9, "trials"),
        (10**9, 5, "trials"),
    ],
)
def test_run_sizes_are_bounded_in_the_config(trials, cycles, field):
    started = time.monotonic()
    with pytest.raises(SettingError) as err:
        ExperimentConfig(trials=trials, cycles=cycles)
    assert err.value.setting == field and time.monotonic() - started < 1.0


@pytest.mark.parametrize(
    "argv, option",
    [
        (["feedback", "--task", "planar_simple", "--trials", "1000000000", "--resume"], "--trials"),
        (["feedback", "--task", "planar_simple", "--trials", "1000000000"], "--trials"),
        (["feedback", "--task", "planar_simple", "--cycles", "100000"], "--cycles"),
        (
            ["feedback", "--task", "planar_simple", "--trials", "100000", "--cycles", "50"],
            "--trials",
        ),
        (["experiment", "simple_methods", "--trials", "1000000000"], "--trials"),
        (["experiment", "franka_methods", "--robot-trials", "1000000000"], "--robot-trials"),
        (["experiment", "simple_methods", "--cycles", "5000"], "--cycles"),
        (["benchmark", "scenes", "--trials", "1000000000"], "--trials"),
    ],
)
def test_huge_run_sizes_are_one_line_naming_the_option(argv, option, tmp_path, capsys):
    out = tmp_path / "out"
    started = time.monotonic()
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"negfb: error: {option}: "), err
    assert not out.exists() and time.monotonic() - started < 30


# --- --scheduler ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "address",
    [
        "garbage",
        "udp://127.0.0.1:8786",
        "inproc://x",
        "tcp://127.0.0.1",
        "127.0.0.1:0",
        "127.0.0.1:65536",
        "tcp://host:port",
        "tcp://a b:1",
        "tcp://[zz]:1",
        "tcp://127.0.0.1:8786/path",
        "ws://h:1",
        ":8786",
    ],
)
def test_a_malformed_scheduler_address_is_refused(address):
    with pytest.raises(InputError) as err:
        check_scheduler_address(address)
    assert str(err.value).startswith("--scheduler: ") and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "address, expected",
    [
        ("127.0.0.1:8786", "tcp://127.0.0.1:8786"),
        ("tcp://sched.local:1", "tcp://sched.local:1"),
        ("[::1]:8786", "tcp://[::1]:8786"),
    ],
)
def test_a_scheduler_address_is_normalised(address, expected):
    assert check_scheduler_address(address) == expected


def test_an_http_server_where_the_scheduler_should_be_is_one_line_within_the_timeout(
    monkeypatch, capsys, tmp_path
):
    pytest.importorskip("distributed")
    import negfb_control.runs.cluster as cluster

    monkeypatch.setattr(cluster, "SCHEDULER_TIMEOUT_S", 1.0)

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args: object) -> None:  # its log is not the command's stderr
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        started = time.monotonic()
        code = main(
            [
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
                "--scheduler",
                f"127.0.0.1:{server.server_address[1]}",
                "--out",
                str(tmp_path / "o"),
            ]
        )
        elapsed = time.monotonic() - started
    finally:
        server.shutdown()
        server.server_close()
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        code == 2 and len(err) == 1 and err[0].startswith("negfb: error: --scheduler: cannot reach")
    ), err
    assert elapsed < 60 and not (tmp_path / "o").exists()


# --- --trials with --demos ---------------------------------------------------------------


def test_demos_runs_default_to_a_few_trials_and_help_says_so(capsys):
    from negfb.feedback_cmd import BUNDLED_TRIALS, DEMOS_TRIALS, trials_from_args

    assert trials_from_args(argparse.Namespace(trials=None, demos="mine.csv")) == DEMOS_TRIALS < 10
    assert trials_from_args(argparse.Namespace(trials=None, demos=None)) == BUNDLED_TRIALS == 100
    assert trials_from_args(argparse.Namespace(trials=7, demos="mine.csv")) == 7
    with pytest.raises(SystemExit):
        main(["feedback", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert (
        f"{DEMOS_TRIALS} with --demos" in help_text
        and f"{BUNDLED_TRIALS} with a bundled task" in help_text
    )


@pytest.mark.parametrize(
    "content",
    [
        '{"config": {}, "n_trials": 1, "solved_by": [0.5]}',
        '{"config": {}, "n_trials": 1, "success_rate": "0.77", "solved_by": [0.5]}',
        '{"config": {}, "n_trials": 1, "success_rate": [0.5], "solved_by": [0.5], '
        '"success_interval": [[0.1]]}',
        "[]",
    ],
)
def test_the_report_refuses_a_mangled_results_json_of_a_group_not_run(content, tmp_path):
    """``experiment`` writes its report from every group's runs, including those not run this time."""
    from negfb.experiment_cmd import RunFolders
    from negfb.paper_catalogue import GROUPS, run_name

    spec = GROUPS["simple_methods"].runs[0]
    path = tmp_path / "simple_methods" / run_name(spec.label) / "results.json"
    path.parent.mkdir(parents=True)
    path.write_text(content)
    with pytest.raises(InputError) as err:
        RunFolders(tmp_path).results("simple_methods", spec.label)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)
