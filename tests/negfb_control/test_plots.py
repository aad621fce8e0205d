"""Plots never fail on a name or an environment, and never mislead (negfb_control.report, .plotting).

A name the strict scene reader accepts is drawn as written (never as mathtext); an unknown
``MPLBACKEND`` falls back to Agg with one line; a legend is never cut; a run's success plot
states its interval once; the mask's shading has a legend entry saying which cells are
which; a table under a 3-D scene does not cover the view from above; a scene's optional
``units`` labels the axes and is read strictly.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from negfb_control.data import DemoSet, Trajectory
from negfb_control.errors import InputError
from negfb_control.masks import consensus_mask
from negfb_control.plotting import plain_text, pyplot
from negfb_control.report import _draw_trial, plot_run, plot_success, plot_trials, success_figure
from negfb_control.scene import UNITS, load_scene, parse_scene
from negfb_control.space import Grid

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "models" / "scenes"
#: accepted by the scene reader; matplotlib's mathtext raises on it
HOSTILE = r"x $\frac{1}{$ y $^^$"


def _results(n_cycles: int = 3, n_trials: int = 4) -> dict:
    rate = [min(1.0, c / 2) for c in range(n_cycles)]
    return {
        "success_rate": rate,
        "success_interval": [[max(0.0, r - 0.3), min(1.0, r + 0.3)] for r in rate],
        "n_trials": n_trials,
    }


def _raw(name: str = "planar_simple") -> dict:
    return tomllib.loads((SCENES / f"{name}.toml").read_text())


def _planar(scene) -> tuple[DemoSet, SimpleNamespace, list]:  # noqa: ANN001
    """Two demonstrations over and under the disk, their mask, and three cycles' paths."""
    t = np.linspace(0.0, 1.0, 60)
    start, goal = scene.start, scene.goal
    line = start + t[:, None] * (goal - start)
    bump = np.column_stack([np.zeros_like(t), 2.0 * np.sin(np.pi * t)])
    demos = DemoSet((Trajectory(t, line + bump), Trajectory(t, line - bump)))
    grid = Grid(np.array([-1.0, -1.0]), np.array([11.0, 7.0]), 16)
    mask = consensus_mask(demos, grid, 10.0)
    paths = [
        (Trajectory(t, line), "collision"),
        (None, "generator_failed"),
        (demos.demos[0], "success"),
    ]
    return demos, SimpleNamespace(mask=mask, grid=grid), paths


def _texts(fig) -> list:  # noqa: ANN001
    from matplotlib.text import Text

    return [t for t in fig.findobj(Text) if t.get_text()]


def test_a_mathtext_hostile_name_draws_as_written(tmp_path):
    raw = _raw()
    raw["name"] = HOSTILE
    raw["obstacles"][0]["name"] = "$\\sqrt{$"
    scene = parse_scene(raw)  # the strict reader accepts it
    demos, policy, paths = _planar(scene)
    plot_trials(
        scene, [(f"trial 0 of {HOSTILE}", demos, policy, paths)], tmp_path / "trial.png", HOSTILE
    )
    rows = [(f"{HOSTILE}, 2 demos", _results()), ("$_$, 2 demos", _results())]
    plot_success(rows, tmp_path / "success.png", HOSTILE)
    for name in ("trial.png", "success.png", "success.svg"):
        assert (tmp_path / name).stat().st_size > 1000
    fig = success_figure(rows, HOSTILE)
    try:
        texts = {t.get_text(): t for t in _texts(fig)}
        title = next(t for s, t in texts.items() if s.startswith(HOSTILE))
        assert not title.get_parse_math() and not texts[HOSTILE.split(",")[0]].get_parse_math()
        fig.canvas.draw()  # mathtext would raise here
    finally:
        pyplot().close(fig)
    # the SVG keeps the text as text, with its dollars
    assert "$\\frac{1}{$" in (tmp_path / "success.svg").read_text()


def test_plain_text_leaves_the_tick_labels_to_matplotlib():
    plt = pyplot()
    fig, ax = plt.subplots()
    try:
        ax.loglog([1, 10, 100], [1, 10, 100], label="$a$")
        ax.legend()
        fig.canvas.draw()
        plain_text(fig)
        assert not ax.get_legend().get_texts()[0].get_parse_math()
        assert all(
            t.get_parse_math() for t in ax.xaxis.get_ticklabels()
        )  # 10^k on log axes is mathtext
    finally:
        plt.close(fig)


