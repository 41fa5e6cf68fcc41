"""Grasp: close the flat pads on a part resting on the support (paper §III-C-2; ALGORITHMS.md §4).

Model (frictionless, quasi-static). Work in the rotated world W' where the pads close along +x, z is up. The part
material between the pads (per-particle cut of the mesh by the pad region, :mod:`._cut`) is projected on the
table plane; the pads touch its extreme points and turn it about the vertical (phase 2) until an edge lies flat on
one pad with the opposite contact inside that edge's span (phase 3). It then turns about that edge until a fourth
point touches a pad (phase 4), and is stable iff the convex hulls of the points on the two pads intersect
(phase 5). The pads centre the part, the CoG keeps its coordinate along the pads and the lowest point its height.

The cut is taken at the particle's pose, but the pad region is fixed to the gripper: as the part turns, material
enters and leaves it. Two departures from the reference (issue 20, :mod:`._settle`) keep the predicted pose
physical: (1) an edge of the projected cut whose ends lie on a common *vertical* plane of the region (the pad
strip's sides, or the tip plane of a side grasp) is made by the cut, not by the part, and is never accepted as
flat on a pad (the reference turns such a cut by ~90° until those edges lie on the pads, while the material
beyond them reaches past the pads); where the cut offers no accepted edge, the part turns to the first edge of the
part that lies flat on a pad and the walk continues from there with a new cut; (2) a predicted pose is accepted
only where the cut *at that pose* lies between the pads (to ``Tolerances.penetration``) and still passes phase 5;
otherwise the grasp is evaluated again from that pose, at most :data:`._settle.MAX_ROUNDS` times, and a particle
that reaches no consistent contact fails with "No consistent contact between the pads". The linearised mode runs
the same rounds on its single pose and chains their Jacobians.

Frames: ``X_WG`` is the gripper pose when the fingers close (y_G, the closing axis, must be horizontal); the
belief is ``X_GO`` relative to that G, and so is the result (the part is held).

Failures (ALGORITHMS.md §2.6): "The object cannot be grasped" (nothing between the pads, or wider than the
opening), "Unstable after gripping", "Invalid gripper transform", "Balanced at the first rotation"; and ours, "No
consistent contact between the pads" (above).
Unlike the reference (checks off in particle mode), unstable and undetermined particles are flagged, so an
action that might drop the part is invalid for the planner.

Fixes of the reference (ALGORITHMS.md §10.3–10.4): the projected hull of the cut is built for all particles at
once (:func:`._hull.hull_2d`) and the walk is evaluated as rotating calipers over its edges (:func:`_grasp_walk`),
so it is bounded by construction (one turn) and contacts are indices of real points (no hull-to-mesh lookup); large
pad contact sets of phase 5 are reduced to their extreme points; tolerances scale with the part.

Implementation: the projected hull skips the cut points that cannot change it (``redundant`` of :func:`._cut.cut`:
projections repeated, inside a segment of a vertical cut plane, or deep inside the always-cut core), phases 4–5
still use every point. After the cut and the hull, phases 2–5 and the motion run in one compiled kernel over the
particles (:func:`_grasp_rows`, numba); only the resolution of balanced starts (pose equivalence, random split)
is numpy. The motion formula (:func:`_grasp_rotation`, :func:`_grasp_translation`) is written once for real and
complex arguments: the linearised mode runs it on complex-step perturbations. The kernel compiles in helpers of
:mod:`._geometry` and ``_hull._hull_rows``; numba's cache does not notice edits to them (delete this module's
``__pycache__`` kernel caches after changing them).

Balanced configurations (the reference decides them by rounding noise, §10.3) — a lever arm below
``Tolerances.balance`` (1e-6·size) is zero:

* *first rotation* (the two extreme points exactly opposite, e.g. a round part, a box held across a diagonal, or
  both extreme points on the same edge plane of the pads, whose cut points all share one coordinate along the
  pads): no torque, so the sense of the turn is undetermined. If one sense needs no turn at all, it is taken.
  Otherwise both senses are evaluated; if they end in **equivalent poses**
  (:meth:`._geometry.PartGeometry.equivalent`: equal up to a symmetry of the mesh, or up to a rotation about the
  axis of a ``symmetric_x`` part — a round part rolling between the pads ends in the same state), the smaller turn
  is taken. If they differ, the configuration is an unstable equilibrium decided by perturbations below the
  model's resolution: in particle mode the particle goes one way or the other at random (the belief shows the
  two outcomes as spread, like the particles next to the balance, which the sign of their lever arm sends either
  way); a single pose (linearised mode) fails with "Balanced at the first rotation".
* *second rotation* (the opposite contact exactly in the plane of the pad edge, e.g. a disc or a cylinder held
  across its axis): no torque about the edge. The part turns towards a side where a fourth point already touches
  a pad; if there is none it stays as it is, resting on its support (the premise of the grasp model). It never
  fails for this reason.

A particle with a lever arm above that band turns in the sense the reference's sign test gives: with a noisy
belief the particles on both sides of a balance then form a mixture (large covariance), as in the reference.
The linearised second angle uses the absolute value the reference forgot (§10.4).

``legacy_x_closing=True`` reproduces the older convention of the reference's grasp test vectors
(ALGORITHMS.md §8.3): pads normal to gripper **x** and no cut.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from uamp_drake.actions import _geometry as geo
from uamp_drake.actions._cut import cut_checked
from uamp_drake.actions._fit import fit_result, linear_result, sample_particles, validate_inputs
from uamp_drake.actions._hull import _hull_rows, hull_2d_checked
from uamp_drake.actions._parallel import block, row_chunks
from uamp_drake.actions._settle import Round, linear_chain, settle
from uamp_drake.actions.push import INVALID_TRANSFORM, horizontal_frame, region_planes, region_vertical
from uamp_drake.actions.result import ActionResult
from uamp_drake.gripper import DEFAULT_GRIPPER, GripperModel
from uamp_drake.se3 import _JIT

CANNOT_GRASP = "The object cannot be grasped"
UNSTABLE = "Unstable after gripping"
BALANCED_FIRST = "Balanced at the first rotation"
BALANCED_SECOND = "Balanced at the second rotation"  # kept for callers; grasp no longer fails with it
#: No pose within :data:`._settle.MAX_ROUNDS` re-cuts at which the pads hold the part without entering it.
NO_CONSISTENT_CONTACT = "No consistent contact between the pads"


_OK, _UNSTABLE, _CANNOT, _BALANCED, _STEP = 0, 1, 2, 3, 4
#: ``_STEP``: turned to the first edge of the part flat on a pad, to be re-cut and continued (:func:`._settle.settle`).
_REASONS = np.array(["", UNSTABLE, CANNOT_GRASP, BALANCED_FIRST, NO_CONSISTENT_CONTACT], dtype=object)
#: Integer fields of a branch outcome: contact points (indices into the cut), fourth contact on the t1 pad, lowest
#: hull vertex after the rotation, whether the walk found a configuration.
_T1, _T2, _T3, _T4, _SAME, _LOW, _WALK_OK = range(7)
#: Real fields: the side of the t1 pad (-1 left, +1 right), rotation sense, sign of the second turn, first angle.
_SIDE, _FD, _SIGMA2, _ANGLE = range(4)
#: Phase 5 tests at most this many pairs of pad contacts; beyond, a contact set is reduced to its extreme points.
_PAIRS_MAX = 4096


@dataclass(frozen=True)
class FixedContacts:
    """The contacts and discrete choices of each grasped pose, which the linearised mode keeps fixed (gathered
    only when asked for: the particle mode never does)."""

    cut: np.ndarray  #: (N, K, 3) the cut points (object frame)
    idx: np.ndarray  #: (N, 2, 7) per sense slot, the integer branch fields
    val: np.ndarray  #: (N, 2, 4) per sense slot, the real branch fields
    slot: np.ndarray  #: (N,) the chosen slot
    low1_index: np.ndarray  #: (N,) the lowest hull vertex before the grasp
    hull_vertices: np.ndarray  #: (K', 3) the part's hull vertices (object frame)
    G_W: np.ndarray  #: (4, 4) the rotated world frame W' of the pads

    @property
    def ix(self) -> np.ndarray:
        """(N, 7) the integer branch fields of the chosen outcome."""
        return self.idx[np.arange(len(self.slot)), self.slot]

    @property
    def vl(self) -> np.ndarray:
        """(N, 4) its real branch fields."""
        return self.val[np.arange(len(self.slot)), self.slot]

    @property
    def points(self) -> np.ndarray:
        """(N, 4, 3) the contacts t1, t2, t3, t4 (object frame; without a fourth contact, t4 is the first cut point,
        unused)."""
        rows = np.arange(len(self.ix))
        return self.cut[rows[:, None], self.ix[:, [_T1, _T2, _T3, _T4]].clip(min=0)]

    @property
    def low1(self) -> np.ndarray:
        """(N, 3) the lowest hull vertex before the grasp."""
        return self.hull_vertices[self.low1_index]

    @property
    def low2(self) -> np.ndarray:
        """(N, 3) the lowest hull vertex after the rotation."""
        return self.hull_vertices[self.ix[:, _LOW]]

    @property
    def choices(self) -> tuple[np.ndarray, ...]:
        """(side, fd, sigma2, same_pad, has_t4), each (N,)."""
        return (self.vl[:, _SIDE], self.vl[:, _FD], self.vl[:, _SIGMA2], self.ix[:, _SAME] == 1, self.ix[:, _T4] >= 0)


@numba.njit(**_JIT)
def _grasp_rotation(p1, p2, p3, p4, side, fd, sigma2, same_pad, has_t4, rot) -> None:
    """Rotation ``rot (3, 3)`` of the grasped part (rotated world frame W') for fixed contacts (one row;
    complex-safe: the linearised mode runs it on complex-step perturbations).

    Phase 2 turns the edge ``p1 → p2`` flat on its pad (about the vertical, sense ``fd``); phase 4 turns about that
    edge (sign ``sigma2``) until ``p4`` touches the t1 pad (``same_pad``) or the other one; no fourth contact
    (``has_t4`` False) is no second turn.
    """
    a1 = fd * geo.atan2_cs(-side * (p2[0] - p1[0]), -fd * side * (p2[1] - p1[1]))
    c1, s1 = np.cos(a1), np.sin(a1)
    q1x, q1y, q1z = c1 * p1[0] - s1 * p1[1], s1 * p1[0] + c1 * p1[1], p1[2]
    q2x, q2y, q2z = c1 * p2[0] - s1 * p2[1], s1 * p2[0] + c1 * p2[1], p2[2]
    ex, ey, ez = q2x - q1x, q2y - q1y, q2z - q1z
    norm = np.sqrt(ex * ex + ey * ey + ez * ez)
    if not norm.real > 0.0:
        norm = 1.0 + 0.0 * norm
    ax, ay, az = sigma2 * (ex / norm), sigma2 * (ey / norm), sigma2 * (ez / norm)
    if same_pad:
        ox, oy, oz, sense = q1x, q1y, q1z, -side
    else:
        ox, oy, oz = c1 * p3[0] - s1 * p3[1], s1 * p3[0] + c1 * p3[1], p3[2]
        sense = side
    dx = (c1 * p4[0] - s1 * p4[1]) - ox
    dy = (s1 * p4[0] + c1 * p4[1]) - oy
    dz = p4[2] - oz
    beta = geo.atan2_cs(sense * dx, sense * (az * dy - ay * dz)) if has_t4 else 0.0 * dx
    cb, sb = np.cos(beta), np.sin(beta)
    omc = 1.0 - cb
    # Rodrigues (axis a, angle beta) times Rz(a1), row by row.
    m = ((cb + omc * (ax * ax), omc * (ax * ay) - sb * az, sb * ay + omc * (ax * az)),
         (sb * az + omc * (ay * ax), cb + omc * (ay * ay), omc * (ay * az) - sb * ax),
         (omc * (az * ax) - sb * ay, sb * ax + omc * (az * ay), cb + omc * (az * az)))  # fmt: skip
    for i in range(3):
        rot[i, 0] = m[i][0] * c1 + m[i][1] * s1
        rot[i, 1] = m[i][1] * c1 - m[i][0] * s1
        rot[i, 2] = m[i][2]


@numba.njit(**_JIT)
def _grasp_translation(p1, p3, c, low1_z, low2, x_center, out) -> None:
    """Translation of the grasped part for the rotation ``out[:3, :3]``: the pads centre the contacts ``p1, p3``
    on ``x_center``, the CoG ``c`` keeps its coordinate along the pads and the lowest point its height
    ``low1_z`` (``low2``: the point lowest after the rotation). Completes the pose ``out (4, 4)``."""
    r = out[:3, :3]
    x1 = r[0, 0] * p1[0] + r[0, 1] * p1[1] + r[0, 2] * p1[2]
    x3 = r[0, 0] * p3[0] + r[0, 1] * p3[1] + r[0, 2] * p3[2]
    cy = r[1, 0] * c[0] + r[1, 1] * c[1] + r[1, 2] * c[2]
    z2 = r[2, 0] * low2[0] + r[2, 1] * low2[1] + r[2, 2] * low2[2]
    out[0, 3] = x_center - 0.5 * (x1 + x3)
    out[1, 3] = c[1] - cy
    out[2, 3] = low1_z - z2
    out[3, :3] = 0.0
    out[3, 3] = 1.0


@numba.njit(**_JIT)
def _grasp_motions(p, c, low1_z, low2, side, fd, sigma2, same_pad, has_t4, x_center, out) -> None:
    """World (W') motions ``out (K, 4, 4)`` for the contacts ``p (K, 4, 3)``, CoGs ``c (K, 3)``, heights of the
    lowest point before ``low1_z (K,)`` and lowest points after ``low2 (K, 3)``, with one set of discrete choices
    (the linearised mode's complex-step rows)."""
    for i in range(p.shape[0]):
        _grasp_rotation(p[i, 0], p[i, 1], p[i, 2], p[i, 3], side, fd, sigma2, same_pad, has_t4, out[i, :3, :3])
        _grasp_translation(p[i, 0], p[i, 2], c[i], low1_z[i], low2[i], x_center, out[i])


@numba.njit(**_JIT)
def _grasp_walk(P, n, pL0, pR0, fd, accept, tie, cut_side, posL, nxtL, aL, posR, nxtR, aR):
    """Phases 2–3 on one CCW hull ``P[:n]``: both pads walk around it until an edge lies flat on a pad with the
    opposite contact inside that edge's span (ALGORITHMS.md §4.3 step 5). An edge whose ends lie on a common
    vertical plane of the pad region (``cut_side[i] & cut_side[j]``, bit masks of those planes per hull vertex,
    :func:`._geometry.cut_sides`) is made by the cut, not by the part, and is never accepted as flat.

    Rotating-calipers form of the reference's walk: every edge of each pad's chain is an event at the angle that
    makes it flat; the opposite contact at that angle is the opposite chain advanced past all its earlier events
    (ties: the left pad goes first, as in the reference). The first accepted event wins. Bounded by construction
    (one turn), unlike the reference's open loop (§10.4). The first ``geo.WALK_FIRST`` events of each pad are
    evaluated first, all of them only if the outcome depends on later ones. Returns (angle, side, h1, h2, h3,
    ok), ``h*`` hull positions of the contacts (t1, t2 on the flat pad, t3 opposite).
    """
    limit = geo.WALK_FIRST
    while True:
        result, decided = _grasp_walk_events(P, n, pL0, pR0, fd, accept, tie, cut_side, posL, nxtL, aL, posR, nxtR,
                                             aR, limit)
        if decided:
            return result
        limit = n


@numba.njit(**_JIT)
def _grasp_walk_events(P, n, pL0, pR0, fd, accept, tie, cut_side, posL, nxtL, aL, posR, nxtR, aR, limit):
    """:func:`_grasp_walk` over the first ``limit`` events of each pad: ``(result, decided)``, ``decided`` False
    when the outcome depends on events beyond them (then the caller evaluates all)."""
    nl = geo.caliper_row(P, n, pL0, fd, 1.0, posL, nxtL, aL, limit)
    nr = geo.caliper_row(P, n, pR0, fd, -1.0, posR, nxtR, aR, limit)
    whole_l, whole_r = nl < limit or limit >= n, nr < limit or limit >= n
    undecided = (0.0, -1.0, pL0, pL0, pR0, False), False
    step = 1 if fd > 0.0 else -1
    kl, c, h3 = -1, 0, pR0
    for k in range(nl):  # left pad events; the opposite contact: right chain past its events before aL[k]
        while c < nr and aR[c] < aL[k]:
            c += 1
        if c == nr and not whole_r:
            return undecided
        a = fd * aL[k]
        sn, cs = np.sin(a), np.cos(a)
        o = (pR0 - step * c) % n
        yl = fd * (sn * P[posL[k], 0] + cs * P[posL[k], 1])
        ynl = fd * (sn * P[nxtL[k], 0] + cs * P[nxtL[k], 1])
        yr = fd * (sn * P[o, 0] + cs * P[o, 1])
        if yl - accept <= yr and yr <= ynl + accept and yl + tie < ynl and not cut_side[posL[k]] & cut_side[nxtL[k]]:
            kl = k
            h3 = o
            break
    if kl < 0 and not whole_l:
        return undecided
    c = 0
    for k in range(nr):  # right pad events before the accepted left one (the left pad wins ties)
        if kl >= 0 and not aR[k] < aL[kl]:
            break
        while c < nl and aL[c] <= aR[k]:
            c += 1
        if c == nl and not whole_l:
            return undecided
        a = fd * aR[k]
        sn, cs = np.sin(a), np.cos(a)
        o = (pL0 - step * c) % n
        yr = fd * (sn * P[posR[k], 0] + cs * P[posR[k], 1])
        ynr = fd * (sn * P[nxtR[k], 0] + cs * P[nxtR[k], 1])
        yl = fd * (sn * P[o, 0] + cs * P[o, 1])
        if ynr - accept <= yl and yl <= yr + accept and ynr + tie < yr and not cut_side[posR[k]] & cut_side[nxtR[k]]:
            return (aR[k], 1.0, posR[k], nxtR[k], o, True), True
    else:
        if not whole_r:  # right events beyond the computed ones may precede the accepted left one
            return undecided
    if kl >= 0:
        return (aL[kl], -1.0, posL[kl], nxtL[kl], h3, True), True
    return (0.0, -1.0, pL0, pL0, pR0, False), True


@numba.njit(**_JIT)
def _pad_offsets(ur, mask, p1, p3, a2, side, tie, x, y, pos, neg) -> None:
    """Phase 4's candidates for both senses of the turn, from the points ``ur (3, M)`` (coordinate rows).

    A candidate (index ``2·point + pad``) is a point and a pad: 0 the t1 pad about ``p1``, 1 the other about
    ``p3``. Turning about ``±a2``, it reaches the pad at the angle ``atan2(|d_x|, ±sense·q)`` in [0, π] for its
    offset ``d`` from the pad edge. Fills ``x = sense·q``, ``y = |d_x|`` and the pseudo-angles
    (:func:`._geometry.pseudo_angles`) of the turns about +a2 (``pos``) and −a2 (``neg``), all ``(2M,)``; ∞ for
    no candidate (a masked point, or one on the axis, which never reaches a pad). The loop is element-wise.
    """
    ux, uy, uz = ur[0], ur[1], ur[2]
    a21, a22 = a2[1], a2[2]
    for o in range(2):
        (ox, oy, oz), sense = (p1, -side) if o == 0 else (p3, side)
        for j in range(ur.shape[1]):
            d0, d1, d2 = ux[j] - ox, uy[j] - oy, uz[j] - oz
            q = a22 * d1 - a21 * d2
            use = mask[j] & ((abs(d0) >= tie) | (abs(q) >= tie))
            xc, yc = sense * q, abs(d0)
            p_pos, p_neg = geo.pseudo_angles(yc, xc)
            c = 2 * j + o
            x[c], y[c] = xc, yc
            pos[c] = p_pos if use else np.inf
            neg[c] = p_neg if use else np.inf


@numba.njit(**_JIT)
def _first_reached(x, y, pseudo, pmin, flip, angle_tol, flat, cand_index, cand_angle):
    """Phase 4 for one sense of the turn (about ``flip·a2``) over the candidates of :func:`_pad_offsets` (``pseudo``
    their pseudo-angles for that sense, ``pmin`` the smallest): whether one reaches a pad, whether the smallest
    angle is below ``flat``, and the first candidate within ``angle_tol`` of it
    (:func:`._geometry.robust_min_angle`); ``(False, False, 0)`` without candidates."""
    if pmin == np.inf:
        return False, False, 0
    best, _, is_flat = geo.robust_min_angle(pseudo, pmin, y, x, flip, angle_tol, flat, cand_index, cand_angle)
    return True, is_flat, best


@numba.njit(**_JIT)
def _phase4(ur, mask, p1, p3, a2, side, tie, angle_tol, flat, balance, cand):
    """Phase 4 on the rotated points ``ur (3, M)`` (coordinate rows) of one row: sign σ₂ of the turn about the pad
    edge ``a2`` through ``p1``, the fourth contact (point index, -1 when no turn happens) and whether it is on the
    t1 pad (:func:`_first_reached`; ``cand`` is scratch: x, y, pseudo-angles ±, candidate indices and
    angles, each ``(2M,)``)."""
    s2v = -side * ((p3[1] - p1[1]) * a2[2] - (p3[2] - p1[2]) * a2[1])
    sigma2 = 1.0 if s2v > 0.0 else -1.0
    x, y, pos, neg, cand_index, cand_angle = cand
    _pad_offsets(ur, mask, p1, p3, a2, side, tie, x, y, pos, neg)
    min_pos, min_neg = np.inf, np.inf
    for c in range(pos.shape[0]):
        min_pos, min_neg = min(min_pos, pos[c]), min(min_neg, neg[c])
    if abs(s2v) < balance:
        # Balanced (no squeeze torque about the edge): turn towards a side where a fourth point already touches;
        # if there is none, nothing turns the part, which rests on its support (the grasp model's premise), so it
        # stays (no fourth contact). The reference decided this by rounding noise (§10.3).
        found_pos, flat_pos, best_pos = _first_reached(x, y, pos, min_pos, 1.0, angle_tol, flat, cand_index, cand_angle)
        found_neg, flat_neg, best_neg = _first_reached(x, y, neg, min_neg, -1.0, angle_tol, flat, cand_index,
                                                       cand_angle)
        sigma2 = 1.0 if flat_pos or not flat_neg else -1.0
        found, best = (found_pos, best_pos) if sigma2 > 0.0 else (found_neg, best_neg)
        none = not found or not (flat_pos or flat_neg)
    else:
        pseudo, pmin = (pos, min_pos) if sigma2 > 0.0 else (neg, min_neg)
        found, _, best = _first_reached(x, y, pseudo, pmin, sigma2, angle_tol, -np.inf, cand_index, cand_angle)
        none = not found
    return sigma2, -1 if none else best // 2, best % 2 == 0


@numba.njit(**_JIT)
def _pads_intersect(fx, u, out, mask, on_t1_left, x1, x3, accept, angle_tol, tie, pad) -> bool:
    """Phase 5 of one row (points ``u (3, M)``, coordinate rows, moved by ``out (4, 4)``; their final x ``fx
    (M,)``): whether
    the convex hulls of the points on the two pads (within ``accept`` of the pad planes through the contacts,
    x = ``x1`` on the t1 pad and ``x3`` opposite) intersect in the pad plane (final y, z), by
    :func:`._geometry.hulls_intersect` (``pad (2, M, 2)`` is scratch). When
    the pairs of contacts exceed ``_PAIRS_MAX``, the larger contact set (then the other) is reduced to the extreme
    points of its projection first (the test only depends on those)."""
    xl, xr = (x1, x3) if on_t1_left else (x3, x1)
    n_l, n_r = 0, 0
    for j in range(fx.shape[0]):
        if mask[j]:
            on_l, on_r = fx[j] <= xl + accept, fx[j] >= xr - accept
            if on_l or on_r:
                y = out[1, 0] * u[0, j] + out[1, 1] * u[1, j] + out[1, 2] * u[2, j] + out[1, 3]
                z = out[2, 0] * u[0, j] + out[2, 1] * u[1, j] + out[2, 2] * u[2, j] + out[2, 3]
                if on_l:
                    pad[0, n_l, 0], pad[0, n_l, 1] = y, z
                    n_l += 1
                if on_r:
                    pad[1, n_r, 0], pad[1, n_r, 1] = y, z
                    n_r += 1
    first = 0 if n_l >= n_r else 1
    for s in (first, 1 - first):
        cnt = n_l if s == 0 else n_r
        if n_l * n_r > _PAIRS_MAX and cnt > 3:
            cnt = _extreme_points(pad[s], cnt, tie)
            if s == 0:
                n_l = cnt
            else:
                n_r = cnt
    return geo.hulls_intersect(pad[0], n_l, pad[1], n_r, angle_tol, tie)


@numba.njit(**_JIT)
def _extreme_points(points, cnt, tie) -> int:
    """Reduce ``points[:cnt]`` (2-D, in place) to the vertices of their convex hull (:func:`._hull._hull_rows`);
    returns their number."""
    xy = np.empty((1, cnt, 2))
    for i in range(cnt):
        xy[0, i, 0], xy[0, i, 1] = points[i, 0], points[i, 1]
    index = np.zeros((1, cnt), dtype=np.int64)
    count = np.zeros(1, dtype=np.int64)
    _hull_rows(xy, np.ones((1, cnt), dtype=np.bool_), tie, index, count)
    for i in range(count[0]):
        points[i, 0], points[i, 1] = xy[0, index[0, i], 0], xy[0, index[0, i], 1]
    return count[0]


@numba.njit(**_JIT)
def _grasp_rows(u, mask, hidx, hn, C, hull_O, cog_O, pts_O, planes, vertical, x_center, max_opening, tie, angle_tol,
                flat, accept, balance, code, need_alt, idx, val, motion, low1):
    """Phases 2–5 and the motion of every particle (compiled loop over the rows).

    ``u (N, M, 3)`` are the cut points in W' (pads closing along x, z up), ``mask (N, M)`` which exist, ``hidx,
    hn`` their projected CCW hulls, ``C (N, 4, 4)`` the object poses in W', ``hull_O (K, 3)`` and ``cog_O (3,)``
    the part's hull vertices and CoG, ``pts_O (N, M, 3)`` the cut points in the object frame, ``planes (N, P, 4)``
    the region's planes there and ``vertical (P,)`` which are vertical (:func:`._geometry.cut_sides`). Per row:
    ``code (N, 2)`` (``_OK``, ``_UNSTABLE``, ``_CANNOT``, ``_STEP``), ``idx (N, 2, 7)`` and ``val (N, 2, 4)`` the
    branch fields, ``motion (N, 2, 4, 4)``, ``low1 (N,)`` the lowest hull vertex before. Slot 0 is the outcome for
    the sense of the pads' lever arm, slot 1 (rows ``need_alt``: a balanced start that does not end flat at once)
    the opposite sense. Where no edge of the cut is accepted and the cut changes as the part turns (a vertical
    plane), the part turns to the cut's first flat edge of the part (phase 2 only) and the row is ``_STEP``:
    re-cut and continued (:func:`._settle.settle`).
    """
    n_rows, m = mask.shape
    k_hull = hull_O.shape[0]
    P = np.empty((m, 2))
    posL, nxtL = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64)
    posR, nxtR = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64)
    aL, aR = np.empty(m), np.empty(m)
    # Coordinate rows (so that the per-point loops vectorise): the row's points, turned, finally moved x; the
    # part's hull vertices (object frame, then W').
    ut, ur, fx = np.empty((3, m)), np.empty((3, m)), np.empty(m)
    hull_t, sup = np.ascontiguousarray(hull_O.T), np.empty((3, k_hull))
    cand = (np.empty(2 * m), np.empty(2 * m), np.empty(2 * m), np.empty(2 * m), np.empty(2 * m, dtype=np.int64),
            np.empty(2 * m))  # phase 4's candidates (_phase4)
    pad = np.empty((2, m, 2))
    a2 = np.empty(3)
    c_w = np.empty(3)
    side_bits = np.empty(m, dtype=np.int64)
    turns_cut = False  # the cut changes as the part turns about the vertical (a vertical region plane)
    for k in range(vertical.shape[0]):
        turns_cut = turns_cut or vertical[k]
    for r in range(n_rows):
        need_alt[r] = False
        code[r, :] = _OK
        xmin, xmax = np.inf, -np.inf
        for j in range(m):
            if mask[r, j]:
                xmin, xmax = min(xmin, u[r, j, 0]), max(xmax, u[r, j, 0])
        if not xmin <= xmax or xmax - xmin > max_opening:  # nothing between the pads, or wider than the opening
            code[r, :] = _CANNOT
            continue
        for j in range(m):
            ut[0, j], ut[1, j], ut[2, j] = u[r, j, 0], u[r, j, 1], u[r, j, 2]
        geo.transform_coordinate_rows(C[r], hull_t, sup)
        low1[r] = 0
        for k in range(k_hull):
            if sup[2, k] < sup[2, low1[r]]:
                low1[r] = k
        geo.transform_point_into(C[r], cog_O, c_w)
        # The pads start at the hull's extreme points (ties: lowest y, as the reference's CGAL order).
        n = hn[r]
        hx_min, hx_max = np.inf, -np.inf
        for i in range(n):
            P[i, 0], P[i, 1] = u[r, hidx[r, i], 0], u[r, hidx[r, i], 1]
            hx_min, hx_max = min(hx_min, P[i, 0]), max(hx_max, P[i, 0])
            side_bits[i] = geo.cut_sides(planes[r], vertical, pts_O[r, hidx[r, i]], tie)
        L0, R0 = -1, -1
        for i in range(n):
            if P[i, 0] <= hx_min + tie and (L0 < 0 or P[i, 1] < P[L0, 1]):
                L0 = i
            if -P[i, 0] <= -hx_max + tie and (R0 < 0 or P[i, 1] < P[R0, 1]):
                R0 = i
        delta = P[R0, 1] - P[L0, 1]
        fd = 1.0 if delta > 0.0 else -1.0
        balanced = abs(delta) < balance
        if balanced:  # no torque: a sense in which nothing needs to turn is not a bifurcation, take it
            a_cur, _, _, _, _, ok_cur = _grasp_walk(P, n, L0, R0, fd, accept, tie, side_bits, posL, nxtL, aL, posR,
                                                    nxtR, aR)
            a_alt, _, _, _, _, ok_alt = _grasp_walk(P, n, L0, R0, -fd, accept, tie, side_bits, posL, nxtL, aL, posR,
                                                    nxtR, aR)
            if not (ok_cur and a_cur < flat) and ok_alt and a_alt < flat:
                fd = -fd
        for slot in range(2):
            angle, side, h1, h2, h3, ok = _grasp_walk(P, n, L0, R0, fd, accept, tie, side_bits, posL, nxtL, aL, posR,
                                                      nxtR, aR)
            step = False
            if not ok and turns_cut:  # no edge of this cut holds: turn to its first flat edge, re-cut there
                angle, side, h1, h2, h3, ok = _grasp_walk(P, n, L0, R0, fd, np.inf, tie, side_bits, posL, nxtL, aL,
                                                          posR, nxtR, aR)
                ok = step = ok and angle >= flat
            out, ix, vl = motion[r, slot], idx[r, slot], val[r, slot]
            vl[_SIDE], vl[_FD], vl[_SIGMA2], vl[_ANGLE] = side, fd, 1.0, angle
            ix[:] = 0
            ix[_WALK_OK] = ok
            out[:] = 0.0
            for i in range(4):
                out[i, i] = 1.0
            code[r, slot] = _UNSTABLE
            if ok:
                t1, t2, t3 = hidx[r, h1], hidx[r, h2], hidx[r, h3]
                c, s = np.cos(fd * angle), np.sin(fd * angle)
                u0, u1, u2 = ut[0], ut[1], ut[2]
                r0, r1, r2 = ur[0], ur[1], ur[2]
                for j in range(m):
                    r0[j] = c * u0[j] - s * u1[j]
                    r1[j] = s * u0[j] + c * u1[j]
                    r2[j] = u2[j]
                e0, e1, e2 = r0[t2] - r0[t1], r1[t2] - r1[t1], r2[t2] - r2[t1]
                norm = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                norm = norm if norm > 0.0 else 1.0
                a2[0], a2[1], a2[2] = e0 / norm, e1 / norm, e2 / norm
                sigma2, t4, same = 1.0, -1, True  # a step: no second turn
                if not step:
                    sigma2, t4, same = _phase4(ur, mask[r], (r0[t1], r1[t1], r2[t1]), (r0[t3], r1[t3], r2[t3]), a2,
                                               side, tie, angle_tol, flat, balance, cand)
                _grasp_rotation(u[r, t1], u[r, t2], u[r, t3], u[r, max(t4, 0)], side, fd, sigma2, same, t4 >= 0,
                                out[:3, :3])
                low = 0  # the rotation does not depend on the height term: the lowest hull point after it
                z_low = np.inf
                o0, o1, o2 = out[2, 0], out[2, 1], out[2, 2]
                for k in range(k_hull):
                    z = o0 * sup[0, k] + o1 * sup[1, k] + o2 * sup[2, k]
                    if z < z_low:
                        low, z_low = k, z
                _grasp_translation(u[r, t1], u[r, t3], c_w, sup[2, low1[r]], (sup[0, low], sup[1, low], sup[2, low]),
                                   x_center, out)
                ix[_T1], ix[_T2], ix[_T3], ix[_T4], ix[_SAME], ix[_LOW] = t1, t2, t3, t4, same, low
                vl[_SIGMA2] = sigma2
                # Phase 5: the hulls of the points on the two pads must intersect (final x of every point; y, z
                # only of those on a pad).
                o0, o1, o2, o3 = out[0, 0], out[0, 1], out[0, 2], out[0, 3]
                for j in range(m):
                    fx[j] = o0 * u0[j] + o1 * u1[j] + o2 * u2[j] + o3
                if step:
                    code[r, slot] = _STEP
                elif _pads_intersect(fx, ut, out, mask[r], side < 0.0, fx[t1], fx[t3], accept, angle_tol, tie, pad):
                    code[r, slot] = _OK
            if slot == 1 or not balanced or (ok and angle < flat):
                break
            need_alt[r] = True
            fd = -fd


