"""Push: the closed fingers slide a part lying on the support (paper §III-C-3; ALGORITHMS.md §5).

Model (frictionless, quasi-static): the closed gripper moves along **+z_G** (horizontal); its pushing face is the
side of the closed fingers at z_G = +pad_width/2, spanning |y_G| ≤ pad_thickness and x_G ≤ reach. The part
material inside that region (the per-particle cut, :mod:`._cut`) meets the face at its first point (phase 1–2:
one contact, the part turns about the vertical), until an edge of the cut's projected hull lies on the face with
the CoG's projection between its ends (phase 3: pure translation). The CoG keeps its coordinate along the face;
height, roll and pitch are unchanged.

Frames: ``X_WG`` is the gripper pose at the **end** of the push; the belief is ``X_GO`` relative to that G, and so
is the result (the part is left on the table; convert with ``belief.transformed(X_WG, "W")``).

Failures per particle (ALGORITHMS.md §2.6): "The object cannot be pushed, center_y: …" (CoG outside the face's
width or nothing in the region), "center of gravity is out of the convex hull" (no edge of the cut hull has the
CoG between its ends), "gripper does not reach the object" (the contact edge lies beyond the face's final
position), "Invalid gripper transform" (z_G not horizontal, all particles), "Balanced at the first rotation".

Fixes of the reference (ALGORITHMS.md §10.3–10.4): the projected hull of the cut is built for all particles at
once (:func:`._hull.hull_2d`) and the walk is evaluated over all its edges at once (rotating calipers), bounded by
one turn; tolerances scale with the part. A CoG exactly in front of the first contact (lever arm below
``Tolerances.balance`` = 1e-6·size; the reference decides it by rounding noise) has no torque, so the sense of the
turn is undetermined: a sense in which an edge already lies flat on the face is taken; else, if both senses end
in equivalent poses (:meth:`._geometry.PartGeometry.equivalent`: a round part pushed at a vertex of its
tessellated outline turns by half a facet either way, into the same state), the smaller turn is taken. Genuinely
different outcomes make it an unstable equilibrium: in particle mode the particle goes one way or the other at
random (spread in the belief, not a failure); a single pose (linearised mode) fails ("Balanced at the first
rotation").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uamp_drake.actions import _geometry as geo
from uamp_drake.actions._cut import cut_points, silhouette_candidates
from uamp_drake.actions._fit import fit_result, linear_result, validate_inputs
from uamp_drake.actions._hull import caliper_chain, hull_2d
from uamp_drake.actions.result import ActionResult
from uamp_drake.gripper import GripperModel

INVALID_TRANSFORM = "Invalid gripper transform"
COG_OUTSIDE = "center of gravity is out of the convex hull"
NOT_REACHED = "gripper does not reach the object"
BALANCED = "Balanced at the first rotation"


def cannot_push(center_y: float) -> str:
    """The reference's message for a part outside the pushing face (ALGORITHMS.md §2.6)."""
    return f"The object cannot be pushed, center_y: {center_y:.6f}"


def horizontal_frame(X_WG: np.ndarray, axis: int) -> np.ndarray | None:
    """``Q X_WG`` with Q = Rz(−heading) so that gripper axis ``axis`` points along +x; None if not horizontal."""
    d = X_WG[:3, axis]
    if abs(d[2]) > 1e-3:
        return None
    Q = np.eye(4)
    Q[:3, :3] = geo.rot_z(np.asarray(-np.arctan2(d[1], d[0])))
    return Q @ X_WG


def region_planes(X_GO: np.ndarray, bounds: list[tuple[int, float, float]]) -> np.ndarray:
    """Object-frame half-spaces ``(N, P, 4)`` for gripper-frame bounds ``lo <= p_G[axis] <= hi``."""
    rot, trans = X_GO[:, :3, :3], X_GO[:, :3, 3]
    planes = []
    for axis, lo, hi in bounds:
        row, off = rot[:, axis], trans[:, axis]
        if np.isfinite(hi):
            planes.append(np.concatenate([-row, (hi - off)[:, None]], axis=1))
        if np.isfinite(lo):
            planes.append(np.concatenate([row, (off - lo)[:, None]], axis=1))
    return np.stack(planes, axis=1)


@dataclass(frozen=True)
class _PushContacts:
    t1: np.ndarray  # (N, 3) object-frame contact point at the start of the final edge
    t2: np.ndarray  # (N, 3) object-frame point at its end
    fd: np.ndarray  # (N,) rotation sense


