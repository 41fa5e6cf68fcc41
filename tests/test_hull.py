"""Batched 2-D convex hulls (uamp_drake.actions._hull) against scipy / direct geometry."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from uamp_drake.actions._hull import hull_2d


def _same_ccw(mine, ref):
    if set(mine) != set(ref):
        return False
    k = list(mine).index(ref[0])
    return list(np.roll(mine, -k)) == list(ref)


def test_random_sets_match_scipy():
    rng = np.random.default_rng(0)
    n, m = 60, 200
    xy = rng.normal(size=(n, m, 2)) * 0.02
    t = np.linspace(0.0, 2.0 * np.pi, 49)[:-1]
    xy[:10, :48] = 0.01 * np.stack([np.cos(t), np.sin(t)], -1)  # dense round outlines with interior points
    xy[:10, 48:] = 0.005 * rng.uniform(-1, 1, size=(10, m - 48, 2))
    mask = rng.uniform(size=(n, m)) < 0.6
    mask[:10, :48] = True
    idx, count = hull_2d(xy, mask, 1e-12)
    for i in range(n):
        pts = np.flatnonzero(mask[i])
        assert _same_ccw(idx[i, : count[i]], pts[ConvexHull(xy[i, pts]).vertices]), i


def test_degenerate_sets():
    xy = np.zeros((5, 6, 2))
    mask = np.zeros((5, 6), dtype=bool)
    xy[0, :3] = [[0, 0], [1e-3, 1e-3], [2e-3, 2e-3]]  # collinear: its two ends
    mask[0, :3] = True
    mask[1, 4] = True  # a single point
    xy[3, :6] = [[0, 0], [0.01, 0], [0.01, 0.01], [0, 0.01], [0.005, 0], [0.01, 0.01]]  # collinear point, duplicate
    mask[3] = True
    xy[4, :4] = [[0, 0], [0.01, 0], [0.01, 0], [0, 0]]  # duplicated segment
    mask[4, :4] = True
    idx, count = hull_2d(xy, mask, 1e-12)
    assert count[0] == 2 and set(idx[0, :2]) == {0, 2}
    assert count[1] == 1 and idx[1, 0] == 4
    assert count[2] == 0  # empty row
    assert count[3] == 4 and _same_ccw(idx[3, :4], [0, 1, 2, 3])
    assert count[4] == 2 and {tuple(xy[4, j]) for j in idx[4, :2]} == {(0.0, 0.0), (0.01, 0.0)}


def test_degenerate_rows_among_large_sets():
    # Rows of a wide batch (the coarse pre-pruning path) with one point, two points, or all points coincident.
    rng = np.random.default_rng(1)
    xy = rng.normal(size=(4, 300, 2))
    mask = np.ones((4, 300), dtype=bool)
    mask[0] = False
    mask[0, 17] = True
    mask[1] = False
    mask[1, [3, 250]] = True
    xy[2] = 0.5
    idx, count = hull_2d(xy, mask, 1e-12)
    assert count[0] == 1 and idx[0, 0] == 17
    assert count[1] == 2 and set(idx[1, :2]) == {3, 250}
    assert count[2] == 1
    pts = np.arange(300)
    assert _same_ccw(idx[3, : count[3]], pts[ConvexHull(xy[3]).vertices])


def test_near_coincident_copies_keep_their_hull_vertex():
    """Two copies of each vertex of a 48-gon, ~2e-9 m apart (more than ``tie``): each copy turns by almost nothing
    with the other; the former simultaneous reflex pass dropped both (points 43 µm outside the hull)."""
    rng = np.random.default_rng(0)
    a = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    ring = 0.005 * np.stack([np.cos(a), np.sin(a)], axis=-1)
    pts = np.concatenate([ring, ring + 2e-9 * rng.normal(size=ring.shape), 0.004 * rng.uniform(-1, 1, (100, 2))])
    pts = np.stack([pts, pts @ np.array([[0.6, -0.8], [0.8, 0.6]])])
    tie = 2e-10
    idx, count = hull_2d(pts, np.ones(pts.shape[:2], dtype=bool), tie)
    for row in range(len(pts)):
        hull = pts[row, idx[row, : count[row]]]
        edge = np.roll(hull, -1, axis=0) - hull
        normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / np.linalg.norm(edge, axis=1)[:, None]
        outside = np.einsum("pkd,kd->pk", pts[row][:, None, :] - hull[None], normal).max(axis=1)
        assert outside.max() <= tie


def _max_outside(pts, hull):
    """Largest distance [m] of ``pts (P, 2)`` outside the CCW polygon ``hull (H >= 3, 2)``."""
    edge = np.roll(hull, -1, axis=0) - hull
    normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / np.linalg.norm(edge, axis=1)[:, None]
    return np.einsum("pkd,kd->pk", pts[:, None, :] - hull[None], normal).max(axis=1).max()


def test_rows_of_very_different_sizes_in_one_batch():
    # 0, 1, 2, 3 points, both sides of the pruning threshold, and dense rows, all in one (N, 400) batch.
    rng = np.random.default_rng(3)
    sizes = [0, 1, 2, 3, 5, 16, 17, 18, 40, 150, 399, 400]
    xy = rng.normal(size=(len(sizes), 400, 2)) * 0.03
    mask = np.zeros((len(sizes), 400), dtype=bool)
    for row, k in enumerate(sizes):
        mask[row, rng.choice(400, size=k, replace=False)] = True
    idx, count = hull_2d(xy, mask, 1e-12)
    assert idx.shape == (len(sizes), count.max()) and idx.dtype == np.int64
    assert count[:3].tolist() == [0, 1, 2]
    assert idx[0].tolist() == [0] * idx.shape[1]  # empty row: padded with 0
    assert idx[1, 0] == np.flatnonzero(mask[1])[0] and set(idx[2, :2]) == set(np.flatnonzero(mask[2]))
    for row in range(3, len(sizes)):
        pts = np.flatnonzero(mask[row])
        assert _same_ccw(idx[row, : count[row]], pts[ConvexHull(xy[row, pts]).vertices]), row
        assert (idx[row, count[row]:] == idx[row, 0]).all()  # padded with the row's first vertex


def test_starts_at_lexicographic_minimum_counter_clockwise():
    square = np.array([[[1.0, 1.0], [0.0, 1.0], [0.0, 0.0], [1.0, 0.0], [0.5, 0.5]]])
    idx, count = hull_2d(square, np.ones((1, 5), dtype=bool), 1e-12)
    assert count[0] == 4 and idx[0].tolist() == [2, 3, 0, 1]


def test_grid_with_exact_collinear_points_gives_its_corners():
    # A 7 x 5 integer grid, rotated by 90° steps only (exact): every edge point is collinear.
    g = np.stack(np.meshgrid(np.arange(7.0), np.arange(5.0), indexing="ij"), axis=-1).reshape(-1, 2) * 1e-3
    rng = np.random.default_rng(4)
    perm = rng.permutation(len(g))
    xy = np.stack([g[perm], g[perm][:, ::-1] * [-1.0, 1.0]])
    idx, count = hull_2d(xy, np.ones(xy.shape[:2], dtype=bool), 1e-12)
    assert count.tolist() == [4, 4]
    corners = {(0.0, 0.0), (6e-3, 0.0), (6e-3, 4e-3), (0.0, 4e-3)}
    assert {tuple(np.round(p, 12)) for p in xy[0, idx[0, :4]]} == corners
    assert {tuple(np.round(p, 12)) for p in xy[1, idx[1, :4]]} == {(-y, x) for x, y in corners}


def test_collinear_rows_give_their_two_extreme_points():
    rng = np.random.default_rng(5)
    n, m = 40, 60
    direction = rng.normal(size=(n, 2))
    direction[:4] = [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, -1e-14]]  # axis-aligned, diagonal, near-vertical
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    t = rng.uniform(-0.05, 0.05, size=(n, m))
    xy = rng.normal(size=(n, 1, 2)) * 0.1 + t[..., None] * direction[:, None, :]  # collinear up to rounding
    mask = rng.uniform(size=(n, m)) < 0.8
    idx, count = hull_2d(xy, mask, 1e-12)
    assert (count == 2).all()
    for row in range(n):
        tt = np.where(mask[row], t[row], np.nan)
        assert set(idx[row, :2]) == {np.nanargmin(tt), np.nanargmax(tt)}, row


def test_near_vertical_collinear_cluster_keeps_its_extremes():
    # Lexicographic order (x first) differs from the order along the line: the chains alone would keep the middle.
    xy = np.array([[[-1e-13, 0.5e-3], [0.0, 0.0], [1e-13, 1e-3], [0.5e-13, 0.7e-3]]])
    idx, count = hull_2d(xy, np.ones((1, 4), dtype=bool), 1e-12)
    assert count[0] == 2 and set(idx[0, :2]) == {1, 2}


def test_coincident_points_collapse_to_one_point():
    rng = np.random.default_rng(6)
    xy = np.full((3, 30, 2), 0.02)
    xy[1] += rng.normal(size=(30, 2)) * 1e-13  # all within tie = 1e-11 of one another
    mask = np.ones((3, 30), dtype=bool)
    mask[2, :7] = False
    idx, count = hull_2d(xy, mask, 1e-11)
    assert count.tolist() == [1, 1, 1] and idx[:, 0].tolist() == [0, 0, 7]  # the lowest existing column


def test_representative_is_the_lowest_coincident_column():
    # A pentagon, each vertex present 3 times (exact copies and copies 1e-13 m away, tie 1e-11) at random
    # columns, among interior points; the choice must not depend on the column order otherwise.
    rng = np.random.default_rng(7)
    a = np.linspace(0.0, 2.0 * np.pi, 5, endpoint=False)
    ring = 0.01 * np.stack([np.cos(a), np.sin(a)], axis=-1)
    pts = np.concatenate([ring, ring, ring + 1e-13 * rng.normal(size=ring.shape), 0.004 * rng.uniform(-1, 1, (40, 2))])
    vertex_of = np.concatenate([np.arange(5)] * 3 + [np.full(40, -1)])
    for trial in range(5):
        perm = rng.permutation(len(pts))
        xy = pts[perm][None]
        idx, count = hull_2d(xy, np.ones((1, len(pts)), dtype=bool), 1e-11)
        assert count[0] == 5
        expected = [np.flatnonzero(vertex_of[perm] == v).min() for v in range(5)]
        assert sorted(idx[0, :5]) == sorted(expected), trial
        again, _ = hull_2d(xy, np.ones((1, len(pts)), dtype=bool), 1e-11)
        assert (again == idx).all()


def test_copies_between_two_close_vertices_go_to_the_nearer_one():
    # A needle triangle whose short edge u-w is 1.75 tie long; points on that edge within tie of u and w represent
    # the strictly nearer vertex only (the midpoint neither), so no two hull vertices share a column. Binary
    # fractions of tie keep the distances exact.
    tie = 2.0**-30
    xy = np.array([[[0.0, 0.875], [0.0, 0.75], [0.0, 0.0], [0.0, 1.75], [2.0**20, 0.875], [0.0, 0.5]]]) * tie
    idx, count = hull_2d(xy, np.ones((1, 6), dtype=bool), tie)
    # u (col 2) -> col 1 (0.75 tie from u, 1.0 from w); w (col 3) keeps itself; the midpoint (col 0) is neither's.
    assert count[0] == 3 and _same_ccw(idx[0, :3], [1, 4, 3])


def test_equidistant_copy_between_diagonal_vertices_goes_to_neither():
    # The short edge u-w of a needle triangle runs diagonally (1.77 tie long, 1.25 tie apart in x and in y); its
    # midpoint (col 0) is within tie of both and equally near, so it represents neither, though u and w are not
    # neighbours in x. Binary fractions of tie keep the distances exact.
    tie = 2.0**-30
    xy = np.array([[[0.625, 0.625], [0.0, 0.0], [1.25, 1.25], [0.625 + 2.0**20, 0.625 - 2.0**20]]]) * tie
    idx, count = hull_2d(xy, np.ones((1, 4), dtype=bool), tie)
    assert count[0] == 3 and _same_ccw(idx[0, :3], [1, 3, 2])


def test_random_clusters_hull_contains_everything_within_tie():
    # Points snapped to a coarse lattice plus sub-tie jitter: many exact and near-exact copies and collinear runs.
    rng = np.random.default_rng(8)
    tie = 1e-10
    xy = np.round(rng.normal(size=(50, 120, 2)) * 4.0) * 1e-3 + rng.normal(size=(50, 120, 2)) * 1e-12
    mask = rng.uniform(size=(50, 120)) < 0.7
    idx, count = hull_2d(xy, mask, tie)
    for row in range(50):
        hull = xy[row, idx[row, : count[row]]]
        assert count[row] >= 3 and len(set(idx[row, : count[row]])) == count[row]
        assert _max_outside(xy[row][mask[row]], hull) <= 3 * tie
        prv, nxt = np.roll(hull, 1, axis=0), np.roll(hull, -1, axis=0)
        turn = (hull - prv)[:, 0] * (nxt - hull)[:, 1] - (hull - prv)[:, 1] * (nxt - hull)[:, 0]
        assert (turn / np.linalg.norm(nxt - prv, axis=1) > tie).all()  # strictly convex: extreme points only
        near = np.linalg.norm(xy[row][:, None] - hull[None], axis=-1) <= tie
        near &= mask[row][:, None]
        lowest = np.where(near, np.arange(120)[:, None], 10**9).min(axis=0)
        assert (idx[row, : count[row]] == lowest).all()  # well-separated vertices: the lowest coincident column


@pytest.mark.parametrize(
    ("xy", "mask", "tie", "match"),
    [
        (np.zeros((2, 3)), np.ones((2, 3), dtype=bool), 1e-9, "shape"),
        (np.zeros((2, 3, 1)), np.ones((2, 3), dtype=bool), 1e-9, "D >= 2"),
        (np.zeros((2, 3, 2)), np.ones((2, 4), dtype=bool), 1e-9, "mask must have shape"),
        (np.zeros((2, 3, 2)), np.ones((2, 3)), 1e-9, "boolean"),
        (np.zeros((2, 3, 2)), np.ones((2, 3), dtype=bool), -1.0, "tie"),
        (np.zeros((2, 3, 2)), np.ones((2, 3), dtype=bool), np.nan, "tie"),
        (np.zeros((2, 3, 2), dtype=complex), np.ones((2, 3), dtype=bool), 1e-9, "real"),
        (np.where(np.arange(12).reshape(2, 3, 2) == 7, np.nan, 0.0), np.ones((2, 3), dtype=bool), 1e-9, "row 1"),
    ],
)
def test_bad_input_is_rejected(xy, mask, tie, match):
    with pytest.raises(ValueError, match=match):
        hull_2d(xy, mask, tie)


def test_extra_coordinates_are_ignored():
    # 3-D points: the hull of their projection along z, the same as of their first two coordinates.
    rng = np.random.default_rng(5)
    xyz = rng.normal(size=(4, 30, 3))
    mask = rng.random((4, 30)) < 0.8
    for a, b in zip(hull_2d(xyz, mask, 1e-12), hull_2d(xyz[..., :2].copy(), mask, 1e-12), strict=True):
        np.testing.assert_array_equal(a, b)


def test_non_finite_points_outside_the_mask_are_ignored():
    xy = np.array([[[0.0, 0.0], [1.0, 0.0], [np.nan, np.inf], [0.0, 1.0]]])
    idx, count = hull_2d(xy, np.array([[True, True, False, True]]), 1e-12)
    assert count[0] == 3 and _same_ccw(idx[0], [0, 1, 3])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), min_size=1, max_size=40))
def test_lattice_points_match_scipy_with_lowest_column_copies(cells):
    # Small integer lattices: many exact copies and collinear runs. Vertices are compared as points (scipy keeps
    # an arbitrary copy); each must be the lowest column among its copies.
    pts = np.array(cells, dtype=float) * 1e-3
    idx, count = hull_2d(pts[None], np.ones((1, len(pts)), dtype=bool), 1e-12)
    mine = idx[0, : count[0]]
    unique = np.unique(pts, axis=0)
    first = {tuple(p): int(np.flatnonzero((pts == p).all(axis=1))[0]) for p in unique}
    assert all(first[tuple(pts[j])] == j for j in mine)
    if len(unique) == 1:
        assert count[0] == 1
        return
    centred = unique - unique.mean(axis=0)
    if np.linalg.matrix_rank(centred, tol=1e-9) < 2:  # collinear: the two ends along the line
        t = centred @ np.linalg.svd(centred)[2][0]
        assert count[0] == 2 and {tuple(pts[j]) for j in mine} == {tuple(unique[t.argmin()]), tuple(unique[t.argmax()])}
        return
    ref = unique[ConvexHull(unique).vertices]
    assert count[0] == len(ref) and _same_ccw([first[tuple(p)] for p in pts[mine]], [first[tuple(p)] for p in ref])
