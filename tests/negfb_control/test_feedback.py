"""The loop: Algorithm 1 stops on success; a run is reproducible and resumable."""

from __future__ import annotations

import json

import numpy as np
import pytest

from negfb_control.feedback import learn_until_success
from negfb_control.interfaces import Outcome, Plan
from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.runs.config import ExperimentConfig
from negfb_control.runs.execute import run_experiment
from negfb_control.sampling import SampleGenerator

SMALL = PolicyConfig(n_steps=30, n_cells=24, n_components=4)


class FailsThenSucceeds:
    """An executor that fails the first ``n`` plans it sees, then succeeds."""

    def __init__(self, n: int) -> None:
        self.n, self.calls = n, 0

    def execute(self, plan: Plan) -> Outcome:
        self.calls += 1
        return (
            Outcome("success")
            if self.calls > self.n
            else Outcome("collision", {"obstacle": "fake"})
        )


class MiddleIsBlocked:
    """Fails any path that passes within 1 of (5, 0): the ambiguous task's obstacle."""

    def execute(self, plan: Plan) -> Outcome:
        d = np.linalg.norm(plan.trajectory.x - np.array([5.0, 0.0]), axis=1)
        return (
            Outcome("collision", {"sample": int(np.argmin(d))})
            if d.min() < 1.0
            else Outcome("success")
        )


def test_loop_stops_on_first_success(demos, rng):
    policy = build_policy("poe", demos, SMALL, 0)
    executor = FailsThenSucceeds(2)
    result = learn_until_success(policy, SampleGenerator(np.zeros(2)), executor, rng, max_cycles=10)
    assert result.success and len(result.records) == 3 and executor.calls == 3
    assert [r.status for r in result.records] == ["collision", "collision", "success"]
    assert len(policy.factors) == 2


def test_loop_gives_up_after_max_cycles(demos, rng):
    policy = build_policy("poe", demos, SMALL, 0)
    result = learn_until_success(
        policy, SampleGenerator(np.zeros(2)), FailsThenSucceeds(100), rng, max_cycles=3
    )
    assert not result.success and len(result.records) == 4 and len(policy.factors) == 3


def _run(demos, out, **kw):
    config = ExperimentConfig(
        method="poe", n_demos=2, cycles=3, trials=4, seed=3, policy=SMALL, **kw
    )
    return run_experiment(config, demos, lambda: SampleGenerator(np.zeros(2)), MiddleIsBlocked, out)


def test_same_seed_gives_the_same_results_file(demos, tmp_path):
    _run(demos, tmp_path / "a")
    _run(demos, tmp_path / "b")
    a, b = (tmp_path / d / "results.json" for d in "ab")
    assert a.read_bytes() == b.read_bytes()
    results = json.loads(a.read_text())
    assert len(results["success_rate"]) == 4 and results["n_trials"] == 4
    lines = (tmp_path / "a" / "cycles.jsonl").read_text().splitlines()
    assert len(lines) == 16


def test_resume_after_losing_the_tail_reaches_the_same_results(demos, tmp_path):
    full = _run(demos, tmp_path / "full")
    part = tmp_path / "part"
    _run(demos, part)
    # simulate a kill: the last trial's state never written, its log lines half there
    (part / "state" / "trial_00003.npz").unlink()
    (part / "results.json").unlink()
    log = (part / "cycles.jsonl").read_text().splitlines()
    (part / "cycles.jsonl").write_text("\n".join(log[:-3]) + "\n")
    config = ExperimentConfig(method="poe", n_demos=2, cycles=3, trials=4, seed=3, policy=SMALL)
    resumed = run_experiment(
        config, demos, lambda: SampleGenerator(np.zeros(2)), MiddleIsBlocked, part, resume=True
    )
    assert resumed == full
    assert len((part / "cycles.jsonl").read_text().splitlines()) == 16


def test_a_cycle_record_reads_back_as_it_was_written():
    """``cycles.jsonl`` holds ``CycleRecord.to_json``; ``from_json`` gives the record back, typed."""
    from negfb_control.feedback import CycleRecord
    from negfb_control.io import to_jsonable

    record = CycleRecord(
        2,
        "poe",
        "collision",
        {"obstacle": "disk"},
        np.float64(0.25),
        {"generate": 0.1},
        120,
        {"prior": 120},
        {"status": "ok"},
        {"learned": True},
        {"drake": "simulated"},
        trial=3,
    )
    line = json.loads(json.dumps(to_jsonable(record.to_json())))
    assert line["trial"] == 3 and line["outcome"] == "collision" and line["success"] is False
    assert CycleRecord.from_json(line) == record
    untried = CycleRecord(0, "poe", "success", {}, float("nan"), {}, 1, {})
    back = CycleRecord.from_json(json.loads(json.dumps(to_jsonable(untried.to_json()))))
    assert "trial" not in untried.to_json() and back.trial is None and np.isnan(back.min_clearance)


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"success": True}, "'success'"),  # disagrees with the outcome
        ({"cycle": -1}, "'cycle'"),
        ({"policy_bytes": "120"}, "'policy_bytes'"),
        ({"where": []}, "'where'"),
    ],
)
def test_a_cycle_record_that_is_not_one_is_refused_naming_the_field(change, named):
    from negfb_control.feedback import CycleRecord

    line = CycleRecord(0, "poe", "collision", {}, 0.1, {}, 10, {}, trial=0).to_json() | change
    with pytest.raises(ValueError, match=named):
        CycleRecord.from_json(line)
    missing = CycleRecord(0, "poe", "collision", {}, 0.1, {}, 10, {}).to_json()
    del missing["timings"]
    with pytest.raises(ValueError, match="no 'timings'"):
        CycleRecord.from_json(missing)
