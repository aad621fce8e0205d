"""Seeded fuzzing of what a run trusts: crafted run folders to resume, run sizes, scheduler addresses.

Each case draws from ``default_rng([SEED, k, i])`` (category ``k``, case ``i``; a failure
prints both) and must end one of two ways, with no other exception (no traceback):

- refused: an ``InputError`` on one line naming the path or option (on the command line:
  exit 2 and one line on stderr), and the folder byte for byte as it was (nothing written,
  nothing truncated);
- or, where the mutation touched only what is rebuilt from the trial states (``results.json``,
  ``cycles.jsonl``, ``timings.json``, an unfinished trial's missing state), the correct
  result: exactly the reference run's results, ``results.json`` and log.

Categories and cases per run (seed :data:`SEED`): ``folder`` 140 (a finished run of 3 trials x
3 cycles, through the API: summaries edited, truncated or replaced; paths swapped for
folders or files; states truncated, removed or joined by strays), ``size`` 60 (trials and
cycles over :data:`negfb_control.runs.config.MAX_TRIALS`, ``MAX_CYCLES`` or
``MAX_CYCLE_RECORDS`` through the API and the ``feedback``, ``experiment`` and ``benchmark``
commands) and ``scheduler`` 80 (addresses built from valid and broken parts, through
:func:`negfb_control.runs.cluster.check_scheduler_address` and, for the malformed ones, the
command line), so 280 in all.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from negfb_control.errors import InputError
from negfb_control.policies import PolicyConfig, SettingError
from negfb_control.runs.cluster import check_scheduler_address
from negfb_control.runs.config import MAX_CYCLE_RECORDS, MAX_CYCLES, MAX_TRIALS, ExperimentConfig
from negfb_control.runs.execute import run_experiment
from negfb_control.sampling import SampleGenerator
from tests.conftest import ambiguous_demos
from tests.negfb_control.test_feedback import MiddleIsBlocked
from tests.reliability.test_fuzz import _cli

SEED = 2317
CASES = {"folder": 140, "size": 60, "scheduler": 80}
CATEGORY = {name: k for k, name in enumerate(CASES)}
CONFIG = ExperimentConfig(
    method="poe",
    n_demos=2,
    cycles=2,
    trials=3,
    seed=9,
    policy=PolicyConfig(n_steps=30, n_cells=24, n_components=4),
)


def _rng(category: str, i: int) -> np.random.Generator:
    return np.random.default_rng([SEED, CATEGORY[category], i])


def _tree(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): (
            "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
        )
        for p in sorted(folder.rglob("*"))
    }


def _generator() -> SampleGenerator:
    return SampleGenerator(np.zeros(2))


class Outcomes:
    """Each case's end: refused, rebuilt, or a problem (which fails the test with its seed)."""

    def __init__(self, category: str) -> None:
        self.category = category
        self.counts = {"refused": 0, "rebuilt": 0}
        self.problems: list[str] = []

    def problem(self, i: int, what: str, why: str) -> None:
        self.problems.append(
            f"case {self.category}[{i}] (seed [{SEED}, {CATEGORY[self.category]}, {i}]) {what}: "
            f"{why}"
        )

    def refused(self, i: int, what: str, exc: BaseException, names: list[str]) -> None:
        text = str(exc)
        if "\n" in text or "\r" in text:
            self.problem(i, what, f"a multi-line error: {text!r}")
        elif not any(name in text for name in names):
            self.problem(i, what, f"the error names none of {names}: {text!r}")
        else:
            self.counts["refused"] += 1

    def check(self, n: int) -> None:
        print(f"fuzz {self.category}: seed {SEED}, {n} cases, {self.counts}")
        assert not self.problems, f"{len(self.problems)} of {n} cases failed:\n" + "\n".join(
            self.problems[:20]
        )
        assert sum(self.counts.values()) == n


# --------------------------------------------------------------------------- 1. run folders


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, Any]:
    """A finished run through the API, and what resuming it must give."""
    pool = ambiguous_demos(np.random.default_rng(3))
    run = tmp_path_factory.mktemp("fuzz-runs") / "run"
    results = run_experiment(CONFIG, pool, _generator, MiddleIsBlocked, run)
    log = _log(run)
    return {
        "pool": pool,
        "run": run,
        "results": results,
        "results_bytes": (run / "results.json").read_bytes(),
        "log": log,
    }


