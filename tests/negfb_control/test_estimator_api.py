"""The estimators' rough edges a new user meets: save/load, short reprs, fit(X), plain numbers in messages."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from negfb_control import MoE, NegativeWeighting, NoFeedback, PoE
from negfb_control.errors import InputError
from negfb_control.persist import load_policy, save_policy

T = np.linspace(0.0, 1.0, 30)
SMALL = {"n_components": 2, "n_cells": 16, "n_steps": 30, "random_state": 0}
CLASSES = (PoE, MoE, NegativeWeighting, NoFeedback)


def _demos(n: int = 4) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        x = np.column_stack([10 * T, (1 if k % 2 else -1) * 2 * np.sin(np.pi * T) + rng.normal(0, 0.05, len(T))])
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
    np.testing.assert_allclose(loaded.sample(2, random_state=3), est.sample(2, random_state=3), rtol=1e-12)


def test_a_generator_seed_is_saved_as_its_state(tmp_path):
    est = PoE(**dict(SMALL, random_state=np.random.default_rng(5))).fit(_demos())
    est.save(tmp_path / "est.npz")
    loaded = PoE.load(tmp_path / "est.npz")
    assert isinstance(loaded.random_state, np.random.Generator)
    np.testing.assert_array_equal(loaded.random_state.integers(1 << 30, size=4),
                                  est.random_state.integers(1 << 30, size=4))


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
    cases = [(run_state, "estimator", "load_policy"), (text, "not a readable policy state"),
             (plain, "header_json"), (tmp_path / "missing.npz", "no such"), (tmp_path / "poe.npz", "not a MoE")]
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
    for change, words in [({"n_components": "8"}, ("params", "n_components")),
                          ({"n_components": 5}, ("config",)),
                          ({"bogus": 1}, ("params",)),
                          ({"random_state": {"bit_generator": {"bit_generator": "os.system"}}}, ("random_state",))]:
        bad = json.loads(json.dumps(header))
        bad["extra"]["estimator"]["params"].update(change)
        arrays["header_json"] = np.frombuffer(json.dumps(bad).encode(), dtype=np.uint8)
        target = tmp_path / "bad.npz"
        np.savez(target, **arrays)
        with pytest.raises(InputError) as exc:
            PoE.load(target)
        _one_line(exc, *words)
    assert zipfile.is_zipfile(path)
