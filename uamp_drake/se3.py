"""Batched closed-form SE(3) and SO(3) operations.

Every function accepts arrays with arbitrary leading (batch) axes: a twist is ``(..., 6)``, a pose
``(..., 4, 4)``, a rotation ``(..., 3, 3)``. Twists are ordered translation first, rotation second,
``xi = [rho; phi]`` (Barfoot & Furgale, T-RO 2014), and the hat map puts ``rho`` in the last column and
``phi`` in the skew block, exactly as eq. (1) of the paper prints it. Units: metres and radians.

No generic ``expm``/``logm`` is used: exp and log are closed forms (Rodrigues and the SE(3) left Jacobian)
with Taylor branches for small angles and a dedicated branch for rotation angles near pi.

The group maps are compiled numba kernels over a flat batch ``(M, ...)``: the public functions reshape their
input to ``(M, ...)``, call the kernel and reshape back. The per-element helpers (``_*_into``) are the single
implementation of each formula; :mod:`uamp_drake.belief` calls them from its own fused kernels. NaN inputs
propagate to NaN outputs (every branch test is false for NaN, so the generic closed form runs).

Numba caches a kernel per file and does not notice edits to helpers it inlines from *other* files: after
changing a helper here, delete the on-disk caches of the kernels that use them (``__pycache__/*.nbi`` and
``*.nbc`` of ``uamp_drake/belief.py`` and ``uamp_drake/actions/_fit.py``); a fresh clone (CI) compiles anew.
"""

from __future__ import annotations

import numba
import numpy as np

_SMALL_ANGLE = 1e-3  # rad; below this the Taylor series (to 4th order) are exact to double precision
_NEAR_PI = 0.1  # rad; within this of pi the rotation axis is read from R + R^T (better conditioned)
_Q_SERIES = 1e-2  # rad; below this the Q-block series are exact to ~1e-17, the closed forms cancel badly

#: numba options of every kernel: cached on disk; numpy's float semantics (x / 0 -> inf, no exception check).
_JIT = {"cache": True, "error_model": "numpy"}
#: Kernel argument types: inputs are C-contiguous float64 arrays, read-only allowed (writeable ones convert).
_IN1, _IN2, _IN3 = (numba.types.Array(numba.float64, n, "C", readonly=True) for n in (1, 2, 3))
_OUT2, _OUT3 = numba.float64[:, ::1], numba.float64[:, :, ::1]


# --- per-element helpers (the one implementation of each closed form) -------------------------------------


@numba.njit(inline="always", **_JIT)
def _angle_coefficients(theta: float) -> tuple[float, float, float]:
    """A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3, Taylor series below ``_SMALL_ANGLE``."""
    if theta < _SMALL_ANGLE:
        t2 = theta * theta
        return (
            1.0 - t2 / 6.0 + t2 * t2 / 120.0,
            0.5 - t2 / 24.0 + t2 * t2 / 720.0,
            1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0,
        )
    s = np.sin(theta)
    h = np.sin(theta / 2.0)
    return s / theta, 2.0 * h * h / (theta * theta), (theta - s) / (theta * theta * theta)


@numba.njit(inline="always", **_JIT)
def _jl_inv_coefficient(theta: float) -> float:
    """D of ``J_l^-1 = I - [phi]x / 2 + D [phi]x^2``: ``(1 - t sin t / (4 sin^2(t/2))) / t^2``."""
    if theta < _SMALL_ANGLE:
        t2 = theta * theta
        return 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    h = np.sin(theta / 2.0)
    return (1.0 - theta * np.sin(theta) / (4.0 * h * h)) / (theta * theta)


