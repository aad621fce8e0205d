"""Recordings of simulated runs and their meshcat replay.

A :class:`Recording` is what an executor's :class:`sims.arm_executor.Recorder` saves for every
simulated plan (NPZ, no pickles): sample times (s), the robot's joint positions (9: arm then
fingers), the cube's pose, the tool position and its reference, the planned path (joint
and tool positions), the first failing contact point, and the outcome (JSON).

:func:`replay` draws recordings on a Drake ``Meshcat`` bound to localhost (``MeshcatParams(
host="localhost")``: Drake's default listens on every interface): the robot, the table, the
box and the cube animated, with a camera that frames the robot and the obstacle, and writes
a standalone HTML replay (``Meshcat.StaticHtml``) with a colour key in its top left corner
(:func:`add_key`, plain HTML, no network). The paths are 3-D primitives, not lines (WebGL
draws every line 1 pixel wide): the planned tool path as green beads, the executed one as a
cyan tube thinner than the beads (so where the two coincide, as they do to a millimetre or
two, the tube shows between the beads), the planned paths of other failed runs as thin
purple tubes, and the first contact as a yellow ball (smaller for the other runs). The
colours keep away from the scene's: the box's orange-red, the table's tan, the cube's blue
(hence cyan, not blue), the robot's white and the grey background.

A recording is user input: :func:`load_recording` reads each array's header before the
array (so a crafted shape allocates nothing) and :func:`check_recording` refuses, naming
the file and the array, one that is not real-valued, of the wrong shape, not finite,
beyond :data:`MAX_ABS_VALUE` (metres, radians and seconds of a tabletop robot), longer than
:data:`MAX_SAMPLES` samples, with time that decreases or spans more than
:data:`MAX_DURATION` s, or with a zero quaternion. The animation has at most
:data:`MAX_FRAMES` frames: a longer recording is decimated (frames further apart).

A plan that was not simulated (the outcome's ``details["drake"]`` is ``"skipped"``,
``"refused"`` or ``"not run"``) has no executed path: only its planned path is drawn. The
HTML's ``<title>`` and the key (:func:`add_key`) name what is shown (:func:`describe`):
the task, trial, cycle, method, executor, the outcome with its contact or fault, and
whether the plan was simulated.

Public API: :class:`Recording`, :func:`save_recording`, :func:`load_recording`,
:func:`check_recording`, :func:`find_recordings` (of a run folder), :func:`describe`,
:func:`replay` -> :class:`ReplayResult`, :func:`make_meshcat`.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.feedback import CycleRecord
from negfb_control.runs.folder import RunFolder

__all__ = [
    "Recording",
    "save_recording",
    "load_recording",
    "check_recording",
    "find_recordings",
    "replay",
    "ReplayResult",
    "describe",
    "frame_times",
    "is_simulated",
    "make_meshcat",
    "add_key",
    "CAMERA_POSITION",
    "CAMERA_TARGET",
    "RECORDING_VERSION",
    "KEY",
    "MAX_SAMPLES",
    "MAX_DURATION",
    "MAX_FRAMES",
    "MAX_ABS_VALUE",
]

RECORDING_VERSION = 1
VISUALIZER_PREFIX = "/drake/visualizer"
#: Camera (m, world frame): in front of the robot, to the pick side, looking at the box.
CAMERA_POSITION = (1.25, -0.75, 0.65)
CAMERA_TARGET = (0.35, 0.0, 0.2)
#: Path and contact colours (RGBA), chosen away from the scene's: the box's orange-red, the
#: table's tan, the cube's blue (``sims.drake_scene``), the robot's white and the grey sky.
PLANNED_COLOUR = (0.1, 0.8, 0.2, 1.0)
EXECUTED_COLOUR = (0.0, 0.8, 0.9, 1.0)
FAILED_COLOUR = (0.6, 0.2, 0.9, 0.85)
CONTACT_COLOUR = (1.0, 0.9, 0.0, 1.0)
#: Radii (m): about 3 to 6 pixels across at the default camera, 1.3 m away, in an 800 x 600 view.
PLANNED_RADIUS = 0.013
EXECUTED_RADIUS = 0.008
FAILED_RADIUS = 0.005
CONTACT_RADIUS = 0.025
FAILED_CONTACT_RADIUS = 0.012
#: What the HTML key lists: colour, then meaning.
KEY = (
    (PLANNED_COLOUR, "planned tool path (beads)"),
    (EXECUTED_COLOUR, "executed tool path"),
    (FAILED_COLOUR, "other failed plans"),
    (CONTACT_COLOUR, "first contact (small: other failed plans)"),
)
_MAX_SEGMENTS = 200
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
#: Each array's shape: ``n`` the samples, ``m`` the planned path's points.
_SHAPES: dict[str, tuple[str | int, ...]] = {
    "t": ("n",),
    "q": ("n", 9),
    "cube_quat": ("n", 4),
    "cube_p": ("n", 3),
    "p_WT": ("n", 3),
    "p_WT_ref": ("n", 3),
    "plan_q": ("m", 7),
    "plan_times": ("m",),
    "plan_p": ("m", 3),
    "contact_point": (3,),
}
#: Most samples of an array: 100 Hz for 10^4 s, far beyond the executors' (the robot
#: process logs at 100 Hz and stops a motion after 60 s; the Drake executor samples the
#: plan's few hundred points).
MAX_SAMPLES = 1_000_000
#: Longest recording (s): ten times the robot process's 60 s ``max_time``. A recording whose
#: last time stamp was 1e5 s made meshcat grow past 1.4 GB within a minute.
MAX_DURATION = 600.0
#: Most animation frames: 120 s at 30 frames a second, twice the robot process's longest
#: motion; a longer animation is decimated to this many (frames further apart). Measured
#: here: 18 000 frames (600 s) took 16 s, 0.6 GB of memory and a 48 MB HTML file.
MAX_FRAMES = 3_600
#: Largest magnitude of any value of a recording (m, rad, s).
MAX_ABS_VALUE = 1e3
#: Largest metadata (bytes of JSON).
MAX_META_BYTES = 1 << 20
#: ``details["drake"]`` of a plan that was never simulated (no executed path).
UNSIMULATED = ("skipped", "refused", "not run")


@dataclass
class Recording:
    """One simulated run; arrays are (n_samples, ...) with time first.

    ``t`` (n,) s; ``q`` (n, 9) rad/m; ``cube_quat`` (n, 4) w, x, y, z; ``cube_p`` (n, 3) m;
    ``p_WT`` (n, 3) the tool position, ``p_WT_ref`` (n, 3) its reference; ``plan_q`` (m, 7),
    ``plan_times`` (m,), ``plan_p`` (m, 3) the planned path; ``contact_point`` (3,) (NaN if
    none); ``scene`` the scene file; ``outcome`` the outcome as JSON-able dict.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    cube_quat: NDArray[np.float64]
    cube_p: NDArray[np.float64]
    p_WT: NDArray[np.float64]
    p_WT_ref: NDArray[np.float64]
    plan_q: NDArray[np.float64]
    plan_times: NDArray[np.float64]
    plan_p: NDArray[np.float64]
    contact_point: NDArray[np.float64]
    scene: str = ""
    outcome: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        """The recorded outcome's status, ``"unknown"`` if the outcome has none."""
        return str(self.outcome.get("status", "unknown"))


