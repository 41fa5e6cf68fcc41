"""Shared geometry for the extrinsic action models (Place, Grasp, Push).

The numpy functions are batched over leading axes (particles) and, where marked *complex-safe*, accept complex
arrays so that the linearised modes can differentiate the outcome maps by the **complex step**
(``f'(x) = Im f(x + i h) / h`` with ``h = 1e-30``). Complex-step derivatives are exact to machine precision
(no subtractive cancellation), which is why we use them instead of finite differences (ALGORITHMS.md §3.4).
Branch decisions (signs, comparisons) are always taken on the real part. The compiled (numba) helpers work on one
particle's arrays and are called from the grasp and push kernels: :func:`atan2_cs` (complex-safe scalar
``atan2``, also the ufunc :func:`atan2`), :func:`hulls_intersect`, :func:`caliper_row`, :func:`mm4_into` and
:func:`transform_coordinate_rows`, :func:`transform_point_into` (also used by the place kernel). Numba caches a kernel
per file and does not notice edits to helpers it compiles in from other files: after changing one of these,
delete the ``__pycache__/*.nbi``/``*.nbc`` caches of ``grasp``, ``push`` and ``place`` too.

Tolerances (ALGORITHMS.md §10.3 fix): the reference compares float32-mesh coordinates with an absolute 1e-9 m,
which fails on CAD faces that are coplanar only to 1e-7…1e-6 m, and uses an absolute 1 mm acceptance slack that is
huge for small parts. :class:`Tolerances` scales every threshold with the part size instead; the reference values
stay available as :meth:`Tolerances.reference` for the conformance tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numba
import numpy as np

from uamp_drake.actions._parallel import block, row_chunks
from uamp_drake.se3 import _JIT, _inverse_into

COMPLEX_STEP = 1e-30
#: Bound [rad] on the rounding of computed angles (``atan2``, pseudo-angles, sines of small offsets; ~1e-15) in the
#: shortcuts of the robust argmins (place phases 2-3, grasp phase 4).
ANGLE_SLACK = 1e-13
#: Slack [rad] of the pseudo-angle pre-selections (:func:`pseudo_angles`; covers their rounding, ~1e-15).
PSEUDO_SLACK = 1e-12


@dataclass(frozen=True)
class Tolerances:
    """Thresholds of the contact geometry.

    Attributes
    ----------
    tie : float
        Metres. Heights / coordinates closer than this count as equal in a robust argmin (rounding noise only:
        a genuinely lower vertex must still win, or the outcome jumps by a polygon step).
    angle : float
        Radians. Rotation angles closer than this count as equal in a robust argmin.
    contact : float
        Metres. CAD-noise scale: a vertex within this distance of a support or pad plane is in contact, and a
        CoG within this distance of being above a contact is balanced.
    flat_angle : float
        Radians. A rotation smaller than this counts as none (a face already on the support).
    accept : float
        Metres. Slack of the grasp/push acceptance test (the reference's LARGE_EPS = 1 mm).
    balance : float
        Metres. A lever arm below this counts as zero: the configuration is *balanced* (the CoG exactly above a
        contact, two pad contacts exactly opposite). Just above float32 mesh noise (~6e-8·size), far below
        anything physical, so a particle is balanced only when rounding would otherwise decide its fate
        (ALGORITHMS.md §10.3); a larger band would flag ~1 % of the particles of any noisy belief.
    penetration : float
        Metres. Material of the part this far beyond a pad (the pushing face) at a predicted pose makes the
        contact inconsistent (:mod:`._settle`): half of the 0.1 mm that counts as a pad inside the part.
    """

    tie: float
    angle: float
    contact: float
    flat_angle: float
    accept: float
    balance: float
    penetration: float = 5e-5

    @classmethod
    @lru_cache(maxsize=256)  # frozen, so shared: one per part size
    def for_size(cls, size: float) -> Tolerances:
        """Tolerances for a part whose bounding-box diagonal is ``size`` metres.

        ``tie`` = 1e-8·size and ``angle`` = 1e-9 rad (rounding noise), ``contact`` = 1e-4·size and
        ``flat_angle`` = 1e-4 rad (CAD coplanarity noise is 1e-7…1e-6 m on 0.05 m parts), ``accept`` =
        min(1 mm, 2 %·size), ``balance`` = 1e-6·size, ``penetration`` = ``accept`` / 20.
        """
        if not np.isfinite(size) or size <= 0.0:
            raise ValueError(f"part size must be positive and finite, got {size}")
        return cls(
            tie=1e-8 * size,
            angle=1e-9,
            contact=1e-4 * size,
            flat_angle=1e-4,
            accept=min(1e-3, 0.02 * size),
            balance=1e-6 * size,
            penetration=min(1e-3, 0.02 * size) / 20.0,
        )

    @classmethod
    def reference(cls) -> Tolerances:
        """The reference implementation's absolute thresholds (EPS = 1e-9, LARGE_EPS = 1e-3)."""
        return cls(tie=1e-9, angle=1e-9, contact=1e-9, flat_angle=1e-9, accept=1e-3, balance=1e-9)


# --- complex-safe scalar helpers ----------------------------------------------------------------


@numba.njit(inline="always", **_JIT)
def atan2_cs(y, x):
    """Complex-safe scalar ``atan2`` (compiled): the real value from the real parts plus the first-order
    imaginary part ``(x_r y_i − y_r x_i) / r²``; for real arguments the correction is exactly zero, so one formula
    serves the real kernels and the complex-step linearisations."""
    yr, xr = y.real, x.real
    r2 = xr * xr + yr * yr
    return math.atan2(yr, xr) + (xr * y - yr * x) / (r2 if r2 > 0.0 else 1.0)


@numba.njit(**_JIT)
def pseudo_angles(y: float, x: float) -> tuple[float, float]:
    """``1 ∓ x / (|x| + y)`` for ``y ≥ 0``: increasing in ``atan2(y, ±x)`` ∈ [0, π], with slope in [1/2, 1]
    (compiled; no trigonometry, so the robust argmins of place and grasp pre-select by it)."""
    s = abs(x) + y
    q = x / s if s > 0.0 else np.copysign(1.0, x)  # atan2(0, +0) = 0, atan2(0, −0) = π
    return 1.0 - q, 1.0 + q


@numba.njit(**_JIT)
def robust_min_angle(pseudo, pmin, y, x, sign, tol, flat, cand_index, cand_angle) -> tuple[int, float, bool]:
    """Robust argmin of ``atan2(y_k, sign·x_k)`` given the pseudo-angles ``pseudo`` (∞ for excluded vertices).

    The reference's rule: the first ``k`` within ``tol`` of the minimum (ties go to the earliest vertex). Returns
    (that index, its angle, whether the minimum is below ``flat``); (0, ∞, False) when every vertex is excluded.

    An angle within ``tol`` of the minimum has a pseudo-angle within ``tol`` (plus rounding, ``PSEUDO_SLACK``) of
    the smallest one ``pmin``; only those are candidates. As the pseudo-angle grows with the angle at a slope in
    [1/2, 1], a candidate ``Δp`` above ``pmin`` is ``Δp`` to ``2·Δp`` above the angle θ_b of the smallest
    pseudo-angle, which is itself at most ``ANGLE_SLACK`` (rounding) above the minimum. So ``atan2`` is
    evaluated for θ_b and the chosen vertex only when every candidate before the chosen one is surely out (``Δp >
    tol`` + slack) and the chosen one surely in (``2·Δp`` + slack <= ``tol``), and θ_b decides ``flat`` surely;
    otherwise every candidate's angle is evaluated, as the rule reads. Either way the result is that rule's
    (tests/test_place.py). Place phases 2–3 and grasp phase 4 use it.
    Exact ties (a face landing at once: tens of candidates) then cost two ``atan2``.
    """
    if pmin == np.inf:
        return 0, np.inf, False
    bound = pmin + tol + PSEUDO_SLACK
    m, b = 0, -1
    for j in range(pseudo.shape[0]):
        if pseudo[j] <= bound:
            cand_index[m] = j
            if b < 0 and pseudo[j] == pmin:
                b = m
            m += 1
    theta_b = np.arctan2(y[cand_index[b]], sign * x[cand_index[b]])
    if not (flat - ANGLE_SLACK <= theta_b < flat + ANGLE_SLACK):  # θ_b − slack <= minimum <= θ_b decides flat
        for c in range(m):
            dp = pseudo[cand_index[c]] - pmin
            if 2.0 * dp + 2.0 * ANGLE_SLACK <= tol:  # surely within tol of the minimum: the first such wins
                j = cand_index[c]
                return j, theta_b if c == b else np.arctan2(y[j], sign * x[j]), theta_b < flat
            if not dp > tol + ANGLE_SLACK:  # undecided without its angle
                break
    amin = np.inf
    for c in range(m):
        j = cand_index[c]
        cand_angle[c] = np.arctan2(y[j], sign * x[j])
        amin = min(amin, cand_angle[c])
    for c in range(m):
        if cand_angle[c] <= amin + tol:
            return cand_index[c], cand_angle[c], amin < flat
    return 0, np.inf, amin < flat  # not reached: the minimum itself qualifies


@numba.vectorize(["float64(float64, float64)", "complex128(complex128, complex128)"], cache=True)
def atan2(y, x):
    """Complex-safe elementwise ``atan2`` (:func:`atan2_cs` as a ufunc): real for real input."""
    return atan2_cs(y, x)


def skew(v: np.ndarray) -> np.ndarray:
    """Complex-safe skew matrix ``(..., 3, 3)``."""
    z = np.zeros_like(v[..., 0])
    return np.stack(
        [z, -v[..., 2], v[..., 1], v[..., 2], z, -v[..., 0], -v[..., 1], v[..., 0], z], axis=-1
    ).reshape(v.shape[:-1] + (3, 3))


def pose(rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """Complex-safe homogeneous transform from ``rot (..., 3, 3)`` and ``trans (..., 3)``."""
    batch = np.broadcast_shapes(rot.shape[:-2], trans.shape[:-1])
    dtype = np.result_type(rot, trans)
    out = np.zeros(batch + (4, 4), dtype=dtype)
    out[..., :3, :3] = rot
    out[..., :3, 3] = trans
    out[..., 3, 3] = 1.0
    return out


def transform_points(X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``X (..., 4, 4)`` applied to points ``p (..., K, 3)`` -> ``(..., K, 3)``.

    The transposed rotations are made contiguous and the translation added in place: the same arithmetic as
    ``p @ Rᵀ + t`` (bit for bit), 3–4× faster on large batches (no strided operand, no second large array)."""
    out = np.matmul(p, np.ascontiguousarray(np.swapaxes(X[..., :3, :3], -1, -2)))
    out += X[..., None, :3, 3]
    return out


@numba.njit(**_JIT)
def append_distinct(values: np.ndarray, count: int, value: int) -> int:
    """Append ``value`` to ``values[:count]`` unless it is there already; returns the new count."""
    for e in range(count):
        if values[e] == value:
            return count
    values[count] = value
    return count + 1


def transform_batch(X: np.ndarray, p: np.ndarray, chunks: int | None = None) -> np.ndarray:
    """Per row, ``X[n] (4, 4)`` applied to the points ``p[n] (K, 3)`` -> ``(N, K, 3)`` (real; C-contiguous), in
    ``chunks`` blocks of rows in parallel (default :func:`._parallel.row_chunks`).

    A compiled loop with the products summed in a fixed order (x, y, z, then the translation), so the result does
    not depend on the BLAS kernels of the CPU (``np.matmul`` may fuse multiply-adds); several times faster than
    :func:`transform_points` on the cut batches of grasp and push."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    p = np.ascontiguousarray(p, dtype=np.float64)
    if X.ndim != 3 or X.shape[1:] != (4, 4) or p.ndim != 3 or p.shape[2] != 3 or len(p) != len(X):
        raise ValueError(f"need X (N, 4, 4) and p (N, K, 3), got {X.shape} and {p.shape}")
    out = np.empty(p.shape)
    _transform_chunks(X, p, out, row_chunks(len(p)) if chunks is None else chunks)
    return out


@numba.njit(**_JIT)
def transform_point_into(X: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """``out (3,) = X[:3, :3] p + X[:3, 3]`` for a homogeneous transform ``X`` (compiled, real or complex; summed
    like :func:`transform_batch`)."""
    for i in range(3):
        out[i] = X[i, 0] * p[0] + X[i, 1] * p[1] + X[i, 2] * p[2] + X[i, 3]


@numba.njit(**_JIT)
def transform_coordinate_rows(X: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """``out[:, k] = X[:3, :3] p[:, k] + X[:3, 3]`` for points stored as coordinate rows ``p (3, K)`` into ``out
    (3, K)`` (compiled; one element-wise loop per output coordinate, which the compiler vectorises; summed x, y, z,
    then the translation, like :func:`transform_batch`)."""
    for i in range(3):
        r0, r1, r2, ti = X[i, 0], X[i, 1], X[i, 2], X[i, 3]
        px, py, pz, o = p[0], p[1], p[2], out[i]
        for k in range(p.shape[1]):
            o[k] = r0 * px[k] + r1 * py[k] + r2 * pz[k] + ti


def in_frame(G_W: np.ndarray, X_GO: np.ndarray) -> np.ndarray:
    """``G_W @ X_GO[n]`` for every row of ``X_GO (N, 4, 4)`` -> ``(N, 4, 4)`` C-contiguous (compiled, products
    summed in a fixed order like :func:`transform_batch`)."""
    out = np.empty(X_GO.shape)
    _in_frame_rows(np.ascontiguousarray(G_W, dtype=np.float64), np.ascontiguousarray(X_GO, dtype=np.float64), out)
    return out


@numba.njit(**_JIT)
def _in_frame_rows(G, X, out) -> None:
    """:func:`in_frame` into ``out``."""
    for n in range(X.shape[0]):
        mm4_into(G, X[n], out[n])


@numba.njit(**_JIT)
def mm4_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b`` for 4x4 arrays, summed in a fixed order (``out`` must not alias ``a`` or ``b``; real or
    complex)."""
    for i in range(4):
        for j in range(4):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j] + a[i, 3] * b[3, j]


def moved_rows(G_W: np.ndarray, motion: np.ndarray, slot: np.ndarray, C: np.ndarray, X_GO: np.ndarray,
               failed: np.ndarray) -> np.ndarray:
    """Per row, the pose ``G_W⁻¹ · motion[n, slot[n]] · C[n]`` back in the gripper frame, or ``X_GO[n]`` where
    ``failed[n]`` (compiled; ``motion (N, S, 4, 4)`` world motions in the frame ``G_W``, ``C (N, 4, 4)`` the poses
    in it)."""
    out = np.empty(C.shape)
    _moved_rows(np.ascontiguousarray(G_W, dtype=np.float64), motion, np.ascontiguousarray(slot, dtype=np.int64), C,
                X_GO, np.ascontiguousarray(failed, dtype=np.bool_), out)
    return out


@numba.njit(**_JIT)
def _moved_rows(G, motion, slot, C, X, failed, out) -> None:
    """:func:`moved_rows` into ``out``."""
    G_inv, tmp = np.empty((4, 4)), np.empty((4, 4))
    _inverse_into(G, G_inv)
    for n in range(C.shape[0]):
        if failed[n]:
            out[n] = X[n]
            continue
        mm4_into(G_inv, motion[n, slot[n]], tmp)
        mm4_into(tmp, C[n], out[n])


@numba.njit(**_JIT)
def _transform_rows(X, p, out) -> None:
    """:func:`transform_batch` into ``out`` (the row's 12 coefficients held in scalars)."""
    for n in range(p.shape[0]):
        r00, r01, r02, r03 = X[n, 0, 0], X[n, 0, 1], X[n, 0, 2], X[n, 0, 3]
        r10, r11, r12, r13 = X[n, 1, 0], X[n, 1, 1], X[n, 1, 2], X[n, 1, 3]
        r20, r21, r22, r23 = X[n, 2, 0], X[n, 2, 1], X[n, 2, 2], X[n, 2, 3]
        pn, on = p[n], out[n]
        for k in range(p.shape[1]):
            x, y, z = pn[k, 0], pn[k, 1], pn[k, 2]
            on[k, 0] = r00 * x + r01 * y + r02 * z + r03
            on[k, 1] = r10 * x + r11 * y + r12 * z + r13
            on[k, 2] = r20 * x + r21 * y + r22 * z + r23


@numba.njit(parallel=True, **_JIT)
def _transform_chunks(X, p, out, chunks: int) -> None:
    """:func:`_transform_rows` over ``chunks`` blocks of rows in parallel threads (:mod:`._parallel`)."""
    if chunks == 1:
        _transform_rows(X, p, out)
        return
    for c in numba.prange(chunks):
        lo, hi = block(p.shape[0], chunks, c)
        _transform_rows(X[lo:hi], p[lo:hi], out[lo:hi])


@numba.njit(**_JIT)
def chosen_codes(code: np.ndarray, slot: np.ndarray) -> np.ndarray:
    """``code[n, slot[n]]`` per row of ``code (N, S)`` (the outcome of each particle's chosen sense slot)."""
    out = np.empty(code.shape[0], dtype=code.dtype)
    for n in range(code.shape[0]):
        out[n] = code[n, slot[n]]
    return out


def common_row(X: np.ndarray, i: int, tol: float = 1e-14) -> np.ndarray | None:
    """Row ``i`` of the rotations of the poses ``X (N, 4, 4)`` (e.g. a world axis in the object frames) if it is
    the same for all of them (to ``tol``), else None."""
    if len(X) == 0 or not _same_row(np.ascontiguousarray(X, dtype=np.float64), int(i), float(tol)):
        return None
    return X[0, i, :3].astype(np.float64)


@numba.njit(**_JIT)
def _same_row(X, i, tol) -> bool:
    """Whether row ``i`` of every rotation of ``X (N, 4, 4)`` is within ``tol`` of the first one's."""
    for n in range(1, X.shape[0]):
        for j in range(3):
            if not abs(X[n, i, j] - X[0, i, j]) <= tol:
                return False
    return True


def inverse(X: np.ndarray) -> np.ndarray:
    """Complex-safe inverse of homogeneous transforms."""
    rt = np.swapaxes(X[..., :3, :3], -1, -2)
    return pose(rt, -np.einsum("...ij,...j->...i", rt, X[..., :3, 3]))


def rpy_matrix(p: np.ndarray) -> np.ndarray:
    """Complex-safe ``Trans(x,y,z) Rz(yaw) Ry(pitch) Rx(roll)`` of ``(..., 6)``."""
    cr, sr = np.cos(p[..., 3]), np.sin(p[..., 3])
    cp, sp = np.cos(p[..., 4]), np.sin(p[..., 4])
    cy, sy = np.cos(p[..., 5]), np.sin(p[..., 5])
    rot = np.stack(
        [
            cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr,
        ],
        axis=-1,
    ).reshape(p.shape[:-1] + (3, 3))  # fmt: skip
    return pose(rot, p[..., :3])


def matrix_rpy(X: np.ndarray) -> np.ndarray:
    """Complex-safe inverse of :func:`rpy_matrix` (same result as the reference's quaternion round trip)."""
    rot = X[..., :3, :3]
    s = -rot[..., 2, 0]
    s = np.where(np.real(s) > 1.0, 1.0, np.where(np.real(s) < -1.0, -1.0, s)) if not np.iscomplexobj(
        s
    ) else s
    pitch = np.arcsin(s)
    roll = atan2(rot[..., 2, 1], rot[..., 2, 2])
    yaw = atan2(rot[..., 1, 0], rot[..., 0, 0])
    return np.concatenate([X[..., :3, 3], np.stack([roll, pitch, yaw], axis=-1)], axis=-1)


def hat(xi: np.ndarray) -> np.ndarray:
    """Complex-safe se(3) hat map of ``(..., 6)`` twists ``[ρ; φ]``."""
    out = np.zeros(xi.shape[:-1] + (4, 4), dtype=xi.dtype)
    out[..., :3, :3] = skew(xi[..., 3:])
    out[..., :3, 3] = xi[..., :3]
    return out


def vee(m: np.ndarray) -> np.ndarray:
    """Complex-safe vee map (reads the six defining entries)."""
    return np.stack(
        [m[..., 0, 3], m[..., 1, 3], m[..., 2, 3], m[..., 2, 1], m[..., 0, 2], m[..., 1, 0]], axis=-1
    )


def lie_perturbations(mean: np.ndarray) -> np.ndarray:
    """``(6, 4, 4)`` complex poses ``(I + i h e_k^) X̄`` for complex-step Jacobians w.r.t. a left twist."""
    xi = 1j * COMPLEX_STEP * np.eye(6)
    return (np.eye(4) + hat(xi)) @ mean


def lie_jacobian(perturbed_out: np.ndarray, mean_out: np.ndarray) -> np.ndarray:
    """Jacobian ``∂ vee(log(X'(ξ) X̄'⁻¹)) / ∂ξ`` from the six complex-step outputs ``(6, 4, 4)``."""
    return np.imag(vee(perturbed_out @ inverse(mean_out))).T / COMPLEX_STEP


@numba.njit(**_JIT)
def hulls_intersect(a: np.ndarray, na: int, b: np.ndarray, nb: int, angle_tol: float, tie: float) -> bool:
    """Whether the convex hulls of the 2-D point sets ``a[:na]`` and ``b[:nb]`` intersect (touching counts;
    compiled, one pair of sets).

    ``conv(A) ∩ conv(B) ≠ ∅`` iff the origin is in ``conv(A − B)`` (Minkowski difference): some difference is
    within ``tie`` of zero, or the directions of the differences leave no angular gap larger than π
    (+ ``angle_tol``) around the origin, i.e. they span an arc of at least π − ``angle_tol``. The arc is grown
    difference by difference by cross products (its ends are the extreme directions) until it reaches π; only
    its final span takes an ``atan2``. Works for degenerate (1- or 2-point) sets.
    """
    count = 0
    lo_x, lo_y, hi_x, hi_y = 0.0, 0.0, 0.0, 0.0
    for i in range(na):
        for j in range(nb):
            dx, dy = a[i, 0] - b[j, 0], a[i, 1] - b[j, 1]
            if dx * dx + dy * dy < tie * tie:
                return True
            count += 1
            if count == 1:
                lo_x, lo_y, hi_x, hi_y = dx, dy, dx, dy
                continue
            # Counter-clockwise of the arc's end (clockwise of its start) by less than π, or exactly opposite it.
            c_hi, c_lo = hi_x * dy - hi_y * dx, lo_x * dy - lo_y * dx
            beyond_hi = c_hi > 0.0 or (c_hi == 0.0 and hi_x * dx + hi_y * dy < 0.0)
            beyond_lo = c_lo < 0.0 or (c_lo == 0.0 and lo_x * dx + lo_y * dy < 0.0)
            if beyond_hi and beyond_lo:  # either way round the arc would reach π
                return True
            if beyond_hi:
                hi_x, hi_y = dx, dy
            elif beyond_lo:
                lo_x, lo_y = dx, dy
    if count < 2:
        return False
    span = math.atan2(abs(lo_x * hi_y - lo_y * hi_x), lo_x * hi_x + lo_y * hi_y)
    return span >= np.pi - angle_tol


#: Contact-chain steps evaluated first by the walks; the rest only when the walk needs them (rarely: the first
#: events usually decide), with the same result.
WALK_FIRST = 8


# --- the part geometry the action models need ------------------------------------------------------


@dataclass(frozen=True)
class PartGeometry:
    """Arrays of a part used by the action models (object frame O, metres).

    Attributes
    ----------
    vertices : (V, 3) array
        Mesh vertices (used by the grasp/push cut).
    faces : (F, 3) int array or None
        Mesh triangles; ``None`` for a convex point set (then the cut works on the hull).
    cog : (3,) array
        Centre of gravity.
    hull_vertices : (K, 3) array
        Convex-hull vertices, in mesh order. Place and the support contact of Grasp only depend on these.
    size : float
        Bounding-box diagonal, the length scale of :class:`Tolerances`.
    symmetric_x : bool
        The part is declared round about its x axis (``Part.symmetric_x``): rotations about that axis lead to
        equivalent poses (see :meth:`equivalent`).
    """

    vertices: np.ndarray
    faces: np.ndarray | None
    cog: np.ndarray
    hull_vertices: np.ndarray
    size: float
    symmetric_x: bool = False

    @classmethod
    def from_arrays(
        cls,
        vertices: np.ndarray,
        cog: np.ndarray,
        faces: np.ndarray | None = None,
        hull_vertices: np.ndarray | None = None,
        symmetric_x: bool = False,
    ) -> PartGeometry:
        """Validate arrays; the hull defaults to the extreme vertices in their original order."""
        v = np.asarray(vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.all(np.isfinite(v)):
            raise ValueError(f"part vertices must be a finite (V>=4, 3) array, got shape {v.shape}")
        c = np.asarray(cog, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"part centre of gravity must be 3 finite numbers, got {cog}")
        f = None if faces is None else np.asarray(faces, dtype=np.int64)
        if f is not None and (f.ndim != 2 or f.shape[1] != 3 or f.min() < 0 or f.max() >= len(v)):
            raise ValueError("part faces must be an (F, 3) array of vertex indices")
        if hull_vertices is None:
            from scipy.spatial import ConvexHull

            hull_vertices = v[np.sort(ConvexHull(v).vertices)]
        h = np.asarray(hull_vertices, dtype=float)
        size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
        if not size > 0.0:
            raise ValueError("part vertices span no volume")
        return cls(v, f, c, h, size, bool(symmetric_x))

    @cached_property
    def _vertex_tree(self):
        from scipy.spatial import cKDTree

        return cKDTree(self.vertices)

    @cached_property
    def _symmetry_cache(self) -> dict:
        return {}

    def is_symmetry(self, D_OO: np.ndarray, tol: float) -> np.ndarray:
        """Whether the object-frame motions ``D_OO (K, 4, 4)`` map the part onto itself.

        True when (a) every mesh vertex moved by D lies within ``tol`` [m] of a mesh vertex (an exact symmetry
        of the mesh, e.g. a square box turned by 90°, a tessellated cylinder turned by one facet), or (b) the
        part is ``symmetric_x`` and D is a rotation about its x axis: D turns x_O by less than 0.01 rad and moves
        the CoG by less than 1 %·size (tessellation: a 24-gon of radius r re-centred after a half-facet turn moves
        by ~r(1 − cos 7.5°) ≈ 0.9 %·r) — the scale of the declared symmetry (set screws, flats and tessellation
        are ignored, as the ``symmetric_x`` score preset does).
        Results are cached per motion rounded to 1e-6.
        """
        out = np.zeros(len(D_OO), dtype=bool)
        if self.symmetric_x:
            axis_moved = np.linalg.norm(D_OO[:, :3, 0] - np.array([1.0, 0.0, 0.0]), axis=1)
            cog_moved = np.linalg.norm(D_OO[:, :3, :3] @ self.cog + D_OO[:, :3, 3] - self.cog, axis=1)
            out = (axis_moved < 0.01) & (cog_moved < 0.01 * self.size)
        rest = np.flatnonzero(~out)
        if len(rest):
            # Distinct motions only (balanced particles share theirs up to rounding), cached across calls.
            keys = np.round(D_OO[rest, :3].reshape(len(rest), 12) / np.tile([1.0, 1.0, 1.0, self.size], 3), 6)
            uniq, inverse_idx = np.unique(keys, axis=0, return_inverse=True)
            names = [bytes(key) for key in uniq]
            inverse_idx = inverse_idx.ravel()
            found = {name: self._symmetry_cache[name] for name in names if name in self._symmetry_cache}
            todo = [i for i, name in enumerate(names) if name not in found]
            if todo:
                first = np.array([int(np.argmax(inverse_idx == i)) for i in todo])
                hits = self._mesh_symmetries(D_OO[rest[first]], tol)
                for i, hit in zip(todo, hits, strict=True):
                    found[names[i]] = bool(hit)
                    if len(self._symmetry_cache) < 4096:
                        self._symmetry_cache[names[i]] = bool(hit)
            out[rest] = np.array([found[name] for name in names])[inverse_idx]
        return out

    def _mesh_symmetries(self, D: np.ndarray, tol: float) -> np.ndarray:
        """Whether each motion ``D (K, 4, 4)`` maps every mesh vertex onto a mesh vertex (one KD-tree query)."""
        moved = transform_points(D, self.vertices[None])  # (K, V, 3)
        dist, _ = self._vertex_tree.query(moved.reshape(-1, 3), distance_upper_bound=tol)
        return np.all(np.isfinite(dist.reshape(len(D), -1)), axis=1)

    def equivalent(self, X_a: np.ndarray, X_b: np.ndarray, tol: float) -> np.ndarray:
        """Whether object poses ``X_a, X_b (K, 4, 4)`` (same frame) place the part in the same space.

        They do when ``X_a⁻¹ X_b`` is the identity within ``tol`` or a symmetry of the part (:meth:`is_symmetry`).
        This decides balanced configurations: when both ways out of a balance lead to equivalent poses the choice
        is immaterial, otherwise the outcome is undetermined and the particle fails.
        """
        D = inverse(X_a) @ X_b
        corners = self.hull_vertices
        moved = transform_points(D, corners[None])
        same = np.max(np.linalg.norm(moved - corners[None], axis=-1), axis=-1) < tol
        if (~same).any():
            same[~same] = self.is_symmetry(D[~same], tol)
        return same

    @cached_property
    def cut_mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(vertices, edges, faces)`` cut by the grasp/push regions (the hull when there are no faces), checked
        once in the form :func:`._cut.cut_checked` takes."""
        from uamp_drake.actions._cut import checked_mesh, mesh_edges

        if self.faces is not None:
            return checked_mesh(self.vertices, mesh_edges(self.faces), self.faces)
        from scipy.spatial import ConvexHull

        hull = ConvexHull(self.hull_vertices)
        return checked_mesh(self.hull_vertices, mesh_edges(hull.simplices), hull.simplices)


    @cached_property
    def edge_faces(self) -> np.ndarray | None:
        """``(E, 2)`` triangles at each edge of :attr:`cut_mesh` (None without consistently oriented faces)."""
        if self.faces is None:
            return None
        from uamp_drake.actions._cut import edge_faces

        _, edges, faces = self.cut_mesh
        return edge_faces(faces, edges)

    @cached_property
    def flat_edges(self) -> np.ndarray:
        """``(E,)`` edges of :attr:`cut_mesh` between coplanar triangles (to 1e-9·size: far below the hull's
        ``Tolerances.tie``), whose crossings the cut can leave out (:func:`._cut.flat_edges`)."""
        from uamp_drake.actions._cut import edge_faces, flat_edges

        vertices, edges, faces = self.cut_mesh
        flat = flat_edges(vertices, faces, edges, edge_faces(faces, edges), 1e-9 * self.size)
        flat.setflags(write=False)
        return flat


_GEOMETRY_CACHE: dict[int, tuple[object, PartGeometry]] = {}


def part_geometry(part: object) -> PartGeometry:
    """The :class:`PartGeometry` of a :class:`uamp_drake.part.Part` (cached) or of a ``PartGeometry``."""
    if isinstance(part, PartGeometry):
        return part
    hit = _GEOMETRY_CACHE.get(id(part))
    if hit is not None and hit[0] is part:
        return hit[1]
    try:
        geometry = PartGeometry.from_arrays(
            part.vertices,
            part.cog,
            getattr(part, "faces", None),
            getattr(part, "hull_vertices", None),
            bool(getattr(part, "symmetric_x", False)),
        )
    except AttributeError as err:
        raise TypeError(f"expected a Part or PartGeometry, got {type(part).__name__}: {err}") from None
    if len(_GEOMETRY_CACHE) > 64:
        _GEOMETRY_CACHE.clear()
    _GEOMETRY_CACHE[id(part)] = (part, geometry)
    return geometry


class ActionFailed(RuntimeError):
    """An action outcome failed at the mean (message: the reference's error string, ALGORITHMS.md §2.6)."""

    @property
    def reason(self) -> str:
        return str(self.args[0]) if self.args else ""


# --- rotating-calipers contact chain (grasp, push) ---------------------------------------------------


def balance_coins(n: int, rng: np.random.Generator) -> np.ndarray:
    """Fair coins ``(n,)`` bool, one per particle: which way a balanced particle goes (True: the second way).

    One coin per particle, drawn whether or not any particle is balanced, so that the outcome of a particle does
    not depend on how a batch is split (the planner's screened models evaluate the first particles first).
    """
    return rng.random(n) < 0.5


def resolve_balanced(
    geom: PartGeometry, G_W: np.ndarray, C: np.ndarray, bal: np.ndarray, code: np.ndarray, motion: np.ndarray,
    turn: np.ndarray, take_alt: np.ndarray, tol: Tolerances, on_balance: str,
    split_coins: np.ndarray | None, *, ok: int, balanced: int,
) -> np.ndarray:
    """Which balanced particles take the second turning sense (grasp's first rotation, push; §10.3).

    ``bal (K,)`` are the particle rows whose start is balanced, ``code (N, 2)`` the outcome codes of both senses
    (``ok`` = success; rows of ``bal`` that end undetermined get ``balanced`` in sense 1 when ``on_balance ==
    "fail"``), ``motion (N, 2, 4, 4)`` the rotated-frame motions, ``C (N, 4, 4)`` the particles in that frame,
    ``turn (K, 2)`` the turn angle of each sense [rad] and ``take_alt (K,)`` the rows already decided for sense 1
    (an edge lies flat there). The rest: if both senses end in equivalent poses (:meth:`PartGeometry.equivalent`,
    a round or symmetric part) the smaller turn is taken; if one fails and the other does not, or they end
    differently, the outcome is undetermined: it fails (``"fail"``, a single pose) or goes either way (``"split"``:
    the particle's coin in ``split_coins (N,)`` (:func:`balance_coins`), else by particle parity).
    """
    use_alt = take_alt.copy()
    open_ = ~use_alt
    if not open_.any():
        return use_alt
    cur, alt = code[bal, 0], code[bal, 1]
    both = open_ & (cur == ok) & (alt == ok)
    same = np.zeros(len(bal), dtype=bool)
    if both.any():
        G_inv, C_b = inverse(G_W), C[bal[both]]
        same[both] = geom.equivalent(G_inv @ motion[bal[both], 0] @ C_b, G_inv @ motion[bal[both], 1] @ C_b,
                                     10.0 * tol.contact)
    use_alt |= same & (turn[:, 1] < turn[:, 0] - tol.angle)
    # Both senses failing is a determined failure and keeps its reason.
    undetermined = open_ & ~same & ((cur == ok) | (alt == ok))
    if on_balance == "fail":
        code[bal[undetermined], 1] = balanced
        return use_alt | undetermined
    coin = split_coins[bal] if split_coins is not None else bal % 2 == 1
    return use_alt | (undetermined & coin)


@numba.njit(**_JIT)
def caliper_row(P: np.ndarray, n: int, p0: int, fd: float, sign: float, pos: np.ndarray, nxt: np.ndarray,
                alpha: np.ndarray, limit: int) -> int:
    """Contact chain of one pad (grasp) or of the pusher face on one CCW hull ``P[:n]`` (compiled, one row).

    Starting at hull position ``p0`` and stepping by ``−fd`` (the reference's ``(L − fd) mod n``), fills per step
    k the positions of the contact (``pos[k]``) and of the next vertex (``nxt[k]``) and the absolute turn
    ``alpha[k]`` [rad from the original orientation] at which the edge between them lies flat on the pad, for
    the steps within one turn, at most ``limit``; returns their number (0 for fewer than two vertices): the chain is
    complete when that is below ``limit`` or ``limit >= n``. ``sign`` = +1 for the left pad (and the pusher), −1
    for the right pad (the walk on the point-reflected polygon). ``alpha`` is non-decreasing: the turns between
    successive edges are taken modulo 2π (a rounding of a straight turn to 2π is zero).
    """
    if n < 2:
        return 0
    step = 1 if fd > 0.0 else -1
    two_pi = 2.0 * np.pi
    first = 0.0
    total = 0.0
    raw_prev = 0.0
    for k in range(min(n, limit)):
        a, b = (p0 - step * k) % n, (p0 - step * (k + 1)) % n
        ex, ey = sign * (P[b, 0] - P[a, 0]), sign * (P[b, 1] - P[a, 1])
        raw = math.atan2(ex, fd * ey)
        if k == 0:
            first = math.atan2(ex if ex > 0.0 else 0.0, fd * ey)
        else:
            inc = (raw - raw_prev) % two_pi
            total += 0.0 if inc > two_pi - 1e-9 else inc
        raw_prev = raw
        turn = first + total
        if not turn < two_pi:
            return k
        pos[k], nxt[k], alpha[k] = a, b, turn
    return min(n, limit)


@numba.njit(**_JIT)
def cut_sides(planes: np.ndarray, vertical: np.ndarray, p: np.ndarray, tol: float) -> int:
    """Bit mask of the vertical region planes (``planes (P, 4)``, ``n·x + d >= 0`` inside, object frame;
    ``vertical (P,)``) on which the cut point ``p (3,)`` lies, to ``tol``. Two hull vertices of the cut's vertical
    projection that share a bit bound an edge made by the cut (the part goes on beyond it), not by the part."""
    bits = 0
    for k in range(planes.shape[0]):
        if vertical[k] and abs(planes[k, 0] * p[0] + planes[k, 1] * p[1] + planes[k, 2] * p[2] + planes[k, 3]) <= tol:
            bits |= 1 << k
    return bits
