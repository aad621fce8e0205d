"""``kill -9`` of a run with ``--jobs 2`` leaves no process behind: the joblib (loky) workers
watch their parent and exit once it is gone, and the resource trackers exit once nothing
holds their pipe (``negfb_control.runs.cluster._WATCH_PARENT``).

The run is started in a session of its own, so every process it starts carries that
session's id (``/proc/PID/stat``) even after the kill hands it to another parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")


def _session_members(sid: int) -> dict[int, str]:
    """Every live process of session ``sid`` (zombies excluded), with its command line."""
    members = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue  # ended meanwhile
        fields = stat[
            stat.rindex(")") + 2 :
        ].split()  # after "pid (comm) ": state, ppid, pgrp, session, ...
        if fields[0] != "Z" and int(fields[3]) == sid:
            members[int(entry.name)] = cmdline
    return members


@pytest.mark.slow
def test_kill_9_of_a_parallel_run_leaves_no_worker_behind(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "negfb",
        "feedback",
        "--task",
        "planar_simple",
        "--jobs",
        "2",
        "--oversubscribe",
        "--trials",
        "20",
        "--cycles",
        "5",
        "--cells",
        "16",
        "--quiet",
        "--out",
        str(tmp_path / "run"),
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 120
        workers: dict[int, str] = {}
        while time.monotonic() < deadline and proc.poll() is None:
            workers = {
                pid: c
                for pid, c in _session_members(proc.pid).items()
                if pid != proc.pid and "loky" in c
            }
            if len([c for c in workers.values() if "resource_tracker" not in c]) >= 2:
                break
            time.sleep(0.1)
        assert proc.poll() is None, (
            f"the run ended before its workers were seen: {proc.stderr.read().decode()}"
        )
        assert len([c for c in workers.values() if "resource_tracker" not in c]) >= 2, workers
        time.sleep(1.0)  # the workers at their trials
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        left = _session_members(proc.pid)
        while left and time.monotonic() < deadline:
            time.sleep(0.2)
            left = _session_members(proc.pid)
        assert not left, f"alive 10 s after kill -9 of the run: {left}"
    finally:
        for pid in _session_members(proc.pid):  # only this test's processes, by their session
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if proc.poll() is None:
            proc.kill()
            proc.wait()
