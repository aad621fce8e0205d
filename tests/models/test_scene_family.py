"""Generated scenes: deterministic per seed, every demonstration collision-free and the
average of the behaviours colliding (checked here with the closed-form distances of
``negfb_control.scene``, not the FCL world the generator uses), disjoint tuning and test
seeds, unit factors over six decades with every length scaled, and files that the
project's own loaders read back."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.stats import kstest

from models.scene_family import (
    ASIDE_CLEARANCE,
    TEST_SEED_OFFSET,
    family_seeds,
    make_case,
    scene_family,
    scene_toml,
    unit_factor,
    write_case,
)
from negfb_control.data import load_demos
from negfb_control.scene import load_scene

POINT_KINDS = ("point2d", "point3d", "gates2d", "bend2d", "bend3d")


@pytest.fixture(scope="module")
def point_cases():
    return {kind: scene_family(kind, "tuning", 12) for kind in POINT_KINDS}


def _dense(x: np.ndarray, step: float) -> np.ndarray:
    """The polyline ``x`` (n, d) sampled every ``step`` or finer along each segment."""
    pieces = []
    for a, b in zip(x[:-1], x[1:], strict=True):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        pieces.append(a + np.linspace(0.0, 1.0, k, endpoint=False)[:, None] * (b - a))
    pieces.append(x[-1:])
    return np.vstack(pieces)


def _average(case) -> np.ndarray:
    """The mean of the first demonstration of each behaviour at 200 common phases, by hand."""
    phase = np.linspace(0.0, 1.0, 200)
    firsts = {}
    for d in case.demos.demos:
        firsts.setdefault(d.label, d)
    return np.mean(
        [
            np.column_stack([np.interp(phase, d.t, d.x[:, j]) for j in range(d.n_dims)])
            for d in firsts.values()
        ],
        axis=0,
    )


@pytest.mark.parametrize("kind", POINT_KINDS)
def test_same_seed_same_case(kind):
    a, b = make_case(kind, 3), make_case(kind, 3)
    assert scene_toml(a.scene) == scene_toml(b.scene)
    assert a.behaviours == b.behaviours and a.attempts == b.attempts
    for da, db, ta, tb in zip(a.demos.demos, b.demos.demos, a.times, b.times, strict=True):
        assert_array_equal(da.x, db.x)
        assert_array_equal(ta, tb)
    assert scene_toml(make_case(kind, 4).scene) != scene_toml(a.scene)


@pytest.mark.parametrize("kind", POINT_KINDS)
def test_demonstrations_clear_and_their_average_collides(point_cases, kind):
    for case in point_cases[kind]:
        scene, r = case.scene, case.scene.robot_radius
        for d in case.demos.demos:
            # every point of the swept path (sampled at r / 8) keeps the robot off every obstacle
            assert scene.clearance(_dense(d.x, r / 8)).min() > r, (case.name, d.label)
        # the average's centre line enters an obstacle: the robot certainly hits it
        assert scene.clearance(_dense(_average(case), r / 8)).min() < 0, case.name


def _check_demonstrations(case) -> None:
    """Start and goal exact, 60 to 140 samples, uneven time stamps in seconds normalised to the phase."""
    scene = case.scene
    assert "policy" not in scene.extra
    assert 2 <= case.n_behaviours <= 5 and len(set(case.behaviours)) == case.n_behaviours
    assert sorted(set(case.demos.labels)) == sorted(case.behaviours)
    for d, t in zip(case.demos.demos, case.times, strict=True):
        assert 60 <= d.n_steps <= 140
        assert_array_equal(d.x[0], scene.start)
        assert_array_equal(d.x[-1], scene.goal)
        # time stamps in seconds, uneven, and the phase is their normalisation
        gaps = np.diff(t)
        assert np.all(gaps > 0) and gaps.max() > 1.5 * gaps.min() and 2.0 <= t[-1] - t[0] <= 8.0
        assert_allclose(d.t, (t - t[0]) / (t[-1] - t[0]), atol=1e-15)


@pytest.mark.parametrize("kind", ["point2d", "point3d"])
def test_cases_are_the_described_ambiguous_tasks(point_cases, kind):
    dim = 2 if kind == "point2d" else 3
    n_obstacles, n_behaviours = set(), set()
    for case in point_cases[kind]:
        scene = case.scene
        assert scene.dim == dim
        _check_demonstrations(case)
        n_behaviours.add(case.n_behaviours)
        n_obstacles.add(len(scene.obstacles))
        # every obstacle sits on the straight line from start to goal
        line = scene.start + np.linspace(0, 1, 2001)[:, None] * (scene.goal - scene.start)
        for o in scene.obstacles:
            assert o.distance(line).min() < 0, (case.name, o.name)
    assert n_obstacles == {1, 2, 3}
    assert len(n_behaviours) >= 3


def test_gate_cases_are_walls_of_posts_passed_through_one_gap_each(point_cases):
    """2 or 3 walls of 4 to 6 posts; each behaviour crosses every wall between two neighbouring posts."""
    n_walls_seen, n_behaviours = set(), set()
    for case in point_cases["gates2d"]:
        scene = case.scene
        assert scene.dim == 2
        _check_demonstrations(case)
        n_behaviours.add(case.n_behaviours)
        walls: dict[str, list] = {}
        for o in scene.obstacles:
            walls.setdefault(o.name.split("_")[0], []).append(o)
        n_walls_seen.add(len(walls))
        e = (scene.goal - scene.start) / np.linalg.norm(scene.goal - scene.start)
        lat = np.array([-e[1], e[0]])
        for posts in walls.values():
            assert 4 <= len(posts) <= 6 and len({o.shape for o in posts}) == 1
            centres = np.array([o.center for o in posts])
            along = (centres - scene.start) @ e
            assert np.ptp(along) < 1e-9 * max(
                1.0, abs(along).max()
            )  # a straight wall across the line
            side = np.sort((centres - scene.start) @ lat)
            spacing = np.diff(side)
            assert_allclose(spacing, spacing[0], rtol=1e-9)
            for d in case.demos.demos:
                # where the demonstration crosses the wall, it is between two neighbouring posts
                a = (d.x - scene.start) @ e
                k = int(np.argmax(a >= along[0]))
                y = float((d.x[k] - scene.start) @ lat)
                assert side[0] < y < side[-1], (case.name, d.label)
    assert n_walls_seen == {2, 3}
    assert len(n_behaviours) >= 3


def test_tuning_and_test_seeds_are_disjoint():
    tuning, test = family_seeds("tuning", 50), family_seeds("test", 50)
    assert tuning == list(range(50)) and test == [TEST_SEED_OFFSET + i for i in range(50)]
    assert not set(family_seeds("tuning", TEST_SEED_OFFSET)) & set(
        family_seeds("test", TEST_SEED_OFFSET)
    )
    assert [c.seed for c in scene_family("point2d", "test", 2)] == [
        TEST_SEED_OFFSET,
        TEST_SEED_OFFSET + 1,
    ]
    assert all(c.family == "test" for c in scene_family("point2d", "test", 2))
    with pytest.raises(ValueError, match="disjoint"):
        family_seeds("tuning", TEST_SEED_OFFSET + 1)
    with pytest.raises(ValueError, match="family"):
        family_seeds("validation", 3)


@pytest.mark.parametrize("kind", POINT_KINDS)
def test_unit_factors_are_log_uniform_over_six_decades(kind):
    units = np.array([unit_factor(kind, s) for s in range(400)])
    assert units.min() >= 1e-3 and units.max() <= 1e3
    assert units.min() < 10**-2.8 and units.max() > 10**2.8
    assert kstest(np.log10(units), "uniform", args=(-3, 6)).pvalue > 0.01
    assert unit_factor("franka", 5) == 1.0


@pytest.mark.parametrize("kind", POINT_KINDS)
def test_every_length_scales_with_the_unit(kind):
    for seed in (0, 1, 2):
        drawn, unit = make_case(kind, seed), make_case(kind, seed, unit=1.0)
        u = drawn.unit
        assert drawn.attempts == unit.attempts
        s, s1 = drawn.scene, unit.scene
        assert_allclose(s.start, u * s1.start, rtol=1e-12)
        assert_allclose(s.goal, u * s1.goal, rtol=1e-12)
        assert s.goal_tolerance == pytest.approx(u * s1.goal_tolerance, rel=1e-12)
        assert s.robot_radius == pytest.approx(u * s1.robot_radius, rel=1e-12)
        for o, o1 in zip(s.obstacles, s1.obstacles, strict=True):
            assert_allclose(o.center, u * o1.center, rtol=1e-12)
            for field in ("radius", "height", "size"):
                if getattr(o1, field) is not None:
                    assert_allclose(
                        getattr(o, field), u * np.asarray(getattr(o1, field)), rtol=1e-12
                    )
        for d, d1, t, t1 in zip(
            drawn.demos.demos, unit.demos.demos, drawn.times, unit.times, strict=True
        ):
            assert_allclose(d.x, u * d1.x, rtol=1e-9, atol=1e-12 * u)
            assert_array_equal(t, t1)  # times are seconds, not lengths
        # the nominal scene is 6 to 14 long whatever the unit
        assert 6.0 <= np.linalg.norm(s1.goal - s1.start) <= 14.0


@pytest.mark.parametrize("kind", POINT_KINDS)
def test_written_files_load_with_the_projects_loaders(tmp_path, kind):
    case = make_case(kind, 5)
    scene_file, demos_file = write_case(case, tmp_path / "case")
    scene = load_scene(scene_file)
    assert scene.name == case.scene.name and scene.dim == case.scene.dim
    assert_array_equal(scene.start, case.scene.start)
    assert_array_equal(scene.goal, case.scene.goal)
    assert (scene.goal_tolerance, scene.robot_radius) == (
        case.scene.goal_tolerance,
        case.scene.robot_radius,
    )
    for a, b in zip(scene.obstacles, case.scene.obstacles, strict=True):
        assert (a.name, a.shape, a.radius, a.height) == (b.name, b.shape, b.radius, b.height)
        assert_array_equal(a.center, b.center)
        assert (a.size is None) == (b.size is None) and (
            a.size is None or np.array_equal(a.size, b.size)
        )
    assert scene.extra == case.scene.extra
    demos = load_demos(demos_file, n_dims=scene.dim)
    assert demos.labels == case.demos.labels
    for d, ref in zip(demos.demos, case.demos.demos, strict=True):
        assert_array_equal(d.x, ref.x)
        assert_allclose(d.t, ref.t, atol=1e-12)
    # the file keeps the time stamps in seconds
    t_col = np.loadtxt(demos_file, delimiter=",", skiprows=1, usecols=1)
    assert t_col[0] == case.times[0][0] > 0


def test_the_generator_reads_no_policy_setting():
    source = Path(__file__).resolve().parents[2] / "models" / "scene_family.py"
    modules = set()
    for node in ast.walk(ast.parse(source.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            modules.add(node.module)
        elif isinstance(node, ast.Import):
            modules.update(a.name for a in node.names)
    assert not {m for m in modules if "polic" in m or m == "negfb" or m.startswith("negfb.")}
    assert "policy" not in tomllib.loads(scene_toml(make_case("point3d", 0).scene))


def test_bad_requests_are_refused():
    with pytest.raises(ValueError, match="kind"):
        make_case("point4d", 0)
    with pytest.raises(ValueError, match="seed"):
        make_case("point2d", -1)
    with pytest.raises(ValueError, match="unit"):
        make_case("franka", 0, unit=1e-3)


@pytest.fixture(scope="module")
def franka_cases():
    return scene_family("franka", "tuning", 2)


def test_franka_cases_are_reachable_clear_and_their_average_collides(franka_cases, tmp_path):
    from models.franka.executor import FrankaCheckExecutor
    from models.franka.task import franka_task
    from negfb_control.data import Trajectory
    from negfb_control.interfaces import Plan

    for case in franka_cases:
        assert case.unit == 1.0 and 2 <= case.n_behaviours <= 4 and "policy" not in case.scene.extra
        task = franka_task(case.scene)
        assert tuple(task.behaviours) == case.behaviours
        obstacles = [o for o in case.scene.obstacles if o.name != "table"]
        assert len(obstacles) == 1
        # on the table, between pick and place
        line = task.pick + np.linspace(0, 1, 201)[:, None] * (task.place - task.pick)
        assert np.linalg.norm(line - obstacles[0].center, axis=1).min() < 0.1
        executor = FrankaCheckExecutor(case.scene)
        for d in case.demos.demos:
            # closed form: the cube (5 cm) kept 1 cm from the obstacle, so its centre 3.5 cm
            assert min(o.distance(d.x).min() for o in obstacles) >= 0.035 - 1e-6
            assert executor.execute(Plan(d)).status == "success", (case.name, d.label)
        average = _average(case)
        outcome = executor.execute(Plan(Trajectory(np.linspace(0, 1, len(average)), average)))
        assert outcome.status == "collision", (case.name, outcome.status)
        scene_file, demos_file = write_case(case, tmp_path / case.name)
        assert franka_task(load_scene(scene_file)).behaviours.keys() == task.behaviours.keys()
        assert len(load_demos(demos_file, n_dims=3)) == len(case.demos)


# --------------------------------------------------------------------------- bent routes


def _route_obstacles(scene) -> list:
    return [o for o in scene.obstacles if o.name != "aside"]


def _heading(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The unit direction from the path's point at fraction ``lo`` of its samples to ``hi``."""
    d = x[int(hi * (len(x) - 1))] - x[int(lo * (len(x) - 1))]
    return d / np.linalg.norm(d)


