"""The package's public names: each is its module's own object, the lazy table, ``__all__``
and the imports for type checkers list the same names, and a light module stays light."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import negfb_control


def test_every_public_name_is_the_object_its_module_defines():
    for name, module in negfb_control._EXPORTS.items():
        assert getattr(negfb_control, name) is getattr(
            importlib.import_module(f"negfb_control.{module}"), name
        )
    assert set(negfb_control.__all__) <= set(dir(negfb_control))


def test_all_the_lazy_table_and_the_type_checking_imports_agree():
    tree = ast.parse(Path(negfb_control.__file__).read_text())
    block = next(
        n
        for n in tree.body
        if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING"
    )
    typed = {f"{imp.module}.{a.name}" for imp in block.body for a in imp.names}
    assert typed == {f"negfb_control.{m}.{n}" for n, m in negfb_control._EXPORTS.items()}
    assert sorted(set(negfb_control.__all__) - {"__version__"}) == sorted(negfb_control._EXPORTS)


def test_the_version_is_the_installed_distributions_and_the_package_is_typed():
    from importlib.metadata import version

    assert negfb_control.__version__ == version("negfb-control")
    assert (Path(negfb_control.__file__).parent / "py.typed").is_file()


def test_importing_a_light_module_does_not_load_the_learning_stack():
    code = "import sys, negfb_control.errors; print('sklearn' in sys.modules, 'negfb_control.policies' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(negfb_control.__file__).parents[1],
    ).stdout
    assert out.split() == ["False", "False"]
