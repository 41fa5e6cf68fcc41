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
