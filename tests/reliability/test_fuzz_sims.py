"""Seeded fuzzing of the simulation's inputs: recordings and run folders for ``negfb replay``,
and messages to the robot process (``python -m sims.robot_sim``).

Replay: each case writes a recording NPZ (a valid one made here, then one array, member,
header or metadata field changed by one named operator) or a run folder whose
``cycles.jsonl`` has one line changed, and feeds it to the public API
(:func:`sims.replay.load_recording`, :func:`sims.replay.find_recordings`) and, unless the
API accepted it, to ``negfb replay`` in-process. Each case must end with exit status 2 and
one error line naming the file (or exit 0 for a mutation that left the input valid, which
must stay a small minority), no traceback, no HTML written, and nothing unpickled.

Robot: ONE robot process, started once for the module, gets every case: a message made
from a valid ``START`` or ``COMMAND`` by one operator (truncated, oversized, not whole
float64s, NaN, inf, huge, a wrong kind byte), sent while it is idle or, for about half the
cases, in the middle of a motion (after its first ``STATE``). Each must be answered with an
``ERROR`` within 3 s, the process must still be running afterwards, and it must then
serve a valid ``START`` (states, then a ``RESULT`` of that motion).

Each case draws from ``default_rng([SEED, k, i])`` (category ``k``, case ``i``), printed
with any failure. Seed: :data:`SEED` (2424); cases per run: :data:`CASES` (recording 180,
every third of them also on the command line, cycles 60, robot 120: 360 in all), plus
five regression tests. The fuzz found: zip members zipfile cannot read (NotImplementedError,
RuntimeError), metadata or a ``cycles.jsonl`` line nested too deep (RecursionError) and an
unclosed bracket in an .npy header (tokenize.TokenError) escaping the reader.
"""

from __future__ import annotations

import io
import json
import pickle
import select
import subprocess
import sys
import time
import traceback
import zipfile
from pathlib import Path

import numpy as np
import pytest

from negfb_control.errors import InputError
from tests.reliability.test_fuzz import MAX_VALID_SHARE, Tally, _npy_header, _zip, _zip_field

pytestmark = pytest.mark.drake

ROOT = Path(__file__).resolve().parents[2]
SCENE = str(ROOT / "models" / "scenes" / "franka_pick_place.toml")
SEED = 2424
CASES = {"recording": 180, "cycles": 60, "robot": 120}
CATEGORY = {name: k for k, name in enumerate(CASES)}
#: every recording case goes to the API; every CLI_EVERY-th also to ``negfb replay`` (whose
#: parser alone takes 50 ms a call), the rest of the budget going to more mutations
CLI_EVERY = 3
N = 9
HOME = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.04, 0.04]
TOOL = [0.307, 0.0, 0.487]
GOOD_START = np.r_[HOME, TOOL, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0]
GOOD_COMMAND = np.r_[np.zeros(7), 0.04, 1.0, 0.0]


def _rng(category: str, i: int) -> np.random.Generator:
    return np.random.default_rng([SEED, CATEGORY[category], i])


class SimTally(Tally):
    """:class:`tests.reliability.test_fuzz.Tally` with this file's seed and categories."""

    def problem(self, i: int, what: str, why: str) -> None:
        self.problems.append(
            f"case {self.category}[{i}] (seed [{SEED}, {CATEGORY[self.category]}, {i}]) "
            f"{what}: {why}"
        )

    def check(self, n: int) -> None:
        print(
            f"fuzz {self.category}: seed {SEED}, {n} cases, {self.refused} refused by the command line, "
            f"{len(self.valid)} valid ({', '.join(self.valid[:8])})"
        )
        assert not self.problems, f"{len(self.problems)} of {n} cases failed:\n" + "\n".join(
            self.problems[:20]
        )
        assert len(self.valid) <= MAX_VALID_SHARE * n, f"too many valid mutations: {self.valid}"


# --------------------------------------------------------------------------- recordings

