"""The run monitor, handed only the diagram's handles, a context and the classifier: the
clearance pairs, its settings, and a contact it finds in a posture pushed into the box
(checked against the box's own geometry)."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.drake

CONTACT_TOL = 5e-3  # m: Drake's contact point lies on (or within the penetration of) the box


def _config(**kw):
    from sims.drake_monitor import MonitorConfig

    args = dict(
        speed_limits=np.full(7, 2.0),
        max_tool_error=0.1,
        max_torque_ratio=1.0,
        record_period=0.01,
        clearance_period=0.05,
    )
    return MonitorConfig(**(args | kw))


def test_monitor_config_validated():
    assert _config().stop_at_contact
    for bad in (
        dict(speed_limits=np.ones(6)),
        dict(speed_limits=np.zeros(7)),
        dict(max_tool_error=0.0),
        dict(record_period=-1.0),
        dict(max_torque_ratio=0.0),
    ):
        with pytest.raises(ValueError, match="MonitorConfig"):
            _config(**bad)


def test_clearance_pairs_leave_out_what_may_touch(sim):
    from sims.drake_monitor import ContactClassifier

    cls = ContactClassifier(sim)
    names = {(cls.body_of[g], cls.body_of[o]) for g, o in cls.clearance_pairs()}
    assert ("cube", "table") not in names and ("panda_link0", "table") not in names
    assert (
        ("cube", "box") in names
        and ("panda_link0", "box") in names
        and ("panda_hand", "table") in names
    )
    assert all(cls.kind_of[o] == "obstacle" for _, o in cls.clearance_pairs())


def test_a_posture_in_the_box_is_a_failing_contact(scene):
    """The arm held still with the fingers in the box: the first step's contact is found,
    on the box, and the run stops there."""
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import Simulator

    from models.franka.ik import solve_ik
    from models.franka.robot import load_panda
    from models.franka.task import franka_task
    from sims.drake_monitor import ContactClassifier, RunMonitor
    from sims.drake_scene import build_diagram

    sim = build_diagram(scene)  # its own: the reference is set here
    task = franka_task(scene)
    box = next(o for o in scene.obstacles if o.name == "box")
    ik = solve_ik(
        load_panda()[0], box.center + [0, 0, 0.05], task.R_WT, finger_opening=task.finger_opening
    )
    assert ik.success
    times = np.array([0.0, 1.0])
    sim.reference.set_path(times, np.vstack([ik.q, ik.q]), task.finger_opening, 0.04, 1.0, 1.0)
    context = sim.diagram.CreateDefaultContext()
    pc = sim.plant.GetMyContextFromRoot(context)
    sim.plant.SetPositions(pc, sim.robot, np.r_[ik.q, task.finger_opening, task.finger_opening])
    tool = sim.plant.GetFrameByName("panda_hand_tcp", sim.robot).CalcPoseInWorld(pc)
    sim.plant.SetFreeBodyPose(pc, sim.cube, RigidTransform(tool.rotation(), tool.translation()))
    monitor = RunMonitor(
        sim, context, ContactClassifier(sim), times, _config(max_torque_ratio=None)
    )
    simulator = Simulator(sim.diagram, context)
    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(0.5)  # returns at the first failing contact
    w = monitor.contact
    assert w is not None and monitor.fault is None
    assert w["obstacle"] == "box" and w["kind"] == "drake_contact" and w["sample"] == 0
    assert 0 < w["t"] <= 2 * sim.plant.time_step() and context.get_time() == pytest.approx(w["t"])
    assert np.linalg.norm(np.array(w["point"]) - tool.translation()) < 1e-3
    assert abs(box.distance(np.array([w["contact_point"]]))[0]) < CONTACT_TOL
    assert monitor.min_clearance < 0 and len(monitor.rows) >= 1


def test_the_fault_check_by_exception_names_every_fault(sim):
    """The common step (finite state, speeds within bounds, no torque excess) has no fault;
    each exception to it still names its fault: a joint too fast, a state not finite, a
    law beyond the torque limit, and no torque fault when that check is off."""
    from sims.drake_monitor import ContactClassifier, RunMonitor
    from sims.impedance import TorqueLog

    context = sim.diagram.CreateDefaultContext()
    pc = sim.plant.GetMyContextFromRoot(context)
    nq = sim.plant.num_positions(sim.robot)
    n_all = sim.plant.num_positions()
    x0 = sim.plant.GetPositionsAndVelocities(pc, sim.robot)

    def check(x, log_torque=None, **kw):
        monitor = RunMonitor(
            sim, context, ContactClassifier(sim), np.array([0.0, 1.0]), _config(**kw)
        )
        monitor.torque_log = TorqueLog(np.full(7, 10.0))
        if log_torque is not None:
            monitor.torque_log.record(0.0, log_torque)
        # Drake refuses to set a state that is not finite: written in place (the robot's
        # positions and velocities come first among the plant's)
        state = pc.get_mutable_discrete_state(0).get_mutable_value()
        state[:nq], state[n_all : n_all + nq] = x[:nq], x[nq:]
        return monitor._check_fault(context)

    assert check(x0) is None
    fast = x0.copy()
    fast[nq + 3] = 2.5  # rad/s, beyond the bound of 2
    f = check(fast)
    assert f["kind"] == "diverged" and f["joint"] == "panda_joint4" and f["speed"] == 2.5
    nan = x0.copy()
    nan[1] = np.nan
    assert "not finite" in check(nan)["reason"]
    inf = x0.copy()
    inf[nq + 8] = np.inf  # a finger's speed, which has no bound of its own
    assert "not finite" in check(inf)["reason"]
    over = np.r_[15.0, np.zeros(6)]  # N m, 1.5 times the limit of 10
    f = check(x0, over)
    assert f["kind"] == "torque_limit" and f["joint"] == "panda_joint1" and f["ratio"] == 1.5
    assert check(x0, over, max_torque_ratio=2.0) is None
    assert check(x0, over, max_torque_ratio=None) is None
