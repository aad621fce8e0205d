"""SIGKILL at random moments, then ``--resume``: nothing lost or duplicated, and the final
results, and every cycle's generated path kept in the states, equal those of an
uninterrupted run with the same seed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

TRIALS, CYCLES = 40, 4
ARGS = [
    "feedback",
    "--task",
    "planar_simple",
    "--trials",
    str(TRIALS),
    "--cycles",
    str(CYCLES),
    "--cells",
    "32",
    "--seed",
    "11",
    "--quiet",
]
N_KILLS = 10
# A cycle takes about 35 ms here; the random delay spans a few cycles, so a kill lands at any phase
# of a cycle or a write, while 10 kills use well under half of the run even on a machine 5x faster.
MAX_DELAY_S = 0.1


def _lines(path: Path) -> int:
    return len(path.read_bytes().splitlines()) if path.exists() else 0


def _start(out: Path, resume: bool) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "negfb", *ARGS, "--out", str(out)] + (
        ["--resume"] if resume else []
    )
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


@pytest.mark.slow
def test_random_kills_then_resume_lose_nothing(tmp_path):
    reference = tmp_path / "reference"
    proc = _start(reference, resume=False)
    assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()
    run = tmp_path / "killed"
    rng = np.random.default_rng(2026)
    kills = 0
    while kills < N_KILLS:
        before = _lines(run / "cycles.jsonl")
        proc = _start(run, resume=(run / "config.json").exists())
        deadline = time.monotonic() + 120
        while (
            _lines(run / "cycles.jsonl") <= before
            and proc.poll() is None
            and time.monotonic() < deadline
        ):
            time.sleep(0.01)  # wait for progress, so that every kill lands mid-run
        time.sleep(
            float(rng.uniform(0.0, MAX_DELAY_S))
        )  # then at a random moment: mid-cycle, mid-write
        if proc.poll() is not None:  # it finished before the kill
            break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        kills += 1
    if not (run / "results.json").exists():
        proc = _start(run, resume=(run / "config.json").exists())
        assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()
    assert kills == N_KILLS, f"the run finished after {kills} kills; lengthen ARGS"
    assert json.loads((run / "results.json").read_text()) == json.loads(
        (reference / "results.json").read_text()
    )
    lines = [json.loads(line) for line in (run / "cycles.jsonl").read_text().splitlines()]
    keys = [(r["trial"], r["cycle"]) for r in lines]
    assert (
        len(keys) == len(set(keys)) == TRIALS * (CYCLES + 1)
    )  # every cycle once: nothing lost, nothing doubled
    assert not list(run.rglob(".*.tmp"))
    from negfb_control.persist import load_state

    for trial in range(TRIALS):  # every cycle's path once, as the uninterrupted run generated it
        name = f"state/trial_{trial:05d}.npz"
        kept, ref = load_state(run / name)[2], load_state(reference / name)[2]
        assert (
            sorted(kept)
            == sorted(ref)
            == sorted(f"cycle_{c}{s}" for c in range(CYCLES + 1) for s in ("", "_phase"))
        )
        for key in ref:
            np.testing.assert_array_equal(kept[key], ref[key])
