"""Push: the closed fingers slide a part lying on the support (paper §III-C-3; ALGORITHMS.md §5).

Model (frictionless, quasi-static): the closed gripper moves along **+z_G** (horizontal); its pushing face is the
side of the closed fingers at z_G = +pad_width/2, spanning |y_G| ≤ pad_thickness and x_G ≤ reach. The part
material inside that region (the per-particle cut, :mod:`._cut`) meets the face at its first point (phase 1–2:
one contact, the part turns about the vertical), until an edge of the cut's projected hull lies on the face with
the CoG's projection between its ends (phase 3: pure translation). The CoG keeps its coordinate along the face;
height, roll and pitch are unchanged.

As for the grasp (:mod:`.grasp`, issue 20, :mod:`._settle`), the cut is taken at the particle's pose while the
pushed region is fixed to the gripper: an edge of the projected cut whose ends lie on a common vertical plane of
the region (the sides of the closed fingers' strip) is never accepted as the contact edge; where the cut offers no
accepted edge, the part turns to its first edge flat on the face and the walk continues from there with a new cut;
and a predicted pose is accepted only where the cut at that pose lies ahead of the face (to
``Tolerances.penetration``) with the CoG's projection between the ends of the contact on it; otherwise the push
is evaluated again from that pose (the face at its final position, so "gripper does not reach the object" does
not apply), at most :data:`._settle.MAX_ROUNDS` times, else "No consistent contact with the pushing face". The
linearised mode chains the Jacobians of its rounds.

Frames: ``X_WG`` is the gripper pose at the **end** of the push; the belief is ``X_GO`` relative to that G, and so
is the result (the part is left on the table; convert with ``belief.transformed(X_WG, "W")``).

Failures per particle (ALGORITHMS.md §2.6): "The object cannot be pushed, center_y: …" (CoG outside the face's
width or nothing in the region), "center of gravity is out of the convex hull" (no edge of the cut hull has the
CoG between its ends), "gripper does not reach the object" (the contact edge lies beyond the face's final
position), "Invalid gripper transform" (z_G not horizontal, all particles), "Balanced at the first rotation"; and
ours, "No consistent contact with the pushing face" (above).

Fixes of the reference (ALGORITHMS.md §10.3–10.4): the projected hull of the cut is built for all particles at
once (:func:`._hull.hull_2d`) and the walk is evaluated over its edges as rotating calipers (:func:`_push_walk`,
compiled with the motion in one kernel over the particles, :func:`_push_rows`), bounded by one turn; tolerances
scale with the part. The motion formula (:func:`_push_motion`) is written once for real and complex arguments (the
linearised mode runs it on complex-step perturbations). A CoG exactly in front of the first contact (lever arm below
``Tolerances.balance`` = 1e-6·size; the reference decides it by rounding noise) has no torque, so the sense of the
turn is undetermined: a sense in which an edge already lies flat on the face is taken; else, if both senses end
in equivalent poses (:meth:`._geometry.PartGeometry.equivalent`: a round part pushed at a vertex of its
tessellated outline turns by half a facet either way, into the same state), the smaller turn is taken. Genuinely
different outcomes make it an unstable equilibrium: in particle mode the particle goes one way or the other at
random (spread in the belief, not a failure); a single pose (linearised mode) fails ("Balanced at the first
rotation").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np

from uamp_drake.actions import _geometry as geo
from uamp_drake.actions._cut import cut_checked, silhouette_candidates
from uamp_drake.actions._fit import fit_result, linear_result, sample_particles, validate_inputs
from uamp_drake.actions._hull import hull_2d_checked
from uamp_drake.actions._parallel import block, row_chunks
from uamp_drake.actions._settle import Round, linear_chain, settle
from uamp_drake.actions.result import ActionResult
from uamp_drake.gripper import DEFAULT_GRIPPER, GripperModel
from uamp_drake.se3 import _JIT

INVALID_TRANSFORM = "Invalid gripper transform"
COG_OUTSIDE = "center of gravity is out of the convex hull"
NOT_REACHED = "gripper does not reach the object"
BALANCED = "Balanced at the first rotation"
#: No pose within :data:`._settle.MAX_ROUNDS` re-cuts at which the face pushes the part without entering it.
NO_CONSISTENT_CONTACT = "No consistent contact with the pushing face"


def cannot_push(center_y: float) -> str:
    """The reference's message for a part outside the pushing face (ALGORITHMS.md §2.6)."""
    return f"The object cannot be pushed, center_y: {center_y:.6f}"


