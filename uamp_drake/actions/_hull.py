"""Batched 2-D convex hulls and ragged-array compaction for the contact walks (ALGORITHMS.md §1.8).

The grasp and push models walk around the convex hull of each particle's projected cut points. Building the
hull per particle in Python would be a per-particle loop; :func:`hull_2d` builds all of them at once:

1. **Akl–Toussaint pruning**: the extreme points in sixteen directions span a convex polygon; points strictly
   inside it cannot be hull vertices and are dropped (typically most of a dense cut).
2. **Angular sort** of the survivors about an interior point (the mean of the extreme points), ties by radius.
3. **Reflex-vertex elimination**: in a star-shaped polygon about an interior point, a vertex that does not make a
   strict left turn with its neighbours lies in the triangle (centre, previous, next) and is not a hull vertex. All
   such vertices are removed simultaneously, and the pass repeats until none is left (a handful of passes).

The result is the list of extreme points (collinear points dropped) in counter-clockwise order, like the
reference's CGAL hull; degenerate sets give their one or two extreme points.
"""

from __future__ import annotations

import numpy as np

_N_DIRECTIONS = 16
_DIRECTIONS = np.stack(
    [np.cos(np.arange(_N_DIRECTIONS) * 2.0 * np.pi / _N_DIRECTIONS),
     np.sin(np.arange(_N_DIRECTIONS) * 2.0 * np.pi / _N_DIRECTIONS)], axis=-1
)  # (D, 2), counter-clockwise


