"""Fixtures of the sims tests: the scene, the Drake diagram and a few verified
demonstrations, built once per session (tests must not modify them)."""

from __future__ import annotations

import numpy as np
import pydrake  # noqa: F401 -- a hard dependency: the suite fails, never skips, without it
import pytest


@pytest.fixture(scope="session")
def scene():
    from models.franka.task import FRANKA_SCENE
    from negfb_control.scene import load_scene

    return load_scene(FRANKA_SCENE)


@pytest.fixture(scope="session")
def sim(scene):
    from sims.drake_scene import build_diagram

    return build_diagram(scene)


@pytest.fixture(scope="session")
def demo_paths(scene):
    """One verified demonstration of each behaviour (left, right, over), seeded."""
    from models.franka.demos import generate_franka_demo_paths

    return generate_franka_demo_paths(scene, 1, np.random.default_rng(3))


@pytest.fixture(scope="session")
def executor(scene):
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor

    return make_drake_executor(scene, DrakeExecutorConfig(simulate_all=True))
