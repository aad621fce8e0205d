"""Trajectories and demonstration sets, and their files (README, "File formats").

Notation used across the package: a trajectory has ``n_steps`` samples of phase
``t`` in [0, 1] (shape (n_steps,)) and positions ``x`` (shape (n_steps, n_dims)), in the
scene's own units. Times in seconds are normalised to phase per demonstration (robustly:
a span of +-1e308 gives finite phases, and stamps too close for their span are refused).

Files: CSV in long form with header ``demo,t,x,y[,z]`` (optional ``label``; each column
once), or NPZ with arrays ``x_0 .. x_{n-1}`` (optional ``t_i``, ``label_i``).

Reading is bounded, so that a small or malformed file cannot take the machine's memory:

- CSV: at most :data:`MAX_CSV_BYTES` (1 GiB) and :data:`MAX_ROWS` (10 million) rows,
  fields of at most :data:`MAX_FIELD_CHARS` (4,096) characters. It is read in blocks of
  whole lines, each parsed by numpy's C reader (``numpy.loadtxt`` into one structured
  array; no Python object per row): a few million rows take seconds
  (``docs/benchmarks.md``). A block the C reader refuses, or whose values fail a check,
  is parsed again row by row to name the line and column of the first problem.
- NPZ: never unpickled, and not opened with ``numpy.load``. Each member's uncompressed size
  (its zip header) and its array header (shape, dtype) are checked before anything is
  decompressed: at most :data:`MAX_MEMBER_BYTES` (256 MiB) per member,
  :data:`MAX_NPZ_BYTES` (1 GiB) in all, :data:`MAX_ROWS` rows; object dtypes, text time
  stamps and empty labels are refused, naming the member.
- Both: at most :data:`MAX_DEMOS` (100,000) demonstrations; positions finite and at most
  :data:`MAX_ABS_POSITION` (1e150) in magnitude, so that their squares, summed over
  every row, stay finite.
"""

from __future__ import annotations

import collections
import csv
import io
import itertools
import math
import re
import zipfile
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

from negfb_control.errors import InputError

__all__ = ["Trajectory", "DemoSet", "load_demos", "save_demos", "AXES", "MAX_ROWS", "MAX_DEMOS",
           "MAX_FIELD_CHARS", "MAX_CSV_BYTES", "MAX_MEMBER_BYTES", "MAX_NPZ_BYTES", "MAX_ABS_POSITION"]

AXES = ("x", "y", "z")

#: Samples (CSV rows, or rows of one NPZ array) a demonstrations file may hold.
MAX_ROWS = 10_000_000
#: Demonstrations a file may hold.
MAX_DEMOS = 100_000
#: Characters in one CSV field (numbers need fewer than 30; labels are names).
MAX_FIELD_CHARS = 4096
#: Bytes of a demonstrations CSV.
MAX_CSV_BYTES = 1 << 30
#: Uncompressed bytes of one NPZ member.
MAX_MEMBER_BYTES = 256 << 20
#: Uncompressed bytes of the members an NPZ's demonstrations use, together.
MAX_NPZ_BYTES = 1 << 30
#: Largest magnitude of a position coordinate.
MAX_ABS_POSITION = 1e150
#: Bytes of a CSV parsed at once (whole lines).
_CHUNK_BYTES = 8 << 20
#: Width labels are first read at (the C reader needs a fixed width; most labels are short).
_LABEL_GUESS = 16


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
        _check_phases(t)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "x", x)

    @classmethod
    def from_times(cls, t_seconds: NDArray[np.float64], x: NDArray[np.float64], label: str | None = None) -> Trajectory:
        """A trajectory from time stamps in any unit, normalised to phase ``(t - t0) / (t1 - t0)``.

        The same normalisation and checks as the demonstration files' readers: at least two
        samples, finite positions and stamps, stamps strictly increasing, and phases that
        stay finite for huge spans.

        Parameters
        ----------
        t_seconds : array_like, shape (n_steps,)
            Time stamps, strictly increasing (seconds, or any unit: only ratios matter).
        x : array_like, shape (n_steps, n_dims)
            Positions, in the scene's units.
        label : str, optional
            The demonstration's behaviour, if known.

        Returns
        -------
        Trajectory
            Phases in [0, 1], the first 0 and the last 1.

        Raises
        ------
        InputError
            For anything the file readers refuse, naming the problem.
        """
        return _validated(np.asarray(t_seconds, dtype=float).ravel(), np.asarray(x, dtype=float),
                          "Trajectory.from_times", "t", label)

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


