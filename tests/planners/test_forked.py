"""Jobs shared with forked children (``planners.forked``): the loop's results, whatever a child does."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest

from planners import forked
from planners.forked import can_fork, forked_map

needs_fork = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forks on Linux only")
PARENT = os.getpid()


def _no_children_left() -> bool:
    try:
        os.waitpid(-1, os.WNOHANG)
    except ChildProcessError:
        return True
    return False


def _square_and_pid(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


@needs_fork
@pytest.mark.parametrize(("n_items", "processes"), [(2, 2), (5, 2), (7, 3), (3, 8)])
def test_the_results_are_the_loops_in_order_and_children_ran_some(n_items, processes):
    got = forked_map(_square_and_pid, range(n_items), processes)
    assert [v for v, _ in got] == [x * x for x in range(n_items)]
    pids = [p for _, p in got]
    assert pids[0] == PARENT  # the first share is the parent's
    assert len(set(pids)) == min(processes, n_items)  # every other share in a child of its own
    assert _no_children_left()


def test_one_process_or_one_item_is_the_loop_in_this_process():
    assert forked_map(_square_and_pid, range(4), 1) == [(x * x, PARENT) for x in range(4)]
    assert forked_map(_square_and_pid, [3], 4) == [(9, PARENT)]
    assert forked_map(_square_and_pid, [], 4) == []


def _fails_on(bad: int):
    def job(x: int) -> int:
        if x == bad:
            raise ValueError(f"no good: {x} in {'parent' if os.getpid() == PARENT else 'child'}")
        return x

    return job


@needs_fork
def test_an_exception_in_a_childs_share_is_raised_by_the_parent_as_the_loop_would():
    with pytest.raises(ValueError, match="no good: 3 in parent"):
        forked_map(_fails_on(3), range(4), 2)  # 3 is in the child's share; run again here
    with pytest.raises(ValueError, match="no good: 0 in parent"):
        forked_map(_fails_on(0), range(4), 2)  # in the parent's own share: its children ended
    assert _no_children_left()


def _crashes_in_a_child(x: int) -> tuple[int, int]:
    if os.getpid() != PARENT:
        os._exit(3)  # as a segfault or an abort would end it: no results, no exception
    return _square_and_pid(x)


@needs_fork
def test_a_child_that_dies_has_its_share_run_again_in_the_parent():
    assert forked_map(_crashes_in_a_child, range(4), 2) == [(x * x, PARENT) for x in range(4)]
    assert can_fork() and _no_children_left()


def _hangs_in_a_child(x: int) -> tuple[int, int]:
    if os.getpid() != PARENT:
        time.sleep(3600)
    return _square_and_pid(x)


@needs_fork
def test_a_child_that_does_not_answer_is_ended_and_forking_stops(monkeypatch):
    monkeypatch.setattr(forked, "MIN_WAIT_S", 0.5)
    monkeypatch.setattr(forked, "WAIT_FACTOR", 0.0)
    monkeypatch.setattr(forked, "_stopped", None)
    started = time.monotonic()
    assert forked_map(_hangs_in_a_child, range(4), 2) == [(x * x, PARENT) for x in range(4)]
    assert time.monotonic() - started < 30
    assert not can_fork() and "did not answer" in (forked._stopped or "")
    assert _no_children_left()
    assert forked_map(_square_and_pid, range(4), 2) == [(x * x, PARENT) for x in range(4)]


_KILLED_PARENT = """
import os, signal, sys, time
from planners.forked import forked_map
parent = os.getpid()
def job(x):
    if os.getpid() != parent:
        with open(sys.argv[1], "w") as f:
            f.write(str(os.getpid()))
        time.sleep(2.0)
        return x
    time.sleep(0.5)
    os.kill(parent, signal.SIGKILL)  # kill -9 while the child works
forked_map(job, [0, 1], 2)
"""


@needs_fork
def test_a_child_whose_parent_is_killed_ends_when_its_share_is_done(tmp_path):
    """Its results have no reader: the write fails and the child exits, leaving no orphan."""
    import subprocess

    pid_file = tmp_path / "child.pid"
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-c", _KILLED_PARENT, str(pid_file)], cwd=root, timeout=60
    )
    assert done.returncode == -9
    child = int(pid_file.read_text())
    for _ in range(200):  # the child sleeps 2 s, then finds no reader
        stat = Path(f"/proc/{child}/stat")
        if not stat.exists() or stat.read_text().rsplit(")", 1)[1].split()[0] == "Z":
            break
        time.sleep(0.1)
    else:
        pytest.fail(f"the forked child {child} outlived its killed parent by 20 s")


@needs_fork
def test_a_fork_the_system_refuses_leaves_the_shares_to_the_parent(monkeypatch):
    def refused() -> int:
        raise BlockingIOError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(forked.os, "fork", refused)
    assert forked_map(_square_and_pid, range(5), 3) == [(x * x, PARENT) for x in range(5)]
    assert _no_children_left()
