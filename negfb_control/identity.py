"""Content hashes that identify a run's inputs: the scene, the demonstrations, the settings.

Each hash is the SHA-256 of a canonical serialisation of the data as loaded, not of a
file's bytes, so the same data gives the same hash wherever it came from:

- a scene (:func:`scene_sha256`): every field of the parsed :class:`~negfb_control.scene.Scene`
  but ``source`` (its path), obstacles included, as key-sorted compact JSON with floats
  written exactly (shortest round-trip form). A moved file, other comments, spacing or key
  order give the same hash; any changed value (a name, a radius, a ``[policy]`` table) another.
- demonstrations (:func:`demos_sha256`): their number, dimension, order and labels, then
  every demonstration's phases and positions as little-endian float64 bytes. The same
  demonstrations read from CSV or from NPZ give the same hash; ``source`` is left out.
- settings (:func:`json_sha256`): any JSON-able value as key-sorted compact JSON.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import numpy as np

from negfb_control.data import DemoSet
from negfb_control.io import to_jsonable
from negfb_control.scene import Scene

__all__ = ["json_sha256", "scene_sha256", "demos_sha256", "short"]


def _canonical(obj: Any) -> Any:
    """Plain JSON values of ``obj``: a dataclass without its ``source`` (a path, not data)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.name != "source"}
    return to_jsonable(obj)


def _dumps(obj: Any) -> bytes:
    return json.dumps(
        _canonical(obj), sort_keys=True, separators=(",", ":"), ensure_ascii=False
    ).encode("utf-8")


def json_sha256(obj: Any) -> str:
    """SHA-256 (hex) of ``obj`` as key-sorted compact JSON (dataclasses and arrays as plain values)."""
    return hashlib.sha256(_dumps(obj)).hexdigest()


def scene_sha256(scene: Scene) -> str:
    """SHA-256 (hex) of the parsed scene's fields, all but ``source`` (see the module docstring)."""
    return hashlib.sha256(b"negfb scene 1\n" + _dumps(scene)).hexdigest()


def demos_sha256(demos: DemoSet) -> str:
    """SHA-256 (hex) of the demonstrations' labels, shapes and float64 values, in order."""
    h = hashlib.sha256(b"negfb demos 1\n")
    h.update(
        _dumps(
            {
                "n_dims": demos.n_dims,
                "demos": [{"label": d.label, "n_steps": d.n_steps} for d in demos.demos],
            }
        )
    )
    for d in demos.demos:
        h.update(np.ascontiguousarray(d.t, dtype="<f8").tobytes())
        h.update(np.ascontiguousarray(d.x, dtype="<f8").tobytes())
    return h.hexdigest()


def short(digest: str | None) -> str:
    """The first 12 hex digits of a hash and an ellipsis, for messages (``none`` for None)."""
    return "none" if digest is None else f"{digest[:12]}…"
