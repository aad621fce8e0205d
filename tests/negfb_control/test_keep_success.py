"""A success is kept: while the policy is unchanged, the plan that succeeded is planned again.

The paper's protocol (``--paper-protocol``, ``keep_success=False``) draws every cycle afresh;
its runs keep the identity they had before the setting existed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from negfb import main
from negfb_control.feedback import KEPT_FROM, CycleRecord, draw_cycle
from negfb_control.policies import PolicyConfig
from negfb_control.runs.config import ExperimentConfig, run_sha256
from negfb_control.runs.execute import run_experiment
from negfb_control.runs.folder import RunFolder
from negfb_control.sampling import SampleConfig, SampleGenerator
from tests.negfb_control.test_feedback import SMALL, MiddleIsBlocked

TRIALS, CYCLES = 8, 4


def _record(
    cycle: int, success: bool, kept_from: int | None = None, taught: bool = False
) -> CycleRecord:
    generator = {} if kept_from is None else {KEPT_FROM: kept_from}
    feedback = {"factor": 1} if taught else {}
    status = "success" if success else "collision"
    return CycleRecord(cycle, "poe", status, {}, 0.0, {}, 10, {}, generator, feedback, trial=0)


def test_draw_cycle_repeats_the_first_success_of_an_unbroken_streak():
    assert draw_cycle([], 0, True) == 0
    failed = [_record(0, False, taught=True)]
    assert draw_cycle(failed, 1, True) == 1
    streak = [*failed, _record(1, True)]
    assert draw_cycle(streak, 2, True) == 1
    streak.append(_record(2, True, kept_from=1))
    assert draw_cycle(streak, 3, True) == 1  # the streak's first success, not the last cycle
    broken = [*streak, _record(3, False, kept_from=1, taught=True)]
    assert draw_cycle(broken, 4, True) == 4
    # the paper's protocol: every cycle draws afresh
    assert [draw_cycle(streak[:c], c, False) for c in range(4)] == [0, 1, 2, 3]


def _feedback(out: Path, *extra: str) -> list[str]:
    return [
        "feedback",
        "--task",
        "planar_simple",
        "--generator",
        "sample",
        "--trials",
        str(TRIALS),
        "--cycles",
        str(CYCLES),
        "--out",
        str(out),
        "--quiet",
        "--no-plots",
        *extra,
    ]


def _by_trial(out: Path) -> dict[int, list[dict]]:
    trials: dict[int, list[dict]] = {}
    for line in (out / "cycles.jsonl").read_text().splitlines():
        record = json.loads(line)
        trials.setdefault(record["trial"], []).append(record)
    return {t: sorted(r, key=lambda r: r["cycle"]) for t, r in trials.items()}


@pytest.fixture(scope="module")
def kept_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("keep") / "run"
    assert main(_feedback(out)) == 0
    return out


def test_after_a_success_every_cycle_plans_the_same_path_and_succeeds(kept_run):
    config = json.loads((kept_run / "config.json").read_text())
    assert config["keep_success"] is True
    settings = {k: v for k, v in config.items() if k not in ("policy", "sample", "code_version")}
    run = ExperimentConfig(
        **settings,
        policy=PolicyConfig(**config["policy"]),
        sample=SampleConfig(**config["sample"]),
    )
    kept = 0
    for trial, records in _by_trial(kept_run).items():
        paths = RunFolder(kept_run).load_trial(run, trial).paths
        first = next((r["cycle"] for r in records if r["success"]), None)
        if first is None:
            continue
        for r in records[first + 1 :]:
            kept += 1
            assert r["success"], (trial, r["cycle"], r["outcome"])
            assert r["generator"][KEPT_FROM] == first
            assert r["feedback"] == {}
            np.testing.assert_array_equal(paths[r["cycle"]].x, paths[first].x)
        for r in records[: first + 1]:
            assert KEPT_FROM not in r["generator"]
    assert kept > 0, "no trial succeeded before its last cycle: the test saw nothing kept"
    assert json.loads((kept_run / "results.json").read_text())["lost_successes"] == 0


def _lost(by_trial: dict[int, list[dict]]) -> int:
    return sum(
        a["success"] and not b["success"]
        for rs in by_trial.values()
        for a, b in zip(rs[:-1], rs[1:], strict=True)
    )


def test_the_papers_protocol_is_written_as_before_the_setting_existed_and_resumes_only_as_such(
    kept_run, tmp_path, capsys
):
    out = tmp_path / "paper"
    assert main(_feedback(out, "--paper-protocol")) == 0
    config = json.loads((out / "config.json").read_text())
    assert "keep_success" not in config  # the identity of runs written before the setting
    # the identity (run_sha256, the hash of config.json's settings) is unchanged by the setting
    assert run_sha256(ExperimentConfig(keep_success=False)) != run_sha256(ExperimentConfig())
    records = [r for rs in _by_trial(out).values() for r in rs]
    lost = json.loads((out / "results.json").read_text())["lost_successes"]
    assert lost == _lost(_by_trial(out))
    assert all(KEPT_FROM not in r["generator"] for r in records)
    # resumed without the flag: refused, naming the setting, nothing changed
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    assert main([*_feedback(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "keep_success differs" in err and "the paper's protocol" in err
    assert "--paper-protocol" in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert main([*_feedback(out, "--paper-protocol"), "--resume"]) == 0
    # and a kept-success run is not resumed as the paper's
    capsys.readouterr()
    assert main([*_feedback(kept_run, "--paper-protocol"), "--resume"]) == 2
    assert "the run used a kept success" in capsys.readouterr().err


class PowerCut(MiddleIsBlocked):
    """``MiddleIsBlocked`` that raises once ``limit`` plans (counted across trials) have run."""

    calls = 0
    limit = 0

    def execute(self, plan):
        type(self).calls += 1
        if type(self).calls > type(self).limit:
            raise RuntimeError("power cut")
        return super().execute(plan)


def _api_run(demos, out, make_executor):
    config = ExperimentConfig(
        method="poe", n_demos=2, cycles=CYCLES, trials=6, seed=3, policy=SMALL
    )
    run_experiment(config, demos, lambda: SampleGenerator(np.zeros(2)), make_executor, out)
    return _by_trial(out)


def test_an_interrupted_run_keeps_its_success_on_resume(demos, tmp_path):
    """The kept plan is redrawn from the success's stream, so a resume gives the same records."""
    whole = _api_run(demos, tmp_path / "whole", MiddleIsBlocked)
    # cut the power just after the first success that has cycles after it
    trial, first = next(
        (t, next(r["cycle"] for r in rs if r["success"]))
        for t, rs in whole.items()
        if any(r["success"] for r in rs[:-1])
    )
    PowerCut.calls, PowerCut.limit = 0, trial * (CYCLES + 1) + first + 1
    with pytest.raises(RuntimeError, match="power cut"):
        _api_run(demos, tmp_path / "cut", PowerCut)
    config = ExperimentConfig(
        method="poe", n_demos=2, cycles=CYCLES, trials=6, seed=3, policy=SMALL
    )
    run_experiment(
        config,
        demos,
        lambda: SampleGenerator(np.zeros(2)),
        MiddleIsBlocked,
        tmp_path / "cut",
        resume=True,
    )
    again = _by_trial(tmp_path / "cut")
    assert whole[trial][first + 1]["generator"][KEPT_FROM] == first
    for t, records in whole.items():

        def key(r):
            return r["outcome"], r["generator"].get(KEPT_FROM), r["min_clearance"]

        assert [key(r) for r in again[t]] == [key(r) for r in records], t


