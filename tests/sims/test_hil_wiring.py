"""The robot link's messages and settings, and ``--executor hil``'s wiring (no process started)."""

from __future__ import annotations

import numpy as np
import pytest

from negfb_control.errors import InputError


def test_messages_round_trip_and_malformed_ones_are_refused():
    from sims.robot_client import RobotState
    from sims.robot_sim import COMMAND, N_COMMAND, N_STATE, STATE, pack, unpack

    v = np.arange(N_STATE, dtype=float)
    kind, seq, back = unpack(pack(STATE, 42, v), N_STATE)
    assert (kind, seq) == (STATE, 42) and np.array_equal(back, v)
    s = RobotState.from_values(seq, back)
    # the plant's state layout: q (9) then v (9); the arm's are the first 7 of each
    assert np.array_equal(s.x, v[1:19]) and s.time == 0.0 and np.array_equal(s.tau_J, v[19:26])
    with pytest.raises(ValueError, match="holds"):
        unpack(pack(COMMAND, 1, np.zeros(N_COMMAND - 1)), N_COMMAND)
    with pytest.raises(ValueError, match="malformed"):
        unpack(b"C\x00\x01")


def test_settings_are_checked():
    from sims.hil_executor import HilConfig
    from sims.robot_client import FaultInjection
    from sims.robot_sim import MAX_CONSECUTIVE_MISSES, RobotSimConfig

    assert MAX_CONSECUTIVE_MISSES == 20 and RobotSimConfig().period == 1e-3
    with pytest.raises(ValueError, match="drop_probability"):
        FaultInjection(drop_probability=1.5)
    with pytest.raises(ValueError, match="latency"):
        FaultInjection(latency=-1e-3)
    with pytest.raises(ValueError, match="state_timeout"):
        HilConfig(state_timeout=0)
    with pytest.raises(ValueError, match="max_consecutive_misses"):
        RobotSimConfig(max_consecutive_misses=0)
    assert FaultInjection(latency=0.002, kill_at=0.1).active == {"latency": 0.002, "kill_at": 0.1}


def test_hil_is_an_executor_of_the_franka_task_only():
    from negfb.wiring import EXECUTORS, load_task, make_executor

    assert "hil" in EXECUTORS
    planar, _, _ = load_task("planar_simple", None, None, 0)
    with pytest.raises(InputError, match="Franka task only"):
        make_executor("hil", planar)
    franka, _, _ = load_task("franka_pick_place", None, None, 0)
    with pytest.raises(InputError, match="judge"):
        make_executor("hil", franka, judge="human")
    factory = make_executor("hil", franka)
    assert factory.func.__name__ == "_hil_executor"