def save_recording(rec: Recording, path: str | Path, root: str | Path | None = None) -> Path:
    """Write ``rec`` as NPZ atomically; returns the path.

    ``root``: the folder ``path`` must resolve inside (a link planted there that leads out
    is refused, :func:`negfb_control.io.confined`); None: not checked.
    """
    from negfb_control.io import atomic_write_bytes, to_jsonable

    arrays = {k: np.asarray(getattr(rec, k), dtype=float) for k in _ARRAYS}
    meta = {"version": RECORDING_VERSION, "scene": rec.scene, "outcome": to_jsonable(rec.outcome)}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    # allow_pickle named (the arrays are floats and bytes): else mypy matches the ** against it
    np.savez_compressed(buf, allow_pickle=False, **arrays)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue(), root)
    return path


def _header(z: Any, name: str, path: Path) -> tuple[tuple[int, ...], np.dtype]:
    """The shape and dtype of the NPZ member ``name``, read from its header alone."""
    import tokenize

    from negfb_control.errors import InputError

    with z.zip.open(f"{name}.npy") as f:
        try:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(f)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        except (
            ValueError,
            SyntaxError,
            TypeError,
            tokenize.TokenError,
        ) as exc:  # an unclosed bracket: TokenError
            raise InputError(
                path, name, f"not a NumPy array (its header: {type(exc).__name__}: {exc})"
            ) from None
    return tuple(shape), np.dtype(dtype)


