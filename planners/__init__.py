"""Trajectory optimisation with CasADi: the ``optimise`` generator.

The optimiser minimises the cost

    J = sum_k -log(pi*(x_k | t_k) + eps) + lambda sum_k ||x_{k+1} - 2 x_k + x_{k-1}||^2

over a path with its start and goal fixed, with IPOPT (exact Hessian, MUMPS), from a
seeded draw of the policy. Notation: ``n`` knots at phases ``t_k = k / (n - 1)``, paths
``x`` of shape (n, d) in the scene's units; for the Franka, joint paths ``q`` (n, 7) in
rad, the tool (cube) position ``p_WT`` in m, times in s.

Modules
-------
- :mod:`planners.density` -- the policy's density at fixed knot phases as CasADi
  expressions, built from its frozen view (``negfb_control.view.PolicyView``) alone:
  the closed form where the view has one (GMR Gaussians, avoidance factors, smoothed
  mask), else a cubic B-spline of the view's grid density.
- :mod:`planners.cartesian` -- point robots (2-D and 3-D): :func:`optimise_cartesian`
  and :class:`CartesianProblem`.
- :mod:`planners.joint_space` -- the Franka: joint positions as decision variables, the
  tool position by the symbolic FK of ``models.franka.symbolic_fk``, joint limits, grasp
  orientation and posture terms; :func:`time_path` times it within the limits.
- :mod:`planners.tlfsd` -- TLFSD's own path problem on point robots
  (:class:`~planners.tlfsd.TLFSDProblem`): its pull and push in closed form, from its
  view's data (``negfb_control.view.TLFSDView``).
- :mod:`planners.generator` -- the one :class:`OptimiseGenerator` over the robot's path
  problem (Cartesian, or the Franka's ``FrankaOptimiser``) and the problems of other cost
  models, looked up by the view's ``cost_model``, and :func:`make_optimise_generator`
  (``negfb --generator optimise``).
- :mod:`planners.api` -- :func:`optimise_path` and :func:`check_plan` for scripts, and
  :func:`optimise_density` for a user's own density.

The optimiser never sees the obstacles: it knows only the policy, i.e. the demonstrations
and the failures; the collision check of ``models`` classifies each path.
"""

from planners.api import check_plan, optimise_density, optimise_path
from planners.cartesian import (
    CartesianProblem,
    OptimiseConfig,
    OptimiseResult,
    cost_function,
    optimise_cartesian,
)
from planners.generator import OptimiseGenerator, make_optimise_generator

__all__ = [
    "OptimiseConfig",
    "OptimiseResult",
    "optimise_cartesian",
    "cost_function",
    "CartesianProblem",
    "OptimiseGenerator",
    "make_optimise_generator",
    "optimise_path",
    "check_plan",
    "optimise_density",
]
