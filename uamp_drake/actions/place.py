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
``"particles"``: sample ``X_GO,i = exp(ξᵢ^) X̄``, place each particle (contacts re-selected per particle, fully
vectorised), refit (paper eq. 2–4). Unlike the reference (ALGORITHMS.md §10.1-7), particles whose placement is
unstable or balanced are **flagged as failed** ("Unstable after placing", "Balanced at the … rotation"), which is
the paper's semantics (an unstable place is invalid); the belief is fitted to the remaining particles.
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

from dataclasses import dataclass, replace

import numpy as np

from uamp_drake.actions import _geometry as geo
from uamp_drake.actions._fit import fit_result, linear_result, validate_inputs
from uamp_drake.actions.result import ActionResult
from uamp_drake.gripper import GripperModel

BALANCED_FIRST = "Balanced at the first rotation"
BALANCED_SECOND = "Balanced at the second rotation"
UNSTABLE = "Unstable after placing"

_REASONS = np.array(["", BALANCED_FIRST, BALANCED_SECOND, UNSTABLE], dtype=object)


@dataclass(frozen=True)
class _Contacts:
    """Contact choice of a batch: vertex indices, phase-3 side and which particles skip phase 2."""

    i1: np.ndarray
    i2: np.ndarray
    i3: np.ndarray
    flip: np.ndarray
    skip1: np.ndarray
    code: np.ndarray  # 0 ok, 1 balanced at the first rotation, 2 balanced at the second rotation
    i3_alt: np.ndarray  # third contact for the opposite phase-3 sense (used to resolve code 2)


def _select(w: np.ndarray, g: np.ndarray, tol: geo.Tolerances) -> _Contacts:
    """Choose the three contact vertices for world vertices ``w (N, K, 3)`` and world CoG ``g (N, 3)``."""
    n = len(w)
    rows = np.arange(n)
    i1 = geo.robust_argmin(w[..., 2], tol.tie)
    w1 = geo.take(w, i1)
    r = w1 - g
    r_h = np.hypot(r[:, 0], r[:, 1])
    d = w - w1[:, None, :]
    coincident = np.einsum("nkd,nkd->nk", d, d) < tol.tie**2
    coincident[rows, i1] = True

    # Phase 2: axis a1 ⊥ (contact − CoG), horizontal; angle to bring the next vertex down. Skipped when the CoG is
    # above the contact and a face already lies on the support; a CoG exactly above a lone vertex is balanced.
    level = np.where(coincident, np.inf, np.abs(d[..., 2]))
    i2_level = np.argmin(level, axis=-1)
    has_level = level[rows, i2_level] < tol.contact
    skip1 = ((r_h < tol.contact) & has_level) | (r_h < tol.balance)
    a1 = np.zeros_like(r)
    a1[:, 0] = np.where(skip1, 1.0, r[:, 1] / np.where(skip1, 1.0, r_h))
    a1[:, 1] = np.where(skip1, 0.0, -r[:, 0] / np.where(skip1, 1.0, r_h))
    toward = a1[:, None, 1] * d[..., 0] - a1[:, None, 0] * d[..., 1]
    theta = np.where(coincident, np.inf, np.arctan2(np.abs(d[..., 2]), toward))
    i2 = geo.robust_argmin(theta, tol.angle)
    i2 = np.where(skip1, i2_level, i2)
    code = np.where(skip1 & ~has_level, 1, 0)

    # Phase 3: rotate about the contact line, towards the CoG.
    theta1 = np.where(skip1, 0.0, theta[rows, i2])
    rot1 = geo.axis_angle(a1, theta1)
    w_r = w @ np.swapaxes(rot1, -1, -2)
    g_r = np.einsum("nij,nj->ni", rot1, g)
    w1_r = geo.take(w_r, i1)
    a2 = geo.normalize(geo.take(w_r, i2) - w1_r)
    direction = geo.cross(g_r - w1_r, a2)[:, 2]
    d2 = w_r - w1_r[:, None, :]
    along = np.einsum("nkd,nd->nk", d2, a2)
    perp = d2 - along[..., None] * a2[:, None, :]
    on_line = np.einsum("nkd,nkd->nk", perp, perp) < tol.tie**2
    on_line[rows, i1] = True
    on_line[rows, i2] = True
    toward2 = a2[:, None, 1] * d2[..., 0] - a2[:, None, 0] * d2[..., 1]
    dz2 = np.abs(d2[..., 2])
    theta_pos = np.where(on_line, np.inf, np.arctan2(dz2, toward2))
    theta_neg = np.where(on_line, np.inf, np.arctan2(dz2, -toward2))
    # CoG (nearly) above the contact line: take a side on which a face already lies on the support. Exactly above
    # it with no such side (code 2): the sense is undetermined; place_poses resolves it by equivalence.
    near2 = np.abs(direction) < tol.contact
    balanced2 = np.abs(direction) < tol.balance
    flat_pos = theta_pos.min(axis=-1) < tol.flat_angle
    flat_neg = theta_neg.min(axis=-1) < tol.flat_angle
    flip = np.where(direction < 0.0, -1.0, 1.0)
    flip = np.where(near2 & (flat_pos | flat_neg), np.where(flat_pos, 1.0, -1.0), flip)
    flip = np.where(balanced2 & ~flat_pos & ~flat_neg, 1.0, flip)
    code = np.where((code == 0) & balanced2 & ~flat_pos & ~flat_neg, 2, code)
    i3 = geo.robust_argmin(np.where(flip[:, None] > 0.0, theta_pos, theta_neg), tol.angle)
    i3_alt = geo.robust_argmin(np.where(flip[:, None] > 0.0, theta_neg, theta_pos), tol.angle)
    return _Contacts(i1, i2, i3, flip, skip1, code, i3_alt)