_ARRAYS = (
    "t",
    "q",
    "cube_quat",
    "cube_p",
    "p_WT",
    "p_WT_ref",
    "plan_q",
    "plan_times",
    "plan_p",
    "contact_point",
)


def _arrays() -> dict[str, np.ndarray]:
    q, p = np.tile(HOME, (N, 1)), np.tile(TOOL, (N, 1))
    return {
        "t": np.linspace(0.0, 0.8, N),
        "q": q,
        "cube_quat": np.tile([0.0, 1.0, 0.0, 0.0], (N, 1)),
        "cube_p": p,
        "p_WT": p.copy(),
        "p_WT_ref": p.copy(),
        "plan_q": q[:, :7].copy(),
        "plan_times": np.linspace(0.0, 0.8, N),
        "plan_p": p.copy(),
        "contact_point": np.full(3, np.nan),
    }


def _meta() -> dict:
    return {
        "version": 1,
        "scene": SCENE,
        "outcome": {
            "status": "collision",
            "where": {"body": "panda_hand", "obstacle": "box", "t": 0.4},
            "min_clearance": -0.01,
            "details": {"drake": "simulated"},
        },
    }


def _members(arrays: dict[str, np.ndarray], meta: dict | bytes) -> list[tuple[str, bytes]]:
    raw = meta if isinstance(meta, bytes) else json.dumps(meta).encode()
    out = []
    for name, a in {**arrays, "meta": np.frombuffer(raw, dtype=np.uint8)}.items():
        buf = io.BytesIO()
        np.save(buf, a, allow_pickle=True)
        out.append((f"{name}.npy", buf.getvalue()))
    return out


