"""Trials in parallel (joblib) and on a local Dask cluster give the serial run's results."""

from __future__ import annotations

import numpy as np
import pytest

from negfb_control.policies import PolicyConfig
from negfb_control.runs.config import ExperimentConfig
from negfb_control.runs.execute import run_experiment
from negfb_control.sampling import SampleGenerator
from tests.negfb_control.test_feedback import MiddleIsBlocked

CONFIG = ExperimentConfig(
    method="poe",
    n_demos=2,
    cycles=2,
    trials=4,
    seed=5,
    policy=PolicyConfig(n_steps=30, n_cells=24, n_components=4),
)


def _generator() -> SampleGenerator:
    return SampleGenerator(np.zeros(2))


def test_joblib_processes_match_the_serial_run(demos):
    serial = run_experiment(CONFIG, demos, _generator, MiddleIsBlocked)
    parallel = run_experiment(CONFIG, demos, _generator, MiddleIsBlocked, n_jobs=2)
    assert parallel == serial


def test_reused_workers_write_each_run_into_its_own_folder(demos, tmp_path):
    """joblib keeps its worker processes from one run to the next; each trial confines its
    writes to its own run's folder, not to whatever folder the worker was started under."""
    from joblib.externals.loky import get_reusable_executor

    get_reusable_executor().shutdown(wait=True)  # the workers start inside the first run
    first = run_experiment(CONFIG, demos, _generator, MiddleIsBlocked, tmp_path / "a", n_jobs=2)
    second = run_experiment(CONFIG, demos, _generator, MiddleIsBlocked, tmp_path / "b", n_jobs=2)
    assert first == second
    for run in ("a", "b"):
        assert len((tmp_path / run / "cycles.jsonl").read_text().splitlines()) == 4 * 3


def test_input_error_crosses_process_boundaries():
    import pickle

    from negfb_control.errors import InputError

    error = pickle.loads(pickle.dumps(InputError("scene.toml", "start", "inside obstacle 'disk'")))
    assert (
        isinstance(error, InputError)
        and str(error) == "scene.toml: field 'start': inside obstacle 'disk'"
    )
    assert (error.source, error.field, error.problem) == (
        "scene.toml",
        "start",
        "inside obstacle 'disk'",
    )


@pytest.mark.slow
def test_local_dask_cluster_matches_the_serial_run(demos, tmp_path):
    distributed = pytest.importorskip("distributed")
    serial = run_experiment(CONFIG, demos, _generator, MiddleIsBlocked)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        on_dask = run_experiment(
            CONFIG,
            demos,
            _generator,
            MiddleIsBlocked,
            tmp_path / "run",
            scheduler=cluster.scheduler_address,
        )
    assert on_dask == serial
    assert len((tmp_path / "run" / "cycles.jsonl").read_text().splitlines()) == 4 * 3