def _check_phases(t: NDArray) -> None:
    """Refuse phases that are not finite, decreasing or outside [0, 1] (seconds, most likely).

    A policy is learned over phase; time stamps in seconds given as phases would make it
    silently wrong, so the error says how to convert them.
    """
    if not t.size:
        return
    if not np.all(np.isfinite(t)):
        raise InputError("Trajectory", "t", "phases contain NaN or infinity")
    if np.any(np.diff(t) < 0):
        k = int(np.argmax(np.diff(t) < 0))
        raise InputError("Trajectory", "t", f"phases must not decrease; sample {k + 1} has t={t[k + 1]!r} "
                         f"after t={t[k]!r}")
    if t[-1] > 1.0:
        raise InputError("Trajectory", "t", f"phases run to {t[-1]!r}, past 1: this looks like seconds: "
                         "use Trajectory.from_times(t, x)")
    if t[0] < 0.0:
        raise InputError("Trajectory", "t", f"phases start at {t[0]!r}, below 0: a phase is in [0, 1]; "
                         "for time stamps use Trajectory.from_times(t, x)")


def _phases(t: NDArray, source: str, name: str) -> NDArray:
    """Time stamps (strictly increasing, finite) to phases in [0, 1], robust to huge spans.

    ``(t - t[0]) / (t[-1] - t[0])`` as before; if the span overflows (stamps near +-1e308),
    the stamps are first scaled by a power of two, which is exact, so that ordinary data
    get the very same phases and huge spans get finite ones.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        phase = (t - t[0]) / (t[-1] - t[0])
        if not np.all(np.isfinite(phase)):
            exponent = np.frexp(max(abs(t[0]), abs(t[-1])))[1]
            ts = np.ldexp(t, -int(exponent))
            phase = (ts - ts[0]) / (ts[-1] - ts[0])
    if not np.all(np.isfinite(phase)):
        raise InputError(source, name, "time stamps give phases that are not finite")
    steps = np.diff(phase)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise InputError(source, name, f"time stamps too close for their span: t={t[k]!r} and t={t[k + 1]!r} "
                         f"give the same phase over a span of {t[0]!r} to {t[-1]!r}")
    return phase


def _validated(t: NDArray, x: NDArray, source: str, name: str, label: str | None) -> Trajectory:
    if x.ndim != 2:
        raise InputError(source, name, f"positions must have shape (n_steps, n_dims), got {x.shape}")
    if len(x) < 2:
        raise InputError(source, name, f"needs at least two samples, got {len(x)}")
    if not np.all(np.isfinite(x)):
        raise InputError(source, name, "positions contain NaN or infinity")
    if np.any(np.abs(x) > MAX_ABS_POSITION):
        raise InputError(source, name, f"positions exceed {MAX_ABS_POSITION:g} in magnitude (squares must stay finite)")
    if t.shape != (len(x),):
        raise InputError(source, name, f"has {len(x)} positions but {t.size} time stamps")
    if not np.all(np.isfinite(t)):
        raise InputError(source, name, "time contains NaN or infinity")
    with np.errstate(over="ignore"):
        dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise InputError(source, name, f"time must increase strictly; sample {k + 1} has t={t[k + 1]!r} after t={t[k]!r}")
    return Trajectory(_phases(t, source, name), x, label)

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
    """Read demonstrations from CSV or NPZ, validating every field; never unpickles.

    Parameters
    ----------
    path
        A ``.csv`` or ``.npz`` file (see the module docstring for both layouts and limits).
    n_dims
        The scene's dimension, if the demonstrations must match it.

    Returns
    -------
    DemoSet
        The demonstrations in file order, their time stamps normalised to phases.

    Raises
    ------
    InputError
        Naming the file, the field (column, demonstration or NPZ member) and the problem,
        for anything malformed or beyond the stated limits.
    """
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


@dataclass
class _CsvLayout:
    """The header of a demonstrations CSV: column names and where the known ones are."""

    path: Path
    header: list[str]
    col: dict[str, int]
    axes: list[str]

    @property
    def has_label(self) -> bool:
        return "label" in self.col


@dataclass
class _CsvChunk:
    """Parsed rows of part of a CSV: demo ids (n,), values (n, 1 + n_dims), labels seen per demo."""

    ids: NDArray[np.int64]
    values: NDArray[np.float64]
    labels: set[tuple[int, str | None]]


def _read_header(path: Path, fh: BinaryIO) -> _CsvLayout:
    line = fh.readline(_CHUNK_BYTES + 1)
    if not line:
        raise InputError(path, None, "is empty")
    if len(line) > _CHUNK_BYTES:
        raise InputError(path, None, f"line 1 is longer than {_CHUNK_BYTES} bytes (no header)")
    try:
        text = line.decode("utf-8-sig")  # a byte-order mark (spreadsheets write one) is not part of "demo"
    except UnicodeDecodeError:
        raise InputError(path, None, "not a UTF-8 text file") from None
    try:
        header = [h.strip() for h in next(csv.reader([text]), [])]
    except csv.Error as exc:
        raise InputError(path, None, f"line 1: {exc}") from None
    for name in header:
        if len(name) > MAX_FIELD_CHARS:
            raise InputError(path, None, f"line 1: a column name is longer than {MAX_FIELD_CHARS} characters")
    for required in ("demo", "t", "x", "y"):
        if required not in header:
            raise InputError(path, required, f"missing column (header is {','.join(header)})")
    for name in dict.fromkeys(header):
        if name and header.count(name) > 1:
            raise InputError(path, name, f"column appears {header.count(name)} times in the header; give each column once")
    axes = [a for a in AXES if a in header]
    if axes != list(AXES[: len(axes)]):
        raise InputError(path, None, f"coordinate columns must be x,y or x,y,z; got {axes}")
    return _CsvLayout(path, header, {h: i for i, h in enumerate(header)}, axes)


def _parse_rows_checked(layout: _CsvLayout, text: str, first_line: int) -> _CsvChunk:
    """Parse ``text`` (whole lines from ``first_line`` on) row by row, with the exact error messages.

    The slow path: used for a part of the file that the fast parser refuses or whose values
    fail a check, to name the line and column of the first problem (or to accept what the
    fast parser cannot, such as blank rows and quoted fields).
    """
    path, header, col, axes = layout.path, layout.header, layout.col, layout.axes
    ids: list[int] = []
    values: list[list[float]] = []
    labels: set[tuple[int, str | None]] = set()
    for k, line in enumerate(text.split("\n")):
        if len(line) > MAX_FIELD_CHARS:  # before the csv module, which fails on fields over 131,072
            _check_long_line(layout, line, first_line + k)
    reader = csv.reader(io.StringIO(text))
    while True:
        try:
            row = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            raise InputError(path, None, f"line {first_line + reader.line_num - 1}: {exc}") from None
        line_no = first_line + reader.line_num - 1
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise InputError(path, None, f"line {line_no} has {len(row)} values, header has {len(header)}")
        for name, c in zip(header, row, strict=True):
            if len(c) > MAX_FIELD_CHARS or "\n" in c or "\r" in c:
                problem = "holds a line break" if len(c) <= MAX_FIELD_CHARS else f"longer than {MAX_FIELD_CHARS} characters"
                raise InputError(path, name or None, f"line {line_no}: field {problem}")
        try:
            demo_id = int(row[col["demo"]])
        except ValueError:
            raise InputError(path, "demo", f"line {line_no}: not an integer: {row[col['demo']]!r}") from None
        if not -(2**63) <= demo_id < 2**63:
            raise InputError(path, "demo", f"line {line_no}: demo id {demo_id} is out of range (64-bit integers)")
        vals = []
        for name in ["t", *axes]:
            try:
                v = float(row[col[name]])
            except ValueError:
                raise InputError(path, name, f"line {line_no}: not a number: {row[col[name]]!r}") from None
            if not np.isfinite(v):
                raise InputError(path, name, f"line {line_no}: NaN or infinity")
            if name != "t" and abs(v) > MAX_ABS_POSITION:
                raise InputError(path, name, f"line {line_no}: {v!r} exceeds {MAX_ABS_POSITION:g} in magnitude")
            vals.append(v)
        ids.append(demo_id)
        values.append(vals)
        labels.add((demo_id, row[col["label"]].strip() if layout.has_label else None))
    return _CsvChunk(np.array(ids, dtype=np.int64), np.array(values, dtype=float).reshape(-1, 1 + len(axes)), labels)


def _check_long_line(layout: _CsvLayout, line: str, line_no: int) -> None:
    """Refuse a field of ``line`` longer than :data:`MAX_FIELD_CHARS`, naming its column if it can."""
    fields = line.split(",")
    for k, value in enumerate(fields):
        if len(value) > MAX_FIELD_CHARS:
            name = layout.header[k] if len(fields) == len(layout.header) else None
            raise InputError(layout.path, name or None, f"line {line_no}: field longer than {MAX_FIELD_CHARS} characters")
    if len(line) > 100 * MAX_FIELD_CHARS:
        raise InputError(layout.path, None, f"line {line_no}: longer than {100 * MAX_FIELD_CHARS} characters")


def _parse_rows_fast(layout: _CsvLayout, text: str, width: int) -> _CsvChunk | None:
    """Parse ``text`` with numpy's C reader; None if it refuses the text or a value fails a check.

    ``numpy.loadtxt`` into one structured array: no Python object per row. Labels are read
    at most :data:`_LABEL_GUESS` characters wide first, and again ``width`` wide (the longest
    line) only if one may have been cut.
    """
    col = layout.col
    for label_width in dict.fromkeys((min(width, _LABEL_GUESS), width)):
        kinds = {"demo": "<i8", "t": "<f8", **dict.fromkeys(layout.axes, "<f8"), "label": f"<U{max(label_width, 1)}"}
        dtype = np.dtype([(f"c{i}", kinds.get(h, "<U1")) for i, h in enumerate(layout.header)])
        try:
            rows = np.loadtxt(io.StringIO(text), dtype=dtype, delimiter=",", comments=None, quotechar='"', ndmin=1)
        except ValueError:
            return None
        if not layout.has_label or label_width == width:
            break
        if len(rows) == 0 or np.strings.str_len(rows[f"c{col['label']}"]).max() < label_width:
            break
    ids = np.ascontiguousarray(rows[f"c{col['demo']}"])
    values = np.column_stack([rows[f"c{col[name]}"] for name in ["t", *layout.axes]])
    if not np.all(np.isfinite(values)) or np.any(np.abs(values[:, 1:]) > MAX_ABS_POSITION):
        return None
    if layout.has_label:
        lab = rows[f"c{col['label']}"]
        starts = np.flatnonzero(np.r_[True, (ids[1:] != ids[:-1]) | (lab[1:] != lab[:-1])])
        labels = {(i, str(a).strip()) for i, a in zip(ids[starts].tolist(), lab[starts].tolist(), strict=True)}
    else:
        labels = {(i, None) for i in np.unique(ids).tolist()}
    return _CsvChunk(ids, values, labels)


def _csv_chunks(path: Path, fh: BinaryIO) -> Iterator[tuple[bytes, int]]:
    """Whole lines of ``fh`` about ``_CHUNK_BYTES`` at a time, with the first one's line number."""
    line_no, rest = 2, b""
    while True:
        block = fh.read(_CHUNK_BYTES)
        data = rest + block
        if block:
            cut = data.rfind(b"\n") + 1
            if cut == 0:
                if len(data) > _CHUNK_BYTES:
                    raise InputError(path, None, f"line {line_no} is longer than {_CHUNK_BYTES} bytes "
                                     f"(fields hold at most {MAX_FIELD_CHARS} characters)")
                rest = data
                continue
            chunk, rest = data[:cut], data[cut:]
        else:
            chunk, rest = data, b""
        if not chunk:
            return
        yield chunk, line_no
        line_no += chunk.count(b"\n")


