"""Grasp: behaviour of the flat-pad grasp model (paper §III-C-2), particle and linear modes."""

import itertools

import numpy as np
import pytest
import trimesh

from uamp_drake import se3
from uamp_drake.actions._geometry import PartGeometry, Tolerances, balance_coins, part_geometry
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
                                  GripperModel(), Tolerances.for_size(part.size),
                                  split_coins=balance_coins(40, np.random.default_rng(1)))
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


# --- compiled kernels: outcomes pinned from the numpy implementation they replaced ----------------------------

#: part: (X_WO as xyzrpy, gripper tip position; top-down, closing along world y), scenes of ``uamp bench actions``.
PINNED_SCENES = {
    "motor": ([-0.0205667163, 0.001058084, 0.0350433051, -0.2403941855, -0.1653938261, 0.0200211442],
              [0.0, 0.0, 0.040494226]),
    "bearing": ([0.0, 0.0, 0.0, 0.0, 1.5707963268, 0.0], [0.0, 0.0, 0.015]),
    "panel_bearing": ([-0.0594681983, -0.0365775841, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0125]),
    "idler_pin": ([0.0, 0.0, 0.002, 0.0, -1.5707963268, 0.0], [0.0, 0.0, 0.016]),
}
#: Per-particle reason codes ("." ok, U unstable, T cannot grasp) and a weighted digest of the 40 poses X_GO, as
#: computed by the numpy implementation before the numba kernels (σ = 8 mm in x, y and 0.8 rad in yaw, world).
#: motor and bearing have balanced particles: their values are for the per-particle coins (``balance_coins``) that
#: replaced per-batch draws; with particle-parity coins all four scenes are bit-identical before and after.
#: motor, bearing and idler_pin since issue 20 (N: no consistent contact): 34 particles whose pads entered the
#: full mesh (0.08–6 mm, tests/test_pad_penetration.py) or missed it settle on the re-cut or fail.
PINNED = {
    "motor": ("....N........UNN..U......U..U....N...N.U", [-9.270469148145, 20.489300095976, 6.960133440733]),
    "bearing": ("....N.........NN.................N..N...", [5.872171839239, -66.054968369198, 20.632997645376]),
    "panel_bearing": ("..............T..........T......T....T..", [-18.835246448385, 14.931099870548, 14.843923082766]),
    "idler_pin": ("....T..N.N....TT.................T..TN..", [12.882717930043, 47.955555239097, -17.367586467659]),
}
DIGEST_WEIGHTS = np.random.default_rng(0).standard_normal((3, 3, 4))


def pose_digest(out, reasons):
    """Reason codes (first letter, "." for success) and three weighted sums of the poses' top rows."""
    codes = "".join("." if r == "" else r[0] for r in reasons)
    w = np.arange(1, len(out) + 1) / len(out)
    return codes, np.einsum("n,nij,kij->k", w, out[:, :3, :], DIGEST_WEIGHTS)


def world_particles(X_WO, X_WG, sigma, n=40, seed=11):
    """``X_GO (n, 4, 4)`` for world perturbations ξ ~ N(0, diag(σ)²) of X_WO (x, y, yaw)."""
    xi = np.random.default_rng(seed).standard_normal((n, 6)) * np.asarray(sigma)
    return se3.inverse(X_WG) @ se3.exp(xi) @ X_WO


@pytest.mark.parametrize("name", list(PINNED))
def test_kernel_outcomes_equal_the_numpy_implementation(name):
    from uamp_drake.parts import get_part

    wo, tip = PINNED_SCENES[name]
    X_WO, X_WG = se3.xyzrpy_to_matrix(np.array(wo)), se3.make_pose(R_TOP_DOWN, np.array(tip))
    geom = part_geometry(get_part(name))
    X_GO = world_particles(X_WO, X_WG, [8e-3, 8e-3, 0.0, 0.0, 0.0, 0.8])
    out, reasons, _ = grasp_poses(geom, X_WG, X_GO, GripperModel(), Tolerances.for_size(geom.size),
                                  split_coins=balance_coins(40, np.random.default_rng(3)))
    codes, digest = pose_digest(out, reasons)
    assert codes == PINNED[name][0]
    # Rounding-level differences only (ties within the 1e-9 rad angle tolerance may pick another point).
    np.testing.assert_allclose(digest, PINNED[name][1], rtol=0, atol=1e-7)
    assert np.allclose(out[reasons != ""], X_GO[reasons != ""])  # failed particles keep their pose