def compact(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the True entries of each row of ``mask (N, M)``, gathered to the front.

    Returns
    -------
    index : (N, K) int array
        Column indices, in increasing order; padded with the row's first index (or 0 for empty rows).
    valid : (N, K) bool array
        Which entries of ``index`` are real. ``K`` is the largest row count (at least 1).
    """
    counts = mask.sum(axis=1)
    k = max(int(counts.max(initial=0)), 1)
    rows, cols = np.nonzero(mask)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(len(rows)) - starts[rows]
    index = np.zeros((len(mask), k), dtype=np.int64)
    index[rows, slot] = cols
    valid = np.arange(k)[None, :] < counts[:, None]
    first = index[:, :1]
    return np.where(valid, index, first), valid


def _neighbours(alive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cyclic previous / next alive position of every position of ``alive (N, K)``."""
    n, k = alive.shape
    pos = np.arange(k)
    big = np.where(alive, pos, k)
    suffix = np.minimum.accumulate(big[:, ::-1], axis=1)[:, ::-1]  # first alive at or after each position
    nxt = np.concatenate([suffix[:, 1:], np.full((n, 1), k)], axis=1)
    nxt = np.where(nxt >= k, suffix[:, :1], nxt)
    small = np.where(alive, pos, -1)
    prefix = np.maximum.accumulate(small, axis=1)
    prv = np.concatenate([np.full((n, 1), -1), prefix[:, :-1]], axis=1)
    prv = np.where(prv < 0, prefix[:, -1:], prv)
    return np.maximum(prv, 0), np.minimum(nxt, k - 1)  # rows without an alive point: any valid index


def _prune(pts: np.ndarray, ok: np.ndarray, directions: np.ndarray, tie: float):
    """Akl–Toussaint: drop the points strictly inside the polygon of the extreme points in ``directions`` (CCW).

    Returns the kept mask and (extreme points (N, D, 2), their indices (N, D)).
    """
    rows = np.arange(len(pts))
    pts_t = np.ascontiguousarray(np.swapaxes(pts, 1, 2))  # (N, 2, K)
    ext = np.argmax(directions @ pts_t, axis=2)  # (N, D); padding repeats a real point
    e = pts[rows[:, None], ext]  # (N, D, 2)
    edge = np.roll(e, -1, axis=1) - e
    length = np.hypot(edge[..., 0], edge[..., 1])
    offset = edge[..., 0] * e[..., 1] - edge[..., 1] * e[..., 0]
    # edge_k × (p − e_k) > 0 for every (non-degenerate) edge k: strictly inside the polygon of extreme points.
    crs = np.stack([-edge[..., 1], edge[..., 0]], axis=-1) @ pts_t - offset[..., None]  # (N, D, K)
    inside = np.all((crs > tie * length[..., None]) | (length[..., None] <= tie), axis=1)
    inside &= np.any(length > tie, axis=1)[:, None]  # a single point contains nothing
    return ok & ~inside, (e, ext)


def hull_2d(xy: np.ndarray, mask: np.ndarray, tie: float) -> tuple[np.ndarray, np.ndarray]:
    """Counter-clockwise convex hulls of the masked 2-D points of each batch row.

    Parameters
    ----------
    xy : (N, M, 2) array
    mask : (N, M) bool
        Which points exist (rows with no point give an empty hull).
    tie : float
        Length [m] below which points coincide and turns count as straight.

    Returns
    -------
    index : (N, H) int array
        Indices into M of the hull vertices, counter-clockwise, extreme points only; padded.
    count : (N,) int array
        Number of hull vertices per row (0, 1 or 2 for degenerate sets).
    """
    n = len(xy)
    rows = np.arange(n)
    sel, ok = compact(mask)  # existing points first; padding repeats a row's first point
    if sel.shape[1] > 96:  # large sets: a cheap 4-direction pass first drops most interior points
        coarse, _ = _prune(xy[rows[:, None], sel], ok, _DIRECTIONS[::4], tie)
        pos, ok = compact(coarse)
        sel = np.take_along_axis(sel, pos, axis=1)
    pts = xy[rows[:, None], sel]  # (N, K0, 2)
    directions = _DIRECTIONS if sel.shape[1] > 128 else _DIRECTIONS[::4]  # small sets: little to prune
    keep, (e, ext) = _prune(pts, ok, directions, tie)
    idx, valid = compact(keep)  # (N, K) positions into pts

    centre = e.mean(axis=1)
    p = pts[rows[:, None], idx] - centre[:, None, :]
    ang = np.where(valid, np.arctan2(p[..., 1], p[..., 0]), 10.0)
    rad = np.hypot(p[..., 0], p[..., 1])
    k = idx.shape[1]
    by_rad = np.argsort(rad, axis=1)
    order = np.take_along_axis(by_rad, np.argsort(np.take_along_axis(ang, by_rad, axis=1), axis=1, kind="stable"),
                               axis=1)  # lexicographic (angle, radius)
    idx = np.take_along_axis(idx, order, axis=1)
    alive = np.take_along_axis(valid, order, axis=1)
    p = np.take_along_axis(p, order[..., None], axis=1)
    # Drop duplicates (same point as its predecessor in sorted order).
    prev_p = np.roll(p, 1, axis=1)
    dup = np.hypot(*(p - prev_p).transpose(2, 0, 1)) <= tie
    dup[:, 0] = False
    alive &= ~dup
    for _ in range(k):
        count = alive.sum(axis=1)
        prv, nxt = _neighbours(alive)
        a = np.take_along_axis(p, prv[..., None], axis=1)
        b = np.take_along_axis(p, nxt[..., None], axis=1)
        d1, d2 = p - a, b - p
        turn = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        scale = np.hypot(d1[..., 0], d1[..., 1]) + np.hypot(d2[..., 0], d2[..., 1])
        drop = alive & (turn <= tie * scale) & (count[:, None] > 3)
        if not drop.any():
            break
        alive &= ~drop
    count = alive.sum(axis=1)
    # Rows left with 3 points may still be degenerate (collinear): reduce them to the extreme pair.
    pos, _ = compact(alive)
    hull = np.take_along_axis(idx, pos, axis=1)  # positions into pts
    hp = pts[rows[:, None], hull]
    if hull.shape[1] >= 3:
        a, b, c = hp[:, 0], hp[:, 1], hp[:, 2]
        area = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
        span = np.max(np.hypot(*(hp - a[:, None]).transpose(2, 0, 1)), axis=1)
        flat3 = (count == 3) & (area <= tie * np.maximum(span, tie))
    else:
        flat3 = np.zeros(n, dtype=bool)
    degenerate = (count < 3) | flat3
    if degenerate.any():
        hull, count = _degenerate(pts, ok, ext, hull, count, degenerate, tie)
    return np.take_along_axis(sel, hull, axis=1), count


def _degenerate(xy, mask, ext, hull, count, rows_bad, tie):
    """Hull of collinear (or single-point) rows: the two extreme points along the widest direction."""
    hull = hull.copy()
    count = count.copy()
    if hull.shape[1] < 2:
        hull = np.concatenate([hull, hull], axis=1)
    for_rows = np.flatnonzero(rows_bad)
    e = xy[for_rows[:, None], ext[for_rows]]  # (B, D, 2)
    d = e[:, :, None, :] - e[:, None, :, :]
    dist = np.hypot(d[..., 0], d[..., 1]).reshape(len(for_rows), -1)
    best = np.argmax(dist, axis=1)
    i, j = best // ext.shape[1], best % ext.shape[1]
    a = ext[for_rows, i]
    b = ext[for_rows, j]
    two = dist[np.arange(len(for_rows)), best] > tie
    hull[for_rows, 0] = a
    hull[for_rows, 1] = np.where(two, b, a)
    has = mask[for_rows].any(axis=1)
    count[for_rows] = np.where(has, np.where(two, 2, 1), 0)
    return hull, count


def caliper_chain(P, n, p0, fd, sign):
    """Contact chain of one pad (grasp) or of the pusher face on the CCW hulls ``P (N, H, 2)`` with ``n (N,)`` vertices.

    Starting at hull position ``p0`` and stepping by ``−fd`` (the reference's ``(L − fd) mod n``), returns per
    step k the positions of the contact and of the next vertex, the absolute turn ``α_k`` (radians from the
    original orientation) at which the edge between them lies flat on the pad, and which steps exist (within one
    turn). ``sign`` = +1 for the left pad, −1 for the right pad (the walk on the point-reflected polygon).
    """
    rows = np.arange(len(P))[:, None]
    k = np.arange(P.shape[1])[None, :]
    nn = np.maximum(n, 1)[:, None]
    step = fd.astype(np.int64)[:, None]
    pos = (p0[:, None] - step * k) % nn
    nxt = (p0[:, None] - step * (k + 1)) % nn
    e = sign * (P[rows, nxt] - P[rows, pos])
    raw = np.arctan2(e[..., 0], fd[:, None] * e[..., 1])
    first = np.arctan2(np.maximum(e[:, 0, 0], 0.0), fd * e[:, 0, 1])
    inc = np.mod(np.diff(raw, axis=1), 2.0 * np.pi)
    inc = np.where(inc > 2.0 * np.pi - 1e-9, 0.0, inc)  # rounding on a straight turn
    alpha = first[:, None] + np.concatenate([np.zeros((len(P), 1)), np.cumsum(inc, axis=1)], axis=1)
    valid = (k < n[:, None]) & (n[:, None] >= 2) & (alpha < 2.0 * np.pi)
    return pos, nxt, np.where(valid, alpha, np.inf), valid
