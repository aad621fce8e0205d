"""The estimators' defaults are the policies': scikit-learn wants every default written in
``__init__``'s signature, so the two copies are kept equal here rather than derived."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from negfb_control.estimator import MoE, NegativeWeighting, NoFeedback, PoE
from negfb_control.settings import PolicyConfig

POLICY_DEFAULTS = {f.name: f.default for f in dataclasses.fields(PolicyConfig)}


@pytest.mark.parametrize("estimator", [PoE, MoE, NegativeWeighting, NoFeedback])
def test_every_policy_setting_of_an_estimator_defaults_to_the_policys_default(estimator):
    shared = 0
    for name, parameter in inspect.signature(estimator.__init__).parameters.items():
        if name in POLICY_DEFAULTS:
            assert parameter.default == POLICY_DEFAULTS[name], (estimator.__name__, name)
            shared += 1
    assert shared >= 6  # n_components, readout, n_steps, n_cells, margin, max_iter, ...
