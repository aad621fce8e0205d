"""The knot functions compiled by the system C compiler (planners.compiled): the same plans in
every bit, a disk cache keyed by the source, and the virtual machine when there is no compiler."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import planners.compiled as compiled
from planners.cartesian import OptimiseConfig
from planners.generator import make_optimise_generator

needs_compiler = pytest.mark.skipif(
    compiled.find_compiler() is None, reason="no C compiler on this machine"
)


def _plans(scene, policy, config: OptimiseConfig, seeds=(0, 1)) -> list:
    gen = make_optimise_generator(scene, config, n_starts=2)
    return [gen.generate(policy, np.random.default_rng([7, s])) for s in seeds]


def _small_functions() -> list[ca.Function]:
    x = ca.SX.sym("x", 2)
    return [
        ca.Function("f_small", [x], [ca.sin(x[0]) * ca.exp(x[1]) + ca.erf(x[0] * x[1])]),
        ca.Function("g_small", [x], [ca.log(1 + x[0] ** 2) * x[1]]),
    ]


@needs_compiler
def test_compiled_plans_are_the_virtual_machines_in_every_bit(
    planar_scene, planar_policy, tmp_path
):
    vm = _plans(planar_scene, planar_policy, OptimiseConfig(compile=False))
    n_log = len(compiled.COMPILE_LOG)
    fast = _plans(
        planar_scene, planar_policy, OptimiseConfig(compile=True, compile_dir=str(tmp_path))
    )
    outcomes = [r["outcome"] for r in compiled.COMPILE_LOG[n_log:]]
    assert outcomes and set(outcomes) <= {"compiled", "hit"}
    assert len(list(tmp_path.glob("*.so"))) == 1
    assert list(tmp_path.iterdir()) == list(tmp_path.glob("*.so"))  # no temporary left
    for a, b in zip(vm, fast, strict=True):
        assert a.status == b.status == "ok"
        assert np.array_equal(a.trajectory.x, b.trajectory.x)  # bitwise, not to rounding
        assert a.stats["cost"] == b.stats["cost"]
        assert a.stats["iterations"] == b.stats["iterations"]


def test_without_a_compiler_the_plans_are_the_virtual_machines(
    planar_scene, planar_policy, tmp_path, monkeypatch
):
    monkeypatch.setattr(compiled, "find_compiler", lambda: None)
    vm = _plans(planar_scene, planar_policy, OptimiseConfig(compile=False), seeds=(3,))
    n_log = len(compiled.COMPILE_LOG)
    config = OptimiseConfig(compile=True, compile_dir=str(tmp_path))
    plans = _plans(planar_scene, planar_policy, config, seeds=(3,))
    assert [r["outcome"] for r in compiled.COMPILE_LOG[n_log:]] == ["no compiler"]
    assert not any(tmp_path.iterdir())
    assert plans[0].status == "ok"
    assert np.array_equal(plans[0].trajectory.x, vm[0].trajectory.x)


def test_a_failing_compiler_leaves_the_functions_as_they_are(tmp_path, monkeypatch):
    monkeypatch.setattr(compiled, "find_compiler", lambda: ("/bin/false", "false 1.0"))
    functions = _small_functions()
    out, ok = compiled.compiled_functions(functions, cache_dir=tmp_path)
    assert not ok and out == functions
    assert compiled.COMPILE_LOG[-1]["outcome"].startswith("failed")
    assert not list(tmp_path.glob("*.so")) and not list(tmp_path.glob(".build-*"))


@needs_compiler
def test_the_disk_cache_compiles_once_and_is_keyed_by_source_and_flags(tmp_path):
    functions = _small_functions()
    # auto (compile_missing=False) in an empty cache: a miss, nothing compiled
    out, ok = compiled.compiled_functions(functions, compile_missing=False, cache_dir=tmp_path)
    assert not ok and compiled.COMPILE_LOG[-1]["outcome"] == "miss"
    out, ok = compiled.compiled_functions(functions, cache_dir=tmp_path)
    assert ok and compiled.COMPILE_LOG[-1]["outcome"] == "compiled"
    x = np.array([0.3, -0.7])
    for f, g in zip(functions, out, strict=True):
        assert g.name() == f.name()
        assert np.array_equal(np.asarray(f(x)), np.asarray(g(x)))
    _, ok = compiled.compiled_functions(functions, compile_missing=False, cache_dir=tmp_path)
    assert ok and compiled.COMPILE_LOG[-1]["outcome"] == "hit"
    assert len(list(tmp_path.glob("*.so"))) == 1
    source = compiled._source(functions)
    compiler = compiled.find_compiler()
    assert compiler is not None
    here = compiled.library_path(source, compiler, tmp_path)
    assert here.exists()
    assert compiled.library_path(source, compiler, tmp_path, ("-O0", "-fPIC", "-shared")) != here
    y = ca.SX.sym("x", 2)
    other = [functions[0], ca.Function("g_small", [y], [ca.log(2 + y[0] ** 2) * y[1]])]
    assert compiled.library_path(compiled._source(other), compiler, tmp_path) != here


def test_the_default_cache_is_under_xdg_cache_home(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compiled.default_cache_dir() == tmp_path / "negfb_control" / "casadi"
    monkeypatch.setenv("XDG_CACHE_HOME", "")
    assert compiled.default_cache_dir() == Path.home() / ".cache" / "negfb_control" / "casadi"


def test_compile_off_never_generates_code(planar_scene, planar_policy, tmp_path):
    n_log = len(compiled.COMPILE_LOG)
    _plans(planar_scene, planar_policy, OptimiseConfig(compile=False, compile_dir=str(tmp_path)))
    assert len(compiled.COMPILE_LOG) == n_log


@needs_compiler
def test_a_background_compile_serves_the_next_lookup_and_leaves_no_temporary(tmp_path):
    functions = _small_functions()
    out, ok = compiled.compiled_functions(
        functions, compile_missing=False, cache_dir=tmp_path, background=True
    )
    assert not ok and out == functions  # the caller goes on with them at once
    assert compiled.COMPILE_LOG[-1]["outcome"] == "miss, compiling in the background"
    compiled.wait_for_background()
    out, ok = compiled.compiled_functions(functions, compile_missing=False, cache_dir=tmp_path)
    assert ok and compiled.COMPILE_LOG[-1]["outcome"] == "hit"
    x = np.array([0.3, -0.7])
    for f, g in zip(functions, out, strict=True):
        assert np.array_equal(np.asarray(f(x)), np.asarray(g(x)))
    assert list(tmp_path.iterdir()) == list(tmp_path.glob("*.so"))


def test_a_failing_background_compile_is_not_tried_again(tmp_path, monkeypatch):
    monkeypatch.setattr(compiled, "find_compiler", lambda: ("/bin/false", "false 1.0"))
    functions = _small_functions()
    compiled.compiled_functions(
        functions, compile_missing=False, cache_dir=tmp_path, background=True
    )
    compiled.wait_for_background()
    out, ok = compiled.compiled_functions(
        functions, compile_missing=False, cache_dir=tmp_path, background=True
    )
    assert not ok and out == functions
    assert compiled.COMPILE_LOG[-1]["outcome"] == "miss"  # not started again
    assert not any(tmp_path.iterdir())


@needs_compiler
def test_by_default_plans_are_the_same_before_and_after_the_background_compile(
    planar_scene, planar_policy, tmp_path
):
    import planners.cartesian as cart

    config = OptimiseConfig(compile_dir=str(tmp_path))  # compile=None: the default
    n_log = len(compiled.COMPILE_LOG)
    old = cart._CACHE
    try:
        cart._CACHE = cart.SolverCache()
        before = _plans(planar_scene, planar_policy, config)
        compiled.wait_for_background()
        cart._CACHE = cart.SolverCache()  # built again: now from the library
        after = _plans(planar_scene, planar_policy, config)
    finally:
        cart._CACHE = old
    outcomes = [r["outcome"] for r in compiled.COMPILE_LOG[n_log:]]
    assert outcomes[0] == "miss, compiling in the background" and outcomes[-1] == "hit"
    for a, b in zip(before, after, strict=True):
        assert a.status == b.status == "ok"
        assert np.array_equal(a.trajectory.x, b.trajectory.x)  # bitwise, not to rounding


def test_an_unusable_cache_directory_plans_in_the_virtual_machine(
    planar_scene, planar_policy, tmp_path
):
    import planners.cartesian as cart

    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    config = OptimiseConfig(compile_dir=str(blocker / "casadi"))  # its parent is a file
    vm = _plans(planar_scene, planar_policy, OptimiseConfig(compile=False), seeds=(4,))
    old = cart._CACHE
    try:
        cart._CACHE = cart.SolverCache()
        plans = _plans(planar_scene, planar_policy, config, seeds=(4,))
        compiled.wait_for_background()
        cart._CACHE = cart.SolverCache()
        again = _plans(planar_scene, planar_policy, config, seeds=(4,))
    finally:
        cart._CACHE = old
    assert plans[0].status == again[0].status == "ok"
    assert np.array_equal(plans[0].trajectory.x, vm[0].trajectory.x)
    assert np.array_equal(again[0].trajectory.x, vm[0].trajectory.x)
    assert blocker.read_text() == "not a directory"