def test_linear_kernel_motion_matches_the_numpy_implementation():
    from uamp_drake.parts import get_part

    wo, tip = PINNED_SCENES["motor"]
    X_WO, X_WG = se3.xyzrpy_to_matrix(np.array(wo)), se3.make_pose(R_TOP_DOWN, np.array(tip))
    belief = PoseBelief(X_WO, np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.05**2]), "W").transformed(se3.inverse(X_WG), "G")
    lin = grasp_update(get_part("motor"), belief, X_WG, mode="linear")
    _, digest = pose_digest(lin.belief.mean[None], [""])
    # Since issue 20 the pads close on the motor's body (18.6 mm from the centre), no longer on the pad strip's own
    # edges (8.5 mm, 6 mm inside the motor).
    np.testing.assert_allclose(digest, [-0.177894046788, 1.186774321795, 0.330887241152], rtol=0, atol=1e-9)
    std = np.sqrt(np.clip(np.diag(lin.belief.cov), 0, None))
    assert std[2] == pytest.approx(1e-3, rel=1e-9) and np.all(np.delete(std, 2) < 1e-12)  # only z_G stays open


def test_hulls_intersect_matches_a_linear_program():
    from scipy.optimize import linprog

    from uamp_drake.actions._geometry import hulls_intersect

    rng = np.random.default_rng(4)
    for _ in range(200):
        na, nb = rng.integers(1, 7, size=2)
        a, b = rng.normal(size=(na, 2)), rng.normal(size=(nb, 2)) + rng.normal(size=2) * 1.5
        # conv(A) ∩ conv(B) ≠ ∅ iff λ, μ >= 0 with Σλ = Σμ = 1 and Aᵀλ = Bᵀμ is feasible.
        eq = np.block([[a.T, -b.T], [np.ones((1, na)), np.zeros((1, nb))], [np.zeros((1, na)), np.ones((1, nb))]])
        feasible = linprog(np.zeros(na + nb), A_eq=eq, b_eq=[0, 0, 1, 1], bounds=(0, None)).status == 0
        assert hulls_intersect(a, na, b, nb, 1e-9, 1e-12) == feasible
    # Touching counts, whatever the order of the points: a vertex on an edge, collinear segments end to end.
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    for pts in (np.array([[1.0, 0.5], [2.0, 0.5]]), np.array([[2.0, 0.5], [1.0, 0.5]])):
        assert hulls_intersect(square, 4, pts, 2, 1e-9, 1e-12)
        assert not hulls_intersect(square, 4, pts + [1e-6, 0.0], 2, 1e-9, 1e-12)
    seg = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert hulls_intersect(seg, 2, seg + [1.0, 0.0], 2, 1e-9, 1e-12)
    assert not hulls_intersect(seg, 2, seg + [1.0 + 1e-6, 0.0], 2, 1e-9, 1e-12)
    assert not hulls_intersect(seg, 1, seg[1:], 1, 1e-9, 1e-12)  # two distinct points
    assert hulls_intersect(seg, 1, seg[:1] + 1e-13, 1, 1e-9, 1e-12)  # within tie


def test_caliper_chain_turns_each_edge_flat_once():
    from uamp_drake.actions._geometry import caliper_row

    rng = np.random.default_rng(5)
    for _ in range(50):
        ang = np.sort(rng.uniform(0, 2 * np.pi, size=rng.integers(3, 12)))
        P = np.c_[np.cos(ang), np.sin(ang)] * rng.uniform(0.5, 2.0)  # CCW convex polygon
        n = len(P)
        for fd, sign in ((1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)):
            p0 = int(np.argmin(sign * P[:, 0]))  # the pad starts at the polygon's extreme point
            pos, nxt, alpha = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros(n)
            k = caliper_row(P, n, p0, fd, sign, pos, nxt, alpha, n)
            assert 1 <= k <= n and pos[0] == p0 and np.array_equal(nxt[:k], (pos[:k] - int(fd)) % n)
            # A limit gives the first steps of the same chain.
            head = (np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros(n))
            k2 = caliper_row(P, n, p0, fd, sign, *head, 2)
            assert k2 == min(k, 2) and np.array_equal(head[2][:k2], alpha[:k2])
            assert np.all(np.diff(alpha[:k]) >= 0) and np.all((alpha[:k] >= 0) & (alpha[:k] < 2 * np.pi))
            # At alpha_k (turned by fd·alpha_k about z) the edge pos -> nxt is parallel to the pad (x constant).
            e = P[nxt[:k]] - P[pos[:k]]
            c, s = np.cos(fd * alpha[:k]), np.sin(fd * alpha[:k])
            assert np.allclose(c * e[:, 0] - s * e[:, 1], 0.0, atol=1e-12)
    assert caliper_row(P[:1], 1, 0, 1.0, 1.0, pos, nxt, alpha, 1) == 0


