"""Fixtures for the planners tests: one seeded ``rng`` per test, the planar_simple scene with
two demonstrations (one per behaviour) and a small synthetic one-behaviour task."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from negfb_control.data import DemoSet, Trajectory
from negfb_control.scene import Scene, load_scene


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


def scene_file(name: str) -> Path:
    """A bundled scene file. (Found beside ``models.point_world``: under pytest,
    ``importlib.resources.files("models")`` resolves to the namespace ``tests/models``.)"""
    import models.point_world

    return Path(models.point_world.__file__).resolve().parent / "scenes" / f"{name}.toml"


@pytest.fixture(scope="session")
def planar_scene_file() -> Path:
    return scene_file("planar_simple")


@pytest.fixture(scope="session")
def planar_scene() -> Scene:
    return load_scene(scene_file("planar_simple"))


@pytest.fixture(scope="session")
def planar_demos(planar_scene) -> DemoSet:
    """One 'over' and one 'under' demonstration of planar_simple (seeded)."""
    from models.planar_demos import generate_planar_demos

    pool = generate_planar_demos(planar_scene, 1, np.random.default_rng(5))
    return pool


@pytest.fixture(scope="session")
def arc_demos() -> DemoSet:
    """Five noisy arcs from (0, 0) to (4, 0) through y ~ 1: one behaviour, no ambiguity."""
    r = np.random.default_rng(11)
    demos = []
    for _ in range(5):
        t = np.linspace(0.0, 1.0, 80)
        x = np.column_stack([4.0 * t, (1.0 + r.normal(0, 0.05)) * np.sin(np.pi * t)])
        x[1:-1] += r.normal(0.0, 0.01, x[1:-1].shape)
        demos.append(Trajectory(t, x))
    return DemoSet(tuple(demos), "arcs")


@pytest.fixture(scope="module")
def planar_policy(planar_demos):
    """PoE on planar_simple after two failures (its mean path, then the mean shifted), so with factors and the mask."""
    from negfb_control.policies import build_policy

    policy = build_policy("poe", planar_demos)
    mean, _ = policy.positive.conditional(policy.times).moment()
    policy.add_failure(Trajectory(policy.times, mean))
    policy.add_failure(Trajectory(policy.times, mean + np.array([0.0, 0.3])))
    return policy
