"""Push: behaviour of the closed-finger push (paper §III-C-3) and the L-plate sequence of paper §V."""

import numpy as np
import pytest
import trimesh

from uamp_drake import se3
from uamp_drake.actions._geometry import PartGeometry, Tolerances, balance_coins
from uamp_drake.actions.grasp import grasp_update
from uamp_drake.actions.place import place_update
from uamp_drake.actions.push import BALANCED, COG_OUTSIDE, NOT_REACHED, push_poses, push_update
from uamp_drake.belief import PoseBelief
from uamp_drake.gripper import GripperModel

R_TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # z_G = +x_W: push along +x


def geometry(mesh):
    return PartGeometry.from_arrays(mesh.vertices, mesh.center_mass, mesh.faces)


def in_gripper(X_WO, cov_w, X_WG):
    return PoseBelief(X_WO, cov_w, "W").transformed(se3.inverse(X_WG), "G")


@pytest.mark.parametrize("mode", ["particles", "linear"])
def test_push_along_a_face_collapses_yaw_and_push_axis(mode):
    part = geometry(trimesh.creation.box((0.04, 0.03, 0.02)))
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([-0.0185, 0.0, 0.005]))  # face ends at x = -0.01
    X_WO = se3.xyzrpy_to_matrix(np.array([0.0, 0.002, 0.01, 0.0, 0.0, 0.1]))
    belief = in_gripper(X_WO, np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.1**2]), X_WG)
    result = push_update(part, belief, X_WG, mode=mode, rng=np.random.default_rng(0))
    assert result.valid
    world = result.belief.transformed(X_WG, "W")
    std = np.sqrt(np.clip(np.diag(world.cov), 0, None))
    assert std[0] < 1e-9 and std[5] < 1e-9 and 7e-4 < std[1] < 1.5e-3
    assert world.mean[0, 3] == pytest.approx(0.01, abs=1e-9)
    assert np.allclose(world.mean[:3, :3], np.eye(3), atol=1e-9)


def test_pusher_that_stops_short():
    part = geometry(trimesh.creation.box((0.04, 0.03, 0.02)))
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([-0.04, 0.0, 0.005]))
    X_WO = se3.xyzrpy_to_matrix(np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.1]))
    result = push_update(part, in_gripper(X_WO, np.eye(6) * 1e-10, X_WG), X_WG, mode="linear")
    assert result.reasons == (NOT_REACHED,)


def test_cog_outside_the_pushed_material():
    # Only a thin rim (below the face's reach) sticks out towards the pusher, far from the CoG.
    rim = trimesh.creation.box((0.01, 0.01, 0.02))
    rim.apply_translation((-0.025, 0.04, 0.0))
    part = geometry(trimesh.util.concatenate([trimesh.creation.box((0.04, 0.03, 0.02)), rim]))
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([-0.030, 0.04, 0.005]))
    X_WO = se3.make_pose(None, np.array([0.0, 0.0, 0.01]))
    result = push_update(part, in_gripper(X_WO, np.eye(6) * 1e-10, X_WG), X_WG, mode="linear")
    assert not result.valid and result.reasons[0].startswith("The object cannot be pushed, center_y: ")
    assert COG_OUTSIDE != result.reasons[0]


def l_plate():
    base = trimesh.creation.box((0.06, 0.04, 0.005))
    base.apply_translation((0.0, 0.0, 0.0025))
    flange = trimesh.creation.box((0.06, 0.005, 0.04))
    flange.apply_translation((0.0, 0.0175, 0.02))
    mesh = trimesh.boolean.union([base, flange]) if trimesh.boolean.engines_available else None
    if mesh is None:
        pytest.skip("no boolean engine")
    return geometry(mesh)


def test_l_plate_grasp_place_push_leaves_sub_mm_uncertainty():
    """Paper §V: grasp the flange, place back, push along the plate: every direction ends below 1 mm / 1 mrad."""
    part = l_plate()
    rng = np.random.default_rng(5)
    X_WO = se3.make_pose(None, np.zeros(3))
    belief_w = PoseBelief(X_WO, np.diag([1e-4, 1e-4, 0.0, 0.0, 0.0, 1e-4]) * 0.01, "W")  # 1 mm, 10 mrad
    X_grasp = se3.make_pose(R_TOP_DOWN, np.array([0.0, 0.0175, 0.03]))
    grasp = grasp_update(part, belief_w.transformed(se3.inverse(X_grasp), "G"), X_grasp, rng=rng)
    assert grasp.valid
    lifted = se3.make_pose(None, np.array([0.0, 0.0, 0.01])) @ X_grasp
    place = place_update(part, grasp.belief, lifted, rng=rng)
    assert place.valid
    placed_w = place.belief.transformed(lifted, "W")
    assert placed_w.sigma_t_mm[1] < 1e-3 and placed_w.sigma_t_mm[0] > 0.5  # x (along the pads) still open
    x_min = -0.03
    X_push = se3.make_pose(R_TOP_DOWN, np.array([x_min + 0.004 - 0.0085, part.cog[1], 0.002]))
    push = push_update(part, placed_w.transformed(se3.inverse(X_push), "G"), X_push, rng=rng)
    assert push.valid
    final = push.belief.transformed(X_push, "W")
    assert np.all(final.sigma_t_mm < 1.0) and np.all(final.sigma_r_mrad < 1.0)


