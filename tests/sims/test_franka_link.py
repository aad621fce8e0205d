"""The arm through libfranka (``--executor franka``), against franky-sim on the loopback address.

franky-sim is started as a process by the fixtures (MuJoCo, its FR3 with the hand, the
libfranka protocol on TCP 1337 at a free 127.0.0.x address) and the executor reaches it
through pylibfranka, as it would the arm. What franky-sim does not simulate is said where
it matters: it detects no collision (our FCL check of the measured path does), it sends
gravity as zeros (the controller subtracts the gravity it adds, so it needs none), and it
fixes libfranka's command success rate at 1.0.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pylibfranka", reason="the arm's link needs the [robot] extra (pylibfranka)")
pytest.importorskip("franky_sim", reason="the protocol simulator comes with the [robot] extra")

from negfb_control.interfaces import Plan  # noqa: E402
from sims.franka_link import FrankySim  # noqa: E402

pytestmark = [pytest.mark.drake, pytest.mark.slow]


def _children_named(name: str) -> list[int]:
    me, found = os.getpid(), []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == me and name.encode() in cmd:
            found.append(int(pid))
    return found


@pytest.fixture(scope="module")
def simulator():
    sim = FrankySim()
    yield sim
    sim.stop()
    assert sim.proc.poll() is not None
    assert _children_named("franky-sim") == []


def _config(**kw):
    from sims.drake_executor import DrakeExecutorConfig

    return DrakeExecutorConfig(simulate_all=False, hold_time=0.1, settle_time=0.1, **kw)


@pytest.fixture(scope="module")
def arm(scene, simulator, tmp_path_factory):
    from sims.franka_link import FrankaLinkConfig, make_franka_executor

    record = tmp_path_factory.mktemp("recordings")
    # franky-sim starts the arm elsewhere: the approach brings it to each plan's start
    link = FrankaLinkConfig(simulator.host, approach=True)
    ex = make_franka_executor(scene, link, _config(), str(record))
    yield ex
    ex.close()


def _demo(demo_paths, label: str) -> Plan:
    i = demo_paths.demos.labels.index(label)
    return Plan(None, joint_path=demo_paths.joint_paths[i][:, :7], times=demo_paths.times[i])


def _into_the_box(scene) -> Plan:
    """Up 6.5 cm from the pick, straight across at the box's mid-height, down to the place."""
    from models.franka.task import franka_task
    from negfb_control.data import Trajectory

    task = franka_task(scene)
    up = np.array([0.0, 0.0, 0.065])
    corners = np.array([task.pick, task.pick + up, task.place + up, task.place])
    s = np.linspace(0.0, 1.0, 60)
    x = np.column_stack([np.interp(s, [0.0, 0.15, 0.85, 1.0], corners[:, i]) for i in range(3)])
    return Plan(Trajectory(s, x))


def test_a_demonstration_succeeds_and_is_recorded(arm, demo_paths):
    from sims.replay import load_recording

    out = arm.execute(_demo(demo_paths, "right"))
    assert out.status == "success", (out.where, out.details.get("goal_distance"))
    d = out.details
    assert d["drake"] == "franka" and d["fcl_status"] == "success"
    link = d["franka"]
    assert link["ticks"] > 4000 and link["loop_rate_hz"] > 0
    # franky-sim fixes libfranka's success rate at 1.0; a missed tick is counted from libfranka's Duration
    assert link["command_success_rate_min"] == 1.0 and link["missed_ticks"] >= 0
    assert 0 < link["latency_ms"]["median"] < 5
    # the same tracking bound as in Drake held (0.1 m); the friction franky-sim's MuJoCo FR3
    # has (up to 1.1 N m a joint) and Drake's Panda has not leaves a few centimetres
    assert d["max_tracking_error"] < 0.1
    rec = load_recording(d["recording"])
    assert rec.q.shape[1] == 9 and len(rec.t) > 400 and rec.status == "success"
    # the recording is the measured motion: it ends near the plan's end
    np.testing.assert_allclose(rec.p_WT[-1], rec.plan_p[-1], atol=0.03)


