"""The ``optimise`` generator: a seeded draw of the policy, then IPOPT.

One generator, :class:`OptimiseGenerator`, satisfies ``negfb_control.interfaces.Generator``
by shape (``generate(policy, rng) -> Plan``) for every robot; what differs is the path
problem it solves:

- :class:`planners.cartesian.CartesianProblem` -- point robots, a Cartesian path;
- :class:`planners.joint_space.FrankaOptimiser` -- the Franka, a joint path through the
  symbolic forward kinematics, timed within the joint limits.

The route goes one way: the generator takes the policy's frozen view
(``policy.view()``), draws an initial guess with ``negfb_control.sampling.SampleGenerator``
and the cycle's ``rng`` (so the optimiser explores the policy's modes as the sampler
does), hands the view and the guess to the problem, which builds its cost from the view
and solves, and then decides what it hands on. With ``OptimiseConfig.n_starts`` = K it
solves from K draws and keeps the converged solve of lowest cost (:func:`best_start`):
the cost is non-convex (one basin per mode the policy allows), and a single draw can
settle in a basin of higher cost that the policy, learnt from its failures, no longer
prefers; a success then teaches nothing, and the next cycle's draw could fall into a
colliding basin again.

Which problem solves a view is data: the view's ``cost_model`` (``"density"`` for the
product of experts or its grid, ``"tlfsd"`` for TLFSD's cost) is looked up in the
generator's ``problems``; a cost model without a problem of its own is solved by the
robot's problem, from the density every view has. On a point robot TLFSD's views are solved
exactly by :class:`planners.tlfsd.TLFSDProblem`; on the Franka, from their grid. A solve
that does not converge, an
exception and a path with NaN give ``trajectory=None`` with IPOPT's status (or the
error) in ``Plan.status``: the loop records ``generator_failed`` and learns nothing.
``OptimiseConfig(unconverged="execute")`` hands on an unconverged solve's last iterate
instead, for the executor to judge. Nothing raises out of ``generate``.

The optimiser never sees the obstacles: only the policy (demonstrations and failures).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from negfb_control.data import Trajectory
from negfb_control.interfaces import Plan, Policy
from negfb_control.sampling import SampleConfig, SampleGenerator
from negfb_control.scene import Scene
from negfb_control.threads import plan_processes
from negfb_control.view import PolicyView, TLFSDView
from planners.cartesian import CartesianProblem, OptimiseConfig, with_overrides
from planners.forked import forked_map
from planners.tlfsd import TLFSDProblem

__all__ = [
    "FORK_MIN_START_S",
    "REUSED",
    "GUESS_SAMPLE_CONFIG",
    "PathProblem",
    "ProblemFactory",
    "OptimiseGenerator",
    "cartesian_problems",
    "best_start",
    "make_optimise_generator",
]


class PathProblem(Protocol):
    """A path problem the generator solves.

    Its settings, how a guess is made, the solve, what completes the solve kept, and what a
    plan of its result carries.
    """

    @property
    def config(self) -> OptimiseConfig:
        """The optimiser's settings."""
        ...

    def guess_from_draw(self, draw: Trajectory) -> tuple[Any, dict[str, Any]]:
        """The initial guess of a draw of the policy, and what making it recorded."""
        ...

    def guess_from_result(self, result: Any) -> Any:
        """The initial guess that restarts from an earlier solution."""
        ...

    def solve(self, view: PolicyView, guess: Any) -> Any:
        """One solve from ``guess``: a result with ``success``, ``status``, ``stats`` and ``summary()``."""
        ...

    def finite(self, result: Any) -> bool:
        """Whether the result's path is finite."""
        ...

    def finish(self, result: Any, view: PolicyView) -> Any:
        """The kept solve completed (the Franka's timing; the starts are chosen without it)."""
        ...

    def plan_fields(self, result: Any, view: PolicyView) -> dict[str, Any]:
        """The ``Plan`` fields of a result (``trajectory``, and ``joint_path``/``times`` for arms)."""
        ...


#: The key of a plan's ``stats`` that marks the last plan given again (:meth:`OptimiseGenerator.generate`)
REUSED = "reused"

#: A plan's other starts are shared with forked processes only when its first start took at
#: least this long (s), its NLP's build not counted: a fork and its child's exit cost this
#: process about 15-20 ms on the 2-core machine, and a point robot's start (about 50 ms)
#: gained nothing, a Franka's (about 250 ms) a quarter of the plan (docs/benchmarks.md,
#: "Plans, ninth round").
FORK_MIN_START_S = 0.15

#: The initial guess's draw: a coarser walk and lighter smoothing than the ``sample``
#: generator's defaults. The optimiser only needs a start in the right homotopy class; these
#: are the settings its defaults were chosen with on the tuning family (docs/tuning.md).
GUESS_SAMPLE_CONFIG = SampleConfig(step_sigma=1.0, smooth_steps=1.5)


