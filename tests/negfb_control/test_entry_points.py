"""Every entry point ends bad input with one line naming the option or file, exit 2, nothing written.

And an interrupted run (Ctrl-C, SIGTERM) says how to resume, exits 130 or 143, and resumes.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from negfb import main
from negfb_control.errors import InputError
from negfb_control.feedback import CycleRecord

ROOT = Path(__file__).resolve().parents[2]
GOOD_CSV = "demo,t,x,y\n0,0.0,0,0\n0,0.5,1,1\n0,1.0,2,0\n1,0.0,0,0\n1,0.7,1,-1\n1,1.4,2,0\n"
SCENE = """name = "s"\ndim = 2\nstart = [0.0, 0.0]\ngoal = [2.0, 0.0]\ngoal_tolerance = 0.2\nrobot_radius = 0.1\n
[[obstacles]]\nshape = "sphere"\ncenter = [1.0, 0.0]\nradius = 0.3\n"""


@pytest.fixture
def task(tmp_path) -> list[str]:
    scene, demos = tmp_path / "scene.toml", tmp_path / "demos.csv"
    scene.write_text(SCENE)
    demos.write_text(GOOD_CSV)
    return [
        "--scene",
        str(scene),
        "--demos",
        str(demos),
        "--n-demos",
        "2",
        "--trials",
        "1",
        "--cycles",
        "1",
        "--quiet",
    ]


def _one_line_error(capsys, code: int) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("negfb: error: "), err
    return lines[0]


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*")) if folder.exists() else []


# --- option values ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--seed", "-1"], "--seed: must be a non-negative integer, got -1"),
        (["--avoid-reach", "inf"], "--avoid-reach: must be a finite number, got inf"),
        (["--avoid-reach", "nan"], "--avoid-reach: must be a finite number, got nan"),
        (["--beta=-inf"], "--beta: must be a finite number, got -inf"),
        (["--threshold", "nan"], "--threshold: must be a finite number"),
        (["--sample-step", "inf"], "--sample-step: must be a finite number"),
        (
            ["--cells", "100000"],
            "--cells: 100000 cells per axis in 2-D need a density grid of 100000^2 cells x 100 "
            "phases x 8 bytes = 7.3 TiB, over the 256 MiB budget (at most 579 cells per axis here)",
        ),
        (
            ["--mask-cells", "100000"],
            "--mask-cells: 100000 cells per axis in 2-D need a mask of 100000^2 cells x 8 "
            "bytes = 74.5 GiB",
        ),
    ],
)
def test_feedback_bad_option_values_are_named(args, expected, task, tmp_path, capsys):
    out = tmp_path / "out"
    line = _one_line_error(capsys, main(["feedback", *task, "--out", str(out), *args]))
    assert expected in line
    assert not out.exists()


def test_grid_budget_allows_its_stated_maximum(task, tmp_path, capsys):
    from negfb.checks import check_grid_budget

    check_grid_budget(579, 5792, 100, 2)  # the largest the message above allows
    with pytest.raises(InputError, match="--cells"):
        check_grid_budget(580, 30, 100, 2)
    with pytest.raises(InputError, match="--mask-cells"):
        check_grid_budget(24, 5793, 100, 2)


@pytest.mark.parametrize(
    "command",
    [
        ["demos", "--task", "planar_simple", "--out", "{tmp}/d.csv", "--seed", "-3"],
        ["inspect", "--task", "planar_simple", "--out", "{tmp}/i.png", "--seed", "-3"],
        ["demo", "--out", "{tmp}/demo", "--seed", "-3", "--trials", "1", "--no-franka"],
        ["experiment", "simple_methods", "--out", "{tmp}/exp", "--seed", "-3"],
    ],
)
def test_negative_seed_is_refused_by_every_command(command, tmp_path, capsys):
    argv = [a.format(tmp=tmp_path) for a in command]
    line = _one_line_error(capsys, main(argv))
    assert "--seed: must be a non-negative integer, got -3" in line
    assert _files(tmp_path) == []


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--components", "0"], "--components: must be at least 1, got 0"),
        (["--valley", "inf"], "--valley: must be a finite number"),
        (["--valley", "2"], "--valley: is a fraction in (0, 1], got 2.0"),
        (["--threshold", "150"], "threshold is a percentage"),
    ],
)
def test_inspect_bad_option_values_are_named(args, expected, tmp_path, capsys):
    out = tmp_path / "i.png"
    line = _one_line_error(
        capsys, main(["inspect", "--task", "planar_simple", "--out", str(out), *args])
    )
    assert expected in line
    assert not out.exists()


# --- output paths -----------------------------------------------------------------------


def test_out_that_is_a_regular_file(task, tmp_path, capsys):
    out = tmp_path / "out"
    out.write_text("keep me")
    line = _one_line_error(capsys, main(["feedback", *task, "--out", str(out)]))
    assert f"--out: {out} is a file, not a folder" in line
    assert out.read_text() == "keep me"


def test_out_under_a_regular_file(task, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = blocker / "run"
    line = _one_line_error(capsys, main(["feedback", *task, "--out", str(out)]))
    assert f"--out: {out} cannot be created: {blocker} is a file, not a folder" in line


def _read_only_folder(tmp_path: Path) -> Path:
    """A folder this process cannot write in: mode 0555, or (as root, who ignores modes) /proc."""
    if os.geteuid() != 0:
        folder = tmp_path / "ro"
        folder.mkdir()
        folder.chmod(0o555)
        return folder
    proc = Path("/proc/self")
    try:
        (proc / ".probe").touch()
    except OSError:
        return proc
    pytest.skip("running as root with no read-only folder to try")


@pytest.mark.parametrize("command", ["feedback", "demo", "experiment"])
def test_out_in_a_read_only_folder(command, task, tmp_path, capsys):
    folder = _read_only_folder(tmp_path)
    out = folder / "run"
    argv = {
        "feedback": ["feedback", *task],
        "demo": ["demo", "--trials", "1", "--no-franka", "--quiet"],
        "experiment": ["experiment", "simple_methods", "--trials", "1", "--quiet"],
    }[command]
    try:
        line = _one_line_error(capsys, main([*argv, "--out", str(out)]))
    finally:
        folder.chmod(0o755) if folder.is_relative_to(tmp_path) else None
    assert f"--out: {out} cannot be written: no writing in {folder}" in line
    assert not out.exists()


@pytest.mark.parametrize(
    ("command", "option"),
    [
        (["demos", "--task", "planar_simple", "--out"], "--out"),
        (["inspect", "--task", "planar_simple", "--out"], "--out"),
    ],
)
def test_output_file_commands_check_their_folder(command, option, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    target = blocker / ("d.csv" if command[0] == "demos" else "i.png")
    line = _one_line_error(capsys, main([*command, str(target)]))
    assert f"{option}: {target} cannot be created: {blocker} is a file" in line
    folder = tmp_path / "a.png"
    folder.mkdir()
    if command[0] == "inspect":
        line = _one_line_error(capsys, main([*command, str(folder)]))
        assert f"--out: {folder} is a folder, not a file" in line


def test_write_probe_leaves_nothing_behind(tmp_path):
    from negfb.checks import check_output_folder

    check_output_folder(tmp_path / "new" / "run")
    check_output_folder(tmp_path)
    assert _files(tmp_path) == []


# --- config.json given to --resume ------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ('{"method": "poe", "trials": ', "not valid JSON (truncated or edited?)"),
        ("[1, 2, 3]", "holds a JSON list, not the dict of the run's settings"),
        ('"poe"', "holds a JSON str"),
        (b"\xff\xfe{}", "not UTF-8 text"),
    ],
)
def test_resume_with_a_crafted_or_truncated_config_json(content, expected, task, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["feedback", *task, "--out", str(out)]) == 0
    capsys.readouterr()
    config = out / "config.json"
    config.write_bytes(content if isinstance(content, bytes) else content.encode())
    (out / "results.json").unlink()
    before = {p: p.read_bytes() for p in _files(out) if p.is_file()}
    line = _one_line_error(capsys, main(["feedback", *task, "--out", str(out), "--resume"]))
    assert str(config) in line and expected in line
    assert {p: p.read_bytes() for p in _files(out) if p.is_file()} == before


def test_experiment_with_a_truncated_results_json(tmp_path, capsys, monkeypatch):
    from negfb import experiment_cmd
    from negfb.paper_catalogue import GROUPS

    spec = GROUPS["simple_methods"].runs[0]
    finished = tmp_path / "exp" / "simple_methods" / spec.run_name / "results.json"
    finished.parent.mkdir(parents=True)
    finished.write_text('{"config": {"meth')
    monkeypatch.setattr(experiment_cmd, "_write_report", lambda out: out / "report.md")
    line = _one_line_error(
        capsys,
        main(
            [
                "experiment",
                "simple_methods",
                "--out",
                str(tmp_path / "exp"),
                "--trials",
                "1",
                "--cycles",
                "0",
                "--quiet",
                "--resume",
            ]
        ),
    )
    # results.json is never trusted: without the run's config.json and states it is a part of a run, refused
    assert str(finished.parent) in line and "results.json" in line and "no config.json" in line


# --- replay -----------------------------------------------------------------------------


@pytest.mark.parametrize("port", ["-1", "70000"])
def test_replay_port_out_of_range_is_refused_before_drake(port, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pydrake", None)  # importing Drake would fail the test
    rec = tmp_path / "r.npz"
    rec.write_bytes(b"")
    line = _one_line_error(capsys, main(["replay", str(rec), "--port", port]))
    assert f"--port: must be a TCP port in 1..65535, or 0 for any free port; got {port}" in line


def test_make_meshcat_refuses_a_port_out_of_range_before_drake(monkeypatch):
    from sims.replay import make_meshcat

    monkeypatch.setitem(sys.modules, "pydrake", None)
    for port in (-1, 65536):
        with pytest.raises(InputError, match=f"got {port}"):
            make_meshcat(port)


def _run_with_recordings(tmp_path: Path) -> tuple[Path, list[dict]]:
    run = tmp_path / "run"
    (run / "recordings").mkdir(parents=True)
    records = []
    for cycle in range(3):
        name = f"rec{cycle}.npz"
        (run / "recordings" / name).write_bytes(b"not a recording")
        records.append(
            CycleRecord(
                cycle, "poe", "collision", {}, 0.1, {}, 10, {}, details={"recording": name}, trial=0
            ).to_json()
        )
    return run, records


def test_cycle_log_with_a_half_written_last_line_is_replayable(tmp_path):
    from sims.replay import find_recordings

    run, records = _run_with_recordings(tmp_path)
    whole = "".join(json.dumps(r) + "\n" for r in records)
    cut = (
        whole[: whole.rindex("\n", 0, len(whole) - 1) + 1] + json.dumps(records[-1])[:25]
    )  # a kill mid-write
    (run / "cycles.jsonl").write_text(cut)
    warned = []
    found = find_recordings(run, warn=warned.append)
    assert [r.cycle for r, _ in found] == [0, 1]
    assert (
        len(warned) == 1 and "line 3 is half-written" in warned[0] and "cycles.jsonl" in warned[0]
    )


def test_replay_command_warns_on_a_half_written_last_line_and_goes_on(tmp_path, capsys):
    run, records = _run_with_recordings(tmp_path)
    (run / "cycles.jsonl").write_text(
        "".join(json.dumps(r) + "\n" for r in records[:2]) + '{"trial": 0, "cyc'
    )
    code = main(["replay", str(run), "--port", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2  # it got past the log to the recordings (fakes here), which it names
    assert err[0].startswith("negfb: warning: ") and "line 3 is half-written" in err[0]
    assert (
        err[1].startswith("negfb: error: ")
        and "rec1.npz: not a recording" in err[1]
        and len(err) == 2
    )


@pytest.mark.parametrize(
    ("log", "expected"),
    [
        ('{"trial": 0, "cyc\n{"trial": 0, "cycle": 1}\n', "line 1 is not a cycle record"),
        ("[1, 2]\n", "line 1 is not a cycle record (a JSON list, not an object)"),
        ('{"trial": "zero", "cycle": 0, "details": {"recording": "rec0.npz"}}\n', "not an integer"),
    ],
)
def test_replay_refuses_a_corrupt_cycle_log(log, expected, tmp_path, capsys):
    run, _ = _run_with_recordings(tmp_path)
    (run / "cycles.jsonl").write_text(log)
    line = _one_line_error(capsys, main(["replay", str(run)]))
    assert str(run / "cycles.jsonl") in line and expected in line


def test_replay_of_a_crafted_recording_is_an_input_error(tmp_path, capsys):
    from sims.replay import _ARRAYS

    rec = tmp_path / "r.npz"
    np.savez(
        rec, meta=np.frombuffer(b"[1, 2]", dtype=np.uint8), **{k: np.zeros(3) for k in _ARRAYS}
    )
    line = _one_line_error(capsys, main(["replay", str(rec)]))
    assert f"{rec}: not a recording" in line and "metadata" in line


# --- the human judge without standard input ---------------------------------------------


class _Inner:
    def execute(self, plan):
        from negfb_control.interfaces import Outcome

        return Outcome("success", {}, 0.1, {"recording": "r.npz"})


def test_human_judge_with_stdin_at_its_end_stops_with_a_named_error():
    from negfb_control.interfaces import Plan
    from sims.judge import HumanJudgeExecutor

    def closed(question: str) -> str:
        raise EOFError

    judge = HumanJudgeExecutor(_Inner(), ask=closed, say=lambda s: None, write_html=False)
    with pytest.raises(InputError) as info:
        judge.execute(Plan(None))
    assert "--judge human" in str(info.value) and "standard input ended" in str(info.value)


def test_human_judge_with_stdin_closed_is_refused_before_the_run(
    task, tmp_path, capsys, monkeypatch
):
    monkeypatch.setattr(sys, "stdin", None)
    out = tmp_path / "out"
    line = _one_line_error(
        capsys,
        main(["feedback", *task, "--out", str(out), "--judge", "human", "--executor", "drake"]),
    )
    assert "--judge human: asks a person for each verdict, but standard input is closed" in line
    assert not out.exists()


# --- interrupted runs -------------------------------------------------------------------


def _as_from_a_terminal() -> None:
    """In the child: SIGINT as a terminal leaves it, so that Python turns it into KeyboardInterrupt.

    A test runner started in the background by a non-interactive shell (``cmd &``) has SIGINT
    ignored, and a child inherits that: Ctrl-C would then never reach the run.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(out: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "negfb",
            "feedback",
            "--task",
            "planar_simple",
            "--trials",
            "12",
            "--cycles",
            "2",
            "--seed",
            "3",
            "--quiet",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_as_from_a_terminal,
    )


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_interrupted_run_says_how_to_resume_and_resumes(sig, status, tmp_path, capsys):
    out = tmp_path / "run"
    proc = _start(out)
    deadline = time.monotonic() + 120
    while (
        not ((out / "cycles.jsonl").exists() and (out / "cycles.jsonl").stat().st_size)
        and proc.poll() is None
    ):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "negfb: interrupted; resume with: negfb feedback "
    ), err
    assert not (out / "results.json").exists()
    command = shlex.split(lines[0].split("resume with: ", 1)[1])
    assert command[-1] == "--resume"
    assert main(command[1:]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["n_trials"] == 12
    keys = [
        (r["trial"], r["cycle"])
        for r in map(json.loads, (out / "cycles.jsonl").read_text().splitlines())
    ]
    assert len(keys) == len(set(keys))


def test_interrupt_message_without_out_and_before_a_run_started(tmp_path):
    from negfb import build_parser, interrupted_message

    args = build_parser().parse_args(["feedback", "--task", "planar_simple"])
    assert interrupted_message(args, []) == "interrupted; nothing was written (no --out)"
    argv = ["feedback", "--task", "planar_simple", "--out", str(tmp_path / "new")]
    args = build_parser().parse_args(argv)
    assert interrupted_message(args, argv).startswith(
        "interrupted before the run started; nothing to resume"
    )


def _listening_addresses(port: int) -> list[str]:
    """Local addresses (hex, as the kernel lists them) of the sockets listening on ``port``."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not Path(table).exists():
            continue
        for row in Path(table).read_text().splitlines()[1:]:
            local, state = row.split()[1], row.split()[3]
            address, hex_port = local.rsplit(":", 1)
            if state == "0A" and int(hex_port, 16) == port:
                found.append(address)
    return found


@pytest.mark.drake
@pytest.mark.skipif(
    not Path("/proc/net/tcp").exists(), reason="reads the kernel's socket table (Linux)"
)
def test_meshcat_listens_on_localhost_only():
    from sims.replay import make_meshcat

    mc = make_meshcat(0)
    addresses = _listening_addresses(mc.port())
    loopback = {"0100007F", "00000000000000000000000001000000", "0000000000000000FFFF00000100007F"}
    assert addresses, "no listening socket found for meshcat's port"
    assert set(addresses) <= loopback, addresses  # 00000000 would be every interface
