"""Seeded fuzzing of the environment a run meets and of the names it draws: plots never lost.

Two families of cases, each drawn from ``default_rng([SEED, k, i])`` (family ``k``, case
``i``, printed on failure):

- ``names`` (80, in-process): a scene name and obstacle names built from pieces matplotlib
  or a terminal treat specially (``$``-pairs, ``\\frac{``, ``^^``, ``_``, ``%``, ``&``,
  ``<svg>``, braces, backslashes, accents, CJK, emoji, right-to-left text, combining marks,
  escape sequences), sometimes too long, not printable or with a ``units`` value, in a 2-D
  or a 3-D scene, read by the strict scene reader. An accepted scene's names label the
  success figure as a run's would (title and legend, every text laid out and measured,
  where mathtext used to raise); every :data:`FULL`-th case is drawn to files as a run
  draws it (``plot_trials``: the 3-D table outline is labelled with its name;
  ``plot_success``, PNG and SVG). Each case ends as its plots drawn or one ``InputError``
  line naming the field.
- ``env`` (32, in-process): ``LANG``/``LC_ALL`` (valid, unknown, empty), ``TERM``,
  ``COLUMNS`` (0, negative, huge, text), ``NO_COLOR``, ``TMPDIR`` (missing, under a regular
  file, read-only), ``HOME`` unset and ``MPLBACKEND`` (unknown, empty, a missing
  ``module://``), set with ``monkeypatch`` (``tempfile``'s cached folder cleared), then a
  subcommand's ``--help``, a scene refused for its ``units`` (one line, exit 2), or the
  names case's drawing; one case is a whole tiny ``negfb feedback --out`` run, which
  must write ``success.png`` and ``trial.png``.

Variables read at start-up (``MPLBACKEND`` when matplotlib is first imported,
``PYTHONIOENCODING``, the locale, ``HOME``, ``TMPDIR``) are tried in two whole ``negfb
feedback`` runs in subprocesses, run side by side: exit 0, both plots written, no
traceback, and at most the one line saying an unknown backend was ignored.

Seed :data:`SEED`; 112 in-process cases and 2 subprocess runs per run of this file.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path

import numpy as np
import pytest

from negfb import main
from negfb_control.data import DemoSet, Trajectory
from negfb_control.errors import InputError
from negfb_control.plotting import pyplot
from negfb_control.report import plot_success, plot_trials, success_figure
from negfb_control.scene import UNITS, load_scene

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "models" / "scenes"
SEED = 2626
CASES = {"names": 80, "env": 32}
#: every FULL-th names case is drawn to files as a run draws them; the others lay out the success figure
FULL = 40
CATEGORY = {name: k for k, name in enumerate(CASES)}
TINY = ["--trials", "1", "--cycles", "0", "--cells", "16", "--quiet"]

#: pieces of names that mathtext, TeX, SVG, printf-style formatting or a terminal treat specially
PIECES = [
    "$",
    "$$",
    r"\frac{1}{",
    "$^^$",
    "$_$",
    r"\$",
    r"$\alpha$",
    r"\mathrm{",
    "{",
    "}",
    "%",
    "%s",
    "{0}",
    "&",
    "&amp;",
    "<svg>",
    "</text>",
    "#",
    "~",
    "^",
    "_",
    "\\",
    "'",
    '"',
    "-",
    "--out",
    " ",
    "é",
    "∂",
    "漢字",
    "😀",
    "עברית",
    "a\u0301",
    "x" * 40,
]
#: pieces the scene reader refuses (not printable): now and then one of them
UNPRINTABLE = ["\u202e", "\t", "\x1b[31m", "\u200b", "\x00"]


def _rng(category: str, i: int) -> np.random.Generator:
    return np.random.default_rng([SEED, CATEGORY[category], i])


def _case(category: str, i: int) -> str:
    return f"case {category}[{i}] (seed [{SEED}, {CATEGORY[category]}, {i}])"


def _toml(value: object) -> str:
    """A TOML value; strings as basic strings holding every character as itself (no surrogate escapes)."""
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    assert isinstance(value, dict), value
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"


def _name(rng: np.random.Generator) -> str:
    """1 to 5 pieces, now and then repeated past the 256-character limit."""
    name = "".join(PIECES[k] for k in rng.integers(len(PIECES), size=int(rng.integers(1, 6))))
    if rng.random() < 0.05:
        cut = int(rng.integers(len(name) + 1))
        name = name[:cut] + str(rng.choice(UNPRINTABLE)) + name[cut:]
    if rng.random() < 0.08:
        name = (name * (257 // max(len(name), 1) + 1))[: 257 + int(rng.integers(3))]
    return name


def _scene_text(rng: np.random.Generator) -> tuple[str, int, list[str]]:
    """A scene with hostile names (and now and then a ``units``): its TOML, dim, and its user strings."""
    import tomllib

    dim = 3 if rng.random() < 0.25 else 2
    raw = tomllib.loads(
        (SCENES / ("franka_pick_place.toml" if dim == 3 else "planar_simple.toml")).read_text()
    )
    raw.pop("franka", None)
    raw.pop("demos", None)
    raw["name"] = _name(rng)
    for o in raw["obstacles"]:
        if rng.random() < 0.7:
            o["name"] = _name(rng)
    if rng.random() < 0.3:
        raw["units"] = str(rng.choice(UNITS)) if rng.random() < 0.8 else _name(rng)
    return (
        "".join(f"{k} = {_toml(v)}\n" for k, v in raw.items()),
        dim,
        [raw["name"], *(o.get("name", "") for o in raw["obstacles"])],
    )


def _trial(scene) -> tuple[DemoSet, object, list]:  # noqa: ANN001
    """Two demonstrations around the middle of the scene and three cycles' paths (no mask)."""
    from types import SimpleNamespace

    t = np.linspace(0.0, 1.0, 40)
    line = scene.start + t[:, None] * (scene.goal - scene.start)
    up = np.zeros(scene.dim)
    up[-1] = 0.2 * float(np.linalg.norm(scene.goal - scene.start))
    bump = np.sin(np.pi * t)[:, None] * up
    demos = DemoSet((Trajectory(t, line + bump), Trajectory(t, line - bump)))
    paths = [
        (Trajectory(t, line), "collision"),
        (None, "generator_failed"),
        (demos.demos[0], "success"),
    ]
    return demos, SimpleNamespace(mask=None, grid=None), paths