@numba.njit(parallel=True, cache=True)
def _grasp_chunks(u, mask, hidx, hn, C, hull_O, cog_O, pts_O, planes, vertical, x_center, max_opening, tie, angle_tol,
                  flat, accept, balance, code, need_alt, idx, val, motion, low1, chunks):
    """:func:`_grasp_rows` over ``chunks`` blocks of rows in parallel threads (:mod:`._parallel`)."""
    if chunks == 1:
        _grasp_rows(u, mask, hidx, hn, C, hull_O, cog_O, pts_O, planes, vertical, x_center, max_opening, tie,
                    angle_tol, flat, accept, balance, code, need_alt, idx, val, motion, low1)
        return
    for c in numba.prange(chunks):
        lo, hi = block(mask.shape[0], chunks, c)
        _grasp_rows(u[lo:hi], mask[lo:hi], hidx[lo:hi], hn[lo:hi], C[lo:hi], hull_O, cog_O, pts_O[lo:hi],
                    planes[lo:hi], vertical, x_center, max_opening, tie, angle_tol, flat, accept, balance,
                    code[lo:hi], need_alt[lo:hi], idx[lo:hi], val[lo:hi], motion[lo:hi], low1[lo:hi])


def grasp_poses(
    geom: geo.PartGeometry,
    X_WG: np.ndarray,
    X_GO: np.ndarray,
    gripper: GripperModel,
    tol: geo.Tolerances,
    *,
    legacy_x_closing: bool = False,
    on_balance: str = "split",
    split_coins: np.ndarray | None = None,
):
    """Grasp a batch of object poses ``X_GO (N, 4, 4)``.

    Each particle is evaluated with the cut at its start pose, then again from its predicted pose until that pose
    is consistent (:func:`._settle.settle`: no material of the region at the predicted pose beyond the pads, and
    the pads still hold it); a particle that reaches no consistent pose fails with :data:`NO_CONSISTENT_CONTACT`.
    A balanced particle whose two ways out differ goes one way or the other (``on_balance="split"``: by its coin
    in ``split_coins (N,)``, :func:`~uamp_drake.actions._geometry.balance_coins`, else by particle parity) or
    fails with "Balanced at the first rotation" (``"fail"``, the linearised mode's single pose).

    Returns
    -------
    X_GO_new : (N, 4, 4), reasons : (N,) object ("" = ok), and the rounds (:class:`._settle.Round`, contacts
    :class:`FixedContacts`) used by the linear mode (None for an invalid gripper transform).
    """
    if on_balance not in ("split", "fail"):
        raise ValueError(f"on_balance must be 'split' or 'fail', got {on_balance!r}")
    n = len(X_GO)
    G_W = horizontal_frame(X_WG, 0 if legacy_x_closing else 1)
    if G_W is None:
        return X_GO.copy(), np.full(n, INVALID_TRANSFORM, dtype=object), None

    def step(X: np.ndarray, coins: np.ndarray | None, again: bool = False):
        return _grasp_round(geom, G_W, X, gripper, tol, legacy_x_closing, on_balance, coins)

    if legacy_x_closing:  # no cut: the hull turns as a whole, nothing enters or leaves the pads
        out, reasons, fixed = step(X_GO, split_coins)
        return out, reasons, (Round(np.arange(n), X_GO, fixed),)

    def consistent(X: np.ndarray, fixed: FixedContacts, local: np.ndarray) -> np.ndarray:
        return pads_clear(geom, G_W, X, fixed.points[local][:, [0, 2]], gripper, tol)

    return settle(step, consistent, X_GO, split_coins, NO_CONSISTENT_CONTACT)


