"""Each package's ``__all__`` names exactly its submodules, read from the source tree (so
that a module added or moved cannot be forgotten), and importing a package loads none of
them."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("package", ["models", "models.franka", "sims"])
def test_all_names_the_submodules(package):
    folder = ROOT.joinpath(*package.split("."))
    init = ast.parse((folder / "__init__.py").read_text())
    names = next(
        ast.literal_eval(node.value)
        for node in init.body
        if isinstance(node, ast.Assign) and node.targets[0].id == "__all__"
    )
    modules = sorted(
        [p.stem for p in folder.glob("*.py") if p.stem != "__init__"]
        + [p.parent.name for p in folder.glob("*/__init__.py")]
    )
    assert sorted(names) == modules
    assert ast.get_docstring(init)


@pytest.mark.parametrize("package", ["models", "models.franka", "sims"])
def test_importing_the_package_is_cheap(package):
    code = f"import sys, {package}; print(sorted(m for m in sys.modules if m.startswith('{package}.')))"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize(
    "module",
    [
        "pydrake.all",
        "planners.generator",
        "planners.joint_space",
        "sims.drake_executor",
        "pinocchio",
        "casadi",
        "fcl",
    ],
)
def test_the_stack_imports(module):
    """The stack is fixed: a missing Drake, planner or solver fails the suite instead of skipping it."""
    import importlib

    importlib.import_module(module)
