"""Trajectories and demonstration sets, and their files (README, "File formats").

Notation used across the package: a trajectory has ``n_steps`` samples of phase
``t`` in [0, 1] (shape (n_steps,)) and positions ``x`` (shape (n_steps, n_dims)), in the
scene's own units. Time stamps are normalised to phase per demonstration (robustly: in
:meth:`Trajectory.from_times` a span of +-1e308 gives finite phases; stamps too close for
their span are refused).

Files (:func:`load_demos`; every error one line naming the file, the column or array, and
the problem):

- CSV (``.csv``, or ``.tsv``: read alike) in long form, one row per sample:
  ``demo,t,x,y[,z][,label]``, each column once, in any order and any case. ``demo`` (or
  ``demonstration``, ``take``, ``trial``, ``episode``) ids are integers or text (``take1``),
  demonstrations in the order of their first row. The time is
  ``t``, ``time`` or ``timestamp``, optionally with its unit (``t[ns]``, ``time (ms)``,
  ``timestamp_us``; or ``time_unit``, ``--time-unit``: s, ms, us, ns; a header unit that
  disagrees is refused). The separator is the header's most
  frequent of comma, semicolon and tab. A column of another name is refused, with the
  closest known one suggested, unless named in ``ignore_columns`` (``--ignore-columns``).
  Without a ``demo`` column the file is one demonstration, named by its file.
- NPZ with arrays ``x_0 .. x_{n-1}`` (optional ``t_i``, ``label_i``).
- NPY of shape (n, T, d), n demonstrations, or (T, d), one; uniform in phase.
- A folder of ``.csv``/``.tsv``/``.npy`` files (other files are ignored), or a glob of them: one
  demonstration per file (no ``demo`` column; an NPY of shape (T, d)), named by the file's
  stem, in name order.

``label`` (``--label``) labels every demonstration its file leaves unlabelled; one whose
file gives another label is refused. Times are normalised to phase per demonstration, so
the unit matters only to bound the span: at most :data:`MAX_TIME_SPAN_S` (1e9 s).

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
- NPY: read with the same header checks (no pickles), at most :data:`MAX_NPZ_BYTES`.
- A folder or glob: at most :data:`MAX_DEMOS` files, :data:`MAX_CSV_BYTES` and
  :data:`MAX_ROWS` rows in all.
- All: at most :data:`MAX_DEMOS` (100,000) demonstrations; positions finite and at most
  :data:`MAX_ABS_POSITION` (1e150) in magnitude, so that their squares, summed over
  every row, stay finite.
"""

from __future__ import annotations

import collections
import csv
import difflib
import glob
import io
import itertools
import math
import re
import tokenize
import zipfile
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, BinaryIO

import numpy as np
from numpy.typing import NDArray

from negfb_control.errors import InputError

__all__ = [
    "Trajectory",
    "DemoSet",
    "DemoSource",
    "load_demos",
    "save_demos",
    "AXES",
    "TIME_UNITS",
    "MAX_ROWS",
    "MAX_DEMOS",
    "MAX_FIELD_CHARS",
    "MAX_CSV_BYTES",
    "MAX_MEMBER_BYTES",
    "MAX_NPZ_BYTES",
    "MAX_ABS_POSITION",
    "MAX_TIME_SPAN_S",
]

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
#: Longest span of one demonstration's time stamps in a file, in seconds (about 32 years).
MAX_TIME_SPAN_S = 1e9
#: Units of a file's time stamps (``--time-unit``, or the header's ``t[ms]``), in seconds.
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: Bytes of a CSV parsed at once (whole lines).
_CHUNK_BYTES = 8 << 20
#: Width labels are first read at (the C reader needs a fixed width; most labels are short).
_LABEL_GUESS = 16


#: Most distinct labels a ``DemoSet``'s repr names (the rest are counted).
_REPR_LABELS = 5


def _short(text: str, limit: int = 30) -> str:
    """``text`` cut to ``limit`` characters with an ellipsis, for reprs."""
    text = str(text)
    return text if len(text) <= limit else text[: limit - 3] + "..."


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

    def __repr__(self) -> str:
        """A short summary, not the samples (those are ``t`` and ``x``)."""
        label = "" if self.label is None else f", label={_short(self.label)!r}"
        return f"Trajectory(n_steps={len(self.x)}, n_dims={self.x.shape[1]}{label})"

    @classmethod
    def from_times(
        cls, t_seconds: NDArray[np.float64], x: NDArray[np.float64], label: str | None = None
    ) -> Trajectory:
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
        return _validated(
            np.asarray(t_seconds, dtype=float).ravel(),
            np.asarray(x, dtype=float),
            "Trajectory.from_times",
            "t",
            label,
        )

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
        x_new = np.column_stack(
            [np.interp(t_new, self.t, self.x[:, j]) for j in range(self.n_dims)]
        )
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
        raise InputError(
            "Trajectory",
            "t",
            f"phases must not decrease; sample {k + 1} has t={float(t[k + 1])!r} "
            f"after t={float(t[k])!r}",
        )
    if t[-1] > 1.0:
        raise InputError(
            "Trajectory",
            "t",
            f"phases run to {float(t[-1])!r}, past 1: this looks like seconds: "
            "use Trajectory.from_times(t, x)",
        )
    if t[0] < 0.0:
        raise InputError(
            "Trajectory",
            "t",
            f"phases start at {float(t[0])!r}, below 0: a phase is in [0, 1]; "
            "for time stamps use Trajectory.from_times(t, x)",
        )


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
        raise InputError(
            source,
            name,
            f"time stamps too close for their span: t={float(t[k])!r} and t={float(t[k + 1])!r} "
            f"give the same phase over a span of {float(t[0])!r} to {float(t[-1])!r}",
        )
    return phase