def _log(run: Path) -> list[tuple]:
    """Each record of ``cycles.jsonl`` as (trial, cycle, outcome, path's clearance), sorted: its
    timings left out, since a trial run again (its state lost) takes other times."""
    records = [json.loads(line) for line in (run / "cycles.jsonl").read_text().splitlines()]
    return sorted((r["trial"], r["cycle"], r["outcome"], r.get("min_clearance")) for r in records)


def _replace(path: Path, by: str) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()
    if by == "folder":
        path.mkdir()
        (path / "inside").write_text("x")
    else:
        path.write_bytes(b"not what the run keeps")


def _json_edit(text: str, rng: np.random.Generator) -> str:
    """A results.json edited: a rate changed, a key dropped or retyped, the text cut or emptied."""
    data = json.loads(text)
    op = int(rng.integers(7))
    key = str(rng.choice(sorted(data)))
    if op == 0:
        data["success_rate"][int(rng.integers(len(data["success_rate"])))] = float(
            rng.choice([0.77, 1.5, -1.0])
        )
    elif op == 1:
        del data[key]
    elif op == 2:
        data[key] = str(rng.choice(["0.77", "", "[]"]))
    elif op == 3:
        data[key] = [None, {"a": 1}, 1e308, True][int(rng.integers(4))]
    elif op == 4:
        return text[: int(rng.integers(len(text)))]
    elif op == 5:
        return ["", "[]", "null", "{}", '"success_rate"', "\x00\xff"][int(rng.integers(6))]
    else:
        data["n_trials"] = int(rng.integers(-5, 10**6))
    return json.dumps(data)


#: What a case does to the run folder, and whether it must then be refused ("refuse", naming
#: the path given) or rebuilt ("rebuild").
def _mutate(run: Path, rng: np.random.Generator) -> tuple[str, str, Path]:
    op = int(rng.integers(10))
    trial = int(rng.integers(CONFIG.trials))
    state = run / "state" / f"trial_{trial:05d}.npz"
    if op == 0:
        (run / "results.json").write_text(_json_edit((run / "results.json").read_text(), rng))
        return "results.json edited", "rebuild", run / "results.json"
    if op == 1:
        lines = (run / "cycles.jsonl").read_text().splitlines(keepends=True)
        how = int(rng.integers(4))
        if how == 0:
            kept = "".join(lines)[: int(rng.integers(len("".join(lines))))]
        elif how == 1:
            kept = "".join(
                lines[i]
                for i in sorted(rng.choice(len(lines), int(rng.integers(len(lines))), False))
            )
        elif how == 2:
            kept = "".join(lines + lines[: int(rng.integers(1, len(lines)))])
        else:
            kept = "garbage\x00" * int(rng.integers(0, 4))
        (run / "cycles.jsonl").write_text(kept)
        return f"cycles.jsonl cut or doubled ({how})", "rebuild", run / "cycles.jsonl"
    if op == 2:
        (run / "timings.json").write_text(
            ["", "{", "[1]", '{"generate_median_s": "x"}'][int(rng.integers(4))]
        )
        return "timings.json edited", "rebuild", run / "timings.json"
    if op == 3:  # an unfinished run (no results.json) missing a state: that trial runs again
        (run / "results.json").unlink()
        state.unlink()
        return f"unfinished, state {trial} missing", "rebuild", state
    if op == 4:  # a finished run missing a state: its results cannot be rebuilt
        state.unlink()
        return f"finished, state {trial} missing", "refuse", state
    if op == 5:
        name = str(
            rng.choice(
                [
                    "results.json",
                    "cycles.jsonl",
                    "timings.json",
                    "config.json",
                    "success.png",
                    "trial.png",
                    f"state/trial_{trial:05d}.npz",
                    ".cycles.jsonl.x1.tmp",
                    f"state/.trial_{trial:05d}.npz.x2.tmp",
                ]
            )
        )
        _replace(run / name, "folder")
        return f"{name} replaced by a folder", "refuse", run / name
    if op == 6:
        name = str(rng.choice(["state", "recordings"]))
        _replace(run / name, "file")
        return f"{name} replaced by a file", "refuse", run / name
    if op == 7:
        data = state.read_bytes()
        state.write_bytes(data[: int(rng.integers(len(data)))])
        return f"state {trial} truncated", "refuse", state
    if op == 8:
        name = str(
            rng.choice(
                [
                    "trial_00003.npz",
                    "trial_1.npz",
                    "trial_000001.npz",
                    "notes.txt",
                    "trial_99999.npz",
                    "trial_-0001.npz",
                ]
            )
        )
        (run / "state" / name).write_bytes(b"stray")
        return f"stray state/{name}", "refuse", run / "state" / name
    other = run / "state" / f"trial_{(trial + 1) % CONFIG.trials:05d}.npz"
    shutil.copyfile(other, state)  # another trial's state under this trial's name
    return f"state {trial} holds another trial's", "refuse", state


