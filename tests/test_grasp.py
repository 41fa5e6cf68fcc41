"""Grasp: behaviour of the flat-pad grasp model (paper §III-C-2), particle and linear modes."""

import numpy as np
import pytest
import trimesh

from uamp_drake import se3
from uamp_drake.actions._geometry import PartGeometry, Tolerances, part_geometry
from uamp_drake.actions.grasp import BALANCED_FIRST, CANNOT_GRASP, grasp_poses, grasp_update
from uamp_drake.actions.push import INVALID_TRANSFORM
from uamp_drake.belief import PoseBelief
from uamp_drake.gripper import GripperModel

R_TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # x_G down, y_G = +y_W closing


def box(extents=(0.04, 0.03, 0.02)):
    m = trimesh.creation.box(extents)
    return PartGeometry.from_arrays(m.vertices, m.center_mass, m.faces)


def grasp_scene(X_WO, cov_w, tip_z=0.015):
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([0.0, 0.0, tip_z]))
    return PoseBelief(X_WO, cov_w, "W").transformed(se3.inverse(X_WG), "G"), X_WG


@pytest.mark.parametrize("mode", ["particles", "linear"])
def test_box_with_yaw_noise_is_squared_and_centred(mode):
    X_WO = se3.xyzrpy_to_matrix(np.array([0.003, 0.002, 0.01, 0.0, 0.0, 0.05]))
    belief, X_WG = grasp_scene(X_WO, np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.1**2]))
    result = grasp_update(box(), belief, X_WG, mode=mode, rng=np.random.default_rng(0))
    assert result.valid
    std_g = np.sqrt(np.clip(np.diag(result.belief.cov), 0, None))
    # In G: y_G (closing) and every rotation collapse; x_G (height) is fixed by the support; z_G keeps 1 mm.
    assert std_g[1] < 1e-9 and np.all(std_g[3:] < 1e-9) and std_g[0] < 1e-9
    assert 7e-4 < std_g[2] < 1.5e-3
    world = result.belief.transformed(X_WG, "W")
    assert abs(world.mean[1, 3]) < 1e-9 and world.mean[2, 3] == pytest.approx(0.01, abs=1e-9)
    assert np.allclose(np.abs(world.mean[:3, :3]), np.eye(3), atol=1e-9)


def test_cut_respects_pad_width():
    # A long bar grasped across its end: only the 17 mm under the pads counts; the CoG keeps its position along
    # the pads, so the result is the same as for the full bar.
    X_WO = se3.xyzrpy_to_matrix(np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.0]))
    belief, X_WG = grasp_scene(X_WO, np.diag([1e-8, 1e-8, 0.0, 0.0, 0.0, 1e-4]))
    result = grasp_update(box((0.2, 0.03, 0.02)), belief, X_WG, mode="linear")
    assert result.valid and np.allclose(result.belief.mean, belief.mean, atol=1e-9)


def test_nothing_between_the_pads():
    X_WO = se3.xyzrpy_to_matrix(np.array([0.1, 0.0, 0.01, 0.0, 0.0, 0.0]))
    belief, X_WG = grasp_scene(X_WO, np.diag([1e-8, 1e-8, 0.0, 0.0, 0.0, 1e-4]))
    result = grasp_update(box(), belief, X_WG, rng=np.random.default_rng(0))
    assert result.failure_fraction == 1.0 and result.reasons == (CANNOT_GRASP,) and result.belief is None


def test_reference_reach_misses_a_thin_part():
    # A 5 mm plate with the tip at its mid-height: the released reference reach (-8.1 mm) sees nothing.
    X_WO = se3.make_pose(None, np.array([0.0, 0.0, 0.0025]))
    belief, X_WG = grasp_scene(X_WO, np.diag([1e-8, 1e-8, 0.0, 0.0, 0.0, 1e-4]), tip_z=0.0025)
    plate = box((0.04, 0.03, 0.005))
    assert grasp_update(plate, belief, X_WG, mode="linear").valid
    bad = grasp_update(plate, belief, X_WG, mode="linear", gripper=GripperModel.reference())
    assert bad.reasons == (CANNOT_GRASP,)


