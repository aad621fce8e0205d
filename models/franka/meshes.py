"""The Franka's collision meshes as FCL and Drake take them: convex hulls, checked convex.

The collision STLs of ``example-robot-data`` are convex up to tessellation noise: every STL
vertex is a hull vertex and the hull volume is within 0.05 % of the mesh's (below 1 mm), so
a mesh is taken as its convex hull. The hull contains the mesh, so it errs on the safe
side, and it is what Drake uses for a mesh's point contact too. :func:`load_convex_mesh`
gives the hull's vertices and triangles and refuses a mesh that is not convex
(:class:`NotConvexError`), unless any mesh's hull is asked for (the FR3's meshes are not
convex: :attr:`models.franka.world.WorldConfig.convex_hulls`). The FCL world
(:mod:`models.franka.world`) makes its ``fcl.Convex`` shapes of them and the Drake-ready
URDF (:mod:`models.franka.drake_urdf`) writes them as OBJ files, so that both hold the same
geometry.

Public API: :func:`load_convex_mesh`, :class:`NotConvexError`,
:data:`HULL_VOLUME_TOLERANCE`.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import cast

import numpy as np
import trimesh
from numpy.typing import NDArray

__all__ = ["load_convex_mesh", "NotConvexError", "HULL_VOLUME_TOLERANCE"]

HULL_VOLUME_TOLERANCE = 5e-4  # relative; the Panda meshes are within 3.4e-4


class NotConvexError(ValueError):
    """A collision mesh that is not convex (so ``fcl.Convex`` would misrepresent it)."""


@functools.lru_cache(maxsize=64)
def _hull(
    path: str, scale: tuple[float, float, float], any_mesh: bool = False
) -> tuple[NDArray, NDArray]:
    mesh = cast("trimesh.Trimesh", trimesh.load(path, force="mesh"))  # force="mesh": one Trimesh
    mesh.apply_scale(np.asarray(scale))
    hull = mesh.convex_hull
    ratio = abs(mesh.volume) / hull.volume if hull.volume > 0 else 0.0
    on_hull = len(np.unique(hull.vertices.round(9), axis=0)) >= len(
        np.unique(mesh.vertices.round(9), axis=0)
    )
    if not any_mesh and not (on_hull and ratio >= 1.0 - HULL_VOLUME_TOLERANCE):
        raise NotConvexError(
            f"{path} is not convex (volume / hull volume = {ratio:.6f}, all vertices on hull: {on_hull})"
        )
    V = np.asarray(hull.vertices, dtype=float)
    F = np.asarray(hull.faces, dtype=np.int64)
    V.setflags(write=False)
    F.setflags(write=False)
    return V, F


def load_convex_mesh(
    path: str | Path, scale: NDArray | None = None, any_mesh: bool = False
) -> tuple[NDArray, NDArray]:
    """Vertices (n, 3) and triangles (m, 3) of a convex mesh's hull, checked convex.

    ``any_mesh`` takes the hull of any mesh, unchecked (:attr:`models.franka.world.WorldConfig.convex_hulls`).

    Raises
    ------
    NotConvexError
        If some vertex lies inside the hull or the volumes differ by more than 0.05 %.
    """
    s = (1.0, 1.0, 1.0) if scale is None else tuple(float(v) for v in scale)
    return _hull(str(path), s, any_mesh)
