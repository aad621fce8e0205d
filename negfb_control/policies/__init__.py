"""Policies over the discretised space, one module per method, and their registry.

Every method satisfies :class:`negfb_control.interfaces.Policy` (``times``, ``grid``,
``density_grid`` normalised per phase, ``add_failure``, ``version``, ``view``, ``nbytes``,
``state``) and shares one positive expert (:mod:`negfb_control.policies.base`), so the
methods differ only in how a failure enters:

- :mod:`~negfb_control.policies.poe` (``poe``): pi* = p+ prod_i f_i / Z, the paper's
  product of experts, parameters only;
- :mod:`~negfb_control.policies.moe` (``moe``): a weighted sum on the grid, the mixture
  of experts;
- :mod:`~negfb_control.policies.nw` (``nw``): every demonstration and failure kept and
  refitted by signed weighted EM, negative weighting;
- :mod:`~negfb_control.policies.none` (``none``): p+ alone, no feedback;
- :mod:`~negfb_control.policies.tlfsd` (``tlfsd``): the success and failure models of
  Hertel & Ahmadzadeh (2021) and their pull-and-push cost.

Each class has its own ``from_demos`` (what it fits from the demonstrations) and
``from_state`` (what it restores from its arrays); :data:`POLICIES` names them, and
:func:`build_policy` and :func:`restore_policy` look a method up there and nowhere else.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet
from negfb_control.experts import PositiveExpert
from negfb_control.gmm import GMM
from negfb_control.masks import Mask
from negfb_control.policies.base import GridPolicy, normalise_rows
from negfb_control.policies.moe import MoEPolicy
from negfb_control.policies.none import NoFeedbackPolicy
from negfb_control.policies.nw import NW_EM_STEPS, NegativeWeightingPolicy
from negfb_control.policies.poe import PoEPolicy
from negfb_control.policies.tlfsd import TLFSDPolicy
from negfb_control.settings import METHODS, PolicyConfig, SettingError, SettingTypeError
from negfb_control.space import Grid

__all__ = [
    "PolicyConfig",
    "SettingError",
    "SettingTypeError",
    "METHODS",
    "POLICIES",
    "NW_EM_STEPS",
    "build_policy",
    "policy_class",
    "PoEPolicy",
    "MoEPolicy",
    "NegativeWeightingPolicy",
    "NoFeedbackPolicy",
    "TLFSDPolicy",
    "GridPolicy",
    "normalise_rows",
    "restore_policy",
]

#: Every method's class by its name, in the order of :data:`METHODS`: the one registry.
POLICIES: dict[str, type[GridPolicy]] = {
    cls.method: cls
    for cls in (PoEPolicy, MoEPolicy, NegativeWeightingPolicy, NoFeedbackPolicy, TLFSDPolicy)
}


def policy_class(method: str) -> type[GridPolicy]:
    """The class of ``method`` (one of :data:`METHODS`); a ``ValueError`` names the others."""
    if method not in POLICIES:
        raise ValueError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    return POLICIES[method]


def build_policy(
    method: str,
    demos: DemoSet,
    config: PolicyConfig | None = None,
    random_state: int | np.random.Generator | None = 0,
) -> GridPolicy:
    """Fit ``method``'s policy to ``demos``: its class's ``from_demos``.

    Parameters
    ----------
    method
        One of :data:`METHODS`.
    demos
        The positive demonstrations (never stored by PoE, MoE or no feedback).
    config
        The policy's settings (default ``PolicyConfig()``).
    random_state
        Seed of the positive expert's EM (and of negative weighting's and TLFSD's refits).

    Returns
    -------
    GridPolicy
        A policy satisfying :class:`negfb_control.interfaces.Policy`.
    """
    return policy_class(method).from_demos(demos, config, random_state)


def restore_policy(method: str, config: PolicyConfig, arrays: dict[str, NDArray]) -> GridPolicy:
    """Rebuild a policy from ``state()`` arrays (see ``negfb_control.persist``)."""
    cls = policy_class(method)
    positive = PositiveExpert(
        GMM.from_arrays(arrays, "positive_"),
        config.readout,
        np.asarray(arrays["positive_scale"], float),
    )
    grid = Grid(
        np.asarray(arrays["grid_lower"], float),
        np.asarray(arrays["grid_upper"], float),
        int(arrays["grid_n"]),
    )
    mask = Mask.from_arrays(arrays, grid, config.threshold) if "mask_bits" in arrays else None
    policy = cls.from_state(positive, grid, mask, config, arrays)
    policy.n_failures = int(arrays["n_failures"])
    return policy