def load_recording(path: str | Path) -> Recording:
    """Read a recording written by :func:`save_recording` (never unpickles), checked.

    Each array's header is read first: an array of a dtype that is not real (bool,
    complex, text, objects), of the wrong number of dimensions or over
    :data:`MAX_SAMPLES` rows is refused before it is read; then :func:`check_recording`.

    Raises
    ------
    negfb_control.errors.InputError
        (a ``ValueError``) Naming the file and the array or field: not such a recording (a
        bad archive, a missing array, metadata that is not the JSON object
        :func:`save_recording` writes), or an array :func:`check_recording` refuses.
    """
    import zipfile
    import zlib

    from negfb_control.errors import InputError

    path = Path(path)
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise InputError(path, None, "not a recording (a single array, not an .npz archive)")
        with z:
            members = set(z.files)
            if "meta" not in members:
                raise InputError(path, None, "not a recording (it has no metadata, 'meta')")
            shape, dtype = _header(z, "meta", path)
            if dtype != np.uint8 or len(shape) != 1 or shape[0] > MAX_META_BYTES:
                raise InputError(
                    path,
                    None,
                    f"not a recording (its metadata, 'meta', must be at most {MAX_META_BYTES} "
                    f"bytes of JSON (uint8), got {dtype} of shape {shape})",
                )
            try:
                meta = json.loads(bytes(z["meta"]).decode())
            except (ValueError, RecursionError) as exc:
                raise InputError(
                    path, None, f"not a recording (its metadata, 'meta', is not JSON: {exc})"
                ) from None
            if not isinstance(meta, dict) or not isinstance(meta.get("outcome", {}), dict):
                raise InputError(
                    path,
                    None,
                    "not a recording (its metadata, 'meta', is not a JSON object with an "
                    "outcome object)",
                )
            if meta.get("version") != RECORDING_VERSION:
                raise InputError(
                    path,
                    "meta.version",
                    f"recording version {meta.get('version')!r}, expected {RECORDING_VERSION}",
                )
            if not isinstance(meta.get("scene", ""), str):
                raise InputError(
                    path, "meta.scene", f"must be the scene file's path, got {meta.get('scene')!r}"
                )
            for name in _ARRAYS:
                if name not in members:
                    raise InputError(
                        path, name, "missing: not a recording written by the drake executor"
                    )
                shape, dtype = _header(z, name, path)
                if len(shape) != len(_SHAPES[name]):
                    raise InputError(path, name, f"has shape {shape}, expected {_shape_text(name)}")
                if dtype.kind not in "fiu":
                    raise InputError(path, name, f"must hold real numbers, got dtype {dtype}")
                if shape and shape[0] > MAX_SAMPLES:
                    raise InputError(
                        path,
                        name,
                        f"has {shape[0]} samples, more than the {MAX_SAMPLES} a recording holds",
                    )
            rec = Recording(
                **{k: np.asarray(z[k], dtype=float) for k in _ARRAYS},
                scene=meta.get("scene", ""),
                outcome=meta.get("outcome", {}),
            )
    except InputError:
        raise
    except (
        KeyError,
        OSError,
        EOFError,
        UnicodeDecodeError,
        ValueError,
        zipfile.BadZipFile,
        zlib.error,
        NotImplementedError,
        RuntimeError,
    ) as exc:  # zipfile: a compression it lacks, an encrypted member
        raise InputError(path, None, f"not a recording ({type(exc).__name__}: {exc})") from None
    check_recording(rec, path)
    return rec


