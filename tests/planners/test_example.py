"""The README's Python API example runs and ends with a successful path."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "planner_api.py"


@pytest.mark.slow  # a fresh interpreter imports the whole stack: about 5 to 10 s
def test_planner_api_example_runs_to_success():
    # a fresh interpreter, as a user runs it (not under pytest's sys.path)
    done = subprocess.run(
        [sys.executable, str(EXAMPLE)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=EXAMPLE.parents[1],
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("cycle 0:")
    assert any(": success" in line for line in lines), done.stdout
