"""Physics cross-check of Place / Grasp / Push against Drake (issue 3, evidence item 2).

Tolerances and why (measured values in brackets, see also ``uamp bench physics``):
* Frictionless drop (μ = 0): the quasi-static model is exact for the resting face, the rotation and the CoG
  (without friction no horizontal force acts on the part), so a box must land on the predicted face with
  rotation error < 10 mrad [≤ 3 mrad] and CoG error < 0.2 mm [0.00 mm].
* Near-zero friction (μ = 0.02): the face and the tilt are still exact, but friction during the rocking after
  impact drifts the CoG and the yaw: CoG < 3 mm [≤ 0.4 mm on the plate face of an L-plate], tilt < 2 mrad
  [≈ 0], yaw not asserted tightly (rotation < 60 mrad) [≤ 4 mrad on the L-plate, up to 0.3 rad on a box
  dropped from a tilted corner].
* Grasp (μ = 0.02): rotation and closing-axis centring agree [< 1 mrad, 0.05 mm]; the CoG coordinate along
  the pads is where the model is wrong when the part is wider than the pads (the pad *edge* pushes along the
  part's face normal), so that component is only bounded by 8 mm [≤ 4 mm].
* Push (table μ = 0.3, pusher μ = 0.02): with friction the part turns towards flush *asymptotically* with the
  distance pushed, while the model assumes the turn completes; for the short (≈ 2 cm) planner push on a 3 cm
  box face the residual is up to 33 mrad, so rotation < 60 mrad [long edges of the panels: ≤ 0.1 mrad];
  lateral CoG drift < 2 mm [≤ 1.2 mm].
"""

from __future__ import annotations

import manifold3d as m3
import numpy as np
import pytest
import trimesh
from uamp_drake.systems import physics_check as pc

from uamp_drake import se3
from uamp_drake.actions import _geometry as geo
from uamp_drake.actions.place import place_poses
from uamp_drake.part import Part


def _box_part() -> Part:
    X_OG = se3.make_pose(se3.rot_y(np.pi / 2), np.zeros(3))  # top-down grasp at the centre, closing along y_O
    return Part.from_mesh(trimesh.creation.box((0.04, 0.03, 0.02)), units="m", name="box",
                          grasps={"top": X_OG})


def _l_plate() -> Part:
    """Plate 60 x 50 x 5 mm with a wall 60 x 5 x 20 mm along its y = 0 edge (metres)."""
    plate = m3.Manifold.cube((60.0, 50.0, 5.0))
    wall = m3.Manifold.cube((60.0, 5.0, 20.0))
    mesh = (plate + wall).to_mesh()
    tm = trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))
    return Part.from_mesh(tm, units="mm", name="l_plate")


def test_partner_friction_gives_the_pair_value():
    for mu in (0.0, 0.02, 0.3, 1.0):
        partner = pc.partner_friction(mu)
        assert 2 * partner * pc.PART_FRICTION / (partner + pc.PART_FRICTION) == pytest.approx(mu)
    with pytest.raises(pc.PhysicsCheckError, match="pair friction"):
        pc.partner_friction(-0.1)


def test_config_and_pose_validation():
    with pytest.raises(pc.PhysicsCheckError, match="time_step"):
        pc.PhysicsConfig(time_step=0.0)
    with pytest.raises(pc.PhysicsCheckError, match="approximation"):
        pc.PhysicsConfig(approximation="tamsi")
    scene = pc.PlaceScene(_box_part())
    with pytest.raises(pc.PhysicsCheckError, match="X_WO"):
        scene.run(np.eye(3))
    with pytest.raises(pc.PhysicsCheckError, match="rotation"):
        scene.run(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_split_pieces_of_l_plate_are_plate_and_wall():
    part = _l_plate()
    pieces = pc.split_pieces(part, 1, [0.0052])
    volumes = sorted(trimesh.convex.convex_hull(p).volume for p in pieces)
    # wall column 60 x 5.2 x 20 (0.2 mm of plate) and plate 60 x 44.8 x 5, in m^3
    assert volumes[0] == pytest.approx(60 * 5 * 20e-9 + 60 * 0.2 * 5e-9, rel=0.02)
    assert volumes[1] == pytest.approx(60 * 44.8 * 5e-9, rel=1e-6)
    hull_volume = trimesh.convex.convex_hull(part.hull_vertices).volume
    assert sum(volumes) < 0.8 * hull_volume  # the single hull would fill the L's corner
    with pytest.raises(pc.PhysicsCheckError, match="cuts"):
        pc.split_pieces(part, 1, [0.2])


def test_frictionless_drop_matches_place_model():
    part = _box_part()
    scene = pc.PlaceScene(part, pc.PhysicsConfig(mu_table=0.0, mu_pad=0.0))
    tol = geo.Tolerances.for_size(float(np.linalg.norm(part.extents)))
    rng = np.random.default_rng(0)
    for _ in range(3):
        X_WO = se3.exp(np.r_[0.0, 0.0, 0.1, rng.normal(0.0, 0.2, 3)])
        result = scene.run(X_WO, drop_height=0.0)
        pred, reason = place_poses(part.hull_vertices, part.cog, np.eye(4), X_WO[None], tolerances=tol)
        assert reason[0] == ""
        cmp = pc.compare_poses(part, pred[0], result.X_WO)
        assert cmp.same_face
        assert cmp.rotation_error < 10e-3
        assert cmp.position_error < 0.2e-3


def test_place_l_plate_with_near_zero_friction():
    part = _l_plate()
    records = pc.place_trials(part, 4, np.random.default_rng(1), tilt_std=0.1, n_faces=1)
    for r in records:
        assert r.model_reason == ""
        assert r.result.settled
        c = r.comparison
        assert c.same_face and c.tilt_error < 2e-3
        assert c.rotation_error < 60e-3
        assert c.position_error < 3e-3


def test_grasp_box_aligns_and_centres():
    part = _box_part()
    records = pc.grasp_trials(part, 3, np.random.default_rng(2), std_yaw=0.2, std_xy=0.003)
    for r in records:
        assert r.model_reason == "" and r.result.settled
        assert r.comparison.rotation_error < 5e-3
        assert abs(r.cog_error_G[1]) < 0.3e-3  # closing axis: centred between the pads
        assert abs(r.cog_error_G[2]) < 8e-3  # along the pads: known disagreement (pad edge contact)


def test_push_box_flush_with_pusher():
    part = _box_part()
    records = pc.push_trials(part, 3, np.random.default_rng(3), std_yaw=0.1, std_xy=0.002)
    for r in records:
        assert r.model_reason == "" and r.result.settled
        assert r.comparison.rotation_error < 60e-3
        assert abs(r.cog_error_G[1]) < 2e-3  # lateral drift, from table friction while the part turns
        assert abs(r.cog_error_G[2]) < 0.5e-3  # pushed edge flush with the pusher face