def _motion(u1, u2, c2, fd, x_face):
    """World (rotated-frame) motion of the pushed part for fixed contacts (complex-safe)."""
    e = u2 - u1
    alpha = geo.atan2(e[:, 0], fd * e[:, 1])
    rot = geo.rot_z(fd * alpha)
    u1r = np.einsum("nij,nj->ni", rot, u1)
    c2r = np.einsum("nij,nj->ni", rot, c2)
    t = np.stack([x_face - u1r[:, 0], c2[:, 1] - c2r[:, 1], np.zeros_like(u1r[:, 0])], axis=-1)
    return geo.pose(rot, t)


def _walk(P, n, L0, c2, fd, tol):
    """Phases 2–3 on the CCW hulls ``P (N, H, 2)``: the first edge from the first contact (in the sense ``fd``)
    that lies on the face with the CoG's projection between its ends (ALGORITHMS.md §5.3 step 4), evaluated for
    all edges at once (rotating calipers; one turn at most). Returns (alpha, L, nl, ok) with hull positions."""
    rows = np.arange(len(P))
    pos, nxt, alpha, valid = caliper_chain(P, n, L0, fd, 1.0)
    a = fd[:, None] * np.where(np.isfinite(alpha), alpha, 0.0)
    sin, cos = np.sin(a), np.cos(a)

    def y_of(q):
        return fd[:, None] * (sin * q[..., 0] + cos * q[..., 1])

    yl, yn = y_of(P[rows[:, None], pos]), y_of(P[rows[:, None], nxt])
    yc = y_of(c2[:, None, :2])
    acc = valid & (yl - tol.accept <= yc) & (yc <= yn + tol.accept) & (yl + tol.tie < yn)
    k = np.argmax(acc, axis=1)
    ok = acc[rows, k]
    return np.where(ok, alpha[rows, k], 0.0), pos[rows, k], nxt[rows, k], ok


def _branch(P, n, hidx, L0, u, c2, fd, x_face, tol):
    """Outcome for rotation sense ``fd``: motion (K, 4, 4), reason codes, contact point indices and the angle."""
    rows = np.arange(len(P))
    alpha, L, nl, ok = _walk(P, n, L0, c2, fd, tol)
    t1, t2 = hidx[rows, np.where(ok, L, L0)], hidx[rows, np.where(ok, nl, L0)]
    reason = np.where(ok, "", COG_OUTSIDE).astype(object)
    reason[ok & (u[rows, t2, 0] > x_face)] = NOT_REACHED
    motion = _motion(u[rows, t1], u[rows, t2], c2, fd, x_face)
    return motion, reason, t1, t2, alpha


