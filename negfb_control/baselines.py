"""What people use today for positive-only imitation, as no-feedback rows beside ours.

- ``gmr_mean``: the `gmr` package (Fabisch) fits a GMM over (t, x) by its own EM and
  predicts the mean path by GMR: what a user of that package executes.
- ``promp``: `movement_primitives`' ProMP (Paraschos et al. 2013) learns a Gaussian over
  basis-function weights; each attempt samples a trajectory, conditioned on the start.

Each is a learner (``negfb_control.interfaces.Learner``) that learns nothing from a
failure, paired with :class:`BaselineGenerator`, which draws the learner's own path. So
they run through the same ``negfb_control.runs.execute.run_experiment`` as every method:
the same demonstrations per trial, the same seeds, resume, parallel trials and Dask.
Both packages are the ``baselines`` extra (``pip install 'negfb-control[baselines]'``); they are imported only
when a baseline is fitted or restored.
"""

from __future__ import annotations

import time
import warnings
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import DemoSet, Trajectory
from negfb_control.extras import require
from negfb_control.interfaces import Learner, Plan
from negfb_control.settings import PolicyConfig

__all__ = ["BASELINES", "GMRMeanBaseline", "ProMPBaseline", "BaselineGenerator", "fit_baseline"]


class _PositiveOnlyBaseline:
    """The learner side every baseline shares: a fixed model and a failure count."""

    method: str = ""  # the class's name for it; an instance attribute to the Learner protocol
    package: ClassVar[str] = ""

    def __init__(self, config: PolicyConfig, arrays: dict[str, NDArray]) -> None:
        self.config = config
        self.arrays = arrays
        self.times = np.linspace(0.0, 1.0, config.n_steps)
        self.n_failures = 0

    @property
    def version(self) -> int:
        """The number of failures given (the model never changes)."""
        return self.n_failures

    def add_failure(
        self, failure: Trajectory, manual_range: tuple[int, int] | None = None
    ) -> dict[str, Any]:
        """Count the failure and learn nothing: these methods learn from demonstrations only."""
        t0 = time.perf_counter()
        self.n_failures += 1
        return {"learned": False, "seconds": time.perf_counter() - t0}

    def nbytes(self) -> dict[str, int]:
        """Stored bytes of the fitted model."""
        return {"model": int(sum(a.nbytes for a in self.arrays.values()))}

    def state(self) -> dict[str, NDArray]:
        """The model's arrays and the failure count (``negfb_control.persist``)."""
        return dict(self.arrays, n_failures=np.array(self.n_failures))

    @classmethod
    def from_state(cls, config: PolicyConfig, arrays: dict[str, NDArray]) -> _PositiveOnlyBaseline:
        """The baseline of :meth:`state` arrays."""
        require("baselines", f"the {cls.method} baseline")
        model = cls(config, {k: np.asarray(v) for k, v in arrays.items() if k != "n_failures"})
        model.n_failures = int(arrays["n_failures"])
        return model

    @classmethod
    def fit(
        cls,
        demos: DemoSet,
        config: PolicyConfig,
        start: NDArray[np.float64] | None,
        random_state: int,
    ) -> _PositiveOnlyBaseline:
        """The baseline fitted to ``demos`` (:func:`fit_baseline` says what each argument is)."""
        raise NotImplementedError

    def sample_path(self, rng: np.random.Generator) -> Trajectory:
        """One path of the model, at the policy's phases."""
        raise NotImplementedError


class GMRMeanBaseline(_PositiveOnlyBaseline):
    """The `gmr` package's GMM (8 components) and its GMR mean path: the same every attempt."""

    method = "gmr_mean"
    package = "gmr"

    @classmethod
    def fit(
        cls,
        demos: DemoSet,
        config: PolicyConfig,
        start: NDArray[np.float64] | None,
        random_state: int,
    ) -> GMRMeanBaseline:
        """Fit by the package's own EM on the stacked (t, x) samples and predict the mean path."""
        require("baselines", f"the {cls.method} baseline")
        from gmr import GMM

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gmm = GMM(n_components=8, random_state=random_state).from_samples(demos.stacked())
        t = np.linspace(0.0, 1.0, config.n_steps)
        return cls(config, {"path": np.asarray(gmm.predict([0], t[:, None]), float)})

    def sample_path(self, rng: np.random.Generator) -> Trajectory:
        """The mean path (deterministic)."""
        return Trajectory(self.times, self.arrays["path"])


class ProMPBaseline(_PositiveOnlyBaseline):
    """`movement_primitives`' ProMP (10 weights per dimension), conditioned on the start."""

    method = "promp"
    package = "movement_primitives"

    @classmethod
    def fit(
        cls,
        demos: DemoSet,
        config: PolicyConfig,
        start: NDArray[np.float64] | None,
        random_state: int,
    ) -> ProMPBaseline:
        """Imitate the demonstrations and condition the weight distribution on ``start``."""
        require("baselines", f"the {cls.method} baseline")
        from movement_primitives.promp import ProMP

        promp = ProMP(n_dims=demos.n_dims, n_weights_per_dim=10)
        promp.imitate([d.t for d in demos.demos], [d.x for d in demos.demos])
        if start is not None:
            promp = promp.condition_position(np.asarray(start, float), t=0.0, t_max=1.0)
        return cls(
            config,
            {
                "weight_mean": np.asarray(promp.weight_mean, float),
                "weight_cov": np.asarray(promp.weight_cov, float),
                "n_dims": np.array(demos.n_dims),
                "n_weights_per_dim": np.array(10),
            },
        )

    def sample_path(self, rng: np.random.Generator) -> Trajectory:
        """A path drawn from the weight distribution (seeded by ``rng``)."""
        from movement_primitives.promp import ProMP

        promp = ProMP(
            n_dims=int(self.arrays["n_dims"]),
            n_weights_per_dim=int(self.arrays["n_weights_per_dim"]),
        )
        promp.from_weight_distribution(self.arrays["weight_mean"], self.arrays["weight_cov"])
        state = np.random.RandomState(int(rng.integers(2**31 - 1)))
        return Trajectory(self.times, promp.sample_trajectories(self.times, 1, state)[0])


BASELINES: dict[str, type[_PositiveOnlyBaseline]] = {
    "gmr_mean": GMRMeanBaseline,
    "promp": ProMPBaseline,
}


def fit_baseline(
    name: str,
    demos: DemoSet,
    config: PolicyConfig,
    random_state: int,
    start: NDArray[np.float64] | None = None,
) -> _PositiveOnlyBaseline:
    """Fit the baseline ``name`` to one trial's demonstrations.

    Parameters
    ----------
    name
        One of :data:`BASELINES`.
    demos
        The trial's demonstrations.
    config
        Policy settings (only ``n_steps``, the phases of the path, is used).
    random_state
        Seed of the package's own EM (``gmr_mean``).
    start
        The start the ProMP is conditioned on, shape (n_dims,).

    Returns
    -------
    A learner with ``sample_path(rng)``, for :class:`BaselineGenerator`.
    """
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; expected one of {', '.join(BASELINES)}")
    return BASELINES[name].fit(demos, config, start, random_state)


class BaselineGenerator:
    """The generator of a baseline: the learner's own path (``sample_path``), every cycle."""

    name = "baseline"

    def generate(self, policy: Learner, rng: np.random.Generator) -> Plan:
        """One path of the baseline's model, drawn with ``rng``."""
        if not isinstance(policy, _PositiveOnlyBaseline):
            raise TypeError(f"the baseline generator draws from a baseline, not a {policy.method}")
        return Plan(policy.sample_path(rng), stats={"generator": policy.method})
