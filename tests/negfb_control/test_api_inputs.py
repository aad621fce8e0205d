"""The Python API checks its inputs as scikit-learn's ``check_array`` does.

Each case below used to end in an internal error (an einsum, a comparison of a string with
an integer, a broadcast, IPOPT's option error, a swallowed NotImplementedError inside
CasADi) or, worse, in a NaN or a silently truncated result. Now: a ``ValueError`` (or a
``TypeError`` for a value of the wrong type) on one line naming the argument, and nothing
printed.
"""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone

from negfb_control import MoE, NegativeWeighting, NoFeedback, PoE, PolicyConfig
from negfb_control.data import MAX_ABS_POSITION
from negfb_control.policies import SettingError
from planners import optimise_density

T = np.linspace(0.0, 1.0, 30)
SMALL = {"n_components": 2, "n_cells": 16, "n_steps": 30, "random_state": 0}


def _demos(n_dims: int = 2, n: int = 4, scale: float = 1.0) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        x = np.zeros((len(T), n_dims))
        x[:, 0] = 10 * T
        x[:, 1:] = (1 if k % 2 else -1) * 2 * np.sin(np.pi * T)[:, None] + rng.normal(
            0, 0.05, (len(T), n_dims - 1)
        )
        out.append(scale * x)
    return out


@pytest.fixture(scope="module")
def poe() -> PoE:
    return PoE(**SMALL).fit(_demos())


def _one_line(exc: pytest.ExceptionInfo, *names: str) -> None:
    message = str(exc.value)
    assert message and "\n" not in message, message
    for name in names:
        assert name in message, message


def test_a_4d_fit_is_refused_naming_the_dimensions():
    # was: fit accepted it, then score failed inside an einsum ("fewer operands ...")
    with pytest.raises(ValueError) as exc:
        PoE(**SMALL).fit(_demos(4))
    _one_line(exc, "4 dimensions", "1 to 3")


def test_score_of_another_dimension_is_refused(poe):
    with pytest.raises(ValueError) as exc:
        poe.score(_demos(3))
    _one_line(exc, "3 dimensions", "fitted on 2")


def test_parameters_of_the_wrong_type_are_refused_at_fit_not_at_init():
    # was: TypeError "'>=' not supported between instances of 'str' and 'int'"
    est = PoE(n_components="8")
    assert clone(est).get_params()["n_components"] == "8"  # __init__ stores, as scikit-learn's
    for bad, name in (
        ({"n_components": "8"}, "n_components"),
        ({"n_components": 8.0}, "n_components"),
        ({"beta": True}, "beta"),
        ({"floor": "1e-6"}, "floor"),
        ({"random_state": -1}, "random_state"),
        ({"readout": 3}, "readout"),
    ):
        with pytest.raises((TypeError, ValueError)) as exc:
            PoE(**{**SMALL, **bad}).fit(_demos())
        _one_line(exc, name)
    with pytest.raises(TypeError):
        PoE(n_components="8").fit(_demos())


def test_policy_config_checks_reg_covar_and_max_iter():
    # was: scikit-learn's InvalidParameterError traceback from inside EM
    for bad in ({"reg_covar": -1.0}, {"max_iter": 0}, {"max_iter": 2.5}):
        with pytest.raises(SettingError) as exc:
            PolicyConfig(**bad)
        assert exc.value.setting == next(iter(bad))
    for cls in (PoE, MoE, NegativeWeighting, NoFeedback):
        with pytest.raises(ValueError, match="reg_covar"):
            cls(reg_covar=-1.0).fit(_demos())


@pytest.mark.parametrize("n", [0, -1])
def test_sample_needs_at_least_one_path(poe, n):
    # was: numpy's "need at least one array to stack"
    with pytest.raises(ValueError) as exc:
        poe.sample(n)
    _one_line(exc, "n_samples")


def test_sample_checks_its_type_seed_and_ends(poe):
    with pytest.raises(TypeError, match="n_samples"):
        poe.sample(2.0)
    with pytest.raises(ValueError, match="random_state"):
        poe.sample(1, random_state=-3)
    with pytest.raises(ValueError, match="start"):
        poe.sample(1, start=[np.nan, 0.0])
    with pytest.raises(ValueError, match="goal"):
        poe.sample(1, goal=[1.0, 2.0, 3.0])


def test_add_failure_of_another_dimension_or_with_nan_is_refused():
    # was: a broadcast error (3 columns on a 2-D policy), a LinAlgError or a silent NaN (NaN)
    est = PoE(**SMALL).fit(_demos())
    with pytest.raises(ValueError) as exc:
        est.add_failure(np.zeros((30, 3)))
    _one_line(exc, "path", "3 dimensions")
    path = _demos()[0].copy()
    path[5, 1] = np.nan
    with pytest.raises(ValueError) as exc:
        est.add_failure(path)
    _one_line(exc, "path", "NaN")
    with pytest.raises(ValueError, match="manual_range"):
        est.add_failure(_demos()[0], manual_range=(10, 5))
    assert est.n_failures_ == 0


def test_optimise_density_of_a_mixture_of_experts_is_refused_before_ipopt(capfd):
    # was: NotImplementedError swallowed inside CasADi, two tracebacks printed, status Invalid_Number_Detected
    moe = MoE(**SMALL).fit(_demos())
    with pytest.raises(TypeError) as exc:
        optimise_density(moe, [0.0, 0.0], [10.0, 0.0], n_knots=10)
    _one_line(exc, "grad_log_density", "closed form")
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err


