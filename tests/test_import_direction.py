"""The direction of imports (docs/architecture.md), read from the source: negfb_control imports none of our
other packages nor the heavy libraries; the command line, ``negfb`` (the composition root), is the
floor above them all, and nothing below imports it."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "negfb_control": {
        "negfb",
        "models",
        "planners",
        "sims",
        "pinocchio",
        "casadi",
        "fcl",
        "pydrake",
        "meshcat",
    }
}


def _imports(path: Path) -> set[str]:
    """Every top-level package imported anywhere in the file, function bodies included."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_negfb_control_imports_nothing_of_ours():
    for path in (ROOT / "negfb_control").rglob("*.py"):
        bad = _imports(path) & FORBIDDEN["negfb_control"]
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_no_package_below_imports_the_command_line():
    for package in ("negfb_control", "models", "planners", "sims"):
        for path in (ROOT / package).rglob("*.py"):
            assert "negfb" not in _imports(path), (
                f"{path.relative_to(ROOT)} imports the command line (negfb)"
            )


def test_the_command_line_is_a_package_of_its_own_at_the_top():
    assert (ROOT / "negfb" / "__init__.py").is_file() and (ROOT / "negfb" / "__main__.py").is_file()
    assert not list((ROOT / "negfb_control" / "cli").glob("*.py"))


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


#: What ``planners`` and ``sims`` may use of ``negfb_control``: the protocols, the view and
#: the data types, never the policy classes, the loop or the command line; and the
#: process's CPU budget (``threads``: how many processes a plan's starts may share).
ALLOWED_CORE = {
    "data",
    "errors",
    "threads",
    "identity",
    "interfaces",
    "io",
    "scene",
    "space",
    "view",
    "experts",
    "gmm",
    "gmr",
    "masks",
    "sampling",
    "validation",
}
#: The members of ``negfb_control.interfaces.Policy`` (and ``Learner``): all a planner may read of a policy.
PROTOCOL = {
    "times",
    "grid",
    "density_grid",
    "view",
    "version",
    "add_failure",
    "nbytes",
    "state",
    "method",
    "config",
}


#: Names a planner or simulator may import from a core module outside :data:`ALLOWED_CORE`:
#: the cycle record and the run folder that reads it (the replay reads a run's cycle log),
#: never the loop (``run_cycle``) or a run's execution.
ALLOWED_NAMES = {"feedback": {"CycleRecord"}, "runs.folder": {"RunFolder"}}