def test_complex_step_atan2_gives_exact_derivatives():
    from uamp_drake.actions._geometry import COMPLEX_STEP, atan2

    y, x = np.array([0.3, -1.2, 2.0]), np.array([-0.7, 0.4, 1e-3])
    assert np.array_equal(atan2(y, x), np.arctan2(y, x)) or np.allclose(atan2(y, x), np.arctan2(y, x), atol=1e-15)
    dy = np.imag(atan2(y + 1j * COMPLEX_STEP, x + 0j)) / COMPLEX_STEP
    dx = np.imag(atan2(y + 0j, x + 1j * COMPLEX_STEP)) / COMPLEX_STEP
    np.testing.assert_allclose(dy, x / (x * x + y * y), rtol=1e-14)
    np.testing.assert_allclose(dx, -y / (x * x + y * y), rtol=1e-14)
    assert atan2(y, x).dtype == np.float64


def test_walk_over_the_first_events_decides_as_the_whole_walk():
    from uamp_drake.actions.grasp import _grasp_walk, _grasp_walk_events

    rng = np.random.default_rng(8)
    decided_early = 0
    for _ in range(300):
        n = int(rng.integers(3, 40))
        ang = np.sort(rng.uniform(0, 2 * np.pi, size=n))
        P = np.c_[np.cos(ang) * rng.uniform(0.5, 2.0), np.sin(ang)]  # CCW convex polygon (an ellipse's points)
        pL0, pR0 = int(np.argmin(P[:, 0])), int(np.argmax(P[:, 0]))
        fd = float(rng.choice([-1.0, 1.0]))
        accept = float(rng.choice([0.0, 0.05, 0.3]))
        scratch = [np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros(n)] * 2
        sides = np.zeros(n, dtype=np.int64)  # no edge made by the cut
        whole, ok = _grasp_walk_events(P, n, pL0, pR0, fd, accept, 1e-12, sides, *scratch, n)
        assert ok
        assert _grasp_walk(P, n, pL0, pR0, fd, accept, 1e-12, sides, *scratch) == whole
        for limit in (1, 2, 5, 8):
            head, decided = _grasp_walk_events(P, n, pL0, pR0, fd, accept, 1e-12, sides, *scratch, limit)
            if decided:
                decided_early += 1
                assert head == whole
    assert decided_early > 50


def test_walk_never_takes_an_edge_made_by_the_cut():
    # Issue 20: an edge between two points on one vertical plane of the pad region is the cut's, not the part's.
    # A rectangle 40 × 17 (the pad strip across a long part) turned by 1.2 rad: with its strip edges marked, the
    # walk takes one of the part's edges (a quarter turn less than the strip's); unmarked, the strip's edges.
    from uamp_drake.actions.grasp import _grasp_walk

    c, s_ = np.cos(1.2), np.sin(1.2)
    corners = np.array([[-20.0, -8.5], [20.0, -8.5], [20.0, 8.5], [-20.0, 8.5]])  # CCW; y = ±8.5: the strip
    P = corners @ np.array([[c, s_], [-s_, c]])
    n = 4
    scratch = [np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros(n)] * 2
    pL0, pR0 = int(np.argmin(P[:, 0])), int(np.argmax(P[:, 0]))
    fd = 1.0 if P[pR0, 1] - P[pL0, 1] > 0.0 else -1.0
    marked = np.array([1, 1, 2, 2], dtype=np.int64)  # corners 0, 1 on the plane y = -8.5, corners 2, 3 on y = 8.5
    for sides, strip in ((np.zeros(n, dtype=np.int64), True), (marked, False)):
        angle, _, h1, h2, _, ok = _grasp_walk(P, n, pL0, pR0, fd, 0.0, 1e-12, sides, *scratch)
        assert ok
        assert ({h1, h2} in ({0, 1}, {2, 3})) == strip
        assert not (marked[h1] & marked[h2]) or strip