@pytest.mark.parametrize("mode", ["particles", "linear"])
def test_round_part_pushed_at_a_vertex_is_valid(mode):
    # A standing 16-gon cylinder with a vertex exactly in front of the pusher, CoG right behind it: no torque, but
    # both senses roll it by half a facet into the same state (16-fold symmetric mesh), so the push is fine.
    part = geometry(trimesh.creation.cylinder(radius=0.01, height=0.02, sections=16))
    X_WO = se3.make_pose(se3.rot_z(np.pi), np.array([0.0, 0.0, 0.01]))  # vertex at (-r, 0)
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([-0.01 + 0.005 - 0.0085, 0.0, 0.005]))
    belief = in_gripper(X_WO, np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.0]), X_WG)
    result = push_update(part, belief, X_WG, mode=mode, rng=np.random.default_rng(0))
    assert result.valid, result.reasons
    world = result.belief.transformed(X_WG, "W")
    assert abs(abs(np.arctan2(world.mean[1, 0], world.mean[0, 0])) - (np.pi - np.pi / 16)) < 1e-9


def test_balanced_push_of_an_asymmetric_part():
    # The CoG exactly behind the first contact vertex, whose two neighbouring edges differ: the two senses end in
    # different poses, so the outcome is undetermined.
    outline = np.array([[-0.012, 0.0], [-0.004, -0.01], [0.01, -0.008], [0.01, 0.009], [-0.002, 0.012]])
    pts = np.concatenate([np.c_[outline, np.zeros(5)], np.c_[outline, np.full(5, 0.02)]])
    hull = trimesh.convex.convex_hull(pts)
    part = PartGeometry.from_arrays(hull.vertices, hull.center_mass, hull.faces)
    # Turn the part about z so that the vertex (-12 mm, 0) lies on the line through the CoG along the push (x).
    d = part.cog[:2] - np.array([-0.012, 0.0])
    R = se3.rot_z(-np.arctan2(d[1], d[0]))
    c = R @ part.cog
    X_WO = se3.make_pose(R, np.array([-c[0], -c[1], 0.0]))
    vertex = X_WO[:3, :3] @ np.array([-0.012, 0.0, 0.0]) + X_WO[:3, 3]
    assert abs(vertex[1]) < 1e-15
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([vertex[0] + 0.012 - 0.0085, 0.0, 0.005]))
    belief = in_gripper(X_WO, np.diag([1e-6, 0.0, 0.0, 0.0, 0.0, 0.0]), X_WG)
    lin = push_update(part, belief, X_WG, mode="linear")
    assert lin.belief is None and lin.reasons == (BALANCED,)
    # Particles: an unstable equilibrium, each goes one way or the other (both outcomes appear), none "fails".
    out, reasons, _ = push_poses(part, X_WG, belief.sample(40, np.random.default_rng(0)), GripperModel(),
                                 Tolerances.for_size(part.size),
                                 split_coins=balance_coins(40, np.random.default_rng(1)))
    assert BALANCED not in set(reasons)
    placed = X_WG @ out
    yaw = np.round(np.arctan2(placed[:, 1, 0], placed[:, 0, 0]), 6)
    assert len(set(yaw[reasons == ""])) >= 2


# --- compiled kernels: outcomes pinned from the numpy implementation they replaced ----------------------------

