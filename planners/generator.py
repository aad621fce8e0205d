"""The ``optimise`` generator: a seeded draw of the policy, then IPOPT (DESIGN.md "Generators").

Both generators satisfy ``negfb_control.interfaces.Generator`` by shape
(``generate(policy, rng) -> Plan``):

- :class:`OptimiseGenerator` -- point robots: the Cartesian optimiser of
  :mod:`planners.cartesian`;
- :class:`FrankaOptimiseGenerator` -- the Franka: the joint-space optimiser of
  :mod:`planners.joint_space`, then timed within the joint velocity and acceleration limits.

The initial guess is a draw of ``negfb_control.sampling.SampleGenerator`` with the cycle's
``rng``, so the optimiser explores the policy's modes as the sampler does, and converges
to the nearest local optimum of ``-log pi* + smoothness``. A solve that does not converge
still returns its last iterate, with IPOPT's status in ``Plan.status`` (the checker judges
it, and a failure feeds back as usual), unless ``OptimiseConfig.unconverged="discard"``;
a discarded solve and a path with NaN give ``trajectory=None`` (the loop records
``generator_failed`` with the status, and learns nothing). Nothing raises out of
``generate``.

The optimiser never sees the obstacles: only the policy (demonstrations and failures).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from negfb_control.data import Trajectory
from negfb_control.interfaces import Plan
from negfb_control.sampling import SampleConfig, SampleGenerator
from negfb_control.scene import Scene
from planners.cartesian import OptimiseConfig, OptimiseResult, optimise_cartesian

__all__ = ["OptimiseGenerator", "make_optimise_generator", "plan_from_result"]


def _policy_version(policy: Any) -> tuple[int, int]:
    return id(policy), int(getattr(policy, "n_failures", 0))


def plan_from_result(result: OptimiseResult, extra: dict[str, Any] | None = None,
                     config: OptimiseConfig | None = None) -> Plan:
    """A ``Plan`` from a Cartesian result: status ``"ok"`` or IPOPT's, stats for the record;
    no trajectory if the path is not finite, or did not converge and ``config`` discards it."""
    stats = dict(result.summary(), generator="optimise", **(extra or {}))
    status = "ok" if result.success else result.status
    if not (config or OptimiseConfig()).hands_on(result.success, bool(np.all(np.isfinite(result.x)))):
        return Plan(None, status, stats=stats)
    return Plan(Trajectory(result.t.copy(), result.x.copy()), status, stats=stats)


class OptimiseGenerator:
    """Optimise a Cartesian path from ``start`` to ``goal`` from a seeded draw of the policy."""

    name = "optimise"

    def __init__(self, start: Any, goal: Any, config: OptimiseConfig | None = None,
                 sample_config: SampleConfig | None = None) -> None:
        self.start = np.asarray(start, float)
        self.goal = np.asarray(goal, float)
        self.config = config or OptimiseConfig()
        self.sampler = SampleGenerator(self.start, sample_config)
        self._last: tuple[tuple[int, int], OptimiseResult] | None = None

    def initial_guess(self, policy: Any, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, str]:
        if self.config.warm_start and self._last is not None and self._last[0] == _policy_version(policy):
            prev = self._last[1]
            return prev.x, prev.t, "previous"
        plan = self.sampler.generate(policy, rng)
        return plan.trajectory.x, plan.trajectory.t, "sample"

    def optimise(self, policy: Any, rng: np.random.Generator) -> OptimiseResult:
        x0, t0, source = self.initial_guess(policy, rng)
        result = optimise_cartesian(policy, self.start, self.goal, x0, t0, self.config)
        result.stats["initial_guess"] = source
        self._last = (_policy_version(policy), result)
        return result

    def generate(self, policy: Any, rng: np.random.Generator) -> Plan:
        try:
            result = self.optimise(policy, rng)
        except Exception as exc:  # noqa: BLE001 -- honest failure: never raise out of the loop
            return Plan(None, f"error: {type(exc).__name__}: {exc}", stats={"generator": "optimise"})
        return plan_from_result(result, config=self.config)


def make_optimise_generator(scene: Scene, config: OptimiseConfig | None = None) -> Any:
    """The ``optimise`` generator for ``scene`` (wired by ``negfb --generator optimise``).

    A scene with a ``[franka]`` table gets the joint-space generator (Franka, default
    settings ``planners.joint_space.FRANKA_OPTIMISE_CONFIG``), any other the Cartesian one.
    """
    if "franka" in scene.extra:
        from planners.joint_space import FrankaOptimiseGenerator

        return FrankaOptimiseGenerator(scene, config)
    return OptimiseGenerator(scene.start, scene.goal, config)
