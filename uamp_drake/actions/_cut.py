"""Per-particle cut of a mesh by the gripper's half-spaces, vectorised (ALGORITHMS.md §4.2, §5.2).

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
particles) are examined, only the (particle, edge) pairs that really cross are evaluated (sparse), and vertices
inside the region for *every* particle are replaced by their convex-hull vertices (exact: it does not change the
hull of the union). Mesh vertices strictly inside the hull of that common core are inside the cut's hull for
every particle; they, and the edges and triangles made only of them, are skipped (only the hull of the cut
matters downstream, see the grasp and push models). The output is gathered per particle (ragged rows padded to
the longest).
"""

from __future__ import annotations

import numpy as np

_INSIDE_EPS = 1e-12  # metres; crossing points are on a plane up to rounding


def _core_hull(vertices: np.ndarray, core: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reduce the vertices inside the region for every particle to their convex-hull vertices.

    Returns the kept core indices and a (V,) mask of the mesh vertices strictly inside that hull (by more than
    1e-9 of the part size): such a vertex — and a crossing on an edge, or a corner on a triangle, all of whose
    vertices are — is inside the cut's hull for every particle, so it can never matter and is not evaluated.
    """
    deep = np.zeros(len(vertices), dtype=bool)
    if len(core) < 5:
        return core, deep
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(vertices[core])
    except (QhullError, ValueError):
        return core, deep
    margin = 1e-9 * float(np.ptp(vertices, axis=0).max())
    eq = hull.equations
    # Only vertices strictly inside the core's bounding box can be strictly inside its hull.
    box = vertices[core]
    near = np.flatnonzero(np.all((vertices > box.min(axis=0)) & (vertices < box.max(axis=0)), axis=1))
    deep[near] = np.all(vertices[near] @ eq[:, :3].T + eq[:, 3] < -margin, axis=1)
    return core[np.sort(hull.vertices)], deep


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
    d = view_O / np.linalg.norm(view_O, axis=1, keepdims=True)
    mean = d.mean(axis=0)
    mean /= np.linalg.norm(mean)
    spread = float(np.sqrt(max(0.0, 1.0 - np.min(d @ mean) ** 2)))  # sin of the largest deviation
    n = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    norm = np.linalg.norm(n, axis=1)
    s = (n @ mean) / np.where(norm > 0.0, norm, 1.0)
    sign = np.where(s > spread + 1e-9, 1, np.where(s < -spread - 1e-9, -1, 0))
    sign[norm <= 0.0] = 0
    f0, f1 = adjacency[:, 0], adjacency[:, 1]
    same = (f0 >= 0) & (f1 >= 0) & (sign[np.maximum(f0, 0)] == sign[np.maximum(f1, 0)]) & (
        sign[np.maximum(f0, 0)] != 0
    )
    edge_keep = ~same
    vertex_keep = np.zeros(len(vertices), dtype=bool)
    vertex_keep[edges[edge_keep].ravel()] = True
    return vertex_keep, edge_keep


def cut_points(
    vertices: np.ndarray,
    edges: np.ndarray,
    faces: np.ndarray,
    planes: np.ndarray,
    outline: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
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
        Per particle, P half-spaces ``n·v + d >= 0`` in the object frame (``n`` unit).
    outline : (vertex_keep (V,), edge_keep (E,), parallel (P,)), optional
        When only the hull of the cut's projection along some direction matters (push): the vertices and edges
        that can be on the outline (:func:`silhouette_candidates`) and which planes are parallel to the
        direction; other vertices, and crossings of other edges with those planes, are skipped.

    Returns
    -------
    points : (N, K, 3) array
        Candidate points (object frame), gathered to the front of each row.
    mask : (N, K) bool
        Which candidates exist for each particle. A particle with no point has an empty cut.

    Work is sparse: only (particle, edge) pairs that actually cross a plane are evaluated, and candidate edges
    are first narrowed with the per-vertex range of the signed distances over the particles.
    """
    n_part, n_planes = planes.shape[:2]
    dist = planes[..., :3] @ vertices.T + planes[..., 3:4]  # (N, P, V)
    dmin, dmax = dist.min(axis=0), dist.max(axis=0)  # (P, V)
    inside = np.all(dist >= 0.0, axis=1)  # (N, V)
    always = np.all(dmin >= 0.0, axis=0)
    vertex_keep = np.ones(len(vertices), dtype=bool) if outline is None else outline[0]
    core = np.flatnonzero(always & vertex_keep)
    core, deep = _core_hull(vertices, core)
    rows_list = [np.repeat(np.arange(n_part), len(core))]
    pts_list = [np.tile(vertices[core], (n_part, 1))]
    sometimes = np.flatnonzero(np.all(dmax >= 0.0, axis=0) & ~always & ~deep & vertex_keep)
    r, c = np.nonzero(inside[:, sometimes])
    rows_list.append(r)
    pts_list.append(vertices[sometimes[c]])

    # Edge crossings: plane p changes sign along the edge, the point satisfies the other planes.
    ea, eb = edges[:, 0], edges[:, 1]
    shallow_edge = ~(deep[ea] & deep[eb])
    for p in range(n_planes):
        cand = (np.minimum(dmin[p, ea], dmin[p, eb]) < 0.0) & (np.maximum(dmax[p, ea], dmax[p, eb]) > 0.0)
        cand &= shallow_edge
        if outline is not None and outline[2][p]:
            cand &= outline[1]
        for q in range(n_planes):
            if q != p:
                cand &= np.maximum(dmax[q, ea], dmax[q, eb]) >= -_INSIDE_EPS
        cand = np.flatnonzero(cand)
        if not len(cand):
            continue
        da, db = dist[:, p, ea[cand]], dist[:, p, eb[cand]]
        r, c = np.nonzero(da * db < 0.0)
        if not len(r):
            continue
        da, db = da[r, c], db[r, c]
        t = (da / (da - db))[:, None]
        va, vb = vertices[ea[cand[c]]], vertices[eb[cand[c]]]
        pts = va + t * (vb - va)
        ok = _inside_others(pts, planes[r], p)
        rows_list.append(r[ok])
        pts_list.append(pts[ok])

    # Corners: triangle ∩ (plane p = 0) ∩ (plane q = 0). Per plane, which triangles straddle it for some particle.
    straddles = (dmin[:, faces].min(axis=2) < 0.0) & (dmax[:, faces].max(axis=2) > 0.0)  # (P, F)
    shallow_face = ~deep[faces].all(axis=1)
    for p in range(n_planes):
        for q in range(p + 1, n_planes):
            cand = np.flatnonzero(straddles[p] & straddles[q] & shallow_face)
            r, pts = _corner_points(vertices, faces, dist, planes, (p, q), cand)
            rows_list.append(r)
            pts_list.append(pts)
    rows = np.concatenate(rows_list)
    pts = np.concatenate(pts_list)
    order = np.argsort(rows, kind="stable")
    rows, pts = rows[order], pts[order]
    counts = np.bincount(rows, minlength=n_part)
    k = max(int(counts.max(initial=0)), 1)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(len(rows)) - starts[rows]
    out = np.zeros((n_part, k, 3))
    out[rows, slot] = pts
    mask = np.arange(k)[None, :] < counts[:, None]
    return out, mask


def _inside_others(pts: np.ndarray, planes: np.ndarray, *skip: int) -> np.ndarray:
    """Whether ``pts (B, 3)`` satisfy every half-space of their ``planes (B, P, 4)`` except those in ``skip``."""
    ok = np.ones(len(pts), dtype=bool)
    for r in range(planes.shape[1]):
        if r in skip:
            continue
        d = np.einsum("bk,bk->b", pts, planes[:, r, :3]) + planes[:, r, 3]
        ok &= d >= -_INSIDE_EPS
    return ok


def _corner_points(vertices, faces, dist, planes, pq, cand):
    """(rows, points) where the triangles ``cand`` meet the line {plane p = 0} ∩ {plane q = 0} inside the other
    planes (``cand``: the triangles straddling both planes for some particle)."""
    p, q = pq
    empty = (np.zeros(0, dtype=np.int64), np.zeros((0, 3)))
    if not len(cand):
        return empty
    fp = dist[:, p][:, faces[cand]]  # (N, C, 3)
    fq = dist[:, q][:, faces[cand]]
    straddle = (fp.min(axis=-1) < 0.0) & (fp.max(axis=-1) > 0.0) & (fq.min(axis=-1) < 0.0) & (fq.max(axis=-1) > 0.0)
    r, c = np.nonzero(straddle)
    if not len(r):
        return empty
    tri = vertices[faces[cand[c]]]  # (B, 3, 3)
    fp, fq = fp[r, c], fq[r, c]  # (B, 3)
    ends = []
    # The segment of the triangle on plane p: crossings of its three edges with plane p.
    for a, b in ((0, 1), (1, 2), (2, 0)):
        da, db = fp[:, a], fp[:, b]
        cross = (da * db) < 0.0
        t = da / np.where(cross, da - db, 1.0)
        point = tri[:, a] + t[:, None] * (tri[:, b] - tri[:, a])
        qv = fq[:, a] + t * (fq[:, b] - fq[:, a])
        ends.append((cross, point, qv))
    # Take the (at most two) crossing points in edge order.
    first = np.where(ends[0][0], 0, np.where(ends[1][0], 1, 2))
    second = np.where(ends[2][0], 2, np.where(ends[1][0] & (first == 0), 1, 2))
    stack_pt = np.stack([e[1] for e in ends], axis=1)  # (B, 3 edges, 3)
    stack_q = np.stack([e[2] for e in ends], axis=1)
    n_cross = np.stack([e[0] for e in ends], axis=1).sum(axis=1)
    b = np.arange(len(r))
    p0, p1 = stack_pt[b, first], stack_pt[b, second]
    q0, q1 = stack_q[b, first], stack_q[b, second]
    ok = (n_cross == 2) & (q0 * q1 < 0.0)
    s = q0 / np.where(ok, q0 - q1, 1.0)
    pts = p0 + s[:, None] * (p1 - p0)
    ok &= _inside_others(pts, planes[r], p, q)
    return r[ok], pts[ok]


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges ``(E, 2)`` of a triangle list."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0)
