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
opening), "Unstable after gripping", "Invalid gripper transform", "Balanced at the first rotation".
Unlike the reference (checks off in particle mode), unstable and undetermined particles are flagged, so an
action that might drop the part is invalid for the planner.

Fixes of the reference (ALGORITHMS.md §10.3–10.4): the projected hull of the cut is built for all particles at
once (:func:`._hull.hull_2d`) and the walk is evaluated as rotating calipers over its edges (:func:`_walk`), so it
is bounded by construction (one turn) and contacts are indices of real points (no hull-to-mesh lookup); the pad
contact sets of phase 5 are reduced to their extreme points; tolerances scale with the part.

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

import numpy as np

from uamp_drake.actions import _geometry as geo
from uamp_drake.actions._cut import cut_points
from uamp_drake.actions._fit import fit_result, linear_result, validate_inputs
from uamp_drake.actions._hull import caliper_chain, compact, hull_2d
from uamp_drake.actions.push import INVALID_TRANSFORM, horizontal_frame, region_planes
from uamp_drake.actions.result import ActionResult
from uamp_drake.gripper import GripperModel

CANNOT_GRASP = "The object cannot be grasped"
UNSTABLE = "Unstable after gripping"
BALANCED_FIRST = "Balanced at the first rotation"
BALANCED_SECOND = "Balanced at the second rotation"  # kept for callers; grasp no longer fails with it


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


def _walk(P, n, pL0, pR0, fd, tol):
    """Phases 2–3: both pads walk around the projected hull until an edge lies flat on a pad with the opposite
    contact inside that edge's span (ALGORITHMS.md §4.3 step 5).

    Rotating-calipers form of the reference's walk, without a loop: every edge of each pad's chain is an event at
    the angle that makes it flat; the opposite contact at that angle is the opposite chain advanced past all its
    earlier events (ties: the left pad goes first, as in the reference). The first accepted event wins. Bounded
    by construction (one turn), unlike the reference's open loop (§10.4).

    Returns (angle, side, t1, t2, t3, ok) with t* hull positions.
    """
    rows = np.arange(len(P))
    r2 = rows[:, None]
    nn = np.maximum(n, 1)[:, None]
    step = fd.astype(np.int64)[:, None]
    posL, nxtL, aL, vL = caliper_chain(P, n, pL0, fd, 1.0)
    posR, nxtR, aR, vR = caliper_chain(P, n, pR0, fd, -1.0)
    # Opposite contact at each event: the other chain advanced by its number of earlier events.
    cR = np.sum(aR[:, None, :] < aL[:, :, None], axis=2)
    cL = np.sum(aL[:, None, :] <= aR[:, :, None], axis=2)
    oppR = (pR0[:, None] - step * cR) % nn
    oppL = (pL0[:, None] - step * cL) % nn

    def y_at(pos, alpha):
        a = fd[:, None] * np.where(np.isfinite(alpha), alpha, 0.0)
        q = P[r2, pos]
        return fd[:, None] * (np.sin(a) * q[..., 0] + np.cos(a) * q[..., 1])

    yl, ynl, yr = y_at(posL, aL), y_at(nxtL, aL), y_at(oppR, aL)
    acc_l = vL & (yl - tol.accept <= yr) & (yr <= ynl + tol.accept) & (yl + tol.tie < ynl)
    yr2, ynr, yl2 = y_at(posR, aR), y_at(nxtR, aR), y_at(oppL, aR)
    acc_r = vR & (ynr - tol.accept <= yl2) & (yl2 <= yr2 + tol.accept) & (ynr + tol.tie < yr2)
    kl, kr = np.argmax(acc_l, axis=1), np.argmax(acc_r, axis=1)
    has_l, has_r = acc_l[rows, kl], acc_r[rows, kr]
    al = np.where(has_l, aL[rows, kl], np.inf)
    ar = np.where(has_r, aR[rows, kr], np.inf)
    left = has_l & (al <= ar)
    ok = has_l | has_r
    angle = np.where(ok, np.where(left, al, ar), 0.0)
    side = np.where(left | ~ok, -1.0, 1.0)
    t1 = np.where(left, posL[rows, kl], posR[rows, kr])
    t2 = np.where(left, nxtL[rows, kl], nxtR[rows, kr])
    t3 = np.where(left, oppR[rows, kl], oppL[rows, kr])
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


