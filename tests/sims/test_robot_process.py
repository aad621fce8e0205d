"""The robot process and its client: loopback only, FCI-like faults, no hang, nothing left behind.

Each injected fault (added latency, jitter, dropped commands, a stalled controller, a
killed robot process) ends a short motion as a recorded ``execution_failed`` naming the
fault, within seconds, and teaches nothing; after each, the executor runs the next plan
(restarting the robot process if it died) and, closed, leaves no process behind.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

import numpy as np
import pytest

from negfb_control.interfaces import Plan

pytestmark = [pytest.mark.drake, pytest.mark.slow]


@pytest.fixture(scope="module")
def short_plan(demo_paths):
    """The 'left' demonstration's first eighth (about 0.6 s), timed from rest to rest within the limits."""
    from models.franka.timing import time_joint_path

    i = demo_paths.demos.labels.index("left")
    q = demo_paths.joint_paths[i][:, :7]
    q = q[: max(3, len(q) // 8)]
    timing = time_joint_path(q, min_duration=0.5)
    assert timing.ok
    return Plan(None, joint_path=q, times=timing.times)


@pytest.fixture(scope="module")
def hil(scene):
    from sims.drake_executor import DrakeExecutorConfig
    from sims.hil_executor import make_hil_executor

    ex = make_hil_executor(
        scene, DrakeExecutorConfig(precheck=False, hold_time=0.05, settle_time=0.05)
    )
    yield ex
    ex.close()


def _children_running_robot_sim() -> list[int]:
    """Processes whose parent is this one and that run ``sims.robot_sim``."""
    me, found = os.getpid(), []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat") as f:
                stat = f.read()
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == me and b"sims.robot_sim" in cmd and " Z " not in stat[stat.rfind(")") :][:4]:
            found.append(int(pid))
    return found


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as /proc/net/tcp{,6} give them) listening on ``port``."""
    out = []
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = open(name).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.rsplit(":", 1)
            if int(p, 16) == port and state == "0A":  # LISTEN
                out.append(addr)
    return out


def test_the_robot_listens_on_loopback_only(hil):
    address = hil.simulator.start_robot()
    assert address.startswith("tcp://127.0.0.1:")
    port = int(address.rsplit(":", 1)[1])
    assert _listening(port) == ["0100007F"]  # 127.0.0.1, and no wildcard or other address


def test_a_run_records_its_timing(hil, short_plan):
    from sims.robot_client import FaultInjection

    hil.simulator.hil = replace(hil.simulator.hil, faults=FaultInjection())
    out = hil.execute(short_plan)
    h = out.details["hil"]
    assert out.details["drake"] == "hil" and h["ticks"] > 0
    assert 0 < h["loop_rate_hz"] <= 1100 and h["jitter_ms"]["std"] >= 0
    latency = h["latency_ms"]
    if np.isfinite(latency["median"]):  # commands that came in time came within their 1 ms deadline
        assert latency["median"] < 1.0 and latency["p99"] >= latency["median"]
    else:  # none came in time (a machine loaded several times over, as in one CI run): the FCI's rule stops it
        assert (
            out.status == "execution_failed"
            and out.where["kind"] == "communication_constraints_violation"
        )
    assert (
        isinstance(h["missed_deadlines"], int)
        and h["missed_deadlines"] >= h["max_consecutive_missed"]
    )
    # a short, slow motion: no fault unless the shared machine delayed the controller; never a hang
    if out.status == "execution_failed":
        assert not out.teaches and out.where["kind"] in (
            "communication_constraints_violation",
            "torque_limit",
            "torque_rate_limit",
            "diverged",
        )
    else:
        assert (
            out.status == "missed_goal" and h["max_consecutive_missed"] < 20
        )  # it stops an eighth of the way
        assert h["ticks"] >= round(
            (short_plan.times[-1] + 0.1) / 1e-3
        )  # the path, the hold and the settling


CCV = "communication_constraints_violation"
#: What stops the arm when its commands come late or not at all: which comes first depends on
#: the machine's timing (how far the arm moved under the held torques), so any of them is the
#: named failure the fault must give.
TIMING_REFLEXES = (CCV, "diverged", "torque_limit", "torque_rate_limit")


@pytest.mark.parametrize(
    "faults, kinds",
    [
        (dict(latency=0.003), (CCV,)),  # every command late: none is ever applied
        # commands applied 0 to 6 ms late, the rest held: 20 misses in a row, or one of the
        # arm's reflexes first (the wrist shaken past its velocity limit by the held torques;
        # a late command, computed far from where the arm now is, past a joint's torque or
        # torque-rate limit: torque_limit seen in a fresh-clone CI run on two workers)
        (dict(jitter=0.006), TIMING_REFLEXES),
        (dict(drop_probability=1.0), (CCV,)),
        # a stall: 20 misses in a row, or the torques held through it shake the wrist past its
        # velocity limit first (seen in a fresh-clone CI run: diverged at t = 0.031 s)
        (dict(stall_at=0.02, stall_for=0.3), TIMING_REFLEXES),
        # a kill at 0.02 s; on a loaded machine the loop's own delays may trip a reflex before it
        # (seen: 20 misses in a row by t = 0.019 s), checked below to come before the kill
        (dict(kill_at=0.02), ("robot_process_died", *TIMING_REFLEXES)),
    ],
    ids=["latency", "jitter", "dropped", "stalled", "killed"],
)
def test_an_injected_fault_is_a_named_failure_and_no_hang(hil, short_plan, faults, kinds):
    from sims.robot_client import FaultInjection

    hil.simulator.hil = replace(hil.simulator.hil, faults=FaultInjection(**faults))
    hil.simulator.start_robot()
    pid = hil.simulator.process.pid
    t0 = time.perf_counter()
    out = hil.execute(short_plan)
    assert time.perf_counter() - t0 < 30.0
    kind = out.where["kind"]
    assert out.status == "execution_failed" and kind in kinds, out.where
    assert isinstance(out.where["reason"], str) and not out.teaches
    if "kill_at" in faults and kind != "robot_process_died":
        assert out.where["t"] <= faults["kill_at"], (
            out.where
        )  # a reflex before the kill, not instead of it
    if kind == CCV:
        assert out.where["consecutive"] >= 20 and out.details["hil"]["missed_deadlines"] >= 20
    if kind != "robot_process_died":
        assert out.details["hil"]["missed_deadlines"] > 0
        assert (
            hil.simulator.process is not None and hil.simulator.process.pid == pid
        )  # the robot stays up for the next motion
    else:
        assert hil.simulator.process is None  # the dead robot was reaped
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert out.details["hil"]["injected"] == {k: v for k, v in faults.items()}
    # the loop goes on: the next plan runs (on a restarted robot after a kill)
    hil.simulator.hil = replace(hil.simulator.hil, faults=FaultInjection())
    again = hil.execute(short_plan)
    assert again.details["hil"]["ticks"] > 0


def test_no_process_is_left_behind(scene, short_plan):
    from sims.drake_executor import DrakeExecutorConfig
    from sims.hil_executor import make_hil_executor
    from sims.robot_client import FaultInjection

    before = set(_children_running_robot_sim())  # the module's executor keeps its robot up
    ex = make_hil_executor(
        scene, DrakeExecutorConfig(precheck=False, hold_time=0.05, settle_time=0.05)
    )
    ex.simulator.hil = replace(ex.simulator.hil, faults=FaultInjection(drop_probability=1.0))
    ex.execute(short_plan)
    pid = ex.simulator.process.pid
    assert pid in _children_running_robot_sim()
    ex.close()
    assert set(_children_running_robot_sim()) == before
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert np.isfinite(pid)


def test_python_m_robot_sim_runs_alone_and_quits_when_told(tmp_path):
    """``python -m sims.robot_sim`` announces a loopback address and exits 0 on ``QUIT``."""
    import subprocess
    import sys
    from pathlib import Path

    import zmq

    from models.franka.task import load_franka_task
    from sims.robot_sim import QUIT, pack

    scene, _ = load_franka_task()
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen(
        [sys.executable, "-m", "sims.robot_sim", "--scene", scene.source],
        cwd=root,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
    )
    try:
        import select

        assert select.select([proc.stdout], [], [], 120)[0], "no address within 120 s"
        line = proc.stdout.readline().decode()
        assert line.startswith("READY tcp://127.0.0.1:")
        ctx = zmq.Context()
        sock = ctx.socket(zmq.PAIR)
        sock.connect(line.split()[1])
        sock.send(pack(QUIT, 0))
        assert proc.wait(10) == 0
        sock.close(linger=0)
        ctx.term()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
