"""The positive-only baselines run through the same experiment loop as every method."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from negfb_control.baselines import BaselineGenerator, fit_baseline
from negfb_control.persist import load_policy, save_policy
from negfb_control.policies import PolicyConfig
from negfb_control.runs.config import ExperimentConfig
from negfb_control.runs.execute import run_experiment

pytest.importorskip("gmr")
pytest.importorskip("movement_primitives")


class _EndsAbove:
    """A judge with a closed form: success when the path's middle is above y = 0."""

    def execute(self, plan):
        from negfb_control.interfaces import Outcome

        x = plan.trajectory.x
        return Outcome("success" if x[len(x) // 2, 1] > 0 else "collision")


def test_gmr_mean_is_the_gmr_packages_prediction(demos):
    from gmr import GMM

    model = fit_baseline("gmr_mean", demos, PolicyConfig(n_steps=40), random_state=3)
    reference = GMM(n_components=8, random_state=3).from_samples(demos.stacked())
    t = np.linspace(0, 1, 40)
    assert_allclose(
        model.sample_path(np.random.default_rng(0)).x, reference.predict([0], t[:, None])
    )


@pytest.mark.parametrize("name", ["gmr_mean", "promp"])
def test_a_baselines_state_restores_the_same_paths(name, demos, tmp_path):
    model = fit_baseline(name, demos, PolicyConfig(n_steps=40), random_state=3, start=np.zeros(2))
    model.add_failure(model.sample_path(np.random.default_rng(1)))
    save_policy(model, tmp_path / "state.npz")
    back, _ = load_policy(tmp_path / "state.npz")
    assert back.method == name and back.version == 1
    for seed in range(3):
        assert_array_equal(
            back.sample_path(np.random.default_rng(seed)).x,
            model.sample_path(np.random.default_rng(seed)).x,
        )


def test_baselines_resume_and_run_in_parallel_like_every_method(demos, tmp_path):
    config = ExperimentConfig(method="promp", n_demos=2, cycles=2, trials=4, generator="baseline")
    make_policy = functools.partial(fit_baseline, "promp", start=np.zeros(2))
    serial = run_experiment(
        config, demos, BaselineGenerator, _EndsAbove, tmp_path / "a", make_policy=make_policy
    )
    parallel = run_experiment(
        config,
        demos,
        BaselineGenerator,
        _EndsAbove,
        tmp_path / "b",
        n_jobs=2,
        make_policy=make_policy,
    )
    assert serial == parallel
    (tmp_path / "a" / "results.json").unlink()
    resumed = run_experiment(
        config,
        demos,
        BaselineGenerator,
        _EndsAbove,
        tmp_path / "a",
        resume=True,
        make_policy=make_policy,
    )
    assert resumed == serial
    lines = (tmp_path / "a" / "cycles.jsonl").read_text().splitlines()
    assert len(lines) == 4 * 3 and all(json.loads(r)["method"] == "promp" for r in lines)
