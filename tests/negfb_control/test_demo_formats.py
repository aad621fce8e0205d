"""Demonstrations as recordings come: text ids, time columns and units, separators, any case,
folders and globs of one-demonstration files, ``.npy`` arrays; and what stays refused
(unknown columns, absurd time spans, a header unit that disagrees with ``--time-unit``).

Each form is checked against the same demonstrations written as the plain long CSV, and
through ``negfb feedback`` on the bundled planar_simple scene.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from negfb import main
from negfb_control import data
from negfb_control.data import DemoSet, DemoSource, Trajectory, load_demos, save_demos
from negfb_control.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "models" / "scenes" / "planar_simple.toml"

PLAIN = "demo,t,x,y\n0,0.0,0,0\n0,0.5,1,1\n0,1.0,2,0\n1,0.0,0,0\n1,0.7,1,-1\n1,1.4,2,0\n"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _same(a: DemoSet, b: DemoSet) -> None:
    assert len(a) == len(b) and a.labels == b.labels
    for d, e in zip(a.demos, b.demos, strict=True):
        np.testing.assert_array_equal(d.t, e.t)
        np.testing.assert_array_equal(d.x, e.x)


def _same_as_plain(demos: DemoSet, tmp_path: Path) -> None:
    """``demos`` are those of :data:`PLAIN` read as the plain long CSV."""
    _same(demos, load_demos(_write(tmp_path / "plain.csv", PLAIN)))


def _error(path, **options) -> str:
    with pytest.raises(InputError) as info:
        load_demos(path, **options)
    message = str(info.value)
    assert "\n" not in message
    return message


# --- demo ids -------------------------------------------------------------------------


def test_text_demo_ids_in_order_of_first_appearance(tmp_path):
    text = PLAIN.replace("\n0,", "\ntake_b,").replace("\n1,", "\ntake_a,")
    demos = load_demos(_write(tmp_path / "d.csv", text))
    _same_as_plain(demos, tmp_path)  # take_b first, as it comes first


def test_text_ids_interleaved_and_read_in_small_blocks_give_the_same_demonstrations(
    tmp_path, monkeypatch
):
    rng = np.random.default_rng(5)
    lines = ["demo,t,x,y"]
    for k in range(300):
        lines.append(
            f"run-{int(rng.integers(0, 5))}-{'x' * 20},{k * 0.1!r},{rng.normal()!r},{rng.normal()!r}"
        )
    path = _write(tmp_path / "d.csv", "\n".join(lines) + "\n")
    whole = load_demos(path)
    monkeypatch.setattr(data, "_CHUNK_BYTES", 256)
    _same(whole, load_demos(path))
    assert whole.demos[0].n_steps == sum(
        line.startswith(lines[1].split(",")[0] + ",") for line in lines
    )


@pytest.mark.parametrize("name", ["Take", "trial", "EPISODE", "demonstration"])
def test_recorders_names_of_the_demo_column_read_as_demo(name, tmp_path):
    """``Take``, ``trial``, ``episode`` or ``demonstration`` is the take's id, as ``demo`` is."""
    text = PLAIN.replace("demo,", f"{name},", 1).replace("\n0,", "\nA,").replace("\n1,", "\nB,")
    _same_as_plain(load_demos(_write(tmp_path / "d.csv", text)), tmp_path)


def test_a_demo_column_under_two_names_is_refused(tmp_path):
    path = _write(tmp_path / "d.csv", "demo,take,t,x,y\n0,0,0,0,0\n0,0,1,1,1\n")
    assert "field 'take': column gives the demo as demo does; give one" in _error(path)


def test_a_folder_file_with_a_take_column_is_refused_as_one_with_a_demo_column(tmp_path):
    folder = tmp_path / "recs"
    folder.mkdir()
    _write(folder / "a.csv", "Take,t,x,y\n0,0,0,0\n0,1,1,1\n")
    assert "field 'Take': a folder or glob holds one demonstration per file" in _error(folder)