def test_fuzz_resumed_run_folders(reference, tmp_path):
    outcomes = Outcomes("folder")
    n = CASES["folder"]
    for i in range(n):
        rng = _rng("folder", i)
        run = tmp_path / f"case{i}"
        shutil.copytree(reference["run"], run)
        what, expected, path = _mutate(run, rng)
        before = _tree(run)
        notes: list[str] = []
        try:
            results = run_experiment(
                CONFIG,
                reference["pool"],
                _generator,
                MiddleIsBlocked,
                run,
                resume=True,
                notes=notes.append,
            )
        except InputError as exc:
            if expected == "refuse":
                outcomes.refused(i, what, exc, [str(path)])
                if _tree(run) != before:
                    outcomes.problem(i, what, "the refused folder changed")
            else:
                outcomes.problem(i, what, f"refused, but the states were whole: {exc}")
        except Exception:  # noqa: BLE001 - any other exception is what the fuzzer looks for
            outcomes.problem(i, what, f"exception escaped:\n{traceback.format_exc()}")
        else:
            if expected == "refuse":
                outcomes.problem(i, what, "resumed, but it must be refused")
            elif results != reference["results"]:
                outcomes.problem(i, what, "rebuilt results differ from the run's")
            elif (run / "results.json").read_bytes() != reference["results_bytes"]:
                outcomes.problem(i, what, "results.json is not the one rebuilt from the states")
            elif _log(run) != reference["log"]:
                outcomes.problem(i, what, "cycles.jsonl is not the states' records, each once")
            elif len(notes) > 1 or any("\n" in note for note in notes):
                outcomes.problem(i, what, f"not one note: {notes}")
            else:
                outcomes.counts["rebuilt"] += 1
        shutil.rmtree(run, ignore_errors=True)
    outcomes.check(n)


# --------------------------------------------------------------------------- 2. run sizes


def _size(rng: np.random.Generator) -> tuple[int, int, str]:
    """Trials and cycles over one bound (named as the field to blame)."""
    op = int(rng.integers(3))
    if op == 0:
        return int(rng.integers(MAX_TRIALS + 1, 10**12)), int(rng.integers(0, 6)), "trials"
    if op == 1:
        return int(rng.integers(1, 10)), int(rng.integers(MAX_CYCLES + 1, 10**9)), "cycles"
    cycles = int(rng.integers(1, MAX_CYCLES + 1))
    trials = MAX_CYCLE_RECORDS // (cycles + 1) + int(rng.integers(1, 1000))
    return min(trials, MAX_TRIALS), cycles, "trials"


