"""Place: release a grasped part onto a horizontal support (paper §III-C-1; ALGORITHMS.md §3).

Model (frictionless, quasi-static): the part descends vertically until its lowest vertex i₁ touches the plane
z = ``support_z`` (phase 1); it rotates about the horizontal axis a₁ ⊥ (i₁ − CoG) until a second vertex i₂ lands
(phase 2); then about the line i₁–i₂ towards the CoG until a third vertex i₃ lands (phase 3). It is stable iff the
CoG projects strictly inside the hull of the vertices on the support (phase 4). Without friction the CoG keeps its
horizontal position. Only the convex hull matters, so the hull vertices of the part are used.

Frames: the belief is ``X_GO`` (object in the gripper frame G at release, gripper pose ``X_WG``) and so is the
result, exactly as in the reference; convert with ``belief.transformed(X_WG, "W")``.

Modes
-----
``"particles"``: sample ``X_GO,i = exp(ξᵢ^) X̄``, place each particle (contacts re-selected per particle, in one
compiled numba kernel looping over the particles), refit (paper eq. 2–4). Unlike the reference (ALGORITHMS.md
§10.1-7), particles whose placement is unstable or balanced are **flagged as failed** ("Unstable after placing",
"Balanced at the … rotation"), which is the paper's semantics (an unstable place is invalid); the belief is fitted
to the remaining particles.
``"linear"``: contacts fixed at the mean (checks on), Σ' = J Σ Jᵀ with the exact Jacobian of the fixed-contact map
by complex step (ALGORITHMS.md §3.4). :func:`place_linear_rpy` is the RPY variant of §3.5 used by the reference's
RPY test vectors.

Fixes of the reference's weaknesses (ALGORITHMS.md §10.3–10.4)
-------------------------------------------------------------
* Tolerances scale with the part size (:class:`~uamp_drake.actions._geometry.Tolerances`); a CAD face that is
  coplanar to 1e-6 m is one contact face.
* Balanced configurations are resolved deterministically instead of by rounding noise (a lever arm below
  ``Tolerances.balance`` = 1e-6·size counts as zero; above it the sign decides, as in the reference, so a noisy
  belief straddling a balance gives a mixture, not failures). Phase 2: if the CoG is above the first contact and
  another vertex is at the same height, phase 2 is skipped (no rotation is needed); only a genuine balance on one
  vertex fails (a continuum of ways to fall). Phase 3: if the CoG is above the contact line, a side whose
  rotation angle is zero (a face already on the support) is chosen; otherwise both senses are evaluated and, if
  both are stable and end in **equivalent poses** (:meth:`~uamp_drake.actions._geometry.PartGeometry.equivalent`:
  equal up to a symmetry of the mesh or a rotation about the axis of a ``symmetric_x`` part — a round part lying
  on a line of vertices rolls by half a facet either way into the same state), the smaller turn is taken.
  Genuinely different outcomes make it an unstable equilibrium: in particle mode the particle falls one way or
  the other at random (spread in the belief, not a failure, unless the way it falls is unstable); a single pose
  (linearised mode) fails ("Balanced at the second rotation"). The reference instead raised in these cases in
  its checked paths and rotated about a zero axis otherwise.
* Candidate vertices that coincide with i₁ (phase 2) or lie on the line i₁–i₂ (phase 3) are excluded, so a
  collinear mesh vertex can no longer stop the rotation with a zero angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from uamp_drake.actions import _geometry as geo
from uamp_drake.actions._fit import fit_result, linear_result, sample_particles, validate_inputs
from uamp_drake.actions._parallel import block, row_chunks
from uamp_drake.actions.result import ActionResult
from uamp_drake.gripper import GripperModel
from uamp_drake.se3 import _IN1, _IN2, _IN3, _JIT, _inverse_into

BALANCED_FIRST = "Balanced at the first rotation"
BALANCED_SECOND = "Balanced at the second rotation"
UNSTABLE = "Unstable after placing"

_REASONS = np.array(["", BALANCED_FIRST, BALANCED_SECOND, UNSTABLE], dtype=object)
_OK, _BALANCED_FIRST, _UNDECIDED, _UNSTABLE = 0, 1, 2, 3  # per-particle codes (index into _REASONS)
_ON_BALANCE = ("split", "fail")


@dataclass(frozen=True)
class _Contacts:
    """Contact choice of a batch (hull-vertex indices, phase-3 sense, which particles skip phase 2)."""

    i1: np.ndarray
    i2: np.ndarray
    i3: np.ndarray
    flip: np.ndarray
    skip1: np.ndarray


# --- per-element helpers, compiled for float64 (particles) and complex128 (complex step) -----------------------


@numba.njit(**_JIT)
def _sabs(x):
    """Complex-safe ``|x|`` (sign from the real part)."""
    return -x if x.real < 0.0 else x


@numba.njit(**_JIT)
def _tilt_axis(r0, r1, skip: bool):
    """Horizontal unit axis ``(r1, −r0, 0) / |r|`` ⊥ the lever ``r`` = contact − CoG (x when ``skip``).

    Returns its (x, y) components; a zero lever gives a zero axis.
    """
    if skip:
        return 1.0 + 0.0 * r0, 0.0 * r0
    n = np.sqrt(r1 * r1 + r0 * r0)
    if n.real > 0.0:
        return r1 / n, -r0 / n
    return r1, -r0


@numba.njit(**_JIT)
def _toward(ax, ay, d0, d1):
    """Horizontal offset ``(d0, d1)`` along ``z × a``: how far a point lies on the side the tilt about ``a`` lowers."""
    return ay * d0 - ax * d1


@numba.njit(**_JIT)
def _tilt_angle(ax, ay, d0, d1, d2):
    """Rotation [rad] about the horizontal unit axis ``a`` that brings the offset ``d`` down to the pivot height."""
    return geo.atan2_cs(_sabs(d2), _toward(ax, ay, d0, d1))


@numba.njit(**_JIT)
def _axis_angle_into(ax, ay, az, angle, out: np.ndarray) -> None:
    """``out (3, 3)`` = Rodrigues rotation ``c I + s [a]x + (1 − c) a aᵀ`` about the unit axis ``a``."""
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    out[0, 0] = c + t * (ax * ax)
    out[0, 1] = -s * az + t * (ax * ay)
    out[0, 2] = s * ay + t * (ax * az)
    out[1, 0] = s * az + t * (ay * ax)
    out[1, 1] = c + t * (ay * ay)
    out[1, 2] = -s * ax + t * (ay * az)
    out[2, 0] = -s * ay + t * (az * ax)
    out[2, 1] = s * ax + t * (az * ay)
    out[2, 2] = c + t * (az * az)


@numba.njit(**_JIT)
def _rotate(R: np.ndarray, v0, v1, v2):
    """``R[:3, :3] (v0, v1, v2)`` as a tuple."""
    return (
        R[0, 0] * v0 + R[0, 1] * v1 + R[0, 2] * v2,
        R[1, 0] * v0 + R[1, 1] * v1 + R[1, 2] * v2,
        R[2, 0] * v0 + R[2, 1] * v1 + R[2, 2] * v2,
    )


@numba.njit(**_JIT)
def _motion_into(w1, w2, w3, g, flip, skip, support_z, rot1, rot2, out) -> None:
    """World motion ``out (4, 4)`` of the placed part for fixed contacts (ALGORITHMS.md §3.1–3.3).

    ``w1, w2, w3 (3,)`` are the world positions [m] of the contacts i₁, i₂, i₃ before placing and ``g (3,)`` the
    world CoG; the placed part is ``out · X_WO``. Phase 2 turns about the horizontal axis ⊥ (i₁ − CoG) (none when
    ``skip``) until i₂ is level with i₁, phase 3 about the line i₁–i₂ (sense ``flip`` = ±1) until i₃ is; the CoG
    keeps its horizontal position and i₁ ends on z = ``support_z``. ``rot1, rot2 (3, 3)`` are scratch.
    Complex-safe: the linearised mode differentiates it by the complex step.
    """
    ax, ay = _tilt_axis(w1[0] - g[0], w1[1] - g[1], skip)
    d0, d1, d2 = w2[0] - w1[0], w2[1] - w1[1], w2[2] - w1[2]
    theta1 = 0.0 * d0 if skip else _tilt_angle(ax, ay, d0, d1, d2)
    _axis_angle_into(ax, ay, 0.0, theta1, rot1)
    e0, e1, e2 = _rotate(rot1, d0, d1, d2)
    n = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    scale = flip / (n if n.real > 0.0 else 1.0)
    bx, by, bz = scale * e0, scale * e1, scale * e2
    f0, f1, f2 = _rotate(rot1, w3[0] - w1[0], w3[1] - w1[1], w3[2] - w1[2])
    _axis_angle_into(bx, by, bz, _tilt_angle(bx, by, f0, f1, f2), rot2)
    for i in range(3):
        for j in range(3):
            out[i, j] = rot2[i, 0] * rot1[0, j] + rot2[i, 1] * rot1[1, j] + rot2[i, 2] * rot1[2, j]
    gx, gy, _ = _rotate(out, g[0], g[1], g[2])
    out[0, 3] = g[0] - gx
    out[1, 3] = g[1] - gy
    out[2, 3] = support_z - (out[2, 0] * w1[0] + out[2, 1] * w1[1] + out[2, 2] * w1[2])
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


# --- the particle kernel ---------------------------------------------------------------------------------------


@numba.njit(**_JIT)
def _phase2(g, i1, tie, angle_tol, contact, balance, s):
    """Second contact i₂: the first vertex to land turning about the horizontal axis ⊥ (i₁ − CoG).

    ``s.wx, s.wy, s.wz (K,)`` are the world vertices, ``g`` the world CoG, ``i1`` the lowest vertex; fills
    ``s.dx, s.dy, s.dz`` with the offsets ``w − w[i₁]``. Returns (i₂, turn angle, skip phase 2, code): phase 2 is
    skipped when the CoG is above i₁ and a vertex is already level with it, or the CoG is exactly above i₁ (then
    balanced, code 1, if none is level). The per-vertex loop is element-wise over separate coordinate arrays (the
    compiler vectorises it); the selection is a second, scalar loop.
    """
    wx, wy, wz, dx, dy, dz = s.wx, s.wy, s.wz, s.dx, s.dy, s.dz
    y, x, pseudo = s.y, s.x, s.pseudo
    r0, r1 = wx[i1] - g[0], wy[i1] - g[1]
    r_h = np.sqrt(r1 * r1 + r0 * r0)
    ax, ay = _tilt_axis(r0, r1, False)
    w0, w1, w2, tie2 = wx[i1], wy[i1], wz[i1], tie * tie
    for j in range(wx.shape[0]):
        d0, d1, d2 = wx[j] - w0, wy[j] - w1, wz[j] - w2
        dx[j], dy[j], dz[j] = d0, d1, d2
        y[j] = abs(d2)
        x[j] = _toward(ax, ay, d0, d1)
        p_pos, _ = geo.pseudo_angles(y[j], x[j])
        pseudo[j] = np.inf if d0 * d0 + d1 * d1 + d2 * d2 < tie2 else p_pos  # inf: i₁ or coincident with it
    pseudo[i1] = np.inf
    i_level, level, pmin = 0, np.inf, np.inf
    for j in range(wx.shape[0]):
        if pseudo[j] < np.inf:
            if y[j] < level:
                i_level, level = j, y[j]
            pmin = min(pmin, pseudo[j])
    has_level = level < contact
    if (r_h < contact and has_level) or r_h < balance:
        return i_level, 0.0, True, _OK if has_level else _BALANCED_FIRST
    i2, theta1, _ = geo.robust_min_angle(pseudo, pmin, y, x, 1.0, angle_tol, -np.inf, s.cand_index, s.cand_angle)
    return i2, theta1, False, _OK


@numba.njit(**_JIT)
def _phase3(g, i1, i2, rot1, code, tie, angle_tol, contact, flat_angle, balance, s):
    """Third contact i₃ turning about the line i₁–i₂ (after the phase-2 rotation ``rot1``), and its sense.

    ``s.dx, s.dy, s.dz`` hold the offsets from i₁ (rotated here, element-wise). Towards the CoG; with the CoG
    (nearly) above the line, a sense in which a face already lies on the support; exactly above it with no such
    face, sense +1 and code 2 (undecided: the caller compares both ways out). Returns (i₃, i₃ of the other sense,
    sense, code).
    """
    dx, dy, dz, y, x, pseudo, pseudo_neg = s.dx, s.dy, s.dz, s.y, s.x, s.pseudo, s.pseudo_neg
    e0, e1, e2 = _rotate(rot1, dx[i2], dy[i2], dz[i2])
    n = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    n = n if n > 0.0 else 1.0
    a0, a1, a2 = e0 / n, e1 / n, e2 / n
    u0, u1, _ = _rotate(rot1, g[0] - s.wx[i1], g[1] - s.wy[i1], g[2] - s.wz[i1])
    direction = u0 * a1 - u1 * a0
    r00, r01, r02 = rot1[0, 0], rot1[0, 1], rot1[0, 2]
    r10, r11, r12 = rot1[1, 0], rot1[1, 1], rot1[1, 2]
    r20, r21, r22 = rot1[2, 0], rot1[2, 1], rot1[2, 2]
    tie2 = tie * tie
    for j in range(dx.shape[0]):
        v0, v1, v2 = dx[j], dy[j], dz[j]
        d0 = r00 * v0 + r01 * v1 + r02 * v2
        d1 = r10 * v0 + r11 * v1 + r12 * v2
        d2 = r20 * v0 + r21 * v1 + r22 * v2
        y[j] = abs(d2)
        x[j] = _toward(a0, a1, d0, d1)
        along = d0 * a0 + d1 * a1 + d2 * a2
        p0, p1, p2 = d0 - along * a0, d1 - along * a1, d2 - along * a2
        p_pos, p_neg = geo.pseudo_angles(y[j], x[j])
        on_line = p0 * p0 + p1 * p1 + p2 * p2 < tie2  # excluded (inf), like i₁ and i₂
        pseudo[j] = np.inf if on_line else p_pos
        pseudo_neg[j] = np.inf if on_line else p_neg
    pseudo[i1], pseudo_neg[i1], pseudo[i2], pseudo_neg[i2] = np.inf, np.inf, np.inf, np.inf
    min_pos, min_neg = np.inf, np.inf
    for j in range(dx.shape[0]):
        min_pos, min_neg = min(min_pos, pseudo[j]), min(min_neg, pseudo_neg[j])
    i_pos, _, flat_pos = geo.robust_min_angle(pseudo, min_pos, y, x, 1.0, angle_tol, flat_angle, s.cand_index,
                                              s.cand_angle)
    i_neg, _, flat_neg = geo.robust_min_angle(pseudo_neg, min_neg, y, x, -1.0, angle_tol, flat_angle, s.cand_index,
                                              s.cand_angle)
    flip = -1.0 if direction < 0.0 else 1.0
    if abs(direction) < contact and (flat_pos or flat_neg):
        flip = 1.0 if flat_pos else -1.0
    if abs(direction) < balance and not flat_pos and not flat_neg:
        flip = 1.0
        if code == _OK:
            code = _UNDECIDED
    if flip > 0.0:
        return i_pos, i_neg, flip, code
    return i_neg, i_pos, flip, code


@numba.njit(**_JIT)
def _max_angular_gap(rel, members, m, angles) -> float:
    """Largest gap [rad] between the directions of the 2-D points ``rel[members[:m]]`` around the origin.

    The angles are sorted by insertion (the sets are a face's vertices, and usually the four extreme ones).
    """
    for c in range(m):
        a = np.arctan2(rel[members[c], 1], rel[members[c], 0])
        j = c
        while j > 0 and angles[j - 1] > a:
            angles[j] = angles[j - 1]
            j -= 1
        angles[j] = a
    gap = angles[0] + 2.0 * np.pi - angles[m - 1]
    for c in range(1, m):
        gap = max(gap, angles[c] - angles[c - 1])
    return gap


@numba.njit(**_JIT)
def _stable(g, motion, i1, contact, angle_tol, tie, s) -> bool:
    """Phase 4: is the placed CoG strictly inside the hull of the vertices on the support?

    ``s.wx, s.wy, s.wz`` are the world vertices before the placing ``motion``. Vertices within ``contact`` of the
    lowest contact's height are on the support; the CoG is strictly inside their hull iff there are at least three,
    none within ``tie`` of it, and their largest angular gap around it is below π − ``angle_tol``. The gap of the
    extreme points in ±x, ±y is decided first: adding points only splits gaps (also in floating point: the angles
    are the same numbers), so if it is already small enough so is the full set's.
    """
    wx, wy, wz, z_all = s.wx, s.wy, s.wz, s.z
    rel, members = s.rel, s.cand_index  # scratch: contact offsets from the CoG, their indices
    gx, gy, _ = _rotate(motion, g[0], g[1], g[2])
    gx, gy = gx + motion[0, 3], gy + motion[1, 3]
    m20, m21, m22, m23 = motion[2, 0], motion[2, 1], motion[2, 2], motion[2, 3]
    for j in range(wx.shape[0]):
        z_all[j] = m20 * wx[j] + m21 * wy[j] + m22 * wz[j] + m23
    z0 = z_all[i1]
    m = 0
    lo_x, hi_x, lo_y, hi_y = 0, 0, 0, 0
    for j in range(wx.shape[0]):
        if z_all[j] <= z0 + contact:
            px, py, _ = _rotate(motion, wx[j], wy[j], wz[j])
            rx, ry = px + motion[0, 3] - gx, py + motion[1, 3] - gy
            if rx * rx + ry * ry < tie * tie:
                return False
            rel[m, 0], rel[m, 1] = rx, ry
            lo_x = m if rx < rel[lo_x, 0] else lo_x
            hi_x = m if rx > rel[hi_x, 0] else hi_x
            lo_y = m if ry < rel[lo_y, 1] else lo_y
            hi_y = m if ry > rel[hi_y, 1] else hi_y
            m += 1
    if m < 3:
        return False
    extreme = s.extreme
    k = 0
    for c in (lo_x, hi_x, lo_y, hi_y):  # distinct ones
        k = geo.append_distinct(extreme, k, c)
    if k >= 2 and _max_angular_gap(rel, extreme, k, s.y) < np.pi - angle_tol:
        return True
    for c in range(m):
        members[c] = c
    return _max_angular_gap(rel, members, m, s.y) < np.pi - angle_tol


@numba.njit(**_JIT)
def _so3_angle(R) -> float:
    """Rotation angle [rad] of ``R[:3, :3]``."""
    return np.arccos(min(1.0, max(-1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0)))


@numba.experimental.jitclass(
    [("w", numba.float64[:, ::1]), ("wx", numba.float64[::1]), ("wy", numba.float64[::1]), ("wz", numba.float64[::1]),
     ("dx", numba.float64[::1]), ("dy", numba.float64[::1]), ("dz", numba.float64[::1]),
     ("z", numba.float64[::1]), ("rel", numba.float64[:, ::1]), ("y", numba.float64[::1]),
     ("x", numba.float64[::1]), ("pseudo", numba.float64[::1]), ("pseudo_neg", numba.float64[::1]),
     ("cand_index", numba.int64[::1]), ("cand_angle", numba.float64[::1]), ("extreme", numba.int64[::1])]
)
class _Scratch:
    """Per-vertex work arrays of one particle (reused by every particle of a batch): world vertices as coordinate
    rows ``w (3, K)`` (``wx, wy, wz`` are its rows) and offsets ``dx, dy, dz`` as separate arrays (so the per-vertex
    loops vectorise), placed heights ``z``, contact offsets ``rel (K, 2)``, angles and candidates."""

    def __init__(self, k: int):
        self.w = np.empty((3, k))
        self.wx, self.wy, self.wz = self.w[0], self.w[1], self.w[2]
        self.dx, self.dy, self.dz = np.empty(k), np.empty(k), np.empty(k)
        self.z, self.rel = np.empty(k), np.empty((k, 2))
        self.y, self.x = np.empty(k), np.empty(k)
        self.pseudo, self.pseudo_neg = np.empty(k), np.empty(k)
        self.cand_index, self.cand_angle = np.empty(k, dtype=np.int64), np.empty(k)
        self.extreme = np.empty(4, dtype=np.int64)

    def world(self, j: int) -> tuple[float, float, float]:
        """World position of vertex ``j``."""
        return self.wx[j], self.wy[j], self.wz[j]


_F1, _F3 = numba.float64[::1], numba.float64[:, :, ::1]


@numba.njit(
    numba.void(_IN2, _IN1, _IN2, _IN3, numba.float64, _IN1, _F3, _F3, numba.int64[:, ::1], _F1,
               numba.int64[::1], numba.boolean[:, ::1]),
    **_JIT,
)
def _place_batch(vertices, cog, X_WG, X_GO, support_z, tol, out, out_alt, index, flip, code, flags):
    """Place every particle: contacts, motion, stability and placed pose ``out[n] = G⁻¹ · motion · X_WG · X_GO[n]``.

    ``tol`` = (tie, angle, contact, flat_angle, balance). Per particle ``index`` = (i₁, i₂, i₃, i₃ of the other
    sense), ``code`` (0 ok, 1 balanced on i₁, 2 undecided, 3 unstable), ``flags`` = (skip phase 2, stable,
    stable the other way, the other way turns less). Undecided particles also get ``out_alt``, the pose reached
    turning the other way in phase 3.
    """
    tie, angle_tol, contact, flat_angle, balance = tol[0], tol[1], tol[2], tol[3], tol[4]
    k = vertices.shape[0]
    s = _Scratch(k)
    vertices_t = np.ascontiguousarray(vertices.T)  # coordinate rows
    g = np.empty(3)
    C, motion, tmp, G_inv = np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4)), np.zeros((4, 4))
    rot1, rot2, rot3 = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    _inverse_into(X_WG, G_inv)
    wz = s.wz
    for n in range(X_GO.shape[0]):
        geo.mm4_into(X_WG, X_GO[n], C)
        geo.transform_coordinate_rows(C, vertices_t, s.w)
        i1, zmin = 0, np.inf
        for j in range(k):
            zmin = min(zmin, wz[j])
        while wz[i1] > zmin + tie:  # the first vertex within tie of the lowest
            i1 += 1
        geo.transform_point_into(C, cog, g)
        i2, theta1, skip, c = _phase2(g, i1, tie, angle_tol, contact, balance, s)
        ax, ay = _tilt_axis(s.wx[i1] - g[0], s.wy[i1] - g[1], skip)
        _axis_angle_into(ax, ay, 0.0, theta1, rot1)
        i3, i3_alt, sense, c = _phase3(g, i1, i2, rot1, c, tie, angle_tol, contact, flat_angle, balance, s)
        _motion_into(s.world(i1), s.world(i2), s.world(i3), g, sense, skip, support_z, rot2, rot3, motion)
        stable = _stable(g, motion, i1, contact, angle_tol, tie, s)
        if c == _OK and not stable:
            c = _UNSTABLE
        geo.mm4_into(G_inv, motion, tmp)
        geo.mm4_into(tmp, C, out[n])
        index[n, 0], index[n, 1], index[n, 2], index[n, 3] = i1, i2, i3, i3_alt
        flip[n], code[n] = sense, c
        flags[n, 0], flags[n, 1], flags[n, 2], flags[n, 3] = skip, stable, False, False
        if c == _UNDECIDED:
            turn = _so3_angle(motion)
            _motion_into(s.world(i1), s.world(i2), s.world(i3_alt), g, -sense, skip, support_z, rot2, rot3, motion)
            flags[n, 2] = _stable(g, motion, i1, contact, angle_tol, tie, s)
            flags[n, 3] = _so3_angle(motion) < turn - angle_tol
            geo.mm4_into(G_inv, motion, tmp)
            geo.mm4_into(tmp, C, out_alt[n])


@numba.njit(parallel=True, **_JIT)
def _place_chunks(vertices, cog, X_WG, X_GO, support_z, tol, out, out_alt, index, flip, code, flags, chunks) -> None:
    """:func:`_place_batch` over ``chunks`` blocks of particles in parallel threads (:mod:`._parallel`)."""
    if chunks == 1:
        _place_batch(vertices, cog, X_WG, X_GO, support_z, tol, out, out_alt, index, flip, code, flags)
        return
    for c in numba.prange(chunks):
        lo, hi = block(X_GO.shape[0], chunks, c)
        _place_batch(vertices, cog, X_WG, X_GO[lo:hi], support_z, tol, out[lo:hi], out_alt[lo:hi], index[lo:hi],
                     flip[lo:hi], code[lo:hi], flags[lo:hi])


_C3 = numba.complex128[:, :, ::1]


@numba.njit(numba.void(_IN2, _IN2, _C3, _IN2, _IN1, numba.float64, numba.boolean, numba.float64, _C3), **_JIT)
def _fixed_contact_batch(X_WG, G_inv, X_GO, fixed, cog, sense, skip, support_z, out):
    """Placed poses ``out[m] = G⁻¹ · motion · X_WG · X_GO[m]`` for complex poses ``X_GO (M, 4, 4)`` with the
    contacts fixed to the object-frame points ``fixed (3, 3)`` (the complex step of the linearised mode)."""
    C, motion, tmp = np.empty((4, 4), np.complex128), np.empty((4, 4), np.complex128), np.empty((4, 4), np.complex128)
    rot1, rot2 = np.empty((3, 3), np.complex128), np.empty((3, 3), np.complex128)
    p, g = np.empty((3, 3), np.complex128), np.empty(3, np.complex128)
    for m in range(X_GO.shape[0]):
        geo.mm4_into(X_WG, X_GO[m], C)
        for i in range(3):
            geo.transform_point_into(C, fixed[i], p[i])
        geo.transform_point_into(C, cog, g)
        _motion_into(p[0], p[1], p[2], g, sense, skip, support_z, rot1, rot2, motion)
        geo.mm4_into(G_inv, motion, tmp)
        geo.mm4_into(tmp, C, out[m])


# --- public API ------------------------------------------------------------------------------------------------


def _as_array(a: np.ndarray, shape: tuple, name: str) -> np.ndarray:
    """``a`` as a C-contiguous float64 array of ``shape`` (``-1``: any length >= 1), else a ValueError."""
    arr = np.ascontiguousarray(a, dtype=float)
    if arr.ndim != len(shape) or any(s != -1 and s != t for s, t in zip(shape, arr.shape, strict=True)) or (
        arr.size == 0
    ):
        raise ValueError(f"{name} must have shape {tuple('N' if s == -1 else s for s in shape)}, got {arr.shape}")
    # A finite sum means finite entries (NaN and inf propagate); only an overflowing sum needs the full test.
    if not math.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def place_poses(
    vertices: np.ndarray,
    cog: np.ndarray,
    X_WG: np.ndarray,
    X_GO: np.ndarray,
    *,
    support_z: float = 0.0,
    tolerances: geo.Tolerances,
    geometry: geo.PartGeometry | None = None,
    return_contacts: bool = False,
    on_balance: str = "split",
    split_coins: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Place a batch of object poses (compiled kernel, one loop over the particles).

    Parameters
    ----------
    vertices : (K, 3) array
        Object-frame vertices (hull vertices suffice) [m].
    cog : (3,) array
        Object-frame centre of gravity [m].
    X_WG : (4, 4) array
        Gripper pose at release.
    X_GO : (N, 4, 4) array
        Object poses relative to the gripper before placing.
    support_z : float
        Height of the support plane in the world [m].
    tolerances : Tolerances
    geometry : PartGeometry, optional
        The part (its symmetries decide balanced placements); built from ``vertices`` when needed otherwise.
    return_contacts : bool
        Also return the chosen contacts (internal, for the linearised mode).
    on_balance : {"split", "fail"}
        A particle balanced on an edge whose two ways out differ falls one way or the other (``"split"``: by its
        coin in ``split_coins``, else by particle parity) or fails with "Balanced at the second rotation"
        (``"fail"``, the linearised mode's single pose).
    split_coins : (N,) bool array, optional
        One fair coin per particle (:func:`~uamp_drake.actions._geometry.balance_coins`).

    Returns
    -------
    X_GO_new : (N, 4, 4) array
        Placed poses relative to the same gripper frame.
    reason : (N,) object array
        "" where the placement is stable, else the failure string.
    """
    if on_balance not in _ON_BALANCE:
        raise ValueError(f"on_balance must be one of {_ON_BALANCE}, got {on_balance!r}")
    vertices = _as_array(vertices, (-1, 3), "vertices")
    X_WG = _as_array(X_WG, (4, 4), "X_WG")
    X_GO = _as_array(X_GO, (-1, 4, 4), "X_GO")
    n = len(X_GO)
    out, out_alt = np.empty((n, 4, 4)), np.zeros((n, 4, 4))
    index, flip = np.empty((n, 4), dtype=np.int64), np.empty(n)
    code, flags = np.empty(n, dtype=np.int64), np.empty((n, 4), dtype=bool)
    tol = np.array([tolerances.tie, tolerances.angle, tolerances.contact, tolerances.flat_angle, tolerances.balance])
    _place_chunks(vertices, _as_array(cog, (3,), "cog"), X_WG, X_GO, float(support_z), tol, out, out_alt, index,
                  flip, code, flags, row_chunks(n))
    # CoG exactly above the contact line (code 2): both senses were evaluated; if both are stable and end in
    # equivalent poses (a round part lying on its side rolls by half a facet either way), the choice is immaterial
    # and the smaller turn is kept; otherwise it is an unstable equilibrium ("split": either way; "fail").
    undecided = code == _UNDECIDED
    if undecided.any():
        u = np.flatnonzero(undecided)
        if geometry is None:
            geometry = geo.PartGeometry.from_arrays(vertices, cog, hull_vertices=vertices)
        stable_c, stable_a = flags[u, 1], flags[u, 2]
        same = stable_a & stable_c & geometry.equivalent(out[u], out_alt[u], 10.0 * tolerances.contact)
        take_alt = same & flags[u, 3]
        code[u[same]] = _OK
        if on_balance == "split":
            coin = split_coins[u] if split_coins is not None else u % 2 == 1
            take_alt |= ~same & coin
            code[u[~same]] = np.where(np.where(coin, stable_a, stable_c), _OK, _UNSTABLE)[~same]
        t = u[take_alt]
        out[t] = out_alt[t]
        index[t, 2] = index[t, 3]
        flip[t] = -flip[t]
    if return_contacts:
        return out, _REASONS[code], _Contacts(index[:, 0], index[:, 1], index[:, 2], flip, flags[:, 0].copy())
    return out, _REASONS[code]


def _linear_map(vertices, cog, X_WG, X_GO, support_z, tol, geometry=None):
    """Fixed-contact place map at the mean; returns (mean_out, reason, function of complex poses)."""
    mean_out, reason, c = place_poses(vertices, cog, X_WG, X_GO[None], support_z=support_z, tolerances=tol,
                                      geometry=geometry, return_contacts=True, on_balance="fail")
    fixed = np.ascontiguousarray(vertices[[c.i1[0], c.i2[0], c.i3[0]]], dtype=float)
    X_WG = np.ascontiguousarray(X_WG, dtype=float)
    G_inv = geo.inverse(X_WG)
    cog = np.ascontiguousarray(cog, dtype=float)

    def apply(X_GO_batch: np.ndarray) -> np.ndarray:
        X_GO_batch = np.ascontiguousarray(X_GO_batch, dtype=complex)
        out = np.empty(X_GO_batch.shape, dtype=complex)
        _fixed_contact_batch(X_WG, G_inv, X_GO_batch, fixed, cog, float(c.flip[0]), bool(c.skip1[0]),
                             float(support_z), out)
        return out

    return mean_out[0], str(reason[0]), apply


def place_update(
    part: object,
    belief_GO,
    X_WG: np.ndarray,
    *,
    support_z: float = 0.0,
    gripper: GripperModel | None = None,
    mode: str = "particles",
    n_particles: int = 100,
    rng: np.random.Generator | None = None,
    tolerances: geo.Tolerances | None = None,
) -> ActionResult:
    """Belief of the object after releasing it onto the support plane z = ``support_z``.

    Parameters
    ----------
    part : Part or PartGeometry
        The part (its hull vertices and CoG are used).
    belief_GO : PoseBelief
        Object pose relative to the gripper frame G (``frame == "G"``).
    X_WG : (4, 4) array
        Gripper pose in the world at release.
    support_z : float
        World height of the support [m].
    gripper : GripperModel, optional
        Unused by the frictionless place model (accepted for a uniform action signature).
    mode : {"particles", "linear"}
    n_particles : int
        Number of particles (particle mode).
    rng : numpy.random.Generator
        Required in particle mode.
    tolerances : Tolerances, optional
        Defaults to :meth:`Tolerances.for_size` of the part.

    Returns
    -------
    ActionResult
        Belief relative to the same gripper frame G, failure mask and reasons.
    """
    del gripper
    geom = geo.part_geometry(part)
    tol = geo.Tolerances.for_size(geom.size) if tolerances is None else tolerances
    X_WG = validate_inputs(belief_GO, X_WG, mode, n_particles, rng)
    vertices = geom.hull_vertices
    if mode == "linear":
        mean_out, reason, apply = _linear_map(vertices, geom.cog, X_WG, belief_GO.mean, support_z, tol, geom)
        if reason:
            return linear_result(None, None, reason)
        jac = geo.lie_jacobian(apply(geo.lie_perturbations(belief_GO.mean)), mean_out)
        return linear_result(mean_out, jac @ belief_GO.cov @ jac.T, "")
    particles, coins = sample_particles(belief_GO, n_particles, rng)
    placed, reasons = place_poses(
        vertices, geom.cog, X_WG, particles, support_z=support_z, tolerances=tol, geometry=geom, split_coins=coins
    )
    return fit_result(placed, reasons, belief_GO.mean)


def place_linear_rpy(
    part: object,
    p_GO: np.ndarray,
    cov_rpy: np.ndarray,
    X_WG: np.ndarray,
    *,
    support_z: float = 0.0,
    tolerances: geo.Tolerances | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """RPY-coordinate linearised place (ALGORITHMS.md §3.5), as used by the reference's RPY test vectors.

    Parameters
    ----------
    p_GO : (6,) array
        Mean object pose relative to G as (x, y, z, roll, pitch, yaw).
    cov_rpy : (6, 6) array
        Euclidean covariance of that 6-vector.

    Returns
    -------
    (p_new, cov_new) : the placed mean (same parametrisation) and J Σ Jᵀ.

    Raises
    ------
    ActionFailed
        With the reference's message when the mean placement is balanced or unstable.
    """
    geom = geo.part_geometry(part)
    tol = geo.Tolerances.for_size(geom.size) if tolerances is None else tolerances
    p_GO = np.asarray(p_GO, dtype=float)
    X_GO = geo.rpy_matrix(p_GO)
    mean_out, reason, apply = _linear_map(
        geom.hull_vertices, geom.cog, np.asarray(X_WG, dtype=float), X_GO, support_z, tol, geom
    )
    if reason:
        raise geo.ActionFailed(reason)
    perturbed = p_GO + 1j * geo.COMPLEX_STEP * np.eye(6)
    out = geo.matrix_rpy(apply(geo.rpy_matrix(perturbed)))
    jac = np.imag(out).T / geo.COMPLEX_STEP
    return geo.matrix_rpy(mean_out), jac @ np.asarray(cov_rpy, dtype=float) @ jac.T