@pytest.mark.parametrize("kind", ["bend2d", "bend3d"])
def test_bent_cases_meet_obstacles_in_a_row_and_keep_off_the_one_beside(point_cases, kind):
    """A bent route past 2 or 3 obstacles, met in the same order by every demonstration, each
    passed on a side of its own (2 to 4 routes); one obstacle beside it that every
    demonstration keeps ASIDE_CLEARANCE of the start-goal distance from, but not far."""
    n_route, n_behaviours, mixed = set(), set(), 0
    for case in point_cases[kind]:
        scene, r = case.scene, case.scene.robot_radius
        chord = float(np.linalg.norm(scene.goal - scene.start))
        _check_demonstrations(case)
        route = _route_obstacles(scene)
        aside = [o for o in scene.obstacles if o.name == "aside"]
        assert len(aside) == 1 and len(route) + 1 == len(scene.obstacles)
        n_route.add(len(route))
        assert 2 <= case.n_behaviours <= 4
        n_behaviours.add(case.n_behaviours)
        # a label names one side for every obstacle, or one side for all of them
        parts = [label.split("-") for label in case.behaviours]
        assert all(len(p) in (1, len(route)) for p in parts), case.behaviours
        mixed += any(len(set(p)) > 1 for p in parts)
        nearest = []
        for d in case.demos.demos:
            x = _dense(d.x, r / 8)
            # in a row: the closest approaches come in the obstacles' order
            order = [int(np.argmin(o.distance(x))) for o in route]
            assert order == sorted(order) and len(set(order)) == len(order), (case.name, d.label)
            # beside, out of the way: the robot's surface keeps its distance, not far off
            gap = float(aside[0].distance(x).min()) - r
            assert gap >= ASIDE_CLEARANCE * chord, (case.name, d.label, gap / chord)
            nearest.append(gap)
        assert min(nearest) < 0.5 * chord, case.name
        # the route bends: the average's heading turns by more than 30 degrees
        average = _average(case)
        turn = np.degrees(np.arccos(_heading(average, 0.0, 0.25) @ _heading(average, 0.75, 1.0)))
        assert turn > 30.0, (case.name, turn)
        # the average of the behaviours runs into an obstacle of the route
        dense = _dense(average, r / 8)
        assert min(o.distance(dense).min() for o in route) < 0, case.name
    assert n_route == {2, 3}
    assert len(n_behaviours) >= 2 and mixed > 0