class OptimiseGenerator:
    """Optimise a path from a seeded draw of the policy (see the module docstring).

    Parameters
    ----------
    problem
        The robot's path problem (:class:`planners.cartesian.CartesianProblem` or
        :class:`planners.joint_space.FrankaOptimiser`): it makes the guesses and plans, and
        solves every view whose cost model has no problem of its own.
    sampler
        The draw of the initial guess (default: the ``sample`` generator from no pinned start).
    problems
        The problems of other cost models, by a view's ``cost_model`` (``{"tlfsd":
        TLFSDProblem}`` on a point robot); each makes the same guesses and plans as ``problem``.
    processes
        The processes a plan's starts may share (``None``: ``negfb_control.threads.plan_processes``
        when the plan starts; 1: all in this process).
    """

    name = "optimise"

    def __init__(
        self,
        problem: PathProblem,
        sampler: SampleGenerator | None = None,
        problems: Mapping[str, PathProblem] | None = None,
        processes: int | None = None,
    ) -> None:
        if processes is not None and (not isinstance(processes, int) or processes < 1):
            raise ValueError(f"processes must be a whole number, at least 1; got {processes!r}")
        self.problem = problem
        self.processes = processes
        self.sampler = sampler or SampleGenerator(None, GUESS_SAMPLE_CONFIG)
        self.problems: dict[str, PathProblem] = dict(problems or {})
        self._last: tuple[PolicyView, Any] | None = None
        #: the last plan with a path: (its view, the stream's state before and after, the plan)
        self._kept: tuple[PolicyView, Mapping[str, Any], Plan, Mapping[str, Any]] | None = None

    def start_processes(self) -> int:
        """The processes this plan's starts may share: ``processes``, else this process's budget."""
        return self.processes if self.processes is not None else plan_processes()

    def problem_for(self, view: PolicyView) -> PathProblem:
        """The problem that solves ``view``: its cost model's own, else the robot's."""
        return self.problems.get(view.cost_model, self.problem)

    @property
    def config(self) -> OptimiseConfig:
        """The optimiser's settings (the problem's)."""
        return self.problem.config

    def optimise(self, policy: Policy, rng: np.random.Generator) -> Any:
        """The solve kept for ``policy``: from the previous solution, or the best of fresh draws.

        From the previous solution if ``warm_start`` and the policy has not learned since;
        else ``n_starts`` solves, each from its own draw (the draws first, in order), and the
        one kept is :func:`best_start`'s. After the first, the starts are shared among
        :meth:`start_processes` processes (``planners.forked``: the same results in every
        bit) if the first, its build aside, took at least :data:`FORK_MIN_START_S`.
        ``stats`` records ``initial_guess``, ``n_starts``, every start's ``start_costs`` and
        the ``chosen_start``.
        """
        view = policy.view()
        if self.config.warm_start and self._last is not None and self._last[0] is view:
            result = self._solve(view, self.problem.guess_from_result(self._last[1]))
            result.stats.update(initial_guess="previous", n_starts=1)
        else:
            draws = []
            for _ in range(self.config.n_starts):
                draw = self.sampler.generate(policy, rng).trajectory
                assert draw is not None, "the sample generator always draws a path"
                draws.append(draw)

            def start(draw: Trajectory) -> Any:
                guess, info = self.problem.guess_from_draw(draw)
                result = self._solve(view, guess)
                result.stats.update(info, initial_guess="sample")
                return result

            # the first start here, as it builds (or fetches) what every start's solve
            # shares; the others shared with forked copies of this process, where a start
            # takes long enough to gain more than a fork costs
            began = time.perf_counter()
            results = [start(draws[0])]
            # what another start will take: this one's time without its NLP's build
            alike = time.perf_counter() - began - float(getattr(results[0], "build_s", 0.0) or 0.0)
            worth_forking = alike >= FORK_MIN_START_S
            results += forked_map(start, draws[1:], self.start_processes() if worth_forking else 1)
            chosen = best_start(results, self.problem.finite)
            result = results[chosen]
            result.stats.update(
                n_starts=len(results),
                chosen_start=chosen,
                start_costs=[float(r.cost) for r in results],
            )
        result = self._finish(view, result)
        self._last = (view, result)
        return result

    def _finish(self, view: PolicyView, result: Any) -> Any:
        """The kept solve completed by its problem's ``finish`` (the Franka's timing).

        The starts are chosen by convergence and cost alone, so what ``finish`` adds (the
        timing, which takes longer than a solve) is computed once, for the solve kept.
        """
        return self.problem_for(view).finish(result, view)

    def _solve(self, view: PolicyView, guess: Any) -> Any:
        """One solve from ``guess`` by the problem of the view's cost model."""
        return self.problem_for(view).solve(view, guess)

    def generate(self, policy: Policy, rng: np.random.Generator) -> Plan:
        """A plan for ``policy`` (never raises: a failure is a plan without a path and a status).

        The plan of the same view (the policy unchanged) from the same random stream is the
        last one's again, without solving: a copy, ``stats[REUSED]`` true, and ``rng`` left
        where planning would have left it. The loop asks for that plan after every success it
        keeps (``negfb_control.feedback.draw_cycle``); the generator is deterministic (the
        random stream is all a plan draws), so solving again would give it in every bit.
        Not with ``warm_start``, whose plans depend on the one before.
        """
        try:
            view, before = policy.view(), rng.bit_generator.state
        except Exception:  # noqa: BLE001 -- the solve reports it as a plan without a path
            return self._generate(policy, rng)
        kept = self._kept
        if kept is not None and kept[0] is view and kept[1] == before:
            rng.bit_generator.state = kept[3]
            plan = copy.deepcopy(kept[2])
            plan.stats[REUSED] = True
            return plan
        plan = self._generate(policy, rng)
        if plan.trajectory is not None and not self.config.warm_start:
            self._kept = (view, before, copy.deepcopy(plan), rng.bit_generator.state)
        return plan

    def forget(self) -> None:
        """Forget the kept plan, so that the next plan is solved whatever its stream (benchmarks, tests)."""
        self._kept = None

    def _generate(self, policy: Policy, rng: np.random.Generator) -> Plan:
        """:meth:`generate`'s plan, solved."""
        try:
            result = self.optimise(policy, rng)
            stats = dict(result.summary(), generator=self.name)
            status = "ok" if result.success else result.status
            handed_on = self.problem.finite(result) and (
                result.success or self.config.unconverged == "execute"
            )
            if not handed_on:
                return Plan(None, status, stats=stats)
            return Plan(
                status=status, stats=stats, **self.problem.plan_fields(result, policy.view())
            )
        except Exception as exc:  # noqa: BLE001 -- honest failure: never raise out of the loop
            return Plan(None, f"error: {type(exc).__name__}: {exc}", stats={"generator": self.name})


