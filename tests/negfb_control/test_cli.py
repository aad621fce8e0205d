"""The command line end to end on small runs: bundled demonstrations out and back in, and a
3-D point-robot scene brought by the user."""

from __future__ import annotations

import json

import numpy as np
import pytest

from negfb import main
from negfb_control.data import DemoSet, Trajectory, load_demos, save_demos


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_bundled_demos_round_trip_through_files(suffix, tmp_path, capsys):
    path = tmp_path / f"demos{suffix}"
    assert main(["demos", "--task", "planar_simple", "--out", str(path)]) == 0
    demos = load_demos(path, n_dims=2)
    assert len(demos) == 20 and sorted(set(demos.labels)) == ["over", "under"]
    out = tmp_path / "run"
    code = main(
        [
            "feedback",
            "--task",
            "planar_simple",
            "--demos",
            str(path),
            "--trials",
            "2",
            "--cycles",
            "1",
            "--out",
            str(out),
            "--quiet",
            "--no-plots",
        ]
    )
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    assert len(results["success_rate"]) == 2 and results["n_trials"] == 2
    assert "success rate" in capsys.readouterr().out


def test_save_and_load_keep_samples_and_labels(tmp_path, demos):
    for name in ("d.csv", "d.npz"):
        save_demos(demos, tmp_path / name)
        back = load_demos(tmp_path / name)
        assert back.labels == demos.labels
        for a, b in zip(back.demos, demos.demos, strict=True):
            np.testing.assert_array_equal(a.x, b.x)


def test_three_d_point_robot_scene_from_user_files(tmp_path, rng):
    scene = tmp_path / "scene.toml"
    scene.write_text(
        'name = "ball"\ndim = 3\nstart = [0.0, 0.0, 0.0]\ngoal = [1.0, 0.0, 0.0]\n'
        "goal_tolerance = 0.05\nrobot_radius = 0.02\n"
        '[[obstacles]]\nshape = "sphere"\ncenter = [0.5, 0.0, 0.0]\nradius = 0.1\n'
    )
    demos = []
    for side in (1.0, -1.0):
        t = np.linspace(0, 1, 50)
        x = np.column_stack([t, side * 0.25 * np.sin(np.pi * t), 0.05 * np.sin(np.pi * t)])
        demos.append(Trajectory(t, x + rng.normal(0, 1e-3, x.shape)))
    save_demos(DemoSet(tuple(demos)), tmp_path / "demos.csv")
    out = tmp_path / "run"
    code = main(
        [
            "feedback",
            "--scene",
            str(scene),
            "--demos",
            str(tmp_path / "demos.csv"),
            "--trials",
            "1",
            "--cycles",
            "1",
            "--cells",
            "12",
            "--out",
            str(out),
            "--quiet",
            "--no-plots",
        ]
    )
    assert code == 0
    line = json.loads((out / "cycles.jsonl").read_text().splitlines()[0])
    assert line["outcome"] in ("success", "collision", "missed_goal")
    if line["outcome"] == "collision":
        assert line["where"]["obstacle"] == "sphere0" and len(line["where"]["point"]) == 3


def _commands() -> dict[str, object]:
    """Every (sub)command's parser by its name ("feedback", "benchmark scenes", ...)."""
    import argparse

    from negfb import build_parser

    found, todo = {}, [("", build_parser())]
    while todo:
        prefix, parser = todo.pop()
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    found[f"{prefix}{name}"] = child
                    todo.append((f"{prefix}{name} ", child))
    return found


def test_every_option_of_every_command_is_explained(capsys):
    """Every option has help that says its default, unless the default says nothing (unset, a flag)."""
    import argparse

    from negfb.help import DefaultsHelpFormatter

    commands = _commands()
    assert {"feedback", "replay", "inspect", "demos", "demo", "benchmark scenes"} <= set(commands)
    for name, parser in commands.items():
        assert parser.formatter_class is DefaultsHelpFormatter, name
        formatter = parser._get_formatter()
        for action in parser._actions:
            assert action.help, f"{name} {action.option_strings or action.dest} has no help"
            informative = not (
                action.default is None
                or action.default is False
                or action.default is argparse.SUPPRESS
                or action.nargs == 0
            )
            if informative:  # a default of 0 included: 0 == False, yet it says something
                text = formatter._get_help_string(action)
                assert "default" in text or "unset" in text, (
                    f"{name} {action.option_strings}: no default in {text!r}"
                )
        with pytest.raises(SystemExit):
            parser.parse_args(["--help"])
        text = capsys.readouterr().out
        assert "(default: None)" not in text and "(default: False)" not in text, name


def test_every_command_has_a_plain_text_description(capsys):
    """``negfb CMD --help`` says what the command does, in plain text (no reST markup)."""
    for name, parser in _commands().items():
        assert parser.description and len(parser.description) > 40, (
            f"negfb {name} has no description"
        )
        with pytest.raises(SystemExit):
            parser.parse_args(["--help"])
        text = capsys.readouterr().out
        assert parser.description.split()[0] in text and "``" not in text and ":mod:" not in text, (
            name
        )


