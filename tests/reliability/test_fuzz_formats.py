"""Seeded fuzzing of the demonstration forms recordings come in: a ROS-like CSV (text ids,
``Time[ms]``, semicolons, capitals), a folder of one-demonstration files, and ``.npy`` arrays.

Like ``tests/reliability/test_fuzz.py`` (whose helpers it uses): each case mutates a valid
input with one named operator drawn from ``default_rng([SEED, k, i])`` (category ``k``,
case ``i``, printed on failure), then loads it through the API (an ``InputError`` naming
the file, on one line) and through ``negfb feedback`` (exit 2, one line naming the file or
option, nothing written). The operators are designed to make the input invalid; at most
``test_fuzz.MAX_VALID_SHARE`` (5 %) may turn out valid.

Cases per run: recording CSV 70, folder 50, NPY 50, so 170 (about 5 s).
"""

from __future__ import annotations

import pickle
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from negfb.wiring import load_task
from negfb_control.data import DemoSet, load_demos
from negfb_control.errors import InputError
from tests.reliability.test_fuzz import SEED, Tally, _feedback, _npy_header, _Touch

#: categories after test_fuzz.py's (0 to 4), so that no case shares a seed with one of those
CASES = {"recording": 70, "folder": 50, "npy": 50}
CATEGORY = {name: 10 + k for k, name in enumerate(CASES)}


class _Tally(Tally):
    """Tally of a category of this file (its own seeds in the messages)."""

    def problem(self, i: int, what: str, why: str) -> None:
        self.problems.append(
            f"case {self.category}[{i}] (seed [{SEED}, {CATEGORY[self.category]}, {i}]) "
            f"{what}: {why}"
        )


def _rng(category: str, i: int) -> np.random.Generator:
    return np.random.default_rng([SEED, CATEGORY[category], i])


@pytest.fixture(scope="module")
def pool() -> DemoSet:
    _, demos, _ = load_task("planar_simple", None, None, seed=0)
    return demos.subset([0, 1, 10, 11])


def _recording(pool: DemoSet) -> tuple[list[str], list[list[str]]]:
    """The pool as a ROS-like export: header and rows (text ids, ms, semicolons, capitals)."""
    header = ["Demo", "Time[ms]", "X", "Y", "Label"]
    rows = [
        [f"take{k}", repr(float(1000 * (5 + 3 * t))), repr(float(x)), repr(float(y)), str(d.label)]
        for k, d in enumerate(pool.demos)
        for t, (x, y) in zip(d.t, d.x, strict=True)
    ]
    return header, rows


def _run(
    tally: Tally,
    i: int,
    what: str,
    path: Path | str,
    options: dict[str, str],
    tmp_path: Path,
    capsys,
    named: Path,
) -> None:
    """One case through the API and the command line; every error must name ``named`` (the file or folder)."""
    api = {
        k.lstrip("-").replace("-", "_"): (v.split(",") if k == "--ignore-columns" else v)
        for k, v in options.items()
    }
    error = tally.api(i, what, lambda: load_demos(path, n_dims=2, **api), named)
    out = tmp_path / f"out_{i}"
    extra = [a for k, v in options.items() for a in (k, v)]
    line = tally.cli(i, what, _feedback(Path(path), out, *extra), capsys, [str(named)], out)
    if error is not None and line is not None and line != f"negfb: error: {error}":
        tally.problem(i, what, f"the command line says {line!r}, the API {error}")


_UNKNOWN = ["speed", "Z2", "lable", "x[mm]", "demo2", "stamp", "%time", "Tme"]


