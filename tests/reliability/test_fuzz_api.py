"""Seeded fuzzing of the Python API's inputs, and of scene content through the command line.

Two families, each case drawn from ``default_rng([SEED, k, i])`` (family ``k``, case
``i``, printed on failure so that it replays alone):

- ``api`` (:data:`API_CASES`): one bad thing per call, everything else valid, to ``fit``,
  ``score``, ``sample``, ``add_failure``, ``log_density``, ``grad_log_density`` of the four
  estimators (``negfb_control.estimator``) and to ``planners.optimise_density``: arrays
  mutated (NaN, infinity, magnitudes over ``MAX_ABS_POSITION``, complex, strings, bools,
  dates, objects, ragged rows, a column too many or too few, one row, none, transposed,
  flattened), demonstrations that are not sequences, time stamps mutated, parameters of
  another type (``"8"``, ``8.0``, ``True``, ``None``, ``1j``) or out of range (zero,
  negative, NaN, over the grid budget), bad seeds, manual ranges, knots, tolerances, initial
  guesses, and densities that cannot be optimised (the mixture of experts, wrong shapes,
  NaN, no methods). Each must end in a ``ValueError`` or ``TypeError`` whose message is one
  line naming the argument; never another exception, a result (NaN or not), a traceback
  printed (CasADi prints those of its callbacks), or a refused call that changed the
  estimator.
- ``scene`` (:data:`SCENE_CASES`): the bundled scenes with their ``[demos]`` table, Franka
  obstacles, start or goal, or ``[policy]`` table mutated into content the generators
  cannot use (stages out of order or beyond the goal, ``hold`` 0 or huge, start = goal,
  a robot too wide for the gaps, a box on a route; equal, empty or blank obstacle names, a
  start or goal out of the arm's reach; ranges). Through ``negfb feedback --out`` in
  process: exit 2, one line naming the scene file, and ``--out`` never created.

Seed :data:`SEED` (4141); 360 + 40 cases per run. The collision cases (200 draws of the
planar generator each) are kept to a few, so the file runs in about 10 s.
"""

from __future__ import annotations

import copy
import math
import tomllib
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from negfb_control import MoE, NegativeWeighting, NoFeedback, PoE
from negfb_control.data import MAX_ABS_POSITION
from planners import optimise_density
from tests.reliability.test_fuzz import TINY, Tally, _dump_toml

SEED = 4141
API_CASES = 360
SCENE_CASES = 40
FAMILY = {"api": 0, "scene": 1}
SCENES = Path(__file__).resolve().parents[2] / "models" / "scenes"
SMALL = {"n_components": 2, "n_cells": 16, "n_steps": 30, "random_state": 0}
T = np.linspace(0.0, 1.0, 30)
CLASSES = (PoE, MoE, NegativeWeighting, NoFeedback)


def _rng(family: str, i: int) -> np.random.Generator:
    return np.random.default_rng([SEED, FAMILY[family], i])


def _where(family: str, i: int) -> str:
    return f"case {family}[{i}] (seed [{SEED}, {FAMILY[family]}, {i}])"


