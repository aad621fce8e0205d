"""A core install (no Franka, Drake or baselines packages) plans the point robots and refuses the rest in one line.

Each case runs the CLI in a fresh interpreter where the extras' modules are made
unimportable (``sys.modules[name] = None``, which makes ``import`` raise and
``importlib.util.find_spec`` return None), as on an install without them.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from negfb_control.errors import InputError
from negfb_control.extras import EXTRAS, missing, require

BLOCK = ("pinocchio", "pydrake", "gmr", "movement_primitives", "trimesh")


def _negfb(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    code = (
        "import sys\n"
        f"for name in {BLOCK!r}:\n"
        "    sys.modules[name] = None\n"
        "from negfb import main\n"
        f"sys.exit(main({args!r}))\n"
    )
    root = Path(__file__).resolve().parents[1]
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        env={"PYTHONPATH": str(root), "MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"},
    )


def test_every_extra_names_modules_this_install_has():
    for extra in EXTRAS:
        assert missing(extra) == [], extra  # the test install is [dev], which has every extra
    with pytest.raises(ValueError, match="unknown extra"):
        missing("gpu")


def test_a_missing_module_is_one_line_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pydrake", None)
    with pytest.raises(InputError) as err:
        require("sim", "--executor drake")
    assert str(err.value) == (
        "--executor drake: needs the [sim] extra (pydrake not installed): "
        "pip install 'negfb-control[sim]'"
    )


def test_a_core_install_runs_the_planar_task(tmp_path):
    out = tmp_path / "run"
    done = _negfb(
        [
            "feedback",
            "--task",
            "planar_simple",
            "--trials",
            "2",
            "--cycles",
            "1",
            "--out",
            str(out),
            "--quiet",
        ],
        tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert len(json.loads((out / "results.json").read_text())["success_rate"]) == 2


@pytest.mark.parametrize(
    ("args", "extra"),
    [
        (["feedback", "--task", "franka_pick_place", "--trials", "1", "--cycles", "0"], "franka"),
        (["inspect", "--task", "franka_pick_place"], "franka"),
        (["benchmark", "scenes", "--kind", "franka", "--n-scenes", "1", "--trials", "1"], "franka"),
        (["experiment", "paper", "--quick"], "franka"),  # the first group that needs one
        (["replay", "nothing.npz"], "sim"),
        (["demo"], "franka"),
    ],
)
def test_a_core_install_refuses_what_needs_an_extra_in_one_line(tmp_path, args, extra):
    out = tmp_path / "out"
    done = _negfb(
        args + ["--out", str(out)]
        if args[0] in ("feedback", "experiment", "benchmark", "demo")
        else args,
        tmp_path,
    )
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"pip install 'negfb-control[{extra}]'" in lines[0], done.stderr
    assert not out.exists()
