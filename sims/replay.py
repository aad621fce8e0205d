"""Recordings of simulated runs and their meshcat replay.

A :class:`Recording` is what :class:`sims.drake_executor.DrakeExecutor` saves for every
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

Public API: :class:`Recording`, :func:`save_recording`, :func:`load_recording`,
:func:`find_recordings` (of a run folder), :func:`replay` -> :class:`ReplayResult`,
:func:`make_meshcat`.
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

__all__ = ["Recording", "save_recording", "load_recording", "find_recordings", "read_cycle_log", "replay", "ReplayResult",
           "make_meshcat", "add_key", "CAMERA_POSITION", "CAMERA_TARGET", "RECORDING_VERSION", "KEY"]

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
KEY = ((PLANNED_COLOUR, "planned tool path (beads)"), (EXECUTED_COLOUR, "executed tool path"),
       (FAILED_COLOUR, "other failed plans"), (CONTACT_COLOUR, "first contact (small: other failed plans)"))
_MAX_SEGMENTS = 200
_ARRAYS = ("t", "q", "cube_quat", "cube_p", "p_WT", "p_WT_ref", "plan_q", "plan_times", "plan_p", "contact_point")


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


def save_recording(rec: Recording, path: str | Path) -> Path:
    """Write ``rec`` as NPZ atomically; returns the path."""
    from negfb_control.io import atomic_write_bytes, to_jsonable

    arrays = {k: np.asarray(getattr(rec, k), dtype=float) for k in _ARRAYS}
    meta = {"version": RECORDING_VERSION, "scene": rec.scene, "outcome": to_jsonable(rec.outcome)}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def load_recording(path: str | Path) -> Recording:
    """Read a recording written by :func:`save_recording` (never unpickles).

    Raises
    ------
    ValueError
        If it is not such a recording (a bad archive, missing arrays, or metadata that is
        not the JSON object :func:`save_recording` writes).
    """
    import zipfile

    try:
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            if not isinstance(meta, dict) or not isinstance(meta.get("outcome", {}), dict):
                raise ValueError("its metadata is not a JSON object with an outcome object")
            if meta.get("version") != RECORDING_VERSION:
                raise ValueError(f"{path}: recording version {meta.get('version')}, expected {RECORDING_VERSION}")
            return Recording(**{k: z[k] for k in _ARRAYS}, scene=str(meta.get("scene", "")),
                             outcome=meta.get("outcome", {}))
    except (KeyError, OSError, EOFError, UnicodeDecodeError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: not a recording ({exc})") from None


def read_cycle_log(log: str | Path, warn: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """The records of a run's ``cycles.jsonl``, tolerating the half-written last line a kill leaves.

    ``append_jsonl`` writes one line per completed cycle and fsyncs it, so a run killed
    mid-write can end in a partial line. That line is skipped, with ``warn`` told which
    (default: a ``RuntimeWarning``): the records before it are whole, and the cycle it
    was writing is still in the trial's state, which ``--resume`` rebuilds the log from.
    Any other line that is not a JSON object is corruption, not a kill: refused.

    Raises
    ------
    ValueError
        Naming the line, for a malformed line other than the last.
    """
    log = Path(log)
    raw = log.read_bytes()
    lines = raw.split(b"\n")
    records = []
    for k, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line.decode("utf-8"))
            if not isinstance(rec, dict):
                raise ValueError(f"a JSON {type(rec).__name__}, not an object")
        except (ValueError, UnicodeDecodeError) as exc:
            last = all(not rest.strip() for rest in lines[k:])
            if last and not raw.endswith(b"\n"):
                message = f"{log}: line {k} is half-written (the run was stopped mid-write); skipped"
                if warn is None:
                    import warnings

                    warnings.warn(message, RuntimeWarning, stacklevel=2)
                else:
                    warn(message)
                continue
            raise ValueError(f"{log}: line {k} is not a cycle record ({exc})") from None
        records.append(rec)
    return records


def find_recordings(run: str | Path, trial: int | None = None,
                    warn: Callable[[str], None] | None = None) -> list[tuple[dict[str, Any], Path]]:
    """The records of a run folder (``cycles.jsonl``) that reference a recording, with its path.

    The path is as recorded (absolute, or relative to the run folder) or, failing that,
    in the run's ``recordings`` folder; records come in file order, optionally only one
    trial's, and a record whose file is found nowhere is left out. A half-written last
    line is skipped (see :func:`read_cycle_log`; ``warn`` is told).

    Raises
    ------
    FileNotFoundError
        If ``run`` holds no ``cycles.jsonl``.
    ValueError
        If a line of it, other than a half-written last one, is not a cycle record.
    """
    run = Path(run)
    out = []
    log = run / "cycles.jsonl"
    if not log.is_file():
        raise FileNotFoundError(f"{run}: no cycles.jsonl (not a run folder)")
    for k, rec in enumerate(read_cycle_log(log, warn), start=1):
        details = rec.get("details") or {}
        path = details.get("recording") if isinstance(details, dict) else None
        if not isinstance(path, str) or not path or (trial is not None and rec.get("trial") != trial):
            continue
        if not all(isinstance(rec.get(key, 0), int) for key in ("trial", "cycle")):
            raise ValueError(f"{log}: record {k} has a trial or cycle that is not an integer")
        p = Path(path)
        for cand in (p, run / p, run / "recordings" / p.name):
            if cand.is_file():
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

    if port is not None and not 0 <= int(port) <= 65535:  # before Drake, which aborts on -1 and wraps 70000
        raise InputError("meshcat", None, f"port must be in 1..65535, or 0 for any free one; got {port}")
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    params.host = "localhost"
    if port is not None:
        params.port = int(port)
    try:
        return Meshcat(params)
    except RuntimeError as exc:
        held = port not in (None, 0) and _port_in_use(int(port))
        problem = (f"port {port} on localhost is already in use by another program; choose another port, "
                   "or 0 for a free one" if held else f"meshcat cannot listen on localhost port {port or 'any'}")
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
        mc.SetTransform(f"{path}/segment{i}", RigidTransform(RotationMatrix.MakeFromOneVector(d, 2), (a + b) / 2))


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


def add_key(html: str, key: tuple[tuple[tuple[float, ...], str], ...] = KEY) -> str:
    """``html`` (a ``Meshcat.StaticHtml`` page) with a fixed colour key in its top left corner.

    Meshcat has no legend widget, so a small absolutely positioned ``div`` (id
    ``negfb-key``, inline CSS, no network) listing colour and meaning goes before
    ``</body>``, or at the end if there is none.
    """
    import html as _html

    rows = "".join(
        '<div style="margin:2px 0"><span style="display:inline-block;width:12px;height:12px;'
        f"margin-right:6px;vertical-align:middle;border:1px solid #333;background:rgb({int(255 * c[0])},"
        f'{int(255 * c[1])},{int(255 * c[2])})"></span>{_html.escape(text)}</div>' for c, text in key)
    div = ('<div id="negfb-key" style="position:absolute;top:8px;left:8px;z-index:10;padding:6px 8px;'
           "background:rgba(255,255,255,0.85);border:1px solid #888;border-radius:4px;"
           f'font:12px sans-serif;color:#111;pointer-events:none">{rows}</div>')
    at = html.rfind("</body>")
    return html + div if at < 0 else html[:at] + div + html[at:]


@dataclass
class ReplayResult:
    """What :func:`replay` drew: the HTML file (if written), the meshcat URL, frame count."""

    html: Path | None
    url: str
    n_frames: int
    status: str
    meshcat: Any = None


def replay(recording: Recording, html: str | Path | None = None, failed: list[Recording] | tuple = (),
           meshcat: Any = None, scene: Any = None, frame_period: float = 1 / 30,
           hide: tuple[str, ...] = ()) -> ReplayResult:
    """Draw ``recording`` on meshcat and (if ``html``) write the standalone HTML replay.

    The HTML carries the colour key (:data:`KEY`); the live meshcat page does not.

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
    """
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Rgba, Role, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    from models.franka_task import franka_task
    from negfb_control.scene import load_scene
    from sims.drake_scene import add_panda, add_scene_bodies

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
    vis = MeshcatVisualizer.AddToBuilder(builder, scene_graph, mc,
                                         MeshcatVisualizerParams(role=Role.kIllustration, delete_on_initialization_event=False))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(context)
    mc.SetCameraPose(np.array(CAMERA_POSITION), np.array(CAMERA_TARGET))
    # paths and contact: 3-D primitives, since WebGL ignores line widths
    _draw_beads(mc, "/paths/planned", recording.plan_p, PLANNED_RADIUS, 4 * PLANNED_RADIUS, Rgba(*PLANNED_COLOUR))
    _draw_tube(mc, "/paths/executed", recording.p_WT, EXECUTED_RADIUS, Rgba(*EXECUTED_COLOUR))
    for i, f in enumerate(failed):
        _draw_tube(mc, f"/paths/failed/{i}", f.plan_p, FAILED_RADIUS, Rgba(*FAILED_COLOUR))
        if np.all(np.isfinite(f.contact_point)):
            mc.SetObject(f"/contacts/failed/{i}", Sphere(FAILED_CONTACT_RADIUS), Rgba(*CONTACT_COLOUR))
            mc.SetTransform(f"/contacts/failed/{i}", RigidTransform(np.asarray(f.contact_point, dtype=float)))
    if np.all(np.isfinite(recording.contact_point)):
        mc.SetObject("/contacts/this", Sphere(CONTACT_RADIUS), Rgba(*CONTACT_COLOUR))
        mc.SetTransform("/contacts/this", RigidTransform(np.asarray(recording.contact_point, dtype=float)))
    # animation
    t = np.asarray(recording.t, dtype=float)
    frames = np.arange(t[0], t[-1] + 1e-9, frame_period) if len(t) > 1 else t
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

        atomic_write_text(out, add_key(mc.StaticHtml()))
    return ReplayResult(out, mc.web_url(), len(idx), recording.status, mc)
