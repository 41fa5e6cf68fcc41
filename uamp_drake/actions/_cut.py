"""Per-particle cut of a mesh by the gripper's half-spaces, compiled (ALGORITHMS.md §4.2, §5.2).

The reference cuts the mesh triangle by triangle, three planes in turn, for every particle, and keeps the vertex
list of the result. Downstream (grasp, push) only the **convex hull** of that vertex set matters, so we compute a
set with the same convex hull directly:

* the original vertices inside all half-spaces;
* for every mesh edge and plane, the crossing point, if it lies inside the other half-spaces;
* for every triangle and pair of planes, the point where the triangle meets the line common to both planes, if it
  lies inside the remaining half-spaces (the corners of the cut; the reference gets them from the edges it created
  with the first cut).

This is the vertex set of mesh ∩ region (without the reference's triangle re-stitching quirks, §1.8), i.e. the
material the pads can touch. It is *not* conv(mesh) ∩ region: for a non-convex part the slab of the pads may
contain empty space of the hull, which a pad cannot push on.

Cost control: the planes are fixed in the gripper frame and particles differ by small motions, so only edges and
triangles that straddle a plane for *some* particle (by the per-vertex range of the signed distances over the
particles) are examined. Of the vertices inside the region for *every* particle (the common core), those strictly
inside the polytope spanned by its extreme points in 26 directions are not hull vertices and are dropped (exact:
the hull of the union is unchanged; a compiled search, ~20× cheaper here than a full 3-D hull). Mesh vertices
strictly inside that polytope are inside the cut's hull for every particle; they, and the edges and triangles made
only of them, are skipped (only the hull of the cut matters downstream, see the grasp and push models). A
crossing on a *flat* edge (its two triangles coplanar, :func:`flat_edges`) lies inside the segment along which
the plane cuts their planar facet, between points that are in the set (crossings of the facet's boundary edges, or
corners where another plane clips it), so unless it lies on another plane (where it is such a clip point) it is
redundant (:func:`cut`), and edges strictly inside the other planes for every particle are not even examined when
the redundant points are left out. A plane that is the same for every particle, bit for bit, crosses an edge
whose ends are strictly inside the other planes for every particle at one point that is in every particle's cut:
such crossings join the core, computed once (:func:`_core_crossings`). When only
the hull of the projection along a common view matters (``drop_redundant``), the polygon of the core's projection
does that job instead, in 2-D (:func:`_core_lines`): what projects deep inside it is left out. The
per-particle work is a compiled kernel (numba) over the particles and the remaining candidates; its output is
gathered per particle (ragged rows padded to the longest) in a fixed order: core, vertices, edge crossings plane by
plane, corners pair of planes by pair.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numba.typed import List

from uamp_drake.actions._geometry import append_distinct
from uamp_drake.actions._hull import _hull_rows
from uamp_drake.actions._parallel import block, row_chunks

_INSIDE_EPS = 1e-12  # metres; crossing points are on a plane up to rounding
_MAX_PLANES = 21  # the candidate selection packs 3 bits per plane into an int64
_PARALLEL_SIN = 1e-12  # an edge within this angle [rad] of the view direction projects onto a point
_EPS = np.finfo(np.float64).eps
_LINE_ENDS_MAX = 32  # distinct places near the ends of a line compared for twins (beyond, none flagged)
#: Smallest common core that is reduced (:func:`_reduce_core`); smaller ones are kept whole.
_CORE_REDUCE_MIN = 100
#: Unit directions whose extreme core points span the inner polytope of :func:`_reduce_core`: the 26 directions to
#: the faces, edges and corners of a cube.
_DIRECTIONS = np.array([d for d in np.ndindex(3, 3, 3) if d != (1, 1, 1)], dtype=float) - 1.0
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)


def _reduce_core(vertices: np.ndarray, core: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop from the vertices inside the region for every particle (the core) those that cannot be vertices of
    its convex hull, and find the mesh vertices that can never matter.

    The extreme core vertices in the 26 :data:`_DIRECTIONS` span a polytope inside conv(core)
    (:func:`_inner_facets`). A vertex strictly inside it (by more than 1e-9 of the part size) is strictly inside
    conv(core), so inside the cut's hull for every particle: it is flagged in the returned (V,) mask, and a
    crossing on an edge, or a corner on a triangle, all of whose vertices are is skipped too. The kept core
    indices are the others (a superset of the hull vertices: exact). Cores of fewer than ``_CORE_REDUCE_MIN``
    vertices are kept whole.
    """
    deep = np.zeros(len(vertices), dtype=bool)
    if len(core) < _CORE_REDUCE_MIN:
        return core, deep
    eq = _inner_facets(vertices[core], _DIRECTIONS)
    if len(eq) == 0:
        return core, deep
    _mark_deep(vertices, core, eq, 1e-9, deep)
    return core[~deep[core]], deep