_RATE = {"success_rate": [0.0, 0.5], "success_interval": [[0.0, 0.6], [0.2, 0.8]], "n_trials": 3}


def _rows(scene) -> list:  # noqa: ANN001
    """Success-table rows labelled with the scene's and an obstacle's name (a panel each)."""
    return [(scene.name, _RATE), (f"{scene.obstacles[0].name}, v", _RATE)]


def _draw(scene, folder: Path) -> list[str]:  # noqa: ANN001
    """Draw ``scene`` as a run does, to files; returns the problems (plots missing)."""
    demos, policy, paths = _trial(scene)
    plot_trials(
        scene,
        [(f"trial 0: {scene.name}", demos, policy, paths)],
        folder / "trial.png",
        f"{scene.name}: the first trial",
    )
    plot_success(_rows(scene), folder / "success.png", f"{scene.name}; seed 0")
    return [
        f"{f} not written"
        for f in ("trial.png", "success.png", "success.svg")
        if not (folder / f).is_file() or (folder / f).stat().st_size < 100
    ]


def _names_case(i: int, folder: Path, full: bool) -> str | None:
    """One names case: None if it ended as plots drawn or one error line naming a field."""
    rng = _rng("names", i)
    text, _, _ = _scene_text(rng)
    path = folder / "scene.toml"
    path.write_text(text, encoding="utf-8")
    try:
        scene = load_scene(path)
    except InputError as exc:
        message = str(exc)
        if "\n" in message or exc.field is None:
            return f"refused without naming a field on one line: {message!r}"
        return None
    if full:
        return "; ".join(_draw(scene, folder)) or None
    fig = success_figure(_rows(scene), f"{scene.name}; seed 0")  # laid out: every text measured
    pyplot().close(fig)
    (folder / "drawn").touch()
    return None