def _load_csv(path: Path) -> DemoSet:
    src = str(path)
    size = path.stat().st_size
    if size > MAX_CSV_BYTES:
        raise InputError(path, None, f"is {size / 2**20:.0f} MiB; a demonstrations CSV may hold at most "
                         f"{MAX_CSV_BYTES // 2**20} MiB")
    parts: list[_CsvChunk] = []
    n_rows = 0
    with open(path, "rb") as fh:
        layout = _read_header(path, fh)
        for chunk, first_line in _csv_chunks(path, fh):
            newlines = np.flatnonzero(np.frombuffer(chunk, np.uint8) == 10)
            n_rows += len(newlines) + (not chunk.endswith(b"\n"))
            if n_rows > MAX_ROWS:
                raise InputError(path, None, f"has more than {MAX_ROWS:,} rows, the most a demonstrations file may hold")
            try:
                text = chunk.decode("utf-8")
            except UnicodeDecodeError:
                raise InputError(path, None, "not a UTF-8 text file") from None
            width = int(np.diff(newlines, prepend=-1).max(initial=len(chunk) - (newlines[-1] if len(newlines) else -1)))
            part = None
            plain = text.replace("\r\n", "\n") if "\r" in text else text
            if width <= MAX_FIELD_CHARS and "\r" not in plain and '"' not in plain:
                part = _parse_rows_fast(layout, plain, width)
            parts.append(part if part is not None else _parse_rows_checked(layout, text, first_line))
    n = sum(len(p.ids) for p in parts)
    if n == 0:
        raise InputError(path, None, "has a header but no samples")
    ids = np.concatenate([p.ids for p in parts])
    values = np.concatenate([p.values for p in parts])
    labels: dict[int, set[str | None]] = {}
    for p in parts:
        for demo_id, label in p.labels:
            labels.setdefault(demo_id, set()).add(label)
    del parts
    if len(labels) > MAX_DEMOS:
        raise InputError(path, "demo", f"holds {len(labels):,} demonstrations, more than the {MAX_DEMOS:,} a file may hold")
    order, bounds = _group_by_first_appearance(ids)
    if order is not None:
        ids, values = ids[order], values[order]
    demos = []
    for a, b in itertools.pairwise(bounds):
        demo_id = int(ids[a])
        seen = labels[demo_id]
        if len(seen) > 1:
            raise InputError(path, "label", f"demo {demo_id} has several labels {sorted(map(str, seen))}")
        t = np.ascontiguousarray(values[a:b, 0])
        x = np.ascontiguousarray(values[a:b, 1:])
        demos.append(_validated(t, x, src, f"demo {demo_id}", next(iter(seen))))
    return DemoSet(tuple(demos), src)


