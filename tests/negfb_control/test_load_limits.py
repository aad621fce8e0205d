"""Bounded demonstration loaders: sizes, shapes and values checked before they cost memory."""

from __future__ import annotations

import ast
import io
import zipfile

import numpy as np
import pytest

from negfb_control import data
from negfb_control.data import Trajectory, load_demos
from negfb_control.errors import InputError


def _npy_header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()


def _zip(path, members: dict[str, bytes], compression: int = zipfile.ZIP_DEFLATED) -> None:
    with zipfile.ZipFile(path, "w", compression) as z:
        for name, payload in members.items():
            z.writestr(name, payload)


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


# --- NPZ ------------------------------------------------------------------------------


def test_npz_member_too_large_uncompressed_is_refused_before_decompressing(tmp_path, monkeypatch):
    monkeypatch.setattr(data, "MAX_MEMBER_BYTES", 1 << 20)
    path = tmp_path / "bomb.npz"
    _zip(path, {"x_0.npy": _npy(np.zeros((200_000, 2)))})  # 3.2 MB of zeros, a few KB compressed
    assert path.stat().st_size < 50_000
    reads = []
    real_read = zipfile.ZipExtFile.read
    monkeypatch.setattr(
        zipfile.ZipExtFile, "read", lambda self, *a: reads.append(a) or real_read(self, *a)
    )
    with pytest.raises(InputError) as info:
        load_demos(path)
    assert (
        "field 'x_0'" in str(info.value)
        and "uncompressed" in str(info.value)
        and "1 MiB" in str(info.value)
    )
    assert reads == []  # refused from the zip header alone


def test_npz_header_claiming_a_trillion_rows_is_refused_not_a_memory_error(tmp_path):
    path = tmp_path / "huge.npz"
    _zip(path, {"x_0.npy": _npy_header((10**12, 2)) + b"\0" * 64})
    with pytest.raises(InputError) as info:
        load_demos(path)
    assert "field 'x_0'" in str(info.value) and "1,000,000,000,000 rows" in str(info.value)
    assert f"{data.MAX_ROWS:,}" in str(info.value)


def test_npz_header_whose_array_would_exceed_the_member_limit(tmp_path):
    path = tmp_path / "wide.npz"
    _zip(path, {"x_0.npy": _npy_header((1000, 10**8)) + b"\0" * 64})
    with pytest.raises(InputError, match=r"needs 800,000,000,000 bytes, more than the 256 MiB"):
        load_demos(path)


def test_npz_member_shorter_than_its_header_says(tmp_path):
    path = tmp_path / "short.npz"
    _zip(path, {"x_0.npy": _npy_header((1000, 2)) + b"\0" * 80})
    with pytest.raises(InputError, match=r"field 'x_0': is truncated: shape \(1000, 2\)"):
        load_demos(path)


def test_npz_members_together_over_the_total_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(data, "MAX_NPZ_BYTES", 10_000)
    path = tmp_path / "many.npz"
    np.savez(path, **{f"x_{i}": np.zeros((300, 2)) for i in range(3)})
    with pytest.raises(InputError, match="uncompressed, more than the 0 MiB allowed"):
        load_demos(path)


@pytest.mark.parametrize(
    ("arrays", "member", "expected"),
    [
        (
            {"x_0": np.zeros((3, 2)), "t_0": np.array(["0", "1", "2"])},
            "t_0",
            "must be numeric, got dtype <U1",
        ),
        (
            {"x_0": np.zeros((3, 2)), "t_0": np.array([0, 1, 2], dtype=complex)},
            "t_0",
            "must be numeric",
        ),
        ({"x_0": np.zeros((3, 2)), "label_0": np.array("")}, "label_0", "is empty"),
        (
            {"x_0": np.zeros((3, 2)), "label_0": np.array([], dtype="U3")},
            "label_0",
            "must hold one string, holds 0",
        ),
        ({"x_0": np.zeros((3, 2)), "label_0": np.array(3.0)}, "label_0", "must be text"),
    ],
)
def test_npz_bad_times_and_labels_name_the_member(arrays, member, expected, tmp_path):
    path = tmp_path / "d.npz"
    np.savez(path, **arrays)
    with pytest.raises(InputError) as info:
        load_demos(path)
    assert f"field '{member}'" in str(info.value) and expected in str(info.value)