@pytest.mark.parametrize("seed", range(6))
def test_phase4_first_reached_equals_evaluating_every_candidate(seed):
    # The one-pass candidate selection of phase 4 gives the first candidate within angle_tol of the smallest atan2
    # angle over all (point, pad) candidates and whether that angle is below flat, also with many exact ties
    # (points on a coarse grid), flat thresholds at the smallest angle itself, and angle tolerances from rounding
    # level to ones where asin(sine) and sine differ (the sine shortcut's bound).
    from uamp_drake.actions.grasp import _first_reached, _pad_offsets

    rng = np.random.default_rng(seed)
    m = 40
    ur = np.round(rng.uniform(-1.0, 1.0, size=(m, 3)) * 4.0) / 4.0 * 0.01
    mask = rng.random(m) < 0.9
    p1, p3 = ur[0].copy(), ur[1].copy()
    a2 = rng.normal(size=3)
    a2 /= np.linalg.norm(a2)
    tie = 1e-9
    for angle_tol, side, flip in itertools.product((1e-9, 1e-3, 0.3, 2.0), (-1.0, 1.0), (-1.0, 1.0)):
        vals, cands = [], []
        for j in np.flatnonzero(mask):
            for o, (origin, sense) in enumerate(((p1, -side), (p3, side))):
                d = ur[j] - origin
                q = flip * (a2[2] * d[1] - a2[1] * d[2])
                if abs(d[0]) < tie and abs(q) < tie:
                    continue
                vals.append(np.arctan2(abs(d[0]), sense * q))
                cands.append(2 * j + o)
        vmin = min(vals)
        expected = cands[next(i for i, v in enumerate(vals) if v <= vmin + angle_tol)]
        x, y, pos, neg = (np.empty(2 * m) for _ in range(4))
        _pad_offsets(np.ascontiguousarray(ur.T), mask, tuple(p1), tuple(p3), a2, side, tie, x, y, pos, neg)
        scratch = (np.empty(2 * m, dtype=np.int64), np.empty(2 * m))
        for flat in (-np.inf, 1e-4, vmin, np.nextafter(vmin, np.inf), vmin + 5e-14):
            pseudo = pos if flip > 0 else neg
            got = _first_reached(x, y, pseudo, pseudo.min(), flip, angle_tol, flat, *scratch)
            assert got[0] and got[2] == expected
            assert got[1] == (vmin < flat) or abs(vmin - flat) < 1e-15


@pytest.mark.parametrize("offset", [0.0, 0.9, 1.0 + 1e-9, 1.5])
def test_phase5_with_many_pad_contacts_reduces_them_to_extreme_points(offset):
    # Beyond _PAIRS_MAX pairs of contacts, phase 5 first reduces the contact sets to their hull vertices: the same
    # answer as testing every pair of the full sets.
    from uamp_drake.actions._geometry import hulls_intersect
    from uamp_drake.actions.grasp import _PAIRS_MAX, _pads_intersect

    rng = np.random.default_rng(3)
    m = 2 * 90
    assert (m // 2) ** 2 > _PAIRS_MAX
    u = np.empty((3, m))
    u[0] = np.r_[np.zeros(m // 2), np.ones(m // 2)]  # x: the left pad at 0, the right one at 1
    u[1:, : m // 2] = rng.uniform(0.0, 1.0, size=(2, m // 2))
    u[1:, m // 2 :] = rng.uniform(0.0, 1.0, size=(2, m // 2)) + np.array([[offset], [0.0]])
    pad = np.empty((2, m, 2))
    got = _pads_intersect(u[0].copy(), u, np.eye(4), np.ones(m, dtype=bool), True, 0.0, 1.0, 1e-6, 1e-9, 1e-12, pad)
    left, right = np.ascontiguousarray(u[1:, : m // 2].T), np.ascontiguousarray(u[1:, m // 2 :].T)
    assert got == hulls_intersect(left, len(left), right, len(right), 1e-9, 1e-12)
