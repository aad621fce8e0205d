"""negfb_control: learning a motion from ambiguous demonstrations and from its own failures.

The package owns the learning core of product-of-experts negative feedback: the
demonstrations and scenes, the positive expert (a GMM over (t, x) read out by GMR), the
avoidance experts learned from failures, the mask, the four policies that differ in how a
failure enters (PoE, the paper's; MoE; negative weighting; none), the ``sample``
generator, the feedback loop (the paper's Algorithm 1) and experiments of many trials with
their records. It imports none of ``models`` (robots, collision checks), ``planners`` (the
CasADi optimiser) or ``sims`` (Drake): those implement its small Protocols
(:mod:`negfb_control.interfaces`), and only the command line, :mod:`negfb`
(``negfb``), wires them together.

Notation, used throughout:

- ``t``: the phase, in [0, 1], shape (n_steps,); time is normalised per demonstration.
- ``x``: positions, shape (n_steps, n_dims), time first, in the scene's units.
- ``D = 1 + n_dims``: the dimension of the joint (t, x) space the GMMs live in, phase first.
- ``p+(x | t)``: the positive expert, learned from the demonstrations.
- ``f_i(t, x)``: the avoidance factor learned from the i-th failure.
- ``mu``: the mask, 0 in the cells that more than ``threshold`` percent of the
  demonstrations cross (protected), 1 elsewhere.
- ``pi*(x | t) = p+(x | t) prod_i f_i(t, x) / Z(t)``: the PoE policy.

The names a user needs are importable from here (``from negfb_control import PoE``: the
estimators in scikit-learn's conventions, :mod:`negfb_control.estimator`; or the policies
themselves, ``build_policy``);
they are loaded on first use, so that importing a light module such as
:mod:`negfb_control.errors` does not load scikit-learn.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from negfb_control._version import __version__

if TYPE_CHECKING:
    from negfb_control.data import DemoSet, Trajectory, load_demos
    from negfb_control.estimator import MoE, NegativeWeighting, NoFeedback, PoE
    from negfb_control.feedback import learn_until_success
    from negfb_control.interfaces import Outcome, Plan
    from negfb_control.policies import METHODS, PolicyConfig, build_policy
    from negfb_control.runs.config import ExperimentConfig
    from negfb_control.runs.execute import run_experiment
    from negfb_control.sampling import SampleConfig, SampleGenerator
    from negfb_control.scene import Scene, check_units, load_scene

#: Each public name and the module that defines it (the same names as ``__all__`` and the
#: imports for type checkers above; a test holds the three together).
_EXPORTS: dict[str, str] = {
    "Trajectory": "data",
    "DemoSet": "data",
    "load_demos": "data",
    "Scene": "scene",
    "load_scene": "scene",
    "check_units": "scene",
    "PoE": "estimator",
    "MoE": "estimator",
    "NegativeWeighting": "estimator",
    "NoFeedback": "estimator",
    "PolicyConfig": "policies",
    "build_policy": "policies",
    "METHODS": "policies",
    "SampleGenerator": "sampling",
    "SampleConfig": "sampling",
    "run_experiment": "runs.execute",
    "ExperimentConfig": "runs.config",
    "learn_until_success": "feedback",
    "Outcome": "interfaces",
    "Plan": "interfaces",
}

__all__ = [
    "Trajectory",
    "DemoSet",
    "load_demos",
    "Scene",
    "load_scene",
    "check_units",
    "PoE",
    "MoE",
    "NegativeWeighting",
    "NoFeedback",
    "PolicyConfig",
    "build_policy",
    "METHODS",
    "SampleGenerator",
    "SampleConfig",
    "run_experiment",
    "ExperimentConfig",
    "learn_until_success",
    "Outcome",
    "Plan",
    "__version__",
]


def __getattr__(name: str) -> Any:
    """Load a public name from its module on first use (PEP 562)."""
    if name not in _EXPORTS:
        raise AttributeError(f"module 'negfb_control' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"negfb_control.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """List the module's names, those not loaded yet included."""
    return sorted([*globals(), *_EXPORTS])
