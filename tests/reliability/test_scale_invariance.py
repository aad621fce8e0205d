"""Scale invariance: a scene and its demonstrations multiplied by 1000, or by 0.001, give
the same outcome at every trial and cycle, with no setting changed, for every obstacle
shape in 2-D and 3-D, with both generators (and nothing aborts)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from negfb_control.data import DemoSet, Trajectory
from negfb_control.runs.config import ExperimentConfig
from negfb_control.runs.execute import run_experiment
from negfb_control.scene import Scene

FACTORS = (1e-3, 1e3)


def _scaled(scene: Scene, demos: DemoSet, k: float) -> tuple[Scene, DemoSet]:
    obstacles = tuple(
        replace(
            o,
            center=k * o.center,
            radius=None if o.radius is None else k * o.radius,
            size=None if o.size is None else k * o.size,
            height=None if o.height is None else k * o.height,
        )
        for o in scene.obstacles
    )
    scaled = replace(
        scene,
        start=k * scene.start,
        goal=k * scene.goal,
        goal_tolerance=k * scene.goal_tolerance,
        robot_radius=k * scene.robot_radius,
        obstacles=obstacles,
    )
    return scaled, DemoSet(
        tuple(Trajectory(d.t, k * d.x, d.label) for d in demos.demos), demos.source
    )


def _cases_with_every_shape() -> list[tuple[str, int]]:
    """(kind, seed) of tuning scenes that between them hold every obstacle shape in 2-D and 3-D."""
    from models.scene_family import make_case

    picked, seen = [], set()
    for kind in ("point2d", "point3d"):
        for seed in range(40):
            shapes = {o.shape for o in make_case(kind, seed).scene.obstacles}
            if shapes - {s for k, s in seen if k == kind}:
                picked.append((kind, seed))
                seen |= {(kind, s) for s in shapes}
            if {s for k, s in seen if k == kind} >= {"sphere", "box", "cylinder"}:
                break
    return picked


def _outcomes(
    scene: Scene, demos: DemoSet, generator: str
) -> tuple[list[list[str]], list[np.ndarray]]:
    from negfb.wiring import make_executor, make_generator

    config = ExperimentConfig(
        method="poe", n_demos=len(demos), cycles=2, trials=2, generator=generator
    )
    paths: list[np.ndarray] = []
    make_gen = make_generator(generator, scene)

    class Recording:
        """The generator, keeping each path so that they can be compared across scales."""

        def __init__(self) -> None:
            self.inner = make_gen()

        def generate(self, policy, rng):
            plan = self.inner.generate(policy, rng)
            if plan.trajectory is not None:
                paths.append(plan.trajectory.x)
            return plan

    results = run_experiment(config, demos, Recording, make_executor("check", scene))
    return results["outcomes"], paths


@pytest.mark.slow  # 2 kinds x up to 3 scenes x 3 scales x 2 generators, 2 trials of 3 cycles each
@pytest.mark.parametrize("generator", ["sample", "optimise"])
def test_outcomes_do_not_depend_on_the_unit(generator):
    from models.scene_family import make_case

    cases = _cases_with_every_shape()
    shapes = {(k, o.shape) for k, s in cases for o in make_case(k, s).scene.obstacles}
    assert {(k, s) for k in ("point2d", "point3d") for s in ("sphere", "box", "cylinder")} <= shapes
    for kind, seed in cases:
        case = make_case(kind, seed)
        base, base_paths = _outcomes(case.scene, case.demos, generator)
        extent = float(np.ptp(np.vstack([d.x for d in case.demos.demos]), axis=0).max())
        for k in FACTORS:
            scene, demos = _scaled(case.scene, case.demos, k)
            outcomes, paths = _outcomes(scene, demos, generator)
            assert outcomes == base, (kind, seed, k)
            assert len(paths) == len(base_paths)
            for a, b in zip(paths, base_paths, strict=True):
                # the same path in other units, to a part in 10^6 of the scene's size
                assert np.max(np.abs(a / k - b)) <= 1e-6 * extent, (kind, seed, k)