def best_start(results: list[Any], finite: Any) -> int:
    """Index of the solve to keep among several starts: converged before not, then lowest cost.

    A converged solve with a finite path always beats one that did not converge; among
    equals the lowest cost ``J / n`` wins (the first on a tie), as the policy's preferred
    path is the cost's lowest minimum, not whichever one the draw fell into.
    """

    def rank(k: int) -> tuple[bool, float, int]:
        r = results[k]
        usable = bool(finite(r)) and bool(np.isfinite(r.cost))
        return (not (r.success and usable), float(r.cost) if usable else np.inf, k)

    return min(range(len(results)), key=rank)


class ProblemFactory(Protocol):
    """The path problems of a robot for a scene: the robot's own, and those of other cost models.

    What :func:`make_optimise_generator` hands :class:`OptimiseGenerator`:
    :func:`cartesian_problems` for a point robot, ``planners.joint_space.joint_space_problems``
    for the Franka. The composition root (``negfb.robots``) gives each robot kind's.
    """

    def __call__(
        self,
        scene: Scene,
        config: OptimiseConfig | None = None,
        n_starts: int | None = None,
        compile: bool | None = None,
    ) -> tuple[PathProblem, Mapping[str, PathProblem]]:
        """The robot's problem for ``scene`` and the problems by cost model; ``n_starts`` and ``compile`` replace the settings' where given."""
        ...


def cartesian_problems(
    scene: Scene,
    config: OptimiseConfig | None = None,
    n_starts: int | None = None,
    compile: bool | None = None,
) -> tuple[PathProblem, Mapping[str, PathProblem]]:
    """A point robot's problems: the Cartesian one, and TLFSD's own for TLFSD's views (:class:`ProblemFactory`)."""
    scene.require_robot("point", "a Cartesian path problem")
    config = with_overrides(config or OptimiseConfig(), n_starts, compile)
    start, goal = np.asarray(scene.start, float), np.asarray(scene.goal, float)
    return CartesianProblem(start, goal, config), {
        TLFSDView.cost_model: TLFSDProblem(start, goal, config)
    }


def make_optimise_generator(
    scene: Scene,
    config: OptimiseConfig | None = None,
    sample_config: SampleConfig | None = None,
    n_starts: int | None = None,
    problem_factory: ProblemFactory = cartesian_problems,
    compile: bool | None = None,
) -> OptimiseGenerator:
    """The ``optimise`` generator for ``scene`` (wired by ``negfb --generator optimise``).

    ``problem_factory`` gives the robot's path problems: by default a point robot's
    (:func:`cartesian_problems`, the Cartesian problem and TLFSD's own for TLFSD's views);
    for the Franka, ``planners.joint_space.joint_space_problems`` (the joint-space problem,
    default settings ``planners.joint_space.FRANKA_OPTIMISE_CONFIG``, which solves every
    view from its density). ``negfb.robots.kind_of(scene).optimise_problems`` is the one of
    the scene's robot. ``n_starts`` and ``compile``, if given, replace the settings'
    (``negfb --starts``, ``--compile`` / ``--no-compile``).
    """
    sampler = SampleGenerator(scene.start, sample_config or GUESS_SAMPLE_CONFIG)
    problem, problems = problem_factory(scene, config, n_starts, compile)
    return OptimiseGenerator(problem, sampler, problems)