def test_npz_object_label_and_object_times_are_refused_unopened(tmp_path):
    for member in ("t_0", "label_0"):
        path = tmp_path / f"{member}.npz"
        _zip(
            path,
            {
                "x_0.npy": _npy(np.zeros((3, 2))),
                f"{member}.npy": _npy_header((3,), "|O") + b"\x80\x04evil",
            },
        )
        with pytest.raises(InputError) as info:
            load_demos(path)
        assert f"field '{member}'" in str(info.value) and "without unpickling" in str(info.value)


def test_npz_bad_crc_is_a_named_input_error(tmp_path):
    path = tmp_path / "crc.npz"
    _zip(path, {"x_0.npy": _npy(np.arange(8.0).reshape(4, 2))}, zipfile.ZIP_STORED)
    raw = bytearray(path.read_bytes())
    at = raw.index(np.arange(8.0).tobytes())
    raw[at + 9] ^= 0xFF  # flip data bytes, not the header
    path.write_bytes(bytes(raw))
    with pytest.raises(InputError, match=r"field 'x_0': not a readable array .*CRC"):
        load_demos(path)


def test_npz_valid_files_load_as_before(tmp_path):
    path = tmp_path / "ok.npz"
    x0, x1 = (
        np.random.default_rng(0).normal(size=(5, 3)),
        np.asfortranarray(np.arange(12.0).reshape(4, 3)),
    )
    np.savez_compressed(
        path, x_0=x0, t_0=np.arange(5).astype(">i4") * 2, label_0=np.array("over"), x_1=x1
    )
    demos = load_demos(path)
    assert np.array_equal(demos.demos[0].x, x0) and np.array_equal(demos.demos[1].x, x1)
    assert np.array_equal(demos.demos[0].t, np.linspace(0, 1, 5)) and demos.labels == ["over", None]


# --- CSV ------------------------------------------------------------------------------