@numba.njit(cache=True)
def _inner_facets(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Facet planes ``(H, 4)`` (``n·x + d <= 0`` inside, ``n`` unit) of the convex hull of the extreme points of
    ``points (M, 3)`` in ``directions (D, 3)``; none (0 rows) if those are coplanar or fewer than four.

    Every plane through three non-collinear extreme points with all of them on one side (to rounding) is a facet
    plane, and every facet has such a triple, so testing all triples (D <= 26: at most 2600) finds them all.
    """
    n_dir = directions.shape[0]
    ext = np.empty(n_dir, dtype=np.int64)
    k = 0
    for d in range(n_dir):
        best, arg = -np.inf, 0
        for i in range(points.shape[0]):
            v = directions[d, 0] * points[i, 0] + directions[d, 1] * points[i, 1] + directions[d, 2] * points[i, 2]
            if v > best:
                best, arg = v, i
        k = append_distinct(ext, k, arg)
    p = points[ext[:k]]
    scale = 0.0
    for i in range(k):
        for c in range(3):
            scale = max(scale, abs(p[i, c]))
    slack = 64.0 * _EPS * max(scale, 1e-300)
    out = np.empty((k * (k - 1) * (k - 2) // 6, 4))
    h = 0
    for a in range(k):
        for b in range(a + 1, k):
            for c in range(b + 1, k):
                ux, uy, uz = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
                vx, vy, vz = p[c, 0] - p[a, 0], p[c, 1] - p[a, 1], p[c, 2] - p[a, 2]
                nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
                norm = np.sqrt(nx * nx + ny * ny + nz * nz)
                if not norm > 1e-12 * scale * scale:  # (nearly) collinear
                    continue
                nx, ny, nz = nx / norm, ny / norm, nz / norm
                off = -(nx * p[a, 0] + ny * p[a, 1] + nz * p[a, 2])
                lo, hi = 0.0, 0.0
                for i in range(k):
                    s = nx * p[i, 0] + ny * p[i, 1] + nz * p[i, 2] + off
                    lo, hi = min(lo, s), max(hi, s)
                if hi <= slack and lo >= -slack:
                    continue  # all on the plane: a flat set has no facet
                if hi <= slack:
                    out[h, 0], out[h, 1], out[h, 2], out[h, 3] = nx, ny, nz, off
                    h += 1
                elif lo >= -slack:
                    out[h, 0], out[h, 1], out[h, 2], out[h, 3] = -nx, -ny, -nz, -off
                    h += 1
    return out[:h].copy()


@numba.njit(cache=True)
def _mark_deep(vertices: np.ndarray, core: np.ndarray, eq: np.ndarray, rel_margin: float, deep: np.ndarray) -> None:
    """Set ``deep[v]`` for the vertices strictly inside the bounding box of ``vertices[core]`` and below every
    facet ``eq (H, 4)`` of a polytope inside their hull (``n·x + d <= 0`` inside) by more than ``rel_margin``
    times the part size."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for c in core:
        for k in range(3):
            lo[k], hi[k] = min(lo[k], vertices[c, k]), max(hi[k], vertices[c, k])
    size = 0.0
    for k in range(3):
        size = max(size, np.max(vertices[:, k]) - np.min(vertices[:, k]))
    margin = rel_margin * size
    for v in range(vertices.shape[0]):
        x, y, z = vertices[v, 0], vertices[v, 1], vertices[v, 2]
        if not (lo[0] < x < hi[0] and lo[1] < y < hi[1] and lo[2] < z < hi[2]):
            continue
        inside = True
        for h in range(eq.shape[0]):
            if eq[h, 0] * x + eq[h, 1] * y + eq[h, 2] * z + eq[h, 3] >= -margin:
                inside = False
                break
        deep[v] = inside


def edge_faces(faces: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``(E, 2)`` indices of the two triangles at each edge of ``mesh_edges(faces)``; -1 where an edge has only one
    (a boundary) and (-1, -1) where it has more than two (non-manifold)."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(len(faces)), 3)
    key = e[:, 0].astype(np.int64) * (int(edges.max(initial=0)) + 1) + e[:, 1]
    ekey = edges[:, 0].astype(np.int64) * (int(edges.max(initial=0)) + 1) + edges[:, 1]
    idx = np.searchsorted(ekey, key)
    order = np.argsort(idx, kind="stable")
    idx, owner = idx[order], owner[order]
    count = np.bincount(idx, minlength=len(edges))
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    out = np.full((len(edges), 2), -1, dtype=np.int64)
    slot = np.arange(len(idx)) - start[idx]
    two = slot < 2
    out[idx[two], slot[two]] = owner[two]
    out[count > 2] = -1
    return out


def flat_edges(vertices: np.ndarray, faces: np.ndarray, edges: np.ndarray, adjacency: np.ndarray, tol: float
               ) -> np.ndarray:
    """``(E,)`` whether each edge of ``edges`` lies between two triangles of ``faces`` (``adjacency``,
    :func:`edge_faces`) that are coplanar: each one's opposite vertex within ``tol`` [m] of the other's plane
    (degenerate triangles are never coplanar). A plane crosses such an edge inside the segment it cuts from their
    common facet."""
    flat = (adjacency[:, 0] >= 0) & (adjacency[:, 1] >= 0)
    f0, f1 = faces[np.maximum(adjacency[:, 0], 0)], faces[np.maximum(adjacency[:, 1], 0)]
    a = vertices[edges[:, 0]]
    for this, other in ((f0, f1), (f1, f0)):
        n = np.cross(vertices[this[:, 1]] - vertices[this[:, 0]], vertices[this[:, 2]] - vertices[this[:, 0]])
        norm = np.linalg.norm(n, axis=1)
        # The other triangle's vertex that is not on the edge.
        opposite = np.where((other != edges[:, :1]) & (other != edges[:, 1:]), other, -1).max(axis=1)
        height = np.abs(np.einsum("ij,ij->i", n, vertices[np.maximum(opposite, 0)] - a))
        flat &= (norm > 0.0) & (opposite >= 0) & (height <= tol * norm)
    return flat


def silhouette_candidates(
    vertices: np.ndarray, edges: np.ndarray, faces: np.ndarray, adjacency: np.ndarray, view_O: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and edges that can be on the outline of the mesh seen along the directions ``view_O (N, 3)``.

    For a projection along d (the vertical, for push), an edge whose two triangles face the same way (sign of
    n·d) for every direction projects inside the silhouette, and so does a crossing of it with a plane parallel to
    d; a vertex all of whose edges are such is inside too. Neither can be a vertex of the projected hull.
    Boundary and non-manifold edges are always kept. The triangles must be consistently oriented.

    Returns (vertex_keep (V,), edge_keep (E,)) bool masks.
    """
    return _silhouette(np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(edges, dtype=np.int64),
                       np.ascontiguousarray(faces, dtype=np.int64), np.ascontiguousarray(adjacency, dtype=np.int64),
                       np.ascontiguousarray(view_O, dtype=np.float64))


@numba.njit(cache=True)
def _view_spread(view: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit mean of the directions ``view (N, 3)`` (normalised) and the sine of the largest deviation from it."""
    n = view.shape[0]
    d = np.empty((n, 3))
    mean = np.zeros(3)
    for i in range(n):
        norm = np.sqrt(view[i, 0] ** 2 + view[i, 1] ** 2 + view[i, 2] ** 2)
        for j in range(3):
            d[i, j] = view[i, j] / norm
            mean[j] += d[i, j]
    mean /= np.sqrt(mean[0] ** 2 + mean[1] ** 2 + mean[2] ** 2)
    cos_min = np.inf
    for i in range(n):
        cos_min = min(cos_min, d[i, 0] * mean[0] + d[i, 1] * mean[1] + d[i, 2] * mean[2])
    return mean, np.sqrt(max(0.0, 1.0 - cos_min**2))


@numba.njit(cache=True)
def _silhouette(vertices, edges, faces, adjacency, view) -> tuple[np.ndarray, np.ndarray]:
    """:func:`silhouette_candidates` for the views ``view (N, 3)``, by their mean (unit) and the sine ``spread`` of
    the largest deviation from it (:func:`_view_spread`): a triangle faces the view (+1), away (-1) or neither (0:
    within ``spread`` + 1e-9 of edge-on, or degenerate); an edge between two triangles facing the same way (not 0)
    is skipped."""
    mean, spread = _view_spread(view)
    sign = np.zeros(faces.shape[0], dtype=np.int64)
    for f in range(faces.shape[0]):
        a, b, c = vertices[faces[f, 0]], vertices[faces[f, 1]], vertices[faces[f, 2]]
        ux, uy, uz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        vx, vy, vz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        if norm > 0.0:
            cos = (nx * mean[0] + ny * mean[1] + nz * mean[2]) / norm
            sign[f] = 1 if cos > spread + 1e-9 else (-1 if cos < -spread - 1e-9 else 0)
    edge_keep = np.ones(edges.shape[0], dtype=np.bool_)
    vertex_keep = np.zeros(vertices.shape[0], dtype=np.bool_)
    for e in range(edges.shape[0]):
        f0, f1 = adjacency[e, 0], adjacency[e, 1]
        if f0 >= 0 and f1 >= 0 and sign[f0] == sign[f1] and sign[f0] != 0:
            edge_keep[e] = False
        else:
            vertex_keep[edges[e, 0]] = vertex_keep[edges[e, 1]] = True
    return vertex_keep, edge_keep


class Cut(NamedTuple):
    """The per-particle cut (:func:`cut`)."""

    points: np.ndarray  #: (N, K, 3) candidate points (object frame) [m], gathered to the front of each row
    mask: np.ndarray  #: (N, K) bool, which candidates exist (a row with none has an empty cut)
    redundant: np.ndarray  #: (N, K) bool, candidates that change no vertex of the hull of the projection (``view``)


def cut(
    vertices: np.ndarray,
    edges: np.ndarray,
    faces: np.ndarray,
    planes: np.ndarray,
    outline: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    *,
    view: np.ndarray | None = None,
    tie: float = 0.0,
    drop_redundant: bool = False,
    flat: np.ndarray | None = None,
) -> Cut:
    """Points whose convex hull is that of ``mesh ∩ {n_p·v + d_p >= 0 for all p}``, per particle.

    Parameters
    ----------
    vertices : (V, 3) array
        Object-frame mesh vertices [m].
    edges : (E, 2) int array
        Unique undirected mesh edges.
    faces : (F, 3) int array
        Mesh triangles.
    planes : (N, P, 4) array
        Per particle, P <= 21 half-spaces ``n·v + d >= 0`` in the object frame (``n`` unit, ``d`` in metres).
    outline : (vertex_keep (V,), edge_keep (E,), parallel (P,)), optional
        When only the hull of the cut's projection along some direction matters (push): the vertices and edges
        that can be on the outline (:func:`silhouette_candidates`) and which planes are parallel to the
        direction; other vertices, and crossings of other edges with those planes, are skipped.
    view : (3,) array, optional
        A projection direction (object frame) common to all particles. Candidates that cannot change the vertices
        of :func:`._hull.hull_2d` of the projection (tolerance ``tie``) are flagged **redundant**:

        * *twins*: a vertex whose projection coincides (to 1e-12 of the mesh size) with an earlier candidate's,
          and a crossing on a mesh edge parallel to the view (to 1e-12 rad) when an earlier candidate is on the
          same projected point (an end vertex, or the crossing with an earlier plane). A twin is in the hull
          only where that earlier point is, and is never the lowest column among the points coinciding with a
          hull vertex;
        * *inner line points*: the candidates on a plane parallel to the view (for every particle) project onto
          a line; those farther than 2·``tie`` (and rounding) from both extreme ones along it lie inside the
          segment between them, so are no hull vertex and not within ``tie`` of one (up to rounding-level
          bulges that the hull's ``tie`` simplification removes anyway); near the ends, a point at the same place
          along the line as an earlier one (to rounding) is that point's twin;
        * *inner core points*: candidates whose projection is inside the polygon of the core's projected hull
          (the core: the vertices inside the region for every particle) by more than 2·``tie`` — inside every
          particle's projected hull. For a vertex inside for some particles that is its depth; for a crossing,
          the bound that the depth's concavity gives from the depths of its edge's ends;
        * *inner edge points*: a crossing on an edge both of whose ends project where a vertex inside the region
          for every particle projects (a cut point of every particle), farther than 2·``tie`` (and rounding)
          from both ends of the projected edge: it lies inside a segment between two cut points (e.g. where a
          horizontal plane crosses the diagonals of an upright prism's side faces);
        * a crossing within the projection groups' tolerance of an end of its edge (the end lies on the plane,
          to rounding) is a twin if that end's group already has a point of the particle;
        * with ``flat``, a crossing on a flat edge off the other planes (it is so with or without a view).
    tie : float
        The hull's tolerance [m] (inner line, core and edge points are only looked for when it is > 0).
    drop_redundant : bool
        Leave the redundant candidates out (when only the projection's hull matters) instead of flagging them.
    flat : (E,) bool array, optional
        Edges between coplanar triangles (:func:`flat_edges`): their crossings are redundant unless they lie on
        another plane (to 1e-12 m): they are inside a segment between other cut points (the 3-D hull, and so the
        projection's, is the same without them).

    Returns
    -------
    Cut
        ``points``, ``mask`` and ``redundant`` (all False without ``view``).

    Candidate edges and triangles are first narrowed with the per-vertex range of the signed distances over the
    particles; the compiled kernel then evaluates only those, particle by particle.
    """
    vertices, edges, faces, planes = _checked_mesh(vertices, edges, faces, planes)
    vertex_keep, edge_keep, parallel = _checked_outline(outline, len(vertices), len(edges), planes.shape[1])
    tie = float(tie)
    if not np.isfinite(tie) or tie < 0.0:
        raise ValueError(f"tie must be a finite length >= 0, got {tie}")
    if flat is not None:
        flat = np.asarray(flat)
        if flat.dtype != np.bool_ or flat.shape != (len(edges),):
            raise ValueError(f"flat must be a bool array of shape ({len(edges)},), got {flat.dtype} {flat.shape}")
    # cut_checked checks the view
    return cut_checked(vertices, edges, faces, planes, (vertex_keep, edge_keep, parallel), view, tie, drop_redundant,
                       flat=flat)


def checked_mesh(vertices: np.ndarray, edges: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, ...]:
    """The mesh arrays of :func:`cut` checked once, in the form :func:`cut_checked` takes (read-only,
    contiguous float64 / int64), or a ValueError naming the bad input."""
    return _checked_mesh(vertices, edges, faces, np.zeros((0, 0, 4)))[:3]


def cut_checked(
    vertices: np.ndarray,
    edges: np.ndarray,
    faces: np.ndarray,
    planes: np.ndarray,
    outline: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    view: np.ndarray | None,
    tie: float,
    drop_redundant: bool,
    chunks: int | None = None,
    flat: np.ndarray | None = None,
) -> Cut:
    """:func:`cut` without its input checks, for the actions' per-particle calls: the mesh as returned by
    :func:`checked_mesh` (:attr:`~uamp_drake.actions._geometry.PartGeometry.cut_mesh`), finite ``planes (N, P,
    4)`` with unit normals (P <= 21), ``outline`` masks of the right shapes, ``view`` a nonzero (3,) direction
    (normalised here) or None, ``tie`` >= 0, ``flat`` an (E,) bool mask or None (no flat edge); ``chunks`` blocks
    of particles in parallel (default :func:`._parallel.row_chunks`)."""
    planes = _read_only(np.ascontiguousarray(planes, dtype=np.float64))
    if outline is None:
        vertex_keep, edge_keep, parallel = _checked_outline(None, len(vertices), len(edges), planes.shape[1])
    else:
        vertex_keep, edge_keep, parallel = (_read_only(np.ascontiguousarray(m)) for m in outline)
    has_view = view is not None
    view = _checked_view(view)
    flat = _read_only(np.zeros(len(edges), dtype=bool) if flat is None else np.ascontiguousarray(flat))
    if len(planes) == 0:
        return Cut(np.zeros((0, 1, 3)), np.zeros((0, 1), dtype=bool), np.zeros((0, 1), dtype=bool))
    chunks = row_chunks(len(planes)) if chunks is None else chunks
    dmin, dmax = _distance_ranges(vertices, planes, chunks)
    always, core, line = _core_and_lines(dmin, vertex_keep, planes, view, tie)
    if drop_redundant and tie > 0.0 and has_view:
        # Only the projection's hull matters: the polygon of the core's projection leaves out what is inside it
        # (_cut_kernel), which covers what the 3-D reduction would drop.
        deep = np.zeros(len(vertices), dtype=bool)
    else:
        core, deep = _reduce_core(vertices, core)
    return Cut(*_cut_kernel(
        vertices, edges, faces, planes, dmin, dmax, core, deep, always, vertex_keep, edge_keep, parallel, flat, view,
        line, tie, drop_redundant, chunks,
    ))  # fmt: skip


@numba.njit(cache=True)
def _core_and_lines(dmin, vertex_keep, planes, view, tie) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``always (V,)`` (:func:`_always_inside`), the core ``(C,)``: the kept vertices among them, and ``line
    (P,)``: the planes parallel to the view for every particle, whose candidates project onto a line
    (:func:`_line_planes`; none without a tie)."""
    always = _always_inside(dmin)
    core = np.flatnonzero(always & vertex_keep)
    line = _line_planes(planes, view) if tie > 0.0 else np.zeros(planes.shape[1], dtype=np.bool_)
    return always, core, line


@numba.njit(cache=True)
def _always_inside(dmin: np.ndarray) -> np.ndarray:
    """``(V,)`` whether each vertex is inside every plane for every particle (``dmin (P, V)`` >= 0)."""
    out = np.ones(dmin.shape[1], dtype=np.bool_)
    for p in range(dmin.shape[0]):
        for v in range(dmin.shape[1]):
            out[v] = out[v] and dmin[p, v] >= 0.0
    return out


@numba.njit(cache=True)
def _line_planes(planes: np.ndarray, view: np.ndarray) -> np.ndarray:
    """``(P,)`` whether each plane is parallel to the unit ``view`` (to ``_PARALLEL_SIN``) for every particle, so
    that its candidates project onto a line; all False without a view (zeros)."""
    out = np.zeros(planes.shape[1], dtype=np.bool_)
    if view[0] == 0.0 and view[1] == 0.0 and view[2] == 0.0:
        return out
    for p in range(planes.shape[1]):
        out[p] = True
        for i in range(planes.shape[0]):
            if not abs(planes[i, p, 0] * view[0] + planes[i, p, 1] * view[1] + planes[i, p, 2] * view[2]) <= (
                _PARALLEL_SIN
            ):
                out[p] = False
                break
    return out


@numba.njit(cache=True)
def _meeting_pairs(planes: np.ndarray) -> np.ndarray:
    """Per pair of planes (p < q, in order), whether they meet in a line for some particle: parallel planes (to
    ``_PARALLEL_SIN``, e.g. the two sides of a slab) have no corners to look for."""
    n_rows, n_planes = planes.shape[0], planes.shape[1]
    meeting = np.zeros(n_planes * (n_planes - 1) // 2, dtype=np.bool_)
    pair = 0
    for p in range(n_planes):
        for q in range(p + 1, n_planes):
            for i in range(n_rows):
                a, b = planes[i, p], planes[i, q]
                cx, cy, cz = a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]
                if cx * cx + cy * cy + cz * cz > _PARALLEL_SIN**2:
                    meeting[pair] = True
                    break
            pair += 1
    return meeting


def _checked_view(view: np.ndarray | None) -> np.ndarray:
    """``view`` as a unit (3,) float array; zeros (no direction) for None."""
    if view is None:
        return _read_only(np.zeros(3))
    view = np.asarray(view, dtype=np.float64)
    norm = math.sqrt(view.dot(view)) if view.shape == (3,) else 0.0  # what np.linalg.norm computes for a vector
    if view.shape != (3,) or not math.isfinite(norm) or norm == 0.0:
        raise ValueError(f"view must be a finite nonzero (3,) direction, got {view!r}")
    return _read_only(view / norm)


def _checked_mesh(vertices, edges, faces, planes) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The mesh and planes as contiguous float64 / int64 arrays, or a ValueError naming the bad input."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    planes = np.ascontiguousarray(planes, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices must have shape (V, 3), got {vertices.shape}")
    if planes.ndim != 3 or planes.shape[2] != 4:
        raise ValueError(f"planes must have shape (N, P, 4), got {planes.shape}")
    if planes.shape[1] > _MAX_PLANES:
        raise ValueError(f"at most {_MAX_PLANES} planes per particle, got {planes.shape[1]}")
    if not (np.isfinite(vertices).all() and np.isfinite(planes).all()):
        raise ValueError("vertices and planes must be finite")
    out = []
    for name, idx, width in (("edges", edges, 2), ("faces", faces, 3)):
        idx = np.asarray(idx)
        if idx.ndim != 2 or idx.shape[1] != width or (idx.size and idx.dtype.kind not in "iu"):
            raise ValueError(f"{name} must be an integer array of shape (M, {width}), got {idx.dtype} {idx.shape}")
        idx = np.ascontiguousarray(idx, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= len(vertices)):
            raise ValueError(f"{name} index a vertex outside 0..{len(vertices) - 1}")
        out.append(_read_only(idx))
    return _read_only(vertices), out[0], out[1], _read_only(planes)


def _checked_outline(outline, n_vertices: int, n_edges: int, n_planes: int) -> tuple[np.ndarray, ...]:
    """``(vertex_keep (V,), edge_keep (E,), parallel (P,))`` bool arrays; keep-everything when ``outline`` is None."""
    if outline is None:
        return (_read_only(np.ones(n_vertices, dtype=bool)), _read_only(np.ones(n_edges, dtype=bool)),
                _read_only(np.zeros(n_planes, dtype=bool)))
    if len(outline) != 3:
        raise ValueError("outline must be (vertex_keep, edge_keep, parallel)")
    out = []
    for name, mask, size in zip(("vertex_keep", "edge_keep", "parallel"), outline, (n_vertices, n_edges, n_planes),
                                strict=True):
        mask = np.ascontiguousarray(mask)
        if mask.dtype != np.bool_ or mask.shape != (size,):
            raise ValueError(f"outline {name} must be a bool array of shape ({size},), got {mask.dtype} {mask.shape}")
        out.append(_read_only(mask))
    return tuple(out)


def _read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a``: the kernels are compiled once for read-only inputs, whatever the caller's flags."""
    view = a.view()
    view.flags.writeable = False
    return view


@numba.njit(cache=True)
def _distance_ranges(vertices: np.ndarray, planes: np.ndarray, chunks: int) -> tuple[np.ndarray, np.ndarray]:
    """Per plane and vertex, the min and max over the particles of the signed distance, ``(P, V)`` each [m], exact
    wherever it matters (the particles in ``chunks`` blocks in parallel threads, :mod:`._parallel`).

    Only their sides of 0 and of -1e-12 m are used (the candidate selection compares with nothing else). A
    particle's distance at v differs from the first particle's by at most |Δn|·|v - c| + |Δ(n·c + d)| (c: the
    centre of the vertices' box; Δ: the largest difference to the first particle); where that bound, plus a
    rounding slack, settles both sides for every particle, min and max hold the first particle's distance, which
    is on the same sides. The distance is ``a*x + b*y + c*z + d`` in this order here and in :func:`_evaluate`
    (bitwise consistent).
    """
    n_part, n_planes, n_vert = planes.shape[0], planes.shape[1], vertices.shape[0]
    dmin = np.full((n_planes, n_vert), np.inf)
    dmax = np.full((n_planes, n_vert), -np.inf)
    if n_part == 0 or n_planes == 0 or n_vert == 0:
        return dmin, dmax
    x, y, z = vertices[:, 0].copy(), vertices[:, 1].copy(), vertices[:, 2].copy()
    cx, cy, cz = 0.5 * (x.min() + x.max()), 0.5 * (y.min() + y.max()), 0.5 * (z.min() + z.max())
    radius = np.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2)
    slack = 1e-9 * (1.0 + radius.max() + np.abs(planes[:, :, 3]).max())  # rounding of the distances, amply
    # Per plane, the vertices whose sides the bound leaves open ("open"), as coordinate rows.
    open_idx = np.empty((n_planes, n_vert), dtype=np.int64)
    xyz_open = np.empty((n_planes, 3, n_vert))
    n_open = np.zeros(n_planes, dtype=np.int64)
    for p in range(n_planes):
        a0, b0, c0, d0 = planes[0, p, 0], planes[0, p, 1], planes[0, p, 2], planes[0, p, 3]
        o0 = a0 * cx + b0 * cy + c0 * cz + d0
        dn = do = 0.0
        for i in range(n_part):
            a, b, c, d = planes[i, p, 0], planes[i, p, 1], planes[i, p, 2], planes[i, p, 3]
            dn = max(dn, np.sqrt((a - a0) ** 2 + (b - b0) ** 2 + (c - c0) ** 2))
            do = max(do, abs(a * cx + b * cy + c * cz + d - o0))
        for v in range(n_vert):
            dist = a0 * x[v] + b0 * y[v] + c0 * z[v] + d0
            bound = dn * radius[v] + do + slack
            if dist - bound > 0.0 or dist + bound < -_INSIDE_EPS:
                dmin[p, v] = dmax[p, v] = dist
            else:
                k = n_open[p]
                open_idx[p, k], xyz_open[p, 0, k], xyz_open[p, 1, k], xyz_open[p, 2, k] = v, x[v], y[v], z[v]
                n_open[p] += 1
    width = np.max(n_open)
    lo, hi = np.empty((chunks, n_planes, width)), np.empty((chunks, n_planes, width))
    if chunks == 1:
        _open_ranges(planes, xyz_open, n_open, lo[0], hi[0])
    else:
        _open_ranges_chunks(planes, xyz_open, n_open, lo, hi, chunks)
    for p in range(n_planes):
        for k in range(n_open[p]):
            v = open_idx[p, k]
            dmin[p, v], dmax[p, v] = lo[0, p, k], hi[0, p, k]
            for c in range(1, chunks):
                dmin[p, v], dmax[p, v] = min(dmin[p, v], lo[c, p, k]), max(dmax[p, v], hi[c, p, k])
    return dmin, dmax


@numba.njit(parallel=True, cache=True)
def _open_ranges_chunks(planes, xyz_open, n_open, lo, hi, chunks) -> None:
    """:func:`_open_ranges` of ``chunks`` (> 1) blocks of particles in parallel threads (:mod:`._parallel`), block c
    into ``lo[c], hi[c]``."""
    for c in numba.prange(chunks):
        first, last = block(planes.shape[0], chunks, c)
        _open_ranges(planes[first:last], xyz_open, n_open, lo[c], hi[c])


@numba.njit(cache=True)
def _open_ranges(planes: np.ndarray, xyz_open: np.ndarray, n_open: np.ndarray, lo: np.ndarray, hi: np.ndarray
                 ) -> None:
    """Per plane p, the min ``lo`` and max ``hi`` ``(P, W)`` over the particles of ``planes (N, P, 4)`` of the
    signed distance of the open vertices ``xyz_open[p, :, :n_open[p]]`` (:func:`_distance_ranges`; the loop
    works on local copies, which the compiler knows not to alias, so that it vectorises)."""
    for p in range(planes.shape[1]):
        m = n_open[p]
        xo, yo, zo = xyz_open[p, 0, :m].copy(), xyz_open[p, 1, :m].copy(), xyz_open[p, 2, :m].copy()
        lo_p, hi_p = np.full(m, np.inf), np.full(m, -np.inf)
        for i in range(planes.shape[0]):
            a, b, c, d = planes[i, p, 0], planes[i, p, 1], planes[i, p, 2], planes[i, p, 3]
            for k in range(m):
                dist = a * xo[k] + b * yo[k] + c * zo[k] + d
                lo_p[k] = min(lo_p[k], dist)
                hi_p[k] = max(hi_p[k], dist)
        lo[p, :m], hi[p, :m] = lo_p, hi_p


@numba.njit(cache=True)
def _cut_kernel(vertices, edges, faces, planes, dmin, dmax, core, deep, always, vertex_keep, edge_keep, parallel,
                flat, view, line, tie, drop_redundant, chunks):
    """Candidate selection and per-particle evaluation of :func:`cut` (in ``chunks`` blocks of particles); returns
    ``(points, mask, redundant)``."""
    group = _projection_groups(vertices, view)
    # With a tie, the polygon of the core's projection: candidates deeper inside it than 2·tie (and rounding) are
    # inside every particle's projected hull. Left out, vertices that deep take no part at all (with their edges
    # and triangles: every point on them is as deep).
    lines = np.empty((0, 3))
    if tie > 0.0 and (view[0] != 0.0 or view[1] != 0.0 or view[2] != 0.0) and core.shape[0] > 3:
        lines = _core_lines(vertices[core], view, tie)
    depth = _depths(vertices, view, lines)  # per vertex (-inf without a polygon)
    margin = _tie_margin(tie, vertices) if lines.shape[0] else np.inf
    skip = depth > margin if drop_redundant else np.zeros(vertices.shape[0], dtype=np.bool_)
    (xyz, some, edge_loc, n_edge, face_loc, n_face, edge_along, edge_span, edge_flat, group_local, depth_local,
     core_cross, core_along, core_span, core_flat) = _select(
        vertices, edges, faces, dmin, dmax, deep, always, vertex_keep, edge_keep, parallel, flat, drop_redundant,
        _common_planes(planes) & ~line, view, group, _meeting_pairs(planes), skip, depth,
    )
    # The core's redundant points are the same for every particle: twins, and those deep inside the polygon.
    core_group = group[core]
    core_twin = depth[core] > margin
    seen = np.zeros(vertices.shape[0], dtype=np.bool_)
    for k in range(core.shape[0]):
        core_twin[k] = core_twin[k] or seen[core_group[k]]
        seen[core_group[k]] = True
    if drop_redundant:
        keep = ~core_twin
        core, core_group, core_twin = core[keep], core_group[keep], core_twin[keep]
    core_xyz, core_twin, core_stamp = _core_crossings(planes[0], vertices[core], core_group, core_twin, xyz,
                                                      depth_local, group_local, core_cross, core_along, core_span,
                                                      core_flat, tie, drop_redundant, vertices.shape[0])
    return _evaluate_chunks(planes, core_xyz, core_stamp, core_twin, xyz, some, edge_loc, n_edge, face_loc,
                            n_face, edge_along, edge_span, edge_flat, depth_local, group_local, view, line, tie,
                            drop_redundant, vertices.shape[0], chunks)


@numba.njit(cache=True)
def _common_planes(planes: np.ndarray) -> np.ndarray:
    """``(P,)`` whether each plane of ``planes (N, P, 4)`` is the same, bit for bit, for every particle."""
    out = np.ones(planes.shape[1], dtype=np.bool_)
    for i in range(1, planes.shape[0]):
        for p in range(planes.shape[1]):
            for c in range(4):
                out[p] = out[p] and planes[i, p, c] == planes[0, p, c]
    return out


@numba.njit(cache=True)
def _core_crossings(plane_rows, core_xyz, core_group, core_twin, xyz, depth, group_local, core_cross, core_along,
                    core_span, core_flat, tie, drop_redundant, n_vert):
    """The core extended by the crossings of common planes that are inside the region for every particle
    (:func:`_select`'s ``core_cross``; ``plane_rows (P, 4)`` any particle's planes): points ``(C, 3)``, whether
    each is redundant ``(C,)`` (left out with ``drop_redundant``), and the projection groups they give a point
    (stamped for every particle before its own points, :func:`_evaluate`). The crossings are computed, and judged
    redundant, as :func:`_evaluate` does for one particle, with the core as its earlier points."""
    n_core, n_cross = core_xyz.shape[0], core_cross.shape[0]
    out = np.empty((n_core + n_cross, 3))
    twin = np.empty(n_core + n_cross, dtype=np.bool_)
    out[:n_core], twin[:n_core] = core_xyz, core_twin
    stamp = np.zeros(n_vert, dtype=np.int64)
    for g in core_group:
        stamp[g] = 1
    same2, span_margin = _twin_margins(xyz, tie)
    n = n_core
    for k in range(n_cross):
        p, a, b = core_cross[k, 0], core_cross[k, 1], core_cross[k, 2]
        pa, pb, pc, pd = plane_rows[p, 0], plane_rows[p, 1], plane_rows[p, 2], plane_rows[p, 3]
        da = pa * xyz[a, 0] + pb * xyz[a, 1] + pc * xyz[a, 2] + pd  # as in _evaluate, bit for bit
        db = pa * xyz[b, 0] + pb * xyz[b, 1] + pc * xyz[b, 2] + pd
        if not da * db < 0.0:
            continue
        t, x, y, z = _crossing(xyz, a, b, da, db)
        # A flat point is inside the others for every particle: strictly (both ends are).
        redundant = core_flat[k] or _crossing_redundant(xyz, a, b, t, core_span[k], core_along[k], depth,
                                                        group_local, stamp, 1, same2, span_margin)
        if redundant and drop_redundant:
            continue
        out[n, 0], out[n, 1], out[n, 2] = x, y, z
        twin[n] = redundant
        n += 1
    return out[:n].copy(), twin[:n].copy(), np.flatnonzero(stamp == 1)


@numba.njit(parallel=True, cache=True)
def _evaluate_chunks(planes, core_xyz, core_stamp, core_twin, xyz, some, edge_loc, n_edge, face_loc, n_face,
                     edge_along, edge_span, edge_flat, depth, group_local, view, line, tie, drop_redundant, n_vert,
                     chunks):
    """:func:`_evaluate` over ``chunks`` blocks of particles in parallel threads (:mod:`._parallel`; no thread is
    started for one block), gathered into ``(points, mask, redundant)``."""
    n_part = planes.shape[0]
    bufs, flags, counts = List(), List(), List()
    if chunks == 1:
        buf, flag, count = _evaluate(planes, core_xyz, core_stamp, core_twin, xyz, some, edge_loc, n_edge, face_loc,
                                     n_face, edge_along, edge_span, edge_flat, depth, group_local, view, line,
                                     tie, drop_redundant, n_vert)
        bufs.append(buf)
        flags.append(flag)
        counts.append(count)
    else:
        for _ in range(chunks):
            bufs.append(np.empty((0, 3)))
            flags.append(np.empty(0, dtype=np.bool_))
            counts.append(np.empty(0, dtype=np.int64))
        for c in numba.prange(chunks):
            lo, hi = block(n_part, chunks, c)
            k = np.int64(c)  # the prange index is unsigned, list indices are signed
            bufs[k], flags[k], counts[k] = _evaluate(planes[lo:hi], core_xyz, core_stamp, core_twin, xyz, some,
                                                     edge_loc, n_edge, face_loc, n_face, edge_along, edge_span,
                                                     edge_flat, depth, group_local, view, line, tie, drop_redundant,
                                                     n_vert)
    width = 1
    for c in range(chunks):
        for k in counts[c]:
            width = max(width, k)
    points = np.empty((n_part, width, 3))
    mask = np.empty((n_part, width), dtype=np.bool_)
    redundant = np.empty((n_part, width), dtype=np.bool_)
    if chunks == 1:
        _gather(bufs[0], flags[0], counts[0], points, mask, redundant)
    else:
        for c in numba.prange(chunks):
            lo, hi = block(n_part, chunks, c)
            k = np.int64(c)
            _gather(bufs[k], flags[k], counts[k], points[lo:hi], mask[lo:hi], redundant[lo:hi])
    return points, mask, redundant


@numba.njit(cache=True)
def _projected(points: np.ndarray, view: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates ``(x (M,), y (M,))`` of ``points (M, 3)`` in an orthonormal basis of the plane normal to the
    unit ``view`` (their projection along it, up to a rigid motion of the plane)."""
    k = 0 if abs(view[0]) <= abs(view[1]) and abs(view[0]) <= abs(view[2]) else (1 if abs(view[1]) <= abs(view[2])
                                                                              else 2)
    a = np.zeros(3)
    a[k] = 1.0
    e1 = a - (a @ view) * view
    e1 /= np.sqrt(e1 @ e1)
    e2 = np.array([view[1] * e1[2] - view[2] * e1[1], view[2] * e1[0] - view[0] * e1[2],
                   view[0] * e1[1] - view[1] * e1[0]])
    return points @ e1, points @ e2


@numba.njit(cache=True)
def _core_lines(core_xyz: np.ndarray, view: np.ndarray, tie: float) -> np.ndarray:
    """The edges of the convex polygon of the core's projected hull vertices (:func:`._hull.hull_2d`; the
    projection of :func:`_projected`) as lines ``(H, 3)``: ``(nx, ny, c)`` with a unit inward normal, so that
    :func:`_depths` is the distance inside the polygon. None (0 rows) for fewer than 3 vertices.

    The core is in every particle's cut, so its polygon is inside every particle's projected hull."""
    px, py = _projected(core_xyz, view)
    m = core_xyz.shape[0]
    xy = np.empty((1, m, 2))
    xy[0, :, 0], xy[0, :, 1] = px, py
    index, count = np.zeros((1, m), dtype=np.int64), np.zeros(1, dtype=np.int64)
    _hull_rows(xy, np.ones((1, m), dtype=np.bool_), tie, index, count)
    h = count[0]
    lines = np.empty((h if h >= 3 else 0, 3))
    for e in range(lines.shape[0]):
        a, b = index[0, e], index[0, (e + 1) % h]
        ux, uy = px[b] - px[a], py[b] - py[a]
        norm = np.sqrt(ux * ux + uy * uy)
        # CCW polygon: the interior is on the left of each edge.
        lines[e, 0], lines[e, 1] = -uy / norm, ux / norm
        lines[e, 2] = -(lines[e, 0] * px[a] + lines[e, 1] * py[a])
    return lines


@numba.njit(cache=True)
def _tie_margin(tie: float, points: np.ndarray) -> float:
    """2·``tie`` [m] and the rounding of the distance tests on ``points (M, 3)``: the margin by which a candidate
    must be inside a segment or polygon of cut points to be neither a hull vertex nor within ``tie`` of one."""
    big = 0.0
    for k in range(points.shape[0]):
        big = max(big, abs(points[k, 0]) + abs(points[k, 1]) + abs(points[k, 2]))
    return 2.0 * tie * (1.0 + 1e-6) + 64.0 * _EPS * big


@numba.njit(cache=True)
def _depths(points: np.ndarray, view: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """``(M,)`` the smallest signed distance [m] of the projections of ``points (M, 3)`` to the lines of
    :func:`_core_lines` (positive inside the polygon; -inf without one). It is concave, so along a segment, or
    over a triangle, it is at least the weighted mean of its values at the ends or corners."""
    px, py = _projected(points, view)
    out = np.full(points.shape[0], -np.inf if lines.shape[0] == 0 else np.inf)
    for e in range(lines.shape[0]):
        nx, ny, c = lines[e, 0], lines[e, 1], lines[e, 2]
        for k in range(points.shape[0]):
            out[k] = min(out[k], nx * px[k] + ny * py[k] + c)
    return out


@numba.njit(cache=True)
def _projection_groups(vertices: np.ndarray, view: np.ndarray) -> np.ndarray:
    """Per vertex, a group number (a vertex index) shared by the vertices whose projections along the unit
    ``view`` coincide (to ``_PARALLEL_SIN`` times the mesh size, chained); each vertex alone without a view."""
    n = vertices.shape[0]
    root = np.arange(n)
    if view[0] == 0.0 and view[1] == 0.0 and view[2] == 0.0:
        return root
    px, py = _projected(vertices, view)
    size = 0.0
    for c in range(3):
        size = max(size, np.max(vertices[:, c]) - np.min(vertices[:, c]))
    tol = _PARALLEL_SIN * size
    order = np.argsort(px)
    for s in range(n):
        i = order[s]
        t = s + 1
        while t < n and px[order[t]] - px[i] <= tol:
            j = order[t]
            if abs(py[j] - py[i]) <= tol:
                ri, rj = _find(root, i), _find(root, j)
                root[max(ri, rj)] = min(ri, rj)
            t += 1
    for v in range(n):
        root[v] = _find(root, v)
    return root


@numba.njit(cache=True, inline="always")
def _find(root: np.ndarray, v: int) -> int:
    """Union-find root of ``v`` (with path halving)."""
    while root[v] != v:
        root[v] = root[root[v]]
        v = root[v]
    return v


@numba.njit(cache=True)
def _select(vertices, edges, faces, dmin, dmax, deep, always, vertex_keep, edge_keep, parallel, flat, drop_flat,
            common, view, group, meeting, skip, depth):
    """The candidates that can contribute for some particle, over a compact table of the vertices they use.

    Returns ``xyz (L, 3)`` (the used vertices), the vertices inside for some but not every particle ``(S,)``, per
    plane the straddling edges ``(P, E', 2)`` and per pair of planes the straddling triangles ``(P(P-1)/2, F', 3)``
    (local indices into ``xyz``, with their counts; none for a pair of planes that never meets, ``meeting``); per
    straddling edge, whether it is parallel to ``view`` (its crossings can be twins) and the length of its
    projection if both its ends' projection groups hold a vertex inside for every particle (else 0) ``(P, E')``
    each; per used vertex, its projection group (:func:`_projection_groups`) and its ``depth (V,)`` ``(L,)``
    each, and whether it is ``flat`` ``(P, E')``. Vertices flagged in ``skip (V,)``, and edges and triangles all
    of whose vertices are, are left out, and so, with ``drop_flat``, is a ``flat`` edge for a plane when both its
    ends are strictly inside (by 1e-12 m) the other planes for every particle (its crossings are all redundant).
    An edge crossing a ``common`` plane (the same for every particle) with both ends strictly inside the others for
    every particle crosses it at the same point for every particle, inside the region: it is returned apart, as
    ``core_cross (C, 3)`` rows (plane, local a, local b), with its ``core_along``, ``core_span`` and ``core_flat``
    ``(C,)``.
    """
    n_planes, n_vert = dmin.shape[0], vertices.shape[0]
    local = np.full(n_vert, -1, dtype=np.int64)  # mesh vertex -> row of xyz
    used = np.empty(n_vert, dtype=np.int64)  # and back
    n_local = 0

    # Vertices inside for some particle (not all), outside the core's hull.
    some = np.empty(n_vert, dtype=np.int64)
    n_some = 0
    for v in range(n_vert):
        ok = not (always[v] or deep[v] or skip[v]) and vertex_keep[v]
        for p in range(n_planes):
            ok = ok and dmax[p, v] >= 0.0
        if ok:
            n_local = _use(v, local, used, n_local)
            some[n_some] = local[v]
            n_some += 1

    # Per vertex, 3 bits per plane: below it for some particle, above it for some particle, within 1e-12 m of its
    # inside for some particle. OR-ed over an edge or triangle they tell the same for the segment or triangle.
    code = np.zeros(n_vert, dtype=np.int64)
    for p in range(n_planes):
        neg, pos, near = 1 << (3 * p), 2 << (3 * p), 4 << (3 * p)
        for v in range(n_vert):
            code[v] |= (neg if dmin[p, v] < 0.0 else 0) | (pos if dmax[p, v] > 0.0 else 0) | (
                near if dmax[p, v] >= -_INSIDE_EPS else 0
            )
    cross = np.empty(n_planes, dtype=np.int64)  # edge crosses p, and can be inside the others
    for p in range(n_planes):
        cross[p] = 3 << (3 * p)
        for q in range(n_planes):
            if q != p:
                cross[p] |= 4 << (3 * q)

    # Projection groups holding a vertex inside the region for every particle: a point there is always in the cut.
    held = np.zeros(n_vert, dtype=np.bool_)
    for v in range(n_vert):
        held[group[v]] = held[group[v]] or always[v]

    # Edges crossing plane p for some particle whose points can satisfy the other planes: bit p of edge_sel,
    # counted, then filled in the same order.
    n_edge = np.zeros(n_planes, dtype=np.int64)
    edge_sel = np.zeros(edges.shape[0], dtype=np.int64)
    core_sel = np.zeros(edges.shape[0], dtype=np.int64)
    n_core_cross = 0
    for e in range(edges.shape[0]):
        a, b = edges[e, 0], edges[e, 1]
        if (deep[a] and deep[b]) or (skip[a] and skip[b]):
            continue
        c = code[a] | code[b]
        for p in range(n_planes):
            if (c & cross[p]) != cross[p] or (parallel[p] and not edge_keep[e]):
                continue
            inside = (common[p] or (drop_flat and flat[e])) and _inside_others_always(dmin, a, b, p)
            if drop_flat and flat[e] and inside:
                continue
            if common[p] and inside:
                core_sel[e] |= 1 << p
                n_core_cross += 1
            else:
                edge_sel[e] |= 1 << p
                n_edge[p] += 1
    width = np.max(n_edge) if n_planes else 0
    edge_loc = np.empty((n_planes, width, 2), dtype=np.int64)
    edge_along = np.zeros((n_planes, width), dtype=np.bool_)
    edge_span = np.zeros((n_planes, width))
    edge_flat = np.zeros((n_planes, width), dtype=np.bool_)
    core_cross = np.empty((n_core_cross, 3), dtype=np.int64)
    core_along = np.zeros(n_core_cross, dtype=np.bool_)
    core_span = np.zeros(n_core_cross)
    core_flat = np.zeros(n_core_cross, dtype=np.bool_)
    n_edge[:] = 0
    n_core_cross = 0
    has_view = view[0] != 0.0 or view[1] != 0.0 or view[2] != 0.0
    for e in range(edges.shape[0]):
        if edge_sel[e] == 0 and core_sel[e] == 0:
            continue
        a, b = edges[e, 0], edges[e, 1]
        along = has_view and _along(vertices[a], vertices[b], view)
        span = _projected_length(vertices[a], vertices[b], view) if has_view and held[group[a]] and held[
            group[b]] else 0.0
        for p in range(n_planes):
            if (edge_sel[e] | core_sel[e]) & (1 << p):
                n_local = _use(a, local, used, n_local)
                n_local = _use(b, local, used, n_local)
            if edge_sel[e] & (1 << p):
                edge_loc[p, n_edge[p], 0], edge_loc[p, n_edge[p], 1] = local[a], local[b]
                edge_along[p, n_edge[p]] = along
                edge_span[p, n_edge[p]] = span
                edge_flat[p, n_edge[p]] = flat[e]
                n_edge[p] += 1
            elif core_sel[e] & (1 << p):
                core_cross[n_core_cross, 0], core_cross[n_core_cross, 1] = p, local[a]
                core_cross[n_core_cross, 2] = local[b]
                core_along[n_core_cross], core_span[n_core_cross] = along, span
                core_flat[n_core_cross] = flat[e]
                n_core_cross += 1

    # Triangles straddling both planes of a pair for some particle: counted (with the triangles that straddle
    # some pair), then filled in the same order.
    n_pairs = n_planes * (n_planes - 1) // 2
    n_face = np.zeros(n_pairs, dtype=np.int64)
    straddling = np.empty(faces.shape[0], dtype=np.int64)
    n_straddling = 0
    for f in range(faces.shape[0]):
        u, v, w = faces[f, 0], faces[f, 1], faces[f, 2]
        if (deep[u] and deep[v] and deep[w]) or (skip[u] and skip[v] and skip[w]):
            continue
        c = code[u] | code[v] | code[w]
        pair, any_pair = 0, False
        for p in range(n_planes):
            for q in range(p + 1, n_planes):
                if meeting[pair] and (c & _straddles(p, q)) == _straddles(p, q):
                    n_face[pair] += 1
                    any_pair = True
                pair += 1
        if any_pair:
            straddling[n_straddling] = f
            n_straddling += 1
    face_loc = np.empty((n_pairs, np.max(n_face) if n_pairs else 0, 3), dtype=np.int64)
    n_face[:] = 0
    for f in straddling[:n_straddling]:
        c = code[faces[f, 0]] | code[faces[f, 1]] | code[faces[f, 2]]
        pair = 0
        for p in range(n_planes):
            for q in range(p + 1, n_planes):
                if meeting[pair] and (c & _straddles(p, q)) == _straddles(p, q):
                    for k in range(3):
                        n_local = _use(faces[f, k], local, used, n_local)
                        face_loc[pair, n_face[pair], k] = local[faces[f, k]]
                    n_face[pair] += 1
                pair += 1
    return (vertices[used[:n_local]], some[:n_some], edge_loc, n_edge, face_loc, n_face, edge_along, edge_span,
            edge_flat, group[used[:n_local]], depth[used[:n_local]], core_cross, core_along, core_span, core_flat)


@numba.njit(cache=True, inline="always")
def _projected_length(a: np.ndarray, b: np.ndarray, view: np.ndarray) -> float:
    """Length [m] of the projection of the segment ``a → b`` along the unit ``view``."""
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    along = dx * view[0] + dy * view[1] + dz * view[2]
    return np.sqrt(max(0.0, dx * dx + dy * dy + dz * dz - along * along))


@numba.njit(cache=True, inline="always")
def _along(a: np.ndarray, b: np.ndarray, view: np.ndarray) -> bool:
    """Whether the segment ``a → b`` is parallel to the unit ``view`` (to ``_PARALLEL_SIN``)."""
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    cx, cy, cz = dy * view[2] - dz * view[1], dz * view[0] - dx * view[2], dx * view[1] - dy * view[0]
    return cx * cx + cy * cy + cz * cz <= _PARALLEL_SIN**2 * (dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True)
def _evaluate(planes, core_xyz, core_stamp, core_twin, xyz, some, edge_loc, n_edge, face_loc, n_face, edge_along,
              edge_span, edge_flat, depth, group_local, view, line, tie, drop_redundant, n_vert):
    """Per particle, in order: the core (the same points for every particle, with the projection groups
    ``core_stamp`` they give a point), the vertices inside, the edge crossings plane by plane, the corners pair of
    planes by pair. Returns the points of all particles back to back ``(M, 3)``, whether each is redundant
    (:func:`cut`; left out if ``drop_redundant``) ``(M,)`` and the count per particle.

    Twins: a vertex whose projection group already has a point of the particle (the core's twins are given), a
    crossing on an edge parallel to the view whose end vertices' groups already have one, or on an end vertex (to
    the group tolerance) whose group has one. Inner line points: on a ``line`` plane, farther than 2·``tie`` (and
    rounding) from both extremes of the plane's points along it. Inner edge points: farther than that from both
    ends of an edge with a projected length ``edge_span`` (0 unless both ends' groups always have a cut point).
    Inner core points: a ``depth`` (per used vertex, :func:`_depths`), or its bound on a crossing, beyond that.
    Flat points: a crossing on an ``edge_flat`` edge strictly inside the other planes."""
    n_part, n_planes, n_local, n_core = planes.shape[0], planes.shape[1], xyz.shape[0], core_xyz.shape[0]
    row = np.empty((n_core + some.shape[0] + np.sum(n_edge) + np.sum(n_face), 3))  # one particle's points
    row_flag = np.zeros(row.shape[0], dtype=np.bool_)
    row_on = np.zeros(row.shape[0], dtype=np.int64)  # bit p: the point is a crossing or corner of plane p
    has_line = np.any(line)
    row[:n_core] = core_xyz
    row_flag[:n_core] = core_twin
    buf = np.empty((n_part * (n_core + 16), 3))
    flags = np.empty(buf.shape[0], dtype=np.bool_)
    counts = np.zeros(n_part, dtype=np.int64)
    dist = np.empty((n_planes, n_local))
    x_l, y_l, z_l = xyz[:, 0].copy(), xyz[:, 1].copy(), xyz[:, 2].copy()
    stamp = np.zeros(n_vert, dtype=np.int64)  # per projection group, the last particle (+1) with a point on it
    same2, span_margin = _twin_margins(xyz, tie)
    total = 0
    for i in range(n_part):
        for g in core_stamp:
            stamp[g] = i + 1
        for p in range(n_planes):
            a, b, c, d = planes[i, p, 0], planes[i, p, 1], planes[i, p, 2], planes[i, p, 3]
            dist_p = dist[p]
            for j in range(n_local):
                dist_p[j] = a * x_l[j] + b * y_l[j] + c * z_l[j] + d
        n = n_core
        for j in some:
            ok = True
            for p in range(n_planes):
                ok = ok and dist[p, j] >= 0.0
            if ok:
                g = group_local[j]
                twin = stamp[g] == i + 1 or depth[j] > span_margin
                stamp[g] = i + 1
                if twin and drop_redundant:
                    continue
                row[n, 0], row[n, 1], row[n, 2] = xyz[j, 0], xyz[j, 1], xyz[j, 2]
                row_flag[n] = twin
                row_on[n] = 0
                n += 1
        first_on_plane = n  # crossings and corners from here on
        for p in range(n_planes):
            for k in range(n_edge[p]):
                a, b = edge_loc[p, k, 0], edge_loc[p, k, 1]
                da, db = dist[p, a], dist[p, b]
                if not da * db < 0.0:
                    continue
                t, x, y, z = _crossing(xyz, a, b, da, db)
                if _inside_others(planes, i, x, y, z, p, p):
                    if edge_flat[p, k] and _strictly_inside_others(planes, i, x, y, z, p):
                        # Inside the segment the plane cuts from the edge's planar facet, between points that are
                        # no flat points. No other point is declared redundant because of it (no group stamp, not
                        # on the plane's line), so the redundancies never refer to one another in a cycle.
                        if not drop_redundant:
                            row[n, 0], row[n, 1], row[n, 2] = x, y, z
                            row_flag[n] = True
                            row_on[n] = 0
                            n += 1
                        continue
                    twin = _crossing_redundant(xyz, a, b, t, edge_span[p, k], edge_along[p, k], depth, group_local,
                                               stamp, i + 1, same2, span_margin)
                    if twin and drop_redundant:
                        continue
                    row[n, 0], row[n, 1], row[n, 2] = x, y, z
                    row_flag[n] = twin
                    row_on[n] = 1 << p
                    n += 1
        pair = 0
        for p in range(n_planes):
            for q in range(p + 1, n_planes):
                for k in range(n_face[pair]):
                    ok, x, y, z = _corner(xyz, face_loc[pair, k, 0], face_loc[pair, k, 1], face_loc[pair, k, 2],
                                          dist, p, q)
                    if ok and _inside_others(planes, i, x, y, z, p, q):
                        row[n, 0], row[n, 1], row[n, 2] = x, y, z
                        row_flag[n] = False
                        row_on[n] = (1 << p) | (1 << q)
                        n += 1
                pair += 1
        if has_line:
            n = _inner_line_points(row, row_flag, row_on, n, first_on_plane, planes[i], view, line, tie,
                                   drop_redundant)
        if total + n > buf.shape[0]:  # grow to the total extrapolated from the particles so far, and some
            grown = np.empty((int(1.25 * (total + n) * n_part / (i + 1)) + n, 3))
            grown[:total] = buf[:total]
            buf = grown
            grown_flags = np.empty(grown.shape[0], dtype=np.bool_)
            grown_flags[:total] = flags[:total]
            flags = grown_flags
        buf[total : total + n] = row[:n]
        flags[total : total + n] = row_flag[:n]
        total += n
        counts[i] = n
    return buf, flags, counts


@numba.njit(cache=True)
def _inner_line_points(row, redundant, on, n, start, planes, view, line, tie, drop) -> int:
    """Flag (or, with ``drop``, remove, order kept) the inner line points among ``row[start:n]`` (bits ``on``) of
    one particle (:func:`_evaluate`), and the twins among the points near the ends of a line (at the same place
    along it as an earlier one, to rounding); returns the new count."""
    seen = np.empty(_LINE_ENDS_MAX)  # distinct places along the line near its ends
    for p in range(planes.shape[0]):
        if not line[p]:
            continue
        # The direction of the plane's line in the projection: view × n (unit: n ⟂ view).
        dx = view[1] * planes[p, 2] - view[2] * planes[p, 1]
        dy = view[2] * planes[p, 0] - view[0] * planes[p, 2]
        dz = view[0] * planes[p, 1] - view[1] * planes[p, 0]
        lo, hi, big = np.inf, -np.inf, 0.0
        for k in range(start, n):
            if on[k] & (1 << p):
                s = dx * row[k, 0] + dy * row[k, 1] + dz * row[k, 2]
                lo, hi = min(lo, s), max(hi, s)
                big = max(big, abs(row[k, 0]) + abs(row[k, 1]) + abs(row[k, 2]))
        rounding = 64.0 * _EPS * big  # of s and of the projections
        margin = 2.0 * tie * (1.0 + 1e-6) + rounding
        n_seen = 0
        for k in range(start, n):
            if on[k] & (1 << p):
                s = dx * row[k, 0] + dy * row[k, 1] + dz * row[k, 2]
                if lo + margin < s < hi - margin:
                    redundant[k] = True
                    continue
                # Near an end: a point at the same place along the line as an earlier one is its twin.
                twin = False
                for j in range(n_seen):
                    if abs(s - seen[j]) <= rounding:
                        twin = True
                        break
                if twin:
                    redundant[k] = True
                elif n_seen < seen.shape[0]:
                    seen[n_seen] = s
                    n_seen += 1
    if not drop:
        return n
    kept = start
    for k in range(start, n):
        if not redundant[k]:
            row[kept, 0], row[kept, 1], row[kept, 2] = row[k, 0], row[k, 1], row[k, 2]
            redundant[kept] = False
            on[kept] = on[k]
            kept += 1
    return kept


@numba.njit(cache=True)
def _gather(buf: np.ndarray, flags: np.ndarray, counts: np.ndarray, points: np.ndarray, mask: np.ndarray,
            redundant: np.ndarray) -> None:
    """Fill rows ``points (N, K, 3)``, ``mask`` and ``redundant`` ``(N, K)`` (zeros / False past each row's count)
    from back-to-back points ``buf``, their ``flags`` and ``counts (N,)``."""
    row = 0
    for i in range(counts.shape[0]):
        c = counts[i]
        for k in range(c):
            points[i, k, 0], points[i, k, 1], points[i, k, 2] = buf[row + k, 0], buf[row + k, 1], buf[row + k, 2]
            mask[i, k] = True
            redundant[i, k] = flags[row + k]
        points[i, c:] = 0.0
        mask[i, c:] = False
        redundant[i, c:] = False
        row += c


@numba.njit(cache=True, inline="always")
def _inside_others_always(dmin: np.ndarray, a: int, b: int, p: int) -> bool:
    """Whether vertices ``a`` and ``b`` are strictly inside (by more than 1e-12 m) every plane but ``p`` for every
    particle (``dmin (P, V)``, :func:`_distance_ranges`)."""
    for q in range(dmin.shape[0]):
        if q != p and not (dmin[q, a] > _INSIDE_EPS and dmin[q, b] > _INSIDE_EPS):
            return False
    return True


@numba.njit(cache=True, inline="always")
def _straddles(p: int, q: int) -> int:
    """The code bits (:func:`_select`) of a triangle with vertices on both sides of planes p and q."""
    return (3 << (3 * p)) | (3 << (3 * q))


@numba.njit(cache=True, inline="always")
def _use(v: int, local: np.ndarray, used: np.ndarray, n_local: int) -> int:
    """Give vertex ``v`` a column of the distance table if it has none; returns the new column count."""
    if local[v] >= 0:
        return n_local
    local[v] = n_local
    used[n_local] = v
    return n_local + 1


@numba.njit(cache=True, inline="always")
def _inside_others(planes: np.ndarray, i: int, x: float, y: float, z: float, p: int, q: int) -> bool:
    """Whether (x, y, z) satisfies (to 1e-12 m) every half-space of particle ``i`` except planes ``p`` and ``q``."""
    for r in range(planes.shape[1]):
        if r != p and r != q and x * planes[i, r, 0] + y * planes[i, r, 1] + z * planes[i, r, 2] + planes[
            i, r, 3
        ] < -_INSIDE_EPS:
            return False
    return True


@numba.njit(cache=True, inline="always")
def _strictly_inside_others(planes: np.ndarray, i: int, x: float, y: float, z: float, p: int) -> bool:
    """Whether (x, y, z) is inside every half-space of particle ``i`` but plane ``p`` by more than 1e-12 m."""
    for r in range(planes.shape[1]):
        if r != p and x * planes[i, r, 0] + y * planes[i, r, 1] + z * planes[i, r, 2] + planes[i, r, 3] <= _INSIDE_EPS:
            return False
    return True


@numba.njit(cache=True, inline="always")
def _crossing(xyz: np.ndarray, a: int, b: int, da: float, db: float) -> tuple[float, float, float, float]:
    """Where the segment between rows ``a`` and ``b`` of ``xyz`` crosses a plane at signed distances ``da, db``
    (opposite signs) from its ends: (t, x, y, z), t from a."""
    t = da / (da - db)
    return (t, xyz[a, 0] + t * (xyz[b, 0] - xyz[a, 0]), xyz[a, 1] + t * (xyz[b, 1] - xyz[a, 1]),
            xyz[a, 2] + t * (xyz[b, 2] - xyz[a, 2]))


@numba.njit(cache=True)
def _twin_margins(xyz: np.ndarray, tie: float) -> tuple[float, float]:
    """``(same2, span_margin)`` of the candidates over the used vertices ``xyz``: the squared distance within
    which points share a projection group, and the projected distance beyond which a crossing is inside a segment
    or polygon of cut points (:func:`_tie_margin`; none without a tie)."""
    size = 0.0
    for c in range(3 if xyz.shape[0] else 0):
        size = max(size, np.max(xyz[:, c]) - np.min(xyz[:, c]))
    return (_PARALLEL_SIN * size) ** 2, _tie_margin(tie, xyz) if tie > 0.0 else np.inf


@numba.njit(cache=True, inline="always")
def _crossing_redundant(xyz, a, b, t, span, along, depth, group_local, stamp, mark, same2, span_margin) -> bool:
    """Whether the crossing at ``t`` on the edge between rows ``a, b`` of ``xyz`` is redundant (:func:`_evaluate`),
    marking in ``stamp`` (with ``mark``) the projection groups it gives a point: strictly inside its projected edge
    (``span`` > 0: both ends' groups always have a cut point) or inside the core's polygon (the ``depth`` is
    concave); a twin on an edge parallel to the view (``along``) whose ends' groups have a point, or within the
    group tolerance of an end (the end lies on the plane) whose group has one."""
    twin = min(t, 1.0 - t) * span > span_margin or (1.0 - t) * depth[a] + t * depth[b] > span_margin
    if along:
        ga, gb = group_local[a], group_local[b]
        twin = twin or stamp[ga] == mark or stamp[gb] == mark
        stamp[ga], stamp[gb] = mark, mark
        return twin
    g = -1
    ex, ey, ez = xyz[b, 0] - xyz[a, 0], xyz[b, 1] - xyz[a, 1], xyz[b, 2] - xyz[a, 2]
    length2 = ex * ex + ey * ey + ez * ez
    if t * t * length2 <= same2:
        g = group_local[a]
    elif (1.0 - t) * (1.0 - t) * length2 <= same2:
        g = group_local[b]
    if g >= 0:
        twin = twin or stamp[g] == mark
        stamp[g] = mark
    return twin


@numba.njit(cache=True, inline="always")
def _corner(xyz, u, v, w, dist, p, q) -> tuple[bool, float, float, float]:
    """Where the triangle ``u, v, w`` (rows of ``xyz``) meets the line {plane p = 0} ∩ {plane q = 0}:
    (found, x, y, z).

    The distances to the two planes map the triangle affinely onto the triangle of the points (d_p, d_q) of its
    vertices; the line meets the triangle where that image contains the origin, with the barycentric weights of
    the origin (2-D cross products of the images). Only a strictly interior point counts: on the triangle's
    boundary the point is an edge crossing or a vertex, found as such.
    """
    pu, pv, pw = dist[p, u], dist[p, v], dist[p, w]
    qu, qv, qw = dist[q, u], dist[q, v], dist[q, w]
    wu = pv * qw - pw * qv
    wv = pw * qu - pu * qw
    ww = pu * qv - pv * qu
    if not ((wu > 0.0 and wv > 0.0 and ww > 0.0) or (wu < 0.0 and wv < 0.0 and ww < 0.0)):
        return False, 0.0, 0.0, 0.0
    total = wu + wv + ww
    return (
        True,
        (wu * xyz[u, 0] + wv * xyz[v, 0] + ww * xyz[w, 0]) / total,
        (wu * xyz[u, 1] + wv * xyz[v, 1] + ww * xyz[w, 1]) / total,
        (wu * xyz[u, 2] + wv * xyz[v, 2] + ww * xyz[w, 2]) / total,
    )


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges ``(E, 2)`` of a triangle list."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0)
