"""Hardware-in-the-loop: the whole loop on ``franka_pick_place`` -- learn from 3
demonstrations, optimise (``planners``), the FCL check, the Drake execution, feedback --
with few trials (CI)."""

from __future__ import annotations

import functools
import json

import pytest

pytestmark = [pytest.mark.drake, pytest.mark.slow]


def test_the_loop_runs_on_drake(scene, tmp_path):
    from negfb.wiring import bundled_pool
    from negfb_control.runs.config import ExperimentConfig
    from negfb_control.runs.execute import run_experiment
    from planners.generator import make_optimise_generator
    from planners.joint_space import joint_space_problems
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor
    from sims.replay import find_recordings

    pool = bundled_pool(scene, "franka_pick_place", 0)
    config = ExperimentConfig(
        method="poe",
        n_demos=3,
        cycles=2,
        trials=1,
        seed=0,
        task="franka_pick_place",
        generator="optimise",
        executor="drake",
    )
    # simulate every plan, even those the FCL check rejects, so that Drake runs each cycle
    make_exe = functools.partial(
        make_drake_executor, scene, DrakeExecutorConfig(simulate_all=True), tmp_path / "recordings"
    )
    results = run_experiment(
        config,
        pool,
        functools.partial(make_optimise_generator, scene, problem_factory=joint_space_problems),
        make_exe,
        tmp_path,
    )
    assert len(results["success_rate"]) == 3
    records = [json.loads(line) for line in (tmp_path / "cycles.jsonl").read_text().splitlines()]
    assert len(records) == 3
    for r in records:
        if r["outcome"] == "generator_failed":  # nothing to execute
            continue
        d = r["details"]
        assert d["drake"] == "simulated", d
        assert d["fcl_status"] in ("success", "collision", "missed_goal")
        assert isinstance(d["agree"], bool)
        assert r["outcome"] in ("success", "collision", "missed_goal")
        if r["outcome"] == "collision":
            assert r["where"]["kind"] == "drake_contact" and r["where"]["obstacle"]
    # failures were fed back: the policy grew by one expert per failed, learning cycle
    learnt = [r for r in records[:-1] if not r["success"]]
    assert all(r["feedback"] for r in learnt)
    assert len(find_recordings(tmp_path)) == sum(
        r["outcome"] != "generator_failed" for r in records
    )