def test_the_optimiser_gives_a_kept_success_again_without_solving(tmp_path, monkeypatch):
    """With ``--generator optimise``, a kept success's cycles reuse its plan (``reused``): the
    same records as solving it again, and the generate median is of the plans solved."""
    from negfb_control.runs.summary import timings
    from planners.generator import REUSED, OptimiseGenerator

    def run(out: Path) -> dict[int, list[dict]]:
        args = ["feedback", "--task", "planar_simple", "--generator", "optimise", "--cells", "24"]
        args += ["--trials", "3", "--cycles", "3", "--out", str(out), "--quiet", "--no-plots"]
        assert main(args) == 0
        return _by_trial(out)

    reused = run(tmp_path / "reused")
    generate = OptimiseGenerator.generate

    def always_solved(self, policy, rng):
        self.forget()
        return generate(self, policy, rng)

    monkeypatch.setattr(OptimiseGenerator, "generate", always_solved)
    solved = run(tmp_path / "solved")
    n_reused = 0
    for trial, records in reused.items():
        for ra, rb in zip(records, solved[trial], strict=True):
            assert (ra["outcome"], ra["min_clearance"]) == (rb["outcome"], rb["min_clearance"])
            assert ra["generator"]["cost"] == rb["generator"]["cost"]
            assert REUSED not in rb["generator"]
            if ra["generator"].get(REUSED):
                n_reused += 1
                assert KEPT_FROM in ra["generator"] and ra["success"]
    assert n_reused > 0, "no kept success: the test saw nothing reused"
    lines = (tmp_path / "reused" / "cycles.jsonl").read_text().splitlines()
    records = [CycleRecord.from_json(json.loads(line)) for line in lines]
    solved_times = [r.timings["generate"] for r in records if not r.generator.get(REUSED)]
    assert len(solved_times) < len(records)
    assert timings([records])["generate_median_s"] == float(np.median(solved_times))
