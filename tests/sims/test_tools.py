"""Smoke tests of the runnable tools: the benchmark and the agreement report."""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.drake


def test_bench_controller_runs():
    from benchmarks.bench_sims import bench_controller

    res = bench_controller(n=20)
    assert res["n"] == 20 and res["controller_update_us_median"] > 0


@pytest.mark.slow
def test_agreement_on_one_recorded_plan(tmp_path, demo_paths, scene, capsys):
    """A recorded plan (a demonstration) through ``python -m benchmarks.agreement --runs``."""
    from benchmarks.agreement import main
    from models.franka.timing import time_joint_path
    from negfb_control.interfaces import Plan
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor

    ex = make_drake_executor(
        scene, DrakeExecutorConfig(), record_dir=tmp_path / "run" / "recordings"
    )
    q, t = demo_paths.joint_paths[0], demo_paths.times[0]
    times = time_joint_path(
        q[:, :7], min_duration=t[-1] - t[0]
    ).times  # its own times break the limits
    out = ex.execute(Plan(demo_paths.demos.demos[0], joint_path=q, times=times))
    from negfb_control.feedback import CycleRecord

    record = CycleRecord(
        0,
        "poe",
        out.status,
        out.where,
        out.min_clearance,
        {},
        0,
        {},
        details={"recording": out.details["recording"]},
        trial=0,
    )
    (tmp_path / "run" / "cycles.jsonl").write_text(json.dumps(record.to_json()) + "\n")
    assert main(["--runs", str(tmp_path / "run"), "--out", str(tmp_path / "agree.json")]) == 0
    res = json.loads((tmp_path / "agree.json").read_text())
    assert res["n_plans"] == 1 and res["table"] == {"fcl=success drake=success": 1}