def test_planar_bent_routes_pass_each_obstacle_on_the_side_their_label_names(point_cases):
    """2-D: "over" keeps the obstacle on the right of the heading, "under" on the left, per obstacle."""
    for case in point_cases["bend2d"]:
        route = _route_obstacles(case.scene)
        for d in case.demos.demos:
            sides = [p.rstrip("0123456789") for p in d.label.split("-")]
            sides = sides * len(route) if len(sides) == 1 else sides
            for o, side in zip(route, sides, strict=True):
                k = int(np.clip(np.argmin(o.distance(d.x)), 1, d.n_steps - 2))
                heading, to_obstacle = d.x[k + 1] - d.x[k - 1], o.center - d.x[k]
                cross = heading[0] * to_obstacle[1] - heading[1] * to_obstacle[0]
                assert (cross < 0) == (side == "over"), (case.name, d.label, o.name)


@pytest.mark.parametrize("kind", ["bend2d", "bend3d"])
def test_written_bent_cases_pass_the_unit_check_of_load_task(kind, tmp_path):
    from negfb.wiring import load_task

    for seed in family_seeds("test", 2):
        scene_file, demos_file = write_case(make_case(kind, seed), tmp_path / str(seed))
        load_task(None, str(scene_file), str(demos_file), seed=0)


