"""Seeded fuzzing of every input: scenes, demonstrations (CSV, NPZ), options, a run to resume.

Each test generates malformed inputs, by mutating valid files (the bundled scenes, the
demonstrations ``negfb demos --task planar_simple`` writes, a tiny real run) or from what
the format allows, and feeds each one to the command line in-process (``main([...])``,
stderr captured) and, for the loaders, to the public API. For every case it requires:

- exit status 2 (an ``InputError``), or ``SystemExit(2)`` from argparse for a value argparse
  itself refuses; or exit 0 for a mutation that happens to leave the input valid. Those are
  counted, and must stay a small minority (:data:`MAX_VALID_SHARE`): the mutations are
  designed to be invalid;
- no exception escaping (a traceback is a failure), and from the API an ``InputError``
  and nothing else;
- the error on ONE line of stderr, naming the file or the option;
- nothing written: the ``--out`` of a fresh run does not exist afterwards, and the folder
  of a ``--resume`` is byte for byte what it was (hashed before and after).

Why numpy ``Generator``-driven mutation rather than hypothesis: each case is a mutation of
a real file, chosen by one small, named operator, so a case is fully described by its
category, its index and its operator, and replayed alone from ``default_rng([SEED, k, i])``
(category ``k``, case ``i``), which a failure message prints. Hypothesis would add
shrinking, which does not help here (the mutation is already minimal: one operator, one
place), its example database and health checks around fixtures, and less predictable run
time; the mutation operators are simpler to read as plain functions.

Seed: :data:`SEED` (1313); cases per run: scenes 240, CSV 160, NPZ 120, options 120,
resume 80, so 720 in all, plus 19 regression tests of what it found (the end of the file).
The whole file runs in 17 to 24 s on a loaded 2-core machine (measured while a benchmark
ran on both cores).
"""

from __future__ import annotations

import copy
import hashlib
import io
import json
import math
import pickle
import re
import shutil
import tomllib
import traceback
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from negfb import main
from negfb_control.data import load_demos
from negfb_control.errors import InputError
from negfb_control.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "models" / "scenes"
#: the one seed of every case: case i of category k draws from default_rng([SEED, k, i])
SEED = 1313
CASES = {"scene": 240, "csv": 160, "npz": 120, "options": 120, "resume": 80}
CATEGORY = {name: k for k, name in enumerate(CASES)}
#: the largest share of cases that may turn out valid (exit 0)
MAX_VALID_SHARE = 0.05
#: the options of a valid run small enough to take well under a second
TINY = ["--trials", "1", "--cycles", "0", "--cells", "16", "--quiet"]
#: a 3-D demonstration set for the Franka scene (two paths over the box)
DEMOS_3D = (
    "demo,t,x,y,z\n0,0.0,0.5,-0.35,0.025\n0,0.5,0.5,-0.1167,0.31\n0,1.0,0.5,0.35,0.025\n"
    "1,0.0,0.5,-0.35,0.025\n1,0.4,0.5,-0.11,0.3\n1,1.0,0.5,0.35,0.025\n"
)


def _rng(category: str, i: int) -> np.random.Generator:
    return np.random.default_rng([SEED, CATEGORY[category], i])


def _tree(folder: Path) -> dict[str, str]:
    """Every path under ``folder`` with the SHA-256 of its bytes (folders as "dir")."""
    if not folder.exists():
        return {}
    return {
        str(p.relative_to(folder)): (
            "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
        )
        for p in sorted(folder.rglob("*"))
    }


def _cli(argv: list[str], capsys) -> tuple[int | None, str, bool, str | None]:
    """Run ``main(argv)``: (exit status, stderr, argparse exited, traceback of an escaping exception)."""
    capsys.readouterr()
    try:
        code, parsed = main(argv), True
    except SystemExit as exc:
        code, parsed = exc.code, False
    except Exception:  # noqa: BLE001 - any exception escaping is what the fuzzer looks for
        return None, capsys.readouterr().err, False, traceback.format_exc()
    return code, capsys.readouterr().err, not parsed, None


class Tally:
    """Outcomes of one category's cases; :meth:`check` fails the test with every problem."""

    def __init__(self, category: str) -> None:
        self.category = category
        self.refused = 0
        self.valid: list[str] = []
        self.problems: list[str] = []

    def problem(self, i: int, what: str, why: str) -> None:
        self.problems.append(
            f"case {self.category}[{i}] (seed [{SEED}, {CATEGORY[self.category]}, {i}]) "
            f"{what}: {why}"
        )

    def cli(
        self,
        i: int,
        what: str,
        argv: list[str],
        capsys,
        names: list[str],
        out: Path,
        before: dict[str, str] | None = None,
    ) -> str | None:
        """Run one case on the command line; returns the error line (None if valid or a problem)."""
        code, err, by_argparse, tb = _cli(argv, capsys)
        lines = err.strip().splitlines()
        if tb is not None:
            self.problem(i, what, f"exception escaped:\n{tb}")
            return None
        if code == 0:
            self.valid.append(f"{i}: {what}")
            return None
        if code != 2:
            self.problem(i, what, f"exit status {code}, stderr {err!r}")
            return None
        line = lines[-1] if lines else ""
        if by_argparse:  # argparse's usage, then its one error line
            if not re.match(r"negfb( \w+)?: error: ", line):
                self.problem(i, what, f"argparse exit without its error line: {err!r}")
        elif len(lines) != 1 or not line.startswith("negfb: error: "):
            self.problem(i, what, f"not one error line: {err!r}")
        if not any(name in line for name in names):
            self.problem(i, what, f"the error names none of {names}: {line!r}")
        after = _tree(out)
        if before is None and after:
            self.problem(i, what, f"wrote {sorted(after)} into --out")
        elif before is not None and after != before:
            changed = sorted(k for k in set(after) | set(before) if after.get(k) != before.get(k))
            self.problem(i, what, f"changed {changed} in the run folder")
        self.refused += 1
        return line

    def api(self, i: int, what: str, call: Callable[[], Any], path: Path) -> InputError | None:
        """Run one loader call; returns its InputError (None if it loaded, or a problem)."""
        try:
            call()
        except InputError as exc:
            if "\n" in str(exc) or "\r" in str(exc):
                self.problem(i, what, f"a multi-line error: {str(exc)!r}")
            if str(path) not in str(exc):
                self.problem(i, what, f"the error does not name {path}: {exc}")
            return exc
        except Exception:  # noqa: BLE001
            self.problem(i, what, f"not an InputError:\n{traceback.format_exc()}")
        return None

    def check(self, n: int) -> None:
        total = self.refused + len(self.valid)
        print(
            f"fuzz {self.category}: seed {SEED}, {n} cases, {self.refused} refused, {len(self.valid)} valid "
            f"({', '.join(self.valid[:8])})"
        )
        assert not self.problems, f"{len(self.problems)} of {n} cases failed:\n" + "\n".join(
            self.problems[:20]
        )
        assert total == n
        assert len(self.valid) <= MAX_VALID_SHARE * n, f"too many valid mutations: {self.valid}"