def test_integer_ids_keep_their_meaning_01_is_1(tmp_path):
    demos = load_demos(_write(tmp_path / "d.csv", "demo,t,x,y\n01,0,0,0\n1,1,1,1\n+1,2,2,2\n"))
    assert len(demos) == 1 and demos.demos[0].n_steps == 3


def test_an_empty_demo_id_is_refused_naming_its_line(tmp_path):
    message = _error(_write(tmp_path / "d.csv", "demo,t,x,y\na,0,0,0\n ,1,1,1\n"))
    assert "field 'demo': line 3: empty demo id" in message


def test_too_many_text_ids_are_refused_while_reading(tmp_path, monkeypatch):
    monkeypatch.setattr(data, "MAX_DEMOS", 3)
    path = _write(tmp_path / "d.csv", "demo,t,x,y\n" + "".join(f"id{k},0,0,0\n" for k in range(10)))
    assert "holds 4 demonstrations, more than the 3" in _error(path)


# --- time columns and units -----------------------------------------------------------


@pytest.mark.parametrize(
    "name",
    [
        "time",
        "timestamp",
        "TIME",
        "t[s]",
        "time [ms]",
        "Timestamp[ns]",
        "t[us]",
        "time (s)",
        "t(ms)",
        "time_s",
        "timestamp_ns",
        "t_us",
        "Time_µs",
    ],
)
def test_time_columns_and_header_units_give_the_same_phases(name, tmp_path):
    text = PLAIN.replace("demo,t,", f"demo,{name},")
    _same_as_plain(load_demos(_write(tmp_path / "d.csv", text)), tmp_path)


def test_a_header_unit_that_disagrees_with_time_unit_is_refused(tmp_path):
    path = _write(tmp_path / "d.csv", PLAIN.replace("demo,t,", "demo,t[ns],"))
    assert load_demos(path, time_unit="ns").n_dims == 2
    message = _error(path, time_unit="ms")
    assert (
        str(path) in message
        and "field 't[ns]'" in message
        and "in ns, but --time-unit is ms" in message
    )


def test_unknown_time_unit_and_two_time_columns_are_refused(tmp_path):
    assert "unknown time unit 'min'" in _error(
        _write(tmp_path / "a.csv", PLAIN.replace(",t,", ",t[min],"))
    )
    assert "unknown time unit 'h'" in _error(
        _write(tmp_path / "a.csv", PLAIN.replace(",t,", ",time (h),"))
    )
    # after an underscore only a unit is a unit: anything else is an unknown column
    assert "field 'time_stamp': unknown column; did you mean timestamp?" in _error(
        _write(tmp_path / "a.csv", PLAIN.replace(",t,", ",time_stamp,"))
    )
    message = _error(_write(tmp_path / "a.csv", PLAIN.replace(",t,", ",time_ms,")), time_unit="s")
    assert "the header gives the time in ms, but --time-unit is s" in message
    text = "demo,t,time,x,y\n0,0,0,0,0\n0,1,1,1,1\n"
    assert "field 'time': column gives the time as t does" in _error(
        _write(tmp_path / "b.csv", text)
    )
    with pytest.raises(InputError, match="--time-unit.*unknown unit 'h'"):
        load_demos(tmp_path / "b.csv", time_unit="h")


def test_time_span_is_bounded_after_the_unit(tmp_path):
    """2e9 in seconds is 63 years, refused naming the column; in nanoseconds it is 2 s."""
    path = _write(tmp_path / "d.csv", "time,x,y\n0,0,0\n1e9,1,1\n2e9,2,0\n")
    message = _error(path)
    assert "field 'time': time spans 2e+09 s, more than the 1e+09 s" in message
    assert load_demos(path, time_unit="ns").demos[0].t[1] == 0.5
    ns = _write(tmp_path / "ns.csv", "time[ns],x,y\n0,0,0\n1e9,1,1\n2e9,2,0\n")
    assert load_demos(ns).demos[0].n_steps == 3
    huge = _write(tmp_path / "huge.csv", "demo,t,x,y\n0,-1e308,0,0\n0,1e308,1,1\n")
    assert "field 't': demo 0: time spans -1e+308 to 1e+308: not a finite span" in _error(huge)


