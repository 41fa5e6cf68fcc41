"""Property tests of the batched SE(3) group operations (group axioms at 1e-8, NaN checks)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.linalg import expm

from uamp_drake import se3

finite = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
twists = arrays(np.float64, (6,), elements=finite)
unit = arrays(np.float64, (3,), elements=st.floats(-1, 1)).filter(lambda v: np.linalg.norm(v) > 1e-3)
ATOL = 1e-8


def _principal(xi: np.ndarray) -> np.ndarray:
    """Scale the rotation part into the principal branch (angle < pi)."""
    xi = xi.copy()
    theta = np.linalg.norm(xi[3:])
    if theta >= np.pi - 1e-3:
        xi[3:] *= (np.pi - 1e-3) / theta
    return xi


@given(twists)
def test_exp_matches_matrix_exponential(xi):
    assert np.allclose(se3.exp(xi), expm(se3.hat(xi)), atol=ATOL)


@given(twists)
def test_log_inverts_exp(xi):
    xi = _principal(xi)
    out = se3.log(se3.exp(xi))
    assert np.all(np.isfinite(out))
    assert np.allclose(out, xi, atol=ATOL)


@given(unit, st.sampled_from([0.0, 1e-12, 1e-8, 1e-5, 1e-3, 0.5]), arrays(np.float64, (3,), elements=finite))
def test_log_exp_round_trip_near_zero(axis, theta, rho):
    xi = np.concatenate([rho, axis / np.linalg.norm(axis) * theta])
    assert np.allclose(se3.log(se3.exp(xi)), xi, atol=ATOL)


@given(unit, st.sampled_from([1e-6, 1e-8, 1e-3, 0.05]), arrays(np.float64, (3,), elements=finite))
def test_log_exp_round_trip_near_pi(axis, gap, rho):
    xi = np.concatenate([rho, axis / np.linalg.norm(axis) * (np.pi - gap)])
    out = se3.log(se3.exp(xi))
    assert np.all(np.isfinite(out))
    assert np.allclose(out, xi, atol=ATOL)


def test_log_at_exactly_pi_is_a_valid_logarithm():
    xi = np.array([0.1, 0.2, 0.3, 0.0, 0.0, np.pi])
    assert np.allclose(se3.exp(se3.log(se3.exp(xi))), se3.exp(xi), atol=ATOL)


@given(twists, twists)
def test_adjoint_conjugates_hat(xi, u):
    pose = se3.exp(xi)
    lhs = se3.hat(se3.adjoint(pose) @ u)
    rhs = pose @ se3.hat(u) @ se3.inverse(pose)
    assert np.allclose(lhs, rhs, atol=ATOL)


@given(twists, twists)
def test_small_adjoint_is_lie_bracket(xi, u):
    a, b = se3.hat(xi), se3.hat(u)
    assert np.allclose(se3.hat(se3.ad(xi) @ u), a @ b - b @ a, atol=ATOL)


@given(twists, twists)
def test_group_axioms(xi1, xi2):
    a, b = se3.exp(xi1), se3.exp(xi2)
    assert np.allclose(a @ se3.inverse(a), np.eye(4), atol=ATOL)
    assert np.allclose(se3.inverse(a @ b), se3.inverse(b) @ se3.inverse(a), atol=ATOL)
    assert np.allclose(se3.adjoint(a @ b), se3.adjoint(a) @ se3.adjoint(b), atol=ATOL)
    assert se3.is_rotation(a[:3, :3])


def _numeric_left_jacobian(xi: np.ndarray, h: float = 1e-6) -> np.ndarray:
    base_inv = se3.inverse(se3.exp(xi))
    cols = []
    for e in np.eye(6):
        plus = se3.log(se3.exp(xi + h * e) @ base_inv)
        minus = se3.log(se3.exp(xi - h * e) @ base_inv)
        cols.append((plus - minus) / (2 * h))
    return np.stack(cols, axis=1)


@settings(max_examples=50)
@given(twists)
def test_left_jacobian_matches_central_differences(xi):
    xi = _principal(xi) * 0.8
    assert np.allclose(se3.left_jacobian(xi), _numeric_left_jacobian(xi), atol=1e-7)


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-4, 5e-3, 2e-2, 1.0])
def test_left_jacobian_branches_agree_with_differences(scale):
    xi = np.array([0.3, -0.2, 0.5, 0.6, -0.4, 0.7]) * np.r_[1, 1, 1, scale, scale, scale]
    assert np.allclose(se3.left_jacobian(xi), _numeric_left_jacobian(xi), atol=1e-7)


@given(twists)
def test_left_jacobian_inverse(xi):
    xi = _principal(xi)
    assert np.allclose(se3.left_jacobian_inv(xi) @ se3.left_jacobian(xi), np.eye(6), atol=ATOL)


@given(twists, twists)
def test_covariance_frame_change_round_trip(xi, a):
    cov = np.diag(np.abs(xi) + 1e-3)
    pose = se3.exp(a)
    ad_a = se3.adjoint(pose)
    ad_inv = se3.adjoint(se3.inverse(pose))
    assert np.allclose(ad_inv @ (ad_a @ cov @ ad_a.T) @ ad_inv.T, cov, atol=ATOL)


def test_batched_shapes():
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(5, 7, 6))
    assert se3.exp(xi).shape == (5, 7, 4, 4)
    assert se3.log(se3.exp(xi)).shape == (5, 7, 6)
    assert se3.adjoint(se3.exp(xi)).shape == (5, 7, 6, 6)
    assert se3.left_jacobian(xi).shape == (5, 7, 6, 6)


@given(arrays(np.float64, (6,), elements=st.floats(-1.4, 1.4)))
def test_xyzrpy_round_trip(p):
    pose = se3.xyzrpy_to_matrix(p)
    assert np.allclose(se3.matrix_to_xyzrpy(pose), p, atol=ATOL)


def test_xyzrpy_convention_is_trans_rz_ry_rx():
    p = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    expected = np.eye(4)
    expected[:3, :3] = se3.rot_z(0.3) @ se3.rot_y(0.2) @ se3.rot_x(0.1)
    expected[:3, 3] = p[:3]
    assert np.allclose(se3.xyzrpy_to_matrix(p), expected)
    assert np.allclose(se3.rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0])


def test_nan_propagates_instead_of_hiding():
    out = se3.exp(np.array([np.nan, 0, 0, 0, 0, 0]))
    assert np.isnan(out).any()


# --- compiled kernels: branch boundaries against independent references -----------------------------------

# Each branch threshold of the closed forms (Taylor below 1e-3 rad, Q-block series below 1e-2 rad, the axis
# from R + R^T within 0.1 rad of pi), approached from both sides.
BOUNDARY_ANGLES = [t * (1.0 + s) for t in (1e-3, 1e-2, np.pi - 0.1) for s in (-1e-9, 1e-9)]
AXIS = np.array([0.36, -0.48, 0.8])  # unit
RHO = np.array([0.3, -0.7, 0.2])


def _series_left_jacobian(xi: np.ndarray, terms: int = 60) -> np.ndarray:
    """``J_l(xi) = sum_n ad(xi)^n / (n + 1)!``, branch-free (converges for every xi)."""
    a = se3.ad(xi)
    term = np.eye(6)
    total = np.eye(6)
    for n in range(1, terms):
        term = term @ a / (n + 1)
        total = total + term
    return total


@pytest.mark.parametrize("theta", BOUNDARY_ANGLES)
def test_kernels_match_branch_free_references_at_branch_boundaries(theta):
    xi = np.concatenate([RHO, AXIS * theta])
    assert np.allclose(se3.exp(xi), expm(se3.hat(xi)), rtol=0, atol=1e-13)
    assert np.allclose(se3.so3_exp(xi[3:]), expm(se3.skew(xi[3:])), rtol=0, atol=1e-13)
    series = _series_left_jacobian(xi)
    # Just above 1e-2 rad the Q-block closed forms (e.g. (2t - 3 sin t + t cos t) / 2t^5) lose ~5 digits to
    # cancellation: that is where the series branch ends, so the Q block is good to ~1e-12 there, 1e-13 elsewhere.
    q_atol = 3e-12 if 1e-2 < theta < 1.1e-2 else 1e-13
    assert np.allclose(se3.left_jacobian(xi), series, rtol=0, atol=q_atol)
    assert np.allclose(se3.left_jacobian_inv(xi), np.linalg.inv(series), rtol=0, atol=q_atol)
    assert np.allclose(se3.so3_left_jacobian(xi[3:]), series[:3, :3], rtol=0, atol=1e-13)
    assert np.allclose(se3.so3_left_jacobian_inv(xi[3:]), np.linalg.inv(series[:3, :3]), rtol=0, atol=1e-12)
    assert np.allclose(se3.log(expm(se3.hat(xi))), xi, rtol=0, atol=1e-12)
    assert np.allclose(se3.so3_log(expm(se3.skew(xi[3:]))), xi[3:], rtol=0, atol=1e-12)


@pytest.mark.parametrize("threshold", [1e-3, 1e-2, np.pi - 0.1])
def test_kernels_are_continuous_across_branch_thresholds(threshold):
    below, above = (np.concatenate([RHO, AXIS * (threshold + d)]) for d in (-1e-14, 1e-14))
    for f in (se3.exp, se3.left_jacobian, se3.left_jacobian_inv):
        assert np.abs(f(below) - f(above)).max() < 3e-12
    assert np.abs(se3.log(se3.exp(below)) - se3.log(se3.exp(above))).max() < 3e-12


def test_batched_kernels_equal_elementwise_calls_for_any_layout():
    rng = np.random.default_rng(3)
    xi = rng.normal(size=(6, 4, 6))[:, ::2]  # a non-contiguous (6, 2, 6) view
    poses = se3.exp(xi)
    poses.setflags(write=False)  # read-only input (a belief's mean is frozen)
    for i in range(6):
        for j in range(2):
            assert np.array_equal(se3.exp(xi[i, j]), poses[i, j])
            assert np.array_equal(se3.log(poses)[i, j], se3.log(poses[i, j]))
    assert se3.inverse(poses).shape == (6, 2, 4, 4)
    assert np.allclose(se3.inverse(poses) @ poses, np.eye(4), atol=1e-12)
    assert se3.is_rotation(poses[..., :3, :3]).shape == (6, 2)
    assert se3.exp(np.zeros((0, 6))).shape == (0, 4, 4)


def test_wrong_trailing_shapes_are_rejected_by_name():
    with pytest.raises(ValueError, match=r"twist must have shape \(\.\.\., 6\), got \(5,\)"):
        se3.exp(np.zeros(5))
    with pytest.raises(ValueError, match="pose must have shape"):
        se3.log(np.eye(3))
    with pytest.raises(ValueError, match="rotation matrix must have shape"):
        se3.is_rotation(np.eye(4))


def test_nan_propagates_through_log_and_jacobians():
    pose = np.eye(4)
    pose[0, 0] = np.nan
    assert np.isnan(se3.log(pose)).all()
    bad = np.array([0.1, 0.2, 0.3, np.nan, 0.0, 0.0])
    assert np.isnan(se3.left_jacobian_inv(bad)).any()
    assert np.isnan(se3.left_jacobian(bad)).any()
    assert not se3.is_rotation(np.full((3, 3), np.nan))
