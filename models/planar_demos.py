"""Demonstrations of the bundled planar tasks, drawn the way people vary.

A route crosses each stage of the scene's ``[demos]`` table (an x position with a list of
gap heights) through one chosen gap; the routes are every combination of gaps (2 for
``planar_simple``, 5 x 4 = 20 for ``planar_slalom``). A demonstration of a route is a
shape-preserving (PCHIP) curve through the start, each gap's straight crossing and the
goal, then varied like a person would:

- the crossing heights move by up to ``jitter``;
- a smooth random deviation sum_j a_j sin(j pi s), a_j ~ N(0, (deviation / j)^2), j = 1..3,
  which vanishes at start and goal;
- timing: a random duration (4 to 6 s), a random monotone time warp, uneven time stamps
  and a random number of samples (80 to 120);
- sensor noise of standard deviation ``noise``.

Every demonstration is checked collision-free (with the robot inflated by 10 %) by the
point world (``models.point_world``) before it is kept; a draw that collides is drawn again.

What the table cannot give is an ``InputError`` naming the scene file and the ``[demos]``
field, raised before any demonstration is drawn where it can be: the routes run along
increasing x, so the start's x, each stage's crossing ``[x - hold, x + hold]`` (``hold``
positive) and the goal's x must increase strictly (:func:`check_demos_table`; the curve
through them is a function of x). A route that no draw of ``max_tries`` gets past the
obstacles (a robot too wide for a gap, a box on a route, a wall across every route) is one
too, naming the route and the obstacle the draws hit most.
"""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import replace

import numpy as np
from scipy.interpolate import PchipInterpolator

from models.point_world import PointWorld
from negfb_control.data import DemoSet, Trajectory
from negfb_control.errors import InputError
from negfb_control.scene import Scene

__all__ = ["routes", "demonstrate", "generate_planar_demos", "check_demos_table"]


def _stages(scene: Scene) -> list[dict]:
    demos = scene.extra.get("demos")
    if not isinstance(demos, dict) or not demos.get("stages"):
        raise InputError(
            scene.source,
            "demos.stages",
            "this scene has no route description for the demonstration generator",
        )
    return demos["stages"]


def check_demos_table(scene: Scene) -> None:
    """Refuse a ``[demos]`` table the generator cannot draw from, before anything is drawn.

    The scene must be planar, and the start's x, every stage's crossing
    ``[x - hold, x + hold]`` and the goal's x must increase strictly, with ``hold`` > 0.

    Raises
    ------
    InputError
        Naming the scene file and the field (``dim``, ``goal``, ``demos.stages[i].x`` or
        ``demos.stages[i].hold``).
    """
    if scene.dim != 2:
        raise InputError(
            scene.source, "dim", "the bundled demonstration generator draws planar routes only"
        )
    stages = _stages(scene)
    x0, x1 = float(scene.start[0]), float(scene.goal[0])
    if not x0 < x1:
        raise InputError(
            scene.source,
            "goal",
            f"the [demos] generator draws routes along increasing x: the goal's "
            f"x = {x1:g} must be greater than the start's x = {x0:g}",
        )
    before, what = x0, f"the start's x = {x0:g}"
    for i, stage in enumerate(stages):
        x, hold = float(stage["x"]), float(stage.get("hold", 0.5))
        where = f"demos.stages[{i}]"
        if not hold > 0:
            raise InputError(
                scene.source,
                f"{where}.hold",
                f"must be positive (the straight crossing's half-length), got {hold:g}",
            )
        if not before < x - hold:
            raise InputError(
                scene.source,
                f"{where}.x",
                f"the crossing x - hold = {x:g} - {hold:g} must come after "
                f"{what} (routes run along increasing x)",
            )
        if not x + hold < x1:
            raise InputError(
                scene.source,
                f"{where}.x",
                f"the crossing x + hold = {x:g} + {hold:g} must come before "
                f"the goal's x = {x1:g} (routes run along increasing x)",
            )
        before, what = x + hold, f"stage {i}'s crossing x + hold = {x:g} + {hold:g}"