def _shape_text(name: str) -> str:
    return (
        "(" + ", ".join(str(d) for d in _SHAPES[name]) + (",)" if len(_SHAPES[name]) == 1 else ")")
    )


def check_recording(rec: Recording, source: str | Path = "recording") -> None:
    """Refuse a recording that cannot be drawn, naming ``source`` and the array or field.

    Every array real, of its shape (:class:`Recording`: ``n`` samples of time, joints and
    poses, ``m`` points of the planned path), finite and at most :data:`MAX_ABS_VALUE` in
    magnitude (``contact_point`` may be all NaN: no contact); ``1 <= n <=``
    :data:`MAX_SAMPLES`; time non-decreasing over at most :data:`MAX_DURATION` s; no zero
    quaternion; the outcome's ``status`` a string and its ``where`` an object whose ``t``
    (if any) is a finite number.

    Raises
    ------
    negfb_control.errors.InputError
        The first problem found.
    """
    from negfb_control.errors import InputError

    sizes: dict[str, int] = {}
    arrays: dict[str, NDArray[np.float64]] = {}
    for name in _ARRAYS:
        a = np.asarray(getattr(rec, name))
        if a.dtype.kind not in "fiu":
            raise InputError(source, name, f"must hold real numbers, got dtype {a.dtype}")
        want = _SHAPES[name]
        ok = a.ndim == len(want)
        for d, w in zip(a.shape, want, strict=False):
            if not ok:
                break
            if isinstance(w, int):
                ok = d == w
            else:
                ok = sizes.setdefault(w, d) == d
        if not ok:
            known = ", ".join(f"{k} = {v}" for k, v in sizes.items())
            raise InputError(
                source,
                name,
                f"has shape {a.shape}, expected {_shape_text(name)}"
                + (f" ({known})" if known else ""),
            )
        a = a.astype(float)
        if name == "contact_point" and np.all(np.isnan(a)):
            continue
        bad = ~np.isfinite(a)
        if bad.any():
            raise InputError(
                source, name, f"holds {int(bad.sum())} values that are not finite (NaN or inf)"
            )
        if a.size and not np.abs(a).max() <= MAX_ABS_VALUE:
            raise InputError(
                source,
                name,
                f"holds {np.abs(a).max():.3g}, beyond the {MAX_ABS_VALUE:g} "
                "(m, rad, s) a recording's values stay within",
            )
        arrays[name] = a
    n = sizes["n"]
    if not 1 <= n <= MAX_SAMPLES:
        raise InputError(source, "t", f"has {n} samples; a recording has 1 to {MAX_SAMPLES}")
    t = arrays["t"]
    if np.any(np.diff(t) < 0):
        raise InputError(source, "t", f"decreases at sample {int(np.argmax(np.diff(t) < 0)) + 1}")
    if not t[-1] - t[0] <= MAX_DURATION:
        raise InputError(
            source,
            "t",
            f"spans {t[-1] - t[0]:.4g} s, more than the {MAX_DURATION:g} s a recording holds",
        )
    norms = np.linalg.norm(arrays["cube_quat"], axis=1)
    if not np.all(norms > 1e-6):
        raise InputError(
            source, "cube_quat", f"sample {int(np.argmax(~(norms > 1e-6)))} is a zero quaternion"
        )
    outcome = rec.outcome
    if not isinstance(outcome, dict):
        raise InputError(source, "meta.outcome", "must be a JSON object")
    if not isinstance(outcome.get("status", ""), str):
        raise InputError(
            source, "meta.outcome.status", f"must be a string, got {outcome.get('status')!r}"
        )
    for key in ("where", "details"):
        if not isinstance(outcome.get(key, {}), dict):
            raise InputError(
                source, f"meta.outcome.{key}", f"must be a JSON object, got {outcome.get(key)!r}"
            )
    t_where = outcome.get("where", {}).get("t")
    if t_where is not None and (
        isinstance(t_where, bool)
        or not isinstance(t_where, (int, float))
        or not np.isfinite(t_where)
    ):
        raise InputError(
            source, "meta.outcome.where.t", f"must be a finite number of seconds, got {t_where!r}"
        )
    if not isinstance(rec.scene, str):
        raise InputError(source, "meta.scene", f"must be a string, got {rec.scene!r}")


