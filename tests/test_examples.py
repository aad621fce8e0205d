"""The README's quick start, run as a user would run it: public API only, and it does what it prints."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "api_quickstart.py"


def test_the_quickstart_uses_only_the_public_api():
    names = set()
    for node in ast.walk(ast.parse(EXAMPLE.read_text())):
        if isinstance(node, ast.ImportFrom):
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    assert names == {"numpy", "negfb_control", "planners"}


def test_the_quickstart_runs_and_learns_from_its_failure():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, str(EXAMPLE)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
        cwd=ROOT,
        timeout=300,
    ).stdout
    lines = dict(line.split(":", 1) for line in out.strip().splitlines())
    assert lines["the average path collides"].strip() == "True"
    assert lines["sampled paths that collide after one failure"].strip().startswith("0 of 5")
    status, collides = lines["optimised on the policy"].split("collides:")
    assert (
        status.strip() in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        and collides.strip() == "False"
    )
    assert lines["optimised on my density"].split()[0] == "Solve_Succeeded"


def test_the_readme_shows_the_quickstart():
    """The README's block is the quickstart shortened: its lines, in their order, are the example's."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Python API", 1)[1].split("\n## ", 1)[0]
    assert "examples/api_quickstart.py" in section
    shown = [
        line
        for line in section.split("```python\n", 1)[1].split("```", 1)[0].splitlines()
        if line.strip()
    ]
    remaining = iter(EXAMPLE.read_text().splitlines())
    assert len(shown) >= 15 and all(any(line == other for other in remaining) for line in shown)
    assert (
        "from negfb import" not in section and "import negfb\n" not in section
    )  # the API, not the command line
