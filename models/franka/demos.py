"""Demonstrations of the ``franka_pick_place`` task: left of, right of and over the box.

A demonstration is drawn as a human would move the cube: lift it straight up, pass the
box near the behaviour's via points (:mod:`models.franka.task`), lower it onto the place
pose. Human-like variation:

- the via points and the lift height are displaced at random (``DemoConfig.via_sigma``);
- a smooth random deviation (a few sine modes, vanishing at both ends) bends the path;
- timing varies: the duration, the number of samples, a random monotone warp of a
  minimum-jerk time profile (so the speed peaks at different moments), and jitter on the
  sample times (uneven time stamps);
- sensor-like noise (``noise_sigma``) on the recorded positions, zero at the ends.

Each path is turned into a joint path by IK (:func:`models.franka.ik.solve_ik_path`) with
the grasp orientation ``R_WT`` held, and verified with the collision checker
(:class:`models.franka.world.FrankaWorld`, the cube attached); a draw that IK cannot follow
within ``IKConfig.tol_position``, or that touches anything or comes closer than
``DemoConfig.min_clearance`` (1 cm) to it, is rejected and redrawn. The learner
sees only the end-effector (cube) positions, d = 3, as in the paper; the joint paths are kept.

Public API: :class:`DemoConfig`, :class:`FrankaDemos`, :func:`generate_franka_demo_paths`,
:func:`generate_franka_demos` (-> ``DemoSet``), :func:`save_franka_demos`,
:func:`draw_cartesian_path`, :func:`make_franka_world`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import PchipInterpolator

from models.franka.ik import IKConfig, solve_ik, solve_ik_path
from models.franka.path_check import PathCheckResult
from models.franka.robot import load_panda
from models.franka.task import FrankaTask, franka_task
from models.franka.world import FrankaWorld, WorldConfig
from models.motion import min_jerk
from negfb_control.data import DemoSet, Trajectory, save_demos
from negfb_control.io import atomic_write_bytes
from negfb_control.scene import Scene

__all__ = [
    "DemoConfig",
    "FrankaDemos",
    "draw_cartesian_path",
    "make_franka_world",
    "generate_franka_demo_paths",
    "generate_franka_demos",
    "save_franka_demos",
]


@dataclass(frozen=True)
class DemoConfig:
    """Variation of the demonstrations (lengths in m, times relative).

    ``via_sigma`` std of the via-point displacement, ``lift_sigma`` of the lift height,
    ``deviation`` std of the smooth deviation's amplitude, ``duration_range`` and
    ``samples_range`` factors on the task's nominal duration and sample count,
    ``warp`` the largest time-warp strength (< 1 keeps time monotone), ``time_jitter``
    the jitter of sample times as a fraction of the sampling interval, ``noise_sigma``
    the recorded-position noise, ``end_sigma`` the spread of the final position around the
    place pose (kept below a quarter of the goal tolerance), ``min_clearance`` the smallest
    distance (m) to any obstacle a demonstration may come (a demonstrator keeps clear; the
    cube resting on the table at pick and place does not count), ``max_attempts`` draws per
    demonstration before giving up.
    """

    via_sigma: float = 0.015
    lift_sigma: float = 0.01
    deviation: float = 0.008
    duration_range: tuple[float, float] = (0.8, 1.25)
    samples_range: tuple[float, float] = (0.8, 1.2)
    warp: float = 0.5
    time_jitter: float = 0.2
    noise_sigma: float = 3e-4
    end_sigma: float = 0.002
    min_clearance: float = 0.01
    max_attempts: int = 30

    def __post_init__(self) -> None:
        for name in (
            "via_sigma",
            "lift_sigma",
            "deviation",
            "noise_sigma",
            "end_sigma",
            "time_jitter",
            "min_clearance",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"DemoConfig.{name} must be non-negative")
        if not 0 <= self.warp < 1:
            raise ValueError("DemoConfig.warp must be in [0, 1)")
        if not 0 <= self.time_jitter < 0.5:
            raise ValueError("DemoConfig.time_jitter must be in [0, 0.5)")
        for name in ("duration_range", "samples_range"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"DemoConfig.{name} must be 0 < low <= high")
        if self.max_attempts < 1:
            raise ValueError("DemoConfig.max_attempts must be >= 1")


@dataclass
class FrankaDemos:
    """Verified demonstrations, in the learner's view and the robot's.

    ``demos`` is what the learner sees (phase and cube positions, shape (M_i, 3),
    labelled); for each there is the joint path (M_i, 7), the sample times (s) and the
    checker's result; ``attempts`` counts draws per behaviour.
    """

    demos: DemoSet
    joint_paths: tuple[NDArray[np.float64], ...]
    times: tuple[NDArray[np.float64], ...]
    checks: tuple[PathCheckResult, ...]
    attempts: dict[str, int] = field(default_factory=dict)
    time_s: float = 0.0


def make_franka_world(
    scene: Scene, task: FrankaTask | None = None, config: WorldConfig | None = None, robot=None
) -> FrankaWorld:
    """The scene's collision world with the cube attached at the tool point."""
    task = task or franka_task(scene)
    cfg = config or WorldConfig(finger_opening=task.finger_opening)
    world = FrankaWorld.from_scene(scene, cfg, robot)
    world.attach_box(task.cube_extent)
    return world