def _group_by_first_appearance(ids: NDArray[np.int64]) -> tuple[NDArray[np.intp] | None, NDArray[np.intp]]:
    """A stable permutation gathering each demo's rows, and the bounds of each demo's rows.

    Demos keep the order of their first appearance; the permutation is None if each demo's
    rows already are together.
    """
    change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    bounds = np.r_[0, change, len(ids)]
    if len(np.unique(ids[bounds[:-1]])) == len(bounds) - 1:
        return None, bounds
    _, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))[inverse]
    order = np.argsort(rank, kind="stable")
    sorted_ids = ids[order]
    return order, np.r_[0, np.flatnonzero(sorted_ids[1:] != sorted_ids[:-1]) + 1, len(ids)]


def _read_npy_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, path: Path, name: str) -> NDArray:
    """One ``.npy`` member, its size and header checked before anything is decompressed.

    The member's declared uncompressed size (the zip header) and the array header (shape,
    dtype) are checked against the limits first; then exactly the bytes the header calls
    for are decompressed, and one more read confirms the end (and the zip's CRC).
    """
    if info.file_size > MAX_MEMBER_BYTES:
        raise InputError(path, name, f"is {info.file_size:,} bytes uncompressed, more than the "
                         f"{MAX_MEMBER_BYTES // 2**20} MiB an NPZ member may hold")
    try:
        with archive.open(info) as fh:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version in ((2, 0), (3, 0)):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            else:
                raise ValueError(f"unsupported .npy version {version}")
            if dtype.hasobject:
                raise InputError(path, name, f"cannot be read without unpickling (dtype {dtype} holds Python objects)")
            if shape and shape[0] > MAX_ROWS:
                raise InputError(path, name, f"has {shape[0]:,} rows, more than the {MAX_ROWS:,} allowed")
            nbytes = math.prod(shape) * dtype.itemsize
            if nbytes > MAX_MEMBER_BYTES:
                raise InputError(path, name, f"shape {shape} of {dtype} needs {nbytes:,} bytes, more than the "
                                 f"{MAX_MEMBER_BYTES // 2**20} MiB an NPZ member may hold")
            data = fh.read(nbytes)
            if len(data) != nbytes:
                raise InputError(path, name, f"is truncated: shape {shape} of {dtype} needs {nbytes:,} bytes, "
                                 f"it holds {len(data):,}")
            if fh.read(1):
                raise InputError(path, name, f"holds more data than its shape {shape} of {dtype}")
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, zlib.error, RuntimeError) as exc:
        # RuntimeError: zipfile's word for a member it cannot read, encrypted or in an unknown method
        if isinstance(exc, InputError):
            raise
        raise InputError(path, name, f"not a readable array ({exc})") from None
    return np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")


