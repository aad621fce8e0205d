"""The ambiguity warning: bimodal demonstrations are flagged where they split, one behaviour is not."""

from __future__ import annotations

import numpy as np

from negfb_control.ambiguity import ambiguity_profile, flag_segments
from negfb_control.data import DemoSet
from negfb_control.policies import build_policy
from tests.conftest import ambiguous_demos


def _profile(demos: DemoSet):  # noqa: ANN202
    gmm = build_policy("none", demos, None, 0).positive.gmm
    return ambiguity_profile(gmm, np.linspace(0, 1, 100))


def test_two_behaviours_are_flagged_where_they_split(rng):
    profile = _profile(ambiguous_demos(rng, 3))
    segments = flag_segments(profile, 0.25, min_separation=0.5)
    assert segments, "the split is not flagged"
    flagged = np.zeros(100, bool)
    for a, b in segments:
        flagged[a:b] = True
    assert flagged[30:70].all()  # the middle, where over and under are 4 apart
    assert not flagged[:3].any() and not flagged[-3:].any()  # start and goal are shared
    assert np.abs(profile.mean[50, 1]) < 0.5  # and the mean indeed runs through the middle


def test_one_behaviour_is_not_flagged(rng):
    over = ambiguous_demos(rng, 3)
    only_over = DemoSet(tuple(d for d in over.demos if d.label == "over"))
    assert flag_segments(_profile(only_over), 0.25, min_separation=0.5) == []
