"""The demonstrations a trial learns from: a draw from the pool, a function of (seed, trial).

A trial draws ``n_demos`` demonstrations without replacement, balanced by label where
labels exist (the learner never sees them), and the seed its policy is fitted with, both
from ``numpy.random.default_rng([seed, trial])``: so a trial can run in any order, in
parallel, or be drawn again from its run's settings (the report's trial plot does).
"""

from __future__ import annotations

import numpy as np

from negfb_control.data import DemoSet
from negfb_control.errors import InputError
from negfb_control.runs.config import ExperimentConfig

__all__ = ["draw_demos", "balance_note", "trial_draw"]


def draw_demos(pool: DemoSet, n_demos: int, rng: np.random.Generator) -> DemoSet:
    """``n_demos`` demonstrations without replacement, as balanced across labels as possible."""
    if n_demos > len(pool):
        raise InputError(
            pool.source,
            None,
            f"holds {len(pool)} demonstrations, fewer than the {n_demos} asked for",
        )
    labels = pool.labels
    if all(lab is None for lab in labels):
        return pool.subset(rng.choice(len(pool), n_demos, replace=False))
    groups: dict[str, list[int]] = {}
    for i, lab in enumerate(labels):
        groups.setdefault(str(lab), []).append(i)
    order = [sorted(groups)[j] for j in rng.permutation(len(groups))]
    remaining = {g: list(rng.permutation(groups[g])) for g in order}
    picked: list[int] = []
    while len(picked) < n_demos:
        for g in order:
            if remaining[g] and len(picked) < n_demos:
                picked.append(int(remaining[g].pop()))
    return pool.subset(sorted(picked))


def balance_note(pool: DemoSet, n_demos: int) -> str | None:
    """Why a draw of ``n_demos`` from ``pool`` cannot be balanced across labels, or None if it can.

    :func:`draw_demos` takes the labels in turn; that is balanced when every label can give
    its share. Not so when the pool has no labels (the draw is uniform), only one label, or
    a label with fewer demonstrations than its share. Drawing the whole pool is never a
    subsample, so it is always None then.
    """
    if n_demos >= len(pool):
        return None
    labels = [str(lab) for lab in pool.labels if lab is not None]
    if len(labels) < len(pool):
        return (
            f"{pool.source}: not every demonstration has a label, so each trial draws {n_demos} of its "
            f"{len(pool)} at random, not balanced across behaviours"
        )
    counts = {lab: labels.count(lab) for lab in sorted(set(labels))}
    if len(counts) == 1:
        return (
            f"{pool.source}: every demonstration has the label {next(iter(counts))!r}, so each trial draws "
            f"{n_demos} of its {len(pool)} from that one behaviour"
        )
    share = n_demos // len(counts)
    short_of = [f"{lab} ({n})" for lab, n in counts.items() if n < share]
    if short_of:
        return (
            f"{pool.source}: each of its {len(counts)} labels would give {share} of the {n_demos} demonstrations "
            f"per trial, but {', '.join(short_of)} hold fewer; the others make up the rest"
        )
    return None


def trial_draw(config: ExperimentConfig, pool: DemoSet, trial: int) -> tuple[DemoSet, int]:
    """A trial's demonstrations and the seed its policy is fitted with: a function of (seed, trial)."""
    rng = np.random.default_rng([config.seed, trial])
    demos = draw_demos(pool, config.n_demos, rng)
    return demos, int(rng.integers(2**31 - 1))
