"""Place: behaviour of the frictionless place model (paper §III-C-1), particle and linear modes."""

import numpy as np
import pytest
import trimesh

from uamp_drake import se3
from uamp_drake.actions._geometry import PartGeometry, Tolerances, balance_coins
from uamp_drake.actions.place import BALANCED_FIRST, BALANCED_SECOND, UNSTABLE, place_poses, place_update
from uamp_drake.belief import PoseBelief

R_TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
X_WG = se3.make_pose(R_TOP_DOWN, np.array([0.0, 0.0, 0.2]))


def cube(size=0.03):
    box = trimesh.creation.box((size, size, size))
    return PartGeometry.from_arrays(box.vertices, box.center_mass, box.faces)


def to_gripper(X_WO, cov_w):
    return PoseBelief(X_WO, cov_w, "W").transformed(se3.inverse(X_WG), "G")


# --- numpy references of the kernel's selection rules (independent of the compiled code) ----------------------


def robust_argmin(values: np.ndarray, tol: float) -> np.ndarray:
    """Index of the first entry within ``tol`` of the minimum along the last axis.

    The vectorised counterpart of the reference's sequential "replace only if smaller by more than tol" rule:
    a run of near-equal minima keeps the earliest index, so ties are resolved deterministically by vertex order.
    Entries that are ``inf`` are never chosen unless all are.
    """
    vmin = np.min(values, axis=-1, keepdims=True)
    return np.argmax(values <= vmin + tol, axis=-1)