def test_fuzz_hostile_names_in_plots(tmp_path):
    problems, drawn = [], 0
    for i in range(CASES["names"]):
        folder = tmp_path / f"n{i}"
        folder.mkdir()
        try:
            problem = _names_case(i, folder, full=i % FULL == 0)
        except Exception:  # noqa: BLE001 - any exception escaping is what the fuzzer looks for
            problem = f"exception escaped:\n{traceback.format_exc()}"
        drawn += (folder / "trial.png").is_file() or (folder / "drawn").is_file()
        if problem:
            problems.append(f"{_case('names', i)}: {problem}")
    assert not problems, "\n".join(problems)
    assert drawn >= CASES["names"] // 2  # most names are accepted and drawn, not refused


_LOCALES = [
    "C",
    "POSIX",
    "C.UTF-8",
    "en_US.UTF-8",
    "xx_YY.bogus",
    "",
    "de_DE.ISO-8859-1",
    "tr_TR.UTF-8",
]
_COLUMNS = ["0", "-3", "1", "7", "100000", "abc", ""]
_TERMS = ["dumb", "xterm-256color", "", "unknown-terminal\x7f"]
_BACKENDS = ["bogus", "", "module://no_such_backend", "agg", "TkAgg"]
_COMMANDS = [
    "feedback",
    "experiment",
    "demo",
    "demos",
    "inspect",
    "replay",
    "benchmark",
    "plan",
    "export",
]


def _environment(rng: np.random.Generator, monkeypatch, tmp_path: Path) -> list[str]:
    """Set 2 to 6 variables; returns what was set, for the failure message."""
    done = []
    for var in rng.choice(
        ["LANG", "LC_ALL", "TERM", "COLUMNS", "NO_COLOR", "TMPDIR", "HOME", "MPLBACKEND"],
        size=int(rng.integers(2, 7)),
        replace=False,
    ):
        var = str(var)
        if var in ("LANG", "LC_ALL"):
            value = str(rng.choice(_LOCALES))
        elif var == "TERM":
            value = str(rng.choice(_TERMS))
        elif var == "COLUMNS":
            value = str(rng.choice(_COLUMNS))
        elif var == "NO_COLOR":
            value = str(rng.choice(["1", "", "0"]))
        elif var == "MPLBACKEND":
            value = str(rng.choice(_BACKENDS))
        elif var == "HOME":
            monkeypatch.delenv("HOME", raising=False)
            done.append("HOME unset")
            continue
        else:  # TMPDIR
            kind = int(rng.integers(3))
            if kind == 0:
                value = str(tmp_path / "no-such-folder")
            elif kind == 1:
                (tmp_path / "a-file").write_text("x")
                value = str(tmp_path / "a-file" / "tmp")
            else:
                (tmp_path / "read-only").mkdir(exist_ok=True)
                (tmp_path / "read-only").chmod(0o555)
                value = str(tmp_path / "read-only")
        monkeypatch.setenv(var, value)
        done.append(f"{var}={value!r}")
    monkeypatch.setattr(tempfile, "tempdir", None)  # read TMPDIR again
    return done


def _one_line_or_help(argv: list[str], capsys, want_help: bool) -> str | None:
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    if want_help:
        return (
            None
            if code == 0 and "usage:" in out and not err
            else f"--help: exit {code}, stderr {err!r}"
        )
    lines = err.strip().splitlines()
    if code != 2 or len(lines) != 1 or "units" not in lines[0]:
        return f"exit {code}, stderr {err!r} (wanted one line naming units)"
    return None