def test_npz_labels_and_the_label_option(tmp_path):
    path = tmp_path / "d.npz"
    np.savez(path, x_0=np.zeros((3, 2)), label_0=np.array("over"), x_1=np.ones((3, 2)))
    assert load_demos(path, label="over").labels == ["over", "over"]
    assert "field 'label_0': x_0 is labelled 'over' in the file, but --label is 'under'" in _error(
        path, label="under"
    )


def test_npz_time_stamps_are_bounded_too(tmp_path):
    path = tmp_path / "d.npz"
    np.savez(path, x_0=np.zeros((3, 2)), t_0=np.array([0.0, 1e12, 2e12]))
    assert "field 't_0': x_0: time spans 2e+12 s" in _error(path)
    assert len(load_demos(path, time_unit="ns")) == 1


# --- header case, separators, unknown columns -----------------------------------------


@pytest.mark.parametrize(("sep", "upper"), [(";", False), ("\t", False), (",", True), (";", True)])
def test_separators_and_header_case_are_detected(sep, upper, tmp_path):
    text = PLAIN.replace(",", sep)
    if upper:
        head, rest = text.split("\n", 1)
        text = head.upper() + "\n" + rest
    _same_as_plain(load_demos(_write(tmp_path / "d.csv", text)), tmp_path)


def test_a_decimal_comma_is_named(tmp_path):
    path = _write(tmp_path / "d.csv", "demo;t;x;y\n0;0;0,5;0\n0;1;1;1\n")
    assert "field 'x': line 2: not a number: '0,5' (a decimal comma?" in _error(path)


def test_capital_z_is_the_third_axis_not_dropped(tmp_path):
    """``demo,t,x,y,Z`` was read as 2-D, Z ignored; now it is z, and a 2-D scene refuses it."""
    path = _write(tmp_path / "d.csv", "demo,t,x,y,Z\n0,0,0,0,5\n0,1,1,1,6\n")
    assert load_demos(path).n_dims == 3
    assert "3 dimensions but the scene has dim = 2" in _error(path, n_dims=2)


@pytest.mark.parametrize(
    ("column", "hint"),
    [
        ("lable", "did you mean label?"),
        ("demos", "did you mean demo?"),
        ("takes", "did you mean take?"),
        ("speed", "expected demo, t, time"),
        ("x[mm]", "positions are in the scene's units"),
    ],
)
def test_unknown_columns_are_refused_with_the_closest_known_one(column, hint, tmp_path):
    path = _write(tmp_path / "d.csv", f"demo,t,x,y,{column}\n0,0,0,0,a\n0,1,1,1,a\n")
    message = _error(path)
    assert f"{path}: field '{column}': unknown column; {hint}" in message
    assert f"--ignore-columns {column} drops it" in message


def test_ignore_columns_drops_named_columns_deliberately(tmp_path):
    path = _write(tmp_path / "d.csv", "demo,t,x,y,z,Speed\n0,0,0,0,5,a\n0,1,1,1,6,b\n")
    assert load_demos(path, ignore_columns=["speed"]).n_dims == 3
    assert load_demos(path, ignore_columns="SPEED,z").n_dims == 2  # z dropped on purpose: 2-D
    with pytest.raises(
        InputError, match=r"--ignore-columns: field 'spead': no column of that name in"
    ):
        load_demos(path, ignore_columns=["speed", "spead"])


def test_an_unnamed_column_is_refused(tmp_path):
    path = _write(tmp_path / "d.csv", ",demo,t,x,y\n0,0,0,0,0\n1,0,1,1,1\n")
    assert "line 1: column 1 has no name" in _error(path)


# --- one demonstration per file: a file, a folder, a glob ------------------------------


def test_a_file_without_a_demo_column_is_one_demonstration(tmp_path):
    demos = load_demos(_write(tmp_path / "take1.csv", "t,x,y\n0,0,0\n1,1,1\n2,2,0\n"))
    assert len(demos) == 1 and demos.labels == [None]
    merged = _write(tmp_path / "two.csv", "t,x,y\n0,0,0\n1,1,1\n0,0,0\n1,1,1\n")
    assert "field 't': time must increase strictly" in _error(
        merged
    ) and "no demo column" in _error(merged)


