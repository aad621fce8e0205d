"""The robot process against bad input: its command line refuses before binding, and no
message but ``QUIT`` ends it.

A malformed, non-finite or out-of-range ``START`` or ``COMMAND`` (as the report that
prompted these tests found: a START holding NaN or 1e300, a 3-byte message mid-motion,
each of which ended ``python -m sims.robot_sim`` with status 1) is answered with ``ERROR``,
stops the motion if one runs, and the process serves the next valid ``START``. One robot
process is started for the module.
"""

from __future__ import annotations

import json
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.drake

ROOT = Path(__file__).resolve().parents[2]
SCENE = str(ROOT / "models" / "scenes" / "franka_pick_place.toml")
#: A valid START: the arm at a comfortable pose, the fingers open, the cube at the tool
#: (its pose there from the forward kinematics, to the millimetre), upside down as held.
GOOD_START = np.r_[
    0.0,
    -0.785,
    0.0,
    -2.356,
    0.0,
    1.571,
    0.785,
    0.04,
    0.04,
    0.307,
    0.0,
    0.487,
    1.0,
    0.0,
    0.0,
    0.0,
    -1.0,
    0.0,
    0.0,
    0.0,
    -1.0,
]


def start_robot(*extra: str) -> tuple[subprocess.Popen, str]:
    """``python -m sims.robot_sim`` on the Franka scene; returns it and its address."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "sims.robot_sim", "--scene", SCENE, "--idle-timeout", "120", *extra],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
    )
    if not select.select([proc.stdout], [], [], 120)[0]:
        proc.kill()
        raise AssertionError("the robot process announced no address within 120 s")
    line = proc.stdout.readline().decode()
    assert line.startswith("READY tcp://127.0.0.1:"), line
    return proc, line.split()[1]


class Link:
    """A raw ``PAIR`` connection to a robot process: send bytes, wait for its answers."""

    def __init__(self, address: str) -> None:
        import zmq

        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.PAIR)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.connect(address)

    def drain(self) -> None:
        while self.sock.poll(0):
            self.sock.recv()

    def answer(self, timeout: float = 3.0) -> tuple[bytes, dict] | None:
        """The next ``RESULT`` or ``ERROR`` (kind, JSON) within ``timeout`` s; states skipped."""
        from sims.robot_sim import ERROR, RESULT

        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.sock.poll(20):
                msg = self.sock.recv()
                if msg[:1] in (ERROR, RESULT):
                    return msg[:1], json.loads(msg[1:].decode())
        return None

    def error(self, timeout: float = 3.0) -> dict | None:
        """The next ``ERROR``'s JSON within ``timeout`` s (results and states skipped)."""
        from sims.robot_sim import ERROR

        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got = self.answer(max(0.01, end - time.monotonic()))
            if got is not None and got[0] == ERROR:
                return got[1]
        return None

    def first_state(self, motion: int, timeout: float = 3.0) -> bool:
        """Send a valid START (numbered ``motion``) and wait for its first ``STATE``."""
        from sims.robot_sim import START, STATE, pack

        self.drain()
        self.sock.send(pack(START, motion, GOOD_START))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.sock.poll(20) and self.sock.recv()[:1] == STATE:
                return True
        return False

    def serves(self, motion: int) -> bool:
        """Whether a valid START is served: states, then its RESULT (no commands: a CCV fault)."""
        from sims.robot_sim import RESULT, START, pack

        self.drain()
        self.sock.send(pack(START, motion, GOOD_START))
        got = self.answer(5.0)
        return (
            got is not None
            and got[0] == RESULT
            and got[1].get("motion") == motion
            and got[1]["stats"]["ticks"] > 0
        )

    def close(self) -> None:
        self.sock.close(linger=0)
        self.ctx.term()


class Robot:
    """The module's robot process, its address and the test's link to it."""

    def __init__(self) -> None:
        self.proc, self.address = start_robot()
        self.link = Link(self.address)

    def alive(self) -> bool:
        return self.proc.poll() is None


@pytest.fixture(scope="module")
def robot():
    from sims.robot_sim import QUIT, pack

    r = Robot()
    yield r
    try:
        r.link.sock.send(pack(QUIT, 0))
        r.proc.wait(10)
    finally:
        r.link.close()
        if r.proc.poll() is None:
            r.proc.kill()
            r.proc.wait(5)


def _bad_starts() -> list[tuple[str, np.ndarray]]:
    nan, huge = GOOD_START.copy(), GOOD_START * 1e300
    nan[0] = np.nan
    inf, zero_rot, far = GOOD_START.copy(), GOOD_START.copy(), GOOD_START.copy()
    inf[10] = np.inf
    zero_rot[12:21] = 0.0
    far[9] = 1e6
    return [
        ("NaN", nan),
        ("1e300", huge),
        ("inf", inf),
        ("zero rotation", zero_rot),
        ("cube 1000 km away", far),
    ]