class _Touch:
    """Unpickling this creates ``marker``: a pickled member that is ever unpickled shows."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # noqa: ANN204
        return (Path.touch, (self.marker,))


_BAD_DTYPES = [complex, bool, "U3", "S3", "M8[s]", "m8[s]"]
#: .npy header texts that are not a header numpy can use (the first one escaped as
#: tokenize.TokenError before the reader caught it)
_HEADERS = [
    "{'descr': '<f8', 'fortran_order': False, 'shape': (3,",
    "{'descr': '<f8', 'fortran_order': [",
    "{'descr': ('<f8',",
    "{'descr': '<f8', 'fortran_order': False, 'shape': (-1, 9), }",
    "{'descr': '<f8', 'fortran_order': False, 'shape': ('a', 9), }",
    "{'descr': 'xyz', 'fortran_order': False, 'shape': (9, 9), }",
    "{'descr': '<f8', 'shape': (9, 9), }",
    "[1, 2, 3]",
    "",
    "{{{{",
    "{'descr': '<f8'} + 'x' * 10**9",
    "{'descr': [('a', '<f8')], 'fortran_order': False, 'shape': (9, 9), }",
    "{'descr': '<V8', 'fortran_order': False, 'shape': (9, 9), }",
]


def _raw_header(text: str) -> bytes:
    """A .npy member whose header is ``text``, padded as numpy pads it, then some zeros."""
    header = text.encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + b"\0" * 80


def _recording_mutation(rng: np.random.Generator, marker: Path) -> tuple[str, bytes]:
    """One invalid recording: what was done, and the file's bytes."""
    arrays, meta = _arrays(), _meta()
    name = _ARRAYS[int(rng.integers(len(_ARRAYS)))]
    a = arrays[name]
    op = int(rng.integers(13))
    if op == 0:  # wrong shape: a dimension dropped or added, or another size
        kind = int(rng.integers(3))
        if kind == 0 and a.ndim == 2:
            arrays[name] = a[:, 0]
        elif kind == 1:
            arrays[name] = a[..., None]
        else:
            shape = list(a.shape)
            d = int(rng.integers(len(shape)))
            shape[d] = int(rng.choice([s for s in (0, 1, 2, 4, 5, 8, 10, 12) if s != shape[d]]))
            arrays[name] = np.resize(a, shape)
        what = f"{name} of shape {arrays[name].shape}"
    elif op == 1:  # a dtype that is not real
        dtype = _BAD_DTYPES[int(rng.integers(len(_BAD_DTYPES)))]
        arrays[name] = np.ones(a.shape, dtype=dtype)
        what = f"{name} of dtype {arrays[name].dtype}"
    elif op == 2:  # not finite
        value = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
        b = a.astype(float).copy()
        if name == "contact_point":
            b = np.array([0.1, 0.0, 0.2])
        b.flat[int(rng.integers(b.size))] = value
        arrays[name] = b
        what = f"{name} holding {value}"
    elif op == 3:  # huge values
        value = float(rng.choice([1e4, -1e20, 1e300, -1.7e308]))
        b = a.astype(float).copy() if name != "contact_point" else np.array([0.1, 0.0, 0.2])
        b.flat[int(rng.integers(b.size))] = value
        arrays[name] = b
        what = f"{name} holding {value:g}"
    elif op == 4:  # a huge last time stamp, or a span beyond the cap
        last = float(rng.choice([601.0, 999.0, 1e5, 1e9, 1e300]))
        arrays["t"] = np.r_[np.linspace(0.0, 0.8, N - 1), last]
        what = f"last time stamp {last:g} s"
    elif op == 5:  # time that decreases
        t = arrays["t"].copy()
        k = int(rng.integers(N - 1))
        t[k], t[k + 1] = t[k + 1], t[k]
        arrays["t"] = t
        what = f"time decreasing at {k + 1}"
    elif op == 6:  # zero quaternions
        quat = arrays["cube_quat"].copy()
        quat[int(rng.integers(N))] = 0.0
        arrays["cube_quat"] = quat
        what = "a zero quaternion"
    elif op == 7:  # a missing member
        gone = [*_ARRAYS, "meta"][int(rng.integers(len(_ARRAYS) + 1))]
        members = [(m, d) for m, d in _members(arrays, meta) if m != f"{gone}.npy"]
        return f"missing {gone}", _zip(members)
    elif op == 8:  # bad metadata
        kind = int(rng.integers(10))
        raws = [b"{not json", b"[1, 2]", b"\xff\xfe", b"[" * 100000 + b"]" * 100000, b"null"]
        if kind < len(raws):
            return f"meta {raws[kind][:10]!r}", _zip(_members(arrays, raws[kind]))
        key, value = [
            ("version", 2),
            ("outcome", [1]),
            ("scene", 7),
            ("outcome", {"status": 4}),
            ("outcome", {"where": "there"}),
        ][kind - len(raws)]
        meta[key] = value
        if kind - len(raws) == 4:
            meta["outcome"] = {
                "status": "collision",
                "where": {"t": ["soon", "NaN", True][int(rng.integers(3))]},
            }
            if meta["outcome"]["where"]["t"] == "NaN":
                meta["outcome"]["where"]["t"] = float("nan")
        return f"meta {key} = {meta[key]!r}", _zip(_members(arrays, meta))
    elif op == 9:  # a header that claims a huge array, or one that is not a NumPy header
        members = _members(arrays, meta)
        k = int(rng.integers(len(members)))
        kind = rng.random()
        if kind < 0.6:
            text = _HEADERS[int(rng.integers(len(_HEADERS)))]
            members[k] = (members[k][0], _raw_header(text))
            what = f"{members[k][0]} with the header {text[:50]!r}"
        elif kind < 0.85:
            rows = int(rng.choice([10**7, 10**12, 2**62]))
            shape = (rows,) + (
                () if members[k][0] in ("t.npy", "plan_times.npy", "meta.npy") else (3,)
            )
            descr = "|u1" if members[k][0] == "meta.npy" else "<f8"
            members[k] = (members[k][0], _npy_header(shape, descr, b"\0" * 64))
            what = f"{members[k][0]} claiming shape {shape}"
        else:
            members[k] = (members[k][0], b"\x93NUMPX" + members[k][1][6:])
            what = f"{members[k][0]} with a bad magic"
        return what, _zip(members)
    elif op == 10:  # not an NPZ archive at all
        kind = int(rng.integers(4))
        good = _zip(_members(arrays, meta))
        data = [
            b"",
            bytes(rng.integers(0, 256, 200, dtype=np.uint8)),
            good[: int(rng.integers(10, len(good) - 10))],
            _npy_header((3,), "<f8", bytes(24)),
        ][kind]
        return ["empty", "random bytes", "a truncated archive", "a bare .npy"][kind], data
    elif op == 11:  # a pickled member: never unpickled
        members = _members(arrays, meta)
        k = int(rng.integers(len(members)))
        buf = io.BytesIO()
        np.save(buf, np.array([_Touch(marker)], dtype=object), allow_pickle=True)
        members[k] = (members[k][0], buf.getvalue())
        return f"{members[k][0]} pickled", _zip(members)
    else:  # a central directory field zipfile cannot read
        what, data = _zip_field(_zip(_members(arrays, meta)), rng)
        return what, data
    return what, _zip(_members(arrays, meta))