def test_too_wide_for_the_opening():
    X_WO = se3.make_pose(None, np.array([0.0, 0.0, 0.01]))
    belief, X_WG = grasp_scene(X_WO, np.diag([1e-8, 1e-8, 0.0, 0.0, 0.0, 1e-4]))
    result = grasp_update(box((0.04, 0.12, 0.02)), belief, X_WG, mode="linear")
    assert result.reasons == (CANNOT_GRASP,)


def test_closing_axis_must_be_horizontal():
    X_WO = se3.make_pose(None, np.array([0.0, 0.0, 0.01]))
    belief, X_WG = grasp_scene(X_WO, np.eye(6) * 1e-8)
    tilted = X_WG @ se3.make_pose(se3.rot_z(0.3), np.zeros(3))  # y_G tilts out of the horizontal
    belief = PoseBelief(se3.inverse(tilted) @ X_WG @ belief.mean, belief.cov, "G")
    result = grasp_update(box(), belief, tilted, rng=np.random.default_rng(0))
    assert result.reasons == (INVALID_TRANSFORM,) and result.failure_fraction == 1.0


def test_particles_and_linear_agree_for_small_noise():
    X_WO = se3.xyzrpy_to_matrix(np.array([0.002, 0.001, 0.01, 0.0, 0.0, 0.2]))
    belief, X_WG = grasp_scene(X_WO, np.diag([1e-8, 1e-8, 0.0, 0.0, 0.0, 1e-5]))
    lin = grasp_update(box(), belief, X_WG, mode="linear")
    par = grasp_update(box(), belief, X_WG, n_particles=300, rng=np.random.default_rng(2))
    assert np.allclose(lin.belief.mean, par.belief.mean, atol=1e-4)
    assert np.allclose(lin.belief.cov, par.belief.cov, atol=3e-8)


# --- balanced configurations (the reference decides them by rounding noise) ---------------------------------


def cylinder(sections, axis_x=False, bump=False, symmetric_x=False):
    """A tessellated cylinder (r = 10 mm, length 40 mm) along z, or along x (``axis_x``), lying at the origin."""
    m = trimesh.creation.cylinder(radius=0.01, height=0.04, sections=sections)
    if bump:  # a small asymmetric feature on one end face breaks the mesh's rotational symmetry
        b = trimesh.creation.box((0.003, 0.003, 0.002))
        b.apply_translation((0.004, 0.0, 0.0205))
        m = trimesh.boolean.union([m, b])
    if axis_x:
        m.apply_transform(se3.make_pose(se3.rot_y(np.pi / 2), np.zeros(3)))
    return PartGeometry.from_arrays(m.vertices, m.center_mass, m.faces, symmetric_x=symmetric_x)


@pytest.mark.parametrize("mode", ["particles", "linear"])
def test_standing_cylinder_grasped_at_two_vertices_is_valid(mode):
    # 16-gon, vertices at ±90°: the pads touch two opposite vertices exactly (no torque). Both senses turn it by
    # half a facet into the same state (the mesh is 16-fold symmetric), so the grasp is fine, not "balanced".
    X_WO = se3.make_pose(None, np.array([0.0, 0.0, 0.02]))
    belief, X_WG = grasp_scene(X_WO, np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.0]), tip_z=0.02)
    result = grasp_update(cylinder(16), belief, X_WG, mode=mode, rng=np.random.default_rng(0))
    assert result.valid, result.reasons
    yaw = np.arctan2(result.belief.transformed(X_WG, "W").mean[1, 0], result.belief.transformed(X_WG, "W").mean[0, 0])
    assert abs(abs(yaw) - np.pi / 16) < 1e-9  # turned by half a facet onto a flat