@pytest.mark.parametrize("what, values", _bad_starts(), ids=[w for w, _ in _bad_starts()])
def test_a_bad_start_is_answered_with_an_error_and_the_next_one_served(robot, what, values):
    from sims.robot_sim import START, pack

    link = robot.link
    link.drain()
    link.sock.send(pack(START, 7, values))
    err = link.error()
    assert err is not None, f"no ERROR for a START of {what}"
    assert err["fault"]["kind"] == "bad_start" and err["motion"] == 7 and err["status"] == "fault"
    assert robot.alive() and link.serves(8)


@pytest.mark.parametrize(
    "what, message",
    [
        ("3 bytes", b"abc"),
        ("a NaN torque", "nan-torque"),
        ("an inf finger target", "inf-finger"),
        ("a finger target of 1e300 m", "huge-finger"),
        ("a START", "start"),
        ("an unknown kind", b"Z" + bytes(8) + bytes(80)),
        ("a COMMAND of 9 values", "short-command"),
    ],
    ids=[
        "3-bytes",
        "nan-torque",
        "inf-finger",
        "huge-finger",
        "start",
        "unknown-kind",
        "short-command",
    ],
)
def test_a_bad_message_mid_motion_stops_it_with_an_error(robot, what, message):
    from sims.robot_sim import COMMAND, START, pack

    link = robot.link
    cmd = np.r_[np.zeros(7), 0.04, 1.0, 0.0]
    if isinstance(message, str):
        if message == "start":
            message = pack(START, 1, GOOD_START)
        elif message == "short-command":
            message = pack(COMMAND, 0, cmd[:9])
        else:
            at, value = {
                "nan-torque": (3, np.nan),
                "inf-finger": (7, np.inf),
                "huge-finger": (7, 1e300),
            }[message]
            cmd[at] = value
            message = pack(COMMAND, 0, cmd)
    assert link.first_state(11)
    link.sock.send(message)
    err = link.error()
    assert err is not None, f"no ERROR for {what}"
    # mid-motion, unless the shared machine delayed this side past the 20 ms the motion lasts
    assert err["fault"]["kind"] in ("bad_message", "bad_command")
    if err["motion"] is not None:
        assert err["motion"] == 11 and err["stats"]["ticks"] >= 0
    assert robot.alive() and link.serves(12)


def test_a_message_over_the_size_limit_is_dropped_and_the_robot_serves_on(robot):
    """ZeroMQ refuses it (the connection is re-established); no answer, the process lives."""
    from sims.robot_sim import MAX_MESSAGE_BYTES

    link = robot.link
    link.drain()
    link.sock.send(b"S" + bytes(MAX_MESSAGE_BYTES + 100))
    time.sleep(0.2)
    assert robot.alive() and link.serves(21)


def test_the_client_turns_an_error_into_a_named_fault_and_goes_on(robot):
    """:meth:`RobotClient.control` with NaN torques: a ``bad_command`` fault, then a normal motion.

    A stale ``ERROR`` (answering garbage sent before the motion) does not end the next one.
    """
    from sims.robot_client import RobotClient, RobotFault, Torques

    robot.link.close()  # the robot's one peer is now the client
    # The robot's PAIR socket takes a new peer only once it has seen the old one leave: a client
    # that connects before that (on a loaded machine) is never answered, and its motion times out.
    # So a client that times out is replaced by a new connection, up to 10 times; any other
    # outcome is the test's.
    for _ in range(10):
        client = RobotClient(robot.address, robot.proc, state_timeout=2.0)
        try:
            out = client.control(lambda state, period: Torques(np.full(7, np.nan)), GOOD_START)
            break
        except RobotFault as fault:
            client.sock.close(linger=0)
            client._ctx.term()
            if fault.kind != "robot_timeout":
                raise
    else:
        robot.link = Link(robot.address)
        pytest.fail("no client was answered in 10 connections")
    try:
        assert (
            out["status"] == "fault"
            and out["fault"]["kind"] == "bad_command"
            and "not finite" in out["fault"]["reason"]
        )
        client.sock.send(b"xyz")  # answered with an ERROR of no motion
        time.sleep(0.1)
        out = client.control(
            lambda state, period: Torques(np.zeros(7), motion_finished=state.time >= 0.01),
            GOOD_START,
        )
        assert out["status"] != "fault" or out["fault"]["kind"] not in (
            "bad_command",
            "bad_message",
            "bad_start",
        )
        assert robot.alive()
    finally:
        client.sock.close(linger=0)
        client._ctx.term()
        # the module's link back, for the later tests and the teardown's QUIT. The robot's PAIR
        # socket takes a new peer only once it has seen the client leave; a link that connects
        # before that (on a loaded machine) is never served, so connect again until one is
        robot.link = Link(robot.address)
        for _ in range(10):
            if robot.link.serves(31):
                break
            robot.link.close()
            robot.link = Link(robot.address)