def _core_imports(path: Path) -> list[tuple[str, set[str]]]:
    """Each import of ``negfb_control``: the module below it (``runs.folder`` for a subpackage's), and the names."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        modules = []
        if (
            isinstance(node, ast.ImportFrom)
            and node.module
            and node.module.startswith("negfb_control")
        ):
            modules = [(node.module, {a.name for a in node.names})]
        elif isinstance(node, ast.Import):
            modules = [(a.name, {"*"}) for a in node.names if a.name.startswith("negfb_control")]
        for module, names in modules:
            parts = module.split(".")
            found.append(
                (".".join(parts[1:3]) if parts[1:2] == ["runs"] else ".".join(parts[1:2]), names)
            )
    return found


def _core_modules(path: Path) -> set[str]:
    return {
        module
        for module, names in _core_imports(path)
        if not names <= ALLOWED_NAMES.get(module, set())
    }


def test_planners_and_sims_use_only_the_protocol_view_and_data_types_of_the_core():
    for package in ("planners", "sims"):
        for path in (ROOT / package).rglob("*.py"):
            bad = _core_modules(path) - ALLOWED_CORE
            assert not bad, f"{path.relative_to(ROOT)} imports negfb_control.{sorted(bad)}"


#: The modules of ``negfb_control.runs``, each importing only those before it.
RUNS_ORDER = ["config", "draw", "folder", "summary", "cluster", "execute"]


def test_the_runs_modules_import_only_those_before_them():
    on_disk = sorted(p.stem for p in (ROOT / "negfb_control" / "runs").glob("*.py"))
    assert on_disk == sorted([*RUNS_ORDER, "__init__"])
    for i, name in enumerate(RUNS_ORDER):
        path = ROOT / "negfb_control" / "runs" / f"{name}.py"
        used = {m.removeprefix("runs.") for m, _ in _core_imports(path) if m.startswith("runs.")}
        later = used - set(RUNS_ORDER[:i])
        assert not later, f"negfb_control/runs/{name}.py imports runs.{sorted(later)}"


def test_planners_and_sims_read_a_policy_only_through_its_protocol():
    for package in ("planners", "sims"):
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if (
                    isinstance(node, ast.Attribute)
                    and isinstance(node.value, ast.Name)
                    and node.value.id == "policy"
                ):
                    assert node.attr in PROTOCOL, (
                        f"{path.relative_to(ROOT)}:{node.lineno} reads policy.{node.attr}"
                    )


#: The executors' modules, the pipeline's parts among them: the scan below must read each.
EXECUTOR_MODULES = {
    "sims/arm_executor.py",
    "sims/drake_executor.py",
    "sims/hil_executor.py",
    "sims/franka_link.py",
    "sims/judge.py",
    "sims/planar.py",
}
_MUTATORS = {"update", "setdefault", "pop", "popitem", "clear", "__setitem__", "__delitem__"}


def _edits_details(node: ast.AST) -> bool:
    """Whether ``node`` assigns into, deletes from, or calls a mutator of ``<something>.details``."""

    def is_details(expr: ast.AST) -> bool:
        return isinstance(expr, ast.Attribute) and expr.attr == "details"

    if isinstance(node, ast.Assign | ast.AugAssign | ast.AnnAssign | ast.Delete):
        targets = node.targets if isinstance(node, ast.Assign | ast.Delete) else [node.target]
        return any(isinstance(t, ast.Subscript) and is_details(t.value) for t in targets)
    return (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr in _MUTATORS
        and is_details(node.func.value)
    )


def test_no_executor_edits_an_outcome_after_building_it():
    """An ``Outcome`` is built once, complete: nothing assigns into ``<something>.details[...]``,
    deletes from it or calls its ``update``, ``setdefault``, ``pop`` or ``clear``."""
    paths = [
        path
        for package in ("sims", "models", "planners", "negfb_control")
        for path in (ROOT / package).rglob("*.py")
    ]
    scanned = {path.relative_to(ROOT).as_posix() for path in paths}
    assert EXECUTOR_MODULES <= scanned, sorted(EXECUTOR_MODULES - scanned)
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            assert not _edits_details(node), (
                f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', '?')} edits an outcome's details"
            )


def test_only_the_scene_and_the_franka_task_read_the_franka_table_to_tell_the_robot():
    """Every other module asks ``scene.robot`` instead of testing ``"franka" in scene.extra``."""
    readers = {Path("negfb_control/scene.py"), Path("models/franka/task.py")}
    for package in ("negfb", "negfb_control", "models", "planners", "sims", "benchmarks"):
        for path in (ROOT / package).rglob("*.py"):
            if path.relative_to(ROOT) in readers:
                continue
            text = path.read_text()
            for probe in (
                '"franka" in scene.extra',
                '"franka" not in scene.extra',
                'extra["franka"]',
            ):
                assert probe not in text, (
                    f"{path.relative_to(ROOT)} tests {probe}; ask negfb.robots.kind_of(scene)"
                )


#: The robots' kind names (``negfb_control.scene.ROBOT_KINDS``), as a comparison would spell them.
KIND_NAMES = {"point", "franka"}


def _kind_branches(path: Path) -> list[int]:
    """Lines that compare something's ``.robot`` with a kind's name, or index by ``scene.robot``."""
    lines = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            robot = any(isinstance(o, ast.Attribute) and o.attr == "robot" for o in operands)
            names = {
                c.value
                for o in operands
                for c in ast.walk(o)
                if isinstance(c, ast.Constant) and isinstance(c.value, str)
            }
            if robot and names & KIND_NAMES:
                lines.append(node.lineno)
        elif isinstance(node, ast.Subscript):
            index = node.slice
            if (
                isinstance(index, ast.Attribute)
                and index.attr == "robot"
                and isinstance(index.value, ast.Name)
                and index.value.id == "scene"
            ):
                lines.append(node.lineno)
        elif isinstance(node, ast.Match):
            subject = node.subject
            if isinstance(subject, ast.Attribute) and subject.attr == "robot":
                lines.append(node.lineno)
    return sorted(lines)


def test_the_kind_branch_finder_finds_comparisons_lookups_and_matches(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text(
        'a = scene.robot == "franka"\n'
        'b = "point" != s.robot\n'
        'c = scene.robot in ("franka", "x")\n'
        "d = TABLE[scene.robot]\n"
        "match scene.robot:\n"
        "    case _:\n"
        "        pass\n"
        'e = link.robot != "fr3"  # an arm, not a kind\n'
        "f = scene.robot_radius == 1\n"
    )
    assert _kind_branches(probe) == [1, 2, 3, 4, 5]


def test_only_the_robot_kinds_tell_the_kinds_apart():
    """No module but ``negfb/robots.py`` branches on ``scene.robot``: each asks the scene's kind."""
    from negfb_control.scene import ROBOT_KINDS

    assert set(ROBOT_KINDS) == KIND_NAMES
    allowed = {Path("negfb/robots.py")}
    for package in (
        "negfb",
        "negfb_control",
        "models",
        "planners",
        "sims",
        "benchmarks",
        "examples",
    ):
        for path in (ROOT / package).rglob("*.py"):
            if path.relative_to(ROOT) in allowed:
                continue
            lines = _kind_branches(path)
            assert not lines, (
                f"{path.relative_to(ROOT)}:{lines} tells the robot kinds apart; "
                "ask negfb.robots.kind_of(scene) instead"
            )


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_graph(package: str, root: Path = ROOT) -> dict[str, set[str]]:
    """Each module of ``package`` and the modules of the same package it imports, anywhere in it.

    Function bodies count (an import inside a function that holds a circle open is still a
    circle). ``from a.b import c`` is an edge to ``a.b.c`` if that is a module, else to
    ``a.b``; relative imports are resolved. Importing a module also runs its parents'
    ``__init__``, which is not counted as an edge (it is what every import of a package does).
    """
    files = {_module_name(p, root): p for p in (root / package).rglob("*.py")}
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        here = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = here.split(".")[: len(here.split(".")) - (node.level - 1)]
                    base = ".".join([*anchor, *([base] if base else [])])
                targets = [
                    f"{base}.{a.name}" if f"{base}.{a.name}" in files else base for a in node.names
                ]
            else:
                continue
            graph[name].update(t for t in targets if t in files and t != name)
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan), each sorted: the circles."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                circles.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return circles