@numba.njit(inline="always", **_JIT)
def _q_coefficients(theta: float) -> tuple[float, float, float]:
    """The three scalar coefficients of the SE(3) Q block, series below ``_Q_SERIES``."""
    if theta < _Q_SERIES:
        q2 = theta * theta
        q4 = q2 * q2
        return (
            1.0 / 6.0 - q2 / 120.0 + q4 / 5040.0,
            1.0 / 24.0 - q2 / 720.0 + q4 / 40320.0,
            1.0 / 120.0 - q2 / 2520.0 + q4 / 120960.0,
        )
    s, c = np.sin(theta), np.cos(theta)
    t2 = theta * theta
    t3 = t2 * theta
    return (theta - s) / t3, (t2 + 2.0 * c - 2.0) / (2.0 * t2 * t2), (2.0 * theta - 3.0 * s + theta * c) / (
        2.0 * t3 * t2
    )


@numba.njit(inline="always", **_JIT)
def _norm3(v: np.ndarray) -> float:
    return np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@numba.njit(inline="always", **_JIT)
def _rodrigues_into(phi: np.ndarray, c1: float, c2: float, out: np.ndarray) -> None:
    """``out (3, 3) = I + c1 [phi]x + c2 [phi]x^2`` (``[phi]x^2 = phi phi^T - |phi|^2 I``)."""
    x, y, z = phi[0], phi[1], phi[2]
    out[0, 0] = 1.0 - c2 * (y * y + z * z)
    out[1, 1] = 1.0 - c2 * (x * x + z * z)
    out[2, 2] = 1.0 - c2 * (x * x + y * y)
    out[0, 1] = -c1 * z + c2 * x * y
    out[1, 0] = c1 * z + c2 * x * y
    out[0, 2] = c1 * y + c2 * x * z
    out[2, 0] = -c1 * y + c2 * x * z
    out[1, 2] = -c1 * x + c2 * y * z
    out[2, 1] = c1 * x + c2 * y * z


@numba.njit(inline="always", **_JIT)
def _rodrigues_apply(phi: np.ndarray, c1: float, c2: float, v: np.ndarray, out: np.ndarray) -> None:
    """``out (3,) = (I + c1 [phi]x + c2 [phi]x^2) v`` via cross products (``out`` must not alias ``v``)."""
    a0 = phi[1] * v[2] - phi[2] * v[1]
    a1 = phi[2] * v[0] - phi[0] * v[2]
    a2 = phi[0] * v[1] - phi[1] * v[0]
    b0 = phi[1] * a2 - phi[2] * a1
    b1 = phi[2] * a0 - phi[0] * a2
    b2 = phi[0] * a1 - phi[1] * a0
    out[0] = v[0] + c1 * a0 + c2 * b0
    out[1] = v[1] + c1 * a1 + c2 * b1
    out[2] = v[2] + c1 * a2 + c2 * b2


@numba.njit(inline="always", **_JIT)
def _mm3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b`` for 3x3 views (``out`` must not alias ``a`` or ``b``)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@numba.njit(inline="always", **_JIT)
def _exp_into(xi: np.ndarray, out: np.ndarray) -> None:
    """``out (4, 4) = exp(xi^)``: ``R = exp([phi]x)``, ``t = J_l(phi) rho``."""
    phi = xi[3:]
    a, b, c = _angle_coefficients(_norm3(phi))
    _rodrigues_into(phi, a, b, out[:3, :3])
    _rodrigues_apply(phi, b, c, xi[:3], out[:3, 3])
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@numba.njit(inline="always", **_JIT)
def _so3_log_into(rot: np.ndarray, out: np.ndarray) -> None:
    """``out (3,) = log(R)``, angle in [0, pi]; near pi the axis comes from ``(R + R^T) / 2``."""
    cos_t = (rot[0, 0] + rot[1, 1] + rot[2, 2] - 1.0) / 2.0
    if cos_t > 1.0:  # written as two tests so that NaN passes through unchanged
        cos_t = 1.0
    elif cos_t < -1.0:
        cos_t = -1.0
    w0 = (rot[2, 1] - rot[1, 2]) / 2.0  # w = sin(theta) * axis
    w1 = (rot[0, 2] - rot[2, 0]) / 2.0
    w2 = (rot[1, 0] - rot[0, 1]) / 2.0
    theta = np.arctan2(np.sqrt(w0 * w0 + w1 * w1 + w2 * w2), cos_t)  # well conditioned at 0 and pi
    if theta > np.pi - _NEAR_PI:
        # (R + R^T)/2 = cos t I + (1 - cos t) a a^T: take the column of a a^T with the largest diagonal.
        c = np.cos(theta)
        inv = 1.0 / (1.0 - c)
        col = 0
        best = (rot[0, 0] - c) * inv
        for k in range(1, 3):
            d = (rot[k, k] - c) * inv
            if d > best:
                best = d
                col = k
        for i in range(3):
            sym = (rot[i, col] + rot[col, i]) / 2.0
            out[i] = (sym - c) * inv if i == col else sym * inv
        n = _norm3(out)
        sign = -1.0 if out[0] * w0 + out[1] * w1 + out[2] * w2 < 0.0 else 1.0
        scale = sign * theta / n
    elif theta < _SMALL_ANGLE:
        scale = 1.0 + theta * theta / 6.0 + 7.0 * theta**4 / 360.0  # series of theta / sin(theta)
        out[0], out[1], out[2] = w0, w1, w2
    else:
        scale = theta / np.sin(theta)
        out[0], out[1], out[2] = w0, w1, w2
    out[0] *= scale
    out[1] *= scale
    out[2] *= scale