def find_recordings(
    run: str | Path, trial: int | None = None, warn: Callable[[str], None] | None = None
) -> list[tuple[CycleRecord, Path]]:
    """The records of a run folder (``cycles.jsonl``) that reference a recording, with its path.

    The log is read by :meth:`negfb_control.runs.folder.RunFolder.read_cycle_log` (a
    half-written last line is skipped, ``warn`` is told). The path is as recorded
    (absolute, or relative to the run folder) or, failing that, in the run's
    ``recordings`` folder; records come in file order, optionally only one trial's, and a
    record whose file is found nowhere is left out.

    Raises
    ------
    FileNotFoundError
        If ``run`` holds no ``cycles.jsonl``.
    ValueError
        If a line of it, other than a half-written last one, is not a cycle record, or a
        record that names a recording has no ``trial``.
    """
    folder = RunFolder(Path(run))
    out = []
    for k, rec in enumerate(folder.read_cycle_log(warn), start=1):
        path = rec.details.get("recording")
        if not isinstance(path, str) or not path or (trial is not None and rec.trial != trial):
            continue
        if rec.trial is None:
            raise ValueError(
                f"{folder.cycles_file}: record {k} names a recording but has no 'trial'"
            )
        p = Path(path)
        for cand in (p, folder.path / p, folder.recordings_folder / p.name):
            try:
                found = cand.is_file()
            except (OSError, ValueError):  # a name too long, or holding a NUL: no such file
                found = False
            if found:
                out.append((rec, cand))
                break
    return out


def make_meshcat(port: int | None = 0) -> Any:
    """A Drake ``Meshcat`` listening on localhost only (``port`` 0 or ``None``: a free one).

    Raises
    ------
    negfb_control.errors.InputError
        If ``port`` is outside 0..65535 (checked before Drake is touched), or it cannot
        listen on ``port`` (Drake 1.51 raises a ``RuntimeError`` that names no
        port, "Meshcat failed to open a websocket port."): the message names the port, and
        says whether another program holds it.
    """
    from negfb_control.errors import InputError

    if (
        port is not None and not 0 <= int(port) <= 65535
    ):  # before Drake, which aborts on -1 and wraps 70000
        raise InputError(
            "meshcat", None, f"port must be in 1..65535, or 0 for any free one; got {port}"
        )
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    params.host = "localhost"
    if port is not None:
        params.port = int(port)
    try:
        return Meshcat(params)
    except RuntimeError as exc:
        held = port not in (None, 0) and _port_in_use(int(port))
        problem = (
            f"port {port} on localhost is already in use by another program; choose another port, "
            "or 0 for a free one"
            if held
            else f"meshcat cannot listen on localhost port {port or 'any'}"
        )
        raise InputError("meshcat", None, f"{problem} (Drake: {exc})") from None


def _port_in_use(port: int) -> bool:
    """Whether binding 127.0.0.1:``port`` fails because something holds it."""
    import errno
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError as exc:
            return exc.errno == errno.EADDRINUSE
    return False


