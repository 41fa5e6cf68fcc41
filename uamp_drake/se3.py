"""Batched closed-form SE(3) and SO(3) operations.

Every function accepts arrays with arbitrary leading (batch) axes: a twist is ``(..., 6)``, a pose
``(..., 4, 4)``, a rotation ``(..., 3, 3)``. Twists are ordered translation first, rotation second,
``xi = [rho; phi]`` (Barfoot & Furgale, T-RO 2014), and the hat map puts ``rho`` in the last column and
``phi`` in the skew block, exactly as eq. (1) of the paper prints it. Units: metres and radians.

No generic ``expm``/``logm`` is used: exp and log are closed forms (Rodrigues and the SE(3) left Jacobian)
with Taylor branches for small angles and a dedicated branch for rotation angles near pi.
"""

from __future__ import annotations

import numpy as np

_SMALL_ANGLE = 1e-3  # rad; below this the Taylor series (to 4th order) are exact to double precision
_NEAR_PI = 0.1  # rad; within this of pi the rotation axis is read from R + R^T (better conditioned)


def skew(v: np.ndarray) -> np.ndarray:
    """Skew matrix ``[v]x`` of ``(..., 3)`` vectors, shape ``(..., 3, 3)``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def unskew(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew` (reads the three lower-left entries)."""
    m = np.asarray(m, dtype=float)
    return np.stack([m[..., 2, 1], m[..., 0, 2], m[..., 1, 0]], axis=-1)


