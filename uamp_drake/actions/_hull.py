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
   depend on the sort and no two vertices share a point); only vertices within 2·``tie`` in x of it can be nearer.
   A row whose sorted points are all more than ``tie`` apart in x has none: each vertex is its own.

The result is the list of extreme points in counter-clockwise order from the lexicographically smallest point
(x, then y; its successor if step 5 drops it), like the reference's CGAL hull. Degenerate rows: no point gives
0 vertices, points all within ``tie`` of one another give 1, collinear points (within ``tie``) give their 2
extreme points.
"""

from __future__ import annotations

import numba
import numpy as np

from uamp_drake.actions._parallel import block, row_chunks

#: Rows with more points than this are pruned (Akl–Toussaint) before sorting.
_PRUNE_MIN = 16
_EPS = np.finfo(np.float64).eps


def hull_2d(xy: np.ndarray, mask: np.ndarray, tie: float) -> tuple[np.ndarray, np.ndarray]:
    """Counter-clockwise convex hulls of the masked 2-D points of each batch row.

    Parameters
    ----------
    xy : (N, M, D) real array, D >= 2
        Points [m] in any planar frame (the hull is invariant to it): x, y are the first two coordinates (3-D
        points give the hull of their projection along the third axis without a copy).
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
    if xy.ndim != 3 or xy.shape[2] < 2:
        raise ValueError(f"xy must have shape (N, M, D) with D >= 2, got {xy.shape}")
    if not np.isrealobj(xy):
        raise ValueError(f"xy must be real, got dtype {xy.dtype}")
    if mask.shape != xy.shape[:2]:
        raise ValueError(f"mask must have shape {xy.shape[:2]} (N, M) like xy, got {mask.shape}")
    if mask.dtype != np.bool_:
        raise ValueError(f"mask must be a boolean array, got dtype {mask.dtype}")
    tie = float(tie)
    if not np.isfinite(tie) or tie < 0.0:
        raise ValueError(f"tie must be a finite length >= 0, got {tie}")
    return hull_2d_checked(np.ascontiguousarray(xy, dtype=np.float64), np.ascontiguousarray(mask), tie,
                           row_chunks(len(mask)))