def horizontal_frame(X_WG: np.ndarray, axis: int) -> np.ndarray | None:
    """``Q X_WG`` with Q = Rz(−heading) so that gripper axis ``axis`` points along +x; None if not horizontal."""
    out = np.empty((4, 4))
    return out if _heading_frame(np.ascontiguousarray(X_WG, dtype=np.float64), int(axis), out) else None


@numba.njit(**_JIT)
def _heading_frame(X_WG, axis, out) -> bool:
    """:func:`horizontal_frame` into ``out``; False (``out`` unset) if gripper axis ``axis`` is not horizontal
    (|z| > 1e-3)."""
    dx, dy, dz = X_WG[0, axis], X_WG[1, axis], X_WG[2, axis]
    if abs(dz) > 1e-3:
        return False
    heading = math.atan2(dy, dx)
    c, s = math.cos(heading), math.sin(heading)
    for j in range(4):  # the z and homogeneous rows are unchanged
        out[0, j] = c * X_WG[0, j] + s * X_WG[1, j]
        out[1, j] = c * X_WG[1, j] - s * X_WG[0, j]
        out[2, j] = X_WG[2, j]
        out[3, j] = X_WG[3, j]
    return True


def region_planes(X_GO: np.ndarray, bounds: list[tuple[int, float, float]]) -> np.ndarray:
    """Object-frame half-spaces ``(N, P, 4)`` for gripper-frame bounds ``lo <= p_G[axis] <= hi`` (per bound, the
    upper plane first; infinite bounds give none)."""
    sides = _sides(tuple(bounds))
    planes = np.empty((len(X_GO), len(sides), 4))
    _region_planes(np.ascontiguousarray(X_GO, dtype=np.float64), sides, planes)
    return planes


def region_vertical(G_W: np.ndarray, bounds: list[tuple[int, float, float]]) -> np.ndarray:
    """``(P,)`` whether each plane of :func:`region_planes` for ``bounds`` is vertical: its gripper axis is
    horizontal in the world (``G_W``: the gripper pose or its rotated world frame W', to 1e-9)."""
    sides = _sides(tuple(bounds))
    return np.abs(G_W[2, sides[:, 0].astype(np.int64)]) < 1e-9


@lru_cache(maxsize=64)
def _sides(bounds: tuple[tuple[int, float, float], ...]) -> np.ndarray:
    """The (axis, sign, limit) rows ``(S, 3)`` of :func:`region_planes` for ``bounds`` (read-only, one per gripper
    region)."""
    sides = np.array([(axis, sign, limit) for axis, lo, hi in bounds for sign, limit in ((-1.0, hi), (1.0, lo))
                      if math.isfinite(limit)], dtype=np.float64).reshape(-1, 3)
    sides.setflags(write=False)
    return sides


@numba.njit(**_JIT)
def _region_planes(X_GO, sides, out) -> None:
    """:func:`region_planes` into ``out``: per side (axis, sign, limit), ``sign · (row axis of X_GO) − sign ·
    limit`` in the last column (the object frame's view of the gripper axis; upper bounds negated)."""
    for n in range(X_GO.shape[0]):
        for k in range(sides.shape[0]):
            axis, sign, limit = int(sides[k, 0]), sides[k, 1], sides[k, 2]
            for j in range(3):
                out[n, k, j] = X_GO[n, axis, j] * sign
            out[n, k, 3] = X_GO[n, axis, 3] * sign - sign * limit


_OK, _COG_OUTSIDE, _NOT_REACHED, _BALANCED, _STEP = 0, 1, 2, 3, 4
#: ``_STEP``: turned to the cut's first flat edge of the part, to be re-cut and continued (:func:`._settle.settle`).
_REASONS = np.array(["", COG_OUTSIDE, NOT_REACHED, BALANCED, NO_CONSISTENT_CONTACT], dtype=object)


