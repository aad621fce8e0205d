"""Fixtures for the models tests: one seeded ``rng`` per test (no global seed), and the
Panda, the pick-and-place scene and a few verified demonstrations loaded once per session."""

from __future__ import annotations

import numpy as np
import pytest

from models.franka.robot import load_panda
from models.franka.task import load_franka_task


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240613)


@pytest.fixture(scope="session")
def panda():
    """``(model, collision_model, visual_model)``; tests must not modify them."""
    return load_panda()


@pytest.fixture(scope="session")
def scene_task():
    return load_franka_task()


@pytest.fixture(scope="session")
def franka_world(panda, scene_task):
    from models.franka.demos import make_franka_world

    scene, task = scene_task
    return make_franka_world(scene, task, robot=panda)


@pytest.fixture(scope="session")
def franka_demos(panda, scene_task, franka_world):
    """Three verified demonstrations of each behaviour (seeded)."""
    from models.franka.demos import generate_franka_demo_paths

    scene, _ = scene_task
    return generate_franka_demo_paths(scene, 3, np.random.default_rng(7), world=franka_world)
