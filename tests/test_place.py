"""Place: behaviour of the frictionless place model (paper §III-C-1), particle and linear modes."""

import numpy as np
import pytest
import trimesh

from uamp_drake import se3
from uamp_drake.actions._geometry import PartGeometry
from uamp_drake.actions.place import BALANCED_FIRST, UNSTABLE, place_poses, place_update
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