def _loads(path: Path, tally: SimTally, i: int, what: str) -> bool:
    """Whether the API accepted ``path`` (True), or refused it with an InputError naming it."""
    from sims.replay import load_recording

    try:
        load_recording(path)
    except InputError as exc:
        if str(path) not in str(exc) or "\n" in str(exc):
            tally.problem(i, what, f"the error does not name {path} on one line: {exc!r}")
        return False
    except Exception:  # noqa: BLE001 - what the fuzzer looks for
        tally.problem(i, what, f"not an InputError:\n{traceback.format_exc()}")
        return False
    return True


def test_fuzz_recordings(tmp_path, capsys):
    tally = SimTally("recording")
    marker = tmp_path / "unpickled"
    n = CASES["recording"]
    for i in range(n):
        what, data = _recording_mutation(_rng("recording", i), marker)
        path = tmp_path / f"case{i}.npz"
        path.write_bytes(data)
        out = tmp_path / f"out{i}"
        if _loads(path, tally, i, what):
            tally.valid.append(f"{i}: {what}")
            continue
        if i % CLI_EVERY == 0:
            tally.cli(
                i,
                what,
                ["replay", str(path), "--html", str(out / "replay.html")],
                capsys,
                [str(path)],
                out,
            )
    assert not marker.exists(), "a pickled member was unpickled"
    tally.check(n)


# --------------------------------------------------------------------------- cycles.jsonl


