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
triangles that straddle a plane for *some* particle are processed per particle, and vertices inside the region for
*every* particle are replaced by their convex-hull vertices (exact: it does not change the hull of the union).
"""

from __future__ import annotations

import numpy as np

_INSIDE_EPS = 1e-12  # metres; crossing points are on a plane up to rounding


def _reduce_to_hull(points: np.ndarray) -> np.ndarray:
    """Indices of the convex-hull vertices of ``points (M, 3)`` (all indices if degenerate)."""
    if len(points) < 5:
        return np.arange(len(points))
    from scipy.spatial import ConvexHull, QhullError

    try:
        return np.sort(ConvexHull(points).vertices)
    except (QhullError, ValueError):
        return np.arange(len(points))


def cut_points(
    vertices: np.ndarray, edges: np.ndarray, faces: np.ndarray, planes: np.ndarray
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

    Returns
    -------
    points : (N, M, 3) array
        Candidate points (object frame).
    mask : (N, M) bool
        Which candidates exist for each particle. A particle with no point has an empty cut.
    """
    n_part, n_planes = planes.shape[:2]
    dist = np.einsum("vk,npk->npv", vertices, planes[..., :3]) + planes[..., 3:4]  # (N, P, V)
    inside = np.all(dist >= 0.0, axis=1)  # (N, V)
    always = inside.all(axis=0)
    sometimes = inside.any(axis=0) & ~always
    core = np.flatnonzero(always)
    core = core[_reduce_to_hull(vertices[core])] if len(core) else core
    border = np.flatnonzero(sometimes)
    keep_idx = np.concatenate([core, border])
    chunks = [np.broadcast_to(vertices[keep_idx], (n_part, len(keep_idx), 3))]
    masks = [np.concatenate([np.ones((n_part, len(core)), bool), inside[:, border]], axis=1)]

    # Edge crossings.
    for p in range(n_planes):
        da, db = dist[:, p, edges[:, 0]], dist[:, p, edges[:, 1]]
        cross = (da * db) < 0.0
        cand = np.flatnonzero(cross.any(axis=0))
        if not len(cand):
            continue
        da, db, cross = da[:, cand], db[:, cand], cross[:, cand]
        t = da / np.where(cross, da - db, 1.0)
        va, vb = vertices[edges[cand, 0]], vertices[edges[cand, 1]]
        pts = va[None] + t[..., None] * (vb - va)[None]
        ok = cross & _inside_others(pts, planes, p)
        chunks.append(pts)
        masks.append(ok)

    # Corners: triangle ∩ (plane p = 0) ∩ (plane q = 0).
    for p in range(n_planes):
        for q in range(p + 1, n_planes):
            pts, ok = _corner_points(vertices, faces, dist[:, p], dist[:, q], planes, (p, q))
            if pts is not None:
                chunks.append(pts)
                masks.append(ok)
    return np.concatenate(chunks, axis=1), np.concatenate(masks, axis=1)


def _inside_others(pts: np.ndarray, planes: np.ndarray, *skip: int) -> np.ndarray:
    """Whether ``pts (N, M, 3)`` satisfy every half-space except those in ``skip``."""
    ok = np.ones(pts.shape[:2], dtype=bool)
    for r in range(planes.shape[1]):
        if r in skip:
            continue
        d = np.einsum("nmk,nk->nm", pts, planes[:, r, :3]) + planes[:, r, 3:4]
        ok &= d >= -_INSIDE_EPS
    return ok


def _corner_points(vertices, faces, dp, dq, planes, pq):
    """Points where triangles meet the line {plane p = 0} ∩ {plane q = 0}."""
    fp = dp[:, faces]  # (N, F, 3)
    straddle_p = (fp.min(axis=-1) < 0.0) & (fp.max(axis=-1) > 0.0)
    fq = dq[:, faces]
    straddle_q = (fq.min(axis=-1) < 0.0) & (fq.max(axis=-1) > 0.0)
    cand = np.flatnonzero((straddle_p & straddle_q).any(axis=0))
    if not len(cand):
        return None, None
    tri = vertices[faces[cand]]  # (C, 3, 3)
    fp, fq = fp[:, cand], fq[:, cand]
    ends = []
    # The segment of the triangle on plane p: crossings of its three edges with plane p.
    for a, b in ((0, 1), (1, 2), (2, 0)):
        da, db = fp[..., a], fp[..., b]
        cross = (da * db) < 0.0
        t = da / np.where(cross, da - db, 1.0)
        point = tri[None, :, a] + t[..., None] * (tri[None, :, b] - tri[None, :, a])
        qv = fq[..., a] + t * (fq[..., b] - fq[..., a])
        ends.append((cross, point, qv))
    # Take the (at most two) crossing points in edge order.
    first = np.where(ends[0][0], 0, np.where(ends[1][0], 1, 2))
    second = np.where(ends[2][0], 2, np.where(ends[1][0] & (first == 0), 1, 2))
    stack_pt = np.stack([e[1] for e in ends], axis=2)  # (N, C, 3edges, 3)
    stack_q = np.stack([e[2] for e in ends], axis=2)
    stack_c = np.stack([e[0] for e in ends], axis=2)
    n_cross = stack_c.sum(axis=2)
    p0 = np.take_along_axis(stack_pt, first[..., None, None], axis=2)[:, :, 0]
    p1 = np.take_along_axis(stack_pt, second[..., None, None], axis=2)[:, :, 0]
    q0 = np.take_along_axis(stack_q, first[..., None], axis=2)[..., 0]
    q1 = np.take_along_axis(stack_q, second[..., None], axis=2)[..., 0]
    ok = (n_cross == 2) & (q0 * q1 < 0.0)
    s = q0 / np.where(ok, q0 - q1, 1.0)
    pts = p0 + s[..., None] * (p1 - p0)
    ok &= _inside_others(pts, planes, *pq)
    return pts, ok


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges ``(E, 2)`` of a triangle list."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0)