@pytest.mark.parametrize("mode", ["particles", "linear"])
def test_cylinder_grasped_across_its_axis_is_valid(mode):
    # Lying along x on a facet (30-gon: vertices at the equator, y = ±r): the contacts on the two pads are at the
    # same height, so nothing turns the part about the pad edge; it rests on its support and stays.
    X_WO = se3.make_pose(se3.rot_x(np.pi / 30), np.array([0.0, 0.0, 0.01 * np.cos(np.pi / 30)]))
    belief, X_WG = grasp_scene(X_WO, np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.0]), tip_z=0.012)
    result = grasp_update(cylinder(30, axis_x=True), belief, X_WG, mode=mode, rng=np.random.default_rng(0))
    assert result.valid, result.reasons
    world = result.belief.transformed(X_WG, "W")
    assert np.allclose(world.mean[:3, :3], X_WO[:3, :3], atol=1e-9)
    assert abs(world.mean[1, 3]) < 1e-9 and world.mean[2, 3] == pytest.approx(X_WO[2, 3], abs=1e-9)


def test_balanced_grasp_of_an_asymmetric_part():
    # A prism whose extreme points along the closing axis are exactly opposite, with different edges on the two
    # sides: turning one way or the other ends in different poses, so the outcome is undetermined.
    outline = np.array([[-0.01, -0.012], [0.004, -0.012], [0.012, 0.0], [0.002, 0.012], [-0.012, 0.0]])
    pts = np.concatenate([np.c_[outline, np.zeros(5)], np.c_[outline, np.full(5, 0.02)]])
    hull = trimesh.convex.convex_hull(pts)
    part = PartGeometry.from_arrays(hull.vertices, hull.center_mass, hull.faces)
    # Pads close along world y: put the x-extreme vertices (±12 mm, y = 0) on the closing axis.
    X_WO = se3.make_pose(se3.rot_z(np.pi / 2), np.zeros(3))
    belief, X_WG = grasp_scene(X_WO, np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.0]), tip_z=0.01)
    lin = grasp_update(part, belief, X_WG, mode="linear")
    assert lin.belief is None and lin.reasons == (BALANCED_FIRST,)
    # Particles: an unstable equilibrium, each goes one way or the other (both outcomes appear), none "fails".
    out, reasons, _ = grasp_poses(part_geometry(part), X_WG, belief.sample(40, np.random.default_rng(0)),
                                  GripperModel(), Tolerances.for_size(part.size), split_rng=np.random.default_rng(1))
    assert BALANCED_FIRST not in set(reasons)
    placed = X_WG @ out
    yaw = np.round(np.arctan2(placed[:, 1, 0], placed[:, 0, 0]), 6)
    assert len(set(yaw[reasons == ""])) >= 2
    # With yaw noise the sign of the lever arm decides each particle (a mixture): none is "balanced".
    noisy, _ = grasp_scene(X_WO, np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.05**2]), tip_z=0.01)
    assert BALANCED_FIRST not in grasp_update(part, noisy, X_WG, rng=np.random.default_rng(0)).reasons


def test_declared_round_part_with_a_feature_is_valid_only_when_declared():
    # A cylinder standing on its end with a bump on the top face is not an exact mesh symmetry any more; as a
    # ``symmetric_x`` part (axis x_O vertical here) a half-facet roll is still an equivalent pose.
    X_WO = se3.make_pose(se3.rot_y(-np.pi / 2), np.array([0.0, 0.0, 0.02]))
    belief, X_WG = grasp_scene(X_WO, np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.0]), tip_z=0.01)
    if not trimesh.boolean.engines_available:
        pytest.skip("no boolean engine")
    declared = grasp_update(cylinder(16, axis_x=True, bump=True, symmetric_x=True), belief, X_WG, mode="linear")
    assert declared.valid, declared.reasons
    plain = grasp_update(cylinder(16, axis_x=True, bump=True), belief, X_WG, mode="linear")
    assert plain.reasons == (BALANCED_FIRST,)