def _cycles_mutation(rng: np.random.Generator, run: Path) -> tuple[str, bytes]:
    """One invalid ``cycles.jsonl`` for ``run`` (whose recordings/a.npz is valid)."""
    good = {
        "trial": 0,
        "cycle": 0,
        "method": "poe",
        "outcome": "collision",
        "success": False,
        "where": {},
        "min_clearance": 0.1,
        "timings": {},
        "policy_bytes": 10,
        "policy_parts": {},
        "generator": {},
        "feedback": {},
        "details": {"recording": "recordings/a.npz"},
    }  # a whole line of cycles.jsonl (CycleRecord.to_json)
    lines = [json.dumps(dict(good, cycle=c)).encode() for c in range(3)]
    k = int(rng.integers(3))
    op = int(rng.integers(7))
    if op == 0:  # not JSON (a whole line, so not a half-written last one)
        bad = [
            b"{not json",
            b'{"trial": 0,',
            b"\xff\xfe{}",
            b"[" * 50000 + b"]" * 50000,
            b"NaN NaN",
        ][int(rng.integers(5))]
        lines[k] = bad
        what = f"line {k + 1} = {bad[:12]!r}"
    elif op == 1:  # JSON, not an object
        bad = [b"[1]", b"3", b'"text"', b"null", b"true"][int(rng.integers(5))]
        lines[k] = bad
        what = f"line {k + 1} = {bad!r}"
    elif op == 2:  # trial or cycle missing
        rec = dict(good, cycle=k)
        key = ["trial", "cycle"][int(rng.integers(2))]
        del rec[key]
        lines[k] = json.dumps(rec).encode()
        what = f"line {k + 1} without {key}"
    elif op == 3:  # trial or cycle of the wrong type
        rec = dict(good, cycle=k)
        key = ["trial", "cycle"][int(rng.integers(2))]
        rec[key] = ["0", 1.5, True, None, -1, [0], {"a": 0}][int(rng.integers(7))]
        lines[k] = json.dumps(rec).encode()
        what = f"line {k + 1} {key} = {rec[key]!r}"
    elif op == 4:  # method, outcome or success of the wrong type
        rec = dict(good, cycle=k)
        key = ["method", "outcome", "success"][int(rng.integers(3))]
        rec[key] = [3, ["poe"], {"x": 1}, None if key == "success" else 2.5][int(rng.integers(4))]
        if key == "success" and rec[key] is None:
            rec[key] = "no"
        lines[k] = json.dumps(rec).encode()
        what = f"line {k + 1} {key} = {rec[key]!r}"
    elif op == 5:  # every record names a recording that is not one
        crafted = run / "recordings" / "bad.npz"
        what_rec, data = _recording_mutation(rng, run / "unpickled")
        crafted.write_bytes(data)
        lines = [
            json.dumps(dict(good, cycle=c, details={"recording": "recordings/bad.npz"})).encode()
            for c in range(3)
        ]
        what = f"recording {what_rec}"
    else:  # no record names a recording that exists
        details = [{"recording": "recordings/none.npz"}, {"recording": 5}, "recordings/a.npz", {}][
            int(rng.integers(4))
        ]
        lines = [json.dumps(dict(good, cycle=c, details=details)).encode() for c in range(3)]
        what = f"details = {details!r}"
    return what, b"\n".join(lines) + b"\n"


def test_fuzz_cycles_logs(tmp_path, capsys):
    from sims.replay import find_recordings, load_recording

    tally = SimTally("cycles")
    n = CASES["cycles"]
    valid = _zip(_members(_arrays(), _meta()))
    for i in range(n):
        run = tmp_path / f"run{i}"
        (run / "recordings").mkdir(parents=True)
        (run / "recordings" / "a.npz").write_bytes(valid)
        what, data = _cycles_mutation(_rng("cycles", i), run)
        (run / "cycles.jsonl").write_bytes(data)
        out = tmp_path / f"out{i}"
        try:
            entries = find_recordings(run, warn=lambda message: None)
            for _, p in entries:
                load_recording(p)
            if entries:
                tally.valid.append(f"{i}: {what}")
                continue
        except (ValueError, FileNotFoundError):
            pass
        except Exception:  # noqa: BLE001
            tally.problem(i, what, f"not a ValueError:\n{traceback.format_exc()}")
            continue
        tally.cli(
            i,
            what,
            ["replay", str(run), "--html", str(out / "replay.html")],
            capsys,
            [str(run)],
            out,
        )
        assert not (run / "unpickled").exists()
    tally.check(n)


# --------------------------------------------------------------------------- robot messages


@pytest.fixture(scope="module", autouse=True)
def robot_process():
    """The module's one robot process, started with the module's first test so that it boots
    (several seconds: Drake) while the replay cases run; :func:`robot` waits for it."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "sims.robot_sim", "--scene", SCENE, "--idle-timeout", "120"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
    )
    yield proc
    if proc.poll() is None:
        proc.kill()
        proc.wait(5)


@pytest.fixture(scope="module")
def robot(robot_process):
    """The module's robot process once it is ready, and a raw ``PAIR`` socket to it."""
    import zmq

    from sims.robot_sim import QUIT, pack

    proc = robot_process
    ctx = zmq.Context()
    sock = ctx.socket(zmq.PAIR)
    sock.setsockopt(zmq.LINGER, 0)
    try:
        assert select.select([proc.stdout], [], [], 120)[0], "no address within 120 s"
        line = proc.stdout.readline().decode()
        assert line.startswith("READY tcp://127.0.0.1:"), line
        sock.connect(line.split()[1])
        yield proc, sock
        sock.send(pack(QUIT, 0))
        proc.wait(10)
    finally:
        sock.close(linger=0)
        ctx.term()
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


