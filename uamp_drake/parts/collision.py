"""Simple convex collision pieces of a part (object frame, metres) for contact simulation.

A part's visual mesh makes a poor hydroelastic collision geometry: the bottom-face triangles around an L-panel's
screw holes gave a ~720-polygon contact patch with the compliant table and cut the station's real-time factor
from ~26 (no part) to 0.7. The pieces here are convex hulls of slabs of the mesh — an L-panel's plate and wall
(boxes without holes), slabs along the axis of a round part — registered as ``Convex`` shapes
(`uamp_drake.parts.export`) and used by `uamp_drake.systems.physics_check`.
"""

from __future__ import annotations

import numpy as np
import trimesh

from uamp_drake.part import PartError
from uamp_drake.parts.plates import PLATE_T


def split_mesh(vertices: np.ndarray, faces: np.ndarray, axis: int, cuts: list[float] | np.ndarray) -> list[np.ndarray]:
    """Vertex sets of a closed mesh between consecutive planes ``x_axis = cut`` (object frame, metres).

    Each piece is the mesh vertices in the slab plus the points where mesh edges cross its bounding planes, so
    its hull is the hull of (mesh ∩ slab): exact for a mesh that is convex inside every slab, an outer
    approximation otherwise.
    """
    V = np.asarray(vertices, dtype=float)
    F = np.asarray(faces, dtype=np.int64)
    if axis not in (0, 1, 2):
        raise PartError(f"axis must be 0, 1 or 2, got {axis}")
    x = V[:, axis]
    planes = np.concatenate([[x.min()], np.sort(np.asarray(cuts, dtype=float)), [x.max()]])
    if np.any(np.diff(planes) <= 0.0):
        raise PartError(f"cuts {list(cuts)} must lie strictly inside the part's extent along axis {axis}")
    edges = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    xa, xb = x[edges[:, 0]], x[edges[:, 1]]
    pieces = []
    for lo, hi in zip(planes[:-1], planes[1:], strict=True):
        pts = [V[(x >= lo) & (x <= hi)]]
        for c in (lo, hi):
            crossing = (xa - c) * (xb - c) < 0.0
            t = (c - xa[crossing]) / (xb[crossing] - xa[crossing])
            a, b = V[edges[crossing, 0]], V[edges[crossing, 1]]
            pts.append(a + t[:, None] * (b - a))
        pieces.append(np.concatenate(pts))
    return pieces


def split_pieces(part: object, axis: int, cuts: list[float] | np.ndarray) -> list[np.ndarray]:
    """Convex pieces of ``part`` between consecutive planes ``x_axis = cut`` (see :func:`split_mesh`).

    Exact for a part that is convex inside every slab (an L-panel split at the inner face of its wall).
    """
    return split_mesh(part.mesh.vertices, part.mesh.faces, axis, cuts)


def default_pieces(part: object, n_slabs: int = 6) -> list[np.ndarray]:
    """Convex pieces for contact: an L-panel split 0.2 mm off the inner face of its wall (plate + wall,
    exact for contact up to a 0.2 mm sliver), parts symmetric about x and the motor in ``n_slabs`` slabs along
    x (follows steps and grooves), else the hull."""
    lo, hi = np.asarray(part.mesh.vertices).min(axis=0), np.asarray(part.mesh.vertices).max(axis=0)
    if part.name.startswith("panel_"):
        # 0.2 mm into the plate: a cut exactly at the wall's inner face would put that face into both slabs.
        return split_pieces(part, 1, [PLATE_T * 1e-3 + 2e-4])
    if part.symmetric_x or part.name == "motor":
        return split_pieces(part, 0, np.linspace(lo[0], hi[0], n_slabs + 1)[1:-1])
    return [np.asarray(part.hull_vertices, dtype=float)]


def collision_hulls(part: object, pieces: list[np.ndarray] | None = None) -> list[trimesh.Trimesh]:
    """Convex hulls (object frame, metres) of ``pieces`` (default: `default_pieces`); each must span a volume."""
    hulls = []
    for k, points in enumerate(default_pieces(part) if pieces is None else pieces):
        hull = trimesh.convex.convex_hull(np.asarray(points, dtype=float))
        if not hull.volume > 0.0:
            raise PartError(f"convex piece {k} of {getattr(part, 'name', 'part')!r} spans no volume")
        hulls.append(hull)
    if not hulls:
        raise PartError("at least one convex piece is needed")
    return hulls