def _validated(
    t: NDArray,
    x: NDArray,
    source: str,
    name: str,
    label: str | None,
    time_unit: str | None = None,
    time_field: str | None = None,
) -> Trajectory:
    """Check one demonstration's samples and normalise its stamps to phases.

    With ``time_unit`` (a file's stamps, in one of :data:`TIME_UNITS`) the span is bounded
    by :data:`MAX_TIME_SPAN_S`, the error naming ``time_field``; the API's
    :meth:`Trajectory.from_times` gives none, as its stamps may be in any unit.
    """
    if x.ndim != 2:
        raise InputError(
            source, name, f"positions must have shape (n_steps, n_dims), got {x.shape}"
        )
    if len(x) < 2:
        raise InputError(source, name, f"needs at least two samples, got {len(x)}")
    if not np.all(np.isfinite(x)):
        raise InputError(source, name, "positions contain NaN or infinity")
    if np.any(np.abs(x) > MAX_ABS_POSITION):
        raise InputError(
            source,
            name,
            f"positions exceed {MAX_ABS_POSITION:g} in magnitude (squares must stay finite)",
        )
    if t.shape != (len(x),):
        raise InputError(source, name, f"has {len(x)} positions but {t.size} time stamps")
    if not np.all(np.isfinite(t)):
        raise InputError(source, name, "time contains NaN or infinity")
    with np.errstate(over="ignore"):
        dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise InputError(
            source,
            name,
            f"time must increase strictly; sample {k + 1} has t={float(t[k + 1])!r} after t={float(t[k])!r}",
        )
    if time_unit is not None:
        _check_span(t, time_unit, source, time_field or name, name)
    return Trajectory(_phases(t, source, name), x, label)


