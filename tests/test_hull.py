"""Batched 2-D convex hulls and caliper chains (uamp_drake.actions._hull) against scipy / direct geometry."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from uamp_drake.actions._hull import caliper_chain, compact, hull_2d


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


def test_compact_gathers_rows():
    mask = np.array([[False, True, True], [False, False, False], [True, False, True]])
    idx, valid = compact(mask)
    assert idx.tolist() == [[1, 2], [0, 0], [0, 2]] and valid.tolist() == [[True, True], [False, False], [True, True]]


def test_caliper_chain_angles_turn_once_around_a_square():
    # Unit square (CCW from the lower left); the left pad starts at the lower-left corner and walks clockwise
    # (fd = +1): edges become flat on the pad after 0, π/2, π, 3π/2.
    square = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    pos, nxt, alpha, valid = caliper_chain(square, np.array([4]), np.array([0]), np.array([1.0]), 1.0)
    assert valid.all() and pos[0].tolist() == [0, 3, 2, 1] and nxt[0].tolist() == [3, 2, 1, 0]
    assert np.allclose(alpha[0], [0.0, np.pi / 2, np.pi, 3 * np.pi / 2])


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


@pytest.mark.xfail(strict=True, reason="known bug: the reflex pass drops both near-coincident copies of a hull vertex "
                   "at once (each turns by ~0 with the other); a neighbour-safe pass is not yet fast enough")
def test_near_coincident_copies_keep_their_hull_vertex():
    """Two copies of each vertex of a 48-gon, ~2e-9 m apart (more than ``tie``): each copy turns by almost nothing
    with the other; dropping both in the same pass lost hull vertices (points 43 µm outside the hull)."""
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