def test_a_plan_into_the_box_is_a_collision_without_moving_the_arm(arm, scene):
    """The pre-check refuses it: a real arm does not run a plan its own geometry finds colliding."""
    before = arm.simulator.measured_q()
    out = arm.execute(_into_the_box(scene))
    assert out.status == "collision" and out.where["obstacle"] == "box"
    assert out.details["drake"] == "skipped"
    np.testing.assert_allclose(arm.simulator.measured_q(), before, atol=2e-3)


def test_without_the_pre_check_the_measured_path_is_found_in_the_box(arm, scene, simulator):
    """franky-sim lets the arm pass through the box (it simulates no collision): the FCL check
    of the measured joint path, after the motion, reports it."""
    from sims.franka_link import FrankaLinkConfig, make_franka_executor

    arm.close()  # franky-sim serves one client at a time; the fixture's reconnects next time
    link = FrankaLinkConfig(simulator.host, approach=True)
    ex = make_franka_executor(scene, link, _config(precheck=False))
    try:
        out = ex.execute(_into_the_box(scene))
    finally:
        ex.close()
    assert out.status == "collision", out.where
    assert out.where["measured"] is True and out.where["obstacle"] == "box"
    assert out.teaches


def test_without_the_approach_a_robot_away_from_the_start_is_refused_before_any_motion(
    arm, scene, simulator
):
    """The default (no ``--approach``): the arm is never brought to a plan's start unasked.

    A plan that starts with joint 3 0.3 rad from where the arm is is refused as
    ``start_mismatch``, naming the joint, the difference, the tolerance and ``--approach``,
    and no motion runs: the arm's measured joints are where they were.
    """
    from models.franka.timing import time_joint_path
    from sims.franka_link import FrankaLinkConfig, make_franka_executor

    arm.close()  # franky-sim serves one client at a time; the fixture's reconnects next time
    # no pre-check: this short plan misses the place, the pre-check's verdict
    ex = make_franka_executor(scene, FrankaLinkConfig(simulator.host), _config(precheck=False))
    assert ex.simulator.link.approach is False
    try:
        before = ex.simulator.measured_q()
        start = before.copy()
        start[2] += 0.3
        q = np.linspace(start, start + [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1], 10)
        times = time_joint_path(q, ex.arm.limits, min_duration=1.0).times
        out = ex.execute(Plan(None, joint_path=q, times=times))
        after = ex.simulator.measured_q()
    finally:
        ex.close()
    assert out.status == "execution_failed" and out.where["kind"] == "start_mismatch"
    reason = out.where["reason"]
    assert "fr3_joint3" in reason and "-0.3000 rad" in reason, reason
    assert "tolerance 0.15 rad" in reason and "--approach" in reason, reason
    assert not out.teaches
    assert out.details["franka"] == {"approach": None}  # no torque loop ran
    np.testing.assert_allclose(after, before, atol=2e-3)


def test_a_killed_simulator_ends_the_motion_as_a_network_fault_in_bounded_time(scene, demo_paths):
    from sims.drake_executor import DrakeExecutorConfig
    from sims.franka_link import FrankaLinkConfig, make_franka_executor

    sim = FrankySim()
    try:
        ex = make_franka_executor(
            scene,
            FrankaLinkConfig(sim.host, approach=True),
            replace(DrakeExecutorConfig(simulate_all=False), precheck=False),
        )
        timer = threading.Timer(2.0, os.kill, (sim.proc.pid, signal.SIGKILL))
        timer.start()
        t0 = time.monotonic()
        out = ex.execute(_demo(demo_paths, "left"))
        elapsed = time.monotonic() - t0
        timer.join()
        assert out.status == "execution_failed" and out.where["kind"] == "robot_network"
        assert "libfranka" in out.where["reason"] and not out.teaches
        # libfranka's UDP receive times out about 1 s after the last state
        assert elapsed < 30.0
        # the next plan finds nothing listening: refused at once, never a hang
        t0 = time.monotonic()
        again = ex.execute(_demo(demo_paths, "left"))
        assert again.where["kind"] == "robot_network" and time.monotonic() - t0 < 10.0
        ex.close()
    finally:
        sim.stop()
    assert sim.proc.poll() is not None
