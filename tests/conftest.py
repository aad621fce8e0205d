"""Shared fixtures: one seeded generator per test, small inline ambiguous demonstrations."""

from __future__ import annotations

import os

import numpy as np
import pytest

from negfb_control.data import DemoSet, Trajectory
from negfb_control.threads import PLAN_PROCESSES_VARIABLE, limit_blas_threads

limit_blas_threads()  # as the command line does: small problems, no thread contention
# the suite's workers share the CPUs already: a plan's starts stay in its process (and in
# the commands the tests start), except where a test asks for forked ones
os.environ.setdefault(PLAN_PROCESSES_VARIABLE, "1")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def ambiguous_demos(rng: np.random.Generator, n_per_side: int = 2, n_steps: int = 60) -> DemoSet:
    """Straight from (0, 0) to (10, 0), bulging over (+) or under (-) the origin's midpoint."""
    demos = []
    for side, label in ((1.0, "over"), (-1.0, "under")):
        for _ in range(n_per_side):
            t = np.linspace(0.0, 1.0, n_steps)
            x = np.column_stack([10 * t, side * (2.0 + 0.1 * rng.normal()) * np.sin(np.pi * t)])
            demos.append(Trajectory(t, x + rng.normal(0, 0.01, x.shape), label))
    return DemoSet(tuple(demos))


@pytest.fixture
def demos(rng: np.random.Generator) -> DemoSet:
    return ambiguous_demos(rng)


@pytest.fixture
def watched_forks(monkeypatch: pytest.MonkeyPatch) -> dict[str, list]:
    """``planners.forked`` watched: ``forks`` gets one entry per child forked, ``answers`` each
    child's results as received (None: its share was run again in the parent). Every start is
    worth forking (``FORK_MIN_START_S`` 0, however quick this machine), and the process's plan
    processes are the environment's again (importing ``benchmarks`` sets 1)."""
    from negfb_control import threads
    from planners import forked, generator

    seen: dict[str, list] = {"forks": [], "answers": []}
    fork, receive = forked._fork, forked._receive

    def watched_fork(*args):
        seen["forks"].append(args)
        return fork(*args)

    def watched_receive(*args):
        seen["answers"].append(receive(*args))
        return seen["answers"][-1]

    monkeypatch.setattr(forked, "_fork", watched_fork)
    monkeypatch.setattr(forked, "_receive", watched_receive)
    monkeypatch.setattr(generator, "FORK_MIN_START_S", 0.0)
    monkeypatch.setattr(threads, "_plan_processes", None)
    return seen
