"""Estimators in scikit-learn's conventions: ``PoE(n_components=8).fit(demos)``.

One class per method, as scikit-learn has one per model: each lists only the parameters
that act in it (``moe_weight`` only in :class:`MoE`, ``nw_weight`` only in
:class:`NegativeWeighting`, no mask settings in :class:`NoFeedback`), so ``get_params``,
``clone`` and grid searches see exactly what matters, and the class says which method it
is. They wrap :func:`negfb_control.policies.build_policy` and give the same policy (the
same numbers) for the same settings; ``policy_`` is that policy, for the planners
(``planners.api.optimise_path``) and the feedback loop.

The conventions: ``__init__`` stores its parameters and nothing else; ``fit`` checks them,
learns, sets the attributes ending in ``_`` and returns ``self``; a method that needs them
before ``fit`` raises ``sklearn.exceptions.NotFittedError``; one seed, ``random_state``.

Inputs are checked as scikit-learn's ``check_array`` checks them, before anything is
computed, with a one-line message naming the argument: a ``TypeError`` for values of
another type (complex, which would lose its imaginary part, strings, bools, objects; a
parameter of another type, ``n_components="8"`` or ``8.0``: ``PolicyConfig`` checks each
field's type and range), a ``ValueError`` for shapes (each demonstration (n_steps, d) with
at least two samples, d from 1 to 3, and the fit's d in ``score``, ``add_failure``,
``log_density`` and ``sample``'s ends), NaN, infinity, magnitudes over
``negfb_control.data.MAX_ABS_POSITION`` (the file readers' cap), phases outside [0, 1],
``n_samples`` < 1, a ``manual_range`` outside the path, and a grid over the command
line's memory budget (``negfb_control.validation.check_grid_budget``).

Demonstrations (``fit``, ``score``) may be given as a :class:`negfb_control.data.DemoSet`;
an array (n_steps, n_dims) per demonstration (a list of them, or one array
(n_demos, n_steps, n_dims)), sampled uniformly in phase; or a list of ``(t_seconds, x)``
pairs, whose time stamps are normalised to phase as the file readers do
(:meth:`negfb_control.data.Trajectory.from_times`). A failure (``add_failure``) is one
such path.

The density. ``log_density(t, x)`` and ``grad_log_density(t, x)`` take PAIRED points
(``t`` (n,), ``x`` (n, n_dims)) and give (n,) and (n, n_dims), unlike
``GridPolicy.log_density`` (every phase with every point). For PoE,

    log_density(t, x) = log( pi*(x | t) + floor * peak(t) ),
    pi*(x | t) = p+(x | t) prod_i f_i(t, x) / Z(t),

with ``peak(t)`` the largest value of p+(. | t) at its components' means (exact for the
``moment`` readout) and ``Z(t)`` the mass the factors leave of p+ on the policy's grid
(1 without factors), interpolated linearly in phase. The floor (``floor = 1e-6`` by
default, the optimiser's ``eps``) keeps the log finite where a factor is 0, and its
gradient finite and zero there rather than NaN; it is the same floor, relative to the
peak, as the optimiser's cost ``-log(pi* / peak + eps)``. The mask mu, a step at every
protected edge, enters blurred by a Gaussian of ``MASK_BLUR`` (half a mask cell;
:meth:`negfb_control.masks.Mask.blurred_mu`), as in the ``optimise`` generator's cost, so
that the density is differentiable where a path meets a protected cell. The gradient is
analytic, the blurred mask's included; a factor clipped at 0 is flat. Negative weighting
and no feedback have no factors (their p+ is the current fit). The mixture of experts exists only on its grid: its density is the grid's,
interpolated multilinearly in (t, x), and it has no gradient.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from negfb_control.data import DemoSet, Trajectory
from negfb_control.gmm import logsumexp
from negfb_control.interfaces import KnotDensity
from negfb_control.masks import MASK_BLUR, MASK_THRESHOLD
from negfb_control.policies import GridPolicy, PolicyConfig, build_policy
from negfb_control.sampling import SampleConfig, SampleGenerator
from negfb_control.validation import check_grid_budget, check_int, check_real, plain, real_array
from negfb_control.view import PolicyView

__all__ = ["PoE", "MoE", "NegativeWeighting", "NoFeedback", "as_demos"]

#: Most dimensions of a policy's space: its grid and mask are at most 3-D (``Mask.blurred_mu``).
MAX_DIMS = 3


def _checked_path(path: Trajectory, name: str) -> Trajectory:
    """A trajectory's positions checked like an array's (a ``Trajectory`` checks its phases only)."""
    x = real_array(path.x, name)
    if len(x) < 2:
        raise ValueError(f"{name} needs at least two samples, got {len(x)}")
    if not 1 <= x.shape[1] <= MAX_DIMS:
        raise ValueError(
            f"{name} has {x.shape[1]} dimensions; the policy's grid has 1 to {MAX_DIMS}"
        )
    return path


def _as_path(item: Any, name: str) -> Trajectory:
    """One demonstration or failure as a trajectory (see the module docstring), checked."""
    if isinstance(item, Trajectory):
        return _checked_path(item, name)
    if isinstance(item, tuple | list) and len(item) == 2 and np.ndim(item[0]) == 1:
        t = real_array(item[0], f"{name}'s time stamps")
        return _checked_path(Trajectory.from_times(t, real_array(item[1], name)), name)
    x = real_array(item, name)
    if x.ndim != 2:
        raise ValueError(
            f"{name} must be an array (n_steps, n_dims), a (t_seconds, x) pair or a Trajectory; "
            f"got an array of shape {x.shape}"
        )
    return _checked_path(Trajectory(np.linspace(0.0, 1.0, len(x)), x), name)


def as_demos(demos: DemoSet | ArrayLike | Sequence[Any]) -> DemoSet:
    """Demonstrations in any of the forms the estimators accept, as a ``DemoSet``.

    Parameters
    ----------
    demos
        A ``DemoSet``; an array (n_demos, n_steps, n_dims) or (n_steps, n_dims) (one
        demonstration); or a list of arrays (n_steps, n_dims), of ``(t_seconds, x)`` pairs
        or of trajectories.

    Returns
    -------
    DemoSet
        The demonstrations, arrays sampled uniformly in phase, time stamps normalised.

    Raises
    ------
    TypeError
        For values that are not real numbers (complex, strings, bools, objects).
    ValueError
        For a wrong shape, fewer than two samples, more than 3 dimensions, NaN, infinity
        or magnitudes over ``negfb_control.data.MAX_ABS_POSITION``; each names the
        demonstration.
    """
    if isinstance(demos, DemoSet):
        for i, d in enumerate(demos.demos):
            _checked_path(d, f"demonstration {i}")
        return demos
    if isinstance(demos, Trajectory):
        return DemoSet((_checked_path(demos, "demonstration 0"),))
    if isinstance(demos, str | bytes | dict | set | numbers.Number) or demos is None:
        raise TypeError(
            f"demos must be demonstrations (arrays, (t, x) pairs, trajectories or a DemoSet), "
            f"got {type(demos).__name__}"
        )
    if isinstance(demos, np.ndarray):
        if demos.ndim not in (2, 3):
            raise ValueError(
                f"demos must be an array (n_demos, n_steps, n_dims) or (n_steps, n_dims), "
                f"got shape {demos.shape}"
            )
        items: list[Any] = [demos] if demos.ndim == 2 else list(demos)
    elif isinstance(demos, tuple) and len(demos) == 2 and np.ndim(demos[0]) == 1:
        items = [demos]  # one (t_seconds, x) pair
    else:
        try:  # what is left is tried as an iterable; the TypeError says it is none
            items = list(demos)  # type: ignore[arg-type]
        except TypeError:
            raise TypeError(
                f"demos must be a sequence of demonstrations, got {type(demos).__name__}"
            ) from None
    if not items:
        raise ValueError("demos holds no demonstrations")
    paths = tuple(_as_path(item, f"demonstration {i}") for i, item in enumerate(items))
    dims = sorted({p.n_dims for p in paths})
    if len(dims) > 1:
        raise ValueError(f"demonstrations have different dimensions {dims}")
    return DemoSet(paths, "<arrays>")


def _check_seed(value: Any, name: str) -> int | np.random.Generator | None:
    """A seed: None, a non-negative integer or a numpy ``Generator``."""
    if value is None or isinstance(value, np.random.Generator):
        return value
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise TypeError(
            f"{name} must be None, a non-negative integer or a numpy Generator, got {plain(value)!r}"
        )
    if value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value}")
    return int(value)


def _check_point(value: Any, name: str, n_dims: int) -> NDArray[np.float64]:
    """A point of the space: a real, finite array of shape (n_dims,)."""
    x = real_array(value, name)
    if x.shape != (n_dims,):
        raise ValueError(f"{name} must have shape ({n_dims},), got {x.shape}")
    return x


#: The key of an estimator's own header in a policy state's ``extra`` (:meth:`_Estimator.save`).
ESTIMATOR_KEY = "estimator"
#: The bit generators a saved ``random_state`` may name (numpy's own; nothing else is built).
_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "Philox", "SFC64", "MT19937")


def _seed_from_json(value: Any) -> int | np.random.Generator | None:
    """A saved ``random_state``: None, an integer, or a numpy Generator from its bit generator's state."""
    if not isinstance(value, dict):
        return value
    state = value.get("bit_generator")
    name = state.get("bit_generator") if isinstance(state, dict) else None
    if name not in _BIT_GENERATORS:
        raise ValueError(f"random_state names no numpy bit generator of {_BIT_GENERATORS}")
    bit_generator = getattr(np.random, name)()
    bit_generator.state = state
    return np.random.Generator(bit_generator)