def hat(xi: np.ndarray) -> np.ndarray:
    """Twist ``(..., 6)`` -> se(3) matrix ``(..., 4, 4)``."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = skew(xi[..., 3:])
    out[..., :3, 3] = xi[..., :3]
    return out


def vee(m: np.ndarray) -> np.ndarray:
    """se(3) matrix ``(..., 4, 4)`` -> twist ``(..., 6)``; reads only the six defining entries."""
    m = np.asarray(m, dtype=float)
    return np.concatenate([m[..., :3, 3], unskew(m[..., :3, :3])], axis=-1)


def _angle_coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3 with small-angle series."""
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 2.0 * np.sin(t / 2.0) ** 2 / (t * t))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (t - np.sin(t)) / (t * t * t))
    return a, b, c


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation vector ``(..., 3)`` -> rotation matrix ``(..., 3, 3)`` (Rodrigues)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    a, b, _ = _angle_coefficients(theta)
    k = skew(phi)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def so3_log(rot: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(..., 3, 3)`` -> rotation vector ``(..., 3)`` with angle in [0, pi]."""
    rot = np.asarray(rot, dtype=float)
    cos_t = np.clip((np.trace(rot, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    w = unskew(rot - np.swapaxes(rot, -1, -2)) / 2.0  # = sin(theta) * axis
    theta = np.arctan2(np.linalg.norm(w, axis=-1), cos_t)  # well conditioned at 0 and pi
    small = theta < _SMALL_ANGLE
    near_pi = theta > np.pi - _NEAR_PI
    sin_t = np.sin(np.where(small | near_pi, 1.0, theta))
    # Generic: phi = theta / sin(theta) * w; small angles: series of theta / sin(theta).
    scale = np.where(small, 1.0 + theta**2 / 6.0 + 7.0 * theta**4 / 360.0, theta / sin_t)
    phi = scale[..., None] * w
    if np.any(near_pi):
        phi = np.where(near_pi[..., None], _so3_log_near_pi(rot, theta, w), phi)
    return phi


def _so3_log_near_pi(rot: np.ndarray, theta: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Axis from the symmetric part ``(R + R^T)/2 = cos t I + (1 - cos t) a a^T`` near t = pi."""
    cos_t = np.cos(theta)
    sym = (rot + np.swapaxes(rot, -1, -2)) / 2.0
    aat = (sym - cos_t[..., None, None] * np.eye(3)) / (1.0 - cos_t)[..., None, None]
    diag = np.diagonal(aat, axis1=-2, axis2=-1)
    col = np.argmax(diag, axis=-1)
    axis = np.take_along_axis(aat, col[..., None, None], axis=-1)[..., 0]
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    # Fix the sign with the (tiny but informative) antisymmetric part.
    sign = np.where(np.sum(axis * w, axis=-1) < 0.0, -1.0, 1.0)
    return (sign * theta)[..., None] * axis


def so3_left_jacobian(phi: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3), ``J = I + B [phi]x + C [phi]x^2``, shape ``(..., 3, 3)``."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    _, b, c = _angle_coefficients(theta)
    k = skew(phi)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + b[..., None, None] * k + c[..., None, None] * (k @ k)


def so3_left_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """Inverse left Jacobian of SO(3), ``I - [phi]x/2 + D [phi]x^2`` (valid for angles < 2 pi)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    d_generic = (1.0 - t * np.sin(t) / (4.0 * np.sin(t / 2.0) ** 2)) / (t * t)
    d = np.where(small, 1.0 / 12.0 + theta**2 / 720.0 + theta**4 / 30240.0, d_generic)
    k = skew(phi)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye - 0.5 * k + d[..., None, None] * (k @ k)


def exp(xi: np.ndarray) -> np.ndarray:
    """Twist ``(..., 6)`` -> pose ``(..., 4, 4)``: ``R = exp([phi]x)``, ``t = J_l(phi) rho``."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = so3_exp(xi[..., 3:])
    out[..., :3, 3] = np.einsum("...ij,...j->...i", so3_left_jacobian(xi[..., 3:]), xi[..., :3])
    out[..., 3, 3] = 1.0
    return out


def log(pose: np.ndarray) -> np.ndarray:
    """Pose ``(..., 4, 4)`` -> twist ``(..., 6)`` (principal branch, rotation angle in [0, pi])."""
    pose = np.asarray(pose, dtype=float)
    phi = so3_log(pose[..., :3, :3])
    rho = np.einsum("...ij,...j->...i", so3_left_jacobian_inv(phi), pose[..., :3, 3])
    return np.concatenate([rho, phi], axis=-1)


def inverse(pose: np.ndarray) -> np.ndarray:
    """Inverse of homogeneous transforms ``(..., 4, 4)`` using ``R^T``."""
    pose = np.asarray(pose, dtype=float)
    rot_t = np.swapaxes(pose[..., :3, :3], -1, -2)
    out = np.zeros_like(pose)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rot_t, pose[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def adjoint(pose: np.ndarray) -> np.ndarray:
    """Large adjoint ``Ad(T) = [[R, [t]x R], [0, R]]`` so that ``(Ad(T) u)^ = T u^ T^-1``."""
    pose = np.asarray(pose, dtype=float)
    rot = pose[..., :3, :3]
    out = np.zeros(pose.shape[:-2] + (6, 6))
    out[..., :3, :3] = rot
    out[..., 3:, 3:] = rot
    out[..., :3, 3:] = skew(pose[..., :3, 3]) @ rot
    return out


def ad(xi: np.ndarray) -> np.ndarray:
    """Small adjoint ``ad(xi) = [[[phi]x, [rho]x], [0, [phi]x]]`` so that ``(ad(xi) u)^ = [xi^, u^]``."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (6, 6))
    phi_x = skew(xi[..., 3:])
    out[..., :3, :3] = phi_x
    out[..., 3:, 3:] = phi_x
    out[..., :3, 3:] = skew(xi[..., :3])
    return out


def _q_block(xi: np.ndarray) -> np.ndarray:
    """The 3x3 block ``Q(rho, phi)`` of the SE(3) left Jacobian (Barfoot & Furgale eq. 102)."""
    rho, phi = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(phi, axis=-1)
    small = theta < 1e-2  # the series below are exact to ~1e-17 there; the closed forms cancel badly
    t = np.where(small, 1.0, theta)
    t2, t3, t4, t5 = t * t, t**3, t**4, t**5
    s, c = np.sin(t), np.cos(t)
    q2, q4 = theta**2, theta**4
    c1 = np.where(small, 1.0 / 6.0 - q2 / 120.0 + q4 / 5040.0, (t - s) / t3)
    c2 = np.where(small, 1.0 / 24.0 - q2 / 720.0 + q4 / 40320.0, (t2 + 2.0 * c - 2.0) / (2.0 * t4))
    c3 = np.where(
        small, 1.0 / 120.0 - q2 / 2520.0 + q4 / 120960.0, (2.0 * t - 3.0 * s + t * c) / (2.0 * t5)
    )
    px, rx = skew(phi), skew(rho)
    pr = px @ rx
    rp = rx @ px
    prp = pr @ px
    ppr = px @ pr
    rpp = rp @ px
    return (
        0.5 * rx
        + c1[..., None, None] * (pr + rp + prp)
        + c2[..., None, None] * (ppr + rpp - 3.0 * prp)
        + c3[..., None, None] * (prp @ px + px @ prp)
    )


def left_jacobian(xi: np.ndarray) -> np.ndarray:
    """Left Jacobian of SE(3), ``(..., 6, 6)``: ``exp((xi + d)^) ~ exp((J d)^) exp(xi^)``."""
    xi = np.asarray(xi, dtype=float)
    j = so3_left_jacobian(xi[..., 3:])
    out = np.zeros(xi.shape[:-1] + (6, 6))
    out[..., :3, :3] = j
    out[..., 3:, 3:] = j
    out[..., :3, 3:] = _q_block(xi)
    return out


def left_jacobian_inv(xi: np.ndarray) -> np.ndarray:
    """Inverse of :func:`left_jacobian` in closed form, ``[[J^-1, -J^-1 Q J^-1], [0, J^-1]]``."""
    xi = np.asarray(xi, dtype=float)
    j_inv = so3_left_jacobian_inv(xi[..., 3:])
    out = np.zeros(xi.shape[:-1] + (6, 6))
    out[..., :3, :3] = j_inv
    out[..., 3:, 3:] = j_inv
    out[..., :3, 3:] = -j_inv @ _q_block(xi) @ j_inv
    return out


def rotation_about_axis(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` about unit ``axis (..., 3)`` by ``angle (...)`` radians."""
    axis = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)
    return so3_exp(axis * angle[..., None])


def rot_x(angle: np.ndarray) -> np.ndarray:
    """Rotation about x by ``angle`` (radians), ``(..., 3, 3)``."""
    return rotation_about_axis(np.array([1.0, 0.0, 0.0]), np.asarray(angle, dtype=float))


def rot_y(angle: np.ndarray) -> np.ndarray:
    """Rotation about y by ``angle`` (radians), ``(..., 3, 3)``."""
    return rotation_about_axis(np.array([0.0, 1.0, 0.0]), np.asarray(angle, dtype=float))


def rot_z(angle: np.ndarray) -> np.ndarray:
    """Rotation about z by ``angle`` (radians), ``(..., 3, 3)``."""
    return rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.asarray(angle, dtype=float))


