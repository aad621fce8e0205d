"""The command line as a new user meets it: --version, a fast --help, -v/-q, progress off a terminal, replay's default file."""

from __future__ import annotations

import io
import json
import logging
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

import negfb_control
from negfb import NOISY_LOGGERS, _set_verbosity, build_parser, log_threshold, main
from negfb.progress import Progress, progress_bar

ROOT = Path(__file__).resolve().parents[2]
#: what building the parser and printing any command's help must not load
HEAVY = ("sklearn", "scipy", "casadi", "pydrake", "pinocchio", "matplotlib", "fcl", "tqdm")


def test_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out == f"negfb {negfb_control.__version__}\n"


def test_help_loads_no_learning_stack_nor_simulator():
    """Every command's --help, in a fresh interpreter: none of the heavy libraries is imported."""
    commands = [
        ["--help"],
        *([name, "--help"] for name in build_parser()._subparsers._group_actions[0].choices),
        ["benchmark", "scenes", "--help"],
    ]
    code = f"""
import contextlib, io, json, sys
from negfb import build_parser
for argv in {commands!r}:
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            build_parser().parse_args(argv)
        except SystemExit:
            pass
print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))
"""
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == []


def test_negfb_help_through_the_entry_point_is_plain_and_exits_0():
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from negfb import main; sys.exit(main())",
            "feedback",
            "--help",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0 and "--task" in done.stdout and done.stderr == ""


@pytest.mark.parametrize(
    ("v", "q", "level"),
    [
        (0, 0, logging.WARNING),
        (1, 0, logging.INFO),
        (2, 0, logging.DEBUG),
        (5, 0, logging.DEBUG),
        (0, 1, logging.ERROR),
        (1, 1, logging.WARNING),
    ],
)
def test_verbosity_counts_to_a_log_level(v, q, level):
    assert log_threshold(v, q) == level


def test_global_verbose_and_quiet_parse_before_the_command_and_keep_its_own_quiet():
    args = build_parser().parse_args(["-vv", "feedback", "--task", "planar_simple", "--quiet"])
    assert (args.verbosity, args.quietness, args.quiet) == (2, 0, True)
    args = build_parser().parse_args(["-q", "feedback", "--task", "planar_simple"])
    assert (args.quietness, args.quiet) == (1, False)
    undo = _set_verbosity(args)
    try:
        assert args.quiet  # -q also turns the command's progress off
    finally:
        undo()


