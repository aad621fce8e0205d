"""The records the loop exchanges: what they promise their readers."""

from __future__ import annotations

import json

import numpy as np

from negfb_control.data import Trajectory
from negfb_control.interfaces import Plan


def test_plan_ok_is_a_plain_bool_that_json_can_write():
    t = np.linspace(0.0, 1.0, 5)
    finite = Plan(Trajectory(t, np.zeros((5, 2))))
    broken = Plan(Trajectory(t, np.full((5, 2), np.nan)))
    empty = Plan(None, status="failed")
    assert [type(p.ok) for p in (finite, broken, empty)] == [bool, bool, bool]
    assert [finite.ok, broken.ok, empty.ok] == [True, False, False]
    assert json.loads(json.dumps({"ok": finite.ok})) == {"ok": True}
