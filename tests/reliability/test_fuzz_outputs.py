"""Seeded fuzzing of output paths: every output pointed where it must not write.

Each case picks a command (``inspect --out``, ``demos --out``, ``replay --html`` write a
file; ``feedback --out``, ``demo --out``, ``experiment --out`` fill a folder) and a target
of one kind: one of the command's inputs (directly or through a link), a run's own file or
its ``state/`` folder, a new file inside a run (no ``--force``), an existing file (no
``--force``), a folder holding another command's run, an empty path, a component longer
than NAME_MAX, a path longer than PATH_MAX, a dangling or looping link, a path under a
file, or a folder another process is writing (holding its run lock: the folder itself, one
above it, one inside it). Every case must end with exit status 2, one line on stderr
naming the path (or the option, for an empty one), no traceback, and every file of the
world it ran in byte for byte as before (hashed before and after).

Seed: :data:`SEED`; case i draws from ``default_rng([SEED, 0, i])``; :data:`CASES` cases
per run (about 10 s here).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import traceback
from pathlib import Path

import numpy as np
import pytest

from negfb import main

ROOT = Path(__file__).resolve().parents[2]
SEED = 2026
CASES = 180
TINY = ["--task", "planar_simple", "--trials", "2", "--cycles", "1", "--cells", "16", "--quiet"]
KINDS = (
    "input",
    "input_link",
    "run_file",
    "inside_run",
    "existing",
    "other_run",
    "empty",
    "long_component",
    "path_max",
    "dangling",
    "looping",
    "under_file",
    "locked_same",
    "locked_above",
    "locked_inside",
)
FILE_COMMANDS = ("inspect", "demos", "replay")
FOLDER_COMMANDS = ("feedback", "demo", "experiment")
RUN_MEMBERS = (
    "config.json",
    "cycles.jsonl",
    "results.json",
    "timings.json",
    "success.png",
    "success.svg",
    "trial.png",
    "state/trial_00000.npz",
    "state/trial_00001.npz",
)

HOLDER = """
import sys, time
from contextlib import ExitStack
from negfb_control.io import run_lock
with ExitStack() as stack:
    for folder in sys.argv[1:]:
        stack.enter_context(run_lock(folder, "negfb feedback --out " + folder))
    print("locked", flush=True)
    time.sleep(600)
"""


def _tree(folder: Path) -> dict[str, str]:
    """Every path under ``folder`` (links not followed): its bytes' SHA-256, "dir" or where it links."""
    out = {}
    for dirpath, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(dirpath) / name
            key = str(p.relative_to(folder))
            if p.is_symlink():
                out[key] = "-> " + os.readlink(p)
            elif p.is_dir():
                out[key] = "dir"
            else:
                out[key] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A folder holding a finished run, inputs, links, and three folders a live process is writing."""
    w = tmp_path_factory.mktemp("fuzz-outputs")
    assert main(["feedback", *TINY, "--out", str(w / "run")]) == 0
    shutil.copy(ROOT / "models" / "scenes" / "planar_simple.toml", w / "scene.toml")
    assert main(["demos", "--task", "planar_simple", "--out", str(w / "demos.csv")]) == 0
    (w / "rec.npz").write_bytes(b"not really a recording\n")
    (w / "other.png").write_bytes(b"someone's plot\n")
    (w / "other.csv").write_bytes(b"someone's table\n")
    (w / "afile").write_bytes(b"a file\n")
    (w / "dangling").symlink_to("nowhere")
    (w / "looping").symlink_to("looping")
    for name in ("scene.toml", "demos.csv", "rec.npz"):
        (w / f"alias-{name}").symlink_to(name)
    shutil.copytree(w / "run", w / "busy")
    (w / "outer").mkdir()
    (w / "inner" / "deep").mkdir(parents=True)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            HOLDER,
            str(w / "busy"),
            str(w / "outer"),
            str(w / "inner" / "deep"),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "locked"
        yield w
    finally:
        proc.kill()
        proc.wait()


def _inputs(command: str, w: Path, rng: np.random.Generator) -> tuple[list[str], list[Path]]:
    """The command's input arguments and the files they name."""
    if command == "replay":
        run = [w / "run", w / "rec.npz"][int(rng.integers(2))]
        return [str(run)], [run] if run.is_file() else [w / "run" / "cycles.jsonl"]
    if command == "inspect":
        if rng.random() < 0.5:
            return ["--scene", str(w / "scene.toml"), "--demos", str(w / "demos.csv")], [
                w / "scene.toml",
                w / "demos.csv",
            ]
        return ["--task", "planar_simple", "--demos", str(w / "demos.csv")], [w / "demos.csv"]
    if command == "demos":
        return ["--scene", str(w / "scene.toml")], [w / "scene.toml"]
    if command == "feedback":
        return [*TINY, "--demos", str(w / "demos.csv")], [w / "demos.csv"]
    if command == "experiment":
        return ["simple_methods", "--trials", "1", "--cycles", "0", "--quiet"], []
    return ["--no-franka", "--quiet", "--trials", "1"], []