def draw_cartesian_path(
    task: FrankaTask, behaviour: str, rng: np.random.Generator, config: DemoConfig | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One human-like cube path: times (M,) in s and positions (M, 3) in m.

    Raises
    ------
    KeyError
        If the task has no such behaviour.
    """
    cfg = config or DemoConfig()
    if behaviour not in task.behaviours:
        raise KeyError(f"unknown behaviour {behaviour!r}; the task has {sorted(task.behaviours)}")
    vias = task.behaviours[behaviour] + rng.normal(
        0.0, cfg.via_sigma, task.behaviours[behaviour].shape
    )
    lift = max(0.02, task.lift_height + rng.normal(0.0, cfg.lift_sigma))
    end = task.place.copy()
    end[:2] += np.clip(
        rng.normal(0.0, cfg.end_sigma, 2), -task.goal_tolerance / 4, task.goal_tolerance / 4
    )
    up = np.array([0.0, 0.0, lift])
    knots = np.vstack([task.pick, task.pick + up, vias, end + up, end])
    # parameter: cumulative chord length, normalised
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(knots, axis=0), axis=1))]
    u_knots = chord / chord[-1]
    curve = PchipInterpolator(u_knots, knots, axis=0)
    # timing: duration, sample count, warped minimum-jerk profile, jittered time stamps
    duration = task.duration * rng.uniform(*cfg.duration_range)
    n = int(round(task.n_samples * rng.uniform(*cfg.samples_range)))
    tau = np.linspace(0.0, 1.0, n)
    jitter = rng.uniform(-cfg.time_jitter, cfg.time_jitter, n) / (n - 1)
    jitter[[0, -1]] = 0.0
    tau = tau + jitter
    alpha = rng.uniform(-cfg.warp, cfg.warp)
    warped = tau + alpha * np.sin(2 * np.pi * tau) / (2 * np.pi)
    s = min_jerk(warped)
    x = curve(s)
    # smooth deviation: sine modes vanishing at the ends, faded in/out around pick and place
    fade = np.clip(np.minimum(s, 1 - s) / 0.15, 0.0, 1.0) ** 2
    for k in (1, 2, 3):
        a = rng.normal(0.0, cfg.deviation / k, 3)
        x += fade[:, None] * np.sin(k * np.pi * s)[:, None] * a
    noise = rng.normal(0.0, cfg.noise_sigma, x.shape)
    noise *= np.clip(np.minimum(s, 1 - s) / 0.05, 0.0, 1.0)[:, None]
    x += noise
    x[0], x[-1] = task.pick, end
    # never below the resting height of the cube
    x[:, 2] = np.maximum(x[:, 2], task.table_height + task.cube_size / 2)
    return tau * duration, x


def generate_franka_demo_paths(
    scene: Scene,
    n_per_behaviour: int,
    rng: np.random.Generator,
    config: DemoConfig | None = None,
    behaviours: tuple[str, ...] | None = None,
    ik_config: IKConfig | None = None,
    world: FrankaWorld | None = None,
    task: FrankaTask | None = None,
) -> FrankaDemos:
    """Draw, solve and verify ``n_per_behaviour`` demonstrations of each behaviour.

    Parameters
    ----------
    scene
        The ``franka_pick_place`` scene (with its ``[franka]`` table).
    behaviours
        Which behaviours, in order (default: all of the scene's, e.g. left, right, over).

    Raises
    ------
    RuntimeError
        If a behaviour cannot be demonstrated collision-free in ``config.max_attempts``
        draws (the scene's via points are then unreachable or blocked).
    """
    t0 = time.perf_counter()
    cfg = config or DemoConfig()
    if n_per_behaviour < 1:
        raise ValueError(f"n_per_behaviour must be >= 1, got {n_per_behaviour}")
    task = task or franka_task(scene)
    names = tuple(task.behaviours) if behaviours is None else behaviours
    for b in names:
        if b not in task.behaviours:
            raise KeyError(f"unknown behaviour {b!r}; the scene has {sorted(task.behaviours)}")
    robot = load_panda() if world is None else (world.model, world.collision_model, None)
    world = world or make_franka_world(scene, task, robot=robot)
    model = world.model
    ik_cfg = ik_config or IKConfig()
    start = solve_ik(model, task.pick, task.R_WT, config=ik_cfg, finger_opening=task.finger_opening)
    if not start.success:
        raise RuntimeError(
            f"the pick pose {task.pick.tolist()} is not reachable with the grasp orientation"
        )
    trajs, qs, ts, checks = [], [], [], []
    attempts: dict[str, int] = {}
    for b in names:
        attempts[b] = 0
        for _ in range(n_per_behaviour):
            for _attempt in range(cfg.max_attempts):
                attempts[b] += 1
                t, x = draw_cartesian_path(task, b, rng, cfg)
                ik = solve_ik_path(
                    model,
                    x,
                    task.R_WT,
                    q_start=start.q,
                    config=ik_cfg,
                    finger_opening=task.finger_opening,
                )
                if not ik.success:
                    continue
                check = world.check_path(ik.q_path, t)
                if not check.success or check.min_distance < cfg.min_clearance:
                    continue
                trajs.append(Trajectory.from_times(t, x, b))
                qs.append(ik.q_path)
                ts.append(t)
                checks.append(check)
                break
            else:
                raise RuntimeError(
                    f"could not draw a collision-free, reachable '{b}' demonstration in {cfg.max_attempts} attempts"
                )
    demos = DemoSet(tuple(trajs), source=f"franka demos ({scene.name})")
    return FrankaDemos(
        demos, tuple(qs), tuple(ts), tuple(checks), attempts, time.perf_counter() - t0
    )


def generate_franka_demos(
    scene: Scene,
    n_per_behaviour: int,
    rng: np.random.Generator,
    config: DemoConfig | None = None,
    task: FrankaTask | None = None,
) -> DemoSet:
    """The learner's view of :func:`generate_franka_demo_paths`: a ``DemoSet`` (d = 3).

    Its labels are ``'left'``, ``'right'`` and ``'over'``. ``task`` is the scene's
    validated ``[franka]`` table, if the caller has it (else validated here).
    """
    return generate_franka_demo_paths(scene, n_per_behaviour, rng, config, task=task).demos


def save_franka_demos(demos: FrankaDemos, path: str | Path) -> Path:
    """Write the demonstrations and, beside them, their joint paths.

    The demonstrations go to ``path`` (CSV or NPZ by suffix, via
    ``negfb_control.data.save_demos``), the joint paths to ``<stem>_joints.npz`` with
    ``q_i`` (M_i, 7), ``time_i`` (M_i,) in s and the demonstration's ``label_i``.

    Returns the path of the joint file.
    """
    import io

    path = Path(path)
    save_demos(demos.demos, path)
    arrays = {}
    for i, (q, t) in enumerate(zip(demos.joint_paths, demos.times, strict=True)):
        arrays[f"q_{i}"] = q
        arrays[f"time_{i}"] = t
        arrays[f"label_{i}"] = np.array(demos.demos.demos[i].label or "")
    buf = io.BytesIO()
    # numpy's stub fears a key named allow_pickle; these are q_i, time_i and label_i
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    joints = path.with_name(path.stem + "_joints.npz")
    atomic_write_bytes(joints, buf.getvalue())
    return joints