@numba.njit(inline="always", **_JIT)
def _log_into(pose: np.ndarray, out: np.ndarray) -> None:
    """``out (6,) = log(pose)``: ``phi = log(R)``, ``rho = J_l^-1(phi) t``."""
    phi = out[3:]
    _so3_log_into(pose[:3, :3], phi)
    _rodrigues_apply(phi, -0.5, _jl_inv_coefficient(_norm3(phi)), pose[:3, 3], out[:3])


@numba.njit(inline="always", **_JIT)
def _q_block_into(xi: np.ndarray, out: np.ndarray) -> None:
    """The 3x3 block ``Q(rho, phi)`` of the SE(3) left Jacobian (Barfoot & Furgale eq. 102).

    ``Q = [rho]x / 2 + c1 (PR + RP + PRP) + c2 (PPR + RPP - 3 PRP) + c3 (PRPP + PPRP)`` with ``P = [phi]x``,
    ``R = [rho]x``, evaluated without matrix products through ``[a]x [b]x = b a^T - (a.b) I``: with
    ``s = phi.rho`` and ``u = phi x rho``, ``PRP = -s P``, ``PPR = u phi^T - s P``, ``RPP = -phi u^T - s P``.
    """
    c1, c2, c3 = _q_coefficients(_norm3(xi[3:]))
    r0, r1, r2 = xi[0], xi[1], xi[2]
    p0, p1, p2 = xi[3], xi[4], xi[5]
    s = p0 * r0 + p1 * r1 + p2 * r2
    u0, u1, u2 = p1 * r2 - p2 * r1, p2 * r0 - p0 * r2, p0 * r1 - p1 * r0
    theta2 = p0 * p0 + p1 * p1 + p2 * p2
    rho = (r0, r1, r2)
    phi = (p0, p1, p2)
    u = (u0, u1, u2)
    # Non-skew terms: c1 (rho phi^T + phi rho^T - 2 s I) + c2 (u phi^T - phi u^T) - 2 c3 s (phi phi^T - |phi|^2 I).
    for i in range(3):
        for j in range(3):
            out[i, j] = (
                c1 * (rho[i] * phi[j] + phi[i] * rho[j])
                + c2 * (u[i] * phi[j] - phi[i] * u[j])
                - 2.0 * c3 * s * phi[i] * phi[j]
            )
        out[i, i] += 2.0 * s * (c3 * theta2 - c1)
    # Skew terms: R / 2 + (c2 - c1) s P = [v]x with v = rho / 2 + (c2 - c1) s phi.
    k = (c2 - c1) * s
    v0, v1, v2 = 0.5 * r0 + k * p0, 0.5 * r1 + k * p1, 0.5 * r2 + k * p2
    out[0, 1] -= v2
    out[0, 2] += v1
    out[1, 0] += v2
    out[1, 2] -= v0
    out[2, 0] -= v1
    out[2, 1] += v0