def _robot_message(rng: np.random.Generator) -> tuple[str, bytes]:
    """One message the robot must refuse with an ``ERROR``: what, and its bytes."""
    from sims.robot_sim import _HEAD, COMMAND, START, pack

    start = rng.random() < 0.5
    kind, values = (START, GOOD_START.copy()) if start else (COMMAND, GOOD_COMMAND.copy())
    label = "START" if start else "COMMAND"
    seq = int(rng.integers(-(2**40), 2**40))
    op = int(rng.integers(7))
    if op == 0:  # truncated
        full = pack(kind, seq, values)
        cut = int(rng.integers(0, len(full)))
        return f"{label} truncated to {cut} bytes", full[:cut]
    if op == 1:  # oversized: extra values, up to 64 kB
        extra = rng.normal(size=int(rng.integers(1, 8000)))
        return f"{label} with {len(extra)} extra values", pack(kind, seq, np.r_[values, extra])
    if op == 2:  # not whole float64 values
        body = bytes(
            rng.integers(
                0, 256, int(rng.integers(1, 300)) * 8 + int(rng.integers(1, 8)), dtype=np.uint8
            )
        )
        return f"{label} of {len(body)} body bytes", _HEAD.pack(kind, seq) + body
    if op in (3, 4):  # NaN or inf
        value = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
        k = int(rng.integers(len(values)))
        values[k] = value
        return f"{label} value {k} = {value}", pack(kind, seq, values)
    if (
        op == 5
    ):  # huge: a START's any value, a COMMAND's finger target (huge torques are the reflex's)
        value = float(rng.choice([1e300, -1e300, 1e20, 1.7e308]))
        if start:
            k = int(rng.integers(len(values)))
            if rng.random() < 0.3:  # the whole START scaled, as a caller's unit error would
                with np.errstate(over="ignore"):
                    values = values * value
            values[k] = value
        else:
            k = 7
            values[k] = value
        return f"{label} value {k} = {value:g}", pack(kind, seq, values)
    # a wrong kind byte (never an empty QUIT, which is the one message that ends the process)
    tag = bytes([int(rng.choice([b for b in range(256) if b not in b"SC"]))])
    return f"kind {tag!r} with a {label}'s values", pack(tag, seq, values)


#: the fault kinds of the robot's ERROR answers
BAD = ("bad_message", "bad_command", "bad_start")


def _wait(sock, want: bytes, timeout: float, motion: int | None = None) -> dict | bytes | None:
    """The next message of kind ``want`` (for ``RESULT``/``ERROR``: its JSON, of ``motion`` if given)."""
    from sims.robot_sim import STATE

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if not sock.poll(10):
            continue
        msg = sock.recv()
        if msg[:1] != want:
            continue
        if want == STATE:
            return msg
        body = json.loads(msg[1:].decode())
        if motion is None or body.get("motion") == motion:
            return body
    return None