def test_fuzz_environment_in_process(tmp_path, monkeypatch, capsys):
    bad_units = tmp_path / "bad-units.toml"
    bad_units.write_text(
        (SCENES / "planar_simple.toml").read_text().replace("dim = 2", 'dim = 2\nunits = "metres"')
    )
    problems, runs = [], {5}  # the case that is a whole run
    for i in range(CASES["env"]):
        rng = _rng("env", i)
        folder = tmp_path / f"e{i}"
        folder.mkdir()
        with monkeypatch.context() as m:
            env = _environment(rng, m, folder)
            try:
                if i in runs:
                    out = folder / "run"
                    code = main(["feedback", "--task", "planar_simple", *TINY, "--out", str(out)])
                    missing = [f for f in ("success.png", "trial.png") if not (out / f).is_file()]
                    problem = f"exit {code}, missing {missing}" if code != 0 or missing else None
                    capsys.readouterr()
                else:
                    action = int(rng.integers(3))
                    if action == 0:
                        problem = _one_line_or_help(
                            [str(rng.choice(_COMMANDS)), "--help"], capsys, True
                        )
                    elif action == 1:
                        problem = _one_line_or_help(
                            ["feedback", "--scene", str(bad_units), *TINY], capsys, False
                        )
                    else:
                        problem = _names_case(1000 + i, folder, full=False)
            except Exception:  # noqa: BLE001
                problem = f"exception escaped:\n{traceback.format_exc()}"
        if problem:
            problems.append(f"{_case('env', i)} with {', '.join(env)}: {problem}")
    assert not problems, "\n".join(problems)


# --------------------------------------------------------------------------- at start-up

#: ASCII, so that an ASCII standard output can print it; mathtext raises on it
_STARTUP_NAME = r"x $\frac{1}{$ y $^^$ 100% & <svg>"


def _startup_env(tmp_path: Path, k: int) -> dict[str, str]:
    env = {key: v for key, v in os.environ.items() if key not in ("HOME", "MPLBACKEND", "TMPDIR")}
    if k == 0:
        env.update(MPLBACKEND="bogus", LC_ALL="C", LANG="C", TMPDIR=str(tmp_path / "missing"))
    else:
        (tmp_path / "a-file").write_text("x")
        env.update(
            PYTHONIOENCODING="ascii",
            LANG="xx_YY.bogus",
            TERM="dumb",
            COLUMNS="0",
            NO_COLOR="1",
            MPLBACKEND="module://no_such_backend",
            TMPDIR=str(tmp_path / "a-file" / "tmp"),
            HOME="",
        )
        env.pop("HOME")
    return env


def test_variables_read_at_start_up_do_not_lose_the_plots(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(
        (SCENES / "planar_simple.toml").read_text().replace('"planar_simple"', f"'{_STARTUP_NAME}'")
    )
    negfb = [sys.executable, "-c", "import sys; from negfb import main; sys.exit(main())"]
    runs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        runs.append(
            (
                k,
                out,
                subprocess.Popen(
                    [*negfb, "feedback", "--scene", str(scene), *TINY, "--out", str(out)],
                    cwd=ROOT,
                    env=_startup_env(tmp_path, k),
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                    encoding="utf-8",
                    errors="replace",
                ),
            )
        )
    problems = []
    for k, out, proc in runs:
        stdout, stderr = proc.communicate(timeout=600)
        lines = stderr.strip().splitlines()
        allowed = [
            line for line in lines if "MPLBACKEND" in line and line.startswith("negfb: note: ")
        ]
        missing = [f for f in ("success.png", "trial.png") if not (out / f).is_file()]
        if (
            proc.returncode != 0
            or missing
            or "Traceback" in stderr
            or len(lines) > (1 if k == 0 else 0)
            or len(allowed) != len(lines)
            or _STARTUP_NAME not in stdout
        ):
            problems.append(
                f"start-up case {k}: exit {proc.returncode}, missing {missing}, stderr {stderr!r}"
            )
    assert not problems, "\n".join(problems)


@pytest.mark.slow
def test_an_ascii_standard_output_prints_a_non_ascii_name_and_keeps_the_plots(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(
        (SCENES / "planar_simple.toml").read_text().replace('"planar_simple"', '"café ∂ 漢字"'),
        encoding="utf-8",
    )
    out = tmp_path / "run"
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from negfb import main; sys.exit(main())",
            "feedback",
            "--scene",
            str(scene),
            *TINY,
            "--out",
            str(out),
        ],
        cwd=ROOT,
        env={**os.environ, "PYTHONIOENCODING": "ascii"},
        capture_output=True,
        timeout=600,
    )
    assert done.returncode == 0 and b"Traceback" not in done.stderr, done.stderr.decode(
        errors="replace"
    )
    assert (out / "success.png").is_file() and (out / "trial.png").is_file()