@numba.njit(inline="always", **_JIT)
def _repeat_diagonal_block(out: np.ndarray) -> None:
    """Copy the top-left 3x3 block of ``out (6, 6)`` to the bottom right and zero the bottom left."""
    for i in range(3):
        for j in range(3):
            out[3 + i, 3 + j] = out[i, j]
            out[3 + i, j] = 0.0


@numba.njit(inline="always", **_JIT)
def _left_jacobian_into(xi: np.ndarray, out: np.ndarray) -> None:
    """``out (6, 6) = [[J, Q], [0, J]]``."""
    _, b, c = _angle_coefficients(_norm3(xi[3:]))
    _rodrigues_into(xi[3:], b, c, out[:3, :3])
    _repeat_diagonal_block(out)
    _q_block_into(xi, out[:3, 3:])


@numba.njit(inline="always", **_JIT)
def _left_jacobian_inv_into(xi: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """``out (6, 6) = [[J^-1, -J^-1 Q J^-1], [0, J^-1]]``; ``work`` is scratch of shape (2, 3, 3)."""
    j_inv = out[:3, :3]
    _rodrigues_into(xi[3:], -0.5, _jl_inv_coefficient(_norm3(xi[3:])), j_inv)
    _repeat_diagonal_block(out)
    q, tmp = work[0], work[1]
    _q_block_into(xi, q)
    _mm3(j_inv, q, tmp)
    _mm3(tmp, j_inv, q)
    for i in range(3):
        for j in range(3):
            out[i, 3 + j] = -q[i, j]


@numba.njit(inline="always", **_JIT)
def _inverse_into(pose: np.ndarray, out: np.ndarray) -> None:
    """``out (4, 4) = pose^-1 = [[R^T, -R^T t], [0, 1]]``."""
    for i in range(3):
        for j in range(3):
            out[i, j] = pose[j, i]
        out[i, 3] = -(pose[0, i] * pose[0, 3] + pose[1, i] * pose[1, 3] + pose[2, i] * pose[2, 3])
        out[3, i] = 0.0
    out[3, 3] = 1.0


@numba.njit(inline="always", **_JIT)
def _adjoint_into(pose: np.ndarray, out: np.ndarray) -> None:
    """``out (6, 6) = Ad(T) = [[R, [t]x R], [0, R]]``."""
    t0, t1, t2 = pose[0, 3], pose[1, 3], pose[2, 3]
    for j in range(3):
        r0, r1, r2 = pose[0, j], pose[1, j], pose[2, j]
        for i in range(3):
            out[i, j] = pose[i, j]
            out[3 + i, 3 + j] = pose[i, j]
            out[3 + i, j] = 0.0
        out[0, 3 + j] = t1 * r2 - t2 * r1  # column j of [t]x R is t x R[:, j]
        out[1, 3 + j] = t2 * r0 - t0 * r2
        out[2, 3 + j] = t0 * r1 - t1 * r0


@numba.njit(inline="always", **_JIT)
def _det3(r: np.ndarray) -> float:
    """Determinant of a 3x3 (view) by cofactors."""
    return (
        r[0, 0] * (r[1, 1] * r[2, 2] - r[1, 2] * r[2, 1])
        - r[0, 1] * (r[1, 0] * r[2, 2] - r[1, 2] * r[2, 0])
        + r[0, 2] * (r[1, 0] * r[2, 1] - r[1, 1] * r[2, 0])
    )


@numba.njit(inline="always", **_JIT)
def _is_rotation_one(r: np.ndarray, tol: float) -> bool:
    """``max |R R^T - I| < tol`` and ``|det R - 1| < tol`` for one 3x3 (view); False for NaN."""
    for i in range(3):
        for j in range(3):
            dot = r[i, 0] * r[j, 0] + r[i, 1] * r[j, 1] + r[i, 2] * r[j, 2]
            if not abs(dot - (1.0 if i == j else 0.0)) < tol:
                return False
    return abs(_det3(r) - 1.0) < tol


# --- batched kernels over a flat batch (M, ...) -------------------------------------------------------------
# Explicit signatures compile (or load from the cache) at import, not inside the first (possibly timed) call.


@numba.njit(_OUT3(_IN2), **_JIT)
def _so3_exp_kernel(phi: np.ndarray) -> np.ndarray:
    out = np.empty((phi.shape[0], 3, 3))
    for i in range(phi.shape[0]):
        a, b, _ = _angle_coefficients(_norm3(phi[i]))
        _rodrigues_into(phi[i], a, b, out[i])
    return out


@numba.njit(_OUT2(_IN3), **_JIT)
def _so3_log_kernel(rot: np.ndarray) -> np.ndarray:
    out = np.empty((rot.shape[0], 3))
    for i in range(rot.shape[0]):
        _so3_log_into(rot[i], out[i])
    return out


@numba.njit(_OUT3(_IN2, numba.boolean), **_JIT)
def _so3_left_jacobian_kernel(phi: np.ndarray, inverse: bool) -> np.ndarray:
    out = np.empty((phi.shape[0], 3, 3))
    for i in range(phi.shape[0]):
        theta = _norm3(phi[i])
        if inverse:
            _rodrigues_into(phi[i], -0.5, _jl_inv_coefficient(theta), out[i])
        else:
            _, b, c = _angle_coefficients(theta)
            _rodrigues_into(phi[i], b, c, out[i])
    return out


@numba.njit(_OUT3(_IN2), **_JIT)
def _exp_kernel(xi: np.ndarray) -> np.ndarray:
    out = np.empty((xi.shape[0], 4, 4))
    for i in range(xi.shape[0]):
        _exp_into(xi[i], out[i])
    return out


@numba.njit(_OUT2(_IN3), **_JIT)
def _log_kernel(pose: np.ndarray) -> np.ndarray:
    out = np.empty((pose.shape[0], 6))
    for i in range(pose.shape[0]):
        _log_into(pose[i], out[i])
    return out


@numba.njit(_OUT3(_IN2, numba.boolean), **_JIT)
def _left_jacobian_kernel(xi: np.ndarray, inverse: bool) -> np.ndarray:
    out = np.empty((xi.shape[0], 6, 6))
    work = np.empty((2, 3, 3))
    for i in range(xi.shape[0]):
        if inverse:
            _left_jacobian_inv_into(xi[i], out[i], work)
        else:
            _left_jacobian_into(xi[i], out[i])
    return out


@numba.njit(_OUT3(_IN3), **_JIT)
def _inverse_kernel(pose: np.ndarray) -> np.ndarray:
    out = np.empty((pose.shape[0], 4, 4))
    for i in range(pose.shape[0]):
        _inverse_into(pose[i], out[i])
    return out


@numba.njit(_OUT3(_IN3), **_JIT)
def _adjoint_kernel(pose: np.ndarray) -> np.ndarray:
    out = np.empty((pose.shape[0], 6, 6))
    for i in range(pose.shape[0]):
        _adjoint_into(pose[i], out[i])
    return out


@numba.njit(numba.boolean[::1](_IN3, numba.float64), **_JIT)
def _is_rotation_kernel(rot: np.ndarray, tol: float) -> np.ndarray:
    out = np.empty(rot.shape[0], dtype=np.bool_)
    for k in range(rot.shape[0]):
        out[k] = _is_rotation_one(rot[k], tol)
    return out


def _flat(x: np.ndarray, tail: tuple[int, ...], name: str) -> tuple[np.ndarray, tuple[int, ...]]:
    """``x`` as a contiguous float ``(M, *tail)`` array and its batch shape; clear error on a bad shape."""
    x = np.asarray(x, dtype=float)
    k = len(tail)
    if x.ndim < k or x.shape[x.ndim - k :] != tail:
        raise ValueError(f"{name} must have shape (..., {', '.join(map(str, tail))}), got {x.shape}")
    batch = x.shape[: x.ndim - k]
    return np.ascontiguousarray(x.reshape((-1,) + tail)), batch


# --- public API ---------------------------------------------------------------------------------------------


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


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation vector ``(..., 3)`` -> rotation matrix ``(..., 3, 3)`` (Rodrigues)."""
    flat, batch = _flat(phi, (3,), "rotation vector")
    return _so3_exp_kernel(flat).reshape(batch + (3, 3))


def so3_log(rot: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(..., 3, 3)`` -> rotation vector ``(..., 3)`` with angle in [0, pi]."""
    flat, batch = _flat(rot, (3, 3), "rotation matrix")
    return _so3_log_kernel(flat).reshape(batch + (3,))


def so3_left_jacobian(phi: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3), ``J = I + B [phi]x + C [phi]x^2``, shape ``(..., 3, 3)``."""
    flat, batch = _flat(phi, (3,), "rotation vector")
    return _so3_left_jacobian_kernel(flat, False).reshape(batch + (3, 3))


def so3_left_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """Inverse left Jacobian of SO(3), ``I - [phi]x/2 + D [phi]x^2`` (valid for angles < 2 pi)."""
    flat, batch = _flat(phi, (3,), "rotation vector")
    return _so3_left_jacobian_kernel(flat, True).reshape(batch + (3, 3))


def exp(xi: np.ndarray) -> np.ndarray:
    """Twist ``(..., 6)`` -> pose ``(..., 4, 4)``: ``R = exp([phi]x)``, ``t = J_l(phi) rho``."""
    flat, batch = _flat(xi, (6,), "twist")
    return _exp_kernel(flat).reshape(batch + (4, 4))


def log(pose: np.ndarray) -> np.ndarray:
    """Pose ``(..., 4, 4)`` -> twist ``(..., 6)`` (principal branch, rotation angle in [0, pi])."""
    flat, batch = _flat(pose, (4, 4), "pose")
    return _log_kernel(flat).reshape(batch + (6,))


def inverse(pose: np.ndarray) -> np.ndarray:
    """Inverse of homogeneous transforms ``(..., 4, 4)`` using ``R^T``."""
    flat, batch = _flat(pose, (4, 4), "pose")
    return _inverse_kernel(flat).reshape(batch + (4, 4))


def adjoint(pose: np.ndarray) -> np.ndarray:
    """Large adjoint ``Ad(T) = [[R, [t]x R], [0, R]]`` so that ``(Ad(T) u)^ = T u^ T^-1``."""
    flat, batch = _flat(pose, (4, 4), "pose")
    return _adjoint_kernel(flat).reshape(batch + (6, 6))


def ad(xi: np.ndarray) -> np.ndarray:
    """Small adjoint ``ad(xi) = [[[phi]x, [rho]x], [0, [phi]x]]`` so that ``(ad(xi) u)^ = [xi^, u^]``."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (6, 6))
    phi_x = skew(xi[..., 3:])
    out[..., :3, :3] = phi_x
    out[..., 3:, 3:] = phi_x
    out[..., :3, 3:] = skew(xi[..., :3])
    return out


def left_jacobian(xi: np.ndarray) -> np.ndarray:
    """Left Jacobian of SE(3), ``(..., 6, 6)``: ``exp((xi + d)^) ~ exp((J d)^) exp(xi^)``."""
    flat, batch = _flat(xi, (6,), "twist")
    return _left_jacobian_kernel(flat, False).reshape(batch + (6, 6))


def left_jacobian_inv(xi: np.ndarray) -> np.ndarray:
    """Inverse of :func:`left_jacobian` in closed form, ``[[J^-1, -J^-1 Q J^-1], [0, J^-1]]``."""
    flat, batch = _flat(xi, (6,), "twist")
    return _left_jacobian_kernel(flat, True).reshape(batch + (6, 6))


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
    """True where ``rot (..., 3, 3)`` is orthonormal with determinant +1 (within ``tol``); False for NaN."""
    flat, batch = _flat(rot, (3, 3), "rotation matrix")
    return _is_rotation_kernel(flat, float(tol)).reshape(batch)[()]
