"""The estimators: scikit-learn's conventions, the inputs they take, and a density whose
gradient is right everywhere, near a failure included."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.utils.estimator_checks import (
    check_get_params_invariance,
    check_no_attributes_set_in_init,
    check_parameters_default_constructible,
    check_set_params,
)

from negfb_control import (
    MoE,
    NegativeWeighting,
    NoFeedback,
    PoE,
    PolicyConfig,
    Trajectory,
    build_policy,
)
from negfb_control.data import DemoSet

T = np.linspace(0.0, 1.0, 60)
ESTIMATORS = (PoE, MoE, NegativeWeighting, NoFeedback)


def _demos(n_dims: int = 2, n: int = 6, seed: int = 0) -> list[np.ndarray]:
    """Two behaviours, over and under, from (0, 0) to (10, 0) (and z = 0 in 3-D)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        x = np.zeros((len(T), n_dims))
        x[:, 0] = 10 * T
        x[:, 1] = (1 if k % 2 else -1) * 2 * np.sin(np.pi * T) + rng.normal(0, 0.05, len(T))
        if n_dims == 3:
            x[:, 2] = 0.5 * np.sin(np.pi * T) + rng.normal(0, 0.05, len(T))
        x[0], x[-1] = x[0] * 0, np.r_[10.0, np.zeros(n_dims - 1)]
        out.append(x)
    return out


def _mean_path(n_dims: int = 2, t: np.ndarray = T) -> np.ndarray:
    """The demonstrations' average, which runs between the two behaviours."""
    x = np.column_stack([10 * t, np.zeros((len(t), n_dims - 1))])
    if n_dims == 3:
        x[:, 2] = 0.5 * np.sin(np.pi * t)
    return x


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_scikit_learn_conventions(cls):
    name = cls.__name__
    check_parameters_default_constructible(name, cls())
    check_no_attributes_set_in_init(name, cls())
    check_get_params_invariance(name, cls())
    check_set_params(name, cls())
    est = cls(n_components=4, random_state=3)
    assert clone(est).get_params() == est.get_params()
    assert est.set_params(n_components=5) is est and est.get_params()["n_components"] == 5
    assert not [k for k in vars(est) if k.endswith("_")]
    for call in (
        lambda: est.sample(),
        lambda: est.log_density(T, _mean_path()),
        lambda: est.add_failure(_mean_path()),
        lambda: est.score(_demos()),
    ):
        with pytest.raises(NotFittedError):
            call()
    assert est.fit(_demos()) is est
    assert est.policy_.method == est._method and est.n_dims_ == 2 and est.n_failures_ == 0
    assert not [k for k in vars(clone(est)) if k.endswith("_")]


def test_each_estimator_lists_only_its_own_parameters():
    assert "moe_weight" in MoE().get_params() and "moe_weight" not in PoE().get_params()
    assert (
        "nw_weight" in NegativeWeighting().get_params()
        and "beta" not in NegativeWeighting().get_params()
    )
    assert "threshold" not in NoFeedback().get_params()


def test_bad_parameters_are_refused_at_fit():
    with pytest.raises(ValueError, match="threshold"):
        PoE(threshold=150).fit(_demos())
    with pytest.raises(ValueError, match="floor"):
        PoE(floor=0.0).fit(_demos())


def test_the_estimator_is_build_policy():
    demos = _demos()
    est = PoE(threshold=40.0, random_state=0).fit(demos)
    policy = build_policy(
        "poe", DemoSet(tuple(Trajectory(T, x) for x in demos)), PolicyConfig(threshold=40.0), 0
    )
    np.testing.assert_array_equal(est.policy_.density_grid(), policy.density_grid())


def test_every_form_of_demonstrations_gives_the_same_policy():
    demos = _demos()
    seconds = 4.0 * T  # a power of two: the same phases exactly
    forms = [
        demos,
        np.stack(demos),
        [(seconds, x) for x in demos],
        DemoSet(tuple(Trajectory(T, x) for x in demos)),
    ]
    grids = [PoE(random_state=0).fit(f).policy_.density_grid() for f in forms]
    for g in grids[1:]:
        np.testing.assert_array_equal(g, grids[0])