def make_pose(rotation: np.ndarray | None = None, translation: np.ndarray | None = None) -> np.ndarray:
    """Homogeneous ``(..., 4, 4)`` from a rotation ``(..., 3, 3)`` and/or translation ``(..., 3)``."""
    rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
    translation = np.zeros(3) if translation is None else np.asarray(translation, dtype=float)
    batch = np.broadcast_shapes(rotation.shape[:-2], translation.shape[:-1])
    out = np.zeros(batch + (4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def xyzrpy_to_matrix(p: np.ndarray) -> np.ndarray:
    """``(..., 6)`` = (x, y, z, roll, pitch, yaw) -> ``Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)``."""
    p = np.asarray(p, dtype=float)
    rot = rot_z(p[..., 5]) @ rot_y(p[..., 4]) @ rot_x(p[..., 3])
    return make_pose(rot, p[..., :3])


def matrix_to_xyzrpy(pose: np.ndarray) -> np.ndarray:
    """Inverse of :func:`xyzrpy_to_matrix` (pitch in [-pi/2, pi/2]; ill-conditioned at gimbal lock)."""
    pose = np.asarray(pose, dtype=float)
    rot = pose[..., :3, :3]
    pitch = np.arcsin(np.clip(-rot[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(rot[..., 2, 1], rot[..., 2, 2])
    yaw = np.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    return np.concatenate([pose[..., :3, 3], np.stack([roll, pitch, yaw], axis=-1)], axis=-1)


def is_rotation(rot: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """True where ``rot (..., 3, 3)`` is orthonormal with determinant +1 (within ``tol``)."""
    rot = np.asarray(rot, dtype=float)
    ortho = np.abs(rot @ np.swapaxes(rot, -1, -2) - np.eye(3)).max(axis=(-2, -1)) < tol
    return ortho & (np.abs(np.linalg.det(rot) - 1.0) < tol)
