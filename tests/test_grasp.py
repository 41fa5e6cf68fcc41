"""Grasp: behaviour of the flat-pad grasp model (paper §III-C-2), particle and linear modes."""

import numpy as np
import pytest
import trimesh

from uamp_drake import se3
from uamp_drake.actions._geometry import PartGeometry
from uamp_drake.actions.grasp import CANNOT_GRASP, grasp_update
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