def _pad_region(gripper: GripperModel) -> list[tuple[int, float, float]]:
    """The gripper-frame bounds of the pad region (:func:`.push.region_planes`): ``x_min <= x_G <= reach``,
    ``|z_G| <= pad_width / 2``."""
    return [(0, gripper.x_min, gripper.reach), (2, -gripper.half_width, gripper.half_width)]


def _grasp_cut(geom: geo.PartGeometry, X_GO: np.ndarray, C: np.ndarray, gripper: GripperModel, tol: geo.Tolerances,
               chunks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cut of the mesh by the pad region at the poses ``X_GO`` (object frame; ``C`` the same poses in W'):
    points, mask, the points redundant for the hull of the vertical projection (:func:`._cut.cut`) and the
    region's planes ``(N, P, 4)`` (object frame)."""
    vertices, edges, faces = geom.cut_mesh
    planes = region_planes(X_GO, _pad_region(gripper))
    pts, mask, redundant = cut_checked(vertices, edges, faces, planes, None, geo.common_row(C, 2), tol.tie, False,
                                       chunks, geom.flat_edges)
    return pts, mask, redundant, planes


def pads_clear(geom: geo.PartGeometry, G_W: np.ndarray, X_GO: np.ndarray, contacts_O: np.ndarray,
               gripper: GripperModel, tol: geo.Tolerances) -> np.ndarray:
    """Whether the grasped poses ``X_GO (N, 4, 4)`` are consistent: the cut at those poses lies between the pads
    (the planes through the contacts ``contacts_O (N, 2, 3)``, object frame) to ``Tolerances.penetration``, and the
    hulls of its points on the two pads intersect (phase 5). ``(N,)`` bool."""
    n = len(X_GO)
    if n == 0:
        return np.zeros(0, dtype=bool)
    chunks = row_chunks(n)
    C = geo.in_frame(G_W, X_GO)
    pts, mask, _, _ = _grasp_cut(geom, X_GO, C, gripper, tol, chunks)
    u = geo.transform_batch(C, pts, chunks)
    x = geo.transform_batch(C, np.ascontiguousarray(contacts_O, dtype=np.float64), chunks)[:, :, 0]
    ok = np.empty(n, dtype=np.bool_)
    _clear_rows(u, np.ascontiguousarray(mask), x.min(axis=1), x.max(axis=1), tol.penetration, tol.accept, tol.angle,
                tol.tie, ok)
    return ok


@numba.njit(**_JIT)
def _clear_rows(u, mask, xl, xr, depth, accept, angle_tol, tie, ok) -> None:
    """:func:`pads_clear` on the cut points ``u (N, M, 3)`` in W' (``mask (N, M)``) and the pad planes x = ``xl``,
    ``xr`` ``(N,)``: no point beyond a pad by more than ``depth``, and :func:`_pads_intersect` -> ``ok (N,)``."""
    m = u.shape[1]
    ut, fx, pad = np.empty((3, m)), np.empty(m), np.empty((2, m, 2))
    eye = np.eye(4)
    for r in range(u.shape[0]):
        clear = True
        for j in range(m):
            ut[0, j], ut[1, j], ut[2, j] = u[r, j, 0], u[r, j, 1], u[r, j, 2]
            fx[j] = u[r, j, 0]
            if mask[r, j] and (fx[j] < xl[r] - depth or fx[j] > xr[r] + depth):
                clear = False
        ok[r] = clear and _pads_intersect(fx, ut, eye, mask[r], True, xl[r], xr[r], accept, angle_tol, tie, pad)


def _grasp_round(geom: geo.PartGeometry, G_W: np.ndarray, X_GO: np.ndarray, gripper: GripperModel,
                 tol: geo.Tolerances, legacy_x_closing: bool, on_balance: str, split_coins: np.ndarray | None):
    """One evaluation of the grasp model on ``X_GO (N, 4, 4)`` with the cut at those poses (phases 1–5 and the
    balanced starts); the pads' rotated world frame ``G_W``. Returns poses, reasons and :class:`FixedContacts`."""
    n = len(X_GO)
    C = geo.in_frame(G_W, X_GO)
    chunks = row_chunks(n)
    if legacy_x_closing:
        pts = np.broadcast_to(geom.hull_vertices, (n,) + geom.hull_vertices.shape)
        mask = np.ones(pts.shape[:2], dtype=bool)
        u = geo.transform_batch(C, pts, chunks)
        hull_mask = mask
        planes, vertical = np.zeros((n, 0, 4)), np.zeros(0, dtype=np.bool_)
    else:
        pts, mask, redundant, planes = _grasp_cut(geom, X_GO, C, gripper, tol, chunks)
        vertical = region_vertical(G_W, _pad_region(gripper))
        u = geo.transform_batch(C, pts, chunks)
        hull_mask = mask & ~redundant  # points that change no vertex of the projected hull
    # Projected hull (CCW), for all particles at once.
    hidx, hn = hull_2d_checked(u, hull_mask, tol.tie, chunks)
    code = np.empty((n, 2), dtype=np.int64)
    need_alt = np.empty(n, dtype=np.bool_)
    idx = np.zeros((n, 2, 7), dtype=np.int64)
    val = np.zeros((n, 2, 4))
    motion = np.zeros((n, 2, 4, 4))
    low1 = np.zeros(n, dtype=np.int64)
    max_opening = np.inf if legacy_x_closing else gripper.max_opening
    _grasp_chunks(u, np.ascontiguousarray(mask), hidx, hn, C, geom.hull_vertices, geom.cog, pts, planes, vertical,
                  G_W[0, 3], max_opening, tol.tie, tol.angle, tol.flat_angle, tol.accept, tol.balance, code, need_alt,
                  idx, val, motion, low1, chunks)

    # A balanced start that does not end flat in either sense: if both senses lead to equivalent poses (a round
    # or symmetric part), the choice is immaterial: take the smaller turn. Otherwise the outcome is undetermined.
    slot = np.zeros(n, dtype=np.int64)
    if need_alt.any():
        bal = np.flatnonzero(need_alt)
        flat_alt = (idx[bal, 1, _WALK_OK] == 1) & (val[bal, 1, _ANGLE] < tol.flat_angle)
        use_alt = geo.resolve_balanced(geom, G_W, C, bal, code, motion, val[bal, :, _ANGLE], flat_alt, tol,
                                       on_balance, split_coins, ok=_OK, balanced=_BALANCED)
        slot[bal[use_alt]] = 1

    chosen = geo.chosen_codes(code, slot)
    out = geo.moved_rows(G_W, motion, slot, C, X_GO, (chosen != _OK) & (chosen != _STEP))
    return out, _REASONS[chosen], FixedContacts(pts, idx, val, slot, low1, geom.hull_vertices, G_W)


def grasp_update(
    part: object,
    belief_GO,
    X_WG: np.ndarray,
    *,
    gripper: GripperModel | None = None,
    mode: str = "particles",
    n_particles: int = 100,
    rng: np.random.Generator | None = None,
    tolerances: geo.Tolerances | None = None,
    legacy_x_closing: bool = False,
) -> ActionResult:
    """Belief of a part after closing the pads with the gripper at ``X_WG``.

    Parameters
    ----------
    part : Part or PartGeometry
    belief_GO : PoseBelief
        Object pose relative to the gripper frame G (``frame == "G"``), part resting on the support.
    X_WG : (4, 4) array
        Gripper pose (world) when the fingers close; y_G must be horizontal.
    gripper : GripperModel, optional
    mode : {"particles", "linear"}
    n_particles : int
    rng : numpy.random.Generator
        Required in particle mode.
    tolerances : Tolerances, optional
        Defaults to :meth:`Tolerances.for_size` of the part.
    legacy_x_closing : bool
        Pads normal to gripper x and no cut (the convention of the reference's grasp test vectors, §8.3).

    Returns
    -------
    ActionResult
        Belief relative to G (part held), failure mask and reasons.
    """
    geom = geo.part_geometry(part)
    gripper = DEFAULT_GRIPPER if gripper is None else gripper
    tol = geo.Tolerances.for_size(geom.size) if tolerances is None else tolerances
    X_WG = validate_inputs(belief_GO, X_WG, mode, n_particles, rng)
    if mode == "linear":
        mean = belief_GO.mean
        out, reasons, rounds = grasp_poses(
            geom, X_WG, mean[None], gripper, tol, legacy_x_closing=legacy_x_closing, on_balance="fail"
        )
        if reasons[0]:
            return linear_result(None, None, str(reasons[0]))
        jac = linear_chain(rounds, lambda rnd, X_out: _round_jacobian(geom, rnd, X_out), out[0])
        return linear_result(out[0], jac @ belief_GO.cov @ jac.T, "")
    particles, coins = sample_particles(belief_GO, n_particles, rng)
    out, reasons, _ = grasp_poses(geom, X_WG, particles, gripper, tol, legacy_x_closing=legacy_x_closing,
                                  split_coins=coins)
    return fit_result(out, reasons, belief_GO.mean)


def _round_jacobian(geom: geo.PartGeometry, rnd: Round, X_out: np.ndarray) -> np.ndarray:
    """``(6, 6)`` Jacobian of one round of a single pose (start ``rnd.X_GO[0]``, outcome ``X_out``) with its contacts
    and discrete choices fixed: the motion formula on complex-step perturbations of the start."""
    fixed, mean = rnd.contacts, rnd.X_GO[0]
    G_W = fixed.G_W
    C_b = G_W @ geo.lie_perturbations(mean)
    p = geo.transform_points(C_b, np.repeat(fixed.points, 6, axis=0))
    c = geo.transform_points(C_b, geom.cog[None, None])[:, 0]
    low1 = geo.transform_points(C_b, fixed.low1[:, None].repeat(6, axis=0))[:, 0, 2]
    low2 = geo.transform_points(C_b, fixed.low2[:, None].repeat(6, axis=0))[:, 0]
    side, fd, sigma2, same_pad, has_t4 = (v[0] for v in fixed.choices)
    motion = np.empty((6, 4, 4), dtype=complex)
    _grasp_motions(p, c, low1, low2, float(side), float(fd), float(sigma2), bool(same_pad), bool(has_t4),
                   float(G_W[0, 3]), motion)
    return geo.lie_jacobian(geo.inverse(G_W) @ motion @ C_b, X_out)
