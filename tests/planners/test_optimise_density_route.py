"""optimise_density's two routes: an estimator's closed form (exact Hessian) and a user's callback.

The closed form must be the estimator's own density, term for term (the floor, the
normaliser Z(t), the blurred mask), so that the fast route optimises the same cost as the
callback route; the paths both routes find are compared for quality, not for equal floats.
"""

from __future__ import annotations

import numpy as np
import pytest

from negfb_control import NegativeWeighting, NoFeedback, PoE
from planners import optimise_density
from planners.api import _ClosedForm
from planners.cartesian import knot_times

T = np.linspace(0.0, 1.0, 40)
SMALL = {"n_components": 4, "n_cells": 24, "n_steps": 40, "threshold": 10.0, "random_state": 0}
ENDS = {"start": [0.0, 0.0], "goal": [10.0, 0.0]}


def _demos() -> list[np.ndarray]:
    """The quickstart's: over and under a disk at (5, 0), their average through it."""
    rng = np.random.default_rng(0)
    out = []
    for k in range(4):
        x = np.column_stack(
            [
                10 * T,
                (1 if k % 2 == 0 else -1) * 2.5 * np.sin(np.pi * T) + rng.normal(0, 0.05, len(T)),
            ]
        )
        x[0], x[-1] = (0.0, 0.0), (10.0, 0.0)
        out.append(x)
    return out


@pytest.fixture(scope="module")
def poe() -> PoE:
    demos = _demos()
    est = PoE(**SMALL).fit(demos)
    return est.add_failure(np.mean(demos, axis=0))  # one factor and its mask


class _Callback:
    """The estimator's density behind a user's class: the same numbers, the callback route."""

    def __init__(self, est: PoE) -> None:
        self.est = est

    def log_density(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        return self.est.log_density(t, x)

    def grad_log_density(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        return self.est.grad_log_density(t, x)


class _Tilted(PoE):
    """A subclass that redefines the density: it must be optimised as it says, by callback."""

    def log_density(self, t, x):  # noqa: ANN001, ANN201
        return super().log_density(t, x) + 0.1 * np.asarray(x)[:, 1]

    def grad_log_density(self, t, x):  # noqa: ANN001, ANN201
        g = super().grad_log_density(t, x)
        g[:, 1] += 0.1
        return g


def test_the_closed_form_is_the_estimators_log_density(poe):
    demos = _demos()
    estimators = [
        poe,
        NegativeWeighting(**{k: v for k, v in SMALL.items() if k != "threshold"}).fit(demos),
        NoFeedback(**{k: v for k, v in SMALL.items() if k not in ("threshold",)}).fit(demos),
    ]
    estimators[1].add_failure(np.mean(demos, axis=0))
    t = knot_times(25)
    rng = np.random.default_rng(3)
    # points on the demonstrations' band, across the failure's mask edge and far out (where the floor rules)
    x = np.column_stack([10 * t + rng.normal(0, 0.5, len(t)), rng.uniform(-6.0, 6.0, len(t))])
    for est in estimators:
        form = est.knot_density(t)
        assert form is not None, type(est).__name__
        got = _ClosedForm(form, t).log_density(x)
        # the closed form's Cholesky factors carry a 1e-12 relative jitter: agreement to ~1e-9
        np.testing.assert_allclose(
            got, est.log_density(t, x), rtol=1e-7, atol=1e-8, err_msg=type(est).__name__
        )


def test_an_estimator_takes_the_closed_form_and_a_users_density_the_callback(poe):
    assert optimise_density(poe, **ENDS, n_knots=12, max_iter=5).stats["route"] == "closed-form"
    assert (
        optimise_density(_Callback(poe), **ENDS, n_knots=12, max_iter=5).stats["route"]
        == "callback"
    )
    tilted = _Tilted(**SMALL).fit(_demos())
    assert tilted.knot_density(knot_times(12)) is None
    assert optimise_density(tilted, **ENDS, n_knots=12, max_iter=5).stats["route"] == "callback"
    assert (
        PoE(**SMALL).knot_density(knot_times(12)) is None
    )  # not fitted: the callback route says so (NotFittedError)


def test_the_closed_form_cost_is_the_callback_routes_cost_at_its_path(poe):
    n, smoothness = 30, 1e-3
    result = optimise_density(poe, **ENDS, n_knots=n, smoothness=smoothness, random_state=1)
    assert result.success, result.status
    x, t = result.x, result.t
    length = 10.0  # the start-to-goal distance, the default scale
    D = (n - 1) ** 2 * (x[2:] - 2 * x[1:-1] + x[:-2])
    expected = -np.sum(poe.log_density(t, x)) / n + smoothness * np.sum((D / length) ** 2) / n
    assert result.cost == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_both_routes_find_paths_of_the_same_quality(poe):
    # The same cost J, two solvers (exact Hessian vs L-BFGS), both stopped at a small KKT
    # error from the same seeded guess: at the same local minimum the mean log density per
    # knot may differ by what a stop at tol (or at acceptable_tol, 1e-4) leaves, far below
    # 1e-2 nats (1 % in density); a different, worse mode would differ by more than a nat.
    kwargs = {**ENDS, "n_knots": 30, "random_state": 2, "max_iter": 1000}
    fast = optimise_density(poe, **kwargs)
    slow = optimise_density(_Callback(poe), **kwargs)
    assert fast.success and slow.success, (fast.status, slow.status)
    quality = [float(np.mean(poe.log_density(r.t, r.x))) for r in (fast, slow)]
    assert quality[0] >= quality[1] - 1e-2, quality
    assert fast.cost <= slow.cost + 1e-3, (fast.cost, slow.cost)


def test_a_replan_reuses_the_built_solver_and_gives_the_same_path(poe):
    kwargs = {**ENDS, "n_knots": 20, "random_state": 4}
    first = optimise_density(poe, **kwargs)
    again = optimise_density(poe, **kwargs)
    assert again.stats["solver_cached"]
    np.testing.assert_allclose(again.x, first.x, atol=1e-9)


def test_the_closed_form_after_a_new_failure_is_the_new_density(poe):
    est = PoE(**SMALL).fit(_demos())
    before = optimise_density(est, **ENDS, n_knots=20, random_state=0)
    est.add_failure(before.x)
    t = knot_times(20)
    x = before.x
    np.testing.assert_allclose(
        _ClosedForm(est.knot_density(t), t).log_density(x),
        est.log_density(t, x),
        rtol=1e-7,
        atol=1e-8,
    )