def _demos(n: int = 4, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [
        np.column_stack(
            [10 * T, (1 if k % 2 else -1) * 2 * np.sin(np.pi * T) + rng.normal(0, 0.05, len(T))]
        )
        for k in range(n)
    ]


@pytest.fixture(scope="module")
def fitted() -> dict[str, Any]:
    """One fitted estimator of each class (small grids), on the same demonstrations."""
    return {cls.__name__: cls(**SMALL).fit(_demos()) for cls in CLASSES}


# --------------------------------------------------------------------------- 1. API inputs


def _mutated_point(rng: np.random.Generator) -> tuple[str, Any]:
    """One mutation of the valid point [0, 0] (shape (2,)) into something no API call may accept."""
    op, value = _mutated_array(np.zeros((1, 2)), rng, allow_dims=False, point=True)
    if op in ("nan", "inf", "huge", "complex", "string", "object", "bool", "datetime"):
        value = np.asarray(value).ravel()  # the point itself, its content bad
    return op, value


def _mutated_array(
    a: np.ndarray, rng: np.random.Generator, allow_dims: bool = True, point: bool = False
) -> tuple[str, Any]:
    """One mutation of a valid (n, d) array into something no API call may accept.

    ``point``: ``a`` is one point as a row (1, d), whose flattening would be valid.
    """
    ops = [
        "nan",
        "inf",
        "huge",
        "complex",
        "string",
        "object",
        "bool",
        "datetime",
        "ragged",
        "columns",
        "one row",
        "empty",
        "transposed",
        "scalar",
    ]
    if not point:
        ops.append("flattened")
    if allow_dims:
        ops.append("dims")
    op = ops[int(rng.integers(len(ops)))]
    b = np.array(a, dtype=float)
    at = (int(rng.integers(b.shape[0])), int(rng.integers(b.shape[1])))
    if op == "nan":
        b[at] = np.nan
    elif op == "inf":
        b[at] = rng.choice([np.inf, -np.inf])
    elif op == "huge":
        b[at] = rng.choice([-1.0, 1.0]) * MAX_ABS_POSITION * 10 ** rng.uniform(0.01, 158)
    elif op == "complex":
        return op, b + 1j * rng.normal(size=b.shape)
    elif op == "string":
        return op, b.astype(str)
    elif op == "object":
        c = b.astype(object)
        c[at] = None
        return op, c
    elif op == "bool":
        return op, b > b.mean()
    elif op == "datetime":
        return op, np.zeros(b.shape, "datetime64[s]")
    elif op == "ragged":
        rows = b.tolist()
        rows[at[0]] = rows[at[0]][:-1]
        return op, rows
    elif op == "columns":  # more dimensions than the grid has
        return op, np.hstack([b, rng.normal(size=(len(b), int(rng.integers(2, 5))))])
    elif op == "one row":
        return op, b[:1]
    elif op == "empty":
        return op, b[:0]
    elif op == "transposed":
        return op, b.T
    elif op == "flattened":
        return op, b.ravel()
    elif op == "scalar":
        return op, float(b[at])
    elif op == "dims":  # another (valid) dimension than the rest or than the fit
        return op, b[:, :1] if rng.random() < 0.5 else np.hstack([b, b[:, :1]])
    return op, b


#: bad values of each parameter: (value, why); types first, then ranges
_BAD_PARAMS: dict[str, list[Any]] = {
    "n_components": ["8", 8.0, True, None, 0, -1, [8], np.nan],
    "n_steps": ["30", 30.5, False, 2, -5, 10**9],
    "n_cells": ["16", 16.0, 3, 0, 100_000],
    "mask_cells": ["30", 1, -2, 10**6, 30.0],
    "avoid_components": [0, "3", 2.5],
    "max_iter": [0, -1, "200", 200.0, None],
    "threshold": [150, -1, np.nan, np.inf, "10", True, None, 1j],
    "margin": [-1.0, np.nan, "0.25", -np.inf],
    "beta": [0.0, 1.5, -1, "1", None],
    "avoid_reach": [0.0, -1.0, np.inf],
    "avoid_floor": [-1.0, "x"],
    "moe_weight": [0.0, 1.0, 2.0, np.nan],
    "nw_weight": [0.0, -1.0, "1"],
    "nw_cap": [0.0, 1.0, 1.5],
    "reg_covar": [-1.0, np.nan, "1e-4", -1e-9],
    "floor": [0.0, -1.0, np.nan, np.inf, "1e-6", True, None],
    "readout": ["bogus", 3, None],
    "selection": ["bogus", 3],
    "random_state": [-1, "0", 1.5, [0], True],
}


def _api_case(
    fitted: dict[str, Any], rng: np.random.Generator
) -> tuple[str, Callable[[], Any], tuple[str, ...], Any]:
    """(what, the call, names one of which the message must hold, the estimator the call may touch)."""
    demos = _demos()
    target = ["fit", "params", "score", "sample", "add_failure", "log_density", "optimise"][
        int(rng.integers(7))
    ]
    name = CLASSES[int(rng.integers(len(CLASSES)))].__name__
    est = fitted[name]
    if target == "fit":
        cls = type(est)
        form = int(rng.integers(3))
        if form == 0:  # one demonstration mutated
            k = int(rng.integers(len(demos)))
            op, demos[k] = _mutated_array(demos[k], rng)
            return (
                f"{name}.fit demo {k} {op}",
                lambda: cls(**SMALL).fit(demos),
                ("demonstration", "demos"),
                None,
            )
        if form == 1:  # (t_seconds, x) pairs, one time stamp array mutated
            k = int(rng.integers(len(demos)))
            pairs = [(4.0 * T, x) for x in demos]
            t = pairs[k][0].copy()
            op = ["nan", "decreasing", "repeated", "complex", "short", "string"][
                int(rng.integers(6))
            ]
            j = int(rng.integers(1, len(t) - 1))
            if op == "nan":
                t[j] = np.nan
            elif op == "decreasing":
                t[j] = t[j - 1] - 1.0
            elif op == "repeated":
                t[j] = t[j - 1]
            pairs[k] = (
                t + 0j
                if op == "complex"
                else t[:-3]
                if op == "short"
                else t.astype(str)
                if op == "string"
                else t,
                pairs[k][1],
            )
            return (
                f"{name}.fit pair {k} times {op}",
                lambda: cls(**SMALL).fit(pairs),
                ("t", "time", "demonstration"),
                None,
            )
        junk = [None, 3, "abc", {}, [], set(), np.zeros(7), np.zeros((2, 3, 4, 5)), b"xy", 2.5][
            int(rng.integers(10))
        ]
        return (
            f"{name}.fit demos={junk!r:.30}",
            lambda: cls(**SMALL).fit(junk),
            ("demos", "demonstration"),
            None,
        )
    if target == "params":
        cls = type(est)
        keys = [k for k in cls().get_params() if k in _BAD_PARAMS]
        key = keys[int(rng.integers(len(keys)))]
        value = _BAD_PARAMS[key][int(rng.integers(len(_BAD_PARAMS[key])))]
        names = (key, "n_cells", "phases") if key == "n_steps" else (key,)
        return (
            f"{name}({key}={value!r})",
            lambda: cls(**{**SMALL, key: value}).fit(demos),
            names,
            None,
        )
    if target == "score":
        k = int(rng.integers(len(demos)))
        op, demos[k] = _mutated_array(demos[k], rng)
        return (
            f"{name}.score demo {k} {op}",
            lambda: est.score(demos),
            ("demonstration", "demos", "dimensions"),
            est,
        )
    if target == "sample":
        arg = ["n_samples", "random_state", "start", "goal"][int(rng.integers(4))]
        if arg == "n_samples":
            value = [0, -1, -(10**6), 2.5, "3", None, True, np.nan, [2]][int(rng.integers(9))]
            return f"{name}.sample({value!r})", lambda: est.sample(value), ("n_samples",), est
        if arg == "random_state":
            value = [-1, "0", 1.5, [0], True][int(rng.integers(5))]
            return (
                f"{name}.sample(random_state={value!r})",
                lambda: est.sample(1, random_state=value),
                (arg,),
                est,
            )
        op, value = _mutated_point(rng)
        return f"{name}.sample({arg}={op})", lambda: est.sample(1, **{arg: value}), (arg,), est
    if target == "add_failure":
        if rng.random() < 0.75:
            op, path = _mutated_array(demos[0], rng)
            return f"{name}.add_failure {op}", lambda: est.add_failure(path), ("path",), est
        rng_value = [(10, 5), (0, 10**6), (-1, 3), ("a", 3), (1.5, 3), 7, (3,), "0:5", (5, 5)][
            int(rng.integers(9))
        ]
        return (
            f"{name}.add_failure manual_range={rng_value!r}",
            lambda: est.add_failure(demos[0], manual_range=rng_value),
            ("manual_range",),
            est,
        )
    if target == "log_density":
        method = getattr(est, ["log_density", "grad_log_density"][int(rng.integers(2))])
        x, t = demos[0], T.copy()
        if rng.random() < 0.5:
            op, x = _mutated_array(x, rng)
            return f"{name}.{method.__name__} x {op}", lambda: method(t, x), ("x", "t"), est
        op = ["nan", "inf", "above 1", "below 0", "complex", "string", "short", "bool"][
            int(rng.integers(8))
        ]
        j = int(rng.integers(len(t)))
        if op == "nan":
            t[j] = np.nan
        elif op == "inf":
            t[j] = np.inf
        elif op == "above 1":
            t[j] = 1.0 + rng.uniform(1e-9, 1e6)
        elif op == "below 0":
            t[j] = -rng.uniform(1e-9, 1e6)
        value = (
            t + 0j
            if op == "complex"
            else t.astype(str)
            if op == "string"
            else t[:-2]
            if op == "short"
            else t > 0.5
            if op == "bool"
            else t
        )
        return f"{name}.{method.__name__} t {op}", lambda: method(value, x), ("t",), est
    # optimise_density: a bad density, or a good one with one bad argument
    density: Any = fitted[["PoE", "NegativeWeighting", "NoFeedback"][int(rng.integers(3))]]
    kwargs: dict[str, Any] = {
        "start": [0.0, 0.0],
        "goal": [10.0, 0.0],
        "n_knots": 12,
        "max_iter": 5,
    }
    arg = [
        "density",
        "start",
        "goal",
        "n_knots",
        "max_iter",
        "tol",
        "smoothness",
        "scale",
        "x_init",
        "random_state",
    ][int(rng.integers(10))]
    if arg == "density":
        kind = ["moe", "shape", "nan", "none", "strings", "grad shape", "not implemented"][
            int(rng.integers(7))
        ]
        density = fitted["MoE"] if kind == "moe" else _BadDensity(kind)
        return (
            f"optimise_density(density={kind})",
            lambda: optimise_density(density, **kwargs),
            ("density",),
            None,
        )
    if arg in ("start", "goal"):
        op, value = _mutated_point(rng)
        kwargs[arg] = value
        return (
            f"optimise_density({arg}={op})",
            lambda: optimise_density(density, **kwargs),
            (arg, "start"),
            None,
        )
    if arg == "x_init":
        op, value = _mutated_array(np.zeros((12, 2)), rng, allow_dims=True)
        kwargs["x_init"] = value
        return (
            f"optimise_density(x_init={op})",
            lambda: optimise_density(density, **kwargs),
            ("x_init",),
            None,
        )
    bad = {
        "n_knots": [2, 0, -4, 12.0, "12", True, None, 10**7],
        "max_iter": [0, -5, 1.5, "3", None],
        "tol": [0.0, -1.0, np.nan, np.inf, "1e-6"],
        "smoothness": [-1.0, np.nan, np.inf, "x", 1j],
        "scale": [0.0, -1.0, np.nan, np.inf, "1"],
        "random_state": [-1, 1.5, "7", [1]],
    }[arg]
    kwargs[arg] = bad[int(rng.integers(len(bad)))]
    return (
        f"optimise_density({arg}={kwargs[arg]!r})",
        lambda: optimise_density(density, **kwargs),
        (arg,),
        None,
    )


class _BadDensity:
    """A density that cannot be optimised, in one of several ways (``kind``)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        if kind == "none":
            self.log_density = None  # type: ignore[assignment]

    def log_density(self, t, x):  # noqa: D102
        if self.kind == "shape":
            return np.zeros((len(t), 2))
        if self.kind == "nan":
            return np.full(len(t), np.nan)
        if self.kind == "strings":
            return ["a"] * len(t)
        return -0.5 * np.sum(x**2, axis=1)

    def grad_log_density(self, t, x):  # noqa: D102
        if self.kind == "grad shape":
            return np.zeros(len(t))
        if self.kind == "not implemented":
            raise NotImplementedError("no gradient here")
        return -x


def _state(est: Any) -> tuple[Any, ...] | None:
    if est is None:
        return None
    return est.n_failures_, est.policy_.version, est.policy_.density_grid().sum()


def test_fuzz_api_inputs(fitted, capfd):
    problems: list[str] = []
    kinds: dict[str, int] = {}
    for i in range(API_CASES):
        what, call, names, est = _api_case(fitted, _rng("api", i))
        where = f"{_where('api', i)} {what}"
        before = _state(est)
        capfd.readouterr()
        try:
            result = call()
        except (ValueError, TypeError) as exc:
            message = str(exc)
            kinds[type(exc).__name__] = kinds.get(type(exc).__name__, 0) + 1
            if not message or "\n" in message or "\r" in message:
                problems.append(f"{where}: not a one-line message: {message!r}")
            elif not any(name in message for name in names):
                problems.append(f"{where}: the message names none of {names}: {message!r}")
        except Exception:  # noqa: BLE001 -- any other exception is what this looks for
            problems.append(f"{where}: not a ValueError or TypeError:\n{traceback.format_exc()}")
        else:
            values = getattr(result, "x", result)
            nan = (
                isinstance(values, np.ndarray)
                and values.dtype.kind == "f"
                and not np.all(np.isfinite(values))
            )
            problems.append(
                f"{where}: accepted{' with a NaN result' if nan else ''}: {type(result).__name__}"
            )
        out, err = capfd.readouterr()
        if "Traceback" in out + err or "Error" in err:
            problems.append(f"{where}: printed {err[-300:]!r}")
        if _state(est) != before:
            problems.append(f"{where}: a refused call changed the estimator")
    print(f"fuzz api: seed {SEED}, {API_CASES} cases, refused {kinds}")
    assert not problems, f"{len(problems)} of {API_CASES} cases failed:\n" + "\n".join(
        problems[:20]
    )


# --------------------------------------------------------------------------- 2. scene content


class _SceneTally(Tally):
    """The command-line checks of ``tests.reliability.test_fuzz``, with this file's seed in the messages."""

    def problem(self, i: int, what: str, why: str) -> None:  # noqa: D102
        self.problems.append(f"{_where('scene', i)} {what}: {why}")

    def check(self, n: int) -> None:  # noqa: D102
        print(
            f"fuzz scene content: seed {SEED}, {n} cases, {self.refused} refused, {len(self.valid)} valid"
        )
        assert not self.problems, f"{len(self.problems)} of {n} cases failed:\n" + "\n".join(
            self.problems[:20]
        )
        assert self.refused == n and not self.valid, self.valid


def _far_point(rng: np.random.Generator) -> list[float]:
    """A point at least 1.3 m from the Panda's shoulder (its reach is about 0.86 m), above the table."""
    direction = rng.normal(size=3)
    direction[2] = abs(direction[2])
    direction /= np.linalg.norm(direction)
    point = np.array([0.0, 0.0, 0.333]) + rng.uniform(1.3, 3.0) * direction
    point[2] = max(point[2], 0.2)
    return [float(v) for v in point]


#: cases whose refusal costs the planar generator's 200 draws: a few only
_COLLISION_CASES = (0, 17, 33)


def _scene_case(i: int, rng: np.random.Generator) -> tuple[str, dict[str, Any], tuple[str, ...]]:
    """(what, the mutated scene, fields one of which the error must name)."""
    if i in _COLLISION_CASES:
        raw = tomllib.loads((SCENES / "planar_simple.toml").read_text())
        if rng.random() < 0.5:
            raw["robot_radius"] = float(
                rng.uniform(2.05, 3.3)
            )  # wider than the gaps, narrower than the start's clearance
            return f"robot_radius {raw['robot_radius']:.3g}", raw, ("demos.stages",)
        gap = float(raw["demos"]["stages"][0]["gaps"][int(rng.integers(2))])
        raw["obstacles"].append(
            {"name": "lid", "shape": "box", "center": [5.0, gap], "size": [1.0, 1.0]}
        )
        return f"a box on the gap at y = {gap}", raw, ("demos.stages",)
    family = ["planar", "planar", "slalom", "franka", "franka", "policy"][int(rng.integers(6))]
    if family in ("planar", "slalom"):
        raw = tomllib.loads(
            (SCENES / f"planar_{'simple' if family == 'planar' else 'slalom'}.toml").read_text()
        )
        stages = raw["demos"]["stages"]
        k = int(rng.integers(len(stages)))
        x0, x1 = raw["start"][0], raw["goal"][0]
        op = [
            "start = goal",
            "goal behind",
            "stage beyond",
            "stage before",
            "hold 0",
            "hold huge",
            "out of order",
        ][int(rng.integers(7))]
        if op == "out of order" and len(stages) < 2:
            op = "hold huge"
        if op == "start = goal":
            raw["goal"][0] = x0
        elif op == "goal behind":
            raw["goal"][0] = x0 - float(rng.uniform(0.5, 50.0))
        elif op == "stage beyond":  # its crossing reaches the goal's x or beyond
            stages[k]["x"] = x1 - stages[k].get("hold", 0.5) + float(rng.uniform(0.0, 1e6))
        elif op == "stage before":  # its crossing starts at the start's x or before
            stages[k]["x"] = x0 + stages[k].get("hold", 0.5) - float(rng.uniform(0.0, 1e6))
        elif op == "hold 0":
            stages[k]["hold"] = 0.0
        elif op == "hold huge":
            stages[k]["hold"] = float(10 ** rng.uniform(1.5, 12))
        else:
            k = max(k, 1)
            stages[k]["x"] = stages[k - 1]["x"] - float(rng.uniform(0.0, 2.0))
        return f"{family} {op} (stage {k})", raw, ("goal", "demos.stages")
    if family == "franka":
        raw = tomllib.loads((SCENES / "franka_pick_place.toml").read_text())
        op = ["equal names", "empty name", "blank name", "goal out of reach", "start out of reach"][
            int(rng.integers(5))
        ]
        if op == "equal names":
            raw["obstacles"][1]["name"] = raw["obstacles"][0]["name"]
            return op, raw, ("obstacles[1].name",)
        if op in ("empty name", "blank name"):
            k = int(rng.integers(2))
            raw["obstacles"][k]["name"] = (
                "" if op == "empty name" else " " * int(rng.integers(1, 4))
            )
            return f"{op} of obstacle {k}", raw, (f"obstacles[{k}].name",)
        key = "goal" if op.startswith("goal") else "start"
        raw[key] = _far_point(rng)
        return f"{op} {raw[key]}", raw, (key,)
    raw = tomllib.loads((SCENES / "planar_simple.toml").read_text())
    key, value = [
        ("reg_covar", -float(10 ** rng.uniform(-9, 3))),
        ("max_iter", 0),
        ("max_iter", -3),
        ("n_components", 0),
        ("beta", 1.5),
        ("moe_weight", 1.0),
        ("nw_cap", 0.0),
        ("avoid_reach", 0.0),
    ][int(rng.integers(8))]
    raw["policy"] = {key: value}
    return f"[policy] {key} = {value}", raw, (f"policy.{key}",)


def test_fuzz_scene_content(tmp_path, capsys):
    tally = _SceneTally("scene")
    for i in range(SCENE_CASES):
        what, raw, fields = _scene_case(i, _rng("scene", i))
        scene = tmp_path / f"scene{i}.toml"
        scene.write_text(_dump_toml(copy.deepcopy(raw)))
        out = tmp_path / f"run{i}"
        line = tally.cli(
            i,
            what,
            ["feedback", "--scene", str(scene), *TINY, "--out", str(out)],
            capsys,
            [str(scene)],
            out,
        )
        if line is not None and not any(f"'{field}" in line for field in fields):
            tally.problem(i, what, f"the error names none of the fields {fields}: {line!r}")
    tally.check(SCENE_CASES)


def test_the_far_points_are_out_of_reach():
    """The scene family's premise: every drawn point is beyond the Panda's reach from its shoulder."""
    for i in range(50):
        point = np.array(_far_point(np.random.default_rng([SEED, 9, i])))
        assert math.dist(point, (0.0, 0.0, 0.333)) > 1.1