def routes(scene: Scene) -> list[tuple[str, list[float]]]:
    """Every route as (label, gap height per stage)."""
    stages = _stages(scene)
    out = []
    for combo in itertools.product(*[range(len(s["gaps"])) for s in stages]):
        label = "-".join(stages[i]["labels"][g] for i, g in enumerate(combo))
        out.append((label, [float(stages[i]["gaps"][g]) for i, g in enumerate(combo)]))
    return out


def demonstrate(
    scene: Scene,
    gap_heights: list[float],
    rng: np.random.Generator,
    label: str | None = None,
    max_tries: int = 200,
) -> Trajectory:
    """One varied, collision-free demonstration of the route through ``gap_heights``.

    Raises
    ------
    InputError
        If the ``[demos]`` table cannot give one (:func:`check_demos_table`), or no draw of
        ``max_tries`` is collision-free (naming the route and the obstacle hit most).
    """
    check_demos_table(scene)
    cfg = scene.extra.get("demos", {})
    stages = _stages(scene)
    deviation, noise = float(cfg.get("deviation", 0.1)), float(cfg.get("noise", 0.01))
    world = PointWorld(replace(scene, robot_radius=1.1 * scene.robot_radius))
    x0, x1 = scene.start[0], scene.goal[0]
    hit: Counter[str] = Counter()
    for _ in range(max_tries):
        xs, ys = [x0], [scene.start[1]]
        for stage, y in zip(stages, gap_heights, strict=True):
            y = y + rng.uniform(-1, 1) * float(stage.get("jitter", 0.0))
            hold = float(stage.get("hold", 0.5))
            for dx in (-hold, 0.0, hold):
                xs.append(float(stage["x"]) + dx)
                ys.append(y)
        xs.append(x1)
        ys.append(scene.goal[1])
        curve = PchipInterpolator(xs, ys)
        n = int(rng.integers(80, 121))
        duration = rng.uniform(4.0, 6.0)
        tau = np.sort(np.clip(np.linspace(0, 1, n) + rng.normal(0, 0.15 / n, n), 0, 1))
        tau[0], tau[-1] = 0.0, 1.0
        b = rng.normal(0, 0.08, 2)
        s = tau + sum(b[j] * np.sin((j + 1) * np.pi * tau) / ((j + 1) * np.pi) for j in range(2))
        s = np.maximum.accumulate(np.clip(s, 0, 1))
        a = rng.normal(0, 1, 3) * deviation / np.arange(1, 4)
        wobble = sum(a[j] * np.sin((j + 1) * np.pi * s) for j in range(3))
        px = x0 + s * (x1 - x0)
        py = curve(px) + wobble
        x = np.column_stack([px, py]) + rng.normal(0, noise, (n, 2))
        x[0], x[-1] = scene.start, scene.goal
        t_sec = tau * duration
        keep = np.concatenate([[True], np.diff(t_sec) > 0])
        t_sec, x = t_sec[keep], x[keep]
        check = world.check_path(t_sec / t_sec[-1], x)
        if check.collided:
            hit[str(check.obstacle)] += 1
            continue
        return Trajectory.from_times(t_sec, x, label)
    name, count = hit.most_common(1)[0]
    raise InputError(
        scene.source,
        "demos.stages",
        f"no collision-free demonstration of route {label!r} in {max_tries} draws: {count} of them hit "
        f"the obstacle {name!r} (robot radius {scene.robot_radius:g}, inflated by 10 %); widen the "
        "route's gaps, or move the obstacle or the route",
    )


def generate_planar_demos(scene: Scene, n_per_route: int, rng: np.random.Generator) -> DemoSet:
    """``n_per_route`` demonstrations of every route of the scene, labelled by route."""
    demos = [
        demonstrate(scene, gaps, rng, label)
        for label, gaps in routes(scene)
        for _ in range(n_per_route)
    ]
    return DemoSet(tuple(demos), f"<{scene.name} demonstrations>")
