"""Crafted recordings and run folders for ``negfb replay``: each refused in one line naming the
file and the array or field, before anything is allocated for it or Drake draws anything.

The recordings are made here (a short, valid one, then one array or field changed), not
by the Drake executor: what is tested is the reader, and this keeps the file fast.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from negfb import main
from negfb_control.errors import InputError

N = 11
HOME = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.04, 0.04]
TOOL = [0.307, 0.0, 0.487]


def valid_arrays() -> dict[str, np.ndarray]:
    """The arrays of a valid 1 s recording of the arm at rest, the cube in the hand."""
    q = np.tile(HOME, (N, 1))
    p = np.tile(TOOL, (N, 1))
    return {
        "t": np.linspace(0.0, 1.0, N),
        "q": q,
        "cube_quat": np.tile([0.0, 1.0, 0.0, 0.0], (N, 1)),
        "cube_p": p,
        "p_WT": p,
        "p_WT_ref": p,
        "plan_q": q[:, :7].copy(),
        "plan_times": np.linspace(0.0, 1.0, N),
        "plan_p": p,
        "contact_point": np.full(3, np.nan),
    }


def valid_meta() -> dict:
    from models.franka.task import FRANKA_SCENE

    return {
        "version": 1,
        "scene": str(FRANKA_SCENE),
        "outcome": {
            "status": "collision",
            "where": {"body": "panda_hand", "obstacle": "box", "t": 0.5},
            "min_clearance": -0.01,
            "details": {"drake": "simulated"},
        },
    }


def write_npz(path: Path, arrays: dict[str, np.ndarray], meta: dict | bytes | None = None) -> Path:
    """An NPZ of ``arrays`` and the JSON ``meta`` (the default: :func:`valid_meta`), unchecked."""
    meta = valid_meta() if meta is None else meta
    raw = meta if isinstance(meta, bytes) else json.dumps(meta).encode()
    buf = io.BytesIO()
    np.savez(buf, **arrays, meta=np.frombuffer(raw, dtype=np.uint8))
    path.write_bytes(buf.getvalue())
    return path


def _changed(**changes) -> dict[str, np.ndarray]:
    arrays = valid_arrays()
    arrays.update(changes)
    return arrays


def _meta_where_t(value) -> dict:
    meta = valid_meta()
    meta["outcome"]["where"]["t"] = value
    return meta


def _one_error_line(capsys, code: int) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("negfb: error: "), (code, err)
    return err[0]


def test_a_valid_recording_loads(tmp_path):
    from sims.replay import load_recording

    rec = load_recording(write_npz(tmp_path / "ok.npz", valid_arrays()))
    assert rec.status == "collision" and rec.q.shape == (N, 9)


# (what, arrays, meta, the array or field the error names)
CRAFTED = [
    ("contact point of length 1", _changed(contact_point=np.array([0.1])), None, "contact_point"),
    ("all-NaN q", _changed(q=np.full((N, 9), np.nan)), None, "q"),
    ("q with 3 columns", _changed(q=np.zeros((N, 3))), None, "q"),
    ("plan_p of 1 column", _changed(plan_p=np.zeros((N, 1))), None, "plan_p"),
    ("2-D t", _changed(t=np.linspace(0, 1, N)[:, None]), None, "t"),
    ("zero quaternions", _changed(cube_quat=np.zeros((N, 4))), None, "cube_quat"),
    ("where.t a string", valid_arrays(), _meta_where_t("soon"), "where.t"),
    ("last time stamp 1e5 s", _changed(t=np.r_[np.linspace(0, 1, N - 1), 1e5]), None, "t"),
    ("last time stamp 1e9 s", _changed(t=np.r_[np.linspace(0, 1, N - 1), 1e9]), None, "t"),
    ("complex q", _changed(q=np.tile(HOME, (N, 1)).astype(complex)), None, "q"),
    ("boolean t", _changed(t=np.ones(N, dtype=bool)), None, "t"),
    ("time that decreases", _changed(t=np.linspace(1, 0, N)), None, "t"),
    (
        "plan_times of another length",
        _changed(plan_times=np.linspace(0, 1, N + 1)),
        None,
        "plan_times",
    ),
    ("a position of 1e300 m", _changed(cube_p=np.full((N, 3), 1e300)), None, "cube_p"),
    (
        "no samples",
        {k: v[:0] if v.ndim and len(v) == N else v for k, v in valid_arrays().items()},
        None,
        "t",
    ),
    ("missing p_WT", {k: v for k, v in valid_arrays().items() if k != "p_WT"}, None, "p_WT"),
    ("meta not JSON", valid_arrays(), b"{not json", "meta"),
    ("meta a list", valid_arrays(), b"[1, 2]", "meta"),
    (
        "status a number",
        valid_arrays(),
        {**valid_meta(), "outcome": {"status": 3}},
        "outcome.status",
    ),
]


@pytest.mark.parametrize("what, arrays, meta, field", CRAFTED, ids=[c[0] for c in CRAFTED])
def test_a_crafted_recording_is_refused_naming_file_and_array(
    what, arrays, meta, field, tmp_path, capsys
):
    from sims.replay import load_recording

    path = write_npz(tmp_path / "crafted.npz", arrays, meta)
    with pytest.raises(InputError) as err:
        load_recording(path)
    assert str(path) in str(err.value) and field in str(err.value) and "\n" not in str(err.value)
    html = tmp_path / "out" / "replay.html"
    line = _one_error_line(capsys, main(["replay", str(path), "--html", str(html)]))
    assert str(path) in line and field in line
    assert not html.parent.exists()


def test_a_header_claiming_a_huge_array_is_refused_before_it_is_read(tmp_path):
    """A member whose header claims 10^12 rows (8 TB) is refused from its header alone."""
    from sims.replay import MAX_SAMPLES, load_recording

    header = repr({"descr": "<f8", "fortran_order": False, "shape": (10**12, 9)}).encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    npy = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + b"\0" * 64
    path = write_npz(tmp_path / "huge.npz", {k: v for k, v in valid_arrays().items() if k != "q"})
    with zipfile.ZipFile(path, "a") as z:
        z.writestr("q.npy", npy)
    with pytest.raises(
        InputError, match=rf"field 'q': has {10**12} samples, more than the {MAX_SAMPLES}"
    ):
        load_recording(path)


def test_a_hand_made_recording_is_checked_by_replay_before_drawing():
    import dataclasses

    from sims.replay import Recording, replay

    arrays = valid_arrays()
    rec = Recording(**arrays, scene=valid_meta()["scene"], outcome={})
    bad = dataclasses.replace(rec, cube_quat=np.zeros((N, 4)))
    with pytest.raises(InputError, match="cube_quat"):
        replay(bad, meshcat=object())  # refused before the meshcat is touched


def test_the_animation_is_decimated_to_max_frames():
    from sims.replay import MAX_FRAMES, frame_times

    assert len(frame_times(np.linspace(0, 1, 5), 1 / 30)) == 31
    for span, period in ((600.0, 1 / 30), (2.0, 1e-300), (120.0, 1e-3)):
        f = frame_times(np.array([0.0, span]), period)
        assert len(f) <= MAX_FRAMES and f[0] == 0 and f[-1] <= span + 1e-9 and f[-1] > 0.99 * span
        assert np.all(np.diff(f) > 0)


@pytest.mark.parametrize("seconds", ["1e308", "inf", "nan", "-5", "86401"])
def test_serve_out_of_range_is_refused(seconds, tmp_path, capsys):
    path = write_npz(tmp_path / "ok.npz", valid_arrays())
    line = _one_error_line(capsys, main(["replay", str(path), "--serve", seconds]))
    assert "--serve" in line


def test_force_is_an_option_of_replay():
    import argparse

    from negfb import replay_cmd

    parser = argparse.ArgumentParser()
    replay_cmd.register(parser.add_subparsers())
    assert parser.parse_args(["replay", "x.npz", "--force"]).force
    assert not parser.parse_args(["replay", "x.npz"]).force


def _run_folder(tmp_path: Path, lines: list[str]) -> Path:
    run = tmp_path / "run"
    (run / "recordings").mkdir(parents=True)
    write_npz(run / "recordings" / "a.npz", valid_arrays())
    (run / "cycles.jsonl").write_text("".join(line + "\n" for line in lines))
    return run


def _line(drop: str | None = None, **changes: object) -> str:
    """A whole line of ``cycles.jsonl`` naming ``recordings/a.npz``, with ``changes`` made and ``drop`` left out."""
    from negfb_control.feedback import CycleRecord

    record = CycleRecord(
        0,
        "poe",
        "collision",
        {},
        0.1,
        {},
        10,
        {},
        details={"recording": "recordings/a.npz"},
        trial=0,
    ).to_json()
    record.update(changes)
    record.pop(drop, None)
    return json.dumps(record)


GOOD_LINE = _line()


@pytest.mark.parametrize(
    "line, names",
    [
        ("{not json", "line 1"),
        ('["a list"]', "line 1"),
        (_line(drop="trial"), "'trial'"),
        (_line(drop="cycle"), "'cycle'"),
        (_line(trial="0"), "'trial'"),
        (_line(cycle=True), "'cycle'"),
        (_line(method=5), "'method'"),
        (_line(success="no"), "'success'"),
    ],
    ids=[
        "not-json",
        "a-list",
        "no-trial",
        "no-cycle",
        "trial-string",
        "cycle-bool",
        "method-number",
        "success-string",
    ],
)
def test_a_bad_cycles_line_is_refused_naming_it(line, names, tmp_path, capsys):
    run = _run_folder(tmp_path, [line, GOOD_LINE])
    out = _one_error_line(capsys, main(["replay", str(run)]))
    assert "cycles.jsonl" in out and names in out


def test_a_recording_path_too_long_for_the_system_is_no_file(tmp_path):
    from sims.replay import find_recordings

    long = _line(cycle=1, details={"recording": "x" * 5000 + ".npz"})
    run = _run_folder(
        tmp_path,
        [
            GOOD_LINE,
            long,
            _line(cycle=2, details={"recording": "a\u0000b.npz"}),
        ],
    )
    assert [r.cycle for r, _ in find_recordings(run)] == [0]


def test_describe_names_run_method_executor_outcome_and_simulation():
    from negfb_control.feedback import CycleRecord
    from sims.replay import Recording, describe

    arrays = valid_arrays()
    fault = {
        "status": "execution_failed",
        "where": {"kind": "bad_command", "reason": "value 3 is nan"},
        "details": {"drake": "simulated"},
    }
    rec = Recording(**arrays, scene="models/scenes/franka_pick_place.toml", outcome=fault)
    record = CycleRecord(5, "poe", "execution_failed", {}, 0.0, {}, 10, {}, trial=2)
    title, lines = describe(rec, record, {"task": "franka", "executor": "hil"})
    for piece in (
        "franka",
        "trial 2, cycle 5",
        "poe",
        "executor hil",
        "execution_failed",
        "bad_command",
        "simulated",
    ):
        assert piece in title and any(piece in line for line in lines), piece
    skipped = Recording(
        **arrays, scene="s.toml", outcome={"status": "collision", "details": {"drake": "skipped"}}
    )
    title, lines = describe(skipped, label="one.npz")
    assert "one.npz" in title and "not simulated" in title and "planned path only" in lines[-1]


def test_add_key_escapes_and_sets_the_title():
    from sims.replay import add_key

    page = "<html><head><title>Drake MeshCat</title></head><body></body></html>"
    out = add_key(page, title="a <b> & c", info=["<script>x</script>"])
    assert "<title>a &lt;b&gt; &amp; c</title>" in out and "Drake MeshCat" not in out
    assert "<script>x" not in out and 'id="negfb-info"' in out
