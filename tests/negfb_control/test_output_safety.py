"""Outputs never overwrite an input or another command's run; one writer per run folder; a
write or standard-output failure ends in one line.

Each refusal is one line on stderr naming the path, exit status 2, and the files around it
unchanged (hashed before and after).
"""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from negfb import main
from negfb_control import io as nio
from negfb_control.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
TINY = ["--task", "planar_simple", "--trials", "2", "--cycles", "1", "--cells", "16", "--quiet"]
LONG = "a" * 300


def _tree(folder: Path) -> dict[str, str]:
    """Every path under ``folder`` (links not followed) with its bytes' SHA-256, or where a link points."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(folder))] = "-> " + os.readlink(p)
        elif p.is_dir():
            out[str(p.relative_to(folder))] = "dir"
        else:
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _refused(capsys, argv: list[str], *named: str) -> str:
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("negfb: error: "), err
    for name in named:
        assert name in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """A tiny finished feedback run (two trials, one cycle)."""
    run = tmp_path_factory.mktemp("safety") / "run"
    assert main(["feedback", *TINY, "--out", str(run)]) == 0
    return run


@pytest.fixture
def world(finished_run, tmp_path) -> Path:
    """tmp_path holding ``run/`` (a copy of the finished run), ``rec.npz`` and ``scene.toml``."""
    shutil.copytree(finished_run, tmp_path / "run")
    (tmp_path / "rec.npz").write_bytes(b"a recording\n")
    shutil.copy(ROOT / "models" / "scenes" / "planar_simple.toml", tmp_path / "scene.toml")
    return tmp_path


# --- outputs pointed at inputs and at runs ---------------------------------------------------


@pytest.mark.parametrize(
    "target",
    [
        "run/config.json",
        "run/state/trial_00000.npz",
        "run/cycles.jsonl",
        "run/results.json",
        "run/success.png",
    ],
)
@pytest.mark.parametrize("force", [False, True])
def test_replay_html_never_replaces_a_run_file(target, force, world, capsys):
    before = _tree(world)
    _refused(
        capsys,
        [
            "replay",
            str(world / "run"),
            "--html",
            str(world / target),
            *(["--force"] if force else []),
        ],
        "--html",
        str(world / target),
    )
    assert _tree(world) == before


@pytest.mark.parametrize("force", [False, True])
def test_replay_html_never_replaces_the_recording_it_replays(force, world, capsys):
    before = _tree(world)
    line = _refused(
        capsys,
        [
            "replay",
            str(world / "rec.npz"),
            "--html",
            str(world / "rec.npz"),
            *(["--force"] if force else []),
        ],
        "RUN",
    )
    assert "input" in line
    assert _tree(world) == before


def test_an_output_through_a_link_to_an_input_is_refused(world, capsys):
    (world / "alias.npz").symlink_to("rec.npz")
    before = _tree(world)
    _refused(
        capsys,
        ["replay", str(world / "rec.npz"), "--html", str(world / "alias.npz"), "--force"],
        "input",
    )
    assert _tree(world) == before


@pytest.mark.parametrize(
    "command", [["inspect", "--task", "planar_simple"], ["demos", "--task", "planar_simple"]]
)
def test_a_file_output_inside_a_run_needs_force_and_a_run_file_is_never_replaced(
    command, world, capsys
):
    before = _tree(world)
    name = "new.png" if command[0] == "inspect" else "new.csv"
    _refused(capsys, [*command, "--out", str(world / "run" / name)], "--force", str(world / "run"))
    own = "success.png" if command[0] == "inspect" else "state/trial_00001.npz"
    _refused(capsys, [*command, "--out", str(world / "run" / own), "--force"], "a file of the run")
    assert _tree(world) == before


def test_inspect_replaces_an_existing_plot_only_with_force(world, capsys):
    plot = world / "plot.png"
    plot.write_bytes(b"kept")
    _refused(
        capsys, ["inspect", "--task", "planar_simple", "--out", str(plot)], "exists", "--force"
    )
    assert plot.read_bytes() == b"kept"
    assert main(["inspect", "--task", "planar_simple", "--out", str(plot), "--force"]) == 0
    assert plot.read_bytes().startswith(b"\x89PNG")


def test_an_output_that_is_an_input_is_refused_even_with_force(world, capsys):
    scene = world / "scene.toml"
    before = _tree(world)
    _refused(
        capsys,
        ["inspect", "--scene", str(scene), "--out", str(scene), "--force"],
        "--scene",
        "input",
    )
    _refused(
        capsys, ["demos", "--scene", str(scene), "--out", str(scene), "--force"], "--scene", "input"
    )
    assert _tree(world) == before


def test_demo_refuses_a_folder_holding_another_commands_run(world, capsys):
    before = _tree(world)
    for force in ([], ["--force"]):
        _refused(
            capsys,
            ["demo", "--no-franka", "--quiet", "--out", str(world / "run"), *force],
            str(world / "run"),
            "another command's run",
        )
    other = world / "exp"
    other.mkdir()
    (other / "report.md").write_text("# negfb_control: the paper's experiments, regenerated\n")
    before = _tree(world)
    _refused(
        capsys, ["demo", "--no-franka", "--quiet", "--out", str(other), "--force"], "not a demo's"
    )
    assert _tree(world) == before


def test_an_output_folder_inside_a_runs_state_is_refused(world, capsys):
    before = _tree(world)
    _refused(
        capsys,
        ["feedback", *TINY, "--out", str(world / "run" / "state")],
        "among the files of the run",
    )
    assert _tree(world) == before


# --- paths that name nothing usable --------------------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["feedback", *TINY, "--out", ""],
        ["demo", "--out", ""],
        ["demos", "--task", "planar_simple", "--out", ""],
        ["inspect", "--task", "planar_simple", "--out", ""],
        ["replay", "run", "--html", ""],
        ["replay", ""],
        ["inspect", "--scene", "", "--out", "x.png"],
        ["feedback", "--task", "planar_simple", "--demos", " "],
    ],
)
def test_an_empty_path_is_refused(argv, world, capsys, monkeypatch):
    monkeypatch.chdir(world)
    before = _tree(world)
    _refused(capsys, argv, "empty path")
    assert _tree(world) == before


@pytest.mark.parametrize(
    "argv",
    [
        lambda w: ["feedback", *TINY, "--out", str(w / LONG)],
        lambda w: ["feedback", *TINY, "--out", str(w / "/".join(["b" * 200] * 25))],
        lambda w: ["inspect", "--task", "planar_simple", "--out", str(w / LONG / "x.png")],
        lambda w: ["demos", "--task", "planar_simple", "--out", str(w / (LONG + ".csv"))],
        lambda w: ["demo", "--out", str(w / "/".join(["c" * 250] * 20))],
    ],
)
def test_a_name_too_long_is_one_line(argv, world, capsys):
    before = _tree(world)
    _refused(capsys, argv(world), "--out", "too long")
    assert _tree(world) == before


def test_a_legal_long_file_name_is_written(world, capsys):
    name = "d" * 250 + ".csv"
    assert main(["demos", "--task", "planar_simple", "--out", str(world / name)]) == 0
    assert (world / name).stat().st_size > 0
    assert not list(world.glob(".*.tmp"))


def test_atomic_write_of_a_long_name_uses_a_short_temporary_name(tmp_path):
    path = tmp_path / ("e" * 255)
    nio.atomic_write_bytes(path, b"x")
    assert path.read_bytes() == b"x" and sorted(os.listdir(tmp_path)) == [path.name]


@pytest.mark.parametrize("link", ["dangling", "looping"])
@pytest.mark.parametrize("command", ["feedback", "demos", "inspect"])
def test_a_link_to_nowhere_as_the_output_is_one_line(link, command, world, capsys):
    out = world / f"{link}.png"
    out.symlink_to("nowhere" if link == "dangling" else out.name)
    before = _tree(world)
    argv = {
        "feedback": ["feedback", *TINY],
        "demos": ["demos", "--task", "planar_simple"],
        "inspect": ["inspect", "--task", "planar_simple"],
    }[command]
    _refused(capsys, [*argv, "--out", str(out)], str(out), "symbolic link")
    assert _tree(world) == before


def test_a_looping_link_inside_the_output_folder_is_one_line(world, capsys):
    out = world / "fresh"
    out.mkdir()
    (out / "loop").symlink_to("loop")
    before = _tree(world)
    _refused(capsys, ["feedback", *TINY, "--out", str(out)], str(out / "loop"))
    assert _tree(world) == before


# --- one writer per run folder ---------------------------------------------------------------

HOLDER = """
import sys, time
from negfb_control.io import run_lock
with run_lock(sys.argv[1], "negfb feedback --out held"):
    print("locked", flush=True)
    time.sleep(60)