def _phase4(ur, mask, p1, p3, a2, side, tol):
    """Phase 4 on the rotated points ``ur (K, M, 3)``: sign σ₂ of the turn about the pad edge, fourth contact
    (point index and whether it is on the t1 pad), or -1 when no turn happens."""
    rows = np.arange(len(ur))
    s2v = -side * geo.cross(p3 - p1, a2)[:, 0]
    sigma2 = np.where(s2v > 0.0, 1.0, -1.0)
    cand_pos = np.where(mask[..., None], _second_angles(ur, p1, p3, a2, side, tol), np.inf)
    cand_neg = np.where(mask[..., None], _second_angles(ur, p1, p3, -a2, side, tol), np.inf)
    # Balanced (no squeeze torque about the edge): turn towards a side where a fourth point already touches;
    # if there is none, nothing turns the part, which rests on its support (the grasp model's premise), so it
    # stays (no fourth contact). The reference decided this by rounding noise (§10.3).
    bal2 = np.abs(s2v) < tol.balance
    flat_pos = cand_pos.min(axis=(1, 2)) < tol.flat_angle
    flat_neg = cand_neg.min(axis=(1, 2)) < tol.flat_angle
    sigma2 = np.where(bal2, np.where(flat_pos | ~flat_neg, 1.0, -1.0), sigma2)
    cand = np.where(sigma2[:, None, None] > 0.0, cand_pos, cand_neg).reshape(len(ur), -1)
    best = geo.robust_argmin(cand, tol.angle)
    none = ~np.isfinite(cand[rows, best]) | (bal2 & ~flat_pos & ~flat_neg)
    return sigma2, np.where(none, -1, best // 2), best % 2 == 0


def _branch(ctx: dict, sel: np.ndarray, fd: np.ndarray, tol: geo.Tolerances) -> dict:
    """Phases 2–5 and the motion for the particles ``sel`` with rotation sense ``fd``."""
    k = len(sel)
    rows = np.arange(k)
    u, mask, hidx = ctx["u"][sel], ctx["mask"][sel], ctx["hidx"][sel]
    angle, side, h1, h2, h3, ok = _walk(ctx["P"][sel], ctx["hn"][sel], ctx["L0"][sel], ctx["R0"][sel], fd, tol)
    t1, t2, t3 = hidx[rows, h1], hidx[rows, h2], hidx[rows, h3]
    rot1 = geo.rot_z(fd * angle)
    ur = u @ np.swapaxes(rot1, -1, -2)
    p1, p2, p3 = ur[rows, t1], ur[rows, t2], ur[rows, t3]
    sigma2, t4, same = _phase4(ur, mask, p1, p3, geo.normalize(p2 - p1), side, tol)
    con = _GraspContacts(t1, t2, t3, t4, same, side, fd, sigma2)
    c_w, low1, support = ctx["c_w"][sel], ctx["low1"][sel], ctx["support"][sel]
    p4 = u[rows, np.maximum(t4, 0)]
    # The rotation does not depend on the height term: find the lowest hull point after it first.
    motion = _motion(u[rows, t1], u[rows, t2], u[rows, t3], p4, c_w, low1, support[:, 0], con, ctx["x_center"])
    low_idx = np.argmin(support @ np.swapaxes(motion[:, :3, :3], -1, -2)[..., 2:3], axis=1)[:, 0]
    motion = _motion(u[rows, t1], u[rows, t2], u[rows, t3], p4, c_w, low1, support[rows, low_idx], con,
                     ctx["x_center"])
    # Phase 5: the hulls of the points on the two pads must intersect. Each pad's contact set is reduced to the
    # extreme points of its (y, z) projection first (the test only depends on those).
    uf = geo.transform_points(motion, u)
    xl = np.where(side < 0, uf[rows, t1, 0], uf[rows, t3, 0])
    xr = np.where(side < 0, uf[rows, t3, 0], uf[rows, t1, 0])
    pads = []
    for on in (mask & (uf[..., 0] <= xl[:, None] + tol.accept), mask & (uf[..., 0] >= xr[:, None] - tol.accept)):
        if on.sum(axis=1).max(initial=0) > 24:
            idx, cnt = hull_2d(uf[..., 1:], on, tol.tie)
            pads.append((uf[rows[:, None], idx, 1:], np.arange(idx.shape[1])[None, :] < cnt[:, None]))
        else:  # small sets: gather them as they are
            idx, valid = compact(on)
            pads.append((uf[rows[:, None], idx, 1:], valid))
    stable = geo.hulls_intersect(*pads[0], *pads[1], tol.angle, tol.tie)
    reason = np.where(ok & stable, "", UNSTABLE).astype(object)
    return {"motion": motion, "reason": reason, "con": con, "low_idx": low_idx, "angle": angle, "ok": ok}


def _take(branch: dict, use: np.ndarray, other: dict) -> dict:
    """Rows of ``other`` where ``use`` (over the rows of ``branch``), else ``branch``."""

    def pick(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.where(use.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)

    con = _GraspContacts(*(pick(a, b) for a, b in zip(vars(branch["con"]).values(), vars(other["con"]).values(),
                                                       strict=True)))
    out = {key: pick(branch[key], other[key]) for key in ("motion", "reason", "low_idx", "angle", "ok")}
    out["con"] = con
    return out


def _subset(branch: dict, sel: np.ndarray) -> dict:
    out = {key: branch[key][sel] for key in ("motion", "reason", "low_idx", "angle", "ok")}
    out["con"] = _GraspContacts(*(v[sel] for v in vars(branch["con"]).values()))
    return out


def _scatter(branch: dict, sel: np.ndarray, part: dict) -> None:
    for key in ("motion", "reason", "low_idx", "angle", "ok"):
        branch[key][sel] = part[key]
    for name, value in vars(part["con"]).items():
        getattr(branch["con"], name)[sel] = value


def grasp_poses(
    geom: geo.PartGeometry,
    X_WG: np.ndarray,
    X_GO: np.ndarray,
    gripper: GripperModel,
    tol: geo.Tolerances,
    *,
    legacy_x_closing: bool = False,
    on_balance: str = "split",
    split_rng: np.random.Generator | None = None,
):
    """Grasp a batch of object poses ``X_GO (N, 4, 4)``.

    A balanced particle whose two ways out differ goes one way or the other (``on_balance="split"``: at random
    with ``split_rng``, else by particle parity) or fails with "Balanced at the first rotation" (``"fail"``, the
    linearised mode's single pose).

    Returns
    -------
    X_GO_new : (N, 4, 4), reasons : (N,) object ("" = ok), and the fixed-contact data used by the linear mode.
    """
    if on_balance not in ("split", "fail"):
        raise ValueError(f"on_balance must be 'split' or 'fail', got {on_balance!r}")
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
    x = np.where(mask, xy[..., 0], np.inf)
    x_neg = np.where(mask, -xy[..., 0], np.inf)
    if not legacy_x_closing:
        wide = (-x_neg.min(axis=1) - x.min(axis=1)) > gripper.max_opening
        reasons[wide & (reasons == "")] = CANNOT_GRASP

    # Projected hull (CCW); the pads start at its extreme points (ties: lowest y, as the reference's CGAL order).
    hidx, hn = hull_2d(xy, mask, tol.tie)
    P = xy[rows[:, None], hidx]
    hvalid = np.arange(hidx.shape[1])[None, :] < hn[:, None]
    hx = np.where(hvalid, P[..., 0], np.inf)
    hxn = np.where(hvalid, -P[..., 0], np.inf)
    hy = np.where(hvalid, P[..., 1], np.inf)
    L0 = np.argmin(np.where(hx <= hx.min(axis=1, keepdims=True) + tol.tie, hy, np.inf), axis=1)
    R0 = np.argmin(np.where(hxn <= hxn.min(axis=1, keepdims=True) + tol.tie, hy, np.inf), axis=1)
    delta = P[rows, R0, 1] - P[rows, L0, 1]
    fd = np.where(delta > 0.0, 1.0, -1.0)
    ctx = {
        "u": u, "mask": mask, "hidx": hidx, "hn": hn, "P": P, "L0": L0, "R0": R0,
        "c_w": geo.transform_points(C, geom.cog[None, None])[:, 0], "low1": support[..., 2].min(axis=-1),
        "support": support, "x_center": G_W[0, 3],
    }  # fmt: skip
    # Balanced start (extreme points exactly opposite): no torque, the sense of the turn is undetermined. A sense
    # in which nothing needs to turn is not a bifurcation: take it (decided on the walk alone, before the rest).
    balanced = (np.abs(delta) < tol.balance) & (reasons == "")
    if balanced.any():
        b = np.flatnonzero(balanced)
        sub = (P[b], hn[b], L0[b], R0[b])
        a_cur, *_, ok_cur = _walk(*sub, fd[b], tol)
        a_alt, *_, ok_alt = _walk(*sub, -fd[b], tol)
        flip = ~(ok_cur & (a_cur < tol.flat_angle)) & ok_alt & (a_alt < tol.flat_angle)
        fd[b[flip]] *= -1.0
    res = _branch(ctx, rows, fd, tol)

    # Otherwise, if both senses lead to equivalent poses (a round or symmetric part), the choice is immaterial:
    # take the smaller turn. Otherwise the particle fails.
    bal = np.flatnonzero(balanced)
    bal = bal[~(res["ok"][bal] & (res["angle"][bal] < tol.flat_angle))]
    if len(bal):
        cur = _subset(res, bal)
        alt = _branch(ctx, bal, -fd[bal], tol)
        use_alt = alt["ok"] & (alt["angle"] < tol.flat_angle)
        open_ = ~use_alt
        if open_.any():
            both = open_ & (cur["reason"] == "") & (alt["reason"] == "")
            same = np.zeros(len(bal), dtype=bool)
            if both.any():
                out_c = geo.inverse(G_W) @ cur["motion"][both] @ C[bal[both]]
                out_a = geo.inverse(G_W) @ alt["motion"][both] @ C[bal[both]]
                same[both] = geom.equivalent(out_c, out_a, 10.0 * tol.contact)
            use_alt |= same & (alt["angle"] < cur["angle"] - tol.angle)
            # One sense fails and the other does not, or they end differently: undetermined. (Both failing is a
            # determined failure and keeps its reason.)
            fail = open_ & ~same & ((cur["reason"] == "") | (alt["reason"] == ""))
            if on_balance == "fail":  # a single pose (linear mode): undetermined
                alt["reason"][fail] = BALANCED_FIRST
                use_alt |= fail
            else:  # an unstable equilibrium: perturbations below the model's resolution decide, either way
                use_alt |= fail & (split_rng.random(len(bal)) < 0.5 if split_rng is not None else bal % 2 == 1)
        _scatter(res, bal, _take(cur, use_alt, alt))
        fd[bal] = res["con"].fd[bal]

    reasons[reasons == ""] = res["reason"][reasons == ""]
    motion, con = res["motion"], res["con"]
    out = geo.inverse(G_W) @ motion @ C
    failed = reasons != ""
    out[failed] = X_GO[failed]
    t4 = np.maximum(con.t4, 0)
    fixed = {
        "points": np.stack([pts[rows, con.t1], pts[rows, con.t2], pts[rows, con.t3], pts[rows, t4]], 1),
        "low1": geom.hull_vertices[np.argmin(support[..., 2], axis=1)],
        "low2": geom.hull_vertices[res["low_idx"]],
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
            geom, X_WG, mean[None], gripper, tol, legacy_x_closing=legacy_x_closing, on_balance="fail"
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
    out, reasons, _ = grasp_poses(geom, X_WG, particles, gripper, tol, legacy_x_closing=legacy_x_closing,
                                  split_rng=rng)
    return fit_result(out, reasons, belief_GO.mean)