def _recording_case(
    header: list[str], rows: list[list[str]], rng: np.random.Generator
) -> tuple[str, str, dict[str, str]]:
    """One mutation of the recording: (description, the file's text, options given with it)."""
    head, new = list(header), [list(r) for r in rows]
    k = int(rng.integers(len(new) - 1))
    while new[k][0] != new[k + 1][0]:  # a row with a successor in its demonstration
        k = int(rng.integers(len(new) - 1))
    options: dict[str, str] = {}
    op = [
        "unknown",
        "unit",
        "bad-unit",
        "span",
        "separator",
        "decimal",
        "empty-id",
        "two-times",
        "decreasing",
        "truncate",
        "ignore-absent",
        "label",
        "one-sample",
        "nan",
    ][int(rng.integers(14))]
    if op == "unknown":
        name = _UNKNOWN[int(rng.integers(len(_UNKNOWN)))]
        head.append(name)
        new = [[*r, "1"] for r in new]
        what = f"unknown column {name!r}"
    elif op == "unit":
        options["--time-unit"] = ["s", "us", "ns"][int(rng.integers(3))]
        what = f"Time[ms] with --time-unit {options['--time-unit']}"
    elif op == "bad-unit":
        head[1] = ["Time[min]", "Time[]", "Time[sec]", "Time[MS]x"][int(rng.integers(4))]
        what = f"time column {head[1]!r}"
    elif op == "span":
        factor = [1e10, 1e12, 1e300][int(rng.integers(3))]
        for r in new:
            r[1] = repr(float(r[1]) * factor)
        what = f"times scaled by {factor:g} (an absurd span)"
    elif op == "separator":
        new[k] = [",".join(new[k][:2]), *new[k][2:]]
        what = f"row {k} separated by a comma once"
    elif op == "decimal":
        new[k][2] = new[k][2].replace(".", ",") if "." in new[k][2] else new[k][2] + ",5"
        what = f"row {k} with a decimal comma"
    elif op == "empty-id":
        new[k][0] = ["", " ", '""'][int(rng.integers(3))]
        what = f"row {k} with an empty demo id"
    elif op == "two-times":
        head.insert(2, ["t", "timestamp", "TIME"][int(rng.integers(3))])
        new = [[*r[:2], r[1], *r[2:]] for r in new]
        what = f"a second time column {head[2]!r}"
    elif op == "decreasing":
        new[k][1], new[k + 1][1] = new[k + 1][1], new[k][1]
        what = f"rows {k} and {k + 1} swap their times"
    elif op == "truncate":
        text = "\n".join(";".join(r) for r in [head, *new[: k + 1]])
        return f"truncated in row {k}", text[: len(text) - int(rng.integers(1, 6))], options
    elif op == "ignore-absent":
        options["--ignore-columns"] = ["speed", "Label,lable", "%time"][int(rng.integers(3))]
        what = f"--ignore-columns {options['--ignore-columns']} not in the file"
    elif op == "label":
        options["--label"] = ["left", "over ", "UNDER"][int(rng.integers(3))]
        what = f"--label {options['--label']!r} against the file's labels"
    elif op == "one-sample":
        new[k][0] = f"lonely{k}"
        what = f"row {k} the only sample of its demonstration"
    else:
        new[k][int(rng.integers(1, 4))] = ["nan", "inf", "-Infinity", "1e999"][int(rng.integers(4))]
        what = f"row {k} not finite"
    return what, "\n".join(";".join(r) for r in [head, *new]) + "\n", options


def test_fuzz_recording_csv(pool, tmp_path, capsys):
    tally = _Tally("recording")
    header, rows = _recording(pool)
    valid = tmp_path / "valid.csv"
    valid.write_text("\n".join(";".join(r) for r in [header, *rows]) + "\n")
    assert len(load_demos(valid, n_dims=2)) == 4  # the unmutated recording loads
    for i in range(CASES["recording"]):
        what, text, options = _recording_case(header, rows, _rng("recording", i))
        path = tmp_path / f"rec_{i}.csv"
        path.write_text(text)
        _run(tally, i, what, path, options, tmp_path, capsys, path)
    tally.check(CASES["recording"])


def _write_folder(pool: DemoSet, folder: Path) -> list[Path]:
    folder.mkdir()
    files = []
    for k, d in enumerate(pool.demos):
        path = folder / f"take{k}.csv"
        path.write_text(
            "timestamp,x,y,label\n"
            + "".join(
                f"{float(5 + 3 * t)!r},{float(x)!r},{float(y)!r},{d.label}\n"
                for t, (x, y) in zip(d.t, d.x, strict=True)
            )
        )
        files.append(path)
    return files


_FOLDER_OPS: dict[str, Callable[[Path, Path, np.random.Generator], tuple[str, dict[str, str]]]] = {}


def _op(name: str):  # noqa: ANN202 - a registering decorator
    def register(fn):  # noqa: ANN001, ANN202
        _FOLDER_OPS[name] = fn
        return fn

    return register


