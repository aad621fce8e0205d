"""The estimators' rough edges a new user meets: save/load, short reprs, fit(X), plain numbers in messages."""

from __future__ import annotations

import inspect
import zipfile

import numpy as np
import pytest
import sklearn
from sklearn.base import clone

from negfb_control import MoE, NegativeWeighting, NoFeedback, PoE
from negfb_control.data import DemoSet, Trajectory
from negfb_control.errors import InputError
from negfb_control.persist import load_policy, save_policy

T = np.linspace(0.0, 1.0, 30)
SMALL = {"n_components": 2, "n_cells": 16, "n_steps": 30, "random_state": 0}
CLASSES = (PoE, MoE, NegativeWeighting, NoFeedback)


def _demos(n: int = 4) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        x = np.column_stack(
            [10 * T, (1 if k % 2 else -1) * 2 * np.sin(np.pi * T) + rng.normal(0, 0.05, len(T))]
        )
        out.append(x)
    return out


def _failure() -> np.ndarray:
    return np.column_stack([10 * T, 0.1 * np.sin(np.pi * T)])


def _points(n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    return rng.uniform(0, 1, n), np.column_stack([rng.uniform(-1, 11, n), rng.uniform(-4, 4, n)])


def _one_line(exc: pytest.ExceptionInfo, *words: str) -> None:
    message = str(exc.value)
    assert "\n" not in message, message
    for word in words:
        assert word in message, (word, message)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_save_and_load_round_trip(cls, tmp_path):
    est = cls(**SMALL).fit(_demos())
    est.add_failure(_failure())
    path = tmp_path / "est.npz"
    assert est.save(path) > 0
    loaded = cls.load(path)
    assert type(loaded) is cls
    t, x = _points()
    np.testing.assert_allclose(loaded.log_density(t, x), est.log_density(t, x), rtol=1e-12)
    assert loaded.get_params() == est.get_params()
    assert loaded.n_failures_ == est.n_failures_ == 1
    np.testing.assert_array_equal(loaded.start_, est.start_)
    np.testing.assert_array_equal(loaded.goal_, est.goal_)
    # learning goes on the same after the load as before the save
    second = np.column_stack([10 * T, 1.5 * np.sin(np.pi * T)])
    est.add_failure(second)
    loaded.add_failure(second)
    np.testing.assert_allclose(loaded.log_density(t, x), est.log_density(t, x), rtol=1e-12)
    np.testing.assert_allclose(
        loaded.sample(2, random_state=3), est.sample(2, random_state=3), rtol=1e-12
    )


def test_a_generator_seed_is_saved_as_its_state(tmp_path):
    est = PoE(**dict(SMALL, random_state=np.random.default_rng(5))).fit(_demos())
    est.save(tmp_path / "est.npz")
    loaded = PoE.load(tmp_path / "est.npz")
    assert isinstance(loaded.random_state, np.random.Generator)
    np.testing.assert_array_equal(
        loaded.random_state.integers(1 << 30, size=4), est.random_state.integers(1 << 30, size=4)
    )


def test_save_policy_of_an_estimator_says_what_to_use(tmp_path):
    # was: AttributeError: 'PoE' object has no attribute 'method'
    est = PoE(**SMALL).fit(_demos())
    with pytest.raises(TypeError) as exc:
        save_policy(est, tmp_path / "p.npz")
    _one_line(exc, ".save(path)", "PoE.load(path)")
    assert not (tmp_path / "p.npz").exists()
    # the policy alone is still the runs' format, and load_policy reads the estimator's file
    est.save(tmp_path / "est.npz")
    policy, extra = load_policy(tmp_path / "est.npz")
    assert policy.method == "poe" and extra["estimator"]["class"] == "PoE"


def test_files_that_are_not_an_estimators_state_are_refused_on_one_line(tmp_path):
    est = PoE(**SMALL).fit(_demos())
    run_state = tmp_path / "run.npz"
    save_policy(est.policy_, run_state, {"trial": 0})
    text = tmp_path / "text.npz"
    text.write_text("not a zip")
    plain = tmp_path / "plain.npz"
    np.savez(plain, a=np.zeros(3))
    est.save(tmp_path / "poe.npz")
    cases = [
        (run_state, "estimator", "load_policy"),
        (text, "not a readable policy state"),
        (plain, "header_json"),
        (tmp_path / "missing.npz", "no such"),
        (tmp_path / "poe.npz", "not a MoE"),
    ]
    for path, *words in cases:
        cls = MoE if path.name == "poe.npz" else PoE
        with pytest.raises(InputError) as exc:
            cls.load(path)
        _one_line(exc, str(path), *words)


def test_a_tampered_estimator_header_is_refused(tmp_path):
    import json

    est = PoE(**SMALL).fit(_demos())
    path = tmp_path / "est.npz"
    est.save(path)
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    header = json.loads(arrays["header_json"].tobytes().decode())
    for change, words in [
        ({"n_components": "8"}, ("params", "n_components")),
        ({"n_components": 5}, ("config",)),
        ({"bogus": 1}, ("params",)),
        ({"random_state": {"bit_generator": {"bit_generator": "os.system"}}}, ("random_state",)),
    ]:
        bad = json.loads(json.dumps(header))
        bad["extra"]["estimator"]["params"].update(change)
        arrays["header_json"] = np.frombuffer(json.dumps(bad).encode(), dtype=np.uint8)
        target = tmp_path / "bad.npz"
        np.savez(target, **arrays)
        with pytest.raises(InputError) as exc:
            PoE.load(target)
        _one_line(exc, *words)
    assert zipfile.is_zipfile(path)


def test_reprs_are_short_summaries():
    # was: repr(load_demos(...)) of 30,539 characters, every sample printed
    rng = np.random.default_rng(0)
    demos = tuple(
        Trajectory(
            np.linspace(0, 1, 400 + k),
            rng.normal(size=(400 + k, 3)),
            ["left", "right", None][k % 3],
        )
        for k in range(60)
    )
    text = repr(DemoSet(demos, "/data/" + "x" * 300 + ".csv"))
    assert len(text) < 250, text
    for part in (
        "n_demos=60",
        "n_dims=3",
        "n_steps=400-459",
        "'left' x20",
        "'right' x20",
        "unlabelled x20",
    ):
        assert part in text, (part, text)
    many = DemoSet(
        tuple(Trajectory(np.linspace(0, 1, 5), np.zeros((5, 2)), f"label {k}") for k in range(40))
    )
    assert "+35 more" in repr(many) and len(repr(many)) < 250
    assert repr(demos[0]) == "Trajectory(n_steps=400, n_dims=3, label='left')"
    assert repr(demos[2]) == "Trajectory(n_steps=402, n_dims=3)"


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_fit_takes_X_and_asks_scikit_learn_for_no_metadata(cls):
    # was: fit(demos=...) made scikit-learn generate set_fit_request(demos=...)
    assert list(inspect.signature(cls.fit).parameters)[1:] == ["X", "y"]
    assert list(inspect.signature(cls.score).parameters)[1:] == ["X", "y"]
    with sklearn.config_context(enable_metadata_routing=True):
        est = cls(**SMALL)
        assert not hasattr(est, "set_fit_request") and not hasattr(est, "set_score_request")
    fitted = clone(est).fit(X=_demos())
    assert np.isfinite(fitted.score(X=_demos()))


def test_messages_print_plain_numbers():
    # was: "phases run to np.float64(3.0), past 1"
    from planners import optimise_density

    messages = []
    for t in ([0.0, 0.5, 0.2], [0.0, 1.0, 3.0], [-1.0, 0.0, 1.0]):
        with pytest.raises(InputError) as exc:
            Trajectory(np.array(t), np.zeros((3, 2)))
        messages.append(str(exc.value))
    assert (
        "0.2 after t=0.5" in messages[0]
        and "run to 3.0," in messages[1]
        and "start at -1.0," in messages[2]
    )
    for kwargs in (
        {"n_components": np.float64(3.0)},
        {"random_state": np.float64(2.0)},
        {"floor": np.str_("a")},
    ):
        with pytest.raises(TypeError) as exc:
            PoE(**kwargs).fit(_demos())
        messages.append(str(exc.value))
    est = NoFeedback(**SMALL).fit(_demos())
    for kwargs in ({"n_knots": np.float64(10.0)}, {"smoothness": np.complex128(1j)}):
        with pytest.raises(TypeError) as exc:
            optimise_density(est, [0.0, 0.0], [10.0, 0.0], **kwargs)
        messages.append(str(exc.value))
    for message in messages:
        assert (
            "np.float64" not in message and "np.str_" not in message and "np.complex" not in message
        ), message
    assert messages[3].endswith("got 3.0") and messages[6].endswith("got 10.0"), messages
