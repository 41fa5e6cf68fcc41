"""Solid-modelling helpers for the built-in parts (manifold3d booleans), dimensions in millimetres.

Every helper returns a :class:`manifold3d.Manifold` in millimetres; :func:`to_trimesh` converts the final
solid to a trimesh in metres. Round features use ``SEGMENTS`` segments (vertex counts stay moderate: the
action models run on the hull vertices).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import manifold3d as m3
import numpy as np
import trimesh

SEGMENTS = 48  # segments of large round features
SMALL_SEGMENTS = 20  # segments of small holes (radius < 3 mm)

Manifold = m3.Manifold


def _segments(radius: float, segments: int | None) -> int:
    return segments or (SMALL_SEGMENTS if radius < 3.0 else SEGMENTS)


def box(lo: Sequence[float], hi: Sequence[float]) -> Manifold:
    """Axis-aligned box between corners ``lo`` and ``hi``."""
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    return Manifold.cube(tuple(hi_a - lo_a)).translate(tuple(lo_a))


_TO_AXIS = {"x": (0.0, 90.0, 0.0), "y": (-90.0, 0.0, 0.0), "z": (0.0, 0.0, 0.0)}


def cylinder(axis: str, centre: Sequence[float], radius: float, start: float, stop: float,
             segments: int | None = None) -> Manifold:
    """Cylinder along ``axis`` ("x", "y" or "z") through ``centre``, from ``start`` to ``stop`` on that axis.

    ``centre`` gives the two other coordinates in (x, y, z) order with the axis coordinate ignored.
    """
    # Positional segment count: manifold3d 3.x names it ``circular_segments``, 4.x ``quality``.
    cyl = Manifold.cylinder(stop - start, radius, radius, _segments(radius, segments))
    cyl = cyl.rotate(_TO_AXIS[axis])
    offset = list(map(float, centre))
    offset["xyz".index(axis)] = start
    return cyl.translate(tuple(offset))


def prism_z(polygon: Sequence[Sequence[float]], z0: float, z1: float) -> Manifold:
    """Extrusion along z of a counter-clockwise (x, y) polygon between ``z0`` and ``z1``."""
    section = m3.CrossSection([np.asarray(polygon, float)])
    return Manifold.extrude(section, z1 - z0).translate((0.0, 0.0, z0))


def slot(axis: str, c0: Sequence[float], c1: Sequence[float], width: float, start: float,
         stop: float) -> Manifold:
    """Slot (stadium) through ``axis``: the hull of two cylinders of diameter ``width`` centred at c0, c1.

    ``c0`` and ``c1`` are (x, y, z) points; their coordinate along ``axis`` is ignored.
    """
    r = width / 2.0
    return Manifold.batch_hull([cylinder(axis, c, r, start, stop) for c in (c0, c1)])


def rounded_rectangle(width: float, depth: float, radius: float, n_arc: int = 8) -> list[tuple[float, float]]:
    """CCW (x, y) outline of [0, width] x [0, depth] with the two corners at y = depth rounded."""
    pts: list[tuple[float, float]] = [(0.0, 0.0), (width, 0.0)]
    for cx, cy, a0 in ((width - radius, depth - radius, 0.0), (radius, depth - radius, 90.0)):
        for a in np.radians(np.linspace(a0, a0 + 90.0, n_arc)):
            pts.append((cx + radius * math.cos(a), cy + radius * math.sin(a)))
    return pts


def revolve_x(profile: Sequence[Sequence[float]], segments: int = SEGMENTS) -> Manifold:
    """Solid of revolution about the x axis from a closed ``(x, r)`` profile (any orientation, r >= 0).

    The tessellation is phased so that side-face normals point at multiples of ``360° / segments`` about x,
    including +y and +z: with ``segments`` a multiple of 12 every 30° grasp of the rings about x
    (`round_parts`) closes on two flat faces, e.g. horizontally on a part lying on a side face.
    """
    pts = np.asarray(profile, float)
    section_pts = pts[:, ::-1].copy()  # 2-D (X = radius, Y = axial)
    area = 0.5 * np.sum(section_pts[:, 0] * np.roll(section_pts[:, 1], -1)
                        - np.roll(section_pts[:, 0], -1) * section_pts[:, 1])
    if area < 0:
        section_pts = section_pts[::-1]
    solid = Manifold.revolve(m3.CrossSection([section_pts]), segments)  # positional: see cylinder()
    solid = solid.rotate((0.0, 90.0, 0.0))  # revolve axis z -> x (z -> x, x -> -z)
    return solid.rotate((180.0 / segments, 0.0, 0.0))  # vertices at odd half-segments: normals on the grid


def round_belt_groove(x_centre: float, r_outer: float, width: float = 6.0, depth: float = 3.0,
                      flank_deg: float = 30.0, n_arc: int = 9) -> list[tuple[float, float]]:
    """Outer-radius profile ``(x, r)`` of a V groove for a round belt, left to right.

    The flanks lean ``flank_deg`` from the radial direction (a 60° V) and meet a circular bottom tangent
    to both flanks, ``depth`` below ``r_outer``; ``width`` is the opening at ``r_outer``.
    """
    t = math.tan(math.radians(flank_deg))
    half = width / 2.0
    rho = (half - t * depth) / (math.sqrt(1.0 + t * t) - t)  # bottom radius tangent to the flanks
    if rho <= 0:
        raise ValueError("groove too deep for its width and flank angle")
    r_centre = r_outer - depth + rho
    tangent = math.radians(flank_deg)  # angle of the tangent points seen from the arc centre, from +x
    pts = [(x_centre - half, r_outer)]
    for a in np.linspace(math.pi - tangent, tangent, n_arc):  # left tangent point -> right tangent point
        # the arc lies below its centre: r = r_centre - rho sin(a)
        pts.append((x_centre + rho * math.cos(a), r_centre - rho * math.sin(a)))
    pts.append((x_centre + half, r_outer))
    return pts


def to_trimesh(solid: Manifold) -> trimesh.Trimesh:
    """The solid as a trimesh in metres (the helpers work in millimetres)."""
    if solid.status() != m3.Error.NoError or solid.is_empty():
        raise ValueError(f"invalid solid: {solid.status()}")
    mesh = solid.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=float)[:, :3] * 1e-3
    return trimesh.Trimesh(vertices=vertices, faces=np.asarray(mesh.tri_verts, dtype=np.int64), process=True)