@_op("no-y")
def _no_y(folder: Path, victim: Path, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    lines = victim.read_text().splitlines()
    victim.write_text(
        "\n".join(",".join(r.split(",")[:2] + r.split(",")[3:]) for r in lines) + "\n"
    )
    return f"{victim.name} without y", {}


@_op("demo-column")
def _demo_column(
    folder: Path, victim: Path, rng: np.random.Generator
) -> tuple[str, dict[str, str]]:
    lines = victim.read_text().splitlines()
    victim.write_text("\n".join([f"demo,{lines[0]}", *(f"0,{r}" for r in lines[1:])]) + "\n")
    return f"{victim.name} with a demo column", {}


@_op("z")
def _third_axis(folder: Path, victim: Path, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    lines = victim.read_text().splitlines()
    head = lines[0].split(",")
    victim.write_text(
        "\n".join(
            [
                ",".join([*head[:3], "z", head[3]]),
                *(",".join([*r.split(",")[:3], "0.1", r.split(",")[3]]) for r in lines[1:]),
            ]
        )
        + "\n"
    )
    return f"{victim.name} in 3-D", {}


@_op("one-sample")
def _one_sample(folder: Path, victim: Path, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    victim.write_text("\n".join(victim.read_text().splitlines()[:2]) + "\n")
    return f"{victim.name} with one sample", {}


@_op("empty")
def _empty(folder: Path, victim: Path, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    victim.write_bytes([b"", b"timestamp,x,y\n", b"\xff\xfe\x00t"][int(rng.integers(3))])
    return f"{victim.name} empty, header only or not UTF-8", {}


@_op("npy-shape")
def _npy_shape(folder: Path, victim: Path, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    victim.unlink()
    shape = [(2, 30, 2), (30,), (30, 5), (1, 2)][int(rng.integers(4))]
    np.save(folder / f"{victim.stem}.npy", np.ones(shape))
    return f"{victim.stem}.npy of shape {shape}", {}


@_op("twice")
def _twice(folder: Path, victim: Path, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    np.save(folder / f"{victim.stem}.npy", np.ones((30, 2)))
    return f"{victim.stem} as .csv and .npy", {}


@_op("npz")
def _npz(folder: Path, victim: Path, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    np.savez(folder / "all.npz", x_0=np.ones((3, 2)))
    return "an NPZ in the folder", {}


@_op("label")
def _label(folder: Path, victim: Path, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    return "--label against the files' labels", {"--label": ["left", "over"][int(rng.integers(2))]}


@_op("span")
def _span(folder: Path, victim: Path, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    lines = victim.read_text().splitlines()
    rows = [r.split(",") for r in lines[1:]]
    rows[-1][0] = ["2e9", "1e308", "inf"][int(rng.integers(3))]
    victim.write_text("\n".join([lines[0], *(",".join(r) for r in rows)]) + "\n")
    return f"{victim.name} ends at t = {rows[-1][0]}", {}


@_op("glob")
def _glob(folder: Path, victim: Path, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
    (folder / "take9.txt").write_text("t,x,y\n0,0,0\n1,1,1\n")
    return "a glob matching a .txt", {}


def test_fuzz_folder(pool, tmp_path, capsys):
    tally = _Tally("folder")
    names = sorted(_FOLDER_OPS)
    for i in range(CASES["folder"]):
        rng = _rng("folder", i)
        folder = tmp_path / f"recs_{i}"
        files = _write_folder(pool, folder)
        name = names[int(rng.integers(len(names)))]
        victim = files[int(rng.integers(len(files)))]
        what, options = _FOLDER_OPS[name](folder, victim, rng)
        use_glob = name == "glob" or (
            name != "npz" and rng.random() < 0.3
        )  # a glob take* would miss all.npz
        spec = str(folder / "take*") if use_glob else str(folder)
        _run(
            tally,
            i,
            what + (" (glob)" if use_glob else ""),
            spec,
            options,
            tmp_path,
            capsys,
            folder,
        )
    tally.check(CASES["folder"])


def _npy_case(x: np.ndarray, rng: np.random.Generator, marker: Path) -> tuple[str, bytes]:
    op = [
        "huge",
        "object",
        "pickled",
        "truncated",
        "longer",
        "text",
        "complex",
        "ndim",
        "d",
        "nan",
        "version",
        "flip",
    ][int(rng.integers(12))]
    body = x.astype("<f8").tobytes()
    if op == "huge":
        shape = [(10**6, 10**6, 2), (10**9, 2), (4, 10**8, 3)][int(rng.integers(3))]
        return f"header claims {shape}", _npy_header(shape, "<f8", body[:64])
    if op == "object":
        return "object dtype", _npy_header(x.shape, "|O", b"\x80\x04evil")
    if op == "pickled":
        return "a pickle in an object array", _npy_header(
            (1,), "|O", pickle.dumps(np.array([_Touch(marker)], dtype=object))
        )
    if op == "truncated":
        return "data cut short", _npy_header(x.shape, "<f8", body[: -int(rng.integers(1, 64))])
    if op == "longer":
        return "data longer than its shape", _npy_header(x.shape, "<f8", body + b"\0" * 8)
    if op == "text":
        return "text dtype", _npy_header(x.shape, "<U4", b"\0" * (x.size * 16))
    if op == "complex":
        return "complex dtype", _npy_header(x.shape, "<c16", body * 2)
    if op == "ndim":
        shape = [(x.size,), (1, 1, *x.shape), ()][int(rng.integers(3))]
        return f"shape {shape}", _npy_header(shape, "<f8", body[: 8 * int(np.prod(shape))])
    if op == "d":
        shape = (x.shape[0], x.shape[2], x.shape[1])
        return f"transposed {shape}", _npy_header(shape, "<f8", body)
    if op == "nan":
        y = x.copy()
        y.flat[int(rng.integers(y.size))] = [np.nan, np.inf, 1e200][int(rng.integers(3))]
        return "a value NaN, infinite or over 1e150", _npy_header(
            x.shape, "<f8", y.astype("<f8").tobytes()
        )
    data = _npy_header(x.shape, "<f8", body)
    if op == "version":
        return "format version 9", data[:6] + b"\x09\x00" + data[8:]
    pos = int(rng.integers(8, 80))  # inside the header's dictionary
    return f"header byte {pos} flipped", data[:pos] + bytes([data[pos] ^ 0x55]) + data[pos + 1 :]


def test_fuzz_npy(pool, tmp_path, capsys):
    tally = _Tally("npy")
    x = np.stack([d.resampled(40).x for d in pool.demos])
    marker = tmp_path / "unpickled"
    for i in range(CASES["npy"]):
        what, payload = _npy_case(x, _rng("npy", i), marker)
        path = tmp_path / f"demos_{i}.npy"
        path.write_bytes(payload)
        _run(tally, i, what, path, {}, tmp_path, capsys, path)
    assert not marker.exists(), "a pickled .npy was unpickled"
    tally.check(CASES["npy"])


# --------------------------------------------------------------------------- what it found


def _raw_npy(header_text: str, data: bytes) -> bytes:
    header = header_text.encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + data


#: a header whose bracket never closes: numpy's reader raises tokenize.TokenError, not ValueError
_UNCLOSED = "{'descr': '<f8', 'fortran_order': False, 'shape': (3, 2, }"


def test_regression_npy_header_with_an_unclosed_bracket(tmp_path):
    """Found as npy[1] and npy[44] (a flipped header byte): a TokenError traceback."""
    path = tmp_path / "d.npy"
    path.write_bytes(_raw_npy(_UNCLOSED, b"\0" * 48))
    with pytest.raises(
        InputError,
        match=r"d\.npy: not a readable \.npy array \(\('(unexpected )?EOF in multi-line statement'",
    ):
        load_demos(path)


def test_regression_npz_member_header_with_an_unclosed_bracket(tmp_path):
    """The same header in an NPZ member reached the same traceback through the NPZ reader."""
    path = tmp_path / "d.npz"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("x_0.npy", _raw_npy(_UNCLOSED, b"\0" * 48))
    with pytest.raises(InputError, match=r"field 'x_0': not a readable array \("):
        load_demos(path)


def test_regression_unreadable_header_errors_carry_no_object_address(tmp_path):
    """Found as npy[44]: 'malformed node ... <ast.Name object at 0x7f00...>', different on every run."""
    path = tmp_path / "d.npy"
    path.write_bytes(
        _raw_npy("{'descr': '<f8', 'fortran_order': Flase, 'shape': (3, 2), }", b"\0" * 48)
    )
    with pytest.raises(InputError) as info:
        load_demos(path)
    assert " at 0x" not in str(info.value) and "\n" not in str(info.value)
