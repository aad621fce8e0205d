"""The failure-teaching tool reads a finished run's states and measures each failure's factor."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.failure_teaching import collect, paired_factor, summarise
from negfb import main
from negfb_control.errors import InputError
from negfb_control.runs.folder import RunFolder


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """planar_simple, 2 trials of 3 cycles: the first plan of each collides with the disk."""
    out = tmp_path_factory.mktemp("teach") / "run"
    args = ["feedback", "--task", "planar_simple", "--trials", "2", "--cycles", "2"]
    assert main([*args, "--cells", "16", "--quiet", "--out", str(out)]) == 0
    return out


def test_the_paired_factor_is_the_diagonal_of_the_factor_on_every_pair(run):
    state = RunFolder(run).read_trial(0)
    expert = state.policy.factors[0]
    path = state.paths[0]
    t, x = path.t[::7], path.x[::7]
    mu = state.policy.mu(x)
    every_pair = expert.factor(t, x, mu)  # (n_t, n_points): phase i with point j
    np.testing.assert_allclose(paired_factor(expert, t, x, mu), np.diag(every_pair), atol=1e-12)


def test_each_taught_failure_is_measured_at_its_contact(run):
    rows = collect([run])
    records = [json.loads(line) for line in (run / "cycles.jsonl").read_text().splitlines()]
    taught = [r for r in records if r["feedback"] and r["cycle"] < 2]
    assert len(rows) == len(taught) > 0
    for row in rows:
        assert row["outcome"] == "collision" and row["obstacle"] is not None
        assert 0.0 <= row["mu_contact"] <= 1.0 and 0.0 <= row["factor_next"] <= 1.0
        # where the mask lets it, the failure pushes its own contact point away
        if row["mu_contact"] == 1.0:
            assert row["factor_failed"] < 1.0
        assert row["moved"] >= 0.0 and row["sigma"] > 0.0
    summary = summarise(rows)
    assert summary["all"]["n"] == len(rows)
    assert summary["next cycle succeeded"] + summary["next cycle hit the same obstacle"] <= len(
        rows
    )


def test_a_state_of_another_run_is_refused_naming_it(run, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    config = json.loads((copy / "config.json").read_text())
    (copy / "config.json").write_text(json.dumps(dict(config, seed=config["seed"] + 1)))
    with pytest.raises(InputError) as err:
        RunFolder(copy).read_trial(0)
    assert "run_sha256" in str(err.value) and "another run" in str(err.value)