def _npz_label(label: NDArray, path: Path, name: str) -> str:
    if label.dtype.kind not in "US":
        raise InputError(path, name, f"must be text, got dtype {label.dtype}")
    if label.size != 1:
        raise InputError(path, name, f"must hold one string, holds {label.size}")
    value = label.ravel()[0]
    if isinstance(value, bytes):
        try:
            value = value.decode("utf-8")
        except UnicodeDecodeError:
            raise InputError(path, name, "is not UTF-8 text") from None
    value = str(value)
    if not value:
        raise InputError(path, name, "is empty; a label is a non-empty string")
    if len(value) > MAX_FIELD_CHARS:
        raise InputError(path, name, f"is longer than {MAX_FIELD_CHARS} characters")
    return value


def _load_npz(path: Path) -> DemoSet:
    src = str(path)
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, RuntimeError) as exc:  # RuntimeError: an unknown zip version
        raise InputError(path, None, f"not a readable NPZ archive ({exc})") from None
    with archive:
        infos = archive.infolist()
        names = [i.filename[:-4] if i.filename.endswith(".npy") else i.filename for i in infos]
        members = dict(zip(names, infos, strict=True))
        if len(members) < len(names):
            twice = next(name for name, count in collections.Counter(names).items() if count > 1)
            raise InputError(path, twice, "appears more than once in the archive: which one holds the data is "
                             "ambiguous")
        n = 0
        while f"x_{n}" in members:
            n += 1
        if n == 0:
            raise InputError(path, "x_0", "missing: an NPZ of demonstrations holds arrays x_0, x_1, ...")
        if n > MAX_DEMOS:
            raise InputError(path, f"x_{n - 1}", f"{n:,} demonstrations, more than the {MAX_DEMOS:,} a file may hold")
        known = {f"{k}_{i}" for i in range(n) for k in ("x", "t", "label")}
        stray = next((name for name in names if name not in known), None)
        if stray is not None:  # a gap in the numbering or a misnamed member would drop demonstrations silently
            numbered = re.fullmatch(r"(x|t|label)_\d+", stray)
            raise InputError(path, stray, f"is not an array of demonstrations x_0 .. x_{n - 1} (with their t_i and "
                             "label_i), all an NPZ of demonstrations holds"
                             + (f"; x_{n} is missing (a gap in the numbering?)" if numbered else ""))
        total = sum(members[f"{k}_{i}"].file_size for i in range(n) for k in ("x", "t", "label")
                    if f"{k}_{i}" in members)
        if total > MAX_NPZ_BYTES:
            raise InputError(path, None, f"its demonstrations are {total:,} bytes uncompressed, more than the "
                             f"{MAX_NPZ_BYTES // 2**20} MiB allowed")
        demos = []
        for i in range(n):
            x = _read_npy_member(archive, members[f"x_{i}"], path, f"x_{i}")
            if x.dtype.kind not in "fiu":
                raise InputError(path, f"x_{i}", f"must be numeric, got dtype {x.dtype}")
            x = x.astype(float)
            if x.ndim != 2:
                raise InputError(path, f"x_{i}", f"must have shape (n_steps, n_dims), got {x.shape}")
            if f"t_{i}" in members:
                t = _read_npy_member(archive, members[f"t_{i}"], path, f"t_{i}")
                if t.dtype.kind not in "fiu":
                    raise InputError(path, f"t_{i}", f"must be numeric, got dtype {t.dtype}")
                t = t.astype(float).ravel()
            else:
                t = np.linspace(0.0, 1.0, len(x))
            lab = None
            if f"label_{i}" in members:
                lab = _npz_label(_read_npy_member(archive, members[f"label_{i}"], path, f"label_{i}"), path, f"label_{i}")
            demos.append(_validated(t, x, src, f"x_{i}", lab))
    return DemoSet(tuple(demos), src)