#: part: (X_WO as xyzrpy, end of the push: gripper position and heading), scenes of ``uamp bench actions``.
PINNED_SCENES = {
    "motor": ([-0.0205667163, 0.001058084, 0.0350433051, -0.2403941855, -0.1653938261, 0.0200211442],
              [0.0198764176, 0.0107997925, 0.0, -2.6438716317]),
    "bearing": ([0.0, 0.0, 0.0, 0.0, 1.5707963268, 0.0], [-0.0243179125, -0.019957195, 0.0, 0.687223393]),
    "shaft": ([0.0, 6.1915e-05, 0.0, 0.0, -1.5707963268, 0.0], [0.009415377, 0.0012395579, 0.0, -3.0106929597]),
    "base": ([-0.1000194642, 0.0578207074, 0.0, 1.5707963268, 0.0, 0.0], [0.0, -0.0502793973, 0.0, 1.5707963268]),
}
#: (part, σ_xy [m], σ_yaw [rad]): per-particle reason codes ("." ok, g not reached, T cannot be pushed) and a
#: weighted digest of the 40 poses X_GO, as computed by the numpy implementation before the numba kernels. motor
#: and base since issue 20: 13 motor particles that ended 0.05–0.17 mm inside the face settle on the re-cut; 15
#: base particles whose walk took an edge of the cut (not of the part) find the part's edge and are reached.
PINNED = {
    ("motor", 2e-3, 0.1): ("." * 40, [-7.988863130933, 18.184843703357, 8.476724614218]),
    ("bearing", 2e-3, 0.1): ("." * 40, [-34.348966793016, -50.878216090007, 45.487837418215]),
    ("shaft", 2e-3, 0.1): ("....g" + "." * 35, [-22.625284774498, 36.799654794196, -17.51131846771]),
    ("base", 2e-3, 0.1): ("..............g..g..g...................",
                          [28.166225881912, 32.223186901499, 3.686326648782]),
    ("base", 8e-3, 0.8): ("....TT.T.T....TTT..TT.TTg...T...TT.TTTT.",
                          [18.664081438779, 25.56955836745, 4.43297570388]),
}
DIGEST_WEIGHTS = np.random.default_rng(0).standard_normal((3, 3, 4))


def pinned_scene(name):
    wo, (x, y, z, heading) = PINNED_SCENES[name]
    X_WG = se3.make_pose(se3.rot_z(heading) @ R_TOP_DOWN, np.array([x, y, z]))
    return se3.xyzrpy_to_matrix(np.array(wo)), X_WG


def pose_digest(out, reasons):
    """Reason codes (first letter, "." for success) and three weighted sums of the poses' top rows."""
    codes = "".join("." if r == "" else r[0] for r in reasons)
    w = np.arange(1, len(out) + 1) / len(out)
    return codes, np.einsum("n,nij,kij->k", w, out[:, :3, :], DIGEST_WEIGHTS)


@pytest.mark.parametrize(("name", "sigma_xy", "sigma_yaw"), list(PINNED))
def test_kernel_outcomes_equal_the_numpy_implementation(name, sigma_xy, sigma_yaw):
    from uamp_drake.actions._geometry import part_geometry
    from uamp_drake.parts import get_part

    X_WO, X_WG = pinned_scene(name)
    xi = np.random.default_rng(11).standard_normal((40, 6)) * np.array([sigma_xy, sigma_xy, 0, 0, 0, sigma_yaw])
    X_GO = se3.inverse(X_WG) @ se3.exp(xi) @ X_WO
    geom = part_geometry(get_part(name))
    out, reasons, rounds = push_poses(geom, X_WG, X_GO, GripperModel(), Tolerances.for_size(geom.size),
                                      split_coins=balance_coins(40, np.random.default_rng(3)))
    codes, digest = pose_digest(out, reasons)
    assert codes == PINNED[(name, sigma_xy, sigma_yaw)][0]
    np.testing.assert_allclose(digest, PINNED[(name, sigma_xy, sigma_yaw)][1], rtol=0, atol=1e-7)
    assert np.allclose(out[reasons != ""], X_GO[reasons != ""])  # failed particles keep their pose
    assert all(np.all(np.abs(rnd.contacts.fd) == 1.0) for rnd in rounds)


def test_linear_kernel_motion_matches_the_numpy_implementation():
    from uamp_drake.parts import get_part

    X_WO, X_WG = pinned_scene("motor")
    belief = in_gripper(X_WO, np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.05**2]), X_WG)
    lin = push_update(get_part("motor"), belief, X_WG, mode="linear")
    _, digest = pose_digest(lin.belief.mean[None], [""])
    np.testing.assert_allclose(digest, [-0.404298607458, 0.927862146362, 0.434683805963], rtol=0, atol=1e-9)
    std = np.sqrt(np.clip(np.diag(lin.belief.cov), 0, None))
    assert std[1] == pytest.approx(1e-3, rel=1e-9) and np.all(np.delete(std, 1) < 1e-12)  # only y_G stays open