def max_angular_gap(points: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest angular gap of 2-D points around the origin, per batch.

    Parameters
    ----------
    points : (N, K, 2) array
    mask : (N, K) bool
        Which points belong to each set.

    Returns
    -------
    gap : (N,) array
        Radians in [0, 2π]; 2π for sets of fewer than two points. The origin is strictly inside the convex hull
        of the set iff ``gap < π``, and inside or on the boundary iff ``gap <= π``.
    count : (N,) int
        Number of points in each set.
    """
    ang = np.where(mask, np.arctan2(points[..., 1], points[..., 0]), 4.0 * np.pi)  # finite sentinel
    ang = np.sort(ang, axis=-1)
    count = mask.sum(axis=-1)
    k = ang.shape[-1]
    diffs = np.diff(ang, axis=-1)
    valid = np.arange(k - 1)[None, :] < (count[:, None] - 1)
    inner = np.where(valid, diffs, -np.inf).max(axis=-1, initial=-np.inf)
    last = np.take_along_axis(ang, np.clip(count - 1, 0, k - 1)[:, None], axis=-1)[:, 0]
    wrap = ang[:, 0] + 2.0 * np.pi - last
    gap = np.maximum(inner, wrap)
    return np.where(count >= 2, gap, 2.0 * np.pi), count


def strictly_inside(
    point: np.ndarray, points: np.ndarray, mask: np.ndarray, angle_tol: float, tie: float
) -> np.ndarray:
    """True where ``point (N, 2)`` lies strictly inside the convex hull of the masked ``points (N, K, 2)``.

    A point closer than ``tie`` to one of the set's points is on the boundary (not inside).
    """
    rel = points - point[:, None, :]
    near = mask & (np.einsum("nkd,nkd->nk", rel, rel) < tie * tie)
    gap, count = max_angular_gap(rel, mask)
    return (count >= 3) & (gap < np.pi - angle_tol) & ~near.any(axis=-1)


@pytest.mark.parametrize("mode", ["particles", "linear"])
def test_tilted_cube_lands_face_down(mode):
    X_WO = se3.xyzrpy_to_matrix(np.array([0.01, 0.02, 0.1, 0.3, -0.2, 0.4]))
    cov_w = np.diag([1e-6, 1e-6, 1e-6, 0.01**2, 0.01**2, 0.05**2])
    result = place_update(cube(), to_gripper(X_WO, cov_w), X_WG, support_z=0.05, mode=mode,
                          rng=np.random.default_rng(1))
    assert result.valid
    world = result.belief.transformed(X_WG, "W")
    rot = world.mean[:3, :3]
    assert np.isclose(abs(rot[2]).max(), 1.0, atol=1e-9)  # a face axis is vertical
    assert world.mean[2, 3] == pytest.approx(0.05 + 0.015, abs=1e-9)
    body = world.body_cov
    # Height, roll and pitch are known exactly; yaw and the horizontal position keep their uncertainty.
    world_std = np.sqrt(np.clip(np.diag(world.cov), 0, None))
    assert world_std[2] < 1e-9 and world_std[3] < 1e-9 and world_std[4] < 1e-9
    assert world_std[5] > 0.03 and world_std[0] > 5e-4 and world_std[1] > 5e-4
    assert np.all(np.isfinite(body))


def test_tilt_over_45_degrees_lands_on_another_face():
    X_WO = se3.xyzrpy_to_matrix(np.array([0.0, 0.0, 0.1, 0.9, 0.0, 0.0]))
    out, reasons = place_poses(cube().hull_vertices, cube().cog, X_WG, (se3.inverse(X_WG) @ X_WO)[None],
                               support_z=0.0, tolerances=_tol())
    world = X_WG @ out[0]
    roll = se3.matrix_to_xyzrpy(world)[3]
    assert reasons[0] == "" and roll == pytest.approx(np.pi / 2, abs=1e-9)


def _tol():
    from uamp_drake.actions._geometry import Tolerances

    return Tolerances.for_size(cube().size)


def test_cog_stays_horizontally_in_place():
    X_WO = se3.xyzrpy_to_matrix(np.array([0.01, -0.02, 0.1, 0.2, 0.1, 0.0]))
    geom = cube()
    out, _ = place_poses(geom.hull_vertices, geom.cog, X_WG, (se3.inverse(X_WG) @ X_WO)[None], tolerances=_tol())
    before, after = X_WO @ np.append(geom.cog, 1), X_WG @ out[0] @ np.append(geom.cog, 1)
    assert np.allclose(before[:2], after[:2], atol=1e-12)


def test_cog_outside_the_landing_face_is_flagged():
    # A sheared prism whose CoG lies beyond its bottom face: particles that land on that face are unstable.
    bottom = np.array([[0, 0, 0], [0.01, 0, 0], [0.01, 0.01, 0], [0, 0.01, 0]], dtype=float)
    prism = np.vstack([bottom, bottom + [0.05, 0.0, 0.05]])
    geom = PartGeometry.from_arrays(prism, prism.mean(axis=0))
    X_WO = se3.make_pose(None, np.array([0.0, 0.0, 0.12]))
    cov_w = np.diag([1e-8, 1e-8, 0.0, 1e-10, 1e-10, 1e-4])
    result = place_update(geom, to_gripper(X_WO, cov_w), X_WG, rng=np.random.default_rng(0))
    assert not result.valid and result.failure_fraction > 0.2 and result.reasons == (UNSTABLE,)
    assert place_update(geom, to_gripper(X_WO, cov_w), X_WG, mode="linear").reasons == (UNSTABLE,)


def test_balanced_on_a_vertex_fails_in_linear_mode():
    tet = np.array([[0.0, 0.0, 0.0], [-0.02, 0.03, 0.01], [0.01, -0.01, 0.01], [0.01, 0.02, 0.03]])
    geom = PartGeometry.from_arrays(tet, np.array([0.0, 0.0, 0.0125]))
    X_WO = se3.make_pose(None, np.array([0.0, 0.0, 0.1]))
    result = place_update(geom, to_gripper(X_WO, np.eye(6) * 1e-6), X_WG, mode="linear")
    assert result.belief is None and result.reasons == (BALANCED_FIRST,)


def test_bad_inputs():
    b = to_gripper(se3.make_pose(None, np.array([0.0, 0.0, 0.1])), np.eye(6) * 1e-6)
    with pytest.raises(TypeError, match="rng"):
        place_update(cube(), b, X_WG)
    with pytest.raises(ValueError, match="mode"):
        place_update(cube(), b, X_WG, mode="fast", rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="frame"):
        place_update(cube(), PoseBelief(b.mean, b.cov, "W"), X_WG, rng=np.random.default_rng(0))
    with pytest.raises(TypeError, match="Part"):
        place_update(object(), b, X_WG, rng=np.random.default_rng(0))


def test_linear_matches_particles_for_small_noise():
    X_WO = se3.xyzrpy_to_matrix(np.array([0.0, 0.0, 0.1, 0.3, 0.2, 0.1]))
    cov_w = np.diag([1e-8, 1e-8, 1e-8, 1e-6, 1e-6, 1e-6])
    lin = place_update(cube(), to_gripper(X_WO, cov_w), X_WG, mode="linear")
    par = place_update(cube(), to_gripper(X_WO, cov_w), X_WG, n_particles=400, rng=np.random.default_rng(3))
    assert np.allclose(lin.belief.mean, par.belief.mean, atol=2e-4)
    assert np.allclose(lin.belief.cov, par.belief.cov, atol=3e-7)


def lying_cylinder(sections=16):
    """A tessellated cylinder (r = 10 mm, 60 mm long) along x, a line of vertices at the bottom (z = -r)."""
    m = trimesh.creation.cylinder(radius=0.01, height=0.06, sections=sections)
    m.apply_transform(se3.make_pose(se3.rot_y(np.pi / 2), np.zeros(3)))
    return PartGeometry.from_arrays(m.vertices, m.center_mass, m.faces)


@pytest.mark.parametrize("mode", ["particles", "linear"])
def test_round_part_on_a_vertex_line_rolls_onto_a_facet(mode):
    # The CoG exactly above the bottom line of vertices: no torque, but rolling either way by half a facet gives
    # the same state (16-fold symmetric mesh). The reference flagged "Balanced at the second rotation".
    X_WO = se3.make_pose(se3.rot_y(0.05), np.array([0.0, 0.0, 0.1]))
    cov_w = np.diag([1e-6, 1e-6, 1e-6, 0.0, 1e-4, 0.0])  # pitch only: no roll about the axis, not even 2nd-order
    result = place_update(lying_cylinder(), to_gripper(X_WO, cov_w), X_WG, mode=mode, rng=np.random.default_rng(0))
    assert result.valid, result.reasons
    world = result.belief.transformed(X_WG, "W")
    lowest = (lying_cylinder().hull_vertices @ world.mean[:3, :3].T + world.mean[:3, 3])[:, 2]
    assert np.sum(lowest < lowest.min() + 1e-9) == 4  # a facet (4 vertices) on the support


def test_balanced_on_an_edge_of_an_asymmetric_part_fails():
    # A prism resting on an edge with the CoG exactly above it and different faces on the two sides.
    outline = np.array([[0.0, 0.0], [0.012, 0.01], [0.004, 0.02], [-0.01, 0.012]])  # (y, z); edge along x at 0
    cog_y = np.mean(outline[:, 0])
    outline[:, 0] -= cog_y  # not exactly the CoG: recentre below on the real CoG
    pts = np.concatenate([np.c_[np.zeros(4), outline], np.c_[np.full(4, 0.03), outline]])
    hull = trimesh.convex.convex_hull(pts)
    geom = PartGeometry.from_arrays(hull.vertices, hull.center_mass, hull.faces)
    R = se3.rotation_about_axis(np.array([1.0, 0.0, 0.0]), np.asarray(np.arctan2(geom.cog[1] - outline[0, 0],
                                                                                  geom.cog[2])))
    X_WO = se3.make_pose(R, np.array([0.0, 0.0, 0.1]))
    g = R @ geom.cog
    edge = R @ np.array([0.0, outline[0, 0], 0.0])
    assert abs(g[1] - edge[1]) < 1e-15
    belief = to_gripper(X_WO, np.diag([1e-6, 1e-6, 1e-6, 0.0, 0.0, 0.0]))
    result = place_update(geom, belief, X_WG, mode="linear")
    assert result.belief is None and result.reasons == (BALANCED_SECOND,)
    # Particles: an unstable equilibrium, each falls one way or the other; none fails as "balanced".
    out, reasons = place_poses(geom.hull_vertices, geom.cog, X_WG, belief.sample(20, np.random.default_rng(0)),
                               tolerances=Tolerances.for_size(geom.size), geometry=geom,
                               split_coins=balance_coins(20, np.random.default_rng(1)))
    assert BALANCED_SECOND not in set(reasons)
    assert len({tuple(np.round((X_WG @ o)[:3, 2], 6)) for o in out}) == 2


# --- the compiled particle kernel: same outcomes as the numpy implementation it replaced -------------------------

X_WG_PIN = se3.make_pose(R_TOP_DOWN, np.array([0.0, 0.0, 0.3]))

#: Outcomes of the vectorised numpy place (commit cf8a47d) for the 16 wide-spread particles of _spread_particles:
#: contacts i1, i2, i3, phase-3 sense, unstable (1) per particle; then the resting pose (xyzrpy) whose tilted copy
#: is the belief mean of place_update(rng=default_rng(11)), its failure fraction and fitted mean (rows 0-2).
PINNED = {
    "motor": (
        [48, 153, 36, 74, 130, 158, 140, 114, 169, 164, 77, 50, 19, 140, 127, 16],
        [47, 145, 33, 55, 135, 135, 129, 169, 156, 148, 61, 55, 23, 151, 126, 21],
        [52, 148, 32, 54, 131, 136, 10, 167, 154, 150, 60, 56, 18, 153, 103, 1],
        [1, -1, 1, 1, 1, -1, -1, -1, -1, -1, 1, 1, 1, 1, 1, 1],
        [0, 0, 1, 1, 0, 1, 0, 1, 1, 1, 1, 0, 0, 1, 1, 0],
        [-0.020567, 0.001058, 0.035043, -0.240394, -0.165394, 0.020021], 0.03,
        [[-0.1646407955, 0.2348364835, -0.9579902058, 0.2649566949],
         [0.0206001392, 0.9718510224, 0.2346938955, -0.000289094],
         [0.9861384501, 0.0189054581, -0.1648439897, -0.0204369393]],
    ),
    "shaft": (
        [59, 162, 33, 91, 163, 188, 152, 177, 180, 181, 87, 56, 8, 157, 130, 14],
        [57, 165, 129, 90, 62, 168, 51, 77, 187, 185, 170, 157, 104, 56, 128, 110],
        [56, 161, 32, 94, 57, 169, 49, 79, 167, 182, 94, 57, 9, 54, 125, 12],
        [1, -1, -1, 1, -1, 1, -1, -1, -1, -1, -1, -1, 1, -1, 1, -1],
        [1, 1, 0, 1, 0, 1, 0, 0, 1, 1, 0, 0, 0, 0, 1, 0],
        [-0.0, 6.2e-05, 0.0, 0.0, -1.570796, 0.0], 0.0,
        [[-1.0, 0.0, 0.0, 0.3], [0.0, 0.9999989656, -0.0014383272, -0.0015305445],
         [-0.0, -0.0014383272, -0.9999989656, 0.0005037728]],
    ),
    "panel_bearing": (
        [4, 28, 1, 13, 22, 30, 28, 37, 37, 35, 15, 5, 0, 29, 20, 0],
        [3, 27, 20, 12, 10, 18, 27, 21, 34, 32, 16, 4, 19, 26, 21, 19],
        [0, 0, 2, 2, 0, 2, 0, 34, 21, 21, 2, 0, 3, 0, 19, 1],
        [-1, 1, 1, 1, -1, 1, 1, -1, 1, -1, -1, -1, -1, -1, -1, 1],
        [0, 0, 1, 1, 0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 0, 0],
        [-0.059468, -0.036578, -0.0, 0.0, -0.0, 0.0], 0.0,
        [[0.0, 0.0, -1.0, 0.3], [0.0013938748, 0.9999990286, 0.0, -0.0365820928],
         [0.9999990286, -0.0013938748, 0.0, -0.0588582364]],
    ),
}


def _spread_particles():
    """16 poses X_GO turned by up to ~3 rad: every kind of tipping, stable and unstable landings."""
    xi = np.random.default_rng(7).normal(size=(16, 6)) * np.array([0.002, 0.002, 0.002, 1.5, 1.5, 1.5])
    return se3.inverse(X_WG_PIN) @ se3.exp(xi) @ se3.make_pose(None, np.array([0.0, 0.0, 0.15]))


@pytest.mark.parametrize("name", sorted(PINNED))
def test_particle_outcomes_equal_the_numpy_implementation(name):
    from uamp_drake.actions._geometry import part_geometry
    from uamp_drake.parts import get_part

    i1, i2, i3, sense, unstable, rest, failure, mean = PINNED[name]
    geom = part_geometry(get_part(name))
    tol = Tolerances.for_size(geom.size)
    _, reasons, contacts = place_poses(geom.hull_vertices, geom.cog, X_WG_PIN, _spread_particles(), tolerances=tol,
                                       geometry=geom, return_contacts=True)
    assert contacts.i1.tolist() == i1 and contacts.i2.tolist() == i2 and contacts.i3.tolist() == i3
    assert contacts.flip.tolist() == sense and not contacts.skip1.any()
    assert [UNSTABLE if u else "" for u in unstable] == reasons.tolist()
    X_WO = se3.make_pose(se3.rot_x(0.05), np.array([0.0, 0.0, 0.01])) @ se3.xyzrpy_to_matrix(np.array(rest))
    belief = PoseBelief(se3.inverse(X_WG_PIN) @ X_WO, np.diag([1e-6] * 3 + [0.02**2] * 3), "G")
    result = place_update(geom, belief, X_WG_PIN, rng=np.random.default_rng(11))
    assert result.failure_fraction == failure
    assert np.allclose(result.belief.mean[:3], mean, atol=2e-10)


def test_phase2_skipped_with_a_face_level_under_the_cog():
    # The CoG above a corner of the cube's bottom face, tilted by 1e-5 rad so that this corner is the lowest and
    # the face is level within the contact tolerance: no phase-2 rotation, the face ends flat down with the CoG on
    # its boundary (not strictly inside): unstable, as the numpy implementation decided. Phase 3 still levels it.
    box = trimesh.creation.box((0.03, 0.03, 0.03))
    corner = np.array([0.015, 0.015, -0.015])
    geom = PartGeometry.from_arrays(box.vertices, np.array([0.015, 0.015, 0.0]), box.faces)
    tol = Tolerances.for_size(geom.size)
    tilt = se3.rotation_about_axis(np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0), np.asarray(-1e-5))
    assert np.argmin(geom.hull_vertices @ tilt[2]) == np.argmin(np.linalg.norm(geom.hull_vertices - corner, axis=1))
    X_GO = se3.inverse(X_WG) @ se3.make_pose(tilt, np.array([0.0, 0.0, 0.1]))
    out, reasons, c = place_poses(geom.hull_vertices, geom.cog, X_WG, X_GO[None], tolerances=tol,
                                  return_contacts=True)
    assert c.skip1.tolist() == [True] and reasons.tolist() == [UNSTABLE]
    assert np.allclose((X_WG @ out[0])[:3, 2], [0.0, 0.0, 1.0], atol=2e-5)


def test_robust_min_angle_by_pseudo_angles_is_the_plain_rule():
    # robust_min_angle against evaluating every angle: the same index and angle (bit for bit), and the same
    # flat decision, with exact ties (a face landing at once), near-ties around tol, and flat thresholds at the
    # minimum itself.
    from uamp_drake.actions._geometry import pseudo_angles, robust_min_angle

    rng = np.random.default_rng(0)
    tol = 1e-9
    for trial in range(600):
        k = int(rng.integers(1, 40))
        base = rng.uniform(0.0, np.pi)
        # angles clustered within a few tol of each other (ties), some far, some exactly 0 or pi, some excluded
        steps = rng.integers(-3, 4, k) * (0.0 if trial % 3 == 0 else 0.7 * tol)  # every third trial: exact ties
        ang = np.where(rng.random(k) < 0.6, base + steps, rng.uniform(0, np.pi, k))
        ang[rng.random(k) < 0.05] = 0.0
        r = rng.uniform(1e-3, 1.0, k) if trial % 3 else np.ones(k)
        y, x = np.abs(r * np.sin(ang)), r * np.cos(ang)
        excluded = rng.random(k) < 0.2
        for sign in (1.0, -1.0):
            pseudo = np.array([np.inf if e else pseudo_angles(a, sign * b)[0] for a, b, e in zip(y, x, excluded,
                                                                                                   strict=True)])
            theta = np.where(excluded, np.inf, np.arctan2(y, sign * x))
            if np.isinf(theta.min()):
                continue
            want = int(robust_argmin(theta, tol))
            for flat in (-np.inf, 1e-4, theta.min(), np.nextafter(theta.min(), np.inf), theta.min() + 5e-14):
                got = robust_min_angle(pseudo, pseudo.min(), y, x, sign, tol, flat, np.empty(k, dtype=np.int64),
                                        np.empty(k))
                # compiled and numpy atan2 may differ in the last bit; ties are 0.3 tol apart from the tol boundary
                assert got[0] == want, (trial, sign)
                assert got[1] == pytest.approx(theta[want], abs=1e-15)
                assert got[2] == bool(theta.min() < flat) or abs(theta.min() - flat) < 1e-15, (trial, sign, flat)


def test_stability_test_is_strictly_inside():
    # _stable against the numpy strictly_inside on random contact sets, CoG inside, outside and on the boundary.
    from uamp_drake.actions.place import _Scratch, _stable

    rng = np.random.default_rng(1)
    tol = Tolerances.for_size(0.05)
    motion = np.eye(4)
    for _ in range(400):
        m = int(rng.integers(1, 30))
        xy = rng.normal(size=(m, 2)) * 0.01
        g = np.r_[rng.normal(size=2) * 0.008, 0.02]
        if rng.random() < 0.2:  # CoG on an edge or at a vertex
            a, b = rng.integers(0, m, 2)
            g[:2] = xy[a] + rng.choice([0.0, 0.5, 1.0]) * (xy[b] - xy[a])
        w = np.c_[xy, np.zeros(m)]
        w = np.vstack([w, np.c_[rng.normal(size=(5, 2)) * 0.01, rng.uniform(0.001, 0.03, 5)]])  # off the support
        scratch = _Scratch(len(w))
        scratch.w[:] = w.T
        got = _stable(g, motion, 0, tol.contact, tol.angle, tol.tie, scratch)
        want = strictly_inside(g[None, :2], xy[None], np.ones((1, m), bool), tol.angle, tol.tie)[0]
        assert got == want


def test_place_poses_bad_input():
    geom = cube()
    tol = Tolerances.for_size(geom.size)
    X_GO = (se3.inverse(X_WG) @ se3.make_pose(None, np.array([0.0, 0.0, 0.1])))[None]
    with pytest.raises(ValueError, match="on_balance"):
        place_poses(geom.hull_vertices, geom.cog, X_WG, X_GO, tolerances=tol, on_balance="coin")
    with pytest.raises(ValueError, match="X_GO"):
        place_poses(geom.hull_vertices, geom.cog, X_WG, X_GO[0], tolerances=tol)
    with pytest.raises(ValueError, match="vertices"):
        place_poses(geom.hull_vertices[:, :2], geom.cog, X_WG, X_GO, tolerances=tol)
    with pytest.raises(ValueError, match="cog"):
        place_poses(geom.hull_vertices, geom.cog[:2], X_WG, X_GO, tolerances=tol)
    with pytest.raises(ValueError, match="finite"):
        place_poses(geom.hull_vertices, geom.cog, X_WG, np.full_like(X_GO, np.nan), tolerances=tol)