def test_fuzz_robot_messages(robot):
    from sims.robot_sim import COMMAND, ERROR, RESULT, START, STATE, pack, unpack

    proc, sock = robot
    problems: list[str] = []
    mid_motion = 0
    n = CASES["robot"]
    for i in range(n):
        rng = _rng("robot", i)
        what, msg = _robot_message(rng)
        where = f"case robot[{i}] (seed [{SEED}, {CATEGORY['robot']}, {i}]) {what}"
        while sock.poll(0):
            sock.recv()
        if rng.random() < 0.5:  # in the middle of a motion
            sock.send(pack(START, 10_000 + i, GOOD_START))
            if _wait(sock, STATE, 3.0) is None:
                problems.append(f"{where}: no STATE after a valid START")
                continue
            mid_motion += 1
        sock.send(msg)
        err = _wait(sock, ERROR, 3.0)
        if err is None:
            problems.append(f"{where}: no ERROR within 3 s")
        elif err.get("status") != "fault" or err["fault"]["kind"] not in BAD:
            problems.append(f"{where}: an ERROR of {err.get('fault')}")
        if proc.poll() is not None:
            problems.append(f"{where}: the robot process exited with {proc.returncode}")
            break
        # and it serves the next motion: a valid START, its first state, a command that finishes it
        sock.send(pack(START, 20_000 + i, GOOD_START))
        state = _wait(sock, STATE, 3.0)
        if state is not None:
            sock.send(pack(COMMAND, unpack(state)[1], np.r_[GOOD_COMMAND[:9], 1.0]))
        res = _wait(sock, RESULT, 5.0, motion=20_000 + i)
        if (
            res is None
            or not res["stats"].get("ticks", 0) > 0
            or res["status"] == "fault"
            and res["fault"]["kind"] in BAD
        ):
            problems.append(f"{where}: a valid START afterwards was not served ({res})")
    print(f"fuzz robot: seed {SEED}, {n} cases ({mid_motion} mid-motion), {len(problems)} problems")
    assert not problems, f"{len(problems)} of {n} cases failed:\n" + "\n".join(problems[:20])
    assert proc.poll() is None


def test_pickle_is_not_used_for_messages():
    """The robot's messages are fixed-layout float64 (no pickles): a pickled START is refused as such."""
    from sims.robot_sim import START, _classify

    payload = START + pickle.dumps({"q": GOOD_START})
    assert isinstance(_classify(payload), str)


def test_zipfile_member_too_deep_meta_is_an_input_error(tmp_path):
    """Regression: metadata nested 10^5 deep (a RecursionError in ``json``) is an InputError."""
    from sims.replay import load_recording

    path = tmp_path / "deep.npz"
    path.write_bytes(_zip(_members(_arrays(), b"[" * 100000 + b"]" * 100000)))
    with pytest.raises(InputError, match="meta"):
        load_recording(path)


def test_an_npy_header_with_an_unclosed_bracket_is_an_input_error(tmp_path):
    """Regression: numpy's header parser raised tokenize.TokenError, which escaped the reader."""
    from sims.replay import load_recording

    members = [
        (m, _raw_header(_HEADERS[0]) if m == "q.npy" else d)
        for m, d in _members(_arrays(), _meta())
    ]
    path = tmp_path / "bracket.npz"
    path.write_bytes(_zip(members))
    with pytest.raises(InputError, match="field 'q': not a NumPy array"):
        load_recording(path)


def test_zip_member_of_unsupported_compression_is_an_input_error(tmp_path):
    """Regression: a member compressed by a method zipfile lacks (NotImplementedError) is an InputError."""
    from sims.replay import load_recording

    data = bytearray(_zip(_members(_arrays(), _meta())))
    at = data.find(b"PK\x01\x02")
    data[at + 10 : at + 12] = (14).to_bytes(
        2, "little"
    )  # LZMA's id on a stored member's central entry
    path = tmp_path / "lzma.npz"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError):
        load_recording(path)


def test_the_zip_helpers_make_what_they_say(tmp_path):
    """The fuzz's valid recording is valid (so its mutations test one change each)."""
    from sims.replay import load_recording

    path = tmp_path / "ok.npz"
    path.write_bytes(_zip(_members(_arrays(), _meta())))
    assert load_recording(path).status == "collision"
    with zipfile.ZipFile(path) as z:
        assert sorted(z.namelist()) == sorted(f"{m}.npy" for m in (*_ARRAYS, "meta"))
