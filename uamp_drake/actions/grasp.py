"""Grasp: close the flat pads on a part resting on the support (paper §III-C-2; ALGORITHMS.md §4).

Model (frictionless, quasi-static). Work in the rotated world W' where the pads close along +x, z is up. The part
material between the pads (per-particle cut of the mesh by the pad region, :mod:`._cut`) is projected on the
table plane; the pads touch its extreme points and turn it about the vertical (phase 2) until an edge lies flat on
one pad with the opposite contact inside that edge's span (phase 3). It then turns about that edge until a fourth
point touches a pad (phase 4), and is stable iff the convex hulls of the points on the two pads intersect
(phase 5). The pads centre the part, the CoG keeps its coordinate along the pads and the lowest point its height.

Frames: ``X_WG`` is the gripper pose when the fingers close (y_G, the closing axis, must be horizontal); the
belief is ``X_GO`` relative to that G, and so is the result (the part is held).

Failures (ALGORITHMS.md §2.6): "The object cannot be grasped" (nothing between the pads, or wider than the
opening), "Unstable after gripping", "Invalid gripper transform", "Balanced at the first/second rotation".
Unlike the reference (checks off in particle mode), unstable and balanced particles are flagged, so an action
that might drop the part is invalid for the planner.

The contact walk works on the cut points directly (gift wrapping, :func:`._geometry.wrap_step`), so contacts are
indices of real points — the reference's hull-to-mesh lookup with no return path (§10.4) is gone; the walk is
capped at ``max_steps`` edges and one turn; tolerances scale with the part; a balanced start (extreme points at
equal y) or a balanced fourth contact is resolved towards the side where nothing needs to turn, and flagged
otherwise (§10.3). The linearised second angle uses the absolute value the reference forgot (§10.4).

``legacy_x_closing=True`` reproduces the older convention of the reference's grasp test vectors
(ALGORITHMS.md §8.3): pads normal to gripper **x** and no cut.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uamp_drake.actions import _geometry as geo
from uamp_drake.actions._cut import cut_points
from uamp_drake.actions._fit import fit_result, linear_result, validate_inputs
from uamp_drake.actions.push import INVALID_TRANSFORM, horizontal_frame, region_planes
from uamp_drake.actions.result import ActionResult
from uamp_drake.gripper import GripperModel

CANNOT_GRASP = "The object cannot be grasped"
UNSTABLE = "Unstable after gripping"
BALANCED_FIRST = "Balanced at the first rotation"
BALANCED_SECOND = "Balanced at the second rotation"
MAX_STEPS = 64


@dataclass(frozen=True)
class _GraspContacts:
    """Fixed contacts of a batch (indices into the particle's point set) and the discrete choices."""

    t1: np.ndarray
    t2: np.ndarray
    t3: np.ndarray
    t4: np.ndarray
    same_pad: np.ndarray  # fourth contact on the t1 pad
    side: np.ndarray  # -1: t1, t2 on the left pad; +1: on the right pad
    fd: np.ndarray
    sigma2: np.ndarray


def _walk(xy, mask, L0, R0, fd, tol, max_steps):
    """Phases 2–3: walk both pads around the projected hull until an edge lies flat with the opposite contact in
    its span. Returns (angle, side, t1, t2, t3, ok)."""
    n = len(xy)
    rows = np.arange(n)
    L, R = L0.copy(), R0.copy()
    aL, aR = np.zeros(n), np.zeros(n)
    angle, side = np.zeros(n), np.full(n, -1.0)
    t1, t2, t3 = L0.copy(), L0.copy(), R0.copy()
    active = np.ones(n, dtype=bool)
    ok = np.zeros(n, dtype=bool)
    for _ in range(max_steps):
        if not active.any():
            break
        nl, bl = geo.wrap_step(xy, mask, L, aL, fd, tol)
        nr, br = geo.wrap_step(-xy, mask, R, aR, fd, tol)
        alpha_l, alpha_r = aL + bl, aR + br
        left = alpha_l <= alpha_r
        alpha = np.where(left, alpha_l, alpha_r)
        turned = ~np.isfinite(alpha) | (alpha >= 2.0 * np.pi)
        a = np.where(np.isfinite(alpha), fd * alpha, 0.0)
        y_l = fd * geo.rotate_y(xy[rows, L], a)
        y_r = fd * geo.rotate_y(xy[rows, R], a)
        y_nl = fd * geo.rotate_y(xy[rows, nl], a)
        y_nr = fd * geo.rotate_y(xy[rows, nr], a)
        acc_l = (y_l - tol.accept <= y_r) & (y_r <= y_nl + tol.accept) & (y_l + tol.tie < y_nl)
        acc_r = (y_nr - tol.accept <= y_l) & (y_l <= y_r + tol.accept) & (y_nr + tol.tie < y_r)
        accept = active & ~turned & np.where(left, acc_l, acc_r)
        angle = np.where(accept, alpha, angle)
        side = np.where(accept, np.where(left, -1.0, 1.0), side)
        t1 = np.where(accept, np.where(left, L, R), t1)
        t2 = np.where(accept, np.where(left, nl, nr), t2)
        t3 = np.where(accept, np.where(left, R, L), t3)
        ok |= accept
        active &= ~accept & ~turned
        L = np.where(active & left, nl, L)
        aL = np.where(active & left, alpha_l, aL)
        R = np.where(active & ~left, nr, R)
        aR = np.where(active & ~left, alpha_r, aR)
    return angle, side, t1, t2, t3, ok


def _first_angle(e, side, fd):
    """Phase-2 angle from the flat-edge vector ``e = u_t2 − u_t1`` (complex-safe)."""
    return geo.atan2(-side * e[:, 0], -fd * side * e[:, 1])


def _second_angles(u, p1, p3, a2, side, tol):
    """Phase-4 candidate angles ``(N, M, 2)`` (same pad, other pad) for rotated points ``u (N, M, 3)``."""
    out = []
    for origin, sense in ((p1, -side), (p3, side)):
        d = u - origin[:, None, :]
        q = a2[:, None, 2] * d[..., 1] - a2[:, None, 1] * d[..., 2]
        on_line = (np.abs(d[..., 0]) < tol.tie) & (np.abs(q) < tol.tie)
        out.append(np.where(on_line, np.inf, np.arctan2(np.abs(d[..., 0]), sense[:, None] * q)))
    return np.stack(out, axis=-1)


def _motion(p1, p2, p3, p4, c, low1_z, low2, con: _GraspContacts, x_center):
    """World (rotated-frame) motion of the grasped part for fixed contacts (complex-safe).

    ``p1..p4`` are the contacts before grasping, ``c`` the CoG, ``low1_z`` the height of the lowest point before
    and ``low2`` the point that is lowest after the rotation.
    """
    side, fd = con.side, con.fd
    rot1 = geo.rot_z(fd * _first_angle(p2 - p1, side, fd))
    q1, q2, q3, q4 = (np.einsum("nij,nj->ni", rot1, p) for p in (p1, p2, p3, p4))
    a2 = con.sigma2[:, None] * geo.normalize(q2 - q1)
    origin = np.where(con.same_pad[:, None], q1, q3)
    sense = np.where(con.same_pad, -side, side)
    d = q4 - origin
    q = a2[:, 2] * d[:, 1] - a2[:, 1] * d[:, 2]
    beta = geo.atan2(sense * d[:, 0], sense * q)
    beta = np.where(con.t4 < 0, 0.0, beta)
    rot = geo.axis_angle(a2, beta) @ rot1
    x1 = np.einsum("nj,nj->n", rot[:, 0], p1)
    x3 = np.einsum("nj,nj->n", rot[:, 0], p3)
    c_new = np.einsum("nij,nj->ni", rot, c)
    z2 = np.einsum("nj,nj->n", rot[:, 2], low2)
    t = np.stack([x_center - 0.5 * (x1 + x3), c[:, 1] - c_new[:, 1], low1_z - z2], axis=-1)
    return geo.pose(rot, t)


def grasp_poses(
    geom: geo.PartGeometry,
    X_WG: np.ndarray,
    X_GO: np.ndarray,
    gripper: GripperModel,
    tol: geo.Tolerances,
    *,
    legacy_x_closing: bool = False,
    max_steps: int = MAX_STEPS,
):
    """Grasp a batch of object poses ``X_GO (N, 4, 4)``.

    Returns
    -------
    X_GO_new : (N, 4, 4), reasons : (N,) object ("" = ok), and the fixed-contact data used by the linear mode.
    """
    n = len(X_GO)
    rows = np.arange(n)
    reasons = np.full(n, "", dtype=object)
    G_W = horizontal_frame(X_WG, 0 if legacy_x_closing else 1)
    if G_W is None:
        reasons[:] = INVALID_TRANSFORM
        return X_GO.copy(), reasons, None
    if legacy_x_closing:
        pts = np.broadcast_to(geom.hull_vertices, (n,) + geom.hull_vertices.shape)
        mask = np.ones(pts.shape[:2], dtype=bool)
    else:
        vertices, edges, faces = geom.cut_mesh
        hw = gripper.half_width
        bounds = [(0, gripper.x_min, gripper.reach), (2, -hw, hw)]
        pts, mask = cut_points(vertices, edges, faces, region_planes(X_GO, bounds))
    empty = ~mask.any(axis=1)
    mask = mask | empty[:, None]  # keep the arithmetic finite; those particles are flagged
    reasons[empty] = CANNOT_GRASP

    C = G_W @ X_GO
    u = geo.transform_points(C, pts)
    xy = u[..., :2]
    support = geo.transform_points(C, geom.hull_vertices[None])
    low1 = support[..., 2].min(axis=-1)
    c_w = geo.transform_points(C, geom.cog[None, None])[:, 0]
    x = np.where(mask, xy[..., 0], np.inf)
    x_neg = np.where(mask, -xy[..., 0], np.inf)
    if not legacy_x_closing:
        wide = (-x_neg.min(axis=1) - x.min(axis=1)) > gripper.max_opening
        reasons[wide & (reasons == "")] = CANNOT_GRASP
    y = np.where(mask, xy[..., 1], np.inf)
    L0 = np.argmin(np.where(x <= x.min(axis=1, keepdims=True) + tol.tie, y, np.inf), axis=1)
    R0 = np.argmin(np.where(x_neg <= x_neg.min(axis=1, keepdims=True) + tol.tie, y, np.inf), axis=1)
    delta = xy[rows, R0, 1] - xy[rows, L0, 1]
    fd = np.where(delta > 0.0, 1.0, -1.0)
    angle, side, t1, t2, t3, ok = _walk(xy, mask, L0, R0, fd, tol, max_steps)
    balanced = np.abs(delta) < tol.contact
    if balanced.any():
        other = _walk(xy, mask, L0, R0, -fd, tol, max_steps)
        use_other = balanced & other[5] & (other[0] < tol.flat_angle) & ~(ok & (angle < tol.flat_angle))
        fd = np.where(use_other, -fd, fd)
        mine = (angle, side, t1, t2, t3, ok)
        angle, side, t1, t2, t3, ok = (np.where(use_other, o, s) for o, s in zip(other, mine, strict=True))
        bad = balanced & ~(ok & (angle < tol.flat_angle))
        reasons[bad & (reasons == "")] = BALANCED_FIRST
    reasons[~ok & (reasons == "")] = UNSTABLE

    # Phase 4: turn about the edge on one pad until a fourth point touches a pad.
    rot1 = geo.rot_z(fd * angle)
    ur = u @ np.swapaxes(rot1, -1, -2)
    p1, p2, p3 = ur[rows, t1], ur[rows, t2], ur[rows, t3]
    a2 = geo.normalize(p2 - p1)
    s2v = -side * geo.cross(p3 - p1, a2)[:, 0]
    sigma2 = np.where(s2v > 0.0, 1.0, -1.0)
    cand_pos = _second_angles(ur, p1, p3, a2, side, tol)
    cand_neg = _second_angles(ur, p1, p3, -a2, side, tol)
    cand_pos = np.where(mask[..., None], cand_pos, np.inf)
    cand_neg = np.where(mask[..., None], cand_neg, np.inf)
    bal2 = np.abs(s2v) < tol.contact
    flat_pos = cand_pos.min(axis=(1, 2)) < tol.flat_angle
    flat_neg = cand_neg.min(axis=(1, 2)) < tol.flat_angle
    sigma2 = np.where(bal2, np.where(flat_pos | ~flat_neg, 1.0, -1.0), sigma2)
    reasons[bal2 & ~flat_pos & ~flat_neg & (reasons == "")] = BALANCED_SECOND
    cand = np.where(sigma2[:, None, None] > 0.0, cand_pos, cand_neg).reshape(n, -1)
    best = geo.robust_argmin(cand, tol.angle)
    no_fourth = ~np.isfinite(cand[rows, best])
    t4 = np.where(no_fourth, -1, best // 2)
    same = best % 2 == 0
    con = _GraspContacts(t1, t2, t3, t4, same, side, fd, sigma2)

    x_center = G_W[0, 3]
    p4 = u[rows, np.maximum(t4, 0)]
    # The rotation does not depend on the height term: find the lowest hull point after it first.
    motion = _motion(u[rows, t1], u[rows, t2], u[rows, t3], p4, c_w, low1, support[:, 0], con, x_center)
    low_idx = np.argmin(np.einsum("nj,nkj->nk", motion[:, 2, :3], support), axis=1)
    low2 = support[rows, low_idx]
    motion = _motion(u[rows, t1], u[rows, t2], u[rows, t3], p4, c_w, low1, low2, con, x_center)

    # Phase 5: the hulls of the points on the two pads must intersect.
    uf = geo.transform_points(motion, u)
    xl = np.where(side < 0, uf[rows, t1, 0], uf[rows, t3, 0])
    xr = np.where(side < 0, uf[rows, t3, 0], uf[rows, t1, 0])
    on_left = mask & (uf[..., 0] <= xl[:, None] + tol.accept)
    on_right = mask & (uf[..., 0] >= xr[:, None] - tol.accept)
    a, am = geo.compact(on_left, uf[..., 1:])
    b, bm = geo.compact(on_right, uf[..., 1:])
    stable = geo.hulls_intersect(a, am, b, bm, tol.angle, tol.tie)
    reasons[~stable & (reasons == "")] = UNSTABLE

    out = geo.inverse(G_W) @ motion @ C
    failed = reasons != ""
    out[failed] = X_GO[failed]
    fixed = {
        "points": np.stack([pts[rows, t1], pts[rows, t2], pts[rows, t3], pts[rows, np.maximum(t4, 0)]], 1),
        "low1": geom.hull_vertices[np.argmin(support[..., 2], axis=1)],
        "low2": geom.hull_vertices[low_idx],
        "contacts": con,
        "G_W": G_W,
    }
    return out, reasons, fixed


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
    gripper = GripperModel() if gripper is None else gripper
    tol = geo.Tolerances.for_size(geom.size) if tolerances is None else tolerances
    X_WG = validate_inputs(belief_GO, X_WG, mode, n_particles, rng)
    if mode == "linear":
        mean = belief_GO.mean
        out, reasons, fixed = grasp_poses(
            geom, X_WG, mean[None], gripper, tol, legacy_x_closing=legacy_x_closing
        )
        if reasons[0]:
            return linear_result(None, None, str(reasons[0]))
        G_W = fixed["G_W"]
        C_b = G_W @ geo.lie_perturbations(mean)
        p = geo.transform_points(C_b, np.repeat(fixed["points"], 6, axis=0))
        c = geo.transform_points(C_b, geom.cog[None, None])[:, 0]
        low1 = geo.transform_points(C_b, fixed["low1"][:, None].repeat(6, axis=0))[:, 0, 2]
        low2 = geo.transform_points(C_b, fixed["low2"][:, None].repeat(6, axis=0))[:, 0]
        con = _GraspContacts(*(np.repeat(v, 6) for v in vars(fixed["contacts"]).values()))
        motion = _motion(p[:, 0], p[:, 1], p[:, 2], p[:, 3], c, low1, low2, con, G_W[0, 3])
        jac = geo.lie_jacobian(geo.inverse(G_W) @ motion @ C_b, out[0])
        return linear_result(out[0], jac @ belief_GO.cov @ jac.T, "")
    particles = belief_GO.sample(n_particles, rng)
    out, reasons, _ = grasp_poses(geom, X_WG, particles, gripper, tol, legacy_x_closing=legacy_x_closing)
    return fit_result(out, reasons, belief_GO.mean)