class _WrongShape:
    def log_density(self, t, x):
        return np.zeros((len(t), 2))

    def grad_log_density(self, t, x):
        return np.zeros_like(x)


class _FailsLater:
    """A density that works for its first calls and then raises (as at a far iterate)."""

    def __init__(self) -> None:
        self.calls = 0

    def log_density(self, t, x):
        self.calls += 1
        if self.calls > 4:
            raise FloatingPointError("no value here")
        return -0.5 * np.sum(x**2, axis=1)

    def grad_log_density(self, t, x):
        return -x


def test_optimise_density_of_a_density_of_the_wrong_shape_is_refused():
    with pytest.raises(ValueError) as exc:
        optimise_density(_WrongShape(), [0.0, 0.0], [10.0, 0.0], n_knots=10)
    _one_line(exc, "density.log_density", "shape (10, 2)")


def test_a_density_that_fails_during_the_solve_is_a_failed_result_naming_it(capfd):
    result = optimise_density(_FailsLater(), [0.0, 0.0], [10.0, 0.0], n_knots=10)
    assert not result.success and result.status.startswith("error: density: FloatingPointError")
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err


def test_optimise_density_checks_its_ends_and_parameters(poe, capfd):
    # was: start=[nan, 0] returned a NaN path; max_iter=-5 printed IPOPT's option error
    cases = [
        ({"start": [np.nan, 0.0]}, ValueError, "start"),
        ({"max_iter": -5}, ValueError, "max_iter"),
        ({"goal": [10.0, 0.0, 0.0]}, ValueError, "goal"),
        ({"start": [0.0, 0.0, 0.0], "goal": [1.0, 0.0, 0.0]}, ValueError, "fitted on 2"),
        ({"n_knots": 2}, ValueError, "n_knots"),
        ({"n_knots": 10.0}, TypeError, "n_knots"),
        ({"tol": 0.0}, ValueError, "tol"),
        ({"smoothness": -1.0}, ValueError, "smoothness"),
        ({"scale": np.inf}, ValueError, "scale"),
        ({"x_init": np.zeros((9, 2))}, ValueError, "x_init"),
        ({"start": [1j, 0.0]}, TypeError, "start"),
    ]
    for change, kind, name in cases:
        kwargs = {"start": [0.0, 0.0], "goal": [10.0, 0.0], "n_knots": 10, **change}
        with pytest.raises(kind) as exc:
            optimise_density(poe, **kwargs)
        _one_line(exc, name)
    out, err = capfd.readouterr()
    assert "max_iter" not in out + err  # IPOPT was never reached


def test_demonstrations_beyond_the_loaders_cap_are_refused():
    # was: a NaN score at 1e160, no error; the cap is the file loaders' own constant
    with pytest.raises(ValueError) as exc:
        PoE(**SMALL).fit(_demos(scale=MAX_ABS_POSITION))
    _one_line(exc, f"{MAX_ABS_POSITION:g}")
    fitted = PoE(**SMALL).fit(_demos())
    with pytest.raises(ValueError):
        fitted.score(_demos(scale=MAX_ABS_POSITION))
    with pytest.raises(ValueError):
        fitted.log_density(T, np.full((len(T), 2), 2 * MAX_ABS_POSITION))


def test_demonstrations_just_inside_the_cap_give_a_finite_score():
    scale = MAX_ABS_POSITION / 100.0
    est = PoE(**SMALL).fit(_demos(scale=scale))
    assert np.isfinite(est.score(_demos(scale=scale)))


def test_complex_input_is_a_type_error_everywhere(poe):
    # was: the imaginary part dropped with a ComplexWarning, and a result
    complex_demos = [x + 1j for x in _demos()]
    calls = [
        lambda: PoE(**SMALL).fit(complex_demos),
        lambda: poe.score(complex_demos),
        lambda: poe.log_density(T, _demos()[0] + 0j),
        lambda: poe.log_density(T + 0j, _demos()[0]),
        lambda: poe.add_failure(complex_demos[0]),
        lambda: poe.sample(1, start=[0j, 0.0]),
        lambda: PoE(**SMALL).fit([(4.0 * T + 0j, x) for x in _demos()]),
    ]
    for call in calls:
        with pytest.raises(TypeError, match="complex"):
            call()


def test_log_density_checks_phases_and_positions(poe):
    for t, x, name in (
        (T * 2, _demos()[0], "t"),
        (T, np.where(T[:, None] > 0.5, np.inf, _demos()[0]), "x"),
        (np.array(["a"] * len(T)), _demos()[0], "t"),
    ):
        with pytest.raises((ValueError, TypeError)) as exc:
            poe.log_density(t, x)
        _one_line(exc, name)


def test_demonstrations_that_are_not_arrays_of_numbers_are_refused():
    for demos, kind in (
        (None, TypeError),
        ("abc", TypeError),
        (3, TypeError),
        ([], ValueError),
        ([np.zeros((30, 2), bool)], TypeError),
        ([[[0.0, 1.0], [1.0]]], ValueError),
        ([np.zeros((1, 2))], ValueError),
        (np.zeros(5), ValueError),
        ([np.array([["a", "b"]] * 30)], TypeError),
    ):
        with pytest.raises(kind) as exc:
            PoE(**SMALL).fit(demos)
        assert "\n" not in str(exc.value)


def test_a_grid_over_the_memory_budget_is_refused_at_fit():
    with pytest.raises(ValueError, match="n_cells"):
        PoE(n_cells=100_000).fit(_demos())
    with pytest.raises(ValueError, match="mask_cells"):
        PoE(mask_cells=10**6).fit(_demos())
