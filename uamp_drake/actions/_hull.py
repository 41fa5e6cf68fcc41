"""Batched 2-D convex hulls and ragged-array compaction for the contact walks (ALGORITHMS.md §1.8).

The grasp and push models walk around the convex hull of each particle's projected cut points. :func:`hull_2d`
builds all of them in one compiled kernel (numba) that loops over the batch rows; per row:

1. **Gather** the masked points (in increasing column order).
2. **Akl–Toussaint pruning** (rows of more than 16 points): the extreme points in eight directions (every 45°)
   span a convex polygon inside the hull; a point farther than 2·``tie`` (plus rounding) inside every edge of it
   can be neither a hull vertex nor within ``tie`` of one, and is dropped (typically most of a dense cut).
3. **Sort** the survivors lexicographically by (x, y), stably (equal points keep increasing column order).
4. **Andrew's monotone chain** (lower then upper chain) keeps strict left turns only (exact sign): the convex
   polygon of the points, exact collinear points and copies dropped.
5. **Tolerance**: a vertex ``a`` between its polygon neighbours ``o`` and ``b`` is dropped when it lies within
   ``tie`` of the segment [o, b] ("turns count as straight": nearly collinear and coincident points go, only the
   extreme points remain), cyclically until none is left. A dropped vertex lies within ``tie`` of the chord it is
   dropped onto; as chords can be dropped in turn, points may end up a few ``tie`` outside the polygon.
6. **Representatives**: each hull vertex is replaced by the lowest-column point among the points coincident with
   it, i.e. within ``tie`` of it and strictly nearer to it than to any other hull vertex (so the choice does not
   depend on the sort and no two vertices share a point).

The result is the list of extreme points in counter-clockwise order from the lexicographically smallest point
(x, then y; its successor if step 5 drops it), like the reference's CGAL hull. Degenerate rows: no point gives
0 vertices, points all within ``tie`` of one another give 1, collinear points (within ``tie``) give their 2
extreme points.
"""

from __future__ import annotations

import numba
import numpy as np

#: Rows with more points than this are pruned (Akl–Toussaint) before sorting.
_PRUNE_MIN = 16
_EPS = np.finfo(np.float64).eps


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


def hull_2d(xy: np.ndarray, mask: np.ndarray, tie: float) -> tuple[np.ndarray, np.ndarray]:
    """Counter-clockwise convex hulls of the masked 2-D points of each batch row.

    Parameters
    ----------
    xy : (N, M, 2) real array
        Points [m] in any planar frame (the hull is invariant to it).
    mask : (N, M) bool array
        Which points exist (rows with no point give an empty hull). Masked points must be finite.
    tie : float
        Length [m], >= 0, below which points coincide and turns count as straight.

    Returns
    -------
    index : (N, H) int64 array
        Column indices (into M) of the hull vertices, counter-clockwise from the lexicographically smallest point
        (x, then y), extreme points only; each vertex is the lowest column among the points coincident with it.
        Padded with the row's first vertex (0 for empty rows). ``H`` is the largest count (at least 1).
    count : (N,) int64 array
        Number of hull vertices per row: 0 (no point), 1 (all points coincident), 2 (collinear), else >= 3.
    """
    xy = np.asarray(xy)
    mask = np.asarray(mask)
    if xy.ndim != 3 or xy.shape[2] != 2:
        raise ValueError(f"xy must have shape (N, M, 2), got {xy.shape}")
    if not np.isrealobj(xy):
        raise ValueError(f"xy must be real, got dtype {xy.dtype}")
    if mask.shape != xy.shape[:2]:
        raise ValueError(f"mask must have shape {xy.shape[:2]} (N, M) like xy, got {mask.shape}")
    if mask.dtype != np.bool_:
        raise ValueError(f"mask must be a boolean array, got dtype {mask.dtype}")
    tie = float(tie)
    if not np.isfinite(tie) or tie < 0.0:
        raise ValueError(f"tie must be a finite length >= 0, got {tie}")
    n, m = mask.shape
    index = np.zeros((n, max(m, 1)), dtype=np.int64)
    count = np.zeros(n, dtype=np.int64)
    bad = _hull_rows(np.ascontiguousarray(xy, dtype=np.float64), np.ascontiguousarray(mask), tie, index, count)
    if bad >= 0:
        raise ValueError(f"xy row {bad} has a non-finite point where mask is True")
    h = max(int(count.max(initial=0)), 1)
    return np.ascontiguousarray(index[:, :h]), count