def test_choices_are_the_names_the_code_holds():
    """The options offer exactly what the policies, masks, GMR readout and wiring implement."""
    import argparse

    from models.franka.arms import ROBOTS
    from negfb import build_parser
    from negfb.wiring import EXECUTORS, GENERATORS, JUDGES, TASKS
    from negfb_control.gmr import READOUTS
    from negfb_control.masks import SELECTIONS
    from negfb_control.policies import METHODS

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    choices = {a.dest: tuple(a.choices) for a in sub.choices["feedback"]._actions if a.choices}
    assert choices == {
        "task": TASKS,
        "method": METHODS,
        "readout": READOUTS,
        "generator": GENERATORS,
        "executor": EXECUTORS,
        "judge": JUDGES,
        "selection": tuple(s for s in SELECTIONS if s != "manual"),
        "robot": ROBOTS,
    }
    assert "manual" in SELECTIONS  # given by a person judging a run, never an option


def test_the_optimisers_starts_are_part_of_the_run_and_belong_to_the_optimise_generator(
    tmp_path, capsys
):
    out = tmp_path / "run"
    base = [
        "feedback",
        "--task",
        "planar_simple",
        "--generator",
        "optimise",
        "--trials",
        "1",
        "--cycles",
        "0",
        "--quiet",
        "--no-plots",
        "--out",
        str(out),
    ]
    assert main([*base, "--starts", "2"]) == 0
    assert json.loads((out / "config.json").read_text())["starts"] == 2
    record = json.loads((out / "cycles.jsonl").read_text().splitlines()[0])
    assert record["generator"]["n_starts"] == 2 and len(record["generator"]["start_costs"]) == 2
    capsys.readouterr()
    assert main([*base, "--resume"]) == 2  # resumed with the default number of starts: refused
    assert "settings differ" in capsys.readouterr().err
    for wrong, message in (
        (
            ["--generator", "sample"],
            "--starts: sets the optimise generator, but --generator is sample",
        ),
        (["--generator", "optimise", "--starts", "0"], "--starts: must be at least 1"),
    ):
        other = tmp_path / "other"
        args = [
            "feedback",
            "--task",
            "planar_simple",
            "--starts",
            "2",
            "--trials",
            "1",
            "--cycles",
            "0",
            "--quiet",
            "--out",
            str(other),
            *wrong,
        ]
        assert main(args) == 2
        assert message in capsys.readouterr().err and not other.exists()


def test_compile_reaches_the_optimiser_and_plans_the_same_run(tmp_path, capsys, monkeypatch):
    import planners.compiled as compiled

    if compiled.find_compiler() is None:
        pytest.skip("no C compiler on this machine")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    cache = compiled.default_cache_dir()

    def run(name: str, *flags: str) -> list[dict]:
        out = tmp_path / name
        args = ["feedback", "--task", "planar_simple", "--generator", "optimise", "--starts", "1"]
        args += ["--trials", "1", "--cycles", "1", "--quiet", "--no-plots", "--out", str(out)]
        args += flags
        assert main(args) == 0
        lines = (out / "cycles.jsonl").read_text().splitlines()
        return [json.loads(line) for line in lines]

    plain = run("plain", "--no-compile")
    assert not cache.exists()  # --no-compile neither compiles nor writes
    fast = run("fast", "--compile")
    assert list(cache.glob("*.so"))  # the structures were compiled into the cache
    for a, b in zip(plain, fast, strict=True):  # the same plans: the same outcomes and margins
        assert a["outcome"] == b["outcome"] and a["min_clearance"] == b["min_clearance"]
        assert a["generator"]["cost"] == b["generator"]["cost"]
    capsys.readouterr()
    other = tmp_path / "other"
    args = ["feedback", "--task", "planar_simple", "--generator", "sample", "--compile"]
    assert main([*args, "--trials", "1", "--cycles", "0", "--quiet", "--out", str(other)]) == 2
    err = capsys.readouterr().err
    assert "--compile: sets the optimise generator, but --generator is sample" in err
    assert not other.exists()


def test_sample_settings_are_part_of_the_run_and_belong_to_the_sample_generator(tmp_path, capsys):
    out = tmp_path / "run"
    base = [
        "feedback",
        "--task",
        "planar_simple",
        "--trials",
        "1",
        "--cycles",
        "1",
        "--cells",
        "24",
        "--quiet",
        "--no-plots",
        "--out",
        str(out),
    ]
    assert main([*base, "--sample-step", "0.7"]) == 0
    assert json.loads((out / "config.json").read_text())["sample"]["step_sigma"] == 0.7
    capsys.readouterr()
    assert main([*base, "--resume"]) == 2  # resumed with the default walk: refused
    assert "settings differ" in capsys.readouterr().err
    assert main([*base, "--resume", "--sample-step", "0.7"]) == 0
    other = tmp_path / "optimise"
    assert (
        main(
            [
                "feedback",
                "--task",
                "planar_simple",
                "--generator",
                "optimise",
                "--sample-smooth",
                "2",
                "--trials",
                "1",
                "--cycles",
                "0",
                "--out",
                str(other),
                "--quiet",
            ]
        )
        == 2
    )
    assert "--generator is optimise" in capsys.readouterr().err and not other.exists()
