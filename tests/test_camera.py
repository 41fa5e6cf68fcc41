"""PinholeCamera: projection, scaling, P3P calibration with disambiguation (ALGORITHMS.md §2.5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uamp_drake.camera import (
    CalibrationError,
    PinholeCamera,
    default_camera,
    p3p_candidates,
    reference_camera,
)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
INTR = dict(fx=1386.4278564453125, fy=1386.4278564453125, cx=980.115173398438,
            cy=534.3704833984375, width=1920, height=1080)
POINTS = np.array([[-0.369, -0.16, 0.0289], [-0.393, -0.1374, 0.0135], [-0.3676, -0.1147, 0.0288]])
PIXELS = np.array([[1096.40710449, 663.35202026], [1204.28242493, 740.49017334],
                   [1363.73980713, 666.20413208]])


def _rvec_tvec(X_WC: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    X_CW = np.linalg.inv(X_WC)
    return Rotation.from_matrix(X_CW[:3, :3]).as_rotvec(), X_CW[:3, 3]


def test_p3p_finds_both_reference_solutions():
    K = PinholeCamera(**INTR).K
    sols = p3p_candidates(POINTS, PIXELS, K)
    assert len(sols) == 2
    found = sorted((_rvec_tvec(X) for X in sols), key=lambda rt: rt[0][0], reverse=True)
    np.testing.assert_allclose(found[0][0], [1.175989, 1.170943, -1.215549], atol=2e-6)
    np.testing.assert_allclose(found[0][1], [0.184082, 0.035570, -0.131769], atol=2e-6)
    np.testing.assert_allclose(found[1][0], [-0.745592, -0.319327, -1.380760], atol=2e-6)
    np.testing.assert_allclose(found[1][1], [0.238619, -0.276929, 0.402692], atol=2e-6)


def test_reference_camera_picks_plausible_solution_s0():
    cam = reference_camera()
    np.testing.assert_allclose(cam.center_W, [-0.13227, -0.18279, 0.04007], atol=1e-5)
    assert cam.optical_axis_W[0] < -0.99  # looks along -x_W
    assert cam.reprojection_error(POINTS, PIXELS) < 1e-6
    # the reference's looked point is 10 cm *behind* the camera; ours is in front
    np.testing.assert_allclose(cam.X_WC[:3, :3] @ [0, 0, -0.1] + cam.center_W,
                               [-0.03238, -0.18397, 0.03557], atol=1e-4)
    _, depth = cam.project(cam.point_in_front(0.3))
    assert depth == pytest.approx(0.3)


def test_reference_camera_from_config_file():
    path = SHARED / "reference_vectors" / "estimator_config.yaml"
    if not path.exists():
        pytest.skip("shared reference vectors not available")
    np.testing.assert_allclose(reference_camera(path).X_WC, reference_camera().X_WC, atol=1e-12)


def test_three_points_ambiguity_is_an_error_and_initial_guess_decides():
    with pytest.raises(CalibrationError, match="plausible"):
        PinholeCamera.from_calibration_points(POINTS, PIXELS, INTR, min_center_z=None)
    s1_guess = np.eye(4)
    s1_guess[:3, 3] = (-0.5, -0.1, -0.17)
    cam = PinholeCamera.from_calibration_points(POINTS, PIXELS, INTR, initial_guess=s1_guess)
    np.testing.assert_allclose(cam.center_W, [-0.50505, -0.10955, -0.16944], atol=1e-5)
    with pytest.raises(CalibrationError, match="none"):
        PinholeCamera.from_calibration_points(POINTS, PIXELS, INTR, min_center_z=1.0)


def test_many_points_least_squares_recovers_pose():
    rng = np.random.default_rng(3)
    truth = PinholeCamera.look_at((0.5, -0.4, 0.6), (0.0, 0.0, 0.05), **INTR)
    pts = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.1], size=(8, 3))
    uv, depth = truth.project(pts)
    assert np.all(depth > 0)
    cam = PinholeCamera.from_calibration_points(pts, uv + rng.normal(0, 0.2, uv.shape), INTR)
    assert np.linalg.norm(cam.center_W - truth.center_W) < 5e-3
    assert cam.reprojection_error(pts, uv) < 1.0


def test_projection_and_scaling_consistent():
    cam = default_camera()
    p = cam.point_in_front(0.35)
    uv, depth = cam.project(p)
    np.testing.assert_allclose(uv, [cam.cx, cam.cy])
    assert depth == pytest.approx(0.35)
    q = p + cam.X_WC[:3, 0] * 0.01  # 1 cm to the right in the image
    uv_q, _ = cam.project(q)
    assert uv_q[0] == pytest.approx(cam.cx + cam.fx * 0.01 / 0.35)
    small = cam.scaled(0.25)
    assert (small.width, small.height) == (480, 270)
    uv_s, _ = small.project(q)
    np.testing.assert_allclose(uv_s + 0.5, 0.25 * (uv_q + 0.5))


def test_invalid_inputs():
    with pytest.raises(ValueError, match="focal"):
        PinholeCamera(fx=-1, fy=1, cx=0, cy=0, width=10, height=10)
    with pytest.raises(ValueError, match="rotation"):
        PinholeCamera(**INTR, X_WC=np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(CalibrationError, match="at least 3"):
        PinholeCamera.from_calibration_points(POINTS[:2], PIXELS[:2], INTR)
    with pytest.raises(CalibrationError, match="collinear"):
        PinholeCamera.from_calibration_points(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), PIXELS, INTR)