@numba.njit(cache=True)
def _cross(ox: float, oy: float, ax: float, ay: float, bx: float, by: float) -> float:
    """z of (a − o) × (b − a): > 0 for a strict left turn o → a → b."""
    return (ax - ox) * (by - ay) - (ay - oy) * (bx - ax)


@numba.njit(cache=True)
def _straight(ox: float, oy: float, ax: float, ay: float, bx: float, by: float, tie: float) -> bool:
    """Whether ``a`` lies within ``tie`` of the segment [o, b] (then it is no extreme point between o and b)."""
    wx, wy = bx - ox, by - oy
    w2 = wx * wx + wy * wy
    t = (ax - ox) * wx + (ay - oy) * wy
    if t <= 0.0:  # projects onto o (or o = b)
        return (ax - ox) ** 2 + (ay - oy) ** 2 <= tie * tie
    if t >= w2:  # projects onto b
        return (ax - bx) ** 2 + (ay - by) ** 2 <= tie * tie
    cross = _cross(ox, oy, ax, ay, bx, by)  # |b − o| × distance to the line o-b
    return cross * cross <= tie * tie * w2


@numba.njit(cache=True)
def _prune(px: np.ndarray, py: np.ndarray, pc: np.ndarray, n: int, tie: float) -> int:
    """Akl–Toussaint: drop (in place, order kept) the points farther than 2·``tie`` (plus rounding) inside every edge
    of the polygon of the extreme points in the eight directions k·45°; returns the new count."""
    ext = np.zeros(8, dtype=np.int64)
    best = np.full(8, -np.inf)
    for i in range(n):
        x, y = px[i], py[i]
        vals = (x, x + y, y, y - x, -x, -x - y, -y, x - y)  # directions k·45°, counter-clockwise
        for k in range(8):
            if vals[k] > best[k]:
                best[k] = vals[k]
                ext[k] = i
    size = 0.0
    for k in range(8):
        size = max(size, abs(px[ext[k]]) + abs(py[ext[k]]))
    margin = 2.0 * tie + 16.0 * _EPS * size  # covers the rounding of the edge tests
    ex = np.empty(8)
    ey = np.empty(8)
    dx = np.empty(8)
    dy = np.empty(8)
    lim = np.empty(8)
    n_edges = 0
    for k in range(8):
        a, b = ext[k], ext[(k + 1) % 8]
        ux, uy = px[b] - px[a], py[b] - py[a]
        length = np.sqrt(ux * ux + uy * uy)
        if length > 0.0:  # repeated extreme points add no edge
            ex[n_edges], ey[n_edges], dx[n_edges], dy[n_edges] = px[a], py[a], ux, uy
            lim[n_edges] = margin * length
            n_edges += 1
    if n_edges < 3:  # a point or a segment: nothing is strictly inside
        return n
    kept = 0
    for i in range(n):
        x, y = px[i], py[i]
        inside = True
        for e in range(n_edges):
            if dx[e] * (y - ey[e]) - dy[e] * (x - ex[e]) <= lim[e]:
                inside = False
                break
        if not inside:
            px[kept], py[kept], pc[kept] = x, y, pc[i]
            kept += 1
    return kept


@numba.njit(cache=True)
def _lex_sort(px: np.ndarray, py: np.ndarray, order: np.ndarray, tmp: np.ndarray, n: int) -> None:
    """Sort ``order[:n]`` (positions into ``px``/``py``) by (x, y), stably: bottom-up merge sort."""
    src, dst = order, tmp
    in_tmp = False
    width = 1
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i, j = lo, mid
            for k in range(lo, hi):
                if i < mid and j < hi:
                    a, b = src[i], src[j]
                    take_b = px[b] < px[a] or (px[b] == px[a] and py[b] < py[a])
                else:
                    take_b = i >= mid
                if take_b:
                    dst[k] = src[j]
                    j += 1
                else:
                    dst[k] = src[i]
                    i += 1
        src, dst = dst, src
        in_tmp = not in_tmp
        width *= 2
    if in_tmp:
        order[:n] = tmp[:n]