def test_fuzz_run_sizes(tmp_path, capsys):
    outcomes = Outcomes("size")
    n = CASES["size"]
    for i in range(n):
        rng = _rng("size", i)
        trials, cycles, field = _size(rng)
        if (
            trials * (cycles + 1) <= MAX_CYCLE_RECORDS
            and trials <= MAX_TRIALS
            and cycles <= MAX_CYCLES
        ):
            field = "none"  # op 2 capped at MAX_TRIALS can fall inside; then the API must accept it
        what = f"trials {trials}, cycles {cycles}"
        out = tmp_path / f"out{i}"
        where = int(rng.integers(4))
        if where == 0:
            try:
                ExperimentConfig(trials=trials, cycles=cycles)
            except SettingError as exc:
                if exc.setting != field:
                    outcomes.problem(i, what, f"blamed {exc.setting}, not {field}")
                else:
                    outcomes.refused(i, what, exc, [field])
            except Exception:  # noqa: BLE001
                outcomes.problem(i, what, f"exception escaped:\n{traceback.format_exc()}")
            else:
                if field != "none":
                    outcomes.problem(i, what, "accepted")
                else:
                    outcomes.counts["rebuilt"] += 1  # within the bounds: accepted, as it must be
            continue
        if field == "none":
            outcomes.counts["rebuilt"] += 1
            continue
        option = "--" + field
        argv = {
            1: [
                "feedback",
                "--task",
                "planar_simple",
                "--trials",
                str(trials),
                "--cycles",
                str(cycles),
            ]
            + (["--resume"] if rng.random() < 0.5 else []),
            2: ["experiment", "simple_methods", "--trials", str(trials), "--cycles", str(cycles)],
            3: ["benchmark", "scenes", "--trials", str(trials), "--cycles", str(cycles)],
        }[where]
        code, err, _, tb = _cli([*argv, "--out", str(out)], capsys)
        lines = err.strip().splitlines()
        if tb is not None:
            outcomes.problem(i, what, f"exception escaped:\n{tb}")
        elif code != 2 or len(lines) != 1 or not lines[0].startswith(f"negfb: error: {option}: "):
            outcomes.problem(i, what, f"{argv[0]}: exit {code}, stderr {err!r}")
        elif out.exists():
            outcomes.problem(i, what, "wrote into --out")
        else:
            outcomes.counts["refused"] += 1
    outcomes.check(n)


# --------------------------------------------------------------------------- 3. scheduler addresses

#: Each part of an address: (well-formed choices, broken ones); a part is well-formed with probability 0.7.
PREFIXES = (
    ["", "tcp://"],
    ["udp://", "inproc://", "tls://", "ws://", "tcp:/", "TCP://", "tcp://tcp://"],
)
HOSTS = (
    ["127.0.0.1", "localhost", "sched.example", "[::1]", "10.0.0.7"],
    ["", "a b", "host_name", "x" * 300, "[zz]", "::1", "é.local", "-lead", "127.0.0.1\n"],
)
PORTS = (
    ["8786", "1", "65535", "443"],
    ["0", "65536", "-1", "", "99999999", "80a", " 1", "1 ", "0x10", "٣"],
)
SUFFIXES = ([""], ["/", "/path", "?x", " ", ":1"])


def test_fuzz_scheduler_addresses(tmp_path, capsys):
    outcomes = Outcomes("scheduler")
    n = CASES["scheduler"]
    for i in range(n):
        rng = _rng("scheduler", i)
        parts = [
            str(rng.choice(good if rng.random() < 0.7 else bad))
            for good, bad in (PREFIXES, HOSTS, PORTS, SUFFIXES)
        ]
        address = f"{parts[0]}{parts[1]}:{parts[2]}{parts[3]}" if rng.random() < 0.9 else parts[1]
        what = f"--scheduler {address!r}"
        try:
            normal = check_scheduler_address(address)
        except InputError as exc:
            outcomes.refused(i, what, exc, ["--scheduler"])
            if (
                rng.random() < 0.5
            ):  # and on the command line: exit 2, one line, before anything is loaded
                out = tmp_path / f"out{i}"
                code, err, _, tb = _cli(
                    [
                        "feedback",
                        "--task",
                        "planar_simple",
                        f"--scheduler={address}",
                        "--out",
                        str(out),
                    ],
                    capsys,
                )
                lines = err.strip().splitlines()
                if tb is not None:
                    outcomes.problem(i, what, f"exception escaped:\n{tb}")
                elif code != 2 or len(lines) != 1 or "--scheduler" not in lines[0] or out.exists():
                    outcomes.problem(i, what, f"exit {code}, stderr {err!r}")
        except Exception:  # noqa: BLE001
            outcomes.problem(i, what, f"exception escaped:\n{traceback.format_exc()}")
        else:
            host, _, port = normal.removeprefix("tcp://").rpartition(":")
            ok = (
                normal == f"tcp://{parts[1]}:{parts[2]}"
                and parts[0] in PREFIXES[0]
                and parts[1] in HOSTS[0]
                and parts[2] in PORTS[0]
                and parts[3] == ""
                and 1 <= int(port) <= 65535
            )
            if not ok:
                outcomes.problem(i, what, f"accepted as {normal!r}")
            else:
                outcomes.counts["rebuilt"] += 1  # a well-formed address, normalised
    outcomes.check(n)