def test_one_seed_name_and_reproducible_draws():
    est = PoE(random_state=1).fit(_demos())
    a, b = est.sample(3), est.sample(3)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (3, 100, 2)
    assert not np.array_equal(est.sample(1, random_state=2), est.sample(1, random_state=3))
    np.testing.assert_allclose(a[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(a[:, -1], [[10.0, 0.0]] * 3, atol=1e-12)


def _fitted_with_failures(n_dims: int = 2, readout: str = "moment") -> PoE:
    # in 3-D the two behaviours share most cells, so the mask would protect most of the failure
    est = PoE(readout=readout, selection="mask" if n_dims == 2 else "none", random_state=0).fit(
        _demos(n_dims)
    )
    mean = _mean_path(n_dims)
    est.add_failure(mean)
    est.add_failure(mean + np.r_[0.0, 0.4, np.zeros(n_dims - 2)] * np.sin(np.pi * T)[:, None])
    assert len(est.policy_.factors) == 2
    return est


def _central_differences(est, t, x, h):
    fd = np.empty_like(x)
    for j in range(x.shape[1]):
        e = np.zeros(x.shape[1])
        e[j] = h
        fd[:, j] = (est.log_density(t, x + e) - est.log_density(t, x - e)) / (2 * h)
    return fd


def _smooth_there(est, t, x, h):
    """Points whose finite differences stay in one mask cell and off the kink of every clipped factor."""
    view = est.policy_.view()
    keep = np.ones(len(t), bool)
    for j in range(x.shape[1]):
        e = np.zeros(x.shape[1])
        e[j] = h
        keep &= (view.mu(x + e) == view.mu(x)) & (view.mu(x - e) == view.mu(x))
    for expert in view.factors:
        for n in range(len(t)):
            ratio = np.exp(expert.log_pdf(t[n : n + 1], x[n : n + 1])[0, 0] - np.log(expert.peak))
            keep[n] &= abs(1.0 - expert.beta * view.mu(x[n : n + 1])[0] * ratio) > 1e-3
    return keep


@pytest.mark.parametrize(("n_dims", "readout"), [(2, "moment"), (2, "mixture"), (3, "moment")])
def test_the_gradient_is_the_central_difference_everywhere(n_dims, readout):
    est = _fitted_with_failures(n_dims, readout)
    rng = np.random.default_rng(5)
    n = 300
    t = rng.uniform(0.02, 0.98, n)
    x = _mean_path(n_dims)[np.clip((t * 59).astype(int), 0, 59)] + rng.normal(0, 1.5, (n, n_dims))
    # and points near the failures, where a factor is close to 0
    near_t = rng.uniform(0.2, 0.8, n)
    spread = [0.0, 0.3, 0.02][
        :n_dims
    ]  # about the demonstrations' own spread per axis (z varies little)
    near = _mean_path(n_dims, near_t) + rng.normal(0, 1, (n, n_dims)) * spread
    t, x = np.r_[t, near_t], np.vstack([x, near])
    factors = np.array(
        [
            [
                e.factor(t[k : k + 1], x[k : k + 1], est.policy_.view().mu(x[k : k + 1]))[0, 0]
                for k in range(len(t))
            ]
            for e in est.policy_.factors
        ]
    )
    assert (
        np.sum((factors.min(axis=0) > 1e-4) & (factors.min(axis=0) < 0.2)) >= 20
    )  # near a failure indeed
    h = 1e-6
    keep = _smooth_there(est, t, x, h)
    assert keep.mean() > 0.8
    g = est.grad_log_density(t, x)
    assert g.shape == x.shape and np.all(np.isfinite(g))
    fd = _central_differences(est, t[keep], x[keep], h)
    np.testing.assert_allclose(g[keep], fd, rtol=1e-4, atol=1e-5 * np.abs(fd).max())


@pytest.mark.parametrize("cls", [NegativeWeighting, NoFeedback])
def test_the_gradient_of_the_other_closed_forms(cls):
    est = cls(random_state=0).fit(_demos())
    est.add_failure(_mean_path())
    rng = np.random.default_rng(2)
    t = rng.uniform(0.02, 0.98, 200)
    x = np.column_stack([10 * t, rng.normal(0, 2.0, 200)])
    np.testing.assert_allclose(
        est.grad_log_density(t, x), _central_differences(est, t, x, 1e-6), rtol=1e-4, atol=1e-6
    )


def test_the_log_density_is_finite_where_a_factor_is_zero_and_far_away():
    # no mask (the blurred mask is below 1 everywhere, so a factor under it never reaches 0)
    est = PoE(selection="none", random_state=0).fit(_demos())
    est.add_failure(_mean_path())
    view = est.policy_.view()
    # where a factor peaks it is exactly 0: at its components' means, or at a sample of its failure
    z = np.vstack([np.column_stack([T, _mean_path()])] + [e.gmm.means for e in view.factors])
    f = np.prod(
        [e.factor(z[:, 0], z[:, 1:], view.mu(z[:, 1:])).diagonal() for e in view.factors], axis=0
    )
    t, x = z[f == 0.0, 0], z[f == 0.0, 1:]
    assert len(t) >= 1
    far = np.array([[1e6, -1e6]] * len(t))
    for pts in (x, far):
        value, grad = est.log_density(t, pts), est.grad_log_density(t, pts)
        assert np.all(np.isfinite(value)) and np.all(np.isfinite(grad))
    floor = est.log_density(t, far)
    np.testing.assert_allclose(
        est.log_density(t, x), floor, rtol=1e-9
    )  # the floor, and nothing less


def test_paired_points_are_the_diagonal_of_the_grid_policys_outer_product():
    est = NoFeedback(random_state=0).fit(_demos())
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 1, 30)
    x = np.column_stack([10 * t, rng.normal(0, 1.0, 30)])
    outer = est.policy_.positive.log_density(t, x).diagonal()
    cov = est.policy_.positive.conditional(t).covariances[
        :, 0
    ]  # moment readout: one Gaussian, peak at its mean
    log_peak = -0.5 * (2 * np.log(2 * np.pi) + np.linalg.slogdet(cov)[1])
    np.testing.assert_allclose(
        est.log_density(t, x), np.logaddexp(outer, np.log(1e-6) + log_peak), atol=1e-9
    )
    assert (
        np.sum(outer < np.log(1e-6) + log_peak) >= 1
    )  # the floor is met, and it is what the docstring says


def test_the_product_is_normalised_over_x():
    """The integral of pi* = p+ prod f / Z over x is E_{p+}[prod f] / Z: 1, by Monte Carlo."""
    est = _fitted_with_failures()
    view = est.policy_.view()
    rng = np.random.default_rng(0)
    for t in (0.3, 0.5, 0.7):
        cm = view.positive.conditional(np.array([t]))
        x = rng.multivariate_normal(cm.means[0, 0], cm.covariances[0, 0], 20000)
        product = np.prod([e.factor(np.array([t]), x, view.mu(x))[0] for e in view.factors], axis=0)
        assert product.mean() < 0.9  # the factors do take mass away
        log_z = est._log_normaliser(np.array([t]))[0]
        assert abs(product.mean() / np.exp(log_z) - 1.0) < 0.05


def test_score_rises_for_the_demonstrations_it_was_fitted_to():
    est = PoE(random_state=0).fit(_demos())
    others = [x + np.r_[0.0, 3.0] for x in _demos(seed=1)]
    assert est.score(_demos()) > est.score(others)


def test_mixture_of_experts_has_a_grid_density_but_no_gradient():
    est = MoE(random_state=0).fit(_demos())
    est.add_failure(_mean_path())
    value = est.log_density(T, _mean_path())
    assert value.shape == (len(T),) and np.all(np.isfinite(value))
    with pytest.raises(NotImplementedError, match="grid"):
        est.grad_log_density(T, _mean_path())


def test_paired_shapes_are_checked():
    est = PoE(random_state=0).fit(_demos())
    with pytest.raises(ValueError, match="shape"):
        est.log_density(T, _mean_path()[:10])