def test_an_unknown_mplbackend_falls_back_to_agg_with_one_line(tmp_path):
    code = (
        "import json, sys; from negfb_control.report import plot_success; "
        "plot_success([('PoE', json.loads(sys.argv[1]))], sys.argv[2], 't'); "
        "import matplotlib; print(matplotlib.get_backend())"
    )
    env = {**os.environ, "MPLBACKEND": "bogus"}
    done = subprocess.run(
        [sys.executable, "-c", code, json.dumps(_results()), str(tmp_path / "s.png")],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().lower() == "agg"
    assert (tmp_path / "s.png").stat().st_size > 1000
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "MPLBACKEND" in lines[0] and "Agg" in lines[0]


def test_the_legend_lies_inside_the_figure_whatever_its_labels():
    rows = [
        ("PoE negative feedback", _results()),
        ("no feedback", _results()),
        (
            "negative weighting with a label far longer than the room the legend used to have",
            _results(),
        ),
    ]
    for selected in (rows[:2], rows):
        fig = success_figure(selected, "planar_simple, 2 demonstrations, mask 10 %")
        try:
            renderer = fig.canvas.get_renderer()
            box, frame = fig.legends[0].get_window_extent(renderer), fig.bbox
            assert (
                frame.x0 <= box.x0
                and box.x1 <= frame.x1
                and frame.y0 <= box.y0
                and box.y1 <= frame.y1
            )
            for ax in fig.axes:  # and clear of every panel
                assert ax.get_window_extent(renderer).x1 <= box.x0
        finally:
            pyplot().close(fig)


def test_a_runs_success_plot_states_its_interval_once(tmp_path, monkeypatch):
    import negfb_control.report as report

    titles = []
    monkeypatch.setattr(
        report, "plot_success", lambda rows, path, title, root=None: titles.append(title)
    )
    monkeypatch.setattr(report, "plot_run_trials", lambda *a, **k: None)
    config = SimpleNamespace(
        task="t",
        method="poe",
        policy=SimpleNamespace(selection="mask"),
        n_demos=2,
        seed=0,
        trials=4,
    )
    plot_run(tmp_path, config, None, None, _results())
    fig = success_figure([("poe", _results())], titles[0])
    try:
        title = fig.get_suptitle()
        assert title.count("Wilson") == 1 and title.count("trials") == 1 and "4 trials" in title
    finally:
        pyplot().close(fig)


def test_the_mask_shading_says_where_feedback_may_act_and_what_is_protected():
    scene = parse_scene(_raw())
    demos, policy, paths = _planar(scene)
    plt = pyplot()
    fig, ax = plt.subplots()
    try:
        _draw_trial(ax, scene, demos, policy, paths, 0, 1)
        shaded = np.asarray(ax.images[0].get_array()).T > 0  # the cells drawn in colour
        assert np.array_equal(shaded, ~policy.mask.protected)  # = mu = 1: where feedback may act
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any(s.startswith("shaded: feedback may act here") for s in labels)
        assert any(s.startswith("white: protected") for s in labels)
        assert "collision, cycle 0" in labels and "generator_failed (no path), cycle 1" in labels
    finally:
        plt.close(fig)


def test_a_table_under_a_3d_scene_is_an_outline_seen_from_above():
    scene = load_scene(SCENES / "franka_pick_place.toml")
    t = np.linspace(0.0, 1.0, 30)
    demo = Trajectory(
        t,
        scene.start
        + t[:, None] * (scene.goal - scene.start)
        + [0.0, 0.0, 0.1] * np.sin(np.pi * t)[:, None],
    )
    plt = pyplot()
    fig, (top, side) = plt.subplots(1, 2)
    try:
        policy = SimpleNamespace(mask=None, grid=None)
        _draw_trial(top, scene, DemoSet((demo,)), policy, [(demo, "success")], 0, 1)
        _draw_trial(side, scene, DemoSet((demo,)), policy, [(demo, "success")], 0, 2)
        table_top = next(p for p in top.patches if p.get_label().startswith("table"))
        assert not table_top.get_fill() and "below start and goal" in table_top.get_label()
        assert (
            top.get_ylim()[1] - top.get_ylim()[0] < 1.4
        )  # the table (1.4 m along y) does not set the view
        assert all(p.get_fill() for p in side.patches)  # from the side the table is a slab, filled
    finally:
        plt.close(fig)


def test_units_round_trip_and_label_the_axes(tmp_path):
    from models.scene_family import scene_toml
    from negfb_control.identity import scene_sha256

    plain = parse_scene(_raw())
    assert plain.units == "scene units" and "units" not in plain.extra
    assert load_scene(SCENES / "franka_pick_place.toml").units == "m"  # the robot's frame
    raw = _raw()
    raw["units"] = "cm"
    scene = parse_scene(raw)
    assert scene.units == "cm" and scene_sha256(scene) != scene_sha256(plain)
    path = tmp_path / "scene.toml"
    path.write_text(scene_toml(scene))
    again = load_scene(path)
    assert again.units == "cm" and scene_sha256(again) == scene_sha256(scene)
    demos, policy, paths = _planar(scene)
    plt = pyplot()
    fig, ax = plt.subplots()
    try:
        _draw_trial(ax, again, demos, policy, paths, 0, 1)
        assert ax.get_xlabel() == "x (cm)" and ax.get_ylabel() == "y (cm)"
    finally:
        plt.close(fig)
    assert set(UNITS) >= {"m", "cm", "mm", "in", "ft", "scene units"}


@pytest.mark.parametrize("value", ["metres", "M", "", " m", 3, True, ["m"], "m\u200b"])
def test_the_strict_reader_refuses_a_bad_units_value_naming_the_key(tmp_path, value):
    raw = _raw()
    raw["units"] = value
    with pytest.raises(InputError) as info:
        parse_scene(raw, source="scene.toml")
    message = str(info.value)
    assert "\n" not in message and message.startswith("scene.toml: field 'units': must be one of")
    assert info.value.field == "units"


def test_a_misspelt_units_key_is_refused_with_the_right_one_suggested():
    raw = _raw()
    raw["unit"] = "m"
    with pytest.raises(InputError, match="units"):
        parse_scene(raw, source="scene.toml")