@dataclass(frozen=True)
class _PushContacts:
    """The chosen contacts of a batch, which the linearised mode keeps fixed (gathered only when asked for: the
    particle mode never does)."""

    cut: np.ndarray  #: (N, K, 3) the cut points (object frame)
    t: np.ndarray  #: (N, 2, 2) per sense slot, the contact points (indices into K)
    val: np.ndarray  #: (N, 2, 2) per sense slot, (rotation sense, turn)
    slot: np.ndarray  #: (N,) the chosen slot

    @property
    def t1(self) -> np.ndarray:
        """(N, 3) object-frame contact point at the start of the final edge."""
        rows = np.arange(len(self.slot))
        return self.cut[rows, self.t[rows, self.slot, 0]]

    @property
    def t2(self) -> np.ndarray:
        """(N, 3) object-frame point at its end."""
        rows = np.arange(len(self.slot))
        return self.cut[rows, self.t[rows, self.slot, 1]]

    @property
    def fd(self) -> np.ndarray:
        """(N,) rotation sense."""
        return self.val[np.arange(len(self.slot)), self.slot, 0]


@numba.njit(**_JIT)
def _cog_rows(X_GO, C, cog, mask, half_thickness, center_y, c2, bad) -> None:
    """Per particle: the CoG's coordinate across the pushing face ``center_y (N,)`` (gripper frame), the CoG in
    the rotated world frame ``c2 (N, 3)`` (poses ``C``), and ``bad (N,)``: the CoG is outside the face
    (|center_y| > ``half_thickness``) or nothing of the part is in the pushed region (no ``mask (N, M)`` point).
    (:func:`._geometry.transform_point_into`)."""
    g = np.empty(3)
    for n in range(X_GO.shape[0]):
        geo.transform_point_into(X_GO[n], cog, g)
        center_y[n] = g[1]
        geo.transform_point_into(C[n], cog, c2[n])
        found = False
        for j in range(mask.shape[1]):
            if mask[n, j]:
                found = True
                break
        bad[n] = abs(center_y[n]) > half_thickness or not found


