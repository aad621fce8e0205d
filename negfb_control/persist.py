"""Policy state on disk: one NPZ of parameter arrays plus a JSON header, schema-versioned.

Written atomically (temporary file, then rename), so a run killed at any moment leaves
either the previous state or the new one, never a torn file. Read with
``allow_pickle=False``: a state file is data, never code.

Beside the policy's arrays a state may keep further named arrays of its writer's
(:func:`save_policy`'s ``arrays``: a run keeps its trial's generated paths there), stored
under the prefix :data:`EXTRA_PREFIX` so that they never mix with the policy's.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np

from negfb_control.baselines import BASELINES
from negfb_control.errors import InputError
from negfb_control.interfaces import Learner
from negfb_control.io import atomic_write_bytes, to_jsonable
from negfb_control.policies import METHODS, PolicyConfig, restore_policy

__all__ = ["SCHEMA_VERSION", "LEARNERS", "EXTRA_PREFIX", "save_policy", "load_policy", "load_state"]

SCHEMA_VERSION = 1
#: The key prefix of the writer's own arrays in a state file (``arrays`` of :func:`save_policy`).
EXTRA_PREFIX = "extra/"

#: Every learner a state file may hold: the policies' methods and the baselines.
LEARNERS: tuple[str, ...] = (*METHODS, *BASELINES)


def _restore(method: str, config: PolicyConfig, arrays: dict[str, np.ndarray]) -> Learner:
    if method in BASELINES:
        return BASELINES[method].from_state(config, arrays)
    return restore_policy(method, config, arrays)


def save_policy(
    policy: Learner,
    path: str | Path,
    extra: dict[str, Any] | None = None,
    arrays: dict[str, np.ndarray] | None = None,
    root: str | Path | None = None,
) -> int:
    """Write ``policy``, JSON-able ``extra`` metadata and named ``arrays`` to ``path`` in one file.

    Parameters
    ----------
    policy
        The learner whose ``state()`` is written.
    path
        The ``.npz`` file, replaced atomically.
    extra
        Metadata kept in the header (read back by :func:`load_policy`).
    arrays
        Numeric arrays kept beside the policy's (read back by :func:`load_state`), in the
        same atomic write, so that they are never out of step with the policy.
    root
        The folder ``path`` must resolve inside (:func:`negfb_control.io.atomic_write_bytes`);
        None: not checked.

    Returns
    -------
    int
        The bytes written.
    """
    if not hasattr(policy, "method") and callable(
        getattr(policy, "save", None)
    ):  # was: AttributeError 'method'
        name = type(policy).__name__
        raise TypeError(
            f"{name} is an estimator, not a policy: write it with its own .save(path) and read it "
            f"back with {name}.load(path) (or save its .policy_ here)"
        )
    header = {
        "schema_version": SCHEMA_VERSION,
        "method": policy.method,
        "config": asdict(policy.config),
        "extra": extra or {},
    }
    arrays = {
        **policy.state(),
        **{EXTRA_PREFIX + name: np.asarray(a) for name, a in (arrays or {}).items()},
    }
    arrays["header_json"] = np.frombuffer(json.dumps(to_jsonable(header)).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    # numpy's stub fears a key named allow_pickle; state names and extra/... never are
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    data = buf.getvalue()
    atomic_write_bytes(path, data, root)
    return len(data)


def load_policy(path: str | Path) -> tuple[Learner, dict[str, Any]]:
    """Read a policy state; returns the policy and the ``extra`` metadata saved with it."""
    policy, extra, _ = load_state(path)
    return policy, extra


def load_state(path: str | Path) -> tuple[Learner, dict[str, Any], dict[str, np.ndarray]]:
    """Read a policy state with everything kept beside it.

    Returns
    -------
    tuple
        The policy, the ``extra`` metadata and the named ``arrays`` saved with it
        (:func:`save_policy`); raises ``InputError`` naming the file if it is not a
        readable state.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "no such policy state file")
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {k: archive[k] for k in archive.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, RuntimeError) as exc:
        # RuntimeError: zipfile's word for a member it cannot read, encrypted or in an unknown method
        raise InputError(path, None, f"not a readable policy state ({exc})") from None
    if "header_json" not in arrays:
        raise InputError(path, "header_json", "missing: not a negfb_control policy state")
    try:
        header = json.loads(arrays.pop("header_json").tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise InputError(path, "header_json", f"unreadable ({exc})") from None
    if not isinstance(header, dict) or not isinstance(header.get("extra", {}), dict):
        raise InputError(path, "header_json", "must hold a JSON object, its 'extra' an object too")
    if header.get("schema_version") != SCHEMA_VERSION:
        raise InputError(
            path,
            "schema_version",
            f"is {header.get('schema_version')!r}, this version reads {SCHEMA_VERSION}",
        )
    kept = {
        k[len(EXTRA_PREFIX) :]: arrays.pop(k) for k in list(arrays) if k.startswith(EXTRA_PREFIX)
    }
    for (
        name,
        array,
    ) in arrays.items():  # a policy is real numbers: a complex or text array is refused, not cast
        if array.dtype.kind not in "biuf":
            raise InputError(
                path, name, f"has dtype {array.dtype}; a policy state holds real numbers"
            )
    known = {f.name for f in fields(PolicyConfig)}
    try:
        config = PolicyConfig(**{k: v for k, v in header["config"].items() if k in known})
        policy = _restore(header["method"], config, arrays)
    except (KeyError, ValueError, TypeError, AttributeError) as exc:
        raise InputError(path, None, f"inconsistent policy state ({exc})") from None
    return policy, header.get("extra", {}), kept