def _long(rng: np.random.Generator, n: int) -> str:
    return "".join(rng.choice(list("abcxyz0189_-"), size=n))


def _case(w: Path, rng: np.random.Generator) -> tuple[str, list[str], list[str]]:
    """(what, argv, names the error line may give) for one case."""
    kind = KINDS[int(rng.integers(len(KINDS)))]
    commands = (
        FOLDER_COMMANDS
        if kind == "other_run" or kind.startswith("locked")
        else FILE_COMMANDS + FOLDER_COMMANDS
    )
    command = commands[int(rng.integers(len(commands)))]
    args, given = _inputs(command, w, rng)
    option = "--html" if command == "replay" else "--out"
    suffix = {"inspect": ".png", "demos": ".csv", "replay": ".html"}.get(command, "")
    force = bool(rng.random() < 0.5)
    folder = command in FOLDER_COMMANDS
    if kind == "input":
        target = str(given[int(rng.integers(len(given)))]) if given else str(w / "scene.toml")
    elif kind == "input_link":
        target = (
            str(w / f"alias-{given[0].name}")
            if given and (w / f"alias-{given[0].name}").exists()
            else str(w / "alias-scene.toml")
        )
        force = True if not folder else force
    elif kind == "run_file":
        member = RUN_MEMBERS[int(rng.integers(len(RUN_MEMBERS)))]
        target = str(w / "run" / ("state" if folder and rng.random() < 0.7 else member))
    elif kind == "inside_run":
        target = str(w / "run" / (_long(rng, int(rng.integers(1, 12))) + suffix))
        force = False
        if (
            folder
        ):  # a folder command pointed at a run: a fresh run into it, or the demo mixing into it
            target = str(w / "run")
    elif kind == "existing":
        target = str(w / ("other.csv" if command == "demos" else "other.png"))
        force = False
        if folder:
            target = str(w / "afile")
    elif kind == "other_run":
        target = str(w / "run")
        if command == "experiment":
            target = str(w / "run" / "state")
    elif kind == "empty":
        target = ["", " ", "\t"][int(rng.integers(3))]
    elif kind == "long_component":
        parts = [str(w)] + [_long(rng, int(rng.integers(256, 400)))]
        if rng.random() < 0.5:
            parts.append("x" + suffix)
        target = os.path.join(*parts)
    elif kind == "path_max":
        target = (
            os.path.join(str(w), *[_long(rng, 200) for _ in range(int(rng.integers(21, 30)))])
            + suffix
        )
    elif kind in ("dangling", "looping"):
        target = str(w / kind)
    elif kind == "under_file":
        target = str(w / "afile" / (_long(rng, 5) + suffix))
    elif kind == "locked_same":
        target = str(w / "busy")
    elif kind == "locked_above":
        target = str(w / "outer" / _long(rng, 6))
    else:
        target = str(w / "inner")
    argv = [command, *args, option, target]
    if kind == "locked_same" and command == "feedback":
        argv.append("--resume")
    if force and command in ("inspect", "demos", "replay", "demo"):
        argv.append("--force")
    names = [option] if not target.strip() else [target]
    if kind.startswith("locked"):
        names = ["pid "]
    return (
        f"{kind} {command} {option} {target[:60]!r}{' --force' if '--force' in argv else ''}",
        argv,
        names,
    )


def test_fuzz_output_paths(world, capsys, monkeypatch):
    monkeypatch.chdir(world)
    problems, before = [], _tree(world)
    for i in range(CASES):
        rng = np.random.default_rng([SEED, 0, i])
        what, argv, names = _case(world, rng)
        capsys.readouterr()
        try:
            code = main(argv)
        except SystemExit as exc:
            code = f"argparse exit {exc.code}"
        except Exception:  # noqa: BLE001 - any exception escaping is what the fuzzer looks for
            problems.append(f"case {i} {what}: exception escaped:\n{traceback.format_exc()}")
            continue
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        if code != 2:
            problems.append(f"case {i} {what}: exit status {code}, stderr {err[-300:]!r}")
        elif len(lines) != 1 or not lines[0].startswith("negfb: error: "):
            problems.append(f"case {i} {what}: not one error line: {err!r}")
        elif not any(name in lines[0] for name in names):
            problems.append(f"case {i} {what}: the error names none of {names}: {lines[0][:300]!r}")
        after = _tree(world)
        if after != before:
            changed = sorted(k for k in set(after) | set(before) if after.get(k) != before.get(k))
            problems.append(f"case {i} {what}: changed {changed[:5]}")
            before = after
    print(f"fuzz outputs: seed {SEED}, {CASES} cases, {len(problems)} problems")
    assert not problems, f"{len(problems)} of {CASES} cases failed:\n" + "\n".join(problems[:20])
