"""Trajectories and demonstration sets, and their files (README, "File formats").

Notation used across the package: a trajectory has ``n_steps`` samples of phase
``t`` in [0, 1] (shape (n_steps,)) and positions ``x`` (shape (n_steps, n_dims)), in the
scene's own units. Times in seconds are normalised to phase per demonstration.

Files: CSV in long form with header ``demo,t,x,y[,z]`` (optional ``label``), or NPZ with
arrays ``x_0 .. x_{n-1}`` (optional ``t_i``, ``label_i``). NPZ files are opened with
``allow_pickle=False``: a pickled object is an error, never executed.
"""

from __future__ import annotations

import csv
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from negfb_control.errors import InputError

__all__ = ["Trajectory", "DemoSet", "load_demos", "save_demos", "AXES"]

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Trajectory:
    """A path: phase ``t`` (n_steps,) increasing in [0, 1] and positions ``x`` (n_steps, n_dims)."""

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    label: str | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        x = np.asarray(self.x, dtype=float)
        if x.ndim != 2 or t.shape != (len(x),):
            raise ValueError(f"t must have shape (n,) and x (n, d); got {t.shape} and {x.shape}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "x", x)

    @property
    def n_steps(self) -> int:
        """Number of samples along the path."""
        return len(self.t)

    @property
    def n_dims(self) -> int:
        """Number of position coordinates per sample."""
        return self.x.shape[1]

    def resampled(self, n_steps: int) -> Trajectory:
        """The same path at ``n_steps`` uniform phases (linear interpolation)."""
        t_new = np.linspace(0.0, 1.0, n_steps)
        x_new = np.column_stack([np.interp(t_new, self.t, self.x[:, j]) for j in range(self.n_dims)])
        return Trajectory(t_new, x_new, self.label)

    def segment(self, start: int, stop: int) -> Trajectory:
        """The samples ``start`` to ``stop - 1`` as a trajectory, phases and label kept.

        The phases are not renormalised: a segment keeps its place in [0, 1].
        """
        return Trajectory(self.t[start:stop], self.x[start:stop], self.label)


def _validated(t: NDArray, x: NDArray, source: str, name: str, label: str | None) -> Trajectory:
    if x.ndim != 2:
        raise InputError(source, name, f"positions must have shape (n_steps, n_dims), got {x.shape}")
    if len(x) < 2:
        raise InputError(source, name, f"needs at least two samples, got {len(x)}")
    if not np.all(np.isfinite(x)):
        raise InputError(source, name, "positions contain NaN or infinity")
    if t.shape != (len(x),):
        raise InputError(source, name, f"has {len(x)} positions but {t.size} time stamps")
    if not np.all(np.isfinite(t)):
        raise InputError(source, name, "time contains NaN or infinity")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise InputError(source, name, f"time must increase strictly; sample {k + 1} has t={t[k + 1]!r} after t={t[k]!r}")
    phase = (t - t[0]) / (t[-1] - t[0])
    return Trajectory(phase, x, label)


@dataclass(frozen=True)
class DemoSet:
    """Demonstrations of one task, all of the same dimension."""

    demos: tuple[Trajectory, ...]
    source: str = "<demos>"

    def __post_init__(self) -> None:
        if not self.demos:
            raise InputError(self.source, None, "contains no demonstrations")
        dims = {d.n_dims for d in self.demos}
        if len(dims) != 1:
            raise InputError(self.source, None, f"demonstrations have different dimensions {sorted(dims)}")

    @property
    def n_dims(self) -> int:
        """Number of position coordinates, the same for every demonstration."""
        return self.demos[0].n_dims

    def __len__(self) -> int:
        return len(self.demos)

    @property
    def labels(self) -> list[str | None]:
        """Each demonstration's label (None where it has none), in order."""
        return [d.label for d in self.demos]

    def stacked(self) -> NDArray[np.float64]:
        """All samples as rows of (t, x...) (shape (sum n_steps, 1 + n_dims))."""
        return np.vstack([np.column_stack([d.t, d.x]) for d in self.demos])

    def subset(self, indices: list[int] | NDArray[np.int_]) -> DemoSet:
        """The demonstrations at ``indices`` (in that order), with the same source."""
        return DemoSet(tuple(self.demos[i] for i in indices), self.source)

    def nbytes(self) -> int:
        """Bytes of the raw samples (float64 t and x), the size a data-keeping method stores."""
        return int(sum(d.t.nbytes + d.x.nbytes for d in self.demos))


def load_demos(path: str | Path, n_dims: int | None = None) -> DemoSet:
    """Read demonstrations from CSV or NPZ, validating every field; never unpickles."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "no such demonstrations file")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        demos = _load_csv(path)
    elif suffix == ".npz":
        demos = _load_npz(path)
    else:
        raise InputError(path, None, f"unknown demonstrations format {suffix!r}; expected .csv or .npz")
    if n_dims is not None and demos.n_dims != n_dims:
        raise InputError(path, None, f"demonstrations have {demos.n_dims} dimensions but the scene has dim = {n_dims}")
    return demos


def _load_csv(path: Path) -> DemoSet:
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(path, None, "not a UTF-8 text file") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise InputError(path, None, "is empty") from None
    for required in ("demo", "t", "x", "y"):
        if required not in header:
            raise InputError(path, required, f"missing column (header is {','.join(header)})")
    axes = [a for a in AXES if a in header]
    if axes != list(AXES[: len(axes)]):
        raise InputError(path, None, f"coordinate columns must be x,y or x,y,z; got {axes}")
    col = {h: i for i, h in enumerate(header)}
    rows: dict[int, list[tuple[float, list[float], str | None]]] = {}
    for line_no, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise InputError(path, None, f"line {line_no} has {len(row)} values, header has {len(header)}")
        try:
            demo_id = int(row[col["demo"]])
        except ValueError:
            raise InputError(path, "demo", f"line {line_no}: not an integer: {row[col['demo']]!r}") from None
        values = []
        for name in ["t", *axes]:
            try:
                v = float(row[col[name]])
            except ValueError:
                raise InputError(path, name, f"line {line_no}: not a number: {row[col[name]]!r}") from None
            if not np.isfinite(v):
                raise InputError(path, name, f"line {line_no}: NaN or infinity")
            values.append(v)
        label = row[col["label"]].strip() if "label" in col else None
        rows.setdefault(demo_id, []).append((values[0], values[1:], label))
    if not rows:
        raise InputError(path, None, "has a header but no samples")
    demos = []
    for demo_id, samples in rows.items():
        t = np.array([s[0] for s in samples])
        x = np.array([s[1] for s in samples])
        labels = {s[2] for s in samples}
        if len(labels) > 1:
            raise InputError(path, "label", f"demo {demo_id} has several labels {sorted(map(str, labels))}")
        demos.append(_validated(t, x, src, f"demo {demo_id}", labels.pop()))
    return DemoSet(tuple(demos), src)


def _load_npz(path: Path) -> DemoSet:
    src = str(path)
    try:
        archive = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise InputError(path, None, f"not a readable NPZ archive ({exc})") from None
    with archive:
        names = set(archive.files)
        n = 0
        while f"x_{n}" in names:
            n += 1
        if n == 0:
            raise InputError(path, "x_0", "missing: an NPZ of demonstrations holds arrays x_0, x_1, ...")
        demos = []
        for i in range(n):
            try:
                x = archive[f"x_{i}"]
                t = archive[f"t_{i}"] if f"t_{i}" in names else None
                label = archive[f"label_{i}"] if f"label_{i}" in names else None
            except ValueError as exc:  # object arrays need pickle, which we refuse
                raise InputError(path, f"x_{i}", f"cannot be read without unpickling ({exc})") from None
            if x.dtype.kind not in "fiu":
                raise InputError(path, f"x_{i}", f"must be numeric, got dtype {x.dtype}")
            x = x.astype(float)
            if x.ndim != 2:
                raise InputError(path, f"x_{i}", f"must have shape (n_steps, n_dims), got {x.shape}")
            t = np.linspace(0.0, 1.0, len(x)) if t is None else np.asarray(t, dtype=float).ravel()
            lab = None if label is None else str(label.item() if label.ndim == 0 else label.ravel()[0])
            demos.append(_validated(t, x, src, f"x_{i}", lab))
    return DemoSet(tuple(demos), src)


def save_demos(demos: DemoSet, path: str | Path) -> None:
    """Write demonstrations as CSV or NPZ (by suffix), atomically."""
    from negfb_control.io import atomic_write_bytes

    path = Path(path)
    if path.suffix.lower() == ".npz":
        buf = io.BytesIO()
        arrays: dict[str, NDArray] = {}
        for i, d in enumerate(demos.demos):
            arrays[f"x_{i}"] = d.x
            arrays[f"t_{i}"] = d.t
            if d.label is not None:
                arrays[f"label_{i}"] = np.array(d.label)
        np.savez(buf, **arrays)
        atomic_write_bytes(path, buf.getvalue())
        return
    axes = AXES[: demos.n_dims]
    has_label = any(d.label is not None for d in demos.demos)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["demo", "t", *axes] + (["label"] if has_label else []))
    for i, d in enumerate(demos.demos):
        for k in range(d.n_steps):
            row = [i, repr(float(d.t[k]))] + [repr(float(v)) for v in d.x[k]]
            if has_label:
                row.append(d.label or "")
            writer.writerow(row)
    atomic_write_bytes(path, out.getvalue().encode())
