"""A user's own density, optimised: closed-form densities whose optimum is known."""

from __future__ import annotations

import numpy as np
import pytest

from planners import optimise_density

SIGMA2 = 0.04


def _curve(t: np.ndarray, sign: float) -> np.ndarray:
    return np.column_stack([10 * t, sign * 2 * np.sin(np.pi * t)])


class Tube:
    """A Gaussian tube of variance SIGMA2 around one curve."""

    def __init__(self, sign: float = 1.0) -> None:
        self.sign = sign

    def log_density(self, t, x):
        return -0.5 * np.sum((x - _curve(t, self.sign)) ** 2, axis=1) / SIGMA2

    def grad_log_density(self, t, x):
        return -(x - _curve(t, self.sign)) / SIGMA2


class TwoTubes:
    """Over and under: an ambiguous density with two optima, symmetric about the straight line."""

    def log_density(self, t, x):
        return np.logaddexp(Tube(1).log_density(t, x), Tube(-1).log_density(t, x))

    def grad_log_density(self, t, x):
        a, b = Tube(1).log_density(t, x), Tube(-1).log_density(t, x)
        w = np.exp(a - np.logaddexp(a, b))[:, None]
        return w * Tube(1).grad_log_density(t, x) + (1 - w) * Tube(-1).grad_log_density(t, x)


def test_the_optimum_of_a_gaussian_tube_is_its_curve():
    result = optimise_density(
        Tube(), [0.0, 0.0], [10.0, 0.0], n_knots=40, smoothness=1e-6, random_state=0
    )
    assert result.success, result.status
    np.testing.assert_allclose(result.x, _curve(result.t, 1.0), atol=1e-3)
    np.testing.assert_array_equal(result.x[[0, -1]], [[0.0, 0.0], [10.0, 0.0]])


def test_smoothness_pulls_the_path_straighter():
    loose = optimise_density(
        Tube(), [0.0, 0.0], [10.0, 0.0], n_knots=40, smoothness=1e-6, random_state=0
    )
    stiff = optimise_density(
        Tube(), [0.0, 0.0], [10.0, 0.0], n_knots=40, smoothness=1.0, random_state=0
    )
    assert stiff.success and np.abs(stiff.x[:, 1]).max() < np.abs(loose.x[:, 1]).max() - 0.1


@pytest.mark.parametrize("seed", range(6))
def test_two_gaussians_each_seed_ends_on_one_of_them(seed):
    result = optimise_density(
        TwoTubes(), [0.0, 0.0], [10.0, 0.0], n_knots=40, smoothness=1e-6, random_state=seed
    )
    assert result.success, result.status
    sign = np.sign(result.x[20, 1])
    apart = 4 * np.sin(np.pi * result.t) > 6 * np.sqrt(
        SIGMA2
    )  # near the ends the two tubes merge into one
    np.testing.assert_allclose(result.x[apart], _curve(result.t[apart], sign), atol=1e-3)


def test_different_seeds_find_both_modes():
    signs = {
        np.sign(
            optimise_density(
                TwoTubes(), [0.0, 0.0], [10.0, 0.0], n_knots=30, smoothness=1e-6, random_state=s
            ).x[15, 1]
        )
        for s in range(8)
    }
    assert signs == {-1.0, 1.0}


def test_an_initial_guess_picks_the_mode():
    t = np.linspace(0, 1, 30)
    result = optimise_density(
        TwoTubes(), [0.0, 0.0], [10.0, 0.0], n_knots=30, smoothness=1e-6, x_init=_curve(t, -0.2)
    )
    assert result.x[15, 1] < -1.9
