"""Per-particle mesh cut (uamp_drake.actions._cut): hull-preserving reductions."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from uamp_drake import se3
from uamp_drake.actions._cut import cut_points, edge_faces, mesh_edges, silhouette_candidates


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
    full, mask_f = cut_points(mesh.vertices, edges, mesh.faces, planes)
    pruned, mask_p = cut_points(mesh.vertices, edges, mesh.faces, planes, (keep_v, keep_e, parallel))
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
    pts, mask = cut_points(mesh.vertices, mesh_edges(mesh.faces), mesh.faces, planes)
    for i in range(len(X_GO)):
        v, f = mesh.vertices, mesh.faces
        for p in planes[i]:
            v, f = trimesh.intersections.slice_faces_plane(v, f, p[:3], -p[:3] * p[3])[:2]
        ref = ConvexHull(v[np.unique(f)])
        mine = ConvexHull(pts[i][mask[i]])
        assert abs(ref.volume - mine.volume) < 1e-12 * max(ref.volume, 1e-12) + 1e-15


@pytest.mark.parametrize("name", ["base", "panel_bearing", "motor", "bearing", "shaft"])
def test_pruned_cut_gives_the_same_grasp_and_push_as_the_unpruned_path(name, monkeypatch):
    """The core-hull reduction and the skipping of deep material (bounding-box pre-filter, per-plane triangle
    candidates) leave every grasp and push outcome unchanged: same reasons, poses within 1e-9, on random
    particles of a noisy belief (the unpruned reference keeps every vertex inside the region for every particle)."""
    from uamp_drake.actions import _cut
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
    pruned = _cut._core_hull
    for action, poses in (("grasp", grasp_poses), ("push", push_poses)):
        _, belief, X_WG, _ = scenes(part)[action]
        X_GO = PoseBelief(belief.mean, 4.0 * belief.cov + 1e-10 * np.eye(6), "G").sample(
            60, np.random.default_rng(1))
        monkeypatch.setattr(_cut, "_core_hull", pruned)
        out, reasons, _ = poses(geom, X_WG, X_GO, GripperModel(), tol)
        monkeypatch.setattr(_cut, "_core_hull", lambda v, core: (core, np.zeros(len(v), dtype=bool)))
        ref, ref_reasons, _ = poses(geom, X_WG, X_GO, GripperModel(), tol)
        assert list(reasons) == list(ref_reasons), action
        assert np.max(np.abs(out - ref)) <= 1e-9, action