@numba.njit(cache=True)
def _chain(sx: np.ndarray, sy: np.ndarray, n: int, st: np.ndarray) -> int:
    """Andrew's monotone chain over the lexicographically sorted ``sx``/``sy[:n]``, strict left turns only.

    Writes the hull (CCW positions into the sorted arrays, from position 0) to ``st`` and returns its vertex
    count (1 for a single point, 2 for exactly collinear points).
    """
    if n == 1:
        st[0] = 0
        return 1
    h = 0
    for i in range(n):  # lower chain, left to right
        while h >= 2 and _cross(sx[st[h - 2]], sy[st[h - 2]], sx[st[h - 1]], sy[st[h - 1]], sx[i], sy[i]) <= 0.0:
            h -= 1
        st[h] = i
        h += 1
    lower = h + 1
    for i in range(n - 2, -1, -1):  # upper chain, right to left
        while h >= lower and _cross(sx[st[h - 2]], sy[st[h - 2]], sx[st[h - 1]], sy[st[h - 1]], sx[i], sy[i]) <= 0.0:
            h -= 1
        st[h] = i
        h += 1
    return h - 1  # the first point closes the upper chain


@numba.njit(cache=True)
def _simplify(sx: np.ndarray, sy: np.ndarray, st: np.ndarray, h: int, tie: float) -> int:
    """Drop (in place, cyclically, until none is left) the vertices of the CCW polygon ``st[:h]`` that are no
    extreme point within ``tie`` (:func:`_straight`); returns the new count, 1 if two remain within ``tie``."""
    changed = True
    while changed and h > 2:
        changed = False
        i = 0
        while i < h and h > 2:
            u, v, w = st[(i + h - 1) % h], st[i], st[(i + 1) % h]
            if _straight(sx[u], sy[u], sx[v], sy[v], sx[w], sy[w], tie):
                st[i : h - 1] = st[i + 1 : h].copy()
                h -= 1
                changed = True
            else:
                i += 1
    if h == 2 and (sx[st[0]] - sx[st[1]]) ** 2 + (sy[st[0]] - sy[st[1]]) ** 2 <= tie * tie:
        h = 1
    return h


@numba.njit(cache=True)
def _representative(
    sx: np.ndarray, sy: np.ndarray, sc: np.ndarray, n: int, st: np.ndarray, h: int, k: int, tie: float
) -> int:
    """Lowest column among the sorted points within ``tie`` of hull vertex ``k`` and strictly nearer to it than
    to any other hull vertex (``sx`` sorted ascending, so they are a contiguous run around it)."""
    s = st[k]
    vx, vy = sx[s], sy[s]
    best = sc[s]
    for step in (-1, 1):
        j = s + step
        while 0 <= j < n and abs(sx[j] - vx) <= tie:
            if sc[j] < best:
                d2 = (sx[j] - vx) ** 2 + (sy[j] - vy) ** 2
                if d2 <= tie * tie:
                    nearest = True
                    if d2 > 0.0:  # an exact copy is nearest to its vertex: hull vertices are distinct
                        for o in range(h):
                            q = st[o]
                            if o != k and (sx[j] - sx[q]) ** 2 + (sy[j] - sy[q]) ** 2 <= d2:
                                nearest = False
                                break
                    if nearest:
                        best = sc[j]
            j += step
    return best


@numba.njit(cache=True)
def _hull_rows(xy: np.ndarray, mask: np.ndarray, tie: float, index: np.ndarray, count: np.ndarray) -> int:
    """Per row of ``xy (N, M, 2)``: gather, prune, sort, chain, representatives; fills ``index``/``count``.

    Returns the first row with a non-finite masked point (nothing is valid then), else -1.
    """
    n_rows, m = mask.shape
    px = np.empty(m)
    py = np.empty(m)
    pc = np.empty(m, dtype=np.int64)
    order = np.empty(m, dtype=np.int64)
    tmp = np.empty(m, dtype=np.int64)
    sx = np.empty(m)
    sy = np.empty(m)
    sc = np.empty(m, dtype=np.int64)
    st = np.empty(2 * m + 1, dtype=np.int64)
    for r in range(n_rows):
        n = 0
        for j in range(m):
            if mask[r, j]:
                x, y = xy[r, j, 0], xy[r, j, 1]
                if not (np.isfinite(x) and np.isfinite(y)):
                    return r
                px[n], py[n], pc[n] = x, y, j
                n += 1
        if n == 0:
            count[r] = 0
            index[r, :] = 0
            continue
        if n > _PRUNE_MIN:
            n = _prune(px, py, pc, n, tie)
        for i in range(n):
            order[i] = i
        _lex_sort(px, py, order, tmp, n)
        for i in range(n):
            o = order[i]
            sx[i], sy[i], sc[i] = px[o], py[o], pc[o]
        h = _simplify(sx, sy, st, _chain(sx, sy, n, st), tie)
        for k in range(h):
            index[r, k] = _representative(sx, sy, sc, n, st, h, k, tie)
        index[r, h:] = index[r, 0]
        count[r] = h
    return -1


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