def _motion(
    w1: np.ndarray,
    w2: np.ndarray,
    w3: np.ndarray,
    g: np.ndarray,
    flip: np.ndarray,
    skip1: np.ndarray,
    support_z: float,
) -> np.ndarray:
    """World motion ``A (N, 4, 4)`` of the placed part for fixed contacts (complex-safe).

    ``w1, w2, w3`` are the world positions of the contacts i₁, i₂, i₃ before placing, ``g`` the world CoG. The
    placed part is ``A · X_WO``.
    """
    r = w1 - g
    zero = np.zeros_like(r[:, 0])
    a1 = geo.normalize(np.stack([r[:, 1], -r[:, 0], zero], axis=-1))
    a1 = np.where(skip1[:, None], np.array([1.0, 0.0, 0.0]), a1)
    d = w2 - w1
    theta1 = geo.atan2(geo.sabs(d[:, 2]), a1[:, 1] * d[:, 0] - a1[:, 0] * d[:, 1])
    theta1 = np.where(skip1, 0.0, theta1)
    rot1 = geo.axis_angle(a1, theta1)
    w1r, w2r, w3r = (np.einsum("nij,nj->ni", rot1, p) for p in (w1, w2, w3))
    a2 = flip[:, None] * geo.normalize(w2r - w1r)
    d3 = w3r - w1r
    theta2 = geo.atan2(geo.sabs(d3[:, 2]), a2[:, 1] * d3[:, 0] - a2[:, 0] * d3[:, 1])
    rot = geo.axis_angle(a2, theta2) @ rot1
    g_new = np.einsum("nij,nj->ni", rot, g)
    z1_new = np.einsum("nj,nj->n", rot[:, 2], w1)
    t = np.stack([g[:, 0] - g_new[:, 0], g[:, 1] - g_new[:, 1], support_z - z1_new], axis=-1)
    return geo.pose(rot, t)