def _check_range(manual_range: Any, n_steps: int) -> tuple[int, int]:
    """``manual_range``: two integers ``[start, stop)`` with ``0 <= start < stop <= n_steps``."""
    if (
        isinstance(manual_range, str | bytes)
        or not isinstance(manual_range, Sequence)
        or len(manual_range) != 2
    ):
        raise TypeError(
            f"manual_range must be a pair (start, stop) of sample indices, got {manual_range!r}"
        )
    start = check_int(manual_range[0], "manual_range[0]", 0)
    stop = check_int(manual_range[1], "manual_range[1]", 0)
    if not start < stop <= n_steps:
        raise ValueError(
            f"manual_range must satisfy 0 <= start < stop <= {n_steps} (the path's samples), "
            f"got ({start}, {stop})"
        )
    return start, stop


def _check_grid(config: PolicyConfig, n_dims: int) -> None:
    """Refuse a density grid or mask over the command line's memory budget, naming the parameter."""
    check_grid_budget(
        config.cells_for(n_dims),
        config.mask_cells,
        config.n_steps,
        n_dims,
        cells_name="n_cells",
        mask_name="mask_cells",
    )


class _Estimator(BaseEstimator):
    """What every method shares: fit, sample, the density, feedback, the score."""

    _method = "base"

    def _config(self) -> PolicyConfig:
        """The estimator's parameters as a ``PolicyConfig``, which checks each one's type and range.

        Raises ``negfb_control.policies.SettingError`` (a ``ValueError``) naming the
        parameter, or ``SettingTypeError`` (also a ``TypeError``) for a value of another type.
        """
        fields = set(PolicyConfig.__dataclass_fields__)
        return PolicyConfig(**{k: v for k, v in self.get_params().items() if k in fields})

    def _check_params(self) -> PolicyConfig:
        """Check every parameter, as scikit-learn does in ``fit`` (``__init__`` only stores them)."""
        check_real(self.floor, "floor", positive=True)
        _check_seed(self.random_state, "random_state")
        return self._config()

    def _check_dims(self, data: DemoSet, name: str) -> None:
        if data.n_dims != self.n_dims_:
            raise ValueError(
                f"{name} have {data.n_dims} dimensions, but the estimator was fitted on {self.n_dims_}"
            )

    def fit(self, X: DemoSet | ArrayLike | Sequence[Any], y: None = None) -> _Estimator:  # noqa: N803
        """Learn the policy from positive demonstrations.

        Parameters
        ----------
        X
            The demonstrations, in any form of :func:`as_demos` (scikit-learn's name
            ``X``, so that it generates no metadata request for it).
        y
            Ignored (scikit-learn's signature).

        Returns
        -------
        self
            Fitted: ``policy_``, ``times_``, ``n_dims_``, ``start_``, ``goal_``, ``n_failures_``.
        """
        config = self._check_params()
        data = as_demos(X)
        _check_grid(config, data.n_dims)
        self.policy_: GridPolicy = build_policy(self._method, data, config, self.random_state)
        self.times_ = self.policy_.times.copy()
        self.n_dims_ = data.n_dims
        self.start_ = np.mean([d.x[0] for d in data.demos], axis=0)
        self.goal_ = np.mean([d.x[-1] for d in data.demos], axis=0)
        self.n_failures_ = 0
        self._log_z: tuple[int, NDArray] | None = None
        return self

    def add_failure(
        self,
        path: Trajectory | ArrayLike | tuple[ArrayLike, ArrayLike],
        manual_range: tuple[int, int] | None = None,
    ) -> _Estimator:
        """Learn from one failed path (the paper's negative feedback).

        Parameters
        ----------
        path
            The failed path: an array (n_steps, n_dims) sampled uniformly in phase (what
            :meth:`sample` returns), a ``(t_seconds, x)`` pair or a trajectory.
        manual_range
            ``[start, stop)`` sample indices a person named as the failed part.

        Returns
        -------
        self
        """
        check_is_fitted(self)
        failure = _as_path(path, "path")
        if failure.n_dims != self.n_dims_:
            raise ValueError(
                f"path has {failure.n_dims} dimensions, but the estimator was fitted on {self.n_dims_}"
            )
        if manual_range is not None:
            manual_range = _check_range(manual_range, failure.n_steps)
        self.policy_.add_failure(failure, manual_range)
        self.n_failures_ = self.policy_.n_failures
        return self

    def sample(
        self,
        n_samples: int = 1,
        random_state: int | np.random.Generator | None = None,
        start: ArrayLike | None = None,
        goal: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Draw paths from the policy (the ``sample`` generator: FFBS on its grid).

        Parameters
        ----------
        n_samples
            Paths to draw.
        random_state
            Seed of the draws (default: the estimator's ``random_state``).
        start, goal
            The paths' ends, shape (n_dims,) (default: the demonstrations' mean start and end).

        Returns
        -------
        ndarray, shape (n_samples, n_steps, n_dims)
            The paths, at the phases ``times_``.
        """
        check_is_fitted(self)
        n_samples = check_int(n_samples, "n_samples", 1)
        seed = (
            self.random_state if random_state is None else _check_seed(random_state, "random_state")
        )
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        start = self.start_ if start is None else _check_point(start, "start", self.n_dims_)
        goal = self.goal_ if goal is None else _check_point(goal, "goal", self.n_dims_)
        generator = SampleGenerator(start, SampleConfig(), goal=goal)
        paths = []
        for _ in range(n_samples):
            path = generator.generate(self.policy_, rng).trajectory
            assert path is not None, "the sample generator always draws a path"
            paths.append(path.x)
        return np.stack(paths)

    def _paired(self, t: ArrayLike, x: ArrayLike) -> tuple[NDArray, NDArray]:
        check_is_fitted(self)
        t = real_array(t, "t").ravel()
        x = real_array(x, "x")
        if x.ndim != 2 or x.shape != (len(t), self.n_dims_):
            raise ValueError(
                f"t must have shape (n,) and x (n, {self.n_dims_}); got {t.shape} and {x.shape}"
            )
        if np.any((t < 0.0) | (t > 1.0)):
            raise ValueError("t must hold phases in [0, 1]")
        return t, x

    def _terms(self, t: NDArray, x: NDArray, grad: bool) -> tuple[NDArray, NDArray | None]:
        """log_density (n,) and, if ``grad``, its gradient in x (n, d): the closed form."""
        view = self.policy_.view()
        positive = view.positive
        assert positive is not None, "a fitted policy has its positive expert"
        cm = positive.conditional(t)
        log_comp, solved = cm.paired_log_terms(x)
        log_p = logsumexp(log_comp, axis=1)
        n = len(t)
        log_floor = np.log(float(self.floor)) + cm.log_peak()
        if view.mask is not None:
            mu, d_mu = view.mask.blurred_mu(x, MASK_BLUR)
        else:
            mu, d_mu = np.ones(n), np.zeros_like(x)
        factors, factor_grads = [], []
        for expert in view.factors:
            terms, solved_x = expert.paired_log_terms(t, x)  # (n, K_a), (n, K_a, d)
            ratio = np.exp(logsumexp(terms, axis=1))
            raw = expert.raw_factor(ratio, mu)
            factors.append(np.clip(raw, 0.0, 1.0))
            if grad:
                d_ratio = -np.einsum("nk,nki->ni", np.exp(terms), solved_x)
                d_raw = -expert.beta * (mu[:, None] * d_ratio + ratio[:, None] * d_mu)
                factor_grads.append(np.where((raw > 0.0)[:, None], d_raw, 0.0))
        log_z = self._log_normaliser(t)
        with np.errstate(divide="ignore"):
            log_f = np.sum(np.log(factors), axis=0) if factors else np.zeros(n)
        log_pi = log_p + log_f - log_z
        value = np.logaddexp(log_pi, log_floor)
        if not grad:
            return value, None
        resp = np.exp(log_comp - log_p[:, None])
        grad_log_p = -np.einsum("nk,nki->ni", resp, solved)
        out = np.exp(log_pi - value)[:, None] * grad_log_p
        if factors:
            f = np.array(factors)  # (m, n)
            scale = np.exp(log_p - log_z - value)
            for i, g in enumerate(factor_grads):
                others = np.prod(np.delete(f, i, axis=0), axis=0)
                out = out + (scale * others)[:, None] * g
        return value, out

    def _log_normaliser(self, t: NDArray) -> NDArray:
        """Log Z(t): the mass of p+ the factors leave, on the grid, interpolated in phase (0 without factors)."""
        policy = self.policy_
        factors = policy.view().factors
        if not factors:
            return np.zeros(len(t))
        if self._log_z is None or self._log_z[0] != policy.version:
            product = policy.positive_grid().copy()
            for expert in factors:
                product = product * policy.factor_grid(expert)
            self._log_z = (policy.version, np.log(np.maximum(product.sum(axis=1), 1e-300)))
        return np.interp(t, policy.times, self._log_z[1])

    def _knot_offsets(self, t: NDArray) -> tuple[NDArray, NDArray]:
        """Log peak(t) and log Z(t) at phases ``t`` (n,), for the planners' closed form.

        With them the density is the planners' relative one (``planners.density``,
        ``rel = p+ prod_i f_i / peak``): ``log_density = log(rel + floor Z) + log peak - log Z``,
        which is how :func:`planners.api.optimise_density` builds it symbolically.
        """
        positive = self.policy_.view().positive
        assert positive is not None, "a fitted policy has its positive expert"
        return positive.conditional(t).log_peak(), self._log_normaliser(t)

    def knot_density(self, t: ArrayLike) -> KnotDensity | None:
        """The density at phases ``t`` (n,) in closed form, or ``None`` if it has none.

        ``None`` for an unfitted estimator, a policy without experts (the mixture of experts
        has only its grid) and a subclass that redefines the density (``log_density``,
        ``grad_log_density`` or the terms behind them): its ``log_density`` is then what
        must be optimised, through callbacks.
        """
        cls = type(self)
        if any(
            getattr(cls, name) is not getattr(_Estimator, name)
            for name in (
                "log_density",
                "grad_log_density",
                "_terms",
                "_log_normaliser",
                "_knot_offsets",
            )
        ):
            return None
        policy = getattr(self, "policy_", None)
        view = (
            policy.view()
            if policy is not None and callable(getattr(policy, "view", None))
            else None
        )
        if (
            not isinstance(view, PolicyView)
            or not view.closed_form
            or view.n_dims != getattr(self, "n_dims_", None)
        ):
            return None
        t = np.asarray(t, dtype=float)
        log_peak, log_z = self._knot_offsets(t)
        return KnotDensity(view, float(self.floor), log_peak, log_z)

    def log_density(self, t: ArrayLike, x: ArrayLike) -> NDArray[np.float64]:
        """The floored log density at paired points (see the module docstring).

        Parameters
        ----------
        t : array_like, shape (n,)
            Phases in [0, 1].
        x : array_like, shape (n, n_dims)
            Positions, one per phase.

        Returns
        -------
        ndarray, shape (n,)
            ``log(pi*(x_j | t_j) + floor * peak(t_j))``: finite everywhere.
        """
        t, x = self._paired(t, x)
        return self._terms(t, x, grad=False)[0]

    def grad_log_density(self, t: ArrayLike, x: ArrayLike) -> NDArray[np.float64]:
        """The gradient of :meth:`log_density` with respect to x, analytic.

        Parameters
        ----------
        t : array_like, shape (n,)
            Phases in [0, 1].
        x : array_like, shape (n, n_dims)
            Positions, one per phase.

        Returns
        -------
        ndarray, shape (n, n_dims)
            Finite everywhere (zero where the floor dominates).
        """
        t, x = self._paired(t, x)
        _, grad = self._terms(t, x, grad=True)
        assert grad is not None, "asked for with grad=True"
        return grad

    def save(self, path: str | Path) -> int:
        """Write the fitted estimator to ``path``: the runs' policy state (NPZ, never a pickle).

        The file is what a run keeps of a trial's policy (:func:`negfb_control.persist.save_policy`:
        the policy's arrays and a JSON header, written atomically), with the estimator's
        class, parameters and ends in the header's ``extra`` and its arrays; read it back
        with :meth:`load` (or the policy alone with ``negfb_control.persist.load_policy``).

        Parameters
        ----------
        path
            The ``.npz`` file, replaced atomically.

        Returns
        -------
        int
            The bytes written.
        """
        from negfb_control.persist import save_policy

        check_is_fitted(self)
        params = self.get_params()
        seed = params["random_state"]
        if isinstance(seed, np.random.Generator):  # its state is data: the bit generator's numbers
            params["random_state"] = {"bit_generator": seed.bit_generator.state}
        header = {"class": type(self).__name__, "params": params, "n_dims": self.n_dims_}
        return save_policy(
            self.policy_,
            path,
            {ESTIMATOR_KEY: header},
            {"estimator_start": self.start_, "estimator_goal": self.goal_},
        )

    @classmethod
    def load(cls, path: str | Path) -> _Estimator:
        """Read an estimator written by :meth:`save`: fitted, its failures learned, as it was saved.

        Parameters
        ----------
        path
            The ``.npz`` file.

        Returns
        -------
        estimator
            An instance of this class.

        Raises
        ------
        negfb_control.errors.InputError
            On one line naming the file: not a readable policy state, a run's policy state
            (no estimator in it), another estimator's class, or parameters and arrays that
            do not agree with the policy.
        """
        from negfb_control.errors import InputError
        from negfb_control.persist import load_state

        policy, extra, arrays = load_state(path)
        header = extra.get(ESTIMATOR_KEY)
        if not isinstance(header, dict):
            raise InputError(
                path,
                f"extra.{ESTIMATOR_KEY}",
                "missing: a policy state, not an estimator's "
                "(read a run's policy with negfb_control.persist.load_policy)",
            )
        if header.get("class") != cls.__name__:
            raise InputError(
                path,
                f"extra.{ESTIMATOR_KEY}.class",
                f"holds a {str(header.get('class'))[:40]!s}, not a {cls.__name__}",
            )
        params = header.get("params")
        names = set(cls._get_param_names())
        if not isinstance(params, dict) or set(params) != names:
            raise InputError(
                path,
                f"extra.{ESTIMATOR_KEY}.params",
                f"must name exactly {cls.__name__}'s parameters",
            )
        try:
            params = dict(params, random_state=_seed_from_json(params["random_state"]))
            est = cls(**params)
            config = est._check_params()
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise InputError(
                path, f"extra.{ESTIMATOR_KEY}.params", str(exc).splitlines()[0]
            ) from None
        n_dims = header.get("n_dims")
        if (
            not isinstance(policy, GridPolicy)
            or policy.method != cls._method
            or config != policy.config
        ):
            raise InputError(
                path, "config", f"is not the policy of these {cls.__name__} parameters"
            )
        if isinstance(n_dims, bool) or not isinstance(n_dims, int) or n_dims != policy.grid.n_dims:
            raise InputError(
                path, f"extra.{ESTIMATOR_KEY}.n_dims", "does not match the policy's grid"
            )
        ends = []
        for name in ("estimator_start", "estimator_goal"):
            a = arrays.get(name)
            if (
                a is None
                or a.dtype.kind not in "iuf"
                or a.shape != (n_dims,)
                or not np.all(np.isfinite(a))
            ):
                raise InputError(path, name, f"must be {n_dims} finite numbers")
            ends.append(a.astype(float))
        est.policy_ = policy
        est.times_ = policy.times.copy()
        est.n_dims_ = n_dims
        est.start_, est.goal_ = ends
        est.n_failures_ = policy.n_failures
        est._log_z = None
        return est

    def score(self, X: DemoSet | ArrayLike | Sequence[Any], y: None = None) -> float:  # noqa: N803
        """The mean log density of every sample of the demonstrations ``X`` (higher: explained better).

        Parameters
        ----------
        X
            Demonstrations, in any form of :func:`as_demos` (scikit-learn's name).
        y
            Ignored (scikit-learn's signature).

        Returns
        -------
        float
            The mean of :meth:`log_density` over all samples.
        """
        check_is_fitted(self)
        data = as_demos(X)
        self._check_dims(data, "demos")
        z = data.stacked()
        return float(np.mean(self.log_density(z[:, 0], z[:, 1:])))


class PoE(_Estimator):
    """Product-of-experts negative feedback, the paper's method: pi* = p+ prod_i f_i / Z.

    Parameters
    ----------
    n_components : int
        K of the positive GMM.
    threshold : float
        Percent of the demonstrations that must cross a cell for the mask to protect it.
    selection : str
        Which part of a failure is learned from: ``mask``, ``central`` or ``none``.
    readout : str
        GMR readout: ``moment`` (the paper's) or ``mixture``.
    n_steps : int
        Phases of the policy's time grid.
    n_cells : int or None
        Cells per axis of the density grid (None: 64 in 2-D, 24 in 3-D).
    margin : float
        Widening of the demonstrations' box, a fraction of its largest extent.
    mask_cells : int
        Cells per axis of the mask.
    beta : float
        Strength of each avoidance factor, in (0, 1].
    avoid_components : int
        Components of each avoidance expert.
    avoid_reach : float or None
        An avoidance expert's reach, in standard deviations of p+ at the failure's phase
        (None: 0.6 in 2-D, 1.8 in 3-D).
    avoid_floor : float
        Its reach along every axis, in the demonstrations' standard deviations.
    max_iter : int
        EM iterations of the positive GMM.
    reg_covar : float
        EM's covariance regularisation, in standardised units.
    floor : float
        The density floor of :meth:`log_density`, relative to p+'s peak.
    random_state : int, numpy Generator or None
        The one seed: EM's initialisation, and the default of :meth:`sample`.
    """

    _method = "poe"

    def __init__(
        self,
        n_components: int = 8,
        threshold: float = MASK_THRESHOLD,
        selection: str = "mask",
        readout: str = "moment",
        n_steps: int = 100,
        n_cells: int | None = None,
        margin: float = 0.25,
        mask_cells: int = 30,
        beta: float = 1.0,
        avoid_components: int = 3,
        avoid_reach: float | None = None,
        avoid_floor: float = 0.25,
        max_iter: int = 200,
        reg_covar: float = 1e-4,
        floor: float = 1e-6,
        random_state: int | np.random.Generator | None = None,
    ) -> None:
        self.n_components = n_components
        self.threshold = threshold
        self.selection = selection
        self.readout = readout
        self.n_steps = n_steps
        self.n_cells = n_cells
        self.margin = margin
        self.mask_cells = mask_cells
        self.beta = beta
        self.avoid_components = avoid_components
        self.avoid_reach = avoid_reach
        self.avoid_floor = avoid_floor
        self.max_iter = max_iter
        self.reg_covar = reg_covar
        self.floor = floor
        self.random_state = random_state


class MoE(_Estimator):
    """The mixture-of-experts baseline: pi <- normalise((1 - w) pi + w normalise(f)), on its grid.

    Parameters are :class:`PoE`'s and ``moe_weight`` (w, in (0, 1)). Its density is the
    grid's, interpolated multilinearly; it has no gradient.
    """

    _method = "moe"

    def __init__(
        self,
        n_components: int = 8,
        threshold: float = MASK_THRESHOLD,
        selection: str = "mask",
        readout: str = "moment",
        n_steps: int = 100,
        n_cells: int | None = None,
        margin: float = 0.25,
        mask_cells: int = 30,
        beta: float = 1.0,
        avoid_components: int = 3,
        avoid_reach: float | None = None,
        avoid_floor: float = 0.25,
        moe_weight: float = 0.9,
        max_iter: int = 200,
        reg_covar: float = 1e-4,
        floor: float = 1e-6,
        random_state: int | np.random.Generator | None = None,
    ) -> None:
        self.n_components = n_components
        self.threshold = threshold
        self.selection = selection
        self.readout = readout
        self.n_steps = n_steps
        self.n_cells = n_cells
        self.margin = margin
        self.mask_cells = mask_cells
        self.beta = beta
        self.avoid_components = avoid_components
        self.avoid_reach = avoid_reach
        self.avoid_floor = avoid_floor
        self.moe_weight = moe_weight
        self.max_iter = max_iter
        self.reg_covar = reg_covar
        self.floor = floor
        self.random_state = random_state

    def _terms(self, t: NDArray, x: NDArray, grad: bool) -> tuple[NDArray, NDArray | None]:
        if grad:
            raise NotImplementedError(
                "the mixture of experts exists only on its grid: it has no gradient "
                "(the optimiser uses a B-spline of its grid)"
            )
        from scipy.interpolate import RegularGridInterpolator

        policy = self.policy_
        grid = policy.grid
        per_volume = policy.density_grid() / float(np.prod(grid.cell_size))
        values = per_volume.reshape((len(policy.times), *grid.shape))
        interp = RegularGridInterpolator(
            (policy.times, *grid.axes), values, bounds_error=False, fill_value=None
        )
        inside = np.clip(x, [a[0] for a in grid.axes], [a[-1] for a in grid.axes])
        density = np.maximum(interp(np.column_stack([t, inside])), 0.0)
        peak = np.interp(t, policy.times, per_volume.max(axis=1))
        return np.log(density + float(self.floor) * peak), None


class NegativeWeighting(_Estimator):
    """Negative weighting: refit the GMM by signed weighted EM, failures weighted negatively.

    Parameters are :class:`PoE`'s, ``nw_weight`` (the |weight| of a failure sample,
    relative to a demonstration's; positive) and ``nw_cap`` (the failures' total |weight|
    is at most this fraction of the demonstrations', in (0, 1);
    :class:`negfb_control.policies.NegativeWeightingPolicy` states the rule). It keeps
    every demonstration and failure.
    """

    _method = "nw"

    def __init__(
        self,
        n_components: int = 8,
        threshold: float = MASK_THRESHOLD,
        selection: str = "mask",
        readout: str = "moment",
        n_steps: int = 100,
        n_cells: int | None = None,
        margin: float = 0.25,
        mask_cells: int = 30,
        nw_weight: float = 1.0,
        nw_cap: float = 0.9,
        max_iter: int = 200,
        reg_covar: float = 1e-4,
        floor: float = 1e-6,
        random_state: int | np.random.Generator | None = None,
    ) -> None:
        self.n_components = n_components
        self.threshold = threshold
        self.selection = selection
        self.readout = readout
        self.n_steps = n_steps
        self.n_cells = n_cells
        self.margin = margin
        self.mask_cells = mask_cells
        self.nw_weight = nw_weight
        self.nw_cap = nw_cap
        self.max_iter = max_iter
        self.reg_covar = reg_covar
        self.floor = floor
        self.random_state = random_state


class NoFeedback(_Estimator):
    """The positive expert alone (GMM + GMR): failures are ignored.

    Parameters are those of :class:`PoE` that act on p+ and its grid.
    """

    _method = "none"

    def __init__(
        self,
        n_components: int = 8,
        readout: str = "moment",
        n_steps: int = 100,
        n_cells: int | None = None,
        margin: float = 0.25,
        max_iter: int = 200,
        reg_covar: float = 1e-4,
        floor: float = 1e-6,
        random_state: int | np.random.Generator | None = None,
    ) -> None:
        self.n_components = n_components
        self.readout = readout
        self.n_steps = n_steps
        self.n_cells = n_cells
        self.margin = margin
        self.max_iter = max_iter
        self.reg_covar = reg_covar
        self.floor = floor
        self.random_state = random_state
