"""Place: behaviour of the frictionless place model (paper §III-C-1), particle and linear modes."""

import numpy as np
import pytest
import trimesh

from uamp_drake import se3
from uamp_drake.actions._geometry import PartGeometry, Tolerances
from uamp_drake.actions.place import BALANCED_FIRST, BALANCED_SECOND, UNSTABLE, place_poses, place_update
from uamp_drake.belief import PoseBelief

R_TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
X_WG = se3.make_pose(R_TOP_DOWN, np.array([0.0, 0.0, 0.2]))


def cube(size=0.03):
    box = trimesh.creation.box((size, size, size))
    return PartGeometry.from_arrays(box.vertices, box.center_mass, box.faces)


def to_gripper(X_WO, cov_w):
    return PoseBelief(X_WO, cov_w, "W").transformed(se3.inverse(X_WG), "G")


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
                               split_rng=np.random.default_rng(1))
    assert BALANCED_SECOND not in set(reasons)
    assert len({tuple(np.round((X_WG @ o)[:3, 2], 6)) for o in out}) == 2
