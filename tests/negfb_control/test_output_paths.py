"""Output paths that point outside ``--out``: a symbolic link planted inside the
output folder that leads elsewhere is refused with an InputError naming it, nothing is
written through it, and the file it points at is unchanged."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from negfb import main
from negfb_control.errors import InputError
from negfb_control.io import (
    append_jsonl,
    atomic_write_bytes,
    atomic_write_json,
    check_no_escaping_links,
    confined,
)

VICTIM = b"someone else's file\n"
SCENE = """name = "s"\ndim = 2\nstart = [0.0, 0.0]\ngoal = [2.0, 0.0]\ngoal_tolerance = 0.2\nrobot_radius = 0.1\n
[[obstacles]]\nshape = "sphere"\ncenter = [1.0, 0.0]\nradius = 0.3\n"""
DEMOS = "demo,t,x,y\n0,0.0,0,0\n0,0.5,1,1\n0,1.0,2,0\n1,0.0,0,0\n1,0.7,1,-1\n1,1.4,2,0\n"


@pytest.fixture
def world(tmp_path):
    """``out/`` (empty), a ``victim`` file beside it and an empty ``elsewhere/`` folder."""
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim"
    victim.write_bytes(VICTIM)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    return out, victim, elsewhere


def _plant(out: Path, name: str, victim: Path, elsewhere: Path) -> Path:
    """``out/state -> elsewhere`` (a folder) or ``out/<name> -> ../victim`` (a file)."""
    link = out / name
    link.symlink_to(elsewhere if name == "state" else Path("..") / victim.name)
    return link


def _untouched(victim: Path, elsewhere: Path) -> None:
    assert victim.read_bytes() == VICTIM
    assert list(elsewhere.iterdir()) == []


def test_confined_resolves_inside_and_refuses_outside(world):
    out, victim, _ = world
    assert (
        confined(out, out / "state" / "trial_00000.npz")
        == out.resolve() / "state" / "trial_00000.npz"
    )
    with pytest.raises(InputError, match="outside the output folder"):
        confined(out, out / ".." / "victim")


@pytest.mark.parametrize("write", ["atomic_write_json", "atomic_write_bytes", "append_jsonl"])
def test_a_link_to_a_file_outside_is_refused_by_every_write_helper(write, world):
    """``out/results.json -> ../victim``: an append would have gone into the victim."""
    out, victim, elsewhere = world
    link = _plant(out, "results.json", victim, elsewhere)
    call = {
        "atomic_write_json": lambda: atomic_write_json(link, {"a": 1}, root=out),
        "atomic_write_bytes": lambda: atomic_write_bytes(link, b"x", root=out),
        "append_jsonl": lambda: append_jsonl(link, {"a": 1}, root=out),
    }[write]
    with pytest.raises(InputError) as err:
        call()
    assert str(link) in str(err.value) and str(victim.resolve()) in str(err.value)
    _untouched(victim, elsewhere)
    assert link.is_symlink() and sorted(os.listdir(out)) == [
        "results.json"
    ]  # no temporary file left


def test_a_linked_folder_outside_is_refused_by_the_root_passed_in(world):
    """``out/state -> elsewhere``, planted between two writes confined to ``root=out``."""
    out, victim, elsewhere = world
    atomic_write_json(out / "config.json", {"ok": True}, root=out)  # inside: fine
    _plant(out, "state", victim, elsewhere)  # planted during the run
    with pytest.raises(InputError, match="state"):
        atomic_write_bytes(out / "state" / "trial_00000.npz", b"policy", root=out)
    _untouched(victim, elsewhere)


def test_a_folder_holding_an_escaping_link_is_refused_up_front(world):
    out, victim, elsewhere = world
    _plant(out, "state", victim, elsewhere)
    with pytest.raises(InputError) as err:
        check_no_escaping_links(out)
    assert str(out / "state") in str(err.value)


def test_a_link_that_stays_inside_is_allowed(world):
    out, _, _ = world
    (out / "runs").mkdir()
    (out / "latest").symlink_to("runs")
    atomic_write_json(out / "latest" / "results.json", {"ok": True}, root=out)
    assert json.loads((out / "runs" / "results.json").read_text()) == {"ok": True}


def test_a_run_through_the_python_api_stops_at_a_link_planted_mid_run(world):
    """``run_experiment`` confines itself to ``out`` (its ``RunFolder`` passes it to every write): a
    generator that plants ``out/state -> elsewhere`` before the first state is saved; the
    save is refused, nothing lands there."""
    from negfb_control.policies import PolicyConfig
    from negfb_control.runs.config import ExperimentConfig
    from negfb_control.runs.execute import run_experiment
    from negfb_control.sampling import SampleGenerator
    from tests.conftest import ambiguous_demos

    out, victim, elsewhere = world

    class Planting(SampleGenerator):
        def generate(self, policy, rng):  # noqa: ANN001, ANN202
            if not (out / "state").is_symlink():
                _plant(out, "state", victim, elsewhere)
            return super().generate(policy, rng)

    class Fails:
        def execute(self, plan):  # noqa: ANN001, ANN202
            from negfb_control.interfaces import Outcome

            return Outcome("collision")

    config = ExperimentConfig(
        n_demos=2, cycles=1, trials=1, policy=PolicyConfig(n_steps=20, n_cells=16, n_components=2)
    )
    pool = ambiguous_demos(np.random.default_rng(0), 1)
    with pytest.raises(InputError, match="outside the output folder"):
        run_experiment(config, pool, lambda: Planting(np.zeros(2)), Fails, out)
    _untouched(victim, elsewhere)
    assert not (out / "results.json").exists() and not (out / "cycles.jsonl").exists()


def _feedback(tmp_path: Path, out: Path, *extra: str) -> list[str]:
    scene, demos = tmp_path / "scene.toml", tmp_path / "demos.csv"
    scene.write_text(SCENE)
    demos.write_text(DEMOS)
    return [
        "feedback",
        "--scene",
        str(scene),
        "--demos",
        str(demos),
        "--n-demos",
        "2",
        "--trials",
        "1",
        "--cycles",
        "1",
        "--out",
        str(out),
        "--quiet",
        *extra,
    ]


@pytest.mark.parametrize("name", ["state", "results.json", "cycles.jsonl", "config.json"])
def test_cli_refuses_an_output_folder_with_an_escaping_link(name, world, tmp_path, capsys):
    out, victim, elsewhere = world
    link = _plant(out, name, victim, elsewhere)
    assert main(_feedback(tmp_path, out)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("negfb: error: ") and str(link) in err[0]
    _untouched(victim, elsewhere)
    assert os.listdir(out) == [name]  # nothing written


def test_cli_resume_refuses_a_link_planted_in_a_finished_run(world, tmp_path, capsys):
    """A finished run whose ``results.json`` was replaced by a link: ``--resume`` writes
    nothing (not even the rebuilt ``cycles.jsonl``) and leaves the victim alone."""
    out, victim, elsewhere = world
    args = _feedback(tmp_path, out)
    assert main(args) == 0
    log = (out / "cycles.jsonl").read_bytes()
    (out / "results.json").unlink()
    link = _plant(out, "results.json", victim, elsewhere)
    capsys.readouterr()
    assert main(args + ["--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(link) in err[0]
    _untouched(victim, elsewhere)
    assert (out / "cycles.jsonl").read_bytes() == log and link.is_symlink()


@pytest.mark.parametrize("name", ["NEGFB_OUTPUT_ROOT", "NEGFB_RECORD_DIR"])
def test_a_retired_environment_variable_is_refused_naming_it(name, monkeypatch, tmp_path, capsys):
    """Settings reach the code as arguments: a variable an earlier version read is not ignored."""
    monkeypatch.setenv(name, str(tmp_path / "elsewhere"))
    out = tmp_path / "run"
    code = main(["feedback", "--task", "planar_simple", "--trials", "1", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith(f"negfb: error: {name}: ")
    assert "no longer read" in err[0] and not out.exists()
