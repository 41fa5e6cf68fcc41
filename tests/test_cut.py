"""Per-particle mesh cut (uamp_drake.actions._cut): hull-preserving reductions."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from uamp_drake import se3
from uamp_drake.actions import _cut
from uamp_drake.actions._cut import cut, edge_faces, flat_edges, mesh_edges, silhouette_candidates


def _mesh():
    # A non-convex part with internal features: an annulus (bore) with a box flange on one side.
    ring = trimesh.creation.annulus(r_min=0.006, r_max=0.015, height=0.01, sections=40)
    flange = trimesh.creation.box((0.03, 0.004, 0.02))
    flange.apply_translation((0.0, 0.017, 0.0))
    return trimesh.util.concatenate([ring, flange])


def _planes(rng, n):
    """Slab |y| <= 6 mm and z >= -2 mm in a frame G, for particle poses X_GO near a tilted mean."""
    mean = se3.make_pose(se3.rot_x(0.4) @ se3.rot_z(0.3), np.array([0.0, 0.002, 0.0]))
    xi = rng.normal(size=(n, 6)) * np.array([1e-3, 1e-3, 1e-3, 0.05, 0.05, 0.05])
    X_GO = se3.exp(xi) @ mean
    rot, t = X_GO[:, :3, :3], X_GO[:, :3, 3]
    planes = np.stack([
        np.concatenate([-rot[:, 1], (0.006 - t[:, 1])[:, None]], axis=1),
        np.concatenate([rot[:, 1], (0.006 + t[:, 1])[:, None]], axis=1),
        np.concatenate([rot[:, 2], (t[:, 2] + 0.002)[:, None]], axis=1),
    ], axis=1)  # fmt: skip
    return X_GO, planes


def test_edge_faces_of_a_box():
    box = trimesh.creation.box((1.0, 2.0, 3.0))
    edges = mesh_edges(box.faces)
    adj = edge_faces(box.faces, edges)
    assert len(edges) == 18 and np.all(adj >= 0) and np.all(adj[:, 0] != adj[:, 1])
    for (a, b), (f, g) in zip(edges, adj, strict=True):
        assert {a, b} <= set(box.faces[f]) and {a, b} <= set(box.faces[g])


def test_flat_edges_of_a_box_are_its_face_diagonals():
    box = trimesh.creation.box((1.0, 2.0, 3.0))
    edges = mesh_edges(box.faces)
    flat = flat_edges(box.vertices, box.faces, edges, edge_faces(box.faces, edges), 1e-12)
    length = np.linalg.norm(box.vertices[edges[:, 0]] - box.vertices[edges[:, 1]], axis=1)
    assert flat.sum() == 6
    assert np.all(np.isin(length[flat], [np.hypot(1, 2), np.hypot(1, 3), np.hypot(2, 3)]))
    # A bent face is not flat: lift one box corner out of its faces' planes by more than the tolerance.
    bent = box.vertices.copy()
    bent[0] += 1e-6
    assert flat_edges(bent, box.faces, edges, edge_faces(box.faces, edges), 1e-9).sum() < 6


def _same_hull(a, b):
    ha, hb = ConvexHull(a), ConvexHull(b)
    va, vb = a[ha.vertices], b[hb.vertices]
    return (abs(ha.volume - hb.volume) <= 1e-12 * ha.volume and len(va) == len(vb)
            and np.max(np.min(np.linalg.norm(va[:, None] - vb[None], axis=-1), axis=1)) < 1e-12)


def test_flat_edge_crossings_are_redundant_and_keep_the_hull():
    # Crossings on edges between coplanar triangles are redundant (left out with drop_redundant): the 3-D hull of
    # every particle's other points is unchanged, also where two planes meet exactly on such an edge (that corner
    # is kept: it is no crossing inside a segment).
    mesh = _mesh()
    edges = mesh_edges(mesh.faces)
    flat = flat_edges(mesh.vertices, mesh.faces, edges, edge_faces(mesh.faces, edges), 1e-12)
    assert flat.sum() > 0.2 * len(edges)
    X_GO, planes = _planes(np.random.default_rng(2), 30)
    full, mask_f, red_f = cut(mesh.vertices, edges, mesh.faces, planes)
    flagged, mask_r, red_r = cut(mesh.vertices, edges, mesh.faces, planes, flat=flat)
    lean, mask_l, _ = cut(mesh.vertices, edges, mesh.faces, planes, flat=flat, drop_redundant=True)
    assert not red_f.any() and np.array_equal(flagged[mask_r], full[mask_f])
    assert mask_l.sum() == (mask_r & ~red_r).sum() < 0.9 * mask_f.sum()
    for i in range(len(planes)):
        assert _same_hull(full[i][mask_f[i]], flagged[i][mask_r[i] & ~red_r[i]])
        assert _same_hull(full[i][mask_f[i]], lean[i][mask_l[i]])
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    edges = mesh_edges(box.faces)
    flat = flat_edges(box.vertices, box.faces, edges, edge_faces(box.faces, edges), 1e-12)
    for a, b in edges[flat]:
        u, v = box.vertices[a], box.vertices[b]
        w = np.flatnonzero(u != v)  # the two axes the diagonal spans; it lies in a face normal to the third
        s = np.sign((v - u)[w[1]] / (v - u)[w[0]])
        n_p, n_q = np.zeros(3), np.zeros(3)
        n_p[w[0]], n_q[w[1]] = 1.0, 1.0
        mid = 0.5 * (u + v) + 0.3 * (v - u)  # a point of the diagonal
        # Plane p: coordinate w0 >= mid's; plane q: coordinate w1 on the side the diagonal leaves it for.
        planes = np.array([[[*n_p, -mid[w[0]]], [*(-s * n_q), s * mid[w[1]]]]])
        full, mask_f = cut(box.vertices, edges, box.faces, planes)[:2]
        lean, mask_l = cut(box.vertices, edges, box.faces, planes, flat=flat, drop_redundant=True)[:2]
        assert _same_hull(full[0][mask_f[0]], lean[0][mask_l[0]])


def test_outline_pruning_keeps_the_projected_hull():
    # Projection along x_G (the planes' common direction): skipping what projects inside the silhouette must not
    # change the 2-D hull of any particle's cut.
    mesh = _mesh()
    rng = np.random.default_rng(0)
    X_GO, planes = _planes(rng, 20)
    edges = mesh_edges(mesh.faces)
    view_O = X_GO[:, 0, :3]  # gripper x in the object frame
    keep_v, keep_e = silhouette_candidates(mesh.vertices, edges, mesh.faces, edge_faces(mesh.faces, edges), view_O)
    assert keep_e.mean() < 0.9  # something is skipped
    parallel = np.array([True, True, False])
    full, mask_f = cut(mesh.vertices, edges, mesh.faces, planes)[:2]
    pruned, mask_p = cut(mesh.vertices, edges, mesh.faces, planes, (keep_v, keep_e, parallel))[:2]
    assert mask_p.sum() < mask_f.sum()
    for i in range(len(X_GO)):
        a = (full[i][mask_f[i]] @ X_GO[i, :3, :3].T + X_GO[i, :3, 3])[:, 1:]
        b = (pruned[i][mask_p[i]] @ X_GO[i, :3, :3].T + X_GO[i, :3, 3])[:, 1:]
        ha, hb = a[ConvexHull(a).vertices], b[ConvexHull(b).vertices]
        assert len(ha) == len(hb)
        assert np.max(np.min(np.linalg.norm(ha[:, None] - hb[None], axis=-1), axis=1)) < 1e-12


def test_cut_hull_matches_a_dense_reference():
    # The 3-D hull of the cut points equals that of the mesh clipped by the planes (trimesh slice_plane).
    mesh = _mesh()
    X_GO, planes = _planes(np.random.default_rng(1), 5)
    pts, mask = cut(mesh.vertices, mesh_edges(mesh.faces), mesh.faces, planes)[:2]
    for i in range(len(X_GO)):
        v, f = mesh.vertices, mesh.faces
        for p in planes[i]:
            v, f = trimesh.intersections.slice_faces_plane(v, f, p[:3], -p[:3] * p[3])[:2]
        ref = ConvexHull(v[np.unique(f)])
        mine = ConvexHull(pts[i][mask[i]])
        assert abs(ref.volume - mine.volume) < 1e-12 * max(ref.volume, 1e-12) + 1e-15


def test_cut_with_a_plane_common_to_every_particle_matches_a_dense_reference():
    # Plane 2 the same for every particle: its crossings inside the slab for every particle are computed once, as
    # part of the core; the 3-D hull of each row is still that of the clipped mesh, with and without a view.
    mesh = _mesh()
    X_GO, planes = _planes(np.random.default_rng(5), 12)
    planes[:, 2] = planes[0, 2]
    assert _cut._common_planes(planes).tolist() == [False, False, True]
    edges = mesh_edges(mesh.faces)
    for view in (None, X_GO[0, 0, :3]):
        pts, mask, red = cut(mesh.vertices, edges, mesh.faces, planes, view=view, tie=1e-10)
        shared = np.all(pts[:, :10] == pts[:1, :10], axis=(0, 2))  # the core comes first, the same in every row
        assert shared.all()
        for i in range(len(planes)):
            v, f = mesh.vertices, mesh.faces
            for p in planes[i]:
                v, f = trimesh.intersections.slice_faces_plane(v, f, p[:3], -p[:3] * p[3])[:2]
            ref = ConvexHull(v[np.unique(f)])
            assert abs(ref.volume - ConvexHull(pts[i][mask[i]]).volume) < 1e-12 * ref.volume


@pytest.mark.parametrize("name", ["base", "panel_bearing", "motor", "bearing", "shaft"])
def test_pruned_cut_gives_the_same_grasp_and_push_as_the_unpruned_path(name, monkeypatch):
    """The core-hull reduction and the skipping of deep material (bounding-box pre-filter, per-plane triangle
    candidates) leave every grasp and push outcome unchanged: same reasons, poses within 1e-9, on random
    particles of a noisy belief (the unpruned reference keeps every vertex inside the region for every particle)."""
    from uamp_drake.actions import _geometry as geo
    from uamp_drake.actions.grasp import grasp_poses
    from uamp_drake.actions.push import push_poses
    from uamp_drake.belief import PoseBelief
    from uamp_drake.benchmarks.actions import scenes
    from uamp_drake.gripper import GripperModel
    from uamp_drake.parts import get_part

    part = get_part(name)
    geom = geo.part_geometry(part)
    tol = geo.Tolerances.for_size(geom.size)
    pruned = _cut._reduce_core
    for action, poses in (("grasp", grasp_poses), ("push", push_poses)):
        _, belief, X_WG, _ = scenes(part)[action]
        X_GO = PoseBelief(belief.mean, 4.0 * belief.cov + 1e-10 * np.eye(6), "G").sample(
            60, np.random.default_rng(1))
        monkeypatch.setattr(_cut, "_reduce_core", pruned)
        out, reasons, _ = poses(geom, X_WG, X_GO, GripperModel(), tol)
        monkeypatch.setattr(_cut, "_reduce_core", lambda v, core: (core, np.zeros(len(v), dtype=bool)))
        ref, ref_reasons, _ = poses(geom, X_WG, X_GO, GripperModel(), tol)
        assert list(reasons) == list(ref_reasons), action
        assert np.max(np.abs(out - ref)) <= 1e-9, action


def _tetrahedron():
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return v, f


def _convex_cut_volume(vertices, planes_i):
    """Volume of conv(vertices) ∩ {n·v + d >= 0}, by half-space intersection (an independent reference for a
    convex mesh)."""
    from scipy.spatial import HalfspaceIntersection

    hull = ConvexHull(vertices)
    halfspaces = np.vstack([hull.equations, np.hstack([-planes_i[:, :3], -planes_i[:, 3:]])])
    # An interior point: the Chebyshev centre by a tiny LP.
    from scipy.optimize import linprog

    norm = np.linalg.norm(halfspaces[:, :3], axis=1)
    res = linprog([0, 0, 0, -1], A_ub=np.hstack([halfspaces[:, :3], norm[:, None]]), b_ub=-halfspaces[:, 3],
                  bounds=[(None, None)] * 3 + [(0, None)])
    assert res.status == 0 and res.x[3] > 1e-6
    return ConvexHull(HalfspaceIntersection(halfspaces, res.x[:3]).intersections).volume


def test_planes_through_vertices_exactly():
    # Plane p passes exactly through vertex A = 0 (x - y + z/2 >= 0), with B and C on either side: the corner of
    # the cut on face ABC lies inside that triangle, on the segment from A to the crossing of BC.
    v, f = _tetrahedron()
    planes = np.array([[[1.0, -1.0, 0.5, 0.0], [-1.0, -1.0, 0.0, 0.3]]])
    planes[..., :3] /= np.linalg.norm(planes[..., :3], axis=-1, keepdims=True)
    planes[0, 1, 3] = 0.3 / np.sqrt(2.0)
    pts, mask = cut(v, mesh_edges(f), f, planes)[:2]
    got = pts[0][mask[0]]
    assert np.min(np.linalg.norm(got - [0.15, 0.15, 0.0], axis=1)) < 1e-12  # the corner on face ABC
    assert abs(ConvexHull(got).volume - _convex_cut_volume(v, planes[0])) < 1e-12
    # Box with axis-aligned planes through its vertices and edges: the cut is the box itself, or half of it.
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    edges = mesh_edges(box.faces)
    on_faces = np.array([[[1.0, 0.0, 0.0, 1.0], [0.0, 0.0, -1.0, 1.0]], [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.0]]])
    pts, mask = cut(box.vertices, edges, box.faces, on_faces)[:2]
    assert abs(ConvexHull(pts[0][mask[0]]).volume - 8.0) < 1e-12
    assert abs(ConvexHull(pts[1][mask[1]]).volume - 4.0) < 1e-12


def test_empty_cut_and_particles_with_different_counts():
    mesh = _mesh()
    edges = mesh_edges(mesh.faces)
    _, planes = _planes(np.random.default_rng(2), 6)
    planes[2, 0, 3] = -1.0  # particle 2: a half-space 1 m beyond the part, nothing inside
    planes[4, 2, 3] += 0.006  # particle 4: a deeper slab than the others
    pts, mask = cut(mesh.vertices, edges, mesh.faces, planes)[:2]
    counts = mask.sum(axis=1)
    assert counts[2] == 0 and len(set(counts.tolist())) > 2
    assert np.array_equal(mask, np.arange(mask.shape[1])[None] < counts[:, None])  # gathered to the front
    assert mask.shape[1] == counts.max() and np.all(pts[~mask] == 0.0)
    # Rows do not depend on the other particles' order, and the output is deterministic.
    perm = np.array([5, 3, 0, 2, 4, 1])
    pts_p, mask_p = cut(mesh.vertices, edges, mesh.faces, planes[perm])[:2]
    assert np.array_equal(mask_p, mask[perm]) and np.array_equal(pts_p, pts[perm])
    again, mask_again = cut(mesh.vertices, edges, mesh.faces, planes)[:2]
    assert np.array_equal(again, pts) and np.array_equal(mask_again, mask)
    # Each particle alone gives a point set with the same hull.
    for i in np.flatnonzero(counts):
        alone, m = cut(mesh.vertices, edges, mesh.faces, planes[i : i + 1])[:2]
        assert abs(ConvexHull(alone[0][m[0]]).volume - ConvexHull(pts[i][mask[i]]).volume) < 1e-18
    # Every particle empty: one padded column, nothing set.
    pts, mask = cut(mesh.vertices, edges, mesh.faces, np.tile([[[0.0, 0.0, 1.0, -1.0]]], (3, 1, 1)))[:2]
    assert pts.shape == (3, 1, 3) and not mask.any()
    pts, mask = cut(mesh.vertices, edges, mesh.faces, np.zeros((0, 3, 4)))[:2]
    assert pts.shape == (0, 1, 3) and mask.shape == (0, 1)


def test_all_vertices_inside():
    # A region containing the whole part for every particle: the core is reduced to a superset of the hull
    # vertices (those strictly inside the polytope of its extreme points in 26 directions are dropped).
    mesh = _mesh()
    edges = mesh_edges(mesh.faces)
    far = np.tile([[[0.0, 0.0, 1.0, 1.0], [1.0, 0.0, 0.0, 1.0]]], (4, 1, 1))
    pts, mask = cut(mesh.vertices, edges, mesh.faces, far)[:2]
    hull_points = {tuple(p) for p in mesh.vertices[ConvexHull(mesh.vertices).vertices]}
    for i in range(4):
        kept = pts[i][mask[i]]
        assert hull_points <= {tuple(p) for p in kept}
        assert len(kept) < len(mesh.vertices)
        assert abs(ConvexHull(kept).volume - ConvexHull(mesh.vertices).volume) < 1e-18
    # One particle with everything inside among particles that cut: its hull is the part's hull.
    _, planes = _planes(np.random.default_rng(3), 5)
    planes[1] = [[0.0, 0.0, 1.0, 1.0]] * 3
    pts, mask = cut(mesh.vertices, edges, mesh.faces, planes)[:2]
    assert abs(ConvexHull(pts[1][mask[1]]).volume - ConvexHull(mesh.vertices).volume) < 1e-18
    assert all(ConvexHull(pts[i][mask[i]]).volume < 0.9 * ConvexHull(mesh.vertices).volume for i in (0, 2, 3, 4))


def test_bad_input_is_named():
    v, f = _tetrahedron()
    e = mesh_edges(f)
    planes = np.zeros((2, 1, 4))
    planes[..., 2] = 1.0
    with pytest.raises(ValueError, match="planes"):
        cut(v, e, f, planes[..., :3])
    with pytest.raises(ValueError, match="vertices"):
        cut(v[:, :2], e, f, planes)
    with pytest.raises(ValueError, match="faces"):
        cut(v, e, f + 1, planes)
    with pytest.raises(ValueError, match="edges"):
        cut(v, e.astype(float), f, planes)
    with pytest.raises(ValueError, match="finite"):
        cut(v, e, f, np.full((2, 1, 4), np.nan))
    with pytest.raises(ValueError, match="edge_keep"):
        cut(v, e, f, planes, (np.ones(4, bool), np.ones(3, bool), np.zeros(1, bool)))
    with pytest.raises(ValueError, match="at most 21 planes"):
        cut(v, e, f, np.tile(planes[:, :1], (1, 22, 1)))


def test_one_plane_and_no_plane():
    # No corners without a pair of planes; without planes everything is inside.
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    edges = mesh_edges(box.faces)
    pts, mask = cut(box.vertices, edges, box.faces, np.array([[[0.0, 0.0, 1.0, 0.5]], [[0.0, 0.0, -1.0, 0.0]]]))[:2]
    assert [ConvexHull(pts[i][mask[i]]).volume for i in range(2)] == pytest.approx([6.0, 4.0], abs=1e-12)
    pts, mask = cut(box.vertices, edges, box.faces, np.zeros((2, 0, 4)))[:2]
    assert mask.all() and abs(ConvexHull(pts[0]).volume - 8.0) < 1e-12


@pytest.mark.parametrize("chunks", [1, 3])
@pytest.mark.parametrize("spread", [0.0, 1e-3, 0.05, 1.0])
def test_distance_ranges_settle_the_same_sides_as_the_exact_range(spread, chunks):
    # The bounded shortcut of _distance_ranges must classify every (plane, vertex) like the exact min/max over the
    # particles against 0 and -1e-12 m, including vertices lying exactly on a plane, whether the particles are
    # taken in one block or in three (threads).
    from uamp_drake.actions._cut import _INSIDE_EPS, _distance_ranges

    mesh = _mesh()
    rng = np.random.default_rng(4)
    _, planes = _planes(rng, 40)
    planes[:, :, :3] += spread * rng.normal(size=planes[:, :, :3].shape)
    planes[:, :, :3] /= np.linalg.norm(planes[:, :, :3], axis=-1, keepdims=True)
    v = mesh.vertices
    planes[:, 0, 3] = -planes[:, 0, :3] @ v[7]  # plane 0 through vertex 7 for every particle
    dmin, dmax = _distance_ranges(v, planes, chunks)
    # Same operations in the same order as the kernel, so that the signs of exact zeros agree bit for bit.
    dist = planes[..., 0:1] * v[:, 0] + planes[..., 1:2] * v[:, 1] + planes[..., 2:3] * v[:, 2] + planes[..., 3:4]
    lo, hi = dist.min(axis=0), dist.max(axis=0)
    for t in (0.0, -_INSIDE_EPS):
        assert np.array_equal(dmin < t, lo < t) and np.array_equal(dmin >= t, lo >= t)
        assert np.array_equal(dmax > t, hi > t) and np.array_equal(dmax >= t, hi >= t)
    exact = (dmin != dmax) | (lo == hi)
    assert np.array_equal(dmin[exact], lo[exact]) and np.array_equal(dmax[exact], hi[exact])


def test_twins_of_a_box_seen_along_an_edge():
    # A box seen along z, cut by z >= -0.2 and x >= -0.4: the crossings of the two vertical edges at x = 0.5 with
    # z = -0.2 repeat the top vertices above them (lower columns). Other repeated projections (crossings of the
    # x = -0.4 plane, corners) are not looked for; a twin always repeats an earlier point.
    box = trimesh.creation.box((1.0, 2.0, 1.0))
    edges = mesh_edges(box.faces)
    planes = np.array([[[0.0, 0.0, 1.0, 0.2], [1.0, 0.0, 0.0, 0.4]]])
    out = cut(box.vertices, edges, box.faces, planes, view=np.array([0.0, 0.0, 2.0]))
    pts, twin = out.points[0][out.mask[0]], out.redundant[0][out.mask[0]]
    np.testing.assert_array_equal(pts[twin], [[0.5, -1.0, -0.2], [0.5, 1.0, -0.2]])
    xy = pts[:, :2]
    for k in np.flatnonzero(twin):
        assert np.any(np.all(xy[:k] == xy[k], axis=1))
    dropped = cut(box.vertices, edges, box.faces, planes, view=np.array([0.0, 0.0, 1.0]), drop_redundant=True)
    np.testing.assert_array_equal(dropped.points[0][dropped.mask[0]], pts[~twin])
    plain = cut(box.vertices, edges, box.faces, planes)
    assert not plain.redundant.any()
    np.testing.assert_array_equal(plain.points, out.points)
    with pytest.raises(ValueError, match="view"):
        cut(box.vertices, edges, box.faces, planes, view=np.zeros(3))
    with pytest.raises(ValueError, match="tie"):
        cut(box.vertices, edges, box.faces, planes, view=np.array([0.0, 0.0, 1.0]), tie=-1.0)


@pytest.mark.parametrize("name", ["idler_spacer", "bearing", "shaft", "panel_motor", "motor_pulley", "end_cap",
                                  "idler_pin"])
def test_redundant_points_change_no_projected_hull(name):
    """On the grasp and push scenes of ``uamp bench actions`` (parts resting on a face, yaw noise), leaving the
    redundant points (twins, inner line points) out of the projected hull gives the same hull vertices (same
    columns, same cyclic order)."""
    from uamp_drake.actions import _geometry as geo
    from uamp_drake.actions._hull import hull_2d
    from uamp_drake.actions.push import horizontal_frame, region_planes
    from uamp_drake.benchmarks.actions import scenes
    from uamp_drake.gripper import GripperModel
    from uamp_drake.parts import get_part

    part = get_part(name)
    geom = geo.part_geometry(part)
    tie = geo.Tolerances.for_size(geom.size).tie
    g = GripperModel()
    regions = {"grasp": (1, [(0, g.x_min, g.reach), (2, -g.half_width, g.half_width)]),
               "push": (2, [(0, g.x_min, g.reach), (1, -g.pad_thickness, g.pad_thickness)])}
    n_redundant = 0
    for action, (axis, bounds) in regions.items():
        _, belief, X_WG, _ = scenes(part)[action]
        X_GO = belief.sample(40, np.random.default_rng(2))
        C = horizontal_frame(X_WG, axis) @ X_GO
        view = geo.common_row(C, 2)
        assert view is not None
        out = cut(*geom.cut_mesh, region_planes(X_GO, bounds), view=view, tie=tie)
        n_redundant += out.redundant.sum()
        u = geo.transform_points(C, out.points)
        full = hull_2d(u, out.mask, tie)
        reduced = hull_2d(u, out.mask & ~out.redundant, tie)
        np.testing.assert_array_equal(full[1], reduced[1])
        for a, b, h in zip(full[0], reduced[0], full[1], strict=True):
            # The same cycle; it may start elsewhere (a redundant point can be the lexicographically smallest
            # one by a rounding error, and its vertex the first).
            a, b = list(a[:h]), list(b[:h])
            assert a == b[b.index(a[0]):] + b[: b.index(a[0])], action
    assert n_redundant > 0


def test_inner_points_of_a_line_plane():
    # A subdivided box seen along z, cut by the vertical plane x >= -0.4: its crossings project onto the line
    # x = -0.4, y in [-1, 1]; with a tie, those farther than 2·tie from both ends are flagged too (besides the
    # twins, which are flagged without a tie, and the core points inside the core's projected hull).
    box = trimesh.creation.box((1.0, 2.0, 1.0)).subdivide().subdivide()
    edges = mesh_edges(box.faces)
    planes = np.array([[[1.0, 0.0, 0.0, 0.4]]])
    view = np.array([0.0, 0.0, 1.0])
    with_tie = cut(box.vertices, edges, box.faces, planes, view=view, tie=1e-9)
    twins_only = cut(box.vertices, edges, box.faces, planes, view=view)
    np.testing.assert_array_equal(with_tie.points, twins_only.points)
    m = with_tie.mask[0]
    pts, red, twin = with_tie.points[0][m], with_tie.redundant[0][m], twins_only.redundant[0][m]
    on_line = np.abs(pts[:, 0] + 0.4) < 1e-12
    inner = on_line & (np.abs(np.abs(pts[:, 1]) - 1.0) > 1e-6)
    assert inner.sum() > 5 and np.all(red[inner]) and np.all(red[twin])
    # Every other flagged point (inner line or core points) is farther than the tie from every hull vertex, or a
    # copy of an earlier point's projection (a twin near an end of the line).
    from uamp_drake.actions._hull import hull_2d

    index, count = hull_2d(pts[None, :, :2], np.ones((1, len(pts)), dtype=bool), 1e-9)
    corners = pts[index[0, : count[0]], :2]
    gap = np.min(np.linalg.norm(pts[:, None, :2] - corners[None], axis=-1), axis=1)
    for k in np.flatnonzero(red & ~twin):
        copy = np.any(np.linalg.norm(pts[:k, :2] - pts[k, :2], axis=1) <= 1e-12)
        assert gap[k] > 1e-9 or copy
    dropped = cut(box.vertices, edges, box.faces, planes, view=view, tie=1e-9, drop_redundant=True)
    np.testing.assert_array_equal(dropped.points[0][dropped.mask[0]], pts[~red])


def test_inner_points_of_projected_edges():
    # An upright 16-sided prism seen along z, cut by z <= 0.3: the bottom ring is inside, the top ring (same
    # projections) outside. The crossings of the vertical edges repeat ring vertices (twins, flagged without a
    # tie); those of the side faces' diagonals project inside the ring's edges, and with a tie they are flagged
    # too. Either way the projected hull is the bottom ring's.
    prism = trimesh.creation.cylinder(radius=0.01, height=0.02, sections=16)
    edges = mesh_edges(prism.faces)
    planes = np.array([[[0.0, 0.0, -1.0, 0.003]]])
    view = np.array([0.0, 0.0, 1.0])
    twins_only = cut(prism.vertices, edges, prism.faces, planes, view=view)
    with_tie = cut(prism.vertices, edges, prism.faces, planes, view=view, tie=1e-10)
    np.testing.assert_array_equal(with_tie.points, twins_only.points)
    m = with_tie.mask[0]
    pts, red, twin = with_tie.points[0][m], with_tie.redundant[0][m], twins_only.redundant[0][m]
    crossing = np.abs(pts[:, 2] - 0.003) < 1e-12
    radius = np.linalg.norm(pts[:, :2], axis=1)
    on_ring = np.abs(radius - 0.01) < 1e-12
    assert crossing.sum() == 32 and np.all(twin == (crossing & on_ring))
    # Also flagged: the 16 diagonal crossings (inside the ring's edges), and the bottom face's centre (an inner
    # core point).
    assert np.all(red == (crossing | (radius < 1e-12)))
    assert np.all(radius[crossing & ~on_ring] < 0.01 * (1.0 - 1e-3))  # strictly inside the ring
    from uamp_drake.actions._hull import hull_2d

    full = hull_2d(pts[None], np.ones((1, len(pts)), dtype=bool), 1e-10)
    reduced = hull_2d(pts[None], ~red[None], 1e-10)
    assert full[1][0] == reduced[1][0] == 16
    np.testing.assert_array_equal(full[0], reduced[0])
    assert np.all(np.abs(pts[full[0][0], 2] + 0.01) < 1e-12)  # bottom ring vertices
    dropped = cut(prism.vertices, edges, prism.faces, planes, view=view, tie=1e-10, drop_redundant=True)
    np.testing.assert_array_equal(dropped.points[0][dropped.mask[0]], pts[~red])


def test_depth_inside_the_core_polygon():
    # The core: the corners of a 2 x 2 square (z = 0 and z = 1, seen along z). The depth is the distance to the
    # nearest side inside, negative outside, and -inf without a polygon (too few points).
    square = np.array([[x, y, z] for z in (0.0, 1.0) for x in (-1.0, 1.0) for y in (-1.0, 1.0)])
    view = np.array([0.0, 0.0, 1.0])
    lines = _cut._core_lines(square, view, 1e-9)
    assert lines.shape == (4, 3)
    probe = np.array([[0.0, 0.0, 5.0], [0.5, -0.2, 0.0], [0.9, 0.9, -3.0], [1.5, 0.0, 0.0], [1.0, 1.0, 0.0]])
    np.testing.assert_allclose(_cut._depths(probe, view, lines), [1.0, 0.5, 0.1, -0.5, 0.0], atol=1e-15)
    assert np.all(_cut._depths(probe, view, np.empty((0, 3))) == -np.inf)


def test_core_reduction_keeps_every_hull_vertex_and_marks_only_interior_points():
    # Random clouds (round, flat and elongated): the kept core contains every vertex of its hull; the vertices
    # marked deep are strictly inside that hull; a flat core (no interior) marks nothing.
    rng = np.random.default_rng(7)
    for scale in ([1.0, 1.0, 1.0], [1.0, 1.0, 1e-3], [5.0, 0.2, 0.2], [1.0, 1.0, 0.0]):
        v = rng.normal(size=(300, 3)) * scale * 0.01
        core = np.arange(0, 300, 2)
        kept, deep = _cut._reduce_core(v, core)
        assert set(kept) <= set(core) and not deep[kept].any()
        if scale[2] == 0.0:
            assert not deep.any() and len(kept) == len(core)
            continue
        hull = ConvexHull(v[core])
        assert set(core[hull.vertices]) <= set(kept)
        assert len(kept) < len(core) and deep.any()
        assert np.all(v[deep] @ hull.equations[:, :3].T + hull.equations[:, 3] < 0.0)


def test_transform_batch_matches_the_matrix_product_and_names_bad_shapes():
    # The compiled per-row transform of the cut points equals p @ Rᵀ + t to rounding, for every row.
    from uamp_drake.actions import _geometry as geo

    rng = np.random.default_rng(4)
    X = np.stack([se3.make_pose(se3.so3_exp(rng.normal(size=3)), rng.normal(size=3)) for _ in range(7)])
    p = rng.normal(size=(7, 11, 3))
    out = geo.transform_batch(X, p)
    ref = np.einsum("nij,nkj->nki", X[:, :3, :3], p) + X[:, None, :3, 3]
    assert out.shape == (7, 11, 3) and out.flags.c_contiguous
    assert np.max(np.abs(out - ref)) < 1e-14
    with pytest.raises(ValueError, match="p \\(N, K, 3\\)"):
        geo.transform_batch(X, p[:3])


def test_frame_change_and_final_composition_match_the_matrix_products():
    # in_frame is G @ X per row; moved_rows is G⁻¹ · motion[slot] · C per row, or the given pose where failed.
    from uamp_drake.actions import _geometry as geo

    rng = np.random.default_rng(5)

    def poses(n):
        return np.stack([se3.make_pose(se3.so3_exp(rng.normal(size=3)), rng.normal(size=3)) for _ in range(n)])

    G, X_GO, motion = poses(1)[0], poses(6), poses(12).reshape(6, 2, 4, 4)
    C = geo.in_frame(G, X_GO)
    assert C.flags.c_contiguous and np.max(np.abs(C - G @ X_GO)) < 1e-14
    slot = np.array([0, 1, 1, 0, 1, 0])
    failed = np.array([False, False, True, False, False, True])
    out = geo.moved_rows(G, motion, slot, C, X_GO, failed)
    ref = np.linalg.inv(G) @ motion[np.arange(6), slot] @ C
    assert np.max(np.abs(out[~failed] - ref[~failed])) < 1e-13
    assert np.array_equal(out[failed], X_GO[failed])