"""


@pytest.fixture
def holder(tmp_path):
    """Start a process holding the run lock of a folder; yields (start(folder) -> pid)."""
    procs = []

    def start(folder: Path) -> int:
        proc = subprocess.Popen(
            [sys.executable, "-c", HOLDER, str(folder)], cwd=ROOT, stdout=subprocess.PIPE, text=True
        )
        procs.append(proc)
        assert proc.stdout.readline().strip() == "locked"
        return proc.pid

    yield start
    for proc in procs:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize("where", ["same", "above", "inside"])
def test_a_second_writer_is_refused_naming_the_holder(where, holder, world, capsys):
    run = world / "run"
    held = {"same": run, "above": world, "inside": run / "state"}[where]
    pid = holder(held)
    before = _tree(world)
    line = _refused(
        capsys,
        ["feedback", *TINY, "--out", str(run), "--resume"],
        f"pid {pid}",
        "negfb feedback --out held",
    )
    assert (where == "same") == ("(in " not in line)
    assert _tree(world) == before


def test_a_lock_left_by_a_dead_process_is_taken_over_quietly(world, capsys):
    run = world / "run"
    (run / nio.LOCK_NAME).write_text("pid 999999\nnegfb feedback --out run\n")
    before = _tree(world)
    _refused(capsys, ["feedback", *TINY, "--trials", "3", "--out", str(run), "--resume"], "trials")
    assert _tree(world) == before  # refused: the stale lock file is left as it was
    capsys.readouterr()
    assert main(["feedback", *TINY, "--out", str(run), "--resume"]) == 0
    err = capsys.readouterr().err
    assert "pid 999999" in err and err.startswith("negfb: note: ")
    assert not (run / nio.LOCK_NAME).exists()


def test_a_refused_fresh_run_leaves_no_folder_and_a_finished_run_no_lock_file(world, capsys):
    out = world / "new" / "run"
    _refused(capsys, ["feedback", *TINY, "--n-demos", "99", "--out", str(out)], "fewer")
    assert not (world / "new").exists()
    assert main(["feedback", *TINY, "--out", str(out)]) == 0
    assert not (out / nio.LOCK_NAME).exists()


def test_run_lock_is_exclusive_and_removed_on_release(tmp_path):
    with nio.run_lock(tmp_path, "first") as lock:
        assert lock.stale is None
        assert (
            nio.lock_holder(tmp_path) == f"pid {os.getpid()} (first)"
        )  # flock: per open file, even in one process
        with pytest.raises(InputError, match="another negfb process"):
            with nio.run_lock(tmp_path / "inner", "second"):
                pass
        assert not (tmp_path / "inner").exists()
        assert (tmp_path / nio.LOCK_NAME).read_text() == f"pid {os.getpid()}\nfirst\n"
    assert not (tmp_path / nio.LOCK_NAME).exists()


@pytest.mark.slow
def test_two_real_writers_of_one_run(tmp_path):
    """A slow run, then ``--resume`` of it while it runs: refused naming the first's pid; the first ends cleanly."""
    out = tmp_path / "run"
    argv = [
        sys.executable,
        "-m",
        "negfb",
        "feedback",
        "--task",
        "planar_simple",
        "--trials",
        "30",
        "--cycles",
        "2",
        "--cells",
        "16",
        "--quiet",
        "--out",
        str(out),
    ]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    first = subprocess.Popen(
        argv, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 120
        while (
            not (out / "config.json").exists()
            and first.poll() is None
            and time.monotonic() < deadline
        ):
            time.sleep(0.05)
        assert first.poll() is None, "the first run ended before the second started"
        second = subprocess.run(
            [*argv, "--resume"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120
        )
        assert first.poll() is None, "the first run ended before the second was refused"
        assert second.returncode == 2, second.stderr
        lines = second.stderr.strip().splitlines()
        assert (
            len(lines) == 1 and f"pid {first.pid}" in lines[0] and "negfb feedback" in lines[0]
        ), second.stderr
        first.terminate()
        assert first.wait(timeout=60) == 143, first.stderr.read()
    finally:
        first.kill()
        first.wait()
    assert not (out / nio.LOCK_NAME).exists()
    resumed = subprocess.run(
        [*argv, "--resume", "--trials", "3"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert (
        resumed.returncode == 2 and "pid" not in resumed.stderr
    )  # refused for its settings, not for a lock


# --- late write failures ----------------------------------------------------------------------


def _fail_on_call(monkeypatch, name: str, n: int, code: int) -> None:
    """Make ``os.<name>`` as negfb_control.io calls it raise OSError(code) from its n-th call on."""
    real = getattr(os, name)
    calls = [0]

    def failing(*args, **kwargs):
        calls[0] += 1
        if calls[0] >= n:
            raise OSError(code, os.strerror(code))
        return real(*args, **kwargs)

    monkeypatch.setattr(nio.os, name, failing)


@pytest.mark.parametrize(
    ("name", "n", "code"),
    [
        ("fsync", 4, errno.ENOSPC),
        ("fsync", 1, errno.ENOSPC),
        ("replace", 3, errno.EACCES),
        ("fsync", 9, errno.EIO),
    ],
)
def test_a_failed_write_is_one_line_and_resume_gives_the_same_results(
    name, n, code, tmp_path, capsys, monkeypatch
):
    reference = tmp_path / "reference"
    assert main(["feedback", *TINY, "--out", str(reference)]) == 0
    out = tmp_path / "run"
    with monkeypatch.context() as m:
        _fail_on_call(m, name, n, code)
        line = _refused(
            capsys,
            ["feedback", *TINY, "--out", str(out)],
            f"(errno {errno.errorcode[code]})",
            os.strerror(code),
            str(out),
        )
    if (out / "config.json").exists():
        assert line.endswith("--out " + str(out) + " --resume")
        assert main(["feedback", *TINY, "--out", str(out), "--resume"]) == 0
    else:
        assert "nothing to resume" in line
        assert main(["feedback", *TINY, "--out", str(out)]) == 0
    assert (out / "results.json").read_bytes() == (reference / "results.json").read_bytes()
    assert not list(out.rglob(".*.tmp")) and not (out / nio.LOCK_NAME).exists()


def test_an_append_that_fails_names_its_file(tmp_path):
    with pytest.raises(OSError) as err:
        with pytest.MonkeyPatch.context() as m:
            _fail_on_call(m, "fsync", 1, errno.ENOSPC)
            nio.append_jsonl(tmp_path / "log.jsonl", {"a": 1})
    assert err.value.errno == errno.ENOSPC and err.value.filename == str(tmp_path / "log.jsonl")
    assert err.value.__suppress_context__


def test_run_lock_refusal_raises_input_error_when_held(tmp_path, holder):
    pid = holder(tmp_path)
    with pytest.raises(InputError, match=f"pid {pid}"):
        with nio.run_lock(tmp_path, "second"):
            pass


# --- standard output ---------------------------------------------------------------------------


def _feedback_proc(out: Path, stdout) -> subprocess.Popen:  # noqa: ANN001
    return subprocess.Popen(
        [sys.executable, "-m", "negfb", "feedback", *TINY, "--out", str(out)],
        cwd=ROOT,
        env={**os.environ, "MPLBACKEND": "Agg"},
        stdout=stdout,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_a_closed_stdout_still_writes_every_file_and_exits_0(tmp_path):
    out = tmp_path / "run"
    read, write = os.pipe()
    os.close(read)  # the reader is gone before anything is printed: every write is EPIPE
    proc = _feedback_proc(out, write)
    os.close(write)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and err == ""
    assert (out / "results.json").exists() and (out / "success.png").exists()


@pytest.mark.slow
def test_stdout_piped_into_head(tmp_path):
    out = tmp_path / "run"
    shell = subprocess.run(
        f"{sys.executable} -m negfb feedback {' '.join(TINY)} --out {out} | head -1",
        shell=True,
        cwd=ROOT,
        env={**os.environ, "MPLBACKEND": "Agg"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert (
        shell.returncode == 0
        and len(shell.stdout.splitlines()) == 1
        and "Traceback" not in shell.stderr
    )
    assert (out / "results.json").exists() and (out / "success.png").exists()


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")
def test_stdout_on_a_full_device_writes_every_file_then_one_line(tmp_path):
    out = tmp_path / "run"
    with open("/dev/full", "w") as full:
        proc = _feedback_proc(out, full)
        _, err = proc.communicate(timeout=300)
    lines = err.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, err
    assert lines[0].startswith("negfb: error: standard output: ") and "ENOSPC" in lines[0]
    assert (out / "results.json").exists() and (out / "success.png").exists()


def test_demo_continues_its_own_folder(world):
    """A demo folder, interrupted before its report or finished, is the demo's own: continued
    (``--force`` replaces it); a new folder is not an earlier demo."""
    from negfb.demo_cmd import _check_demo_folder

    own = world / "demo"
    assert _check_demo_folder(own, force=False) is False
    shutil.copytree(world / "run", own / "planar_simple_poe")
    for name in ("success.png", "success.svg", "trial.png"):
        shutil.copy(world / "run" / name, own / name)
    assert _check_demo_folder(own, force=False) is True
    (own / "report.md").write_text("# negfb demo\n\n...\n")
    assert _check_demo_folder(own, force=False) is True
    assert _check_demo_folder(own, force=True) is True


@pytest.mark.slow
def test_demo_twice_in_a_row_then_with_force(tmp_path, capsys):
    """``make demo`` a second time continues (exit 0, one note, same report); ``--force``
    removes the earlier demo's own files and runs afresh; another command's files stay."""
    out = tmp_path / "demo"
    argv = ["demo", "--no-franka", "--trials", "2", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    first = (out / "report.md").read_text()
    capsys.readouterr()
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "continuing the earlier demo" in err and len(err.strip().splitlines()) == 1
    assert (out / "report.md").read_text() == first
    (out / "notes.txt").write_text("mine")
    assert main([*argv, "--force"]) == 0
    assert "removed" in capsys.readouterr().err
    assert (out / "report.md").read_text() == first and (out / "notes.txt").read_text() == "mine"


def test_an_output_folder_linked_into_a_runs_state_is_refused(world, capsys):
    (world / "mylink").symlink_to(world / "run" / "state")
    before = _tree(world)
    _refused(
        capsys, ["feedback", *TINY, "--out", str(world / "mylink")], "among the files of the run"
    )
    assert _tree(world) == before
