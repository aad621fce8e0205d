"""``negfb benchmark scenes`` and the Wilson interval: the interval against published values
and its defining equation, the pooled summary against the runs' own records, each scene's
run against the same run through ``negfb feedback``, resume, ``--write``, bad input."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest
from scipy.optimize import brentq

from negfb import main
from negfb.benchmark_cmd import summarise_kind
from negfb_control.data import load_demos
from negfb_control.policies import PolicyConfig
from negfb_control.scene import load_scene
from negfb_control.stats import wilson_interval

# Newcombe (1998), Statistics in Medicine 17:857, Table I, method 3 (Wilson score, no correction)
NEWCOMBE = [
    ((81, 263), (0.2553, 0.3662)),
    ((15, 148), (0.0624, 0.1605)),
    ((0, 20), (0.0, 0.1611)),
    ((1, 29), (0.0061, 0.1718)),
]


@pytest.mark.parametrize(("counts", "expected"), NEWCOMBE)
def test_wilson_interval_matches_published_values(counts, expected):
    low, high = wilson_interval(*counts)
    assert low == pytest.approx(expected[0], abs=5e-5)
    assert high == pytest.approx(expected[1], abs=5e-5)


@pytest.mark.parametrize(
    ("s", "n", "z"), [(0, 4, 1.96), (3, 10, 1.96), (7, 7, 1.96), (12, 50, 2.576), (1, 1, 1.0)]
)
def test_wilson_bounds_solve_the_score_equation(s, n, z):
    """The bounds are the rates p where |s/n - p| = z sqrt(p (1 - p) / n), found by root-finding."""
    phat = s / n
    score = lambda p: (phat - p) ** 2 - z * z * p * (1 - p) / n  # noqa: E731
    low, high = wilson_interval(s, n, z)
    # p = s/n is a root too when s is 0 or n: bracket the other one, just beside it
    expect_low = 0.0 if s == 0 else brentq(score, 1e-15, phat - 1e-9, xtol=1e-15)
    expect_high = 1.0 if s == n else brentq(score, phat + 1e-9, 1 - 1e-15, xtol=1e-15)
    assert low == pytest.approx(expect_low, abs=1e-12)
    assert high == pytest.approx(expect_high, abs=1e-12)
    if s == 0:
        assert high == pytest.approx(z * z / (n + z * z), rel=1e-12)


def test_wilson_interval_refuses_impossible_counts():
    for s, n in ((1, 0), (-1, 3), (4, 3)):
        with pytest.raises(ValueError):
            wilson_interval(s, n)


def test_summarise_kind_pools_trials_over_scenes():
    scenes = [
        {
            "success_rate": [0.0, 0.5],
            "n_trials": 2,
            "outcomes": [{"collision": 2}, {"collision": 1, "success": 1}],
        },
        {
            "success_rate": [0.25, 1.0],
            "n_trials": 4,
            "outcomes": [{"collision": 3, "success": 1}, {"success": 4}],
        },
    ]
    out = summarise_kind(scenes)
    assert out["mean_success"] == [0.125, 0.75]
    pooled = out["pooled"]
    assert pooled["successes"] == [1, 5] and pooled["n"] == [6, 6]
    assert pooled["rate"] == [round(1 / 6, 6), round(5 / 6, 6)]
    assert (pooled["wilson_low"][1], pooled["wilson_high"][1]) == tuple(
        round(v, 6) for v in wilson_interval(5, 6)
    )
    assert pooled["outcomes"] == [{"collision": 5, "success": 1}, {"collision": 1, "success": 5}]
    assert out["lost_successes"] is None  # these results predate the count
    counted = [dict(s, lost_successes=k) for s, k in zip(scenes, (1, 2), strict=True)]
    assert summarise_kind(counted)["lost_successes"] == 3
    assert summarise_kind([counted[0], scenes[1]])["lost_successes"] is None


def _files(folder):
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_tiny_benchmark_writes_its_table_from_ordinary_runs(tmp_path, capsys):
    out = tmp_path / "bench"
    args = [
        "benchmark",
        "scenes",
        "--kind",
        "point2d",
        "--n-scenes",
        "2",
        "--trials",
        "2",
        "--cycles",
        "1",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(args) == 0
    table = (out / "table.md").read_text()
    assert "## point2d" in table and "pooled, 4 trials" in table
    assert (out / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    kind = summary["kinds"]["point2d"]
    assert [s["seed"] for s in kind["scenes"]] == [0, 1]
    # the pooled counts are the successes recorded cycle by cycle in the runs
    records = [
        json.loads(line)
        for seed in (0, 1)
        for line in (out / "point2d" / str(seed) / "cycles.jsonl").read_text().splitlines()
    ]
    # a success followed by a failure at the next cycle of the same trial of the same scene
    success = {
        (seed, r["trial"], r["cycle"]): r["success"]
        for seed in (0, 1)
        for r in map(
            json.loads, (out / "point2d" / str(seed) / "cycles.jsonl").read_text().splitlines()
        )
    }
    lost = sum(
        ok and not success.get((seed, t, c + 1), True) for (seed, t, c), ok in success.items()
    )
    assert kind["lost_successes"] == lost
    assert (
        f"Successes lost (a success, then a failure at the next cycle under the same policy): {lost} of"
        in table
    )
    for c in (0, 1):
        k = sum(r["success"] for r in records if r["cycle"] == c)
        assert kind["pooled"]["successes"][c] == k
        assert kind["pooled"]["wilson_low"][c] == round(wilson_interval(k, 4)[0], 6)
    for seed in (0, 1):
        run = out / "point2d" / str(seed)
        config = json.loads((run / "config.json").read_text())
        demos = load_demos(run / "demos.csv")
        assert (
            config["n_demos"] == len(demos) == len(set(demos.labels))
        )  # all of them, one per behaviour
        assert config["policy"] == asdict(
            PolicyConfig()
        )  # today's defaults: the scene has no [policy]
        # the same run through `negfb feedback` on the written files gives the same results
        again = tmp_path / f"feedback{seed}"
        assert (
            main(
                [
                    "feedback",
                    "--scene",
                    str(run / "scene.toml"),
                    "--demos",
                    str(run / "demos.csv"),
                    "--n-demos",
                    str(len(demos)),
                    "--trials",
                    "2",
                    "--cycles",
                    "1",
                    "--out",
                    str(again),
                    "--quiet",
                ]
            )
            == 0
        )
        mine, theirs = (json.loads((d / "results.json").read_text()) for d in (run, again))
        assert (
            mine["success_rate"] == theirs["success_rate"]
            and mine["outcomes"] == theirs["outcomes"]
        )
    assert "## point2d" in capsys.readouterr().out

    # finished: not overwritten without --resume, reused with it
    before = _files(out)
    assert main(args) == 2
    assert _files(out) == before
    assert main([*args, "--resume"]) == 0
    assert json.loads((out / "summary.json").read_text()) == summary
    # a run folder holding another scene is not passed off as this one
    scene_file = out / "point2d" / "1" / "scene.toml"
    scene_file.write_text(scene_file.read_text().replace("robot_radius = ", "robot_radius = 1"))
    assert main([*args, "--resume"]) == 2


def test_write_only_gives_files_the_loaders_and_feedback_read(tmp_path, capsys):
    folder = tmp_path / "scenes"
    assert (
        main(
            [
                "benchmark",
                "scenes",
                "--kind",
                "point2d",
                "point3d",
                "--n-scenes",
                "2",
                "--family",
                "test",
                "--write",
                str(folder),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    for kind in ("point2d", "point3d"):
        for seed in (10_000, 10_001):
            scene = load_scene(folder / kind / str(seed) / "scene.toml")
            demos = load_demos(folder / kind / str(seed) / "demos.csv", n_dims=scene.dim)
            assert scene.extra["generated"] == {
                "kind": kind,
                "seed": seed,
                "unit": scene.extra["generated"]["unit"],
                "behaviours": sorted(set(demos.labels), key=demos.labels.index),
            }
            assert (
                f"--demos {folder / kind / str(seed) / 'demos.csv'} --n-demos {len(demos)}"
                in printed
            )
    assert not (folder / "point2d" / "0").exists()  # the test family only
    before = _files(folder)
    assert (
        main(
            [
                "benchmark",
                "scenes",
                "--kind",
                "point2d",
                "--n-scenes",
                "1",
                "--family",
                "test",
                "--write",
                str(folder),
            ]
        )
        == 2
    )
    assert _files(folder) == before


@pytest.mark.parametrize(
    "extra",
    [
        ["--executor", "drake"],
        ["--n-scenes", "0"],
        ["--trials", "0"],
        ["--n-scenes", "10001"],
        ["--beta", "2"],
        [],
    ],
)
def test_bad_options_write_nothing(tmp_path, capsys, extra):
    out = tmp_path / "bench"
    argv = [
        "benchmark",
        "scenes",
        "--kind",
        "point2d",
        "--n-scenes",
        "1",
        "--trials",
        "1",
        "--cycles",
        "0",
        "--quiet",
        *extra,
    ]
    if extra:
        argv += ["--out", str(out)]
    assert main(argv) == 2  # without options to fault, the missing --out is the fault
    assert "negfb: error:" in capsys.readouterr().err
    assert not out.exists() or not any(out.rglob("*"))


def test_kind_all_is_every_kind():
    from models.scene_family import KINDS
    from negfb import build_parser
    from negfb.benchmark_cmd import _kinds

    args = build_parser().parse_args(["benchmark", "scenes", "--kind", "all", "--out", "x"])
    assert _kinds(args) == KINDS
    args = build_parser().parse_args(
        ["benchmark", "scenes", "--kind", "point3d", "point2d", "point3d"]
    )
    assert _kinds(args) == ("point3d", "point2d")
    assert np.all([k in KINDS for k in _kinds(args)])


def test_a_run_interrupted_before_its_files_resumes(tmp_path):
    out = tmp_path / "bench"
    args = [
        "benchmark",
        "scenes",
        "--kind",
        "point2d",
        "--n-scenes",
        "1",
        "--trials",
        "1",
        "--cycles",
        "0",
        "--out",
        str(out),
        "--quiet",
    ]
    (out / "point2d" / "0").mkdir(
        parents=True
    )  # killed after making the folder, before writing into it
    assert main(args) == 2  # not without --resume
    assert main([*args, "--resume"]) == 0
    assert load_scene(out / "point2d" / "0" / "scene.toml").name == "point2d_0"
    assert json.loads((out / "summary.json").read_text())["kinds"]["point2d"]["pooled"]["n"] == [1]
