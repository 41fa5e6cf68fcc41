"""Grasp candidates for the flat-pad parallel gripper from a part's mesh alone (no grasp metadata).

A candidate is a gripper-tip pose ``X_OG`` in the part frame O (metres), frame G as in `uamp_drake.gripper`:
x_G the approach axis (out of the fingers, towards the part), y_G the closing direction (normal to the pads),
z_G along the pad width. The steps:

1. **Planes.** The mesh faces are grouped by normal (within ``angle_tol``) and, per normal, by plane offset (gaps
   larger than ``plane_tol`` split a group): flat faces and the near-flat strips of curved surfaces.
2. **Antipodal pairs.** Two planes with (near-)opposite normals, the material between them (``0 < width``) and
   ``width <= max_opening - 2 * clearance`` give a closing axis y_G; the tip frame is put mid-way between them, at
   the centre of the overlap of their projections.
3. **Approaches.** Eight approach directions x_G in the pad plane (the overlap's principal axes and diagonals,
   both ways). Each pose is evaluated on the whole part: the pads close until they touch the part's extreme
   points inside the finger region (``x_G`` in ``[-finger_length, reach]``, ``|z_G| <= pad_width / 2``); the
   contact area on each pad (faces within ``plane_tol`` of the touching plane and within ``angle_tol`` of
   facing the pad) must reach ``min_area``; no part point may be in the palm (``x_G < -finger_length`` within the
   palm box); and the fingers must stay above the table for at least one stable resting face of the part.
4. **Dedup and rank.** The gripper is symmetric under a half-turn about x_G (the fingers swap), so y_G is made
   canonical and poses closer than ``merge_distance`` with the same axes are merged. Ranked by the smaller pad
   contact area, times a factor ``1 / (1 + d / size)`` for the distance ``d`` of the CoG from the closing axis
   (a lever arm makes the part rotate between the pads), times 2 when the fingers clear the table on the part's
   most stable resting face.

Vectorised with numpy over faces and points; one pose evaluation is O(V + F).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from uamp_drake.candidates import stable_faces
from uamp_drake.gripper import DEFAULT_GRIPPER, GripperModel
from uamp_drake.part import Part, PartError

#: Finger length from the pad tips to the palm [m] (models/gripper/flat_pad_gripper.urdf: palm face 60 mm behind
#: the tip frame) and the palm's half-extents along y_G and z_G [m] (its 110 × 50 mm face).
FINGER_LENGTH = 0.06
PALM_HALF_Y = 0.055
PALM_HALF_Z = 0.025


@dataclass(frozen=True)
class GraspCandidate:
    """One automatic grasp: pose ``X_OG`` (4, 4), opening ``width`` [m], pad contact areas [m²] and its rank score."""

    X_OG: np.ndarray
    width: float
    area_pos: float  # contact area on the pad at +y_G
    area_neg: float  # contact area on the pad at -y_G
    clear_on_most_stable: bool  # fingers above the table when the part rests on its most stable face
    score: float


@dataclass(frozen=True)
class GraspCandidateOptions:
    """Tolerances and thresholds of :func:`grasp_candidates` (SI units)."""

    angle_tol: float = math.radians(10.0)  # normals this close are one plane direction / face the pad
    plane_tol: float = 2e-4  # faces within this distance of a plane belong to it; contact depth [m]
    min_area: float = 2e-5  # pad contact area needed on each pad [m²] (20 mm²)
    clearance: float = 2e-3  # opening margin on each side [m]
    table_clearance: float = 1e-3  # fingers must stay this far above the table [m]
    merge_distance: float = 1e-3  # poses closer than this (with the same axes) are one candidate [m]
    max_candidates: int = 32
    max_pairs: int = 48  # opposite plane pairs evaluated (largest first)


def _faces(part: Part) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Non-degenerate faces: corners (F, 3, 3), unit normals (F, 3), areas (F,), centroids (F, 3)."""
    tri = part.vertices[part.faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    keep = norm > 0
    tri, cross, norm = tri[keep], cross[keep], norm[keep]
    return tri, cross / norm[:, None], 0.5 * norm, tri.mean(axis=1)


def _segment_range(p0: np.ndarray, p1: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> tuple:
    """Cyrus-Beck: the parameter range [t_lo, t_hi] of segments ``p0 + t (p1 - p0)``, ``t`` in [0, 1], inside the
    convex region ``normals @ p <= offsets``. Shapes: p0, p1 (..., 2); normals (..., K, 2); offsets (..., K)."""
    d = p1 - p0
    num = offsets - np.einsum("...kj,...j->...k", normals, p0)
    den = np.einsum("...kj,...j->...k", normals, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    entering = np.where(den < 0, t, -np.inf)
    leaving = np.where(den > 0, t, np.inf)
    outside = (den == 0) & (num < 0)
    t_lo = np.maximum(0.0, entering.max(axis=-1))
    t_hi = np.minimum(1.0, leaving.min(axis=-1))
    t_hi = np.where(outside.any(axis=-1), t_lo, np.maximum(t_hi, t_lo))
    return t_lo, t_hi


def _boundary_term(p0: np.ndarray, p1: np.ndarray, t_lo: np.ndarray, t_hi: np.ndarray) -> np.ndarray:
    """Green's-theorem term ``(a × b) / 2`` of the clipped segments ``a = p(t_lo)``, ``b = p(t_hi)``."""
    d = p1 - p0
    a = p0 + t_lo[..., None] * d
    b = p0 + t_hi[..., None] * d
    return 0.5 * (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])


def clipped_areas(tri: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Areas of the 2-D triangles ``tri`` (F, 3, 2) inside the rectangle ``[lo, hi]`` (2,) each: exact, by
    Green's theorem over the triangle edges clipped to the rectangle and the rectangle edges clipped to the
    triangle."""
    u, v = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    signed = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    tri = np.where((signed < 0)[:, None, None], tri[:, ::-1], tri)  # counter-clockwise
    rect = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    rect_n = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    rect_d = np.array([-lo[1], hi[0], hi[1], -lo[0]])
    e0, e1 = tri, np.roll(tri, -1, axis=1)  # (F, 3, 2) triangle edges
    t_lo, t_hi = _segment_range(e0, e1, np.broadcast_to(rect_n, (*e0.shape[:2], 4, 2)),
                                np.broadcast_to(rect_d, e0.shape[:2] + (4,)))
    area = _boundary_term(e0, e1, t_lo, t_hi).sum(axis=1)
    edge = e1 - e0
    tri_n = np.stack([edge[..., 1], -edge[..., 0]], axis=-1)  # outward normals of a CCW triangle (F, 3, 2)
    tri_d = np.einsum("fkj,fkj->fk", tri_n, e0)
    r0 = np.broadcast_to(rect, (len(tri), 4, 2))
    r1 = np.broadcast_to(np.roll(rect, -1, axis=0), (len(tri), 4, 2))
    t_lo, t_hi = _segment_range(r0, r1, tri_n[:, None], tri_d[:, None])
    return area + _boundary_term(r0, r1, t_lo, t_hi).sum(axis=1)


def _planes(normals: np.ndarray, areas: np.ndarray, centroids: np.ndarray, opts: GraspCandidateOptions):
    """Plane groups: list of (unit normal, offset, face indices), largest direction clusters first."""
    cos_tol = math.cos(opts.angle_tol)
    unassigned = np.ones(len(normals), dtype=bool)
    order = np.argsort(-areas, kind="stable")
    planes = []
    for seed in order:
        if not unassigned[seed]:
            continue
        members = np.flatnonzero(unassigned & (normals @ normals[seed] >= cos_tol))
        unassigned[members] = False
        n = (normals[members] * areas[members, None]).sum(axis=0)
        n /= np.linalg.norm(n)
        offsets = centroids[members] @ n
        by_offset = np.argsort(offsets, kind="stable")
        cuts = np.flatnonzero(np.diff(offsets[by_offset]) > opts.plane_tol) + 1
        for group in np.split(members[by_offset], cuts):
            if areas[group].sum() >= opts.min_area:
                planes.append((n, float(np.average(centroids[group] @ n, weights=areas[group])), group))
    return planes


def _basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``n`` to a right-handed orthonormal basis."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def _stable_rests(part: Part, count: int = 32) -> tuple[np.ndarray, np.ndarray, int]:
    """The stable resting faces among the ``count`` largest hull faces (`uamp_drake.candidates.stable_faces`;
    a smooth part has thousands of tiny hull faces, on which it is not put down): outward normals (R, 3), plane
    offsets (R,), and the index in that list of the most stable one (lowest CoG height)."""
    largest = sorted(part.hull_faces, key=lambda f: -f.area)[:count]
    faces = stable_faces(SimpleNamespace(name=part.name, cog=part.cog, hull_vertices=part.hull_vertices,
                                         hull_faces=largest))
    if not faces:
        raise PartError(f"part {part.name!r} has no stable resting face")
    normals = np.array([f.normal for f in faces])
    offsets = np.einsum("ij,ij->i", normals, np.array([f.point for f in faces]))
    return normals, offsets, int(np.argmin(offsets - normals @ part.cog))


def grasp_candidates(part: Part, gripper: GripperModel = DEFAULT_GRIPPER,
                     options: GraspCandidateOptions | None = None) -> list[GraspCandidate]:
    """Ranked, deduplicated grasp candidates of ``part`` for ``gripper`` (best first; at most
    ``options.max_candidates``). Empty when the part has no pair of opposite faces the pads can hold."""
    opts = options or GraspCandidateOptions()
    tri, normals, areas, centroids = _faces(part)
    planes = _planes(normals, areas, centroids, opts)
    rests = _stable_rests(part)
    size = float(np.linalg.norm(part.extents))
    max_width = gripper.max_opening - 2.0 * opts.clearance
    cos_anti = math.cos(opts.angle_tol)
    pairs = []
    for i, (n1, _, g1) in enumerate(planes):
        for n2, _, g2 in planes[i + 1:]:
            if n1 @ n2 <= -cos_anti:
                pairs.append((min(areas[g1].sum(), areas[g2].sum()), n1, g1, n2, g2))
    pairs.sort(key=lambda p: -p[0])  # the largest opposite planes first; at most max_pairs are evaluated
    found: list[GraspCandidate] = []
    for _, n1, g1, n2, g2 in pairs[: opts.max_pairs]:
        n = n1 - n2
        n /= np.linalg.norm(n)
        top = float(np.average(centroids[g1] @ n, weights=areas[g1]))
        bottom = float(np.average(centroids[g2] @ n, weights=areas[g2]))
        if not 0.0 < top - bottom <= max_width:
            continue
        u, v = _basis(n)
        uv = np.stack([u, v], axis=1)
        uv1, uv2 = tri[g1].reshape(-1, 3) @ uv, tri[g2].reshape(-1, 3) @ uv
        lo = np.maximum(uv1.min(axis=0), uv2.min(axis=0))
        hi = np.minimum(uv1.max(axis=0), uv2.max(axis=0))
        if np.any(hi <= lo):
            continue
        centre = uv @ (0.5 * (lo + hi)) + 0.5 * (top + bottom) * n
        # Faces that can touch a pad: facing along ±n and, seen along n, within the pads' reach of the centre.
        reach = math.hypot(FINGER_LENGTH + abs(gripper.reach), gripper.half_width)
        radius = np.linalg.norm(tri - centroids[:, None], axis=2).max(axis=1)
        offset = (centroids - centre) @ uv
        near = np.flatnonzero((np.abs(normals @ n) >= cos_anti)
                              & (np.linalg.norm(offset, axis=1) <= reach + radius))
        for a in _approaches(u, v, hi - lo):
            cand = _evaluate(centre, a, n, part, tri[near], normals[near], gripper, opts, max_width, rests, size)
            if cand is not None:
                found.append(cand)
    return _dedup(found, opts)[: opts.max_candidates]


def _approaches(u: np.ndarray, v: np.ndarray, extent: np.ndarray) -> list[np.ndarray]:
    """Eight approach directions in the pad plane: along the overlap's longer side, its shorter side, and the two
    diagonals, each both ways (the longer side first)."""
    first, second = (u, v) if extent[0] >= extent[1] else (v, u)
    diag = [(first + second) / math.sqrt(2.0), (first - second) / math.sqrt(2.0)]
    return [d for base in (first, second, *diag) for d in (base, -base)]


def _evaluate(c: np.ndarray, a: np.ndarray, n: np.ndarray, part: Part, tri: np.ndarray, normals: np.ndarray,
              gripper: GripperModel, opts: GraspCandidateOptions, max_width: float,
              rests: tuple[np.ndarray, np.ndarray, int], size: float) -> GraspCandidate | None:
    """The candidate with tip ``c``, approach ``a`` and closing axis ``n`` (part frame), or None if it fails."""
    R = np.stack([a, n, np.cross(a, n)], axis=1)  # columns x_G, y_G, z_G in O
    local = (part.vertices - c) @ R
    x_min = max(gripper.x_min, gripper.reach - FINGER_LENGTH)
    lo, hi = np.array([x_min, -gripper.half_width]), np.array([gripper.reach, gripper.half_width])
    in_pads = ((local[:, 0] <= hi[0]) & (local[:, 0] >= lo[0]) & (np.abs(local[:, 2]) <= hi[1]))
    ny = normals @ n  # tri, normals: the faces facing along ±n near the pads (see grasp_candidates)
    f_local = (tri - c) @ R  # (K, 3, 3)
    f_area = clipped_areas(f_local[..., [0, 2]], lo, hi)
    touching = f_area > 0
    ys = np.concatenate([local[in_pads, 1], f_local[touching, :, 1].ravel()])
    if ys.size == 0:
        return None
    y_top, y_bottom = float(ys.max()), float(ys.min())
    width = y_top - y_bottom
    if width > max_width:
        return None
    palm = ((local[:, 0] < x_min) & (np.abs(local[:, 1] - 0.5 * (y_top + y_bottom)) <= PALM_HALF_Y)
            & (np.abs(local[:, 2]) <= PALM_HALF_Z))
    if np.any(palm):
        return None
    f_y = f_local[..., 1]
    pos = (ny > 0) & np.all(f_y >= y_top - opts.plane_tol, axis=1)
    neg = (ny < 0) & np.all(f_y <= y_bottom + opts.plane_tol, axis=1)
    area_pos, area_neg = float(f_area[pos].sum()), float(f_area[neg].sum())
    if min(area_pos, area_neg) < opts.min_area:
        return None
    c = c + n * (0.5 * (y_top + y_bottom))  # tip mid-way between the touching planes
    rest_n, rest_d, most_stable = rests
    half_open = 0.5 * width + gripper.pad_thickness
    corners = np.array([[x, y, z] for x in (x_min, gripper.reach) for y in (-half_open, half_open)
                        for z in (-gripper.half_width, gripper.half_width)]) @ R.T + c
    clear = np.all(corners @ rest_n.T <= rest_d - opts.table_clearance, axis=0)  # (R,) per resting face
    if not np.any(clear):
        return None
    X_OG = np.eye(4)
    X_OG[:3, :3], X_OG[:3, 3] = R, c
    lever = float(np.linalg.norm(np.cross(part.cog - c, n)))  # CoG distance from the closing axis
    score = min(area_pos, area_neg) / (1.0 + lever / size) * (2.0 if clear[most_stable] else 1.0)
    return GraspCandidate(X_OG, width, area_pos, area_neg, bool(clear[most_stable]), score)


def _canonical(X_OG: np.ndarray) -> np.ndarray:
    """The same grasp with y_G (and z_G) flipped if needed so that y_G's first significant component is positive
    (the half-turn about x_G that swaps the fingers)."""
    y = X_OG[:3, 1]
    k = int(np.argmax(np.abs(y) > 1e-9))
    if y[k] >= 0:
        return X_OG
    out = X_OG.copy()
    out[:3, 1:3] *= -1.0
    return out


def _dedup(found: list[GraspCandidate], opts: GraspCandidateOptions) -> list[GraspCandidate]:
    """Best first, dropping candidates equal to a kept one under the finger swap (same axes, tip within
    ``merge_distance``)."""
    kept: list[GraspCandidate] = []
    kept_X = np.empty((0, 4, 4))
    for cand in sorted(found, key=lambda g: -g.score):
        X = _canonical(cand.X_OG)
        same = (np.linalg.norm(kept_X[:, :3, 3] - X[:3, 3], axis=1) <= opts.merge_distance) & np.all(
            np.abs(kept_X[:, :3, :3] - X[:3, :3]) <= 1e-6, axis=(1, 2))
        if not same.any():
            kept.append(GraspCandidate(X, cand.width, cand.area_pos, cand.area_neg, cand.clear_on_most_stable,
                                       cand.score))
            kept_X = np.concatenate([kept_X, X[None]])
    return kept


def auto_grasps(part: Part, gripper: GripperModel = DEFAULT_GRIPPER,
                options: GraspCandidateOptions | None = None) -> dict[str, np.ndarray]:
    """The candidates as a grasp dictionary ``{"auto_<rank>": X_OG}`` (the form of `Part.grasps`)."""
    return {f"auto_{k}": g.X_OG for k, g in enumerate(grasp_candidates(part, gripper, options))}