def test_csv_duplicated_column_is_refused_naming_it(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("demo,t,x,y,x\n0,0,0,0,5\n0,1,1,1,6\n")
    with pytest.raises(InputError, match=r"field 'x': column appears 2 times in the header"):
        load_demos(path)


def test_csv_field_longer_than_the_limit_is_refused(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("demo,t,x,y,label\n0,0,0,0,a\n0,1,1,1," + "a" * 200_000 + "\n")
    with pytest.raises(
        InputError, match=r"field 'label': line 3: field longer than 4096 characters"
    ):
        load_demos(path)


def test_csv_line_longer_than_a_block_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(data, "_CHUNK_BYTES", 1024)
    path = tmp_path / "d.csv"
    path.write_text("demo,t,x,y\n0,0,0,0\n0,1,1," + "1" * 5000)
    with pytest.raises(InputError, match="line 3 is longer than 1024 bytes"):
        load_demos(path)


def test_csv_more_rows_than_the_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(data, "MAX_ROWS", 10)
    path = tmp_path / "d.csv"
    path.write_text("demo,t,x,y\n" + "".join(f"0,{k},0,0\n" for k in range(11)))
    with pytest.raises(InputError, match="more than 10 rows"):
        load_demos(path)
    path.write_text("demo,t,x,y\n" + "".join(f"0,{k},0,0\n" for k in range(10)))
    assert load_demos(path).demos[0].n_steps == 10


def test_csv_file_larger_than_the_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(data, "MAX_CSV_BYTES", 100)
    path = tmp_path / "d.csv"
    path.write_text("demo,t,x,y\n" + "".join(f"0,{k},0,0\n" for k in range(30)))
    with pytest.raises(InputError, match="at most 0 MiB"):
        load_demos(path)


def test_csv_more_demonstrations_than_the_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(data, "MAX_DEMOS", 2)
    path = tmp_path / "d.csv"
    path.write_text("demo,t,x,y\n" + "".join(f"{d},{k},0,0\n" for d in range(3) for k in range(2)))
    with pytest.raises(InputError, match="holds 3 demonstrations, more than the 2"):
        load_demos(path)


def test_csv_positions_of_1e308_are_refused(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("demo,t,x,y\n0,0,0,0\n0,1,1e308,0\n")
    with pytest.raises(
        InputError, match=r"field 'x': line 3: 1e\+308 exceeds 1e\+150 in magnitude"
    ):
        load_demos(path)


def test_csv_time_span_of_1e308_is_refused_naming_the_column(tmp_path):
    """A file's span is bounded (1e9 s); the API's ``from_times`` still gives finite phases for it."""
    path = tmp_path / "d.csv"
    path.write_text("demo,t,x,y\n0,-1e308,0,0\n0,0,1,1\n0,1e308,2,0\n")
    with pytest.raises(
        InputError, match=r"field 't': demo 0: time spans -1e\+308 to 1e\+308: not a finite span"
    ):
        load_demos(path)
    demo = Trajectory.from_times(np.array([-1e308, 0.0, 1e308]), np.zeros((3, 2)))
    assert np.all(np.isfinite(demo.t)) and np.allclose(demo.t, [0.0, 0.5, 1.0])


def test_csv_time_stamps_too_close_for_their_span_are_refused(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text(
        "demo,t,x,y\n0,-1e8,0,0\n0,1e-300,1,1\n0,2e-300,1,2\n0,1e8,2,0\n"
    )  # within the span bound
    with pytest.raises(InputError, match="field 'demo 0': time stamps too close for their span"):
        load_demos(path)


def test_csv_read_in_small_blocks_gives_the_same_demonstrations(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    lines = ["demo,t,x,y,label"]
    for k in range(400):  # interleaved demos, long labels, a blank line and a quoted field
        d = int(rng.integers(0, 7))
        lines.append(
            f"{d},{k * 0.01!r},{rng.normal()!r},{rng.normal()!r},label_number_{d}_is_rather_long"
        )
    lines.insert(100, "")
    lines[200] = lines[200].replace("label_", '"label_', 1) + '"'
    path = tmp_path / "d.csv"
    path.write_text("\n".join(lines) + "\n")
    whole = load_demos(path)
    monkeypatch.setattr(data, "_CHUNK_BYTES", 256)
    blocks = load_demos(path)
    assert [d.label for d in whole.demos] == [d.label for d in blocks.demos]
    assert [d.label for d in whole.demos][
        0
    ] == f"label_number_{lines[1].split(',')[0]}_is_rather_long"
    for a, b in zip(whole.demos, blocks.demos, strict=True):
        assert np.array_equal(a.t, b.t) and np.array_equal(a.x, b.x)


def test_csv_error_in_a_later_block_names_its_line(tmp_path, monkeypatch):
    monkeypatch.setattr(data, "_CHUNK_BYTES", 64)
    path = tmp_path / "d.csv"
    rows = [f"0,{k},0,0" for k in range(50)]
    rows[40] = "0,40,nan,0"
    path.write_text("demo,t,x,y\n" + "\n".join(rows) + "\n")
    with pytest.raises(InputError, match="field 'x': line 42: NaN or infinity"):
        load_demos(path)


def test_csv_several_labels_across_blocks(tmp_path, monkeypatch):
    monkeypatch.setattr(data, "_CHUNK_BYTES", 64)
    path = tmp_path / "d.csv"
    path.write_text(
        "demo,t,x,y,label\n" + "".join(f"0,{k},0,0,{'a' if k < 20 else 'b'}\n" for k in range(40))
    )
    with pytest.raises(InputError, match=r"field 'label': demo 0 has several labels \['a', 'b'\]"):
        load_demos(path)


def test_limits_are_stated_in_the_module_docstring():
    doc = data.__doc__
    for value in ("1 GiB", "10 million", "4,096", "256 MiB", "100,000", "1e150"):
        assert value in doc
    assert ast.literal_eval("10_000_000") == data.MAX_ROWS and data.MAX_MEMBER_BYTES == 256 << 20


def test_csv_with_a_byte_order_mark_loads_as_without(tmp_path):
    """Spreadsheets save UTF-8 CSV with a BOM; it used to be refused as a missing 'demo' column."""
    plain = tmp_path / "plain.csv"
    plain.write_text("demo,t,x,y\n0,0.0,0.0,0.0\n0,1.0,1.0,2.0\n1,0.0,0.0,0.5\n1,2.0,1.0,1.5\n")
    marked = tmp_path / "bom.csv"
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    a, b = load_demos(plain), load_demos(marked)
    assert len(a) == len(b) == 2
    for d, e in zip(a.demos, b.demos, strict=True):
        np.testing.assert_array_equal(d.t, e.t)
        np.testing.assert_array_equal(d.x, e.x)