def _folder(tmp_path: Path, labels: tuple[str | None, ...] = (None, None, None)) -> Path:
    folder = tmp_path / "recs"
    folder.mkdir()
    for k, label in enumerate(labels):
        lines = ["Timestamp,X,Y" + (",label" if label else "")]
        for j in range(4):
            lines.append(f"{j * 10 + 100},{j * 0.5},{k + j}" + (f",{label}" if label else ""))
        (folder / f"take{k}.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_a_folder_of_one_demonstration_files_in_name_order(tmp_path):
    folder = _folder(tmp_path)
    (folder / "notes.txt").write_text("recorded on Monday")  # not a demonstration file: ignored
    demos = load_demos(folder)
    assert len(demos) == 3 and demos.source == str(folder)
    assert [d.x[0, 1] for d in demos.demos] == [0.0, 1.0, 2.0]  # take0, take1, take2
    np.testing.assert_allclose(demos.demos[0].t, [0, 1 / 3, 2 / 3, 1])
    assert load_demos(folder, label="over").labels == ["over"] * 3


def test_a_folders_label_column_and_label_option(tmp_path):
    folder = _folder(tmp_path, ("over", "under", None))
    assert load_demos(folder).labels == ["over", "under", None]
    message = _error(
        folder, label="over"
    )  # --label fills in take2's, and must not contradict take1's
    assert (
        "take1.csv: field 'label': demo take1 is labelled 'under' in the file, but --label is 'over'"
        in message
    )
    (folder / "take1.csv").unlink()
    assert load_demos(folder, label="over").labels == ["over", "over"]


def test_a_folder_file_with_a_demo_column_or_another_dimension_is_refused(tmp_path):
    folder = _folder(tmp_path)
    (folder / "all.csv").write_text(PLAIN)
    assert "all.csv: field 'demo': a folder or glob holds one demonstration per file" in _error(
        folder
    )
    (folder / "all.csv").unlink()
    (folder / "zz.csv").write_text("t,x,y,z\n0,0,0,0\n1,1,1,1\n")
    assert "zz.csv: has 3 coordinates" in _error(folder)


def test_a_folder_name_given_twice_and_empty_folders_are_refused(tmp_path):
    folder = _folder(tmp_path)
    np.save(folder / "take1.npy", np.zeros((4, 2)))
    assert "take1.npy: gives demonstration 'take1'" in _error(folder)
    (tmp_path / "empty").mkdir()
    assert "folder holds no .csv, .tsv or .npy file" in _error(tmp_path / "empty")
    (tmp_path / "empty" / "set.npz").write_bytes(b"")
    assert "set.npz: an NPZ holds a set of demonstrations: give it on its own" in _error(
        tmp_path / "empty"
    )
    assert "no such demonstrations file or folder" in _error(tmp_path / "nowhere")


def test_folder_limits_count_every_file(tmp_path, monkeypatch):
    folder = _folder(tmp_path)
    monkeypatch.setattr(data, "MAX_DEMOS", 2)
    assert "holds 3 demonstration files, more than the 2 allowed" in _error(folder)
    monkeypatch.setattr(data, "MAX_DEMOS", 100)
    monkeypatch.setattr(data, "MAX_ROWS", 10)
    assert "take2.csv: has more than 2 rows" in _error(folder)  # 4 + 4 rows read, 2 left
    monkeypatch.setattr(data, "MAX_ROWS", 100)
    monkeypatch.setattr(data, "MAX_CSV_BYTES", 100)
    assert "more than the 0 MiB demonstrations may take" in _error(folder)


def test_a_glob_of_one_demonstration_files(tmp_path):
    folder = _folder(tmp_path)
    demos = load_demos(str(folder / "take[02].csv"))
    assert len(demos) == 2 and [d.x[0, 1] for d in demos.demos] == [0.0, 2.0]
    assert "matches no file" in _error(str(folder / "*.tsv"))
    (folder / "take5.tsv").write_text("t\tx\ty\n0\t5\t5\n1\t6\t6\n")
    assert [d.x[0, 0] for d in load_demos(str(folder / "take[05].*sv")).demos] == [0.0, 5.0]
    (folder / "take9.txt").write_text("t,x,y\n")
    assert "take9.txt: matched by" in _error(str(folder / "take*"))


def test_a_tsv_file_is_read_as_its_csv(tmp_path):
    tsv = _write(tmp_path / "takes.TSV", PLAIN.replace(",", "\t"))
    _same_as_plain(load_demos(tsv), tmp_path)
    assert "unknown demonstrations format '.txt'; expected .csv, .tsv, .npz or .npy" in _error(
        _write(tmp_path / "takes.txt", PLAIN)
    )


# --- .npy -----------------------------------------------------------------------------


def test_npy_of_n_demonstrations_and_of_one(tmp_path):
    x = np.random.default_rng(1).normal(size=(3, 20, 2))
    np.save(tmp_path / "three.npy", x)
    np.save(tmp_path / "one.npy", x[1].astype(np.float32))
    three, one = load_demos(tmp_path / "three.npy"), load_demos(tmp_path / "one.npy", label="over")
    assert len(three) == 3 and np.array_equal(three.demos[2].x, x[2])
    np.testing.assert_array_equal(three.demos[0].t, np.linspace(0, 1, 20))
    assert len(one) == 1 and one.labels == ["over"] and np.allclose(one.demos[0].x, x[1], atol=1e-6)


def _npy_header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()


@pytest.mark.parametrize(
    ("payload", "expected"),
    [
        (
            _npy_header((10**6, 10**6, 2)) + b"\0" * 64,
            "has 1,000,000,000,000 rows, more than the 10,000,000",
        ),
        (_npy_header((100, 10**5, 3)) + b"\0" * 64, "needs 240,000,000 bytes"),
        (_npy_header((3, 10, 2)) + b"\0" * 80, "is truncated: shape (3, 10, 2)"),
        (_npy_header((3,), "|O") + b"\x80\x04evil", "cannot be read without unpickling"),
        (b"not an npy file at all", "not a readable .npy array"),
    ],
)
def test_bad_npy_is_refused_from_its_header(payload, expected, tmp_path, monkeypatch):
    monkeypatch.setattr(data, "MAX_NPZ_BYTES", 100 << 20)
    path = tmp_path / "d.npy"
    path.write_bytes(payload)
    message = _error(path)
    assert message.startswith(f"{path}: ") and expected in message


@pytest.mark.parametrize(
    ("array", "expected"),
    [
        (np.zeros((3, 2, 20)), "has 20 coordinates per sample"),
        (np.zeros((3, 2, 20)), "is it transposed?"),
        (
            np.concatenate([np.linspace(0, 2, 9)[:, None], np.ones((9, 3))], axis=1),
            "its first column rises in every demonstration, like a time stamp",
        ),
        (  # four coordinates that are not a time stamp and three others
            np.concatenate([np.ones((9, 1)), np.ones((9, 3))], axis=1),
            "has 4 coordinates per sample; expected shape (n, T, d) or (T, d) with d = 2 or 3 "
            "(got (9, 4): is it transposed?)",
        ),
        (
            np.zeros(20),
            "must have shape (n, T, d) for n demonstrations or (T, d) for one; got (20,)",
        ),
        (np.zeros((2, 1, 2)), "needs at least two samples"),
        (np.array([["a", "b"], ["c", "d"]]), "must be numeric"),
        (np.full((4, 2), np.nan), "NaN or infinity"),
    ],
)
def test_npy_of_the_wrong_shape_or_values(array, expected, tmp_path):
    np.save(tmp_path / "d.npy", array)
    assert expected in _error(tmp_path / "d.npy")


def test_an_npy_with_a_time_column_for_a_2d_scene_is_named_so(tmp_path):
    """(T, 3) is a valid 3-D recording, so it loads; against a 2-D scene the error says why."""
    t = np.linspace(0.0, 2.0, 9)
    np.save(tmp_path / "d.npy", np.column_stack([t, np.sin(t), np.cos(t)]))
    assert load_demos(tmp_path / "d.npy").n_dims == 3
    message = _error(tmp_path / "d.npy", n_dims=2)
    assert "3 dimensions but the scene has dim = 2 (its first column rises" in message
    # a 3-D path that does not rise along its first axis gets no time-stamp hint
    np.save(tmp_path / "d.npy", np.column_stack([np.sin(t), t, np.cos(t)]))
    assert _error(tmp_path / "d.npy", n_dims=2).endswith("but the scene has dim = 2")


def test_npy_in_a_folder_holds_one_demonstration(tmp_path):
    folder = _folder(tmp_path)
    np.save(folder / "take7.npy", np.zeros((2, 5, 2)))
    assert "take7.npy: must have shape (T, d), one demonstration per file" in _error(folder)
    np.save(folder / "take7.npy", np.column_stack([np.linspace(0, 1, 5), np.linspace(0, 1, 5)]))
    assert len(load_demos(folder)) == 4


# --- options --------------------------------------------------------------------------


def test_demo_source_carries_the_options_and_bad_options_are_named(tmp_path):
    path = _write(tmp_path / "d.csv", PLAIN.replace("demo,t,", "demo,t[ms],"))
    assert load_demos(DemoSource(str(path), time_unit="ms", label="over")).labels == [
        "over",
        "over",
    ]
    with pytest.raises(InputError, match="--label: must be a printable name"):
        load_demos(path, label=" ")
    with pytest.raises(TypeError):
        load_demos(DemoSource(str(path)), label="over")


# --- through the command line ---------------------------------------------------------


@pytest.fixture(scope="module")
def pool():
    from negfb.wiring import load_task

    _, demos, _ = load_task("planar_simple", None, None, seed=0)
    return demos.subset([0, 1, 10, 11])  # two over, two under


def _recording_csv(pool: DemoSet, path: Path) -> None:
    """The pool as a ROS-like export: text ids, a time column in ms, semicolons, capitals."""
    lines = ["Demo;Time[ms];X;Y;Label"]
    for k, d in enumerate(pool.demos):
        lines += [
            f"take{k};{float(1000 * (5 + 3 * t))!r};{float(x)!r};{float(y)!r};{d.label}"
            for t, (x, y) in zip(d.t, d.x, strict=True)
        ]
    path.write_text("\n".join(lines) + "\n")


def _recordings_folder(pool: DemoSet, folder: Path) -> None:
    folder.mkdir()
    for k, d in enumerate(pool.demos):
        rows = "".join(
            f"{float(1.7e18 + 1e9 * t)!r},{float(x)!r},{float(y)!r},{d.label}\n"
            for t, (x, y) in zip(d.t, d.x, strict=True)
        )
        (folder / f"rec_{k:02d}.csv").write_text("timestamp[ns],x,y,label\n" + rows)


def _npy(pool: DemoSet, path: Path) -> None:
    np.save(path, np.stack([d.resampled(60).x for d in pool.demos]))


@pytest.mark.parametrize("form", ["csv", "folder", "glob", "npy"])
def test_feedback_runs_on_every_form(form, pool, tmp_path, capsys):
    if form == "csv":
        demos = tmp_path / "recording.csv"
        _recording_csv(pool, demos)
    elif form == "npy":
        demos = tmp_path / "demos.npy"
        _npy(pool, demos)
    else:
        _recordings_folder(pool, tmp_path / "recs")
        demos = tmp_path / "recs" if form == "folder" else tmp_path / "recs" / "rec_*.csv"
    expected = load_demos(demos)
    assert len(expected) == 4
    if form != "npy":
        assert expected.labels == pool.labels
        for d, e in zip(pool.demos, expected.demos, strict=True):
            np.testing.assert_allclose(d.t, e.t, atol=1e-6)
            np.testing.assert_array_equal(d.x, e.x)
    out = tmp_path / "out"
    code = main(
        [
            "feedback",
            "--scene",
            str(SCENE),
            "--demos",
            str(demos),
            "--trials",
            "1",
            "--cycles",
            "1",
            "--out",
            str(out),
            "--quiet",
            "--no-plots",
        ]
    )
    assert code == 0, capsys.readouterr().err
    assert (out / "results.json").is_file()
    assert "4 demos" in capsys.readouterr().out


@pytest.mark.parametrize("form", ["csv", "folder", "npy"])
def test_a_plan_comes_out_of_every_form(form, pool, tmp_path, capsys):
    """The README's ``negfb plan`` on a recording in each new form (text ids and ``time`` in
    ms, a folder of ``timestamp[ns]`` files, an ``.npy``): a plan CSV from start to goal."""
    if form == "csv":
        demos = tmp_path / "recording.csv"
        _recording_csv(pool, demos)
    elif form == "npy":
        demos = tmp_path / "demos.npy"
        _npy(pool, demos)
    else:
        _recordings_folder(pool, tmp_path / "recs")
        demos = tmp_path / "recs"
    plan = tmp_path / "plan.csv"
    code = main(["plan", "--scene", str(SCENE), "--demos", str(demos), "--out", str(plan)])
    assert code == 0, capsys.readouterr().err
    rows = np.loadtxt(plan, delimiter=",", skiprows=1)
    assert (
        plan.read_text().splitlines()[0] == "t,x,y"
        and rows.shape[1] == 3
        and np.all(np.isfinite(rows))
    )
    from negfb_control.scene import load_scene

    scene = load_scene(SCENE)
    np.testing.assert_allclose(rows[0, 1:], scene.start, atol=1e-9)
    np.testing.assert_allclose(rows[-1, 1:], scene.goal, atol=1e-9)


@pytest.mark.parametrize(
    ("extra", "file_text", "names"),
    [
        (["--time-unit", "s"], "demo,t[ms],x,y\n0,0,0,0\n0,1,1,1\n", ["t[ms]", "--time-unit is s"]),
        ([], "demo,t,x,y,speed\n0,0,0,0,1\n0,1,1,1,1\n", ["field 'speed': unknown column"]),
        (
            ["--ignore-columns", "speed,spead"],
            "demo,t,x,y,speed\n0,0,0,0,1\n0,1,1,1,1\n",
            ["--ignore-columns", "spead"],
        ),
        (["--label", ""], PLAIN, ["--label"]),
        (["--time-unit", "h"], PLAIN, ["--time-unit", "unknown unit 'h'"]),
        ([], "demo,t,x,y\n0,-1e308,0,0\n0,1e308,1,1\n", ["field 't'", "not a finite span"]),
    ],
)
def test_feedback_refuses_bad_demonstration_options_in_one_line(
    extra, file_text, names, tmp_path, capsys
):
    demos = _write(tmp_path / "d.csv", file_text)
    out = tmp_path / "out"
    code = main(
        [
            "feedback",
            "--scene",
            str(SCENE),
            "--demos",
            str(demos),
            "--trials",
            "1",
            "--cycles",
            "1",
            "--out",
            str(out),
            "--quiet",
            *extra,
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and err.startswith("negfb: error: ")
    assert all(name in err for name in names), err
    assert not out.exists()


def test_feedback_refuses_reading_options_without_demos(tmp_path, capsys):
    code = main(
        [
            "feedback",
            "--scene",
            str(SCENE),
            "--label",
            "over",
            "--trials",
            "1",
            "--cycles",
            "1",
            "--out",
            str(tmp_path / "out"),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert (
        code == 2
        and err == "negfb: error: --label: sets how --demos is read, but no --demos is given"
    )


def test_save_demos_round_trip_is_unchanged(tmp_path):
    """The writer's own files (integer ids, t, lower case) still load to what was saved."""
    demos = DemoSet(
        (
            Trajectory(np.linspace(0, 1, 5), np.arange(10.0).reshape(5, 2), "over"),
            Trajectory(np.linspace(0, 1, 4), np.arange(8.0).reshape(4, 2), "under"),
        )
    )
    for name in ("d.csv", "d.npz"):
        save_demos(demos, tmp_path / name)
        _same(load_demos(tmp_path / name), demos)
