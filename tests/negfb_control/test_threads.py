"""``limit_blas_threads`` reaches the BLAS libraries loaded after it, and leaves a user's choice alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from negfb_control.threads import BLAS_THREAD_VARIABLES

#: run in a fresh interpreter: the limit first, then the libraries the planners and the
#: mixtures use (scipy's OpenBLAS loads with scipy.linalg, after any entry point's call)
_PROBE = """
import json
from negfb_control.threads import limit_blas_threads
limit_blas_threads()
import numpy, scipy.linalg, sklearn.mixture
from threadpoolctl import threadpool_info
print(json.dumps([[i["internal_api"], i["num_threads"]] for i in threadpool_info()]))
"""


def _threads(**env: str) -> list[tuple[str, int]]:
    clean = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE],
        env={**clean, **env},
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout
    return [tuple(pool) for pool in json.loads(out)]


def test_libraries_loaded_after_the_limit_run_one_thread():
    pools = _threads()
    assert any(api == "openblas" for api, _ in pools)  # scipy's, loaded after the call
    assert all(n == 1 for _, n in pools), pools


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one CPU: OpenBLAS runs one thread anyway")
def test_a_thread_count_the_user_exported_is_kept():
    pools = _threads(OPENBLAS_NUM_THREADS="2")
    assert [n for api, n in pools if api == "openblas"] and all(
        n == 2 for api, n in pools if api == "openblas"
    ), pools


def test_plan_processes_are_the_cpus_the_environments_or_the_ones_set(monkeypatch):
    from negfb_control import threads

    monkeypatch.setattr(threads, "_plan_processes", None)
    monkeypatch.delenv(threads.PLAN_PROCESSES_VARIABLE, raising=False)
    assert threads.plan_processes() == threads.available_cpus()
    monkeypatch.setenv(threads.PLAN_PROCESSES_VARIABLE, " 3 ")
    assert threads.plan_processes() == 3
    threads.set_plan_processes(1)
    assert threads.plan_processes() == 1  # a trial worker's, whatever the environment says
    threads.set_plan_processes(None)
    assert threads.plan_processes() == 3
    with pytest.raises(ValueError, match="at least 1"):
        threads.set_plan_processes(0)


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5"])
def test_a_bad_plan_processes_variable_is_refused_by_name(value, monkeypatch):
    from negfb_control import threads
    from negfb_control.errors import InputError

    monkeypatch.setattr(threads, "_plan_processes", None)
    monkeypatch.setenv(threads.PLAN_PROCESSES_VARIABLE, value)
    with pytest.raises(InputError, match=f"NEGFB_PLAN_PROCESSES: must be a whole number.*{value}"):
        threads.plan_processes()


def test_the_command_line_refuses_a_bad_plan_processes_variable_before_running(tmp_path):
    env = {**os.environ, "NEGFB_PLAN_PROCESSES": "two"}
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "negfb", "feedback", "--task", "planar_simple", "--out", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert "NEGFB_PLAN_PROCESSES: must be a whole number" in done.stderr
    assert not out.exists()


def test_a_trial_in_a_worker_plans_in_its_own_process(monkeypatch):
    from negfb_control import threads
    from negfb_control.runs import execute

    monkeypatch.setattr(threads, "_plan_processes", None)
    seen = []
    assert execute._trial_in_worker(lambda i: seen.append((i, threads.plan_processes())), 4) is None
    assert seen == [(4, 1)]
