"""A mistyped option is refused before the slow parts start: the Franka's bundled pool (seconds
of inverse kinematics) is not drawn, and scikit-learn (seconds to import) is not loaded."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from negfb import main
from negfb.robots import FrankaKind

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    "options, error",
    [
        (["--executor", "franka"], "--robot: the franka executor speaks libfranka"),
        (["--approach"], "--approach: only the franka executor moves an arm"),
        (["--generator", "sample", "--starts", "2"], "--starts: sets the optimise generator"),
    ],
)
def test_an_option_the_scene_can_refuse_is_refused_before_the_pool_is_drawn(
    tmp_path, capsys, monkeypatch, options, error
):
    def drawn(*args, **kwargs):
        raise AssertionError("the bundled pool was drawn before the options were checked")

    monkeypatch.setattr(FrankaKind, "demonstration_pool", drawn)
    out = tmp_path / "run"
    args = ["feedback", "--task", "franka_pick_place", *options, "--out", str(out)]
    assert main([*args, "--trials", "1", "--quiet"]) == 2
    assert error in capsys.readouterr().err and not out.exists()


def test_a_refusal_does_not_import_scikit_learn(tmp_path):
    code = (
        "import sys\n"
        "from negfb import main\n"
        f"rc = main(['feedback', '--task', 'planar_simple', '--cycles', '-1', '--out', {str(tmp_path / 'run')!r}])\n"
        "print(rc, 'sklearn' in sys.modules)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert done.stdout.split() == ["2", "False"], done.stderr