# ------------------------------------------------------------------ the command line


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--scene", "/no/such/scene.toml"], ["/no/such/scene.toml", "no such scene file"]),
        (
            ["--scene", str(ROOT / "models" / "scenes" / "planar_simple.toml")],
            ["planar_simple.toml", "'dim'"],
        ),
        (["--scene", SCENE, "--scene-config", "not json"], ["--scene-config", "not valid JSON"]),
        (["--scene", SCENE, "--scene-config", "[1]"], ["--scene-config", "JSON object"]),
        (
            ["--scene", SCENE, "--scene-config", '{"bogus": 1}'],
            ["--scene-config", "'bogus'", "unknown field"],
        ),
        (
            ["--scene", SCENE, "--scene-config", '{"time_step": -1}'],
            ["--scene-config", "'time_step'"],
        ),
        (
            ["--scene", SCENE, "--scene-config", '{"time_step": "1"}'],
            ["--scene-config", "'time_step'", "number"],
        ),
        (["--scene", SCENE, "--scene-config", '{"grasp": "glue"}'], ["--scene-config", "grasp"]),
        (
            ["--scene", SCENE, "--scene-config", '{"discrete_contact_approximation": "x"}'],
            ["--scene-config", "'discrete_contact_approximation'"],
        ),
        (["--scene", SCENE, "--idle-timeout", "-1"], ["--idle-timeout"]),
        (["--scene", SCENE, "--idle-timeout", "nan"], ["--idle-timeout"]),
        (["--scene", SCENE, "--idle-timeout", "inf"], ["--idle-timeout"]),
        (["--scene", SCENE, "--max-misses", "-1"], ["--max-misses"]),
        (["--scene", SCENE, "--max-misses", "0"], ["--max-misses"]),
    ],
    ids=[
        "missing-scene",
        "planar-scene",
        "not-json",
        "a-list",
        "unknown-field",
        "negative-step",
        "step-string",
        "bad-grasp",
        "bad-approximation",
        "negative-idle",
        "nan-idle",
        "inf-idle",
        "negative-misses",
        "zero-misses",
    ],
)
def test_a_bad_option_is_one_line_and_exit_2_before_binding(argv, names, capsys, monkeypatch):
    import zmq

    from sims.robot_sim import main

    def refuse(*args, **kwargs):
        raise AssertionError("a socket was made before the options were checked")

    monkeypatch.setattr(zmq, "Context", refuse)
    assert main(argv) == 2
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m sims.robot_sim: error: "), out.err
    assert all(name in lines[0] for name in names), lines[0]
    assert "READY" not in out.out


def test_the_process_exits_2_on_a_bad_scene_config_without_announcing():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sims.robot_sim",
            "--scene",
            SCENE,
            "--scene-config",
            '{"time_step":-1}',
        ],
        cwd=ROOT,
        capture_output=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
    )
    err = proc.stderr.decode().strip().splitlines()
    assert (
        proc.returncode == 2 and proc.stdout == b"" and len(err) == 1 and "time_step" in err[0]
    ), proc.stderr


@pytest.mark.slow
def test_the_hil_executor_records_a_refused_start_as_execution_failed(scene):
    """A start the robot refuses (here a joint 0.3 rad past its limit) ends the motion as
    ``execution_failed`` naming the fault, and the robot stays up for the next plan."""
    from sims.drake_executor import DrakeExecutorConfig
    from sims.hil_executor import make_hil_executor

    ex = make_hil_executor(
        scene, DrakeExecutorConfig(precheck=False, hold_time=0.05, settle_time=0.05)
    )
    try:
        q = np.tile(GOOD_START[:7], (3, 1))
        q[:, 3] = -0.0698 + 0.3  # panda_joint4's upper limit is -0.0698 rad
        result = ex.simulator.simulate(q, np.array([0.0, 0.1, 0.2]))
        assert result.status == "execution_failed" and result.fault["kind"] == "bad_start", (
            result.fault
        )
        assert "panda_joint4" in result.fault["reason"]
        pid = ex.simulator.process.pid
        again = ex.simulator.simulate(np.tile(GOOD_START[:7], (3, 1)), np.array([0.0, 0.1, 0.2]))
        assert again.fault is None or again.fault["kind"] not in (
            "bad_start",
            "bad_command",
            "bad_message",
        )
        assert ex.simulator.process is not None and ex.simulator.process.pid == pid
    finally:
        ex.close()