def push_poses(
    geom: geo.PartGeometry,
    X_WG: np.ndarray,
    X_GO: np.ndarray,
    gripper: GripperModel,
    tol: geo.Tolerances,
    on_balance: str = "split",
    split_rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray, _PushContacts]:
    """Push a batch of object poses ``X_GO (N, 4, 4)``; returns new poses, reasons ("" = ok) and contacts.

    A balanced particle whose two ways out differ goes one way or the other (``on_balance="split"``: at random
    with ``split_rng``, else by particle parity) or fails with "Balanced at the first rotation" (``"fail"``, the
    linearised mode's single pose).
    """
    if on_balance not in ("split", "fail"):
        raise ValueError(f"on_balance must be 'split' or 'fail', got {on_balance!r}")
    n = len(X_GO)
    rows = np.arange(n)
    reasons = np.full(n, "", dtype=object)
    dummy = _PushContacts(np.zeros((n, 3)), np.zeros((n, 3)), np.ones(n))
    G_W = horizontal_frame(X_WG, 2)
    if G_W is None:
        reasons[:] = INVALID_TRANSFORM
        return X_GO.copy(), reasons, dummy
    vertices, edges, faces = geom.cut_mesh
    bounds = [(0, gripper.x_min, gripper.reach), (1, -gripper.pad_thickness, gripper.pad_thickness)]
    planes = region_planes(X_GO, bounds)
    outline = None
    if geom.edge_faces is not None:  # only the projection on the table matters: skip what projects inside
        view_O = (G_W @ X_GO)[:, 2, :3]  # world vertical in the object frame
        keep_v, keep_e = silhouette_candidates(vertices, edges, faces, geom.edge_faces, view_O)
        vertical = np.abs(np.einsum("npk,nk->np", planes[..., :3], view_O)) < 1e-9
        outline = (keep_v, keep_e, vertical.all(axis=0))
    pts, mask = cut_points(vertices, edges, faces, planes, outline)
    center_y = X_GO[:, 1, :3] @ geom.cog + X_GO[:, 1, 3]
    bad = (np.abs(center_y) > gripper.pad_thickness) | ~mask.any(axis=1)
    for i in np.flatnonzero(bad):
        reasons[i] = cannot_push(float(center_y[i]))

    C = G_W @ X_GO
    u = geo.transform_points(C, pts)
    c2 = C[:, :3, :3] @ geom.cog + C[:, :3, 3]
    hidx, hn = hull_2d(u[..., :2], mask, tol.tie)
    P = u[rows[:, None], hidx, :2]
    hvalid = np.arange(hidx.shape[1])[None, :] < hn[:, None]
    L0 = geo.robust_argmin(np.where(hvalid, P[..., 0], np.inf), tol.tie)
    delta = c2[:, 1] - P[rows, L0, 1]
    fd = np.where(delta > 0.0, 1.0, -1.0)
    x_face = G_W[0, 3] + gripper.half_width
    motion, reason, t1, t2, alpha = _branch(P, hn, hidx, L0, u, c2, fd, x_face, tol)

    # CoG exactly in front of the first contact: no torque, the sense of the turn is undetermined. Keep a sense in
    # which an edge already lies flat on the face; else, if both senses end in equivalent poses (a round part),
    # take the smaller turn; otherwise the particle fails.
    bal = np.flatnonzero((np.abs(delta) < tol.balance) & ~bad)
    bal = bal[~((reason[bal] == "") & (alpha[bal] < tol.flat_angle))]  # nothing turns: not a bifurcation
    if len(bal):
        sub = (P[bal], hn[bal], hidx[bal], L0[bal], u[bal], c2[bal])
        m_a, r_a, t1_a, t2_a, al_a = _branch(*sub, -fd[bal], x_face, tol)
        use_alt = (r_a == "") & (al_a < tol.flat_angle)
        open_ = ~use_alt
        both = open_ & (reason[bal] == "") & (r_a == "")
        same = np.zeros(len(bal), dtype=bool)
        if both.any():
            G_inv = geo.inverse(G_W)
            C_b = C[bal[both]]
            same[both] = geom.equivalent(G_inv @ motion[bal[both]] @ C_b, G_inv @ m_a[both] @ C_b,
                                         10.0 * tol.contact)
        use_alt |= same & (al_a < alpha[bal] - tol.angle)
        # One sense fails and the other does not, or they end differently: undetermined. (Both failing is a
        # determined failure and keeps its reason.)
        undetermined = open_ & ~same & ((reason[bal] == "") | (r_a == ""))
        if on_balance == "fail":  # a single pose (linear mode): undetermined
            r_a = r_a.copy()
            r_a[undetermined] = BALANCED
            use_alt |= undetermined
        else:  # an unstable equilibrium: perturbations below the model's resolution decide, either way
            use_alt |= undetermined & (split_rng.random(len(bal)) < 0.5 if split_rng is not None else bal % 2 == 1)
        b = bal[use_alt]
        motion[b], reason[b], t1[b], t2[b], fd[b] = m_a[use_alt], r_a[use_alt], t1_a[use_alt], t2_a[use_alt], -fd[b]
    ok = reasons == ""
    reasons[ok] = reason[ok]

    contacts = _PushContacts(pts[rows, t1], pts[rows, t2], fd)
    out = geo.inverse(G_W) @ motion @ C
    failed = reasons != ""
    out[failed] = X_GO[failed]
    return out, reasons, contacts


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
    gripper = GripperModel() if gripper is None else gripper
    tol = geo.Tolerances.for_size(geom.size) if tolerances is None else tolerances
    X_WG = validate_inputs(belief_GO, X_WG, mode, n_particles, rng)
    if mode == "linear":
        mean = belief_GO.mean
        out, reasons, c = push_poses(geom, X_WG, mean[None], gripper, tol, on_balance="fail")
        if reasons[0]:
            return linear_result(None, None, str(reasons[0]))
        G_W = horizontal_frame(X_WG, 2)
        x_face = G_W[0, 3] + gripper.half_width
        C_b = G_W @ geo.lie_perturbations(mean)
        motion = _motion(
            geo.transform_points(C_b, c.t1[:, None])[:, 0],
            geo.transform_points(C_b, c.t2[:, None])[:, 0],
            geo.transform_points(C_b, geom.cog[None, None])[:, 0],
            np.repeat(c.fd, 6),
            x_face,
        )
        jac = geo.lie_jacobian(geo.inverse(G_W) @ motion @ C_b, out[0])
        return linear_result(out[0], jac @ belief_GO.cov @ jac.T, "")
    particles = belief_GO.sample(n_particles, rng)
    out, reasons, _ = push_poses(geom, X_WG, particles, gripper, tol, split_rng=rng)
    return fit_result(out, reasons, belief_GO.mean)