@numba.njit(**_JIT)
def _vertical_planes(planes: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``(P,)`` whether each plane of ``planes (N, P, 4)`` is vertical (normal ⟂ the world vertical, row 2 of the
    poses ``C (N, 4, 4)`` in the world frame W', to 1e-9) for every particle."""
    out = np.ones(planes.shape[1], dtype=np.bool_)
    for i in range(planes.shape[0]):
        for p in range(planes.shape[1]):
            dot = planes[i, p, 0] * C[i, 2, 0] + planes[i, p, 1] * C[i, 2, 1] + planes[i, p, 2] * C[i, 2, 2]
            out[p] = out[p] and abs(dot) < 1e-9
    return out


@numba.njit(**_JIT)
def _push_motion(u1, u2, c2, fd, x_face, out) -> None:
    """Motion ``out (4, 4)`` (rotated world frame W') of the pushed part for fixed contacts: the edge ``u1 → u2``
    turns flat on the face x = ``x_face``, the CoG ``c2`` keeps its coordinate along the face (one row;
    complex-safe: the linearised mode runs it on complex-step perturbations)."""
    alpha = geo.atan2_cs(u2[0] - u1[0], fd * (u2[1] - u1[1]))
    c, s = np.cos(fd * alpha), np.sin(fd * alpha)
    out[:] = 0.0
    out[0, 0], out[0, 1], out[1, 0], out[1, 1], out[2, 2], out[3, 3] = c, -s, s, c, 1.0, 1.0
    out[0, 3] = x_face - (c * u1[0] - s * u1[1])
    out[1, 3] = c2[1] - (s * c2[0] + c * c2[1])


@numba.njit(**_JIT)
def _push_motions(u1, u2, c2, fd, x_face, out) -> None:
    """:func:`_push_motion` for the rows of ``u1, u2, c2 (K, 3)`` with one sense ``fd`` -> ``out (K, 4, 4)``."""
    for i in range(u1.shape[0]):
        _push_motion(u1[i], u2[i], c2[i], fd, x_face, out[i])


@numba.njit(**_JIT)
def _push_walk(P, n, L0, cx, cy, fd, accept, tie, cut_side, pos, nxt, alpha):
    """Phases 2–3 on one CCW hull ``P[:n]``: the first edge from the first contact ``L0`` (in the sense ``fd``)
    that lies on the face with the CoG's projection ``(cx, cy)`` between its ends (ALGORITHMS.md §5.3 step 4),
    over the rotating-calipers events (one turn at most; the first ``geo.WALK_FIRST`` events, then the others if
    none of those is accepted). An edge whose ends share a bit of ``cut_side`` (a vertical region plane,
    :func:`._geometry.cut_sides`) is made by the cut and never accepted. Returns (alpha, L, nl, ok) with hull
    positions."""
    done, limit = 0, geo.WALK_FIRST
    while True:
        count = geo.caliper_row(P, n, L0, fd, 1.0, pos, nxt, alpha, limit)
        for k in range(done, count):
            a = fd * alpha[k]
            sn, cs = np.sin(a), np.cos(a)
            yl = fd * (sn * P[pos[k], 0] + cs * P[pos[k], 1])
            yn = fd * (sn * P[nxt[k], 0] + cs * P[nxt[k], 1])
            yc = fd * (sn * cx + cs * cy)
            if yl - accept <= yc and yc <= yn + accept and yl + tie < yn and not cut_side[pos[k]] & cut_side[nxt[k]]:
                return alpha[k], pos[k], nxt[k], True
        if count < limit or limit >= n:  # the whole chain
            return 0.0, L0, L0, False
        done, limit = count, n


@numba.njit(**_JIT)
def _push_rows(u, hidx, hn, c2, skip, pts_O, planes, vertical, x_face, x_reach, tie, angle_flat, accept, balance, code,
               need_alt, t, val, motion):
    """Phases 2–3 and the motion of every row not ``skip`` ped (compiled loop over the particles).

    ``u (N, M, 3)`` are the cut points in W', ``hidx, hn`` their projected CCW hulls, ``c2 (N, 3)`` the CoG,
    ``pts_O (N, M, 3)`` the cut points in the object frame, ``planes (N, P, 4)`` the region's planes there and
    ``vertical (P,)`` which are vertical; a contact edge ending beyond ``x_reach`` is ``_NOT_REACHED`` (the face's
    final position ``x_face`` in the first round, none when continuing). Where no edge of the cut is accepted and
    the cut changes as the part turns (a vertical plane), the part turns to the cut's first flat edge of the part
    and the row is ``_STEP``: re-cut and continued (:func:`._settle.settle`).
    Slot 0 of the outputs is the outcome for the sense of the CoG's lever arm, slot 1 (rows ``need_alt``: a
    balanced start that does not end flat at once) the opposite sense: ``code (N, 2)`` (``_OK``, ``_COG_OUTSIDE``,
    ``_NOT_REACHED``), ``t (N, 2, 2)`` the contact points (indices into M), ``val (N, 2, 2)`` (fd, alpha) and
    ``motion (N, 2, 4, 4)``.
    """
    m = u.shape[1]
    P = np.empty((m, 2))
    pos = np.empty(m, dtype=np.int64)
    nxt = np.empty(m, dtype=np.int64)
    alpha = np.empty(m)
    side_bits = np.empty(m, dtype=np.int64)
    turns_cut = False
    for k in range(vertical.shape[0]):
        turns_cut = turns_cut or vertical[k]
    for r in range(u.shape[0]):
        need_alt[r] = False
        code[r, :] = _OK
        if skip[r]:  # failed already; contacts of no consequence
            val[r, :, 0] = 1.0
            continue
        n = hn[r]
        xmin = np.inf
        for i in range(n):
            P[i, 0], P[i, 1] = u[r, hidx[r, i], 0], u[r, hidx[r, i], 1]
            xmin = min(xmin, P[i, 0])
            side_bits[i] = geo.cut_sides(planes[r], vertical, pts_O[r, hidx[r, i]], tie)
        L0 = 0
        while P[L0, 0] > xmin + tie:  # the first vertex within tie of the smallest x
            L0 += 1
        delta = c2[r, 1] - P[L0, 1]
        fd = 1.0 if delta > 0.0 else -1.0
        for slot in range(2):
            al, L, nl, ok = _push_walk(P, n, L0, c2[r, 0], c2[r, 1], fd, accept, tie, side_bits, pos, nxt, alpha)
            step = False
            if not ok and turns_cut:  # no edge of this cut holds: turn to its first flat edge, re-cut there
                al, L, nl, ok = _push_walk(P, n, L0, c2[r, 0], c2[r, 1], fd, np.inf, tie, side_bits, pos, nxt, alpha)
                ok = step = ok and al >= angle_flat
            t1, t2 = hidx[r, L], hidx[r, nl]
            code[r, slot] = (_NOT_REACHED if u[r, t2, 0] > x_reach else _STEP if step else _OK) if ok else _COG_OUTSIDE
            t[r, slot, 0], t[r, slot, 1] = t1, t2
            val[r, slot, 0], val[r, slot, 1] = fd, al
            _push_motion(u[r, t1], u[r, t2], c2[r], fd, x_face, motion[r, slot])
            # CoG exactly in front of the first contact: no torque, the sense of the turn is undetermined; unless
            # nothing turns (not a bifurcation), the other sense is evaluated too.
            if slot == 1 or not abs(delta) < balance or (code[r, 0] == _OK and al < angle_flat):
                break
            need_alt[r] = True
            fd = -fd


@numba.njit(parallel=True, **_JIT)
def _push_chunks(u, hidx, hn, c2, skip, pts_O, planes, vertical, x_face, x_reach, tie, angle_flat, accept, balance,
                 code, need_alt, t, val, motion, chunks):
    """:func:`_push_rows` over ``chunks`` blocks of rows in parallel threads (:mod:`._parallel`)."""
    if chunks == 1:
        _push_rows(u, hidx, hn, c2, skip, pts_O, planes, vertical, x_face, x_reach, tie, angle_flat, accept, balance,
                   code, need_alt, t, val, motion)
        return
    for c in numba.prange(chunks):
        lo, hi = block(u.shape[0], chunks, c)
        _push_rows(u[lo:hi], hidx[lo:hi], hn[lo:hi], c2[lo:hi], skip[lo:hi], pts_O[lo:hi], planes[lo:hi], vertical,
                   x_face, x_reach, tie, angle_flat, accept, balance, code[lo:hi], need_alt[lo:hi], t[lo:hi],
                   val[lo:hi], motion[lo:hi])


def push_poses(
    geom: geo.PartGeometry,
    X_WG: np.ndarray,
    X_GO: np.ndarray,
    gripper: GripperModel,
    tol: geo.Tolerances,
    on_balance: str = "split",
    split_coins: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, tuple[Round, ...]]:
    """Push a batch of object poses ``X_GO (N, 4, 4)``; returns new poses, reasons ("" = ok) and the rounds
    (:class:`._settle.Round`, contacts :class:`_PushContacts`) used by the linear mode.

    Each particle is evaluated with the cut at its start pose, then again from its predicted pose until that pose
    is consistent (:func:`face_clear`, :func:`._settle.settle`); a particle that reaches no consistent pose fails
    with :data:`NO_CONSISTENT_CONTACT`. A balanced particle whose two ways out differ goes one way or the other
    (``on_balance="split"``: by its coin in ``split_coins (N,)``, :func:`~uamp_drake.actions._geometry.balance_coins`,
    else by particle parity) or fails with "Balanced at the first rotation" (``"fail"``, the linearised mode's
    single pose).
    """
    if on_balance not in ("split", "fail"):
        raise ValueError(f"on_balance must be 'split' or 'fail', got {on_balance!r}")
    n = len(X_GO)
    G_W = horizontal_frame(X_WG, 2)
    if G_W is None:
        empty = _PushContacts(np.zeros((n, 1, 3)), np.zeros((n, 2, 2), dtype=np.int64), np.ones((n, 2, 2)),
                              np.zeros(n, dtype=np.int64))
        return X_GO.copy(), np.full(n, INVALID_TRANSFORM, dtype=object), (Round(np.arange(n), X_GO, empty),)

    def step(X: np.ndarray, coins: np.ndarray | None, again: bool):
        return _push_round(geom, G_W, X, gripper, tol, on_balance, coins, again)

    def consistent(X: np.ndarray, contacts: _PushContacts, local: np.ndarray) -> np.ndarray:
        return face_clear(geom, G_W, X, gripper, tol)

    return settle(step, consistent, np.ascontiguousarray(X_GO, dtype=np.float64), split_coins, NO_CONSISTENT_CONTACT)


def _push_region(gripper: GripperModel) -> list[tuple[int, float, float]]:
    """The gripper-frame bounds of the pushed region (:func:`region_planes`): ``x_min <= x_G <= reach``,
    ``|y_G| <= pad_thickness`` (the closed fingers)."""
    return [(0, gripper.x_min, gripper.reach), (1, -gripper.pad_thickness, gripper.pad_thickness)]


def _push_cut(geom: geo.PartGeometry, G_W: np.ndarray, X_GO: np.ndarray, C: np.ndarray, gripper: GripperModel,
              tol: geo.Tolerances, chunks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cut by the pushed region at the poses ``X_GO`` (``C`` the same in W'), without the points that change
    no vertex of its vertical projection's hull: points and mask (object frame), the region's planes ``(N, P,
    4)`` and which of them are vertical ``(P,)``."""
    vertices, edges, faces = geom.cut_mesh
    bounds = _push_region(gripper)
    planes = region_planes(X_GO, bounds)
    view_O = C[:, 2, :3]  # world vertical in the object frame
    outline = None
    if geom.edge_faces is not None:  # only the projection on the table matters: skip what projects inside
        keep_v, keep_e = silhouette_candidates(vertices, edges, faces, geom.edge_faces, view_O)
        outline = (keep_v, keep_e, _vertical_planes(planes, C))
    pts, mask, _ = cut_checked(vertices, edges, faces, planes, outline, geo.common_row(C, 2), tol.tie, True, chunks,
                               geom.flat_edges)
    return pts, mask, planes, region_vertical(G_W, bounds)


def face_clear(geom: geo.PartGeometry, G_W: np.ndarray, X_GO: np.ndarray, gripper: GripperModel,
               tol: geo.Tolerances) -> np.ndarray:
    """Whether the pushed poses ``X_GO (N, 4, 4)`` are consistent: no point of the cut at those poses behind the
    pushing face by more than ``Tolerances.penetration``, and the CoG's projection between the ends of the cut's
    points on the face (within that distance of it; slack ``accept``, as in the walk). ``(N,)`` bool."""
    n = len(X_GO)
    if n == 0:
        return np.zeros(0, dtype=bool)
    chunks = row_chunks(n)
    C = geo.in_frame(G_W, X_GO)
    pts, mask, _, _ = _push_cut(geom, G_W, X_GO, C, gripper, tol, chunks)
    u = geo.transform_batch(C, pts, chunks)
    c2 = geo.transform_batch(C, np.ascontiguousarray(np.broadcast_to(geom.cog, (n, 1, 3))), chunks)[:, 0]
    ok = np.empty(n, dtype=np.bool_)
    _face_rows(u, np.ascontiguousarray(mask), c2, G_W[0, 3] + gripper.half_width, tol.penetration, tol.accept,
               ok)
    return ok


@numba.njit(**_JIT)
def _face_rows(u, mask, c2, x_face, depth, accept, ok) -> None:
    """:func:`face_clear` on the cut points ``u (N, M, 3)`` in W' (``mask (N, M)``) and the CoGs ``c2 (N, 3)``
    -> ``ok (N,)``."""
    for r in range(u.shape[0]):
        clear, lo, hi = True, np.inf, -np.inf
        for j in range(u.shape[1]):
            if mask[r, j]:
                x = u[r, j, 0]
                clear = clear and x >= x_face - depth
                if x <= x_face + depth:
                    lo, hi = min(lo, u[r, j, 1]), max(hi, u[r, j, 1])
        ok[r] = clear and lo - accept <= c2[r, 1] and c2[r, 1] <= hi + accept


def _push_round(geom: geo.PartGeometry, G_W: np.ndarray, X_GO: np.ndarray, gripper: GripperModel,
                tol: geo.Tolerances, on_balance: str, split_coins: np.ndarray | None, again: bool):
    """One evaluation of the push model on ``X_GO (N, 4, 4)`` with the cut at those poses; returns poses, reasons
    and :class:`_PushContacts`. ``again``: a continuation (:mod:`._settle`), the face already at its final
    position and touching the part, so "gripper does not reach the object" does not apply."""
    n = len(X_GO)
    C = geo.in_frame(G_W, X_GO)
    chunks = row_chunks(n)
    pts, mask, planes, vertical = _push_cut(geom, G_W, X_GO, C, gripper, tol, chunks)
    u = geo.transform_batch(C, pts, chunks)
    center_y, c2, bad = np.empty(n), np.empty((n, 3)), np.empty(n, dtype=np.bool_)
    X_GO = np.ascontiguousarray(X_GO, dtype=np.float64)
    _cog_rows(X_GO, C, np.ascontiguousarray(geom.cog, dtype=np.float64), mask, float(gripper.pad_thickness), center_y,
              c2, bad)

    hidx, hn = hull_2d_checked(u, mask, tol.tie, chunks)
    x_face = G_W[0, 3] + gripper.half_width
    code = np.empty((n, 2), dtype=np.int64)
    need_alt = np.empty(n, dtype=np.bool_)
    t = np.zeros((n, 2, 2), dtype=np.int64)
    val = np.zeros((n, 2, 2))
    motion = np.zeros((n, 2, 4, 4))
    _push_chunks(u, hidx, hn, c2, bad, pts, planes, vertical, x_face, np.inf if again else x_face, tol.tie,
                 tol.flat_angle, tol.accept, tol.balance, code, need_alt, t, val, motion, chunks)

    # Balanced: keep a sense in which an edge already lies flat on the face; else, if both senses end in
    # equivalent poses (a round part), take the smaller turn; otherwise the outcome is undetermined.
    slot = np.zeros(n, dtype=np.int64)
    if need_alt.any():
        bal = np.flatnonzero(need_alt)
        flat_alt = (code[bal, 1] == _OK) & (val[bal, 1, 1] < tol.flat_angle)
        use_alt = geo.resolve_balanced(geom, G_W, C, bal, code, motion, val[bal, :, 1], flat_alt, tol, on_balance,
                                       split_coins, ok=_OK, balanced=_BALANCED)
        slot[bal[use_alt]] = 1
    chosen = geo.chosen_codes(code, slot)
    reasons = _REASONS[chosen]
    failed = bad | ((chosen != _OK) & (chosen != _STEP))
    if bad.any():
        for i in np.flatnonzero(bad):
            reasons[i] = cannot_push(float(center_y[i]))
    return geo.moved_rows(G_W, motion, slot, C, X_GO, failed), reasons, _PushContacts(pts, t, val, slot)


def push_update(
    part: object,
    belief_GO,
    X_WG: np.ndarray,
    *,
    gripper: GripperModel | None = None,
    mode: str = "particles",
    n_particles: int = 100,
    rng: np.random.Generator | None = None,
    tolerances: geo.Tolerances | None = None,
) -> ActionResult:
    """Belief of a part after a push that ends with the gripper at ``X_WG``.

    Parameters
    ----------
    part : Part or PartGeometry
    belief_GO : PoseBelief
        Object pose relative to the gripper frame G at the end of the push (``frame == "G"``).
    X_WG : (4, 4) array
        Gripper pose (world) at the end of the push; z_G (push direction) must be horizontal.
    gripper : GripperModel, optional
    mode : {"particles", "linear"}
    n_particles : int
    rng : numpy.random.Generator
        Required in particle mode.
    tolerances : Tolerances, optional
        Defaults to :meth:`Tolerances.for_size` of the part.

    Returns
    -------
    ActionResult
        Belief relative to the same G (part on the table), failure mask and reasons.
    """
    geom = geo.part_geometry(part)
    gripper = DEFAULT_GRIPPER if gripper is None else gripper
    tol = geo.Tolerances.for_size(geom.size) if tolerances is None else tolerances
    X_WG = validate_inputs(belief_GO, X_WG, mode, n_particles, rng)
    if mode == "linear":
        out, reasons, rounds = push_poses(geom, X_WG, belief_GO.mean[None], gripper, tol, on_balance="fail")
        if reasons[0]:
            return linear_result(None, None, str(reasons[0]))
        G_W = horizontal_frame(X_WG, 2)
        x_face = G_W[0, 3] + gripper.half_width
        jac = linear_chain(rounds, lambda rnd, X_out: _round_jacobian(geom, G_W, x_face, rnd, X_out), out[0])
        return linear_result(out[0], jac @ belief_GO.cov @ jac.T, "")
    particles, coins = sample_particles(belief_GO, n_particles, rng)
    out, reasons, _ = push_poses(geom, X_WG, particles, gripper, tol, split_coins=coins)
    return fit_result(out, reasons, belief_GO.mean)


def _round_jacobian(geom: geo.PartGeometry, G_W: np.ndarray, x_face: float, rnd: Round, X_out: np.ndarray
                    ) -> np.ndarray:
    """``(6, 6)`` Jacobian of one round of a single pose (start ``rnd.X_GO[0]``, outcome ``X_out``) with its contacts
    fixed: the motion formula on complex-step perturbations of the start."""
    c = rnd.contacts
    C_b = G_W @ geo.lie_perturbations(rnd.X_GO[0])
    motion = np.empty((6, 4, 4), dtype=complex)
    _push_motions(
        geo.transform_points(C_b, c.t1[:, None])[:, 0],
        geo.transform_points(C_b, c.t2[:, None])[:, 0],
        geo.transform_points(C_b, geom.cog[None, None])[:, 0],
        float(c.fd[0]),
        x_face,
        motion,
    )
    return geo.lie_jacobian(geo.inverse(G_W) @ motion @ C_b, X_out)
