"""DESIGN.md's direction of imports, read from the source: negfb_control imports none of our
other packages nor the heavy libraries, except in its command line (the composition root)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"negfb_control": {"models", "planners", "sims", "pinocchio", "casadi", "fcl", "pydrake", "meshcat"}}


def _imports(path: Path) -> set[str]:
    """Every top-level package imported anywhere in the file, function bodies included."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_negfb_control_imports_nothing_of_ours_outside_its_command_line():
    for path in (ROOT / "negfb_control").rglob("*.py"):
        if "cli" in path.relative_to(ROOT / "negfb_control").parts:
            continue
        bad = _imports(path) & FORBIDDEN["negfb_control"]
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_planners_never_import_sims():
    for path in (ROOT / "planners").rglob("*.py"):
        bad = _imports(path) & {"sims"}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_sims_never_import_planners():
    for path in (ROOT / "sims").rglob("*.py"):
        bad = _imports(path) & {"planners"}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_models_never_import_planners_or_sims():
    for path in (ROOT / "models").rglob("*.py"):
        bad = _imports(path) & {"planners", "sims"}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"