def test_the_circle_finder_finds_a_circle_held_open_inside_a_function():
    graph = {"p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": {"p.a"}, "p.d": {"p.a"}}
    assert import_circles(graph) == [["p.a", "p.b", "p.c"]]
    assert import_circles({"p.a": {"p.b"}, "p.b": set()}) == []


def test_the_module_graph_counts_imports_inside_functions(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("from pkg.sub import b\n")
    (package / "a.py").write_text("def f():\n    from pkg.sub.b import g\n")
    (package / "sub" / "b.py").write_text("from .. import a\n")
    graph = module_graph("pkg", tmp_path)
    assert graph["pkg.a"] == {"pkg.sub.b"} and graph["pkg.sub.b"] == {"pkg.a"}
    assert graph["pkg.sub"] == {"pkg.sub.b"}
    assert import_circles(graph) == [["pkg.a", "pkg.sub.b"]]


#: The modules of ``models.franka``, each importing only those before it (function bodies
#: included): the published data, the robot, its kinematics, meshes and timing, the check,
#: the world, then the task and what runs it.
FRANKA_ORDER = list(importlib.import_module("models.franka").__all__)


def test_the_franka_modules_import_only_those_before_them():
    on_disk = sorted(p.stem for p in (ROOT / "models" / "franka").glob("*.py"))
    assert on_disk == sorted([*FRANKA_ORDER, "__init__"])
    graph = module_graph("models")
    for i, name in enumerate(FRANKA_ORDER):
        used = {
            m.removeprefix("models.franka.")
            for m in graph[f"models.franka.{name}"]
            if m.startswith("models.franka.")
        }
        later = used - set(FRANKA_ORDER[:i])
        assert not later, f"models/franka/{name}.py imports models.franka.{sorted(later)}"


@pytest.mark.parametrize("package", ["negfb_control", "planners", "sims", "negfb", "models"])
def test_no_import_circle_between_the_modules_of_a_package(package):
    circles = import_circles(module_graph(package))
    assert not circles, f"import circles in {package}: {circles}"
