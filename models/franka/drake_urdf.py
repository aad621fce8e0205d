"""A Drake-ready copy of the Panda URDF, written once to a cache directory.

Drake's pip wheel ships no Franka model and its parser rejects ``.stl`` collision meshes
(README, "The Franka Panda, in Drake"). :func:`drake_ready_urdf` writes, from the same
``example-robot-data`` files Pinocchio loads:

- ``urdf/panda.urdf``: the original URDF with
  - each collision STL replaced by an OBJ of its convex hull (the very geometry the FCL
    world uses, :func:`models.franka.meshes.load_convex_mesh`), marked
    ``<drake:declare_convex/>`` (Drake would take the hull for point contact anyway);
  - visual meshes (``.dae``) copied beside it;
  - one ``<transmission>`` per joint (arm and fingers) so that Drake adds actuators with
    the URDF effort limits (87 / 12 N m, 100 N);
  - ``<drake:collision_filter_group>`` elements for the 35 link pairs the SRDF disables
    (Drake does not read SRDF), so that Drake's self-collision candidates are the same 44
    geometry pairs the FCL world checks;
- ``meshes/collision/*.obj`` and ``meshes/visual/*.dae``.

The cache lives in ``<cache_dir>/panda_drake/<key>/`` with ``key`` a hash of the source
files and of this converter's version; ``cache_dir`` defaults to ``$NEGFB_CACHE_DIR`` or
``~/.cache/negfb_control``. It is written to a temporary directory and renamed, so
concurrent callers never see half a model. Link and joint names are the URDF's
(``panda_link0`` .. ``panda_hand``, ``panda_hand_tcp`` is the tool frame). The base is not
welded: weld it with ``plant.WeldFrames(plant.world_frame(),
plant.GetFrameByName("panda_link0"))`` before ``Finalize()``. The finger joints keep their
``<mimic>``; ``<safety_controller>`` is dropped (Drake does not support it; its limits equal
the joints' ``<limit>``).

Public API: :func:`drake_ready_urdf` -> ``Path``, :func:`default_cache_dir`,
:data:`MODEL_NAME`.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh

from models.franka.meshes import load_convex_mesh
from models.franka.robot import PandaFiles, find_panda_files, srdf_disabled_pairs

__all__ = ["drake_ready_urdf", "default_cache_dir", "MODEL_NAME", "CONVERTER_VERSION"]

MODEL_NAME = "panda"
CONVERTER_VERSION = "3"
DRAKE_NS = "http://drake.mit.edu"
PACKAGE_PREFIX = "package://"


def default_cache_dir() -> Path:
    """``$NEGFB_CACHE_DIR``, else ``$XDG_CACHE_HOME/negfb_control``, else ``~/.cache/negfb_control``."""
    env = os.environ.get("NEGFB_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "negfb_control"


def _resolve(uri: str, files: PandaFiles) -> Path:
    if uri.startswith(PACKAGE_PREFIX):
        return files.share_dir / uri[len(PACKAGE_PREFIX) :]
    p = Path(uri)
    return p if p.is_absolute() else files.urdf.parent / p


def _cache_key(files: PandaFiles) -> str:
    h = hashlib.sha256(CONVERTER_VERSION.encode())
    for f in [files.urdf, files.srdf, *sorted(files.collision_mesh_dir.glob("*.stl"))]:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _write_obj(V: np.ndarray, F: np.ndarray, path: Path) -> None:
    mesh = trimesh.Trimesh(vertices=V, faces=F, process=False)
    path.write_text(
        trimesh.exchange.obj.export_obj(
            mesh, include_normals=False, include_texture=False, digits=17
        )
    )


def _build(files: PandaFiles, out: Path) -> None:
    ET.register_namespace("drake", DRAKE_NS)
    tree = ET.parse(files.urdf)
    robot = tree.getroot()
    (out / "urdf").mkdir(parents=True)
    (out / "meshes" / "collision").mkdir(parents=True)
    (out / "meshes" / "visual").mkdir(parents=True)
    for kind in ("collision", "visual"):
        for el in robot.iter(kind):
            for mesh in el.iter("mesh"):
                src = _resolve(mesh.attrib["filename"], files)
                if kind == "collision":
                    V, F = load_convex_mesh(src)
                    dst = out / "meshes" / "collision" / (src.stem + ".obj")
                    if not dst.exists():
                        _write_obj(np.asarray(V), np.asarray(F), dst)
                    ET.SubElement(mesh, f"{{{DRAKE_NS}}}declare_convex")
                else:
                    dst = out / "meshes" / "visual" / src.name
                    if not dst.exists():
                        shutil.copyfile(src, dst)
                mesh.attrib["filename"] = os.path.relpath(dst, out / "urdf")
    # Drake ignores <safety_controller> with a warning per joint; its limits equal <limit>
    for joint in robot.findall("joint"):
        for sc in joint.findall("safety_controller"):
            joint.remove(sc)
    # actuators: one transmission per non-fixed joint, effort limit from the URDF
    for joint in robot.findall("joint"):
        if joint.attrib.get("type") == "fixed":
            continue
        name = joint.attrib["name"]
        tr = ET.SubElement(robot, "transmission", {"name": f"{name}_tran"})
        ET.SubElement(tr, "type").text = "transmission_interface/SimpleTransmission"
        j = ET.SubElement(tr, "joint", {"name": name})
        ET.SubElement(j, "hardwareInterface").text = "hardware_interface/EffortJointInterface"
        act = ET.SubElement(tr, "actuator", {"name": f"{name}_motor"})
        ET.SubElement(act, "mechanicalReduction").text = "1"
    # the SRDF's disabled pairs as Drake collision filter groups
    for i, (a, b) in enumerate(srdf_disabled_pairs(files)):
        group = ET.SubElement(
            robot, f"{{{DRAKE_NS}}}collision_filter_group", {"name": f"srdf_disabled_{i}"}
        )
        ET.SubElement(group, f"{{{DRAKE_NS}}}member", {"link": a})
        ET.SubElement(group, f"{{{DRAKE_NS}}}member", {"link": b})
        ET.SubElement(
            group, f"{{{DRAKE_NS}}}ignored_collision_filter_group", {"name": f"srdf_disabled_{i}"}
        )
    ET.indent(tree)
    tree.write(out / "urdf" / "panda.urdf", encoding="unicode", xml_declaration=True)


def drake_ready_urdf(
    cache_dir: str | Path | None = None, force: bool = False, files: PandaFiles | None = None
) -> Path:
    """Path of the Drake-ready Panda URDF, built on first use and cached.

    Parameters
    ----------
    cache_dir
        Root of the cache (default :func:`default_cache_dir`).
    force
        Rebuild even if a cached copy exists.

    Returns
    -------
    Path
        ``<cache_dir>/panda_drake/<key>/urdf/panda.urdf``; load it with
        ``pydrake.multibody.parsing.Parser(plant).AddModels(str(path))``.
    """
    files = files or find_panda_files()
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    final = root / "panda_drake" / _cache_key(files)
    urdf = final / "urdf" / "panda.urdf"
    if urdf.is_file() and not force:
        return urdf
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=final.parent))
    try:
        _build(files, tmp)
        if final.exists():
            if not force and urdf.is_file():  # another process finished first
                return urdf
            shutil.rmtree(final)
        try:
            os.replace(tmp, final)
        except OSError:
            if not urdf.is_file():  # not a concurrent builder's finished copy
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return urdf