def save_demos(demos: DemoSet, path: str | Path, times: Sequence[NDArray[np.float64]] | None = None) -> None:
    """Write demonstrations as CSV or NPZ (by suffix), atomically.

    Parameters
    ----------
    demos
        The demonstrations.
    path
        A ``.csv`` or ``.npz`` file, replaced if it exists.
    times
        Time stamps to write instead of the phases, one array (n_steps,) per demonstration
        (seconds, say: the readers normalise them to phase again).
    """
    from negfb_control.io import atomic_write_bytes

    path = Path(path)
    if times is not None:
        if len(times) != len(demos) or any(np.shape(s) != (d.n_steps,) for s, d in zip(times, demos.demos, strict=False)):
            raise ValueError("times must hold one array of shape (n_steps,) per demonstration")
    stamps = [d.t for d in demos.demos] if times is None else [np.asarray(s, float) for s in times]
    if path.suffix.lower() == ".npz":
        buf = io.BytesIO()
        arrays: dict[str, NDArray] = {}
        for i, d in enumerate(demos.demos):
            arrays[f"x_{i}"] = d.x
            arrays[f"t_{i}"] = stamps[i]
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
            row = [i, repr(float(stamps[i][k]))] + [repr(float(v)) for v in d.x[k]]
            if has_label:
                row.append(d.label or "")
            writer.writerow(row)
    atomic_write_bytes(path, out.getvalue().encode())