def hull_2d_checked(xy: np.ndarray, mask: np.ndarray, tie: float, chunks: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`hull_2d` without its input checks, for the actions' per-update calls: C-contiguous float64 ``xy (N,
    M, D >= 2)`` and bool ``mask (N, M)``, ``tie`` >= 0, ``chunks`` >= 1 blocks of rows (a non-finite masked point
    is still a ValueError)."""
    n, m = mask.shape
    index = np.zeros((n, max(m, 1)), dtype=np.int64)
    count = np.zeros(n, dtype=np.int64)
    bad = _hull_chunks(xy, mask, tie, index, count, chunks)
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
def _prune(px: np.ndarray, py: np.ndarray, pc: np.ndarray, n: int, tie: float, edge: np.ndarray,
           inside: np.ndarray) -> int:
    """Akl–Toussaint: drop (in place, order kept) the points farther than 2·``tie`` (plus rounding) inside every edge
    of the polygon of the extreme points in the eight directions k·45°; returns the new count.

    ``edge (8, 5)`` (per edge: origin x, y, direction x, y, threshold) and ``inside (>= n,)`` bool are scratch.
    """
    # Extreme point per direction k·45° (counter-clockwise from +x): the first point of largest x, x + y, y, ...
    e0 = e1 = e2 = e3 = e4 = e5 = e6 = e7 = 0
    b0, b1, b2, b3 = px[0], px[0] + py[0], py[0], py[0] - px[0]
    b4, b5, b6, b7 = -px[0], -px[0] - py[0], -py[0], px[0] - py[0]
    for i in range(1, n):
        x, y = px[i], py[i]
        if x > b0:
            b0, e0 = x, i
        if x + y > b1:
            b1, e1 = x + y, i
        if y > b2:
            b2, e2 = y, i
        if y - x > b3:
            b3, e3 = y - x, i
        if -x > b4:
            b4, e4 = -x, i
        if -x - y > b5:
            b5, e5 = -x - y, i
        if -y > b6:
            b6, e6 = -y, i
        if x - y > b7:
            b7, e7 = x - y, i
    ext = (e0, e1, e2, e3, e4, e5, e6, e7)
    size = 0.0
    for k in range(8):
        size = max(size, abs(px[ext[k]]) + abs(py[ext[k]]))
    margin = 2.0 * tie + 16.0 * _EPS * size  # covers the rounding of the edge tests
    n_edges = 0
    for k in range(8):
        a, b = ext[k], ext[(k + 1) % 8]
        ux, uy = px[b] - px[a], py[b] - py[a]
        length = np.sqrt(ux * ux + uy * uy)
        if length > 0.0:  # repeated extreme points add no edge
            edge[n_edges, 0], edge[n_edges, 1], edge[n_edges, 2], edge[n_edges, 3] = px[a], py[a], ux, uy
            edge[n_edges, 4] = margin * length
            n_edges += 1
    if n_edges < 3:  # a point or a segment: nothing is strictly inside
        return n
    for e in range(n_edges, 8):  # absent edges: a test every point passes
        edge[e, 0], edge[e, 1], edge[e, 2], edge[e, 3], edge[e, 4] = 0.0, 0.0, 0.0, 0.0, -np.inf
    # Inside every edge, tested without branches (the loop over the points vectorises), then compacted.
    ox0, oy0, ux0, uy0, t0 = edge[0, 0], edge[0, 1], edge[0, 2], edge[0, 3], edge[0, 4]
    ox1, oy1, ux1, uy1, t1 = edge[1, 0], edge[1, 1], edge[1, 2], edge[1, 3], edge[1, 4]
    ox2, oy2, ux2, uy2, t2 = edge[2, 0], edge[2, 1], edge[2, 2], edge[2, 3], edge[2, 4]
    ox3, oy3, ux3, uy3, t3 = edge[3, 0], edge[3, 1], edge[3, 2], edge[3, 3], edge[3, 4]
    ox4, oy4, ux4, uy4, t4 = edge[4, 0], edge[4, 1], edge[4, 2], edge[4, 3], edge[4, 4]
    ox5, oy5, ux5, uy5, t5 = edge[5, 0], edge[5, 1], edge[5, 2], edge[5, 3], edge[5, 4]
    ox6, oy6, ux6, uy6, t6 = edge[6, 0], edge[6, 1], edge[6, 2], edge[6, 3], edge[6, 4]
    ox7, oy7, ux7, uy7, t7 = edge[7, 0], edge[7, 1], edge[7, 2], edge[7, 3], edge[7, 4]
    for i in range(n):
        x, y = px[i], py[i]
        inside[i] = (
            (ux0 * (y - oy0) - uy0 * (x - ox0) > t0) & (ux1 * (y - oy1) - uy1 * (x - ox1) > t1)
            & (ux2 * (y - oy2) - uy2 * (x - ox2) > t2) & (ux3 * (y - oy3) - uy3 * (x - ox3) > t3)
            & (ux4 * (y - oy4) - uy4 * (x - ox4) > t4) & (ux5 * (y - oy5) - uy5 * (x - ox5) > t5)
            & (ux6 * (y - oy6) - uy6 * (x - ox6) > t6) & (ux7 * (y - oy7) - uy7 * (x - ox7) > t7)
        )
    kept = 0
    for i in range(n):
        if not inside[i]:
            px[kept], py[kept], pc[kept] = px[i], py[i], pc[i]
            kept += 1
    return kept


#: Runs of this many points are insertion-sorted before merging.
_RUN = 16


@numba.njit(cache=True, inline="always")
def _before(ax: float, ay: float, bx: float, by: float) -> bool:
    """Whether (ax, ay) sorts strictly before (bx, by): x, then y."""
    return ax < bx or (ax == bx and ay < by)


@numba.njit(cache=True)
def _lex_sort(sx: np.ndarray, sy: np.ndarray, sc: np.ndarray, tx: np.ndarray, ty: np.ndarray, tc: np.ndarray,
              n: int) -> None:
    """Sort the points ``sx, sy, sc[:n]`` (x, y, column) in place by (x, y), stably (equal points keep their
    order): insertion sort of runs of ``_RUN``, then bottom-up merges through the scratch ``tx, ty, tc``."""
    for lo in range(0, n, _RUN):
        for i in range(lo + 1, min(lo + _RUN, n)):
            x, y, c = sx[i], sy[i], sc[i]
            j = i
            while j > lo and _before(x, y, sx[j - 1], sy[j - 1]):
                sx[j], sy[j], sc[j] = sx[j - 1], sy[j - 1], sc[j - 1]
                j -= 1
            sx[j], sy[j], sc[j] = x, y, c
    ax, ay, ac, bx, by, bc = sx, sy, sc, tx, ty, tc
    in_scratch = False
    width = _RUN
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i, j = lo, mid
            for k in range(lo, hi):
                if j < hi and (i >= mid or _before(ax[j], ay[j], ax[i], ay[i])):
                    bx[k], by[k], bc[k] = ax[j], ay[j], ac[j]
                    j += 1
                else:
                    bx[k], by[k], bc[k] = ax[i], ay[i], ac[i]
                    i += 1
        ax, ay, ac, bx, by, bc = bx, by, bc, ax, ay, ac
        in_scratch = not in_scratch
        width *= 2
    if in_scratch:
        sx[:n], sy[:n], sc[:n] = ax[:n], ay[:n], ac[:n]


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
def _simplify(sx: np.ndarray, sy: np.ndarray, st: np.ndarray, h: int, tie: float, prv: np.ndarray,
              nxt: np.ndarray) -> int:
    """Drop (in place, cyclically, until none is left) the vertices of the CCW polygon ``st[:h]`` that are no
    extreme point within ``tie`` (:func:`_straight`); returns the new count, 1 if two remain within ``tie``.

    Each pass visits the polygon from its first vertex on; a dropped vertex is unlinked (``prv``/``nxt``: scratch
    links of at least ``h`` entries) and the pass goes on with its successor.
    """
    if h > 2:
        # A vertex can only be dropped after one is dropped in the first pass: none is, typically.
        straight = _straight(sx[st[h - 1]], sy[st[h - 1]], sx[st[0]], sy[st[0]], sx[st[1]], sy[st[1]], tie)
        for i in range(1, h):
            u, v, w = st[i - 1], st[i], st[(i + 1) % h]
            straight = straight or _straight(sx[u], sy[u], sx[v], sy[v], sx[w], sy[w], tie)
        if not straight:
            return h
        for i in range(h):
            prv[i], nxt[i] = i - 1, i + 1
        prv[0], nxt[h - 1] = h - 1, 0
        head = 0
        changed = True
        while changed and h > 2:
            changed = False
            node = head
            for _ in range(h):  # every vertex present at the start of the pass, in order
                if h <= 2:
                    break
                u, v, w = st[prv[node]], st[node], st[nxt[node]]
                after = nxt[node]
                if _straight(sx[u], sy[u], sx[v], sy[v], sx[w], sy[w], tie):
                    nxt[prv[node]], prv[after] = after, prv[node]
                    if node == head:
                        head = after
                    h -= 1
                    changed = True
                node = after
        node = head
        for i in range(h):  # the remaining vertices (positions in st, increasing) back to the front
            prv[i] = st[node]
            node = nxt[node]
        st[:h] = prv[:h]
    if h == 2 and (sx[st[0]] - sx[st[1]]) ** 2 + (sy[st[0]] - sy[st[1]]) ** 2 <= tie * tie:
        h = 1
    return h


#: Relative margin on 2·``tie`` beyond which another hull vertex cannot be nearer to a point within ``tie`` of a
#: vertex (covers the rounding of the distance tests, a few eps).
_REACH = 1.0 + 1e-6


@numba.njit(cache=True)
def _near_vertices(sx: np.ndarray, n: int, s: int, k: int, tie: float, vid: np.ndarray, near: np.ndarray) -> int:
    """Sorted positions (into ``near``) of the hull vertices other than ``k`` (at sorted position ``s``) within
    2·``tie`` (times :data:`_REACH`) of it in x; returns their count. ``vid`` maps a sorted position to its vertex
    number, -1 for no vertex. Only these can be nearer than vertex ``k`` to a point within ``tie`` of it."""
    reach = 2.0 * tie * _REACH
    vx = sx[s]
    cnt = 0
    for step in (-1, 1):
        i = s + step
        while 0 <= i < n and abs(sx[i] - vx) <= reach:
            if vid[i] >= 0 and vid[i] != k:
                near[cnt] = i
                cnt += 1
            i += step
    return cnt


@numba.njit(cache=True)
def _representative(sx: np.ndarray, sy: np.ndarray, sc: np.ndarray, n: int, st: np.ndarray, k: int, tie: float,
                    vid: np.ndarray, near: np.ndarray) -> int:
    """Lowest column among the sorted points within ``tie`` of hull vertex ``k`` and strictly nearer to it than
    to any other hull vertex (``sx`` sorted ascending, so they are a contiguous run around it).

    A point within ``tie`` of vertex ``k`` is strictly nearer to it than to any vertex more than 2·``tie`` away,
    so only the vertices of :func:`_near_vertices` (found once, when first needed; ``near`` is scratch) are
    compared: the same result as comparing all, at O(1) per vertex on polygons with well separated vertices.
    """
    s = st[k]
    vx, vy = sx[s], sy[s]
    best = sc[s]
    n_near = -1
    for step in (-1, 1):
        j = s + step
        while 0 <= j < n and abs(sx[j] - vx) <= tie:
            if sc[j] < best:
                d2 = (sx[j] - vx) ** 2 + (sy[j] - vy) ** 2
                if d2 <= tie * tie:
                    nearest = True
                    if d2 > 0.0:  # an exact copy is nearest to its vertex: hull vertices are distinct
                        if n_near < 0:
                            n_near = _near_vertices(sx, n, s, k, tie, vid, near)
                        for o in range(n_near):
                            q = near[o]
                            if (sx[j] - sx[q]) ** 2 + (sy[j] - sy[q]) ** 2 <= d2:
                                nearest = False
                                break
                    if nearest:
                        best = sc[j]
            j += step
    return best


@numba.njit(cache=True)
def _hull_rows(xy: np.ndarray, mask: np.ndarray, tie: float, index: np.ndarray, count: np.ndarray) -> int:
    """Per row of ``xy (N, M, D >= 2)``: gather, prune, sort, chain, simplify, representatives; fills ``index`` and
    ``count``.

    All scratch is allocated once per call. Returns the first row with a non-finite masked point (nothing is valid
    then), else -1.
    """
    n_rows, m = mask.shape
    sx, sy, sc = np.empty(m), np.empty(m), np.empty(m, dtype=np.int64)
    tx, ty, tc = np.empty(m), np.empty(m), np.empty(m, dtype=np.int64)
    st = np.empty(2 * m + 1, dtype=np.int64)
    prv, nxt = np.empty(2 * m + 1, dtype=np.int64), np.empty(2 * m + 1, dtype=np.int64)
    edge, inside = np.empty((8, 5)), np.empty(m, dtype=np.bool_)
    vid = np.full(m, -1, dtype=np.int64)  # sorted position -> hull vertex number (-1: none), reset after each row
    near = np.empty(m, dtype=np.int64)
    for r in range(n_rows):
        n = 0
        for j in range(m):
            if mask[r, j]:
                x, y = xy[r, j, 0], xy[r, j, 1]
                if not (np.isfinite(x) and np.isfinite(y)):
                    return r
                sx[n], sy[n], sc[n] = x, y, j
                n += 1
        if n == 0:
            count[r] = 0
            index[r, :] = 0
            continue
        if n > _PRUNE_MIN:
            n = _prune(sx, sy, sc, n, tie, edge, inside)
        _lex_sort(sx, sy, sc, tx, ty, tc, n)
        h = _simplify(sx, sy, st, _chain(sx, sy, n, st), tie, prv, nxt)
        apart = True  # no two points within tie in x: each vertex is its own representative
        for i in range(1, n):
            apart = apart and sx[i] - sx[i - 1] > tie
        if apart:
            for k in range(h):
                index[r, k] = sc[st[k]]
        else:
            for k in range(h):
                vid[st[k]] = k
            for k in range(h):
                index[r, k] = _representative(sx, sy, sc, n, st, k, tie, vid, near)
            for k in range(h):
                vid[st[k]] = -1
        index[r, h:] = index[r, 0]
        count[r] = h
    return -1


@numba.njit(parallel=True, cache=True)
def _hull_chunks(xy: np.ndarray, mask: np.ndarray, tie: float, index: np.ndarray, count: np.ndarray,
                 chunks: int) -> int:
    """:func:`_hull_rows` over ``chunks`` blocks of rows in parallel threads (:mod:`._parallel`)."""
    n_rows = mask.shape[0]
    if chunks == 1:
        return _hull_rows(xy, mask, tie, index, count)
    bad = np.full(chunks, -1, dtype=np.int64)
    for c in numba.prange(chunks):
        lo, hi = block(n_rows, chunks, c)
        b = _hull_rows(xy[lo:hi], mask[lo:hi], tie, index[lo:hi], count[lo:hi])
        if b >= 0:
            bad[c] = lo + b
    for c in range(chunks):
        if bad[c] >= 0:
            return bad[c]
    return -1