@pytest.fixture
def drake_like_logger():
    """The ``drake`` logger at INFO, as pydrake leaves it when imported; restored after."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(logging.INFO)
    yield logger
    logger.setLevel(level)


@pytest.mark.parametrize(("argv", "shown"), [([], False), (["-v"], True), (["-q"], False)])
def test_a_librarys_info_line_shows_only_with_verbose(argv, shown, drake_like_logger, caplog):
    args = build_parser().parse_args([*argv, "demos", "--task", "planar_simple", "--out", "x.csv"])
    undo = _set_verbosity(args)
    try:
        with caplog.at_level(logging.DEBUG):
            drake_like_logger.info("Meshcat listening for connections at http://localhost:7000")
            drake_like_logger.warning("a warning")
    finally:
        undo()
    messages = [r.getMessage() for r in caplog.records]
    assert ("Meshcat listening for connections at http://localhost:7000" in messages) == shown
    assert ("a warning" in messages) == (argv != ["-q"])
    assert all(
        _not_ours(logging.getLogger(name)) for name in NOISY_LOGGERS
    )  # undone: nothing left behind


def _not_ours(logger: logging.Logger) -> bool:
    from negfb import _LOG_FILTER

    return _LOG_FILTER not in logger.filters


def test_pydrakes_own_logger_is_quieted_after_it_is_imported(caplog):
    """pydrake sets its logger to INFO when imported; a filter (not a level) still drops its INFO lines."""
    pytest.importorskip("pydrake")
    args = build_parser().parse_args(["demos", "--task", "planar_simple", "--out", "x.csv"])
    undo = _set_verbosity(args)
    try:
        import pydrake.common  # noqa: F401

        assert logging.getLogger("drake").isEnabledFor(logging.INFO)
        with caplog.at_level(logging.DEBUG):
            logging.getLogger("drake").info("Meshcat listening")
    finally:
        undo()
    assert "Meshcat listening" not in [r.getMessage() for r in caplog.records]


class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def test_progress_off_a_terminal_is_a_line_per_tenth_without_carriage_returns():
    stream = _Stream(tty=False)
    bar = progress_bar(60, "feedback planar_simple poe", stream=stream)
    assert isinstance(bar, Progress)
    for _ in range(60):
        bar.update(1)
    bar.close()
    text = stream.getvalue()
    lines = text.splitlines()
    assert "\r" not in text and 1 <= len(lines) <= 11
    assert [line.split(": ")[1].split(" %")[0] for line in lines] == [
        str(10 * k) for k in range(1, 11)
    ]
    assert lines[2].startswith("feedback planar_simple poe: 30 % (18/60 cycles, ") and lines[
        2
    ].endswith(" s)")


def test_progress_jumps_write_one_line_and_a_new_description_names_the_next_lines():
    stream = _Stream(tty=False)
    bar = Progress(7, "benchmark", stream=stream)
    bar.update(5)  # 71 %: one line, not seven
    bar.set_description("benchmark point2d 3")
    bar.update(2)
    assert stream.getvalue().splitlines()[0].startswith("benchmark: 70 % (5/7 cycles")
    assert stream.getvalue().splitlines()[1].startswith("benchmark point2d 3: 100 % (7/7 cycles")
    assert len(stream.getvalue().splitlines()) == 2


def test_progress_quiet_writes_nothing_and_a_terminal_gets_the_bar():
    quiet = _Stream(tty=True)
    bar = progress_bar(10, "x", disable=True, stream=quiet)
    bar.update(10)
    bar.close()
    assert quiet.getvalue() == ""
    tty = _Stream(tty=True)
    bar = progress_bar(10, "x", stream=tty)
    bar.update(10)
    bar.close()
    assert type(bar).__name__ == "tqdm" and "\r" in tty.getvalue()


def test_a_closed_stream_does_not_stop_the_count():
    stream = _Stream(tty=False)
    stream.close()
    bar = progress_bar(4, "x", stream=stream)
    bar.update(4)  # neither isatty nor print may raise
    assert bar.n == 4


def test_feedback_off_a_terminal_prints_plain_progress_lines(capsys):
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
                "--cells",
                "16",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("feedback planar_simple poe: ")]
    assert (
        "\r" not in err
        and lines
        and lines[-1].startswith("feedback planar_simple poe: 100 % (3/3 cycles")
    )


@pytest.fixture
def fake_replay(monkeypatch, tmp_path):
    """A run folder with one recording, and sims.replay's drawing replaced by writing the HTML (no Drake)."""
    pytest.importorskip("pydrake")
    import negfb_control.scene
    import sims.replay
    from negfb_control.feedback import CycleRecord

    run = tmp_path / "run"
    (run / "recordings").mkdir(parents=True)
    (run / "cycles.jsonl").write_text("{}\n")
    (run / "config.json").write_text("{}")
    recording = run / "recordings" / "a.npz"
    recording.write_bytes(b"")
    record = CycleRecord(1, "poe", "collision", {}, 0.0, {}, 10, {}, trial=0)
    rec = SimpleNamespace(scene="scene.toml", status="collision", outcome={})
    drawn = []

    def replay(rec, html, **kwargs):
        Path(html).write_text(f"replay {len(drawn)}")
        drawn.append(html)
        return SimpleNamespace(url="http://127.0.0.1:7000", html=Path(html))

    monkeypatch.setattr(
        sims.replay, "find_recordings", lambda path, warn=None: [(record, recording)]
    )
    monkeypatch.setattr(sims.replay, "load_recording", lambda path: rec)
    monkeypatch.setattr(sims.replay, "make_meshcat", lambda port: None)
    monkeypatch.setattr(sims.replay, "replay", replay)
    monkeypatch.setattr(negfb_control.scene, "load_scene", lambda path: None)
    return run, recording, drawn


def test_replay_default_file_is_replaced_only_with_force(fake_replay, capsys):
    run, recording, drawn = fake_replay
    default = run / "replay_trial0_cycle1.html"
    assert main(["replay", str(run)]) == 0 and default.read_text() == "replay 0"
    assert main(["replay", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--html" in err and "exists; pass --force" in err
    assert (
        default.read_text() == "replay 0" and len(drawn) == 1
    )  # refused before anything was drawn
    assert main(["replay", str(run), "--force"]) == 0 and default.read_text() == "replay 1"


def test_replay_of_one_recording_writes_beside_it_and_keeps_an_earlier_one(fake_replay, capsys):
    run, recording, drawn = fake_replay
    recording.write_bytes(b"x")
    beside = recording.with_suffix(".html")
    assert (
        main(["replay", str(recording)]) == 0 and beside.is_file()
    )  # inside recordings/: its own name, allowed
    assert main(["replay", str(recording)]) == 2 and beside.read_text() == "replay 0"
    assert "exists; pass --force" in capsys.readouterr().err