# --------------------------------------------------------------------------- two Franka obstacles


@pytest.fixture(scope="module")
def franka2_cases():
    return scene_family("franka2", "tuning", 2)


def test_franka2_is_in_metres():
    assert unit_factor("franka2", 3) == 1.0
    with pytest.raises(ValueError, match="unit"):
        make_case("franka2", 0, unit=2.0)


def test_franka2_cases_pass_two_obstacles_each_on_its_own_side(franka2_cases, tmp_path):
    from models.franka.executor import FrankaCheckExecutor
    from models.franka.task import franka_task
    from negfb_control.data import Trajectory
    from negfb_control.interfaces import Plan

    for case in franka2_cases:
        assert case.kind == "franka2" and case.unit == 1.0 and 2 <= case.n_behaviours <= 4
        again = make_case("franka2", case.seed)
        assert scene_toml(again.scene) == scene_toml(case.scene)
        for a, b in zip(again.demos.demos, case.demos.demos, strict=True):
            assert_array_equal(a.x, b.x)
        task = franka_task(case.scene)
        obstacles = [o for o in case.scene.obstacles if o.name != "table"]
        assert len(obstacles) == 2
        # in a row between pick and place: the first nearer the pick
        along = [
            float((o.center - task.pick)[:2] @ (task.place - task.pick)[:2]) for o in obstacles
        ]
        assert 0 < along[0] < along[1] < float(np.sum((task.place - task.pick)[:2] ** 2))
        # each behaviour names a side per obstacle: left (toward the robot's base) or right
        for name in case.behaviours:
            assert [s in ("left", "right") for s in name.split("-")] == [True, True], name
        e = (task.place - task.pick)[:2] / np.linalg.norm((task.place - task.pick)[:2])
        left = np.array([-e[1], e[0]]) * (-1.0 if -e[1] > 0 else 1.0)
        executor = FrankaCheckExecutor(case.scene)
        for d in case.demos.demos:
            for o, side in zip(obstacles, d.label.split("-"), strict=True):
                # where the carry passes the obstacle's centre
                k = int(np.argmin(np.abs((d.x[:, :2] - o.center[:2]) @ e)))
                assert ((d.x[k, :2] - o.center[:2]) @ left > 0) == (side == "left"), d.label
            assert min(o.distance(d.x).min() for o in obstacles) >= 0.035 - 1e-6
            assert executor.execute(Plan(d)).status == "success", (case.name, d.label)
        average = _average(case)
        outcome = executor.execute(Plan(Trajectory(np.linspace(0, 1, len(average)), average)))
        assert outcome.status == "collision", (case.name, outcome.status)
        scene_file, demos_file = write_case(case, tmp_path / case.name)
        assert franka_task(load_scene(scene_file)).behaviours.keys() == task.behaviours.keys()