def _stable(w: np.ndarray, g: np.ndarray, motion: np.ndarray, i1: np.ndarray, tol: geo.Tolerances):
    """Phase 4: is the placed CoG strictly inside the hull of the vertices on the support?"""
    w_f = geo.transform_points(motion, w)
    g_f = np.einsum("nij,nj->ni", motion[:, :3, :3], g) + motion[:, :3, 3]
    z0 = w_f[np.arange(len(w)), i1, 2]
    contact = w_f[..., 2] <= z0[:, None] + tol.contact
    pts, mask = geo.compact(contact, w_f[..., :2])
    return geo.strictly_inside(g_f[:, :2], pts, mask, tol.angle, tol.tie)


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
    split_rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Place a batch of object poses.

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
        A particle balanced on an edge whose two ways out differ falls one way or the other (``"split"``: at random
        with ``split_rng``, else by particle parity) or fails with "Balanced at the second rotation" (``"fail"``,
        the linearised mode's single pose).
    split_rng : numpy.random.Generator, optional

    Returns
    -------
    X_GO_new : (N, 4, 4) array
        Placed poses relative to the same gripper frame.
    reason : (N,) object array
        "" where the placement is stable, else the failure string.
    """
    C = X_WG @ X_GO
    w = geo.transform_points(C, vertices[None])
    g = C[:, :3, :3] @ cog + C[:, :3, 3]
    contacts = _select(w, g, tolerances)
    w1, w2 = geo.take(w, contacts.i1), geo.take(w, contacts.i2)
    motion = _motion(w1, w2, geo.take(w, contacts.i3), g, contacts.flip, contacts.skip1, support_z)
    code = contacts.code.copy()
    stable = _stable(w, g, motion, contacts.i1, tolerances)
    code[(code == 0) & ~stable] = 3
    G_inv = geo.inverse(X_WG)
    out = G_inv @ motion @ C
    # CoG exactly above the contact line (code 2): both senses are evaluated; if both are stable and end in
    # equivalent poses (a round part lying on its side rolls by half a facet either way), the choice is immaterial
    # and the smaller turn is kept; otherwise the particle is balanced (fails).
    undecided = np.flatnonzero(code == 2)
    if len(undecided):
        u = undecided
        alt = _motion(w1[u], w2[u], geo.take(w[u], contacts.i3_alt[u]), g[u], -contacts.flip[u],
                      contacts.skip1[u], support_z)
        stable_a = _stable(w[u], g[u], alt, contacts.i1[u], tolerances)
        stable_c = _stable(w[u], g[u], motion[u], contacts.i1[u], tolerances)
        if geometry is None:
            geometry = geo.PartGeometry.from_arrays(vertices, cog, hull_vertices=vertices)
        out_a = G_inv @ alt @ C[u]
        same = stable_a & stable_c & geometry.equivalent(out[u], out_a, 10.0 * tolerances.contact)
        turn = np.abs(geo.so3_angle(alt[:, :3, :3])) < np.abs(geo.so3_angle(motion[u, :3, :3])) - tolerances.angle
        take_alt = same & turn
        code[u[same]] = 0
        if on_balance == "split":  # an unstable equilibrium (particle mode): either way
            coin = (split_rng.random(len(u)) < 0.5 if split_rng is not None else u % 2 == 1)
            take_alt |= ~same & coin
            code[u[~same]] = np.where(np.where(coin, stable_a, stable_c), 0, 3)[~same]
        out[u[take_alt]] = out_a[take_alt]
        i3, flip = contacts.i3.copy(), contacts.flip.copy()
        i3[u[take_alt]], flip[u[take_alt]] = contacts.i3_alt[u[take_alt]], -flip[u[take_alt]]
        contacts = replace(contacts, i3=i3, flip=flip)
    if return_contacts:
        return out, _REASONS[code], contacts
    return out, _REASONS[code]


def _linear_map(vertices, cog, X_WG, X_GO, support_z, tol, geometry=None):
    """Fixed-contact place map at the mean; returns (mean_out, reason, function of complex poses)."""
    mean_out, reason, c = place_poses(vertices, cog, X_WG, X_GO[None], support_z=support_z, tolerances=tol,
                                      geometry=geometry, return_contacts=True, on_balance="fail")
    fixed = vertices[[c.i1[0], c.i2[0], c.i3[0]]]
    G_inv = geo.inverse(X_WG)

    def apply(X_GO_batch: np.ndarray) -> np.ndarray:
        C_b = X_WG @ X_GO_batch
        p = geo.transform_points(C_b, fixed[None])
        g_b = geo.transform_points(C_b, cog[None, None])[:, 0]
        m = len(X_GO_batch)
        motion = _motion(
            p[:, 0], p[:, 1], p[:, 2], g_b, np.repeat(c.flip, m), np.repeat(c.skip1, m), support_z
        )
        return G_inv @ motion @ C_b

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
    particles = belief_GO.sample(n_particles, rng)
    placed, reasons = place_poses(
        vertices, geom.cog, X_WG, particles, support_z=support_z, tolerances=tol, geometry=geom, split_rng=rng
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