# --------------------------------------------------------------------------- shared inputs


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """Valid files to mutate: the bundled pool as CSV and NPZ, a 3-D CSV, and a tiny finished run."""
    folder = tmp_path_factory.mktemp("fuzz-inputs")
    csv, npz = folder / "demos.csv", folder / "demos.npz"
    assert main(["demos", "--task", "planar_simple", "--out", str(csv)]) == 0
    assert main(["demos", "--task", "planar_simple", "--out", str(npz)]) == 0
    (folder / "demos3.csv").write_text(DEMOS_3D)
    run = folder / "run"
    assert (
        main(
            [
                "feedback",
                "--task",
                "planar_simple",
                "--demos",
                str(csv),
                "--trials",
                "2",
                "--cycles",
                "1",
                "--cells",
                "16",
                "--quiet",
                "--out",
                str(run),
            ]
        )
        == 0
    )
    return {"csv": csv, "npz": npz, "csv3": folder / "demos3.csv", "run": run}


def _feedback(
    demos: Path, out: Path, *extra: str, task: tuple[str, ...] = ("--task", "planar_simple")
) -> list[str]:
    return ["feedback", *task, "--demos", str(demos), *TINY, "--out", str(out), *extra]


# --------------------------------------------------------------------------- 1. scenes


class _Raw(str):
    """Text put into a TOML file as it is (deep nesting, numbers TOML writes but Python does not)."""


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _toml(value: Any) -> str:
    if isinstance(value, _Raw):
        return str(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return (
            "nan"
            if math.isnan(value)
            else ("inf" if value > 0 else "-inf")
            if math.isinf(value)
            else repr(value)
        )
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


def _dump_toml(scene: dict[str, Any]) -> str:
    """A scene as TOML, one top-level key a line (tables written inline)."""
    return "".join(f"{_toml_key(k)} = {_toml(v)}\n" for k, v in scene.items())


#: keys a scene cannot do without, by where they are (an obstacle's size keys by shape)
_REQUIRED = {
    (): ("dim", "start", "goal", "goal_tolerance"),
    ("franka",): ("grasp_rpy", "cube_size"),
    ("stage",): ("x", "gaps", "labels"),
}
#: numbers that must be positive (-0.0 is refused there)
_POSITIVE = {
    "goal_tolerance",
    "radius",
    "size",
    "height",
    "cube_size",
    "lift_height",
    "duration",
    "unit",
}


def _walk(value: Any, path: tuple = ()) -> list[tuple[tuple, Any]]:
    """Every (path, value) below ``value``, ``value`` itself first."""
    found = [(path, value)]
    items = (
        value.items()
        if isinstance(value, dict)
        else enumerate(value)
        if isinstance(value, list)
        else ()
    )
    for key, v in items:
        found += _walk(v, (*path, key))
    return found


def _get(tree: Any, path: tuple) -> Any:
    for key in path:
        tree = tree[key]
    return tree


def _set(tree: Any, path: tuple, value: Any) -> None:
    _get(tree, path[:-1])[path[-1]] = value


def _user_named(path: tuple) -> bool:
    """Keys the user names (Franka behaviours): renaming one is no typo."""
    return len(path) >= 2 and path[:2] == ("franka", "behaviours")


def _typo(key: str, rng: np.random.Generator) -> str:
    ops = [
        lambda k: k[:-1] + k[-1] * 2,
        lambda k: k + "s",
        lambda k: k.upper(),
        lambda k: "_" + k,
        lambda k: k[1:] if len(k) > 1 else k + "_",
        lambda k: k[::-1] if len(k) > 1 else k + "x",
        lambda k: k.replace("_", "-") if "_" in k else k + "-",
    ]
    return ops[int(rng.integers(len(ops)))](key)


def _required_paths(raw: dict[str, Any]) -> list[tuple]:
    paths = [(k,) for k in _REQUIRED[()] if k in raw]
    paths += [("franka", k) for k in _REQUIRED[("franka",)] if "franka" in raw]
    for i, o in enumerate(raw.get("obstacles", [])):
        sizes = {"sphere": ("radius",), "box": ("size",), "cylinder": ("radius", "height")}[
            o["shape"]
        ]
        paths += [("obstacles", i, k) for k in ("shape", "center", *sizes)]
    for j, _ in enumerate(raw.get("demos", {}).get("stages", [])):
        paths += [("demos", "stages", j, k) for k in _REQUIRED[("stage",)]]
    return paths


def _other_type(value: Any, rng: np.random.Generator) -> Any:
    """A value of another type than ``value``, one the scene format refuses in its place."""
    if isinstance(value, bool):
        options = [1, "true", [True]]
    elif isinstance(value, int):
        options = [float(value), str(value), value == 2, [value], {"v": value}]
    elif isinstance(value, float):
        options = [str(value), True, [value], {"v": value}, "nan", "inf"]
    elif isinstance(value, str):
        options = [1, 2.5, False, [value], {"v": value}]
    elif isinstance(value, list):
        options = [1.0, "[1.0, 2.0]", {"v": value}, True]
    else:
        options = [1, "table", [1, 2], False]
    return options[int(rng.integers(len(options)))]


def _scene_mutation(text: str, rng: np.random.Generator) -> tuple[str, str]:
    """One mutation of a valid scene's TOML ``text``: (its description, the mutated text)."""
    raw = tomllib.loads(text)
    tree = copy.deepcopy(raw)
    leaves = [(p, v) for p, v in _walk(tree) if p and not isinstance(v, (dict, list))]
    numbers = [(p, v) for p, v in leaves if isinstance(v, float | int) and not isinstance(v, bool)]
    op = [
        "delete",
        "rename",
        "retype",
        "extreme",
        "length",
        "nesting",
        "duplicate",
        "truncate",
        "flip",
        "bitflip",
    ][int(rng.integers(10))]
    if op == "delete":
        paths = _required_paths(tree)
        path = paths[int(rng.integers(len(paths)))]
        del _get(tree, path[:-1])[path[-1]]
        return f"delete {path}", _dump_toml(tree)
    if op == "rename":
        keyed = [p for p, _ in _walk(tree) if p and isinstance(p[-1], str) and not _user_named(p)]
        path = keyed[int(rng.integers(len(keyed)))]
        parent = _get(tree, path[:-1])
        new = _typo(path[-1], rng)
        if new in parent:
            new += "_x"
        parent[new] = parent.pop(path[-1])
        return f"rename {path} to {new!r}", _dump_toml(tree)
    if op == "retype":
        typed = [
            (p, v)
            for p, v in _walk(tree)
            if p and not _user_named(p[:-1] + ("",)) and p[-1] != "behaviours"
        ]
        path, value = typed[int(rng.integers(len(typed)))]
        new = _other_type(value, rng)
        _set(tree, path, new)
        return f"retype {path} {value!r:.30} -> {new!r:.30}", _dump_toml(tree)
    if op == "extreme":
        path, value = numbers[int(rng.integers(len(numbers)))]
        key = next(k for k in reversed(path) if isinstance(k, str))
        options = [
            1e308,
            -1e308,
            1e13,
            _Raw("9" * 400),
            _Raw("-" + "7" * 400),
            float("nan"),
            float("inf"),
            float("-inf"),
            _Raw("9" * 5000),
        ]
        if key in _POSITIVE:
            options += [-0.0, 0.0, -1e-300]
        new = options[int(rng.integers(len(options)))]
        _set(tree, path, new)
        return f"extreme {path} = {str(new)[:20]}", _dump_toml(tree)
    if op == "length":
        lists = [
            (p, v)
            for p, v in _walk(tree)
            if p
            and isinstance(v, list)
            and v
            and all(isinstance(x, float | int | str) and not isinstance(x, bool) for x in v)
        ]
        path, value = lists[int(rng.integers(len(lists)))]
        new = value[:-1] if rng.random() < 0.5 or len(value) > 8 else [*value, value[-1]]
        if path[-1] == "gaps" or path[-1] == "labels" or len(new) == len(value):
            new = [
                *value,
                value[-1],
            ]  # a gap too many or too few leaves the labels naming the wrong number
        _set(tree, path, new)
        return f"length {path} {len(value)} -> {len(new)}", _dump_toml(tree)
    if op == "nesting":
        path, _ = leaves[int(rng.integers(len(leaves)))]
        depth = int(rng.choice([20, 200, 3000]))
        new = (
            _Raw("[" * depth + "1.0" + "]" * depth)
            if rng.random() < 0.5
            else _Raw("{a = " * depth + "1.0" + "}" * depth)
        )
        _set(tree, path, new)
        return f"nesting {path} {depth} deep", _dump_toml(tree)
    lines = text.splitlines(keepends=True)
    if op == "duplicate":
        headers = [k for k, line in enumerate(lines) if re.match(r"\[[a-z.]+\]\s*$", line)]
        keys = [k for k, line in enumerate(lines) if re.match(r"[a-z_]+ *=", line)]
        if headers and rng.random() < 0.4:
            k = headers[int(rng.integers(len(headers)))]
            return f"duplicate table {lines[k].strip()}", text + lines[k]
        k = keys[int(rng.integers(len(keys)))]
        return f"duplicate key line {k + 1}", "".join(lines[: k + 1] + [lines[k]] + lines[k + 1 :])
    data = text.encode()
    if (
        op == "truncate"
    ):  # before the last required key's line ends: a key, a value or a table goes missing
        end = data.index(b"goal_tolerance")
        end = data.index(b"\n", end)
        cut = int(rng.integers(0, end))
        return f"truncate at byte {cut}", data[:cut].decode()
    if op == "flip":  # a byte no TOML file holds there: a control character or not UTF-8
        pos = int(rng.integers(len(data)))
        byte = int(rng.choice([0x00, 0x01, 0x08, 0x7F, 0x80, 0xC3, 0xFE, 0xFF]))
        return f"byte {pos} -> {byte:#04x}", (data[:pos] + bytes([byte]) + data[pos + 1 :]).decode(
            "latin-1"
        )
    # bitflip: one bit of a byte of the syntax (=, [, ], ", ., comma)
    positions = [k for k, b in enumerate(data) if chr(b) in '=[]".,' and not _in_comment(data, k)]
    pos = positions[int(rng.integers(len(positions)))]
    byte = data[pos] ^ (1 << int(rng.integers(8)))
    return f"bit flip at byte {pos} ({chr(data[pos])!r} -> {byte:#04x})", (
        data[:pos] + bytes([byte]) + data[pos + 1 :]
    ).decode("latin-1")


def _in_comment(data: bytes, k: int) -> bool:
    start = data.rfind(b"\n", 0, k) + 1
    return b"#" in data[start:k]


def test_fuzz_scene_files(inputs, tmp_path, capsys):
    tally = Tally("scene")
    scenes = sorted(SCENES.glob("*.toml"))
    for i in range(CASES["scene"]):
        rng = _rng("scene", i)
        source = scenes[i % len(scenes)]
        what, text = _scene_mutation(source.read_text(), rng)
        what = f"{source.name}: {what}"
        path = tmp_path / f"scene_{i}.toml"
        path.write_bytes(
            text.encode("latin-1")
            if what.split(": ", 1)[1].startswith(("byte", "bit"))
            else text.encode("utf-8")
        )
        error = tally.api(i, what, lambda path=path: load_scene(path), path)
        demos = inputs["csv3"] if "franka" in source.name else inputs["csv"]
        out = tmp_path / f"out_{i}"
        line = tally.cli(
            i,
            what,
            _feedback(demos, out, "--n-demos", "2", task=("--scene", str(path))),
            capsys,
            [str(path), str(demos)],
            out,
        )
        if error is not None and line is not None and line != f"negfb: error: {error}":
            tally.problem(i, what, f"the command line says {line!r}, the API {error}")
    tally.check(CASES["scene"])


# --------------------------------------------------------------------------- 2. CSV


_NOT_NUMBERS = [
    "abc",
    "",
    " ",
    "1.2.3",
    "one",
    "0x10",
    "1e",
    "--1",
    "1,5",
    "∞",
    "TRUE",
    "null",
    "+-2",
]
_NON_FINITE = ["nan", "NaN", "inf", "-inf", "Infinity", "1e999", "-1e400"]


def _csv_mutation(text: str, rng: np.random.Generator) -> tuple[str, bytes]:
    """One mutation of a valid demonstrations CSV: (its description, the mutated bytes)."""
    lines = text.split("\n")[:-1]
    header, rows = lines[0].split(","), [line.split(",") for line in lines[1:]]
    col = {name: k for k, name in enumerate(header)}
    demo_of = [r[col["demo"]] for r in rows]
    # rows with a successor in the same demonstration, so that a change of order or time shows
    inner = [k for k in range(len(rows) - 1) if demo_of[k] == demo_of[k + 1]]

    def out(rows_: list[list[str]], head: list[str] | None = None, newline: str = "\n") -> bytes:
        return (
            newline.join(",".join(r) for r in [head or header, *rows_]).encode() + newline.encode()
        )

    crlf = rng.random() < 0.15  # some cases in CRLF, as a Windows editor writes them
    nl = "\r\n" if crlf else "\n"
    tag = " (CRLF)" if crlf else ""
    op = [
        "truncate",
        "flip",
        "swap",
        "duplicate",
        "missing",
        "cell",
        "nonfinite",
        "huge",
        "decreasing",
        "repeated",
        "ragged",
        "empty",
        "bom",
        "crlf",
    ][int(rng.integers(14))]
    k = inner[int(rng.integers(len(inner)))]
    if op == "truncate":  # inside a row: a field or the label cut short
        line = ",".join(rows[k])
        cut = int(rng.integers(1, len(line)))
        return f"truncate row {k} at {cut}{tag}", out(rows[:k], newline=nl) + line[:cut].encode()
    if op == "flip":
        data = out(rows)
        pos = int(rng.integers(len(header) + 1, len(data)))
        byte = rng.choice(list(b'xq#;|,\n"') + [0x00, 0xFF, 0xC3, 0x0D])
        return f"byte {pos} -> {int(byte):#04x}", data[:pos] + bytes([int(byte)]) + data[pos + 1 :]
    if op == "swap":
        pairs = [
            ("demo", "t"),
            ("demo", "label"),
            ("t", "label"),
            ("x", "label"),
            ("y", "label"),
            ("demo", "x"),
        ]
        a, b = pairs[int(rng.integers(len(pairs)))]
        head = list(header)
        head[col[a]], head[col[b]] = b, a
        return f"swap columns {a} and {b} in the header{tag}", out(rows, head, nl)
    if op == "duplicate":
        name = ["demo", "t", "x", "y", "label"][int(rng.integers(5))]
        c = col[name]
        return f"duplicate column {name}{tag}", out([[*r, r[c]] for r in rows], [*header, name], nl)
    if op == "missing":
        name = ["demo", "t", "x", "y"][int(rng.integers(4))]
        c = col[name]
        return f"missing column {name}{tag}", out(
            [r[:c] + r[c + 1 :] for r in rows], header[:c] + header[c + 1 :], nl
        )
    new = [list(r) for r in rows]
    if op == "cell":
        name = ["demo", "t", "x", "y"][int(rng.integers(4))]
        value = _NOT_NUMBERS[int(rng.integers(len(_NOT_NUMBERS)))]
        new[k][col[name]] = f'"{value}"' if "," in value else value
        return f"row {k} {name} = {value!r}{tag}", out(new, newline=nl)
    if op == "nonfinite":
        name = ["t", "x", "y"][int(rng.integers(3))]
        new[k][col[name]] = _NON_FINITE[int(rng.integers(len(_NON_FINITE)))]
        return f"row {k} {name} = {new[k][col[name]]}{tag}", out(new, newline=nl)
    if op == "huge":
        name, value = [
            ("x", "1e200"),
            ("y", "-1e151"),
            ("x", "9" * 400),
            ("t", "1e308"),
            ("demo", "9" * 30),
            ("y", "1.5e308"),
        ][int(rng.integers(6))]
        new[k][col[name]] = value
        return f"row {k} {name} = {value[:12]}{tag}", out(new, newline=nl)
    if op == "decreasing":
        new[k][col["t"]], new[k + 1][col["t"]] = new[k + 1][col["t"]], new[k][col["t"]]
        return f"rows {k} and {k + 1} swap their times{tag}", out(new, newline=nl)
    if op == "repeated":
        new[k + 1][col["t"]] = new[k][col["t"]]
        return f"row {k + 1} repeats the time of row {k}{tag}", out(new, newline=nl)
    if op == "ragged":
        new[k] = new[k][:-1] if rng.random() < 0.5 else [*new[k], "1.0"]
        return f"row {k} has {len(new[k])} fields{tag}", out(new, newline=nl)
    if op == "empty":
        return ["empty file", "header only", "blank lines only"][k % 3], [b"", out([]), b"\n\n\n"][
            k % 3
        ]
    if (
        op == "bom"
    ):  # a byte-order mark, with a bad row so that the case is invalid whatever the BOM does
        new[k] = new[k][:-1]
        return f"BOM and row {k} short a field{tag}", b"\xef\xbb\xbf" + out(new, newline=nl)
    # crlf: line endings mixed: a bare CR ends one row
    data = out(rows)
    nth = data.split(b"\n")
    nth[k + 1] += b"\r"
    return f"row {k} ends in a bare CR", b"\r".join(
        [b"\n".join(nth[: k + 2]), b"\n".join(nth[k + 2 :])]
    )


def test_fuzz_demonstration_csv(inputs, tmp_path, capsys):
    tally = Tally("csv")
    text = inputs["csv"].read_text()
    for i in range(CASES["csv"]):
        what, data = _csv_mutation(text, _rng("csv", i))
        path = tmp_path / f"demos_{i}.csv"
        path.write_bytes(data)
        error = tally.api(i, what, lambda path=path: load_demos(path, n_dims=2), path)
        out = tmp_path / f"out_{i}"
        line = tally.cli(i, what, _feedback(path, out), capsys, [str(path)], out)
        if error is not None and line is not None and line != f"negfb: error: {error}":
            tally.problem(i, what, f"the command line says {line!r}, the API {error}")
    tally.check(CASES["csv"])


# --------------------------------------------------------------------------- 3. NPZ


class _Touch:
    """Unpickling this creates ``marker``: a pickled member that is ever unpickled shows."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # noqa: ANN204
        return (Path.touch, (self.marker,))


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=True)
    return buf.getvalue()


def _npy_header(shape: tuple, descr: str = "<f8", data: bytes = b"") -> bytes:
    """A .npy member whose header claims ``shape`` of ``descr``, followed by ``data``."""
    header = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + data


def _zip(members: list[tuple[str, bytes]]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns of a duplicate name, which is the point
        for name, data in members:
            z.writestr(name, data)
    return buf.getvalue()


def _zip_structure(data: bytes) -> list[int]:
    """Offsets of the bytes zipfile reads in every local and central header.

    The signature, name and extra lengths and the name of a local header; the signature,
    flags, method, CRC, sizes, lengths, offset and name of a central one (what it ignores,
    such as times and attributes, a flip leaves valid).
    """
    spots = []
    for sig, fields, lengths in (
        (b"PK\x03\x04", [*range(4), *range(26, 30)], 26),
        (b"PK\x01\x02", [*range(4), *range(8, 12), *range(16, 34), *range(42, 46)], 28),
    ):
        start = data.find(sig)
        while start >= 0:
            name = int.from_bytes(data[start + lengths : start + lengths + 2], "little")
            head = 30 if lengths == 26 else 46
            spots += [start + k for k in fields] + list(range(start + head, start + head + name))
            start = data.find(sig, start + 1)
    return spots


def _zip_field(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    """A central directory entry's flags or compression method set to what zipfile cannot read."""
    entries = []
    start = data.find(b"PK\x01\x02")
    while start >= 0:
        entries.append(start)
        start = data.find(b"PK\x01\x02", start + 1)
    at = entries[int(rng.integers(len(entries)))]
    field, offset, values = [
        ("flags", 8, [0x01, 0x20, 0x40, 0x41]),
        ("method", 10, [1, 6, 9, 12, 14, 93, 98, 99, 0xFFFF]),
    ][int(rng.integers(2))]
    value = values[int(rng.integers(len(values)))]
    return f"central entry at {at}: {field} = {value:#x}", data[: at + offset] + value.to_bytes(
        2, "little"
    ) + data[at + offset + 2 :]


def _npz_mutation(
    arrays: dict[str, np.ndarray], raw: bytes, marker: Path, rng: np.random.Generator
) -> tuple[str, bytes]:
    """One mutation of a valid demonstrations NPZ: (its description, the mutated bytes)."""
    n = sum(1 for k in arrays if k.startswith("x_"))
    i = int(rng.integers(n))
    members = [(f"{k}.npy", _npy(v)) for k, v in arrays.items()]

    def replace(name: str, data: bytes) -> list[tuple[str, bytes]]:
        return [(m, data if m == f"{name}.npy" else d) for m, d in members]

    x, t = arrays[f"x_{i}"], arrays[f"t_{i}"]
    op = [
        "dtype",
        "shape",
        "missing",
        "extra",
        "truncate",
        "flip",
        "pickle",
        "huge",
        "garbage",
        "zipfield",
    ][int(rng.integers(10))]
    if op == "zipfield":
        return _zip_field(raw, rng)
    if op == "dtype":
        name, value = [
            (f"x_{i}", x.astype(object)),
            (f"x_{i}", x.astype(str)),
            (f"x_{i}", x.astype(complex)),
            (f"x_{i}", x > 0),
            (f"x_{i}", x.astype("datetime64[s]")),
            (f"t_{i}", t.astype(str)),
            (f"t_{i}", t.astype(complex)),
            (f"t_{i}", t.astype(object)),
            (f"x_{i}", np.zeros(len(x), dtype=[("a", "<f8"), ("b", "<f8")])),
            (f"label_{i}", np.array(3)),
            (f"label_{i}", np.array("over", dtype=object)),
            (f"label_{i}", np.array("")),
            (f"label_{i}", np.array(["over", "under"])),
            (f"t_{i}", t.astype("timedelta64[s]")),
        ][int(rng.integers(14))]
        return f"{name} as {value.dtype}{value.shape}", _zip(replace(name, _npy(value)))
    if op == "shape":
        name, value = [
            (f"x_{i}", x.ravel()),
            (f"x_{i}", x[:, None, :]),
            (f"x_{i}", np.column_stack([x, x[:, :1]])),
            (f"x_{i}", x[:1]),
            (f"x_{i}", x[:0]),
            (f"x_{i}", x.T.copy()),
            (f"t_{i}", t[:-1]),
            (f"t_{i}", np.r_[t, t[-1] + 1]),
            (f"x_{i}", np.array(1.0)),
            (f"x_{i}", x[:, :0]),
        ][int(rng.integers(10))]
        return f"{name} of shape {value.shape}", _zip(replace(name, _npy(value)))
    if op == "missing":
        return f"x_{i} missing", _zip([(m, d) for m, d in members if m != f"x_{i}.npy"])
    if op == "extra":
        name, data = [
            (f"t_{n}.npy", _npy(t)),
            (f"label_{n}.npy", _npy(np.array("over"))),
            (f"x_{n + 1}.npy", _npy(x)),
            (f"x_{i}.npy", _npy(x[::-1].copy())),
            (f"x_{i}", _npy(x)),
        ][int(rng.integers(5))]
        return f"extra member {name}", _zip([*members, (name, data)])
    if op == "truncate":
        cut = int(rng.integers(len(raw) - 1))
        return f"truncated at byte {cut}", raw[:cut]
    if op == "flip":
        spots = _zip_structure(raw)
        pos = int(rng.choice(spots)) if rng.random() < 0.7 else int(rng.integers(len(raw)))
        byte = raw[pos] ^ int(rng.integers(1, 256))
        return f"byte {pos} xor -> {byte:#04x}", raw[:pos] + bytes([byte]) + raw[pos + 1 :]
    if op == "pickle":
        obj = np.array([_Touch(marker)], dtype=object)
        name = [f"x_{i}", f"t_{i}", f"label_{i}"][int(rng.integers(3))]
        plain = pickle.dumps(_Touch(marker)) if rng.random() < 0.3 else _npy(obj)
        return f"{name} a pickled object", _zip(replace(name, plain))
    if op == "huge":
        shape, descr = [
            ((10**12, 2), "<f8"),
            ((2**40, 2**40), "<f8"),
            ((100, 10**9), "<f8"),
            ((10**7, 10**7), "<u1"),
            ((-1, 2), "<f8"),
            ((2**63 - 1,), "<f8"),
            ((50, 2), "<U1000000000"),
        ][int(rng.integers(7))]
        name = [f"x_{i}", f"t_{i}"][int(rng.integers(2))]
        return f"{name} header claims {shape} of {descr}", _zip(
            replace(name, _npy_header(shape, descr, b"\0" * 64))
        )
    garbage = [
        raw[::-1],
        b"not a zip at all\n",
        b"PK\x05\x06" + b"\0" * 18,
        b"PK\x03\x04" + bytes(rng.bytes(200)),
    ]
    k = int(rng.integers(len(garbage)))
    return f"garbage file #{k}", garbage[k]


def test_fuzz_demonstration_npz(inputs, tmp_path, capsys):
    tally = Tally("npz")
    raw = inputs["npz"].read_bytes()
    with np.load(inputs["npz"]) as z:
        arrays = {k: z[k] for k in z.files}
    marker = tmp_path / "unpickled"
    for i in range(CASES["npz"]):
        what, data = _npz_mutation(arrays, raw, marker, _rng("npz", i))
        path = tmp_path / f"demos_{i}.npz"
        path.write_bytes(data)
        error = tally.api(i, what, lambda path=path: load_demos(path, n_dims=2), path)
        out = tmp_path / f"out_{i}"
        line = tally.cli(i, what, _feedback(path, out), capsys, [str(path)], out)
        if error is not None and line is not None and line != f"negfb: error: {error}":
            tally.problem(i, what, f"the command line says {line!r}, the API {error}")
        if marker.exists():
            tally.problem(i, what, "a pickled member was unpickled")
            marker.unlink()
    tally.check(CASES["npz"])


# --------------------------------------------------------------------------- 4. options

#: per option of ``negfb feedback``: values that are valid (and small) and values that are not
_FEEDBACK = {
    "--trials": (["1"], ["0", "-1", "x", "1.5", "", "1e3"]),
    "--cycles": (["0"], ["-1", "-100", "two", "0.5"]),
    "--cells": (["16", "8"], ["3", "0", "-16", "100000", "16.0", "10**6"]),
    "--n-demos": (["2", "3"], ["0", "-2", "21", "1000000", "2.0"]),
    "--seed": (["0", "7", str(2**70)], ["-1", "-99999999999999999999", "s", "1e5"]),
    "--method": (["poe", "moe", "nw", "none"], ["POE", "pox", "", "mixture"]),
    "--selection": (["mask", "central", "none"], ["manual", "all", "MASK"]),
    "--threshold": (["50", "0", "100"], ["-1", "100.5", "1e308", "nan", "inf", "-inf", "fifty"]),
    "--mask-cells": (["2", "30"], ["1", "0", "-3", "1000000", "3.5"]),
    "--components": (["1", "4"], ["0", "-1", "two", "1.0"]),
    "--readout": (["moment", "mixture"], ["mean", "MOMENT"]),
    "--beta": (["1", "0.5"], ["0", "-0.5", "1.5", "1e308", "nan", "-inf"]),
    "--avoid-reach": (["0.6", "2"], ["0", "-1", "inf", "nan", "far"]),
    "--avoid-components": (["1", "3"], ["0", "-1", "1.5"]),
    "--avoid-floor": (["0", "0.25"], ["-0.1", "-1e308", "nan", "inf"]),
    "--sample-step": (["0.5", "2"], ["0", "-1", "1e308", "1e300", "1e9", "nan", "inf"]),
    "--sample-smooth": (["0", "3"], ["-1", "1e308", "1e300", "1e9", "nan", "-inf"]),
    "--generator": (["sample"], ["random", "Sample", "optimize"]),
    "--executor": (["check"], ["drake", "fcl"]),
    "--judge": (["auto"], ["human", "robot"]),
    "--jobs": (["1"], ["0", "-2", "many"]),
}


def _feedback_case(
    rng: np.random.Generator, demos: Path, out: Path
) -> tuple[str, list[str], list[str]]:
    """A random combination of options, one to three of them bad: (description, argv, options to name)."""
    names = list(_FEEDBACK)
    chosen = [names[k] for k in rng.permutation(len(names))[: int(rng.integers(1, 7))]]
    n_bad = 0 if rng.random() < 0.03 else int(rng.integers(1, min(3, len(chosen)) + 1))
    settings = {"--trials": "1", "--cycles": "0", "--cells": "16"}
    bad = []
    for k, name in enumerate(chosen):
        good, wrong = _FEEDBACK[name]
        pool = wrong if k < n_bad else good
        settings[name] = pool[int(rng.integers(len(pool)))]
        if k < n_bad:
            bad.append(name)
    argv = [
        "feedback",
        "--task",
        "planar_simple",
        "--demos",
        str(demos),
        "--quiet",
        "--out",
        str(out),
    ]
    for name, value in settings.items():
        argv.append(f"{name}={value}")
    if (
        n_bad and rng.random() < 0.1
    ):  # a bad combination instead: --sample-* with the optimiser, --resume of nothing
        extra, option = [
            (["--generator", "optimise", "--sample-step", "1"], "--sample-step"),
            (["--resume"], str(out)),
            (["--scene", str(demos)], "--task/--scene"),
        ][int(rng.integers(3))]
        argv += extra
        bad.append(option)
    return (
        f"{settings}{' ' + ' '.join(argv[len(argv) - 3 :]) if bad and bad[-1] not in settings else ''}",
        argv,
        bad,
    )


#: options of ``inspect``, ``demos`` and ``replay``, each case one bad value
_OTHERS = [
    (["inspect", "--task", "planar_simple", "--components", "0"], "--components"),
    (["inspect", "--task", "planar_simple", "--components", "-3"], "--components"),
    (["inspect", "--task", "planar_simple", "--valley", "0"], "--valley"),
    (["inspect", "--task", "planar_simple", "--valley", "1.5"], "--valley"),
    (["inspect", "--task", "planar_simple", "--valley", "nan"], "--valley"),
    (["inspect", "--task", "planar_simple", "--separation", "-1"], "--separation"),
    (["inspect", "--task", "planar_simple", "--separation", "inf"], "--separation"),
    (["inspect", "--task", "planar_simple", "--threshold", "101"], "--threshold"),
    (["inspect", "--task", "planar_simple", "--seed", "-5"], "--seed"),
    (["inspect", "--task", "planar_simple", "--components", "k"], "--components"),
    (["inspect", "--task", "planar_slalom", "--scene", "x.toml"], "--task/--scene"),
    (["demos", "--task", "planar_simple", "--seed", "-1"], "--seed"),
    (["demos", "--task", "planar_simple", "--seed", "zero"], "--seed"),
    (["demos", "--task", "planar_sample"], "--task"),
    (["demos"], "--task/--scene"),
    (["replay", "RUN", "--port", "-1"], "--port"),
    (["replay", "RUN", "--port", "65536"], "--port"),
    (["replay", "RUN", "--port", "http"], "--port"),
    (["replay", "RUN", "--trial", "one"], "--trial"),
    (["replay", "RUN", "--serve", "inf"], "--serve"),
    (["replay", "RUN", "--serve", "nan"], "--serve"),
]


def test_fuzz_command_line_options(inputs, tmp_path, capsys):
    tally = Tally("options")
    n_other = 24
    for i in range(CASES["options"] - n_other):
        out = tmp_path / f"out_{i}"
        what, argv, bad = _feedback_case(_rng("options", i), inputs["csv"], out)
        tally.cli(i, what, argv, capsys, bad, out)
    for j in range(n_other):
        i = CASES["options"] - n_other + j
        rng = _rng("options", i)
        args, option = _OTHERS[j % len(_OTHERS)]
        out = tmp_path / f"other_{i}"
        target = {
            "inspect": out / "plot.png",
            "demos": out / ("demos.npz" if rng.random() < 0.5 else "demos.csv"),
        }
        argv = list(args)
        if args[0] in target:
            argv += ["--out", str(target[args[0]])]
        else:
            argv = [a if a != "RUN" else str(inputs["run"]) for a in argv] + [
                "--html",
                str(out / "r.html"),
            ]
        tally.cli(i, " ".join(argv), argv, capsys, [option], out)
    tally.check(CASES["options"])


# --------------------------------------------------------------------------- 5. resume


def _json_mutation(text: str, rng: np.random.Generator) -> tuple[str, bytes]:
    """One mutation of a run's ``config.json``."""
    config = json.loads(text)
    flat = [(p, v) for p, v in _walk(config) if p and not isinstance(v, dict)]
    op = ["truncate", "field", "type", "deep", "bytes", "kind"][int(rng.integers(6))]
    if op == "truncate":
        cut = int(rng.integers(len(text) - 2))
        return f"config.json truncated at {cut}", text[:cut].encode()
    if op == "bytes":
        data = text.encode()
        pos = int(rng.integers(len(data)))
        return f"config.json byte {pos} -> 0xff", data[:pos] + b"\xff" + data[pos + 1 :]
    if op == "deep":
        depth = int(rng.choice([50, 5000, 100_000]))
        path, _ = flat[int(rng.integers(len(flat)))]
        _set(config, path, "@DEEP@")
        return f"config.json {path} nested {depth} deep", json.dumps(config).replace(
            '"@DEEP@"', "[" * depth + "1" + "]" * depth
        ).encode()
    if op == "kind":
        value = [
            "[]",
            "null",
            "42",
            '"config"',
            "[" + text + "]",
            "{}",
            '{"scene_sha256": null, "demos_sha256": null}',
            '{"trials": ' + "9" * 5000 + "}",
        ][int(rng.integers(8))]
        return f"config.json is {value[:30]!r}", value.encode()
    path, value = flat[int(rng.integers(len(flat)))]
    if op == "field":
        if isinstance(value, bool):
            new = not value
        elif isinstance(value, int):
            new = value + int(rng.integers(1, 5))
        elif isinstance(value, float):
            new = value * 1.5 + 0.1
        elif isinstance(value, str):
            new = value[::-1] if len(value) > 1 and value[::-1] != value else value + "x"
        else:
            new = "changed"
    else:
        if isinstance(value, bool):
            options = ["true", 1, None, [True]]
        elif isinstance(value, int):
            options = [str(value), None, [value], {"v": value}, value + 0.5, float("nan")]
        elif isinstance(value, float):
            options = [str(value), None, [value], {"v": value}, float("inf")]
        else:
            options = [None, 0, [value], {"v": value}]
        new = options[int(rng.integers(len(options)))]
    _set(config, path, new)
    return f"config.json {path} {value!r:.20} -> {new!r:.20}", json.dumps(config, indent=2).encode()


def _rewrite_npz(path: Path, change: Callable[[dict[str, np.ndarray]], None]) -> None:
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    change(arrays)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    path.write_bytes(buf.getvalue())


def _state_mutation(run: Path, rng: np.random.Generator) -> str:
    """One mutation of a state file of the run in ``run`` (changed in place); returns its description."""
    states = sorted((run / "state").glob("trial_*.npz"))
    path = states[int(rng.integers(len(states)))]
    data = path.read_bytes()
    op = ["truncate", "flip", "swap", "drop", "member", "header", "zipfield"][int(rng.integers(7))]
    if op == "zipfield":
        what, data = _zip_field(data, rng)
        path.write_bytes(data)
        return f"{path.name} {what}"
    if op == "truncate":
        cut = int(rng.integers(len(data) - 1))
        path.write_bytes(data[:cut])
        return f"{path.name} truncated at {cut}"
    if op == "flip":
        spots = _zip_structure(data)
        pos = int(rng.choice(spots)) if rng.random() < 0.7 else int(rng.integers(len(data)))
        byte = data[pos] ^ int(rng.integers(1, 256))
        path.write_bytes(data[:pos] + bytes([byte]) + data[pos + 1 :])
        return f"{path.name} byte {pos} xor -> {byte:#04x}"
    if op == "swap":
        a, b = states[0].read_bytes(), states[1].read_bytes()
        states[0].write_bytes(b)
        states[1].write_bytes(a)
        return "trial_00000.npz and trial_00001.npz swapped"
    with np.load(path) as z:
        names = list(z.files)
    name = names[int(rng.integers(len(names)))]
    if op == "drop":
        _rewrite_npz(path, lambda arrays: arrays.pop(name))
        return f"{path.name} without {name}"
    if op == "member":
        value = [
            np.array("text"),
            np.zeros((2, 2, 2, 2)),
            np.array([np.nan]),
            np.array([], dtype=float),
            np.array([1 + 2j]),
        ][int(rng.integers(5))]
        if name == "header_json":
            value = np.frombuffer(b"\xff\xfe not json", dtype=np.uint8)

        def put(arrays: dict[str, np.ndarray]) -> None:
            arrays[name] = value

        _rewrite_npz(path, put)
        return f"{path.name} {name} replaced by {value.dtype}{value.shape}"
    with np.load(path) as z:
        header = json.loads(z["header_json"].tobytes())
    change = ["list", "extra", "config", "method", "schema", "trial", "records", "run"][
        int(rng.integers(8))
    ]
    if change == "list":
        header = [header]
    elif change == "extra":
        header["extra"] = ["not", "a", "table"]
    elif change == "config":
        header["config"] = "poe"
    elif change == "method":
        header["method"] = "pox"
    elif change == "schema":
        header["schema_version"] = 2
    elif change == "trial":
        header["extra"]["trial"] = str(header["extra"]["trial"])
    elif change == "records":
        header["extra"]["records"] = [{"cycle": 0}, "two"]
    else:
        header["extra"]["run_sha256"] = header["extra"]["run_sha256"][::-1]

    def put_header(arrays: dict[str, np.ndarray]) -> None:
        arrays["header_json"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)

    _rewrite_npz(path, put_header)
    return f"{path.name} header: {change}"


def test_fuzz_resume_files(inputs, tmp_path, capsys):
    tally = Tally("resume")
    base = inputs["run"]
    argv = [
        "feedback",
        "--task",
        "planar_simple",
        "--demos",
        str(inputs["csv"]),
        "--trials",
        "2",
        "--cycles",
        "1",
        "--cells",
        "16",
        "--quiet",
        "--resume",
    ]
    for i in range(CASES["resume"]):
        rng = _rng("resume", i)
        run = tmp_path / f"run_{i}"
        shutil.copytree(base, run)
        if rng.random() < 0.5:
            what, data = _json_mutation((run / "config.json").read_text(), rng)
            (run / "config.json").write_bytes(data)
        else:
            what = _state_mutation(run, rng)
        before = _tree(run)
        tally.cli(i, what, [*argv, "--out", str(run)], capsys, [str(run)], run, before)
    tally.check(CASES["resume"])


# --------------------------------------------------------------------------- regressions
#
# The exact cases the fuzzer found, each a traceback, a file written or an error that did
# not name its option before the fix.


def _one_line(capsys, code: int, *expected: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("negfb: error: "), err
    for text in expected:
        assert text in err[0], err[0]
    return err[0]


@pytest.mark.parametrize("option", ["--sample-step", "--sample-smooth"])
def test_regression_sample_width_of_1e308_is_refused_before_the_run(
    option, inputs, tmp_path, capsys
):
    # was an OverflowError from scipy's kernel, after config.json had been written
    out = tmp_path / "out"
    capsys.readouterr()
    _one_line(capsys, main(_feedback(inputs["csv"], out, option, "1e308")), option, "1000")
    assert not out.exists()


@pytest.mark.parametrize(
    ("field", "offset", "value"),
    [
        ("flags", 8, 0x01),
        ("flags", 8, 0x20),
        ("flags", 8, 0x40),
        ("method", 10, 99),
        ("version", 6, 0x59),
    ],
)
def test_regression_npz_entry_zipfile_cannot_read_is_an_input_error(
    field, offset, value, inputs, tmp_path
):
    # encrypted, patched or strongly encrypted entries, an unknown method or zip version: were
    # RuntimeError and NotImplementedError tracebacks from load_demos and load_policy
    from negfb_control.persist import load_policy

    for source, load in (
        (inputs["npz"], load_demos),
        (inputs["run"] / "state" / "trial_00000.npz", load_policy),
    ):
        data = source.read_bytes()
        at = data.find(b"PK\x01\x02")
        path = tmp_path / source.name
        path.write_bytes(
            data[: at + offset] + value.to_bytes(2, "little") + data[at + offset + 2 :]
        )
        with pytest.raises(InputError, match="not a readable"):
            load(path)


@pytest.mark.parametrize(
    ("drop", "add", "member"),
    [("x_5", None, "t_5"), (None, "t_20", "t_20"), (None, "x_3", "x_3"), (None, "notes", "notes")],
)
def test_regression_npz_member_outside_x0_to_xn_is_refused(drop, add, member, inputs, tmp_path):
    # a gap in the numbering silently dropped every later demonstration; a second x_3, the one read
    with np.load(inputs["npz"]) as z:
        members = [(f"{k}.npy", _npy(z[k])) for k in z.files if k != drop]
    if add is not None:
        members.append((f"{add}.npy", _npy(np.zeros((3, 2)))))
    path = tmp_path / "d.npz"
    path.write_bytes(_zip(members))
    with pytest.raises(InputError, match=f"field '{member}'"):
        load_demos(path)


def test_regression_config_json_nested_too_deep_is_refused(inputs, tmp_path, capsys):
    # was a RecursionError from json.loads
    run = tmp_path / "run"
    shutil.copytree(inputs["run"], run)
    (run / "config.json").write_text("[" * 100_000 + "]" * 100_000)
    before = _tree(run)
    argv = [
        "feedback",
        "--task",
        "planar_simple",
        "--demos",
        str(inputs["csv"]),
        "--trials",
        "2",
        "--cycles",
        "1",
        "--cells",
        "16",
        "--quiet",
        "--resume",
        "--out",
        str(run),
    ]
    capsys.readouterr()
    _one_line(capsys, main(argv), str(run / "config.json"), "nested too deep")
    assert _tree(run) == before


@pytest.mark.parametrize("change", ["list", "extra", "records"])
def test_regression_state_header_of_another_shape_is_refused(change, inputs, tmp_path, capsys):
    # a header that is a list, an 'extra' that is not an object: AttributeError; records that
    # are not the trial's cycles: a KeyError in the summary, after cycles.jsonl was rewritten
    run = tmp_path / "run"
    shutil.copytree(inputs["run"], run)
    path = run / "state" / "trial_00001.npz"
    with np.load(path) as z:
        header = json.loads(z["header_json"].tobytes())
    header = {
        "list": lambda h: [h],
        "extra": lambda h: {**h, "extra": ["x"]},
        "records": lambda h: {**h, "extra": {**h["extra"], "records": [{"cycle": 0}, "two"]}},
    }[change](header)

    def put(arrays: dict[str, np.ndarray]) -> None:
        arrays["header_json"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)

    _rewrite_npz(path, put)
    before = _tree(run)
    argv = [
        "feedback",
        "--task",
        "planar_simple",
        "--demos",
        str(inputs["csv"]),
        "--trials",
        "2",
        "--cycles",
        "1",
        "--cells",
        "16",
        "--quiet",
        "--resume",
        "--out",
        str(run),
    ]
    capsys.readouterr()
    _one_line(capsys, main(argv), str(path))
    assert _tree(run) == before


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--trials", "-1"], "--trials"),
        (["--n-demos", "0"], "--n-demos"),
        (["--cycles", "-1"], "--cycles"),
    ],
)
def test_regression_run_size_errors_name_their_option(args, option, inputs, tmp_path, capsys):
    # were "options: trials must be at least 1"
    out = tmp_path / "out"
    capsys.readouterr()
    _one_line(capsys, main([*_feedback(inputs["csv"], out), *args]), f"negfb: error: {option}: ")
    assert not out.exists()


def test_regression_inspect_threshold_error_names_the_option(tmp_path, capsys):
    capsys.readouterr()
    _one_line(
        capsys,
        main(
            [
                "inspect",
                "--task",
                "planar_simple",
                "--threshold",
                "101",
                "--out",
                str(tmp_path / "p.png"),
            ]
        ),
        "negfb: error: --threshold: ",
    )
    assert not (tmp_path / "p.png").exists()