def _check_span(t: NDArray, unit: str, source: str, field: str, demo: str) -> None:
    """Refuse stamps whose span, in seconds, is not finite or over :data:`MAX_TIME_SPAN_S`.

    Phases are normalised per demonstration, so the unit changes nothing else; but a span
    of centuries (or of +-1e308) is a unit or an export gone wrong, not a recording.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        span = float(t[-1]) - float(t[0])
        seconds = span * TIME_UNITS[unit]
    where = f"{demo}: " if demo != field else ""
    if not math.isfinite(seconds):
        raise InputError(
            source,
            field,
            f"{where}time spans {float(t[0])!r} to {float(t[-1])!r}: not a finite span",
        )
    if seconds > MAX_TIME_SPAN_S:
        in_seconds = f" ({seconds:.3g} s)" if unit != "s" else ""
        raise InputError(
            source,
            field,
            f"{where}time spans {span:g} {unit}{in_seconds}, more than the "
            f"{MAX_TIME_SPAN_S:g} s a recording may last: is the time unit right?",
        )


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
            raise InputError(
                self.source, None, f"demonstrations have different dimensions {sorted(dims)}"
            )

    @property
    def n_dims(self) -> int:
        """Number of position coordinates, the same for every demonstration."""
        return self.demos[0].n_dims

    def __repr__(self) -> str:
        """A short summary: counts, dimensions, steps, labels and source (never the samples)."""
        steps = sorted({len(d.x) for d in self.demos})
        span = str(steps[0]) if len(steps) == 1 else f"{steps[0]}-{steps[-1]}"
        counts: dict[str | None, int] = {}
        for label in self.labels:
            counts[label] = counts.get(label, 0) + 1
        shown = [
            f"{'unlabelled' if k is None else repr(_short(k))} x{v}"
            for k, v in list(counts.items())[:_REPR_LABELS]
        ]
        if len(counts) > _REPR_LABELS:
            shown.append(f"+{len(counts) - _REPR_LABELS} more")
        return (
            f"DemoSet(n_demos={len(self.demos)}, n_dims={self.n_dims}, n_steps={span}, "
            f"labels=[{', '.join(shown)}], source={_short(self.source, 80)!r})"
        )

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


@dataclass(frozen=True)
class DemoSource:
    """Where demonstrations are and how to read them: what ``--demos`` and its options name.

    Parameters
    ----------
    path
        A ``.csv``, ``.npz`` or ``.npy`` file, a folder of one-demonstration ``.csv``/``.npy``
        files, or a glob of such files (``recs/*.csv``).
    time_unit
        The unit of the CSV time column and NPZ ``t_i`` (one of :data:`TIME_UNITS`); None
        takes the header's (``t[ms]``), else seconds. It only bounds the span
        (:data:`MAX_TIME_SPAN_S`): phases are normalised per demonstration.
    label
        The label of every demonstration its file leaves unlabelled.
    ignore_columns
        CSV columns to drop (any case); any other unknown column is refused.
    """

    path: str
    time_unit: str | None = None
    label: str | None = None
    ignore_columns: tuple[str, ...] = ()

    def __fspath__(self) -> str:
        return self.path

    def __str__(self) -> str:
        return self.path


@dataclass
class _Options:
    """The reading options, checked, and which ignored columns some file had."""

    time_unit: str | None
    label: str | None
    ignore: frozenset[str]
    ignored_seen: set[str]


def _options(source: DemoSource) -> _Options:
    if source.time_unit is not None and source.time_unit not in TIME_UNITS:
        raise InputError(
            "--time-unit",
            None,
            f"unknown unit {source.time_unit!r}; expected one of {', '.join(TIME_UNITS)}",
        )
    label = given = source.label
    if given is not None:
        label = given.strip()
        if not label or len(label) > MAX_FIELD_CHARS or not label.isprintable():
            raise InputError(
                "--label",
                None,
                f"must be a printable name of 1 to {MAX_FIELD_CHARS} characters, "
                f"got {given[:40]!r}",
            )
    ignore = set()
    for name in source.ignore_columns:
        name = name.strip().lower()
        if not name or len(name) > MAX_FIELD_CHARS:
            raise InputError(
                "--ignore-columns",
                None,
                "names columns by comma-separated names, one of them empty or too long",
            )
        ignore.add(name)
    return _Options(source.time_unit, label, frozenset(ignore), set())


def load_demos(
    path: str | Path | DemoSource,
    n_dims: int | None = None,
    *,
    time_unit: str | None = None,
    label: str | None = None,
    ignore_columns: Sequence[str] | str = (),
) -> DemoSet:
    """Read demonstrations from CSV, NPZ or NPY files, validating every field; never unpickles.

    Parameters
    ----------
    path
        A ``.csv``, ``.npz`` or ``.npy`` file, a folder or a glob of one-demonstration
        ``.csv``/``.npy`` files (see the module docstring for the layouts and limits), or a
        :class:`DemoSource` holding the path and the options below.
    n_dims
        The scene's dimension, if the demonstrations must match it.
    time_unit, label, ignore_columns
        As :class:`DemoSource`'s (not with a ``DemoSource``, which holds its own).

    Returns
    -------
    DemoSet
        The demonstrations in file order (a folder's or glob's files in name order), their
        time stamps normalised to phases.

    Raises
    ------
    InputError
        Naming the file, the field (column, demonstration or array) and the problem, for
        anything malformed or beyond the stated limits.
    """
    if isinstance(ignore_columns, str):
        ignore_columns = [c for c in ignore_columns.split(",")] if ignore_columns else []
    if isinstance(path, DemoSource):
        if time_unit is not None or label is not None or ignore_columns:
            raise TypeError("give the options in the DemoSource or as arguments, not both")
        source = path
    else:
        source = DemoSource(str(path), time_unit, label, tuple(ignore_columns))
    opts = _options(source)
    files, collection = _demo_files(source.path)
    if collection:
        demos = _load_collection(source.path, files, opts)
    else:
        demos = _load_file(files[0], opts, one_demo=False)
    unmatched = sorted(opts.ignore - opts.ignored_seen)
    if unmatched:
        raise InputError(
            "--ignore-columns", unmatched[0], f"no column of that name in {source.path}"
        )
    if n_dims is not None and demos.n_dims != n_dims:
        npy = all(f.suffix.lower() == ".npy" for f in files)
        hint = (
            f" ({_TIME_COLUMN_HINT})"
            if npy
            and demos.n_dims == n_dims + 1
            and _first_column_rises([d.x for d in demos.demos])
            else ""
        )
        raise InputError(
            source.path,
            None,
            f"demonstrations have {demos.n_dims} dimensions but the scene has dim = {n_dims}{hint}",
        )
    return demos


#: Text tables (read alike: the separator is the header's), and the files of one demonstration each
_TEXT_SUFFIXES = (".csv", ".tsv")
_ONE_DEMO_SUFFIXES = (*_TEXT_SUFFIXES, ".npy")
_SUFFIXES = (*_TEXT_SUFFIXES, ".npz", ".npy")


def _demo_files(spec: str) -> tuple[list[Path], bool]:
    """The files ``spec`` names, and whether it names a collection (a folder or a glob)."""
    path = Path(spec)
    if path.is_file():
        if path.suffix.lower() not in _SUFFIXES:
            raise InputError(
                path,
                None,
                f"unknown demonstrations format {path.suffix.lower()!r}; "
                "expected .csv, .tsv, .npz or .npy",
            )
        return [path], False
    if path.is_dir():
        entries = sorted(path.iterdir())
        npz = next((p for p in entries if p.suffix.lower() == ".npz"), None)
        if (
            npz is not None
        ):  # a set of demonstrations, not one: reading the others without it would drop it silently
            raise InputError(
                npz,
                None,
                "an NPZ holds a set of demonstrations: give it on its own, not in a folder "
                "of one-demonstration files",
            )
        files = [p for p in entries if p.suffix.lower() in _ONE_DEMO_SUFFIXES and p.is_file()]
        if not files:
            raise InputError(
                path, None, "folder holds no .csv, .tsv or .npy file (one demonstration per file)"
            )
        return files, True
    if any(c in spec for c in "*?["):
        files = sorted(Path(p) for p in glob.glob(spec))
        if not files:
            raise InputError(spec, None, "matches no file")
        for p in files:
            if not p.is_file() or p.suffix.lower() not in _ONE_DEMO_SUFFIXES:
                raise InputError(
                    p,
                    None,
                    f"matched by {spec} but not a .csv, .tsv or .npy file "
                    "(a glob names one-demonstration files)",
                )
        return files, True
    raise InputError(path, None, "no such demonstrations file or folder")


def _load_file(
    path: Path, opts: _Options, one_demo: bool, row_budget: int | None = None
) -> DemoSet:
    suffix = path.suffix.lower()
    if suffix in _TEXT_SUFFIXES:
        return _load_csv(path, opts, one_demo, MAX_ROWS if row_budget is None else row_budget)
    if suffix == ".npy":
        return _load_npy(path, opts, one_demo)
    return _load_npz(path, opts)


def _load_collection(spec: str, files: list[Path], opts: _Options) -> DemoSet:
    """One demonstration per file, in name order, within the limits of one demonstrations file."""
    if len(files) > MAX_DEMOS:
        raise InputError(
            spec,
            None,
            f"holds {len(files):,} demonstration files, more than the {MAX_DEMOS:,} allowed",
        )
    total = sum(p.stat().st_size for p in files)
    if total > MAX_CSV_BYTES:
        raise InputError(
            spec,
            None,
            f"its files are {total / 2**20:.0f} MiB, more than the "
            f"{MAX_CSV_BYTES // 2**20} MiB demonstrations may take",
        )
    stems: dict[str, Path] = {}
    demos: list[Trajectory] = []
    rows = 0
    for p in files:
        if p.stem in stems:
            raise InputError(
                p,
                None,
                f"gives demonstration {p.stem!r}, as {stems[p.stem]} does: which one is meant?",
            )
        stems[p.stem] = p
        one = _load_file(p, opts, one_demo=True, row_budget=MAX_ROWS - rows).demos[0]
        rows += one.n_steps
        if rows > MAX_ROWS:
            raise InputError(
                p,
                None,
                f"brings the rows to more than {MAX_ROWS:,}, the most demonstrations may hold",
            )
        if demos and one.n_dims != demos[0].n_dims:
            raise InputError(
                p, None, f"has {one.n_dims} coordinates, {files[0]} has {demos[0].n_dims}"
            )
        demos.append(one)
    return DemoSet(tuple(demos), spec)


def _fill_label(label: str | None, opts: _Options, path: Path, field: str, demo: str) -> str | None:
    """The file's label, or ``--label`` where the file gives none (or an empty one); refused if they differ."""
    if opts.label is None:
        return label
    if label and label != opts.label:
        raise InputError(
            path, field, f"{demo} is labelled {label!r} in the file, but --label is {opts.label!r}"
        )
    return opts.label


# --------------------------------------------------------------------------- CSV

#: What a demonstrations CSV's header may name (any case); the time as t, time or timestamp.
_COLUMNS = ("demo", "t", "time", "timestamp", *AXES, "label")
#: Other names of the ``demo`` column, which recorders and robot loggers write for a take's id.
_DEMO_ALIASES = ("demonstration", "take", "trial", "episode")
#: The time column's header and its unit: ``t``, ``time[ms]``, ``time (s)``, ``timestamp_ns``
#: (a unit after an underscore only if it is one of :data:`TIME_UNITS`: ``time_stamp`` is a typo).
_TIME_HEADER = re.compile(
    r"(?:t|time|timestamp)\s*(?:\[\s*([^\]]*?)\s*\]|\(\s*([^)]*?)\s*\)|_(s|ms|us|µs|ns))?"
)


@dataclass
class _CsvLayout:
    """The header of a demonstrations CSV: separator, names, and where the known columns are."""

    path: Path
    sep: str
    header: list[str]
    col: dict[str, int]
    axes: list[str]
    shown: dict[str, str]
    time_unit: str
    stem_id: str | None

    @property
    def has_label(self) -> bool:
        return "label" in self.col

    @property
    def has_demo(self) -> bool:
        return "demo" in self.col

    def name(self, column: str) -> str:
        """The column's name as the file spells it (for errors)."""
        return self.shown.get(column, column)


@dataclass
class _CsvChunk:
    """Parsed rows of part of a CSV: demo codes (n,), values (n, 1 + n_dims), labels seen per demo."""

    ids: NDArray[np.int64]
    values: NDArray[np.float64]
    labels: set[tuple[int, str | None]]


class _DemoIds:
    """Demonstration ids (text; an integer id in its plain form) to codes in order of first appearance."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.codes: dict[str, int] = {}

    def code(self, key: str) -> int:
        c = self.codes.get(key)
        if c is None:
            if len(self.codes) >= MAX_DEMOS:
                raise InputError(
                    self.path,
                    "demo",
                    f"holds {len(self.codes) + 1:,} demonstrations, more than the "
                    f"{MAX_DEMOS:,} a file may hold",
                )
            c = self.codes[key] = len(self.codes)
        return c

    @property
    def names(self) -> list[str]:
        return list(self.codes)


_INTEGER = re.compile(r"[+-]?[0-9]+")


def _demo_key(value: str) -> str:
    """A demo id as compared: stripped, and an integer in its plain form (``01`` is ``1``)."""
    value = value.strip()
    return str(int(value)) if _INTEGER.fullmatch(value) else value


def _separator(text: str) -> str:
    """The header's separator: the most frequent of comma, semicolon and tab (comma on a tie)."""
    counts = {sep: text.count(sep) for sep in ",;\t"}
    return max(counts, key=lambda sep: counts[sep])


def _read_header(path: Path, fh: BinaryIO, opts: _Options, one_demo: bool) -> _CsvLayout:
    line = fh.readline(_CHUNK_BYTES + 1)
    if not line:
        raise InputError(path, None, "is empty")
    if len(line) > _CHUNK_BYTES:
        raise InputError(path, None, f"line 1 is longer than {_CHUNK_BYTES} bytes (no header)")
    try:
        text = line.decode(
            "utf-8-sig"
        )  # a byte-order mark (spreadsheets write one) is not part of "demo"
    except UnicodeDecodeError:
        raise InputError(path, None, "not a UTF-8 text file") from None
    sep = _separator(text.rstrip("\r\n"))
    try:
        header = [h.strip() for h in next(csv.reader([text], delimiter=sep), [])]
    except csv.Error as exc:
        raise InputError(path, None, f"line 1: {exc}") from None
    for name in header:
        if len(name) > MAX_FIELD_CHARS:
            raise InputError(
                path, None, f"line 1: a column name is longer than {MAX_FIELD_CHARS} characters"
            )
    col: dict[str, int] = {}
    shown: dict[str, str] = {}
    header_unit: str | None = None
    for k, name in enumerate(header):
        low = name.lower()
        if low in opts.ignore:
            opts.ignored_seen.add(low)
            continue
        if not name:
            raise InputError(
                path,
                None,
                f"line 1: column {k + 1} has no name (a spreadsheet's index column or a "
                "trailing separator?); name it and give --ignore-columns NAME, or remove it",
            )
        timed = _TIME_HEADER.fullmatch(low)
        if timed:
            canon = "t"
            given = next((g for g in timed.groups() if g is not None), None)
            if given is not None:
                header_unit = given.replace("µ", "u")
                if header_unit not in TIME_UNITS:
                    raise InputError(
                        path,
                        name,
                        f"unknown time unit {given!r}; expected one of {', '.join(TIME_UNITS)}",
                    )
        elif low in _COLUMNS:
            canon = low
        elif low in _DEMO_ALIASES:
            canon = "demo"
        else:
            close = difflib.get_close_matches(low, _COLUMNS + _DEMO_ALIASES, n=1, cutoff=0.5)
            hint = f"did you mean {close[0]}?" if close else f"expected {', '.join(_COLUMNS)}"
            if re.fullmatch(r"[xyz]\s*\[.*\]", low):
                hint = f"positions are in the scene's units and carry none here: name it {low[0]}"
            raise InputError(
                path, name, f"unknown column; {hint} (--ignore-columns {name} drops it)"
            )
        if canon in col:
            first = shown[canon]
            if first.lower() == low:
                count = sum(h.lower() == low for h in header)
                raise InputError(
                    path, name, f"column appears {count} times in the header; give each column once"
                )
            raise InputError(
                path,
                name,
                f"column gives the {canon if canon != 't' else 'time'} as {first} does; give one",
            )
        col[canon], shown[canon] = k, name
    required = ("t", "x", "y")
    for name in required:
        if name not in col:
            wanted = "t (or time, timestamp)" if name == "t" else name
            raise InputError(path, name, f"missing column {wanted} (header is {sep.join(header)})")
    if one_demo and "demo" in col:
        raise InputError(
            path,
            shown["demo"],
            "a folder or glob holds one demonstration per file, named by the "
            "file; this one has a demo column: give it on its own",
        )
    axes = [a for a in AXES if a in col]
    if axes != list(AXES[: len(axes)]):
        raise InputError(path, None, f"coordinate columns must be x,y or x,y,z; got {axes}")
    if header_unit is not None and opts.time_unit is not None and header_unit != opts.time_unit:
        raise InputError(
            path,
            shown["t"],
            f"the header gives the time in {header_unit}, but --time-unit is {opts.time_unit}",
        )
    unit = header_unit or opts.time_unit or "s"
    stem_id = None if "demo" in col else path.stem
    return _CsvLayout(path, sep, header, col, axes, shown, unit, stem_id)


def _parse_rows_checked(layout: _CsvLayout, ids: _DemoIds, text: str, first_line: int) -> _CsvChunk:
    """Parse ``text`` (whole lines from ``first_line`` on) row by row, with the exact error messages.

    The slow path: used for a part of the file that the fast parser refuses or whose values
    fail a check, to name the line and column of the first problem (or to accept what the
    fast parser cannot, such as blank rows and quoted fields).
    """
    path, header, col, axes = layout.path, layout.header, layout.col, layout.axes
    codes: list[int] = []
    values: list[list[float]] = []
    labels: set[tuple[int, str | None]] = set()
    for k, line in enumerate(text.split("\n")):
        if len(line) > MAX_FIELD_CHARS:  # before the csv module, which fails on fields over 131,072
            _check_long_line(layout, line, first_line + k)
    reader = csv.reader(io.StringIO(text), delimiter=layout.sep)
    stem_code = ids.code(layout.stem_id) if layout.stem_id is not None else None
    while True:
        try:
            row = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            raise InputError(
                path, None, f"line {first_line + reader.line_num - 1}: {exc}"
            ) from None
        line_no = first_line + reader.line_num - 1
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise InputError(
                path, None, f"line {line_no} has {len(row)} values, header has {len(header)}"
            )
        for name, c in zip(header, row, strict=True):
            if len(c) > MAX_FIELD_CHARS or "\n" in c or "\r" in c:
                problem = (
                    "holds a line break"
                    if len(c) <= MAX_FIELD_CHARS
                    else f"longer than {MAX_FIELD_CHARS} characters"
                )
                raise InputError(path, name or None, f"line {line_no}: field {problem}")
        if stem_code is None:
            key = _demo_key(row[col["demo"]])
            if not key:
                raise InputError(path, layout.name("demo"), f"line {line_no}: empty demo id")
            code = ids.code(key)
        else:
            code = stem_code
        vals = []
        for name in ["t", *axes]:
            cell = row[col[name]]
            try:
                v = float(cell)
            except ValueError:
                hint = (
                    " (a decimal comma? write 0.5, not 0,5)"
                    if "," in cell and layout.sep != ","
                    else ""
                )
                raise InputError(
                    path, layout.name(name), f"line {line_no}: not a number: {cell!r}{hint}"
                ) from None
            if not np.isfinite(v):
                raise InputError(path, layout.name(name), f"line {line_no}: NaN or infinity")
            if name != "t" and abs(v) > MAX_ABS_POSITION:
                raise InputError(
                    path,
                    layout.name(name),
                    f"line {line_no}: {v!r} exceeds {MAX_ABS_POSITION:g} in magnitude",
                )
            vals.append(v)
        codes.append(code)
        values.append(vals)
        labels.add((code, row[col["label"]].strip() if layout.has_label else None))
    return _CsvChunk(
        np.array(codes, dtype=np.int64),
        np.array(values, dtype=float).reshape(-1, 1 + len(axes)),
        labels,
    )


def _check_long_line(layout: _CsvLayout, line: str, line_no: int) -> None:
    """Refuse a field of ``line`` longer than :data:`MAX_FIELD_CHARS`, naming its column if it can."""
    fields = line.split(layout.sep)
    for k, value in enumerate(fields):
        if len(value) > MAX_FIELD_CHARS:
            name = layout.header[k] if len(fields) == len(layout.header) else None
            raise InputError(
                layout.path,
                name or None,
                f"line {line_no}: field longer than {MAX_FIELD_CHARS} characters",
            )
    if len(line) > 100 * MAX_FIELD_CHARS:
        raise InputError(
            layout.path, None, f"line {line_no}: longer than {100 * MAX_FIELD_CHARS} characters"
        )


def _codes(ids: _DemoIds, raw: NDArray) -> NDArray[np.int64] | None:
    """Codes of a block's demo ids (integers or text), registered in order of first appearance.

    None if an id is empty (the row-by-row parser names its line).
    """
    uniq, first, inverse = np.unique(raw, return_index=True, return_inverse=True)
    keys = [_demo_key(str(v)) for v in uniq.tolist()]
    if not all(keys):
        return None
    table = np.empty(len(uniq), dtype=np.int64)
    for j in np.argsort(first, kind="stable").tolist():
        table[j] = ids.code(keys[j])
    return table[inverse.ravel()]


def _parse_rows_fast(layout: _CsvLayout, ids: _DemoIds, text: str, width: int) -> _CsvChunk | None:
    """Parse ``text`` with numpy's C reader; None if it refuses the text or a value fails a check.

    ``numpy.loadtxt`` into one structured array: no Python object per row. Demo ids are read
    as integers, else as text; text columns are read at most :data:`_LABEL_GUESS` characters
    wide first, and again ``width`` wide (the longest line) only if one may have been cut.
    """
    col = layout.col
    for demo_kind in ("<i8", "text") if layout.has_demo else ("<i8",):
        text_cols = [
            c for c in ("label", "demo") if c in col and (c == "label" or demo_kind == "text")
        ]
        rows = None
        for label_width in dict.fromkeys((min(width, _LABEL_GUESS), width)):
            wide = f"<U{max(label_width, 1)}"
            kinds = {
                "demo": wide if demo_kind == "text" else demo_kind,
                "t": "<f8",
                **dict.fromkeys(layout.axes, "<f8"),
                "label": wide,
            }
            names = {i: c for c, i in col.items()}
            dtype = np.dtype(
                [(f"c{i}", kinds.get(names.get(i, ""), "<U1")) for i in range(len(layout.header))]
            )
            try:
                rows = np.loadtxt(
                    io.StringIO(text),
                    dtype=dtype,
                    delimiter=layout.sep,
                    comments=None,
                    quotechar='"',
                    ndmin=1,
                )
            except ValueError:
                rows = None
                break
            if not text_cols or label_width == width or len(rows) == 0:
                break
            if max(np.strings.str_len(rows[f"c{col[c]}"]).max() for c in text_cols) < label_width:
                break
        if rows is not None:
            break
    if rows is None:
        return None
    values = np.column_stack([rows[f"c{col[name]}"] for name in ["t", *layout.axes]])
    if not np.all(np.isfinite(values)) or np.any(np.abs(values[:, 1:]) > MAX_ABS_POSITION):
        return None
    if layout.has_demo:
        codes = _codes(ids, rows[f"c{col['demo']}"])
        if codes is None:
            return None
    else:
        codes = np.full(len(rows), ids.code(layout.stem_id or ""), dtype=np.int64)
    labels: set[tuple[int, str | None]]
    if layout.has_label:
        lab = rows[f"c{col['label']}"]
        starts = np.flatnonzero(np.r_[True, (codes[1:] != codes[:-1]) | (lab[1:] != lab[:-1])])
        labels = {
            (i, str(a).strip())
            for i, a in zip(codes[starts].tolist(), lab[starts].tolist(), strict=True)
        }
    else:
        labels = {(i, None) for i in np.unique(codes).tolist()}
    return _CsvChunk(codes, values, labels)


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
                    raise InputError(
                        path,
                        None,
                        f"line {line_no} is longer than {_CHUNK_BYTES} bytes "
                        f"(fields hold at most {MAX_FIELD_CHARS} characters)",
                    )
                rest = data
                continue
            chunk, rest = data[:cut], data[cut:]
        else:
            chunk, rest = data, b""
        if not chunk:
            return
        yield chunk, line_no
        line_no += chunk.count(b"\n")


def _load_csv(path: Path, opts: _Options, one_demo: bool, max_rows: int) -> DemoSet:
    src = str(path)
    size = path.stat().st_size
    if size > MAX_CSV_BYTES:
        raise InputError(
            path,
            None,
            f"is {size / 2**20:.0f} MiB; a demonstrations CSV may hold at most "
            f"{MAX_CSV_BYTES // 2**20} MiB",
        )
    parts: list[_CsvChunk] = []
    n_rows = 0
    ids = _DemoIds(path)
    with open(path, "rb") as fh:
        layout = _read_header(path, fh, opts, one_demo)
        for chunk, first_line in _csv_chunks(path, fh):
            newlines = np.flatnonzero(np.frombuffer(chunk, np.uint8) == 10)
            n_rows += len(newlines) + (not chunk.endswith(b"\n"))
            if n_rows > max_rows:
                raise InputError(
                    path,
                    None,
                    f"has more than {max_rows:,} rows, the most a demonstrations file may hold",
                )
            try:
                text = chunk.decode("utf-8")
            except UnicodeDecodeError:
                raise InputError(path, None, "not a UTF-8 text file") from None
            width = int(
                np.diff(newlines, prepend=-1).max(
                    initial=len(chunk) - (newlines[-1] if len(newlines) else -1)
                )
            )
            part = None
            plain = text.replace("\r\n", "\n") if "\r" in text else text
            if width <= MAX_FIELD_CHARS and "\r" not in plain and '"' not in plain:
                part = _parse_rows_fast(layout, ids, plain, width)
            parts.append(
                part if part is not None else _parse_rows_checked(layout, ids, text, first_line)
            )
    n = sum(len(p.ids) for p in parts)
    if n == 0:
        raise InputError(path, None, "has a header but no samples")
    codes = np.concatenate([p.ids for p in parts])
    values = np.concatenate([p.values for p in parts])
    labels: dict[int, set[str | None]] = {}
    for p in parts:
        for code, label in p.labels:
            labels.setdefault(code, set()).add(label)
    del parts
    names = ids.names
    order, bounds = _group_by_first_appearance(codes)
    if order is not None:
        codes, values = codes[order], values[order]
    time_field = layout.name("t")
    demos = []
    for a, b in itertools.pairwise(bounds):
        code = int(codes[a])
        demo = f"demo {names[code]}" if layout.has_demo else time_field
        seen = labels[code]
        if len(seen) > 1:
            raise InputError(
                path,
                layout.name("label"),
                f"demo {names[code]} has several labels {sorted(map(str, seen))}",
            )
        t = np.ascontiguousarray(values[a:b, 0])
        x = np.ascontiguousarray(values[a:b, 1:])
        label = _fill_label(
            next(iter(seen)), opts, path, layout.name("label"), f"demo {names[code]}"
        )
        try:
            demos.append(_validated(t, x, src, demo, label, layout.time_unit, time_field))
        except InputError as exc:
            if layout.has_demo or "time must increase" not in exc.problem:
                raise
            raise InputError(
                path,
                exc.field,
                f"{exc.problem} (the file has no demo column, so it is read as one demonstration)",
            ) from None
    return DemoSet(tuple(demos), src)


def _group_by_first_appearance(
    ids: NDArray[np.int64],
) -> tuple[NDArray[np.intp] | None, NDArray[np.intp]]:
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


# --------------------------------------------------------------------------- NPY and NPZ


def _read_npy(fh: IO[bytes], path: Path, name: str | None, limit: int, what: str) -> NDArray:
    """An array from a ``.npy`` stream, its header checked against the limits before its data is read.

    Object dtypes (which would need unpickling), more than :data:`MAX_ROWS` rows or more
    than ``limit`` bytes are refused from the header alone; then exactly the bytes the
    header calls for are read, and one more read confirms the end.
    """
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version in ((2, 0), (3, 0)):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise ValueError(f"unsupported .npy version {version}")
    if dtype.hasobject:
        raise InputError(
            path, name, f"cannot be read without unpickling (dtype {dtype} holds Python objects)"
        )
    rows = math.prod(shape[:-1]) if len(shape) == 3 else (shape[0] if shape else 0)
    if rows > MAX_ROWS:
        raise InputError(path, name, f"has {rows:,} rows, more than the {MAX_ROWS:,} allowed")
    nbytes = math.prod(shape) * dtype.itemsize
    if nbytes > limit:
        raise InputError(
            path,
            name,
            f"shape {shape} of {dtype} needs {nbytes:,} bytes, more than the "
            f"{limit // 2**20} MiB {what} may hold",
        )
    data = fh.read(nbytes)
    if len(data) != nbytes:
        raise InputError(
            path,
            name,
            f"is truncated: shape {shape} of {dtype} needs {nbytes:,} bytes, "
            f"it holds {len(data):,}",
        )
    if fh.read(1):
        raise InputError(path, name, f"holds more data than its shape {shape} of {dtype}")
    return np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")


def _plain(exc: BaseException) -> str:
    """An exception's message on one line, without object addresses (which differ run to run)."""
    return " ".join(re.sub(r" at 0x[0-9a-fA-F]+", "", str(exc)).split())[:300]


def _read_npy_member(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, path: Path, name: str
) -> NDArray:
    """One ``.npy`` member, its size and header checked before anything is decompressed.

    The member's declared uncompressed size (the zip header) and the array header (shape,
    dtype) are checked against the limits first; then exactly the bytes the header calls
    for are decompressed, and one more read confirms the end (and the zip's CRC).
    """
    if info.file_size > MAX_MEMBER_BYTES:
        raise InputError(
            path,
            name,
            f"is {info.file_size:,} bytes uncompressed, more than the "
            f"{MAX_MEMBER_BYTES // 2**20} MiB an NPZ member may hold",
        )
    try:
        with archive.open(info) as fh:
            return _read_npy(fh, path, name, MAX_MEMBER_BYTES, "an NPZ member")
    except (
        zipfile.BadZipFile,
        OSError,
        ValueError,
        EOFError,
        zlib.error,
        RuntimeError,
        SyntaxError,
        tokenize.TokenError,
    ) as exc:
        # RuntimeError: zipfile's word for a member it cannot read, encrypted or in an unknown method;
        # TokenError: numpy's reader of a header whose brackets do not close
        if isinstance(exc, InputError):
            raise
        raise InputError(path, name, f"not a readable array ({_plain(exc)})") from None


#: What to do with a time stamp among an .npy's columns (it holds positions alone)
_TIME_COLUMN_HINT = (
    "its first column rises in every demonstration, like a time stamp; an .npy holds "
    "positions alone, uniform in phase: drop that column, or give the recording as a "
    "CSV with a time column"
)


def _first_column_rises(paths: Sequence[NDArray]) -> bool:
    """Whether the first column of every (T, d) array rises strictly (T > 1): a time stamp, likely."""
    return all(len(x) > 1 and bool(np.all(np.diff(x[:, 0]) > 0)) for x in paths)


def _npy_shape_hint(x: NDArray) -> str:
    """What an .npy with other than 2 or 3 columns most likely holds, for its error message."""
    if x.shape[-1] - 1 in (2, 3) and _first_column_rises(list(x.reshape(-1, *x.shape[-2:]))):
        return _TIME_COLUMN_HINT
    return "is it transposed?"


def _load_npy(path: Path, opts: _Options, one_demo: bool) -> DemoSet:
    """An ``.npy`` array (n, T, d) of n demonstrations or (T, d) of one, uniform in phase; never unpickled."""
    src = str(path)
    size = path.stat().st_size
    if size > MAX_NPZ_BYTES + 65536:  # the data, and a header of at most 64 KiB
        raise InputError(
            path,
            None,
            f"is {size / 2**20:.0f} MiB, more than the {MAX_NPZ_BYTES // 2**20} MiB "
            "an .npy of demonstrations may hold",
        )
    try:
        with open(path, "rb") as fh:
            x = _read_npy(fh, path, None, MAX_NPZ_BYTES, "an .npy of demonstrations")
    except (OSError, ValueError, EOFError, SyntaxError, tokenize.TokenError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(path, None, f"not a readable .npy array ({_plain(exc)})") from None
    if x.dtype.kind not in "fiu":
        raise InputError(path, None, f"must be numeric, got dtype {x.dtype}")
    if x.ndim not in (2, 3) or (one_demo and x.ndim != 2):
        wanted = (
            "(T, d), one demonstration per file in a folder or glob"
            if one_demo
            else "(n, T, d) for n demonstrations or (T, d) for one"
        )
        raise InputError(path, None, f"must have shape {wanted}; got {x.shape}")
    if x.shape[-1] not in (2, 3):
        raise InputError(
            path,
            None,
            f"has {x.shape[-1]} coordinates per sample; expected shape (n, T, d) or (T, d) "
            f"with d = 2 or 3 (got {x.shape}: {_npy_shape_hint(x)})",
        )
    stack = x.reshape(-1, *x.shape[-2:]).astype(float)
    if len(stack) > MAX_DEMOS:
        raise InputError(
            path,
            None,
            f"holds {len(stack):,} demonstrations, more than the {MAX_DEMOS:,} a file may hold",
        )
    t = np.linspace(0.0, 1.0, stack.shape[1])
    label = _fill_label(None, opts, path, "label", "")
    demos = [
        _validated(
            t, np.ascontiguousarray(xi), src, f"demo {i}" if x.ndim == 3 else path.stem, label
        )
        for i, xi in enumerate(stack)
    ]
    return DemoSet(tuple(demos), src)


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


def _load_npz(path: Path, opts: _Options) -> DemoSet:
    src = str(path)
    try:
        archive = zipfile.ZipFile(path)
    except (
        zipfile.BadZipFile,
        OSError,
        ValueError,
        EOFError,
        RuntimeError,
    ) as exc:  # RuntimeError: an unknown zip version
        raise InputError(path, None, f"not a readable NPZ archive ({exc})") from None
    with archive:
        infos = archive.infolist()
        names = [i.filename[:-4] if i.filename.endswith(".npy") else i.filename for i in infos]
        members = dict(zip(names, infos, strict=True))
        if len(members) < len(names):
            twice = next(name for name, count in collections.Counter(names).items() if count > 1)
            raise InputError(
                path,
                twice,
                "appears more than once in the archive: which one holds the data is ambiguous",
            )
        n = 0
        while f"x_{n}" in members:
            n += 1
        if n == 0:
            raise InputError(
                path, "x_0", "missing: an NPZ of demonstrations holds arrays x_0, x_1, ..."
            )
        if n > MAX_DEMOS:
            raise InputError(
                path,
                f"x_{n - 1}",
                f"{n:,} demonstrations, more than the {MAX_DEMOS:,} a file may hold",
            )
        known = {f"{k}_{i}" for i in range(n) for k in ("x", "t", "label")}
        stray = next((name for name in names if name not in known), None)
        if (
            stray is not None
        ):  # a gap in the numbering or a misnamed member would drop demonstrations silently
            numbered = re.fullmatch(r"(x|t|label)_\d+", stray)
            raise InputError(
                path,
                stray,
                f"is not an array of demonstrations x_0 .. x_{n - 1} (with their t_i and "
                "label_i), all an NPZ of demonstrations holds"
                + (f"; x_{n} is missing (a gap in the numbering?)" if numbered else ""),
            )
        total = sum(
            members[f"{k}_{i}"].file_size
            for i in range(n)
            for k in ("x", "t", "label")
            if f"{k}_{i}" in members
        )
        if total > MAX_NPZ_BYTES:
            raise InputError(
                path,
                None,
                f"its demonstrations are {total:,} bytes uncompressed, more than the "
                f"{MAX_NPZ_BYTES // 2**20} MiB allowed",
            )
        demos = []
        for i in range(n):
            x = _read_npy_member(archive, members[f"x_{i}"], path, f"x_{i}")
            if x.dtype.kind not in "fiu":
                raise InputError(path, f"x_{i}", f"must be numeric, got dtype {x.dtype}")
            x = x.astype(float)
            if x.ndim != 2:
                raise InputError(
                    path, f"x_{i}", f"must have shape (n_steps, n_dims), got {x.shape}"
                )
            unit = None
            if f"t_{i}" in members:
                t = _read_npy_member(archive, members[f"t_{i}"], path, f"t_{i}")
                if t.dtype.kind not in "fiu":
                    raise InputError(path, f"t_{i}", f"must be numeric, got dtype {t.dtype}")
                t = t.astype(float).ravel()
                unit = opts.time_unit or "s"
            else:
                t = np.linspace(0.0, 1.0, len(x))
            lab = None
            if f"label_{i}" in members:
                lab = _npz_label(
                    _read_npy_member(archive, members[f"label_{i}"], path, f"label_{i}"),
                    path,
                    f"label_{i}",
                )
            lab = _fill_label(lab, opts, path, f"label_{i}", f"x_{i}")
            demos.append(_validated(t, x, src, f"x_{i}", lab, unit, f"t_{i}"))
    return DemoSet(tuple(demos), src)


def save_demos(
    demos: DemoSet,
    path: str | Path,
    times: Sequence[NDArray[np.float64]] | None = None,
    root: str | Path | None = None,
) -> None:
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
    root
        The output folder ``path`` must resolve inside (:mod:`negfb_control.io`); None: not checked.
    """
    from negfb_control.io import atomic_write_bytes

    path = Path(path)
    if times is not None:
        if len(times) != len(demos) or any(
            np.shape(s) != (d.n_steps,) for s, d in zip(times, demos.demos, strict=False)
        ):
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
        # numpy's stub fears a key named allow_pickle; these are x_i, t_i and label_i
        np.savez(buf, **arrays)  # type: ignore[arg-type]
        atomic_write_bytes(path, buf.getvalue(), root)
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
    atomic_write_bytes(path, out.getvalue().encode(), root)