def _polyline(points: Any, min_step: float) -> NDArray[np.float64]:
    """The finite ``points`` (n, 3), thinned so consecutive ones are at least ``min_step`` apart.

    The last point is kept; no more than ``_MAX_SEGMENTS`` segments are left.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 2:
        return pts
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    step = max(min_step, length / _MAX_SEGMENTS)
    kept = [pts[0]]
    for p in pts[1:-1]:
        if np.linalg.norm(p - kept[-1]) >= step:
            kept.append(p)
    if np.linalg.norm(pts[-1] - kept[-1]) > 1e-9:
        kept.append(pts[-1])
    return np.array(kept)


def _draw_tube(mc: Any, path: str, points: Any, radius: float, rgba: Any) -> None:
    """Draw ``points`` (n, 3) as a tube: a cylinder per segment, a sphere at each joint."""
    from pydrake.geometry import Cylinder, Sphere
    from pydrake.math import RigidTransform, RotationMatrix

    pts = _polyline(points, radius)
    for i, p in enumerate(pts):
        mc.SetObject(f"{path}/joint{i}", Sphere(radius), rgba)
        mc.SetTransform(f"{path}/joint{i}", RigidTransform(p))
    for i, (a, b) in enumerate(zip(pts[:-1], pts[1:], strict=True)):
        d = b - a
        mc.SetObject(f"{path}/segment{i}", Cylinder(radius, float(np.linalg.norm(d))), rgba)
        mc.SetTransform(
            f"{path}/segment{i}",
            RigidTransform(RotationMatrix.MakeFromOneVector(d, 2), (a + b) / 2),
        )


def _draw_beads(mc: Any, path: str, points: Any, radius: float, spacing: float, rgba: Any) -> None:
    """Draw ``points`` (n, 3) as spheres ``spacing`` apart along the path (both ends included)."""
    from pydrake.geometry import Sphere
    from pydrake.math import RigidTransform

    pts = _polyline(points, 1e-6)
    if len(pts) == 0:
        return
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    at = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / spacing)) + 1)) if s[-1] > 0 else s[:1]
    beads = np.column_stack([np.interp(at, s, pts[:, k]) for k in range(3)])
    for i, p in enumerate(beads):
        mc.SetObject(f"{path}/{i}", Sphere(radius), rgba)
        mc.SetTransform(f"{path}/{i}", RigidTransform(p))


def is_simulated(recording: Recording) -> bool:
    """Whether the recorded plan was simulated (has an executed path); unknown counts as yes."""
    details = recording.outcome.get("details", {})
    return not (isinstance(details, dict) and details.get("drake") in UNSIMULATED)


def describe(
    recording: Recording,
    record: CycleRecord | None = None,
    run_config: dict[str, Any] | None = None,
    label: str | None = None,
) -> tuple[str, list[str]]:
    """The title and the overlay's lines of a replay: what run, plan and outcome it shows.

    Parameters
    ----------
    recording
        The run drawn.
    record
        Its line of ``cycles.jsonl`` (trial, cycle, method, outcome), if known.
    run_config
        The run's ``config.json`` (task, executor), if known.
    label
        What to call it without a record (the file's name).

    Returns
    -------
    tuple
        ``(title, lines)``: the one-line title, and the overlay's lines (task and run;
        outcome with its contact or fault; whether it was simulated).
    """
    run_config = run_config if isinstance(run_config, dict) else {}
    details = recording.outcome.get("details", {})
    drake = details.get("drake") if isinstance(details, dict) else None
    task = str(run_config.get("task") or "") or (
        Path(recording.scene).stem if recording.scene else "unknown task"
    )
    executor = str(run_config.get("executor") or "") or ("hil" if drake == "hil" else "drake")
    if record is not None and record.trial is not None:
        where_from = f"trial {record.trial}, cycle {record.cycle}"
    else:
        where_from = label or "a recording"
    method = (record.method if record is not None else None) or run_config.get("method")
    method = f"method {method}" if method else "method not recorded"
    status = str((record.status if record is not None else None) or recording.status)
    where = recording.outcome.get("where", {})
    where = where if isinstance(where, dict) else {}
    if status == "collision" and where:
        t = where.get("t")
        at = f" at t = {t:.2f} s" if isinstance(t, (int, float)) and not isinstance(t, bool) else ""
        status += f": {where.get('body', '?')} on {where.get('obstacle', '?')}{at}"
    elif status == "execution_failed" and where:
        status += f": {where.get('kind', 'fault')}" + (
            f" ({where['reason']})" if where.get("reason") else ""
        )
    simulated = (
        "simulated" + (" on the robot process" if drake == "hil" else "")
        if is_simulated(recording)
        else f"not simulated (drake: {drake}): planned path only"
    )
    title = (
        f"negfb replay: {task}, {where_from}, {method}, executor {executor}: {status}; {simulated}"
    )
    return title, [
        f"task {task}, {where_from}",
        f"{method}, executor {executor}",
        f"outcome: {status}",
        simulated,
    ]


def add_key(
    html: str,
    key: tuple[tuple[tuple[float, ...], str], ...] = KEY,
    title: str | None = None,
    info: list[str] | tuple[str, ...] = (),
) -> str:
    """``html`` (a ``Meshcat.StaticHtml`` page) with a fixed colour key in its top left corner.

    Meshcat has no legend widget, so a small absolutely positioned ``div`` (id
    ``negfb-key``, inline CSS, no network) listing colour and meaning goes before
    ``</body>``, or at the end if there is none. ``info`` lines (:func:`describe`) go above
    the colours, in a ``div`` of id ``negfb-info``; ``title`` replaces the page's
    ``<title>`` (or is added to its head). All text is HTML-escaped.
    """
    import html as _html
    import re

    if title is not None:
        tag = f"<title>{_html.escape(title)}</title>"
        html, n = re.subn(r"<title>.*?</title>", lambda _: tag, html, count=1, flags=re.S | re.I)
        if n == 0:
            at = html.lower().find("<head>")
            html = tag + html if at < 0 else html[: at + 6] + tag + html[at + 6 :]
    head = ""
    if info:
        head = (
            '<div id="negfb-info" style="margin:0 0 4px 0;padding-bottom:4px;border-bottom:1px solid #aaa">'
            + "".join(f"<div>{_html.escape(line)}</div>" for line in info)
            + "</div>"
        )
    rows = head + "".join(
        '<div style="margin:2px 0"><span style="display:inline-block;width:12px;height:12px;'
        f"margin-right:6px;vertical-align:middle;border:1px solid #333;background:rgb({int(255 * c[0])},"
        f'{int(255 * c[1])},{int(255 * c[2])})"></span>{_html.escape(text)}</div>'
        for c, text in key
    )
    div = (
        '<div id="negfb-key" style="position:absolute;top:8px;left:8px;z-index:10;padding:6px 8px;'
        "background:rgba(255,255,255,0.85);border:1px solid #888;border-radius:4px;"
        f'font:12px sans-serif;color:#111;pointer-events:none">{rows}</div>'
    )
    at = html.rfind("</body>")
    return html + div if at < 0 else html[:at] + div + html[at:]


def frame_times(t: NDArray[np.float64], frame_period: float) -> NDArray[np.float64]:
    """The animation's frame times over the sample times ``t``: ``frame_period`` apart, at most :data:`MAX_FRAMES`.

    A span longer than ``MAX_FRAMES`` periods is decimated (the frames spread further
    apart), the count fixed before anything is allocated.
    """
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return t
    span = float(t[-1] - t[0])
    period = max(float(frame_period), span / (MAX_FRAMES - 1))
    n = min(MAX_FRAMES, int(np.floor(span / period + 1e-9)) + 1)
    return t[0] + period * np.arange(n)


@dataclass
class ReplayResult:
    """What :func:`replay` drew: the HTML file (if written), the meshcat URL, frame count."""

    html: Path | None
    url: str
    n_frames: int
    status: str
    meshcat: Any = None


def replay(
    recording: Recording,
    html: str | Path | None = None,
    failed: list[Recording] | tuple = (),
    meshcat: Any = None,
    scene: Any = None,
    frame_period: float = 1 / 30,
    hide: tuple[str, ...] = (),
    record: CycleRecord | None = None,
    run_config: dict[str, Any] | None = None,
    label: str | None = None,
    root: str | Path | None = None,
) -> ReplayResult:
    """Draw ``recording`` on meshcat and (if ``html``) write the standalone HTML replay.

    The HTML carries the colour key (:data:`KEY`) and, in its title and above the key,
    what it shows (:func:`describe` of ``recording``, ``record``, ``run_config`` and
    ``label``); the live meshcat page does not. A plan that was not simulated gets its
    planned path only. The recordings are checked first (:func:`check_recording`), and the
    animation has at most :data:`MAX_FRAMES` frames (decimated past that).

    Parameters
    ----------
    recording
        The run to animate.
    failed
        Other (failed) runs whose planned tool paths (purple) and contacts are drawn too.
    meshcat
        A ``Meshcat`` to draw on (default :func:`make_meshcat`).
    scene
        The :class:`negfb_control.scene.Scene` (default: read from ``recording.scene``).
    frame_period
        Seconds between animation frames.
    hide
        Model instances not to show (``"panda"``, ``"cube"``, ``"obstacle_box"``, ...).
    root
        The output folder ``html`` must resolve inside (:mod:`negfb_control.io`); None: not checked.
    """
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Rgba, Role, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    from models.franka.task import franka_task
    from negfb_control.scene import load_scene
    from sims.drake_scene import add_panda, add_scene_bodies

    check_recording(recording, label or "recording")
    for i, f in enumerate(failed):
        check_recording(f, f"failed recording {i}")
    if not (np.isfinite(frame_period) and frame_period > 0):
        raise ValueError(f"frame_period must be a positive number of seconds, got {frame_period}")
    if scene is None:
        scene = load_scene(recording.scene)
    task = franka_task(scene)
    mc = meshcat if meshcat is not None else make_meshcat()
    mc.Delete()
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
    robot = add_panda(plant)
    cube, _ = add_scene_bodies(plant, scene, task)
    plant.Finalize()
    vis = MeshcatVisualizer.AddToBuilder(
        builder,
        scene_graph,
        mc,
        MeshcatVisualizerParams(role=Role.kIllustration, delete_on_initialization_event=False),
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(context)
    mc.SetCameraPose(np.array(CAMERA_POSITION), np.array(CAMERA_TARGET))
    # paths and contact: 3-D primitives, since WebGL ignores line widths
    _draw_beads(
        mc,
        "/paths/planned",
        recording.plan_p,
        PLANNED_RADIUS,
        4 * PLANNED_RADIUS,
        Rgba(*PLANNED_COLOUR),
    )
    simulated = is_simulated(recording)
    if simulated:  # an unsimulated plan's "executed" path would be its planned one, drawn again
        _draw_tube(mc, "/paths/executed", recording.p_WT, EXECUTED_RADIUS, Rgba(*EXECUTED_COLOUR))
    for i, f in enumerate(failed):
        _draw_tube(mc, f"/paths/failed/{i}", f.plan_p, FAILED_RADIUS, Rgba(*FAILED_COLOUR))
        if np.all(np.isfinite(f.contact_point)):
            mc.SetObject(
                f"/contacts/failed/{i}", Sphere(FAILED_CONTACT_RADIUS), Rgba(*CONTACT_COLOUR)
            )
            mc.SetTransform(
                f"/contacts/failed/{i}", RigidTransform(np.asarray(f.contact_point, dtype=float))
            )
    if np.all(np.isfinite(recording.contact_point)):
        mc.SetObject("/contacts/this", Sphere(CONTACT_RADIUS), Rgba(*CONTACT_COLOUR))
        mc.SetTransform(
            "/contacts/this", RigidTransform(np.asarray(recording.contact_point, dtype=float))
        )
    # animation
    t = np.asarray(recording.t, dtype=float)
    frames = frame_times(t, frame_period)
    idx = np.minimum(np.searchsorted(t, frames), len(t) - 1)
    from pydrake.common.eigen_geometry import Quaternion

    vis.StartRecording(False)
    for k, i in enumerate(idx):
        context.SetTime(float(frames[k]))
        plant.SetPositions(pc, robot, recording.q[i])
        quat = recording.cube_quat[i] / np.linalg.norm(recording.cube_quat[i])
        plant.SetFreeBodyPose(pc, cube, RigidTransform(Quaternion(quat), recording.cube_p[i]))
        diagram.ForcedPublish(context)
    vis.StopRecording()
    vis.PublishRecording()
    for name in hide:
        mc.SetProperty(f"{VISUALIZER_PREFIX}/{name}", "visible", False)
    out = None
    if html is not None:
        out = Path(html)
        out.parent.mkdir(parents=True, exist_ok=True)
        from negfb_control.io import atomic_write_text

        title, info = describe(recording, record, run_config, label)
        key = KEY if simulated else tuple(k for k in KEY if k[0] != EXECUTED_COLOUR)
        atomic_write_text(out, add_key(mc.StaticHtml(), key, title, info), root)
    return ReplayResult(out, mc.web_url(), len(idx), recording.status, mc)
