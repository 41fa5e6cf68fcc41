"""Candidate actions of the planner (paper §III-E, ALGORITHMS.md §6.3).

Every function returns gripper poses ``X_WG`` (4x4, world frame, metres) for one action kind, computed from the
mean of the current belief. The planner wraps them in :class:`uamp_drake.planner.Action`.

Frames: ``X_GO`` is the object pose in the gripper tip frame G (while grasped), ``X_WO`` the object pose in the
world (when released). The gripper tip frame has x = approach axis, y = closing direction, z = along the pads.

Deliberate differences from the reference (ALGORITHMS.md §10):

* Touch turns a direction inside the touched vertex's normal cone (the mean of its faces' normals, as
  :func:`uamp_drake.actions.touch.touch_candidates` does) down, so the vertex is the lowest point at the mean, and
  puts it on the support plane ``support_z`` (the reference's ground top sits 6 mm above it). The directions are
  computed once per part, and the rotation is about the part's CoG.
* The 4σ push margin uses the full lever arm of the contact edge's end points in the world, not only the yaw
  variance times the edge length (the reference ignores the distance to the world origin).
* Random subsets (touch vertices, push edges) are uniform over subsets and come from the caller's generator.
* A place pose's closing axis counts as horizontal within :data:`PLACE_HORIZONTAL_TOL` (0.02), not 1e-3: the
  test is made at the noisy belief mean and would otherwise drop the end faces of round parts at random.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uamp_drake import se3

EPS = 1e-9
"""Geometric tolerance for degenerate directions and strict inside tests [m]."""
HORIZONTAL_TOL = 1e-3
"""Largest |z| component of a unit axis that still counts as horizontal (closing axis, push direction)."""
PLACE_HORIZONTAL_TOL = 0.02
"""Largest |z| component of the closing axis of a place pose (≈1.1°). Levelling a face tilts the gripper by the
angle between the face normal and the plane normal to the closing axis *at the belief mean*; a 100-particle mean
carries ~3 mrad of noise, so the reference's 1e-3 randomly rejects the end faces of round parts (observed
|y_z| = 0–6 mrad for bearing, bearing_spacer, idler_pin, shaft, end_cap), while faces that genuinely turn the
closing axis are at ≥ 0.03 (ALGORITHMS.md §6.3 uses 1e-3; deliberate difference, docs/TABLE1.md)."""


@dataclass(frozen=True)
class StableFace:
    """A convex-hull face on which the part rests stably.

    Attributes
    ----------
    normal : (3,) outward unit normal in the object frame O.
    point : (3,) a point of the face in O [m] (used to put the face on the support).
    index : index into ``part.hull_faces``.
    """

    normal: np.ndarray
    point: np.ndarray
    index: int


# --------------------------------------------------------------------------------------------------------------
# small geometry helpers
# --------------------------------------------------------------------------------------------------------------


def convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Indices of the 2-D convex hull of ``points (N, 2)`` in counter-clockwise order (monotone chain).

    Collinear points on the hull boundary are dropped. Returns fewer than 3 indices for degenerate input.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"convex_hull_2d expects (N, 2) points, got shape {pts.shape}")
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    if len(order) < 3:
        return order

    def cross(o: int, a: int, b: int) -> float:
        return float(
            (pts[a, 0] - pts[o, 0]) * (pts[b, 1] - pts[o, 1])
            - (pts[a, 1] - pts[o, 1]) * (pts[b, 0] - pts[o, 0])
        )

    lower: list[int] = []
    for i in order:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], i) <= EPS * EPS:
            lower.pop()
        lower.append(int(i))
    upper: list[int] = []
    for i in order[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], i) <= EPS * EPS:
            upper.pop()
        upper.append(int(i))
    return np.array(lower[:-1] + upper[:-1], dtype=int)


def strictly_inside_convex(polygon: np.ndarray, point: np.ndarray, margin: float = EPS) -> bool:
    """True when ``point (2,)`` lies inside the CCW convex ``polygon (K, 2)`` by more than ``margin`` [m]."""
    if len(polygon) < 3:
        return False
    edges = np.roll(polygon, -1, axis=0) - polygon
    lengths = np.linalg.norm(edges, axis=1)
    rel = point[None, :] - polygon
    dist = (edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]) / np.maximum(lengths, EPS)
    return bool(np.all(dist > margin))


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation (3, 3) about the unit ``axis`` by ``angle`` radians (scalar fast path)."""
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return c * np.eye(3) + s * k + (1.0 - c) * np.outer(axis, axis)


def rotation_to_down(v: np.ndarray) -> np.ndarray:
    """Rotation ``R (3, 3)`` taking the world direction ``v`` to -z, about a horizontal axis (A(v) of §6.3)."""
    vx, vy, vz = np.asarray(v, dtype=float)
    norm = np.sqrt(vx * vx + vy * vy + vz * vz)
    if not norm > EPS:
        raise ValueError("rotation_to_down needs a non-zero direction")
    horizontal = np.hypot(vx, vy) / norm
    # v × (-z) = (-v_y, v_x, 0)
    axis = np.array([-vy, vx, 0.0]) / np.hypot(vx, vy) if horizontal > EPS else np.array([1.0, 0.0, 0.0])
    return _axis_angle(axis, float(np.arctan2(horizontal, -vz / norm)))


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = p
    return X


def random_subset(n: int, k: int | None, rng: np.random.Generator) -> np.ndarray:
    """Sorted indices of a uniform random ``k``-subset of ``range(n)`` (all of them, no draw, if ``k`` is None or
    ``n <= k``)."""
    if k is None or n <= k:
        return np.arange(n)
    return np.sort(rng.choice(n, size=k, replace=False))


def closing_axis_horizontal(X_WG: np.ndarray, tol: float = HORIZONTAL_TOL) -> bool:
    """True when the gripper's closing axis y_G is horizontal in the world (|y_z| <= ``tol``, default 1e-3)."""
    return abs(float(X_WG[2, 1])) <= tol


# --------------------------------------------------------------------------------------------------------------
# per-part precomputation
# --------------------------------------------------------------------------------------------------------------


def stable_faces(part) -> list[StableFace]:
    """Convex-hull faces of ``part`` on which it rests stably (CoG projects strictly inside the face).

    The test is done in the face plane: the CoG ``part.cog`` projected along the outward normal must lie inside
    the 2-D hull of the face's vertices by more than 1e-9 m. Face normals are recomputed from the vertices'
    outward orientation (away from the CoG) so that the test does not depend on the offset convention.
    """
    verts = np.asarray(part.hull_vertices, dtype=float)
    cog = np.asarray(part.cog, dtype=float)
    faces: list[StableFace] = []
    for index, face in enumerate(part.hull_faces):
        n = np.asarray(face.normal, dtype=float)
        n = n / np.linalg.norm(n)
        fv = verts[np.asarray(face.vertex_indices, dtype=int)]
        if float(np.dot(fv[0] - cog, n)) <= 0.0:
            raise ValueError(f"{part.name}: hull face {index} normal does not point away from the CoG")
        # orthonormal basis (u, w) of the face plane
        helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(n, helper)
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        pts2 = np.stack([(fv - fv[0]) @ u, (fv - fv[0]) @ w], axis=1)
        hull = pts2[convex_hull_2d(pts2)]
        c2 = np.array([np.dot(cog - fv[0], u), np.dot(cog - fv[0], w)])
        if strictly_inside_convex(hull, c2):
            faces.append(StableFace(normal=n, point=fv[0].copy(), index=index))
    return faces


# --------------------------------------------------------------------------------------------------------------
# candidates while grasped (belief X_GO)
# --------------------------------------------------------------------------------------------------------------


def place_poses(
    faces: list[StableFace], X_GO: np.ndarray, X_WG: np.ndarray, *, support_z: float = 0.0
) -> list[tuple[int, np.ndarray]]:
    """Gripper release poses placing the held part on each stable face (§6.3 step 1).

    The gripper is tilted (about a horizontal world axis) so that the face normal points down, then yawed so that
    its approach axis projects onto world -x, and lowered so that the face lies on ``z = support_z``. Faces for which
    the closing axis would not be horizontal (within :data:`PLACE_HORIZONTAL_TOL`) are skipped.

    Returns
    -------
    list of (face index, X_WG (4, 4)).
    """
    R_WO = X_WG[:3, :3] @ X_GO[:3, :3]
    out: list[tuple[int, np.ndarray]] = []
    for face in faces:
        R = rotation_to_down(R_WO @ face.normal) @ X_WG[:3, :3]
        x_axis = R[:, 0]
        if np.hypot(x_axis[0], x_axis[1]) > EPS:
            R = _rot_z(np.arctan2(x_axis[1], -x_axis[0])) @ R
        X_new = _pose(R, X_WG[:3, 3])
        if not closing_axis_horizontal(X_new, PLACE_HORIZONTAL_TOL):
            continue
        p_W = X_new @ X_GO @ np.append(face.point, 1.0)
        X_new[2, 3] += support_z - p_W[2]
        out.append((face.index, X_new))
    return out


def vertex_down_directions(part) -> np.ndarray:
    """(K, 3) unit directions (object frame), one per hull vertex, inside the vertex's normal cone.

    The normalised mean of the outward normals of the hull faces meeting at a vertex; turning it to -z makes the
    vertex the lowest point of the hull. Zero rows for vertices on no face.
    """
    verts = np.asarray(part.hull_vertices, dtype=float)
    acc = np.zeros((len(verts), 3))
    for face in part.hull_faces:
        acc[np.asarray(face.vertex_indices, dtype=int)] += np.asarray(face.normal, dtype=float)
    norm = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, norm, out=np.zeros_like(acc), where=norm > EPS)


def touch_poses(
    part, directions: np.ndarray, X_GO: np.ndarray, X_WG: np.ndarray, rng: np.random.Generator, *,
    support_z: float = 0.0, n_candidates: int = 10,
) -> list[tuple[int, np.ndarray]]:
    """Gripper poses touching the support with one hull vertex of the held part each (§6.3 step 2).

    For each vertex of a random subset of ``n_candidates`` hull vertices, the gripper is rotated about the part's
    CoG (at the mean) so that ``directions[v]`` points down, then moved vertically so that the vertex is on
    ``z = support_z``.

    Returns
    -------
    list of (hull vertex index, X_WG (4, 4)).
    """
    verts = np.asarray(part.hull_vertices, dtype=float)
    usable = np.flatnonzero(np.linalg.norm(directions, axis=1) > 0.5)
    X_WO = X_WG @ X_GO
    p_Wc = X_WO[:3, :3] @ np.asarray(part.cog, dtype=float) + X_WO[:3, 3]
    out: list[tuple[int, np.ndarray]] = []
    for i in usable[random_subset(len(usable), n_candidates, rng)]:
        R = rotation_to_down(X_WO[:3, :3] @ directions[i])
        X_new = _pose(R @ X_WG[:3, :3], R @ (X_WG[:3, 3] - p_Wc) + p_Wc)
        p_Wv = (X_new @ X_GO)[:3, :3] @ verts[i] + (X_new @ X_GO)[:3, 3]
        X_new[2, 3] += support_z - p_Wv[2]
        out.append((int(i), X_new))
    return out


def look_poses(
    part, X_GO: np.ndarray, X_WG: np.ndarray, looked_point: np.ndarray, *, n_rolls: int = 4
) -> list[tuple[int, np.ndarray]]:
    """Gripper poses showing the held part to the camera at ``n_rolls`` rolls about the approach axis (§6.3 step 3).

    Roll k rotates the gripper by k·2π/n_rolls about its own x axis; the pose is translated so that the part's CoG is
    at ``looked_point`` (world, metres).

    Returns
    -------
    list of (roll index, X_WG (4, 4)).
    """
    cog_G = X_GO[:3, :3] @ np.asarray(part.cog, dtype=float) + X_GO[:3, 3]
    out: list[tuple[int, np.ndarray]] = []
    for k in range(n_rolls):
        R = X_WG[:3, :3] @ se3.rotation_about_axis(np.array([1.0, 0.0, 0.0]), np.asarray(2 * np.pi * k / n_rolls))
        out.append((k, _pose(R, np.asarray(looked_point, dtype=float) - R @ cog_G)))
    return out


# --------------------------------------------------------------------------------------------------------------
# candidates while released (belief X_WO)
# --------------------------------------------------------------------------------------------------------------


_ROLL_PI = np.diag([1.0, -1.0, -1.0])
"""Rotation by π about the approach axis x_G: it swaps the two pads and maps the gripper onto itself."""


def roll_duplicate_grasps(grasps: dict[str, np.ndarray], tol: float = 1e-9) -> frozenset[str]:
    """Names of grasps equal to an earlier grasp turned by π about the approach axis.

    The flat-pad gripper is symmetric under that turn (pads at ±y_G, pad width centred on z_G), so such a grasp
    has the same physical outcome as the earlier one; only the gripper frame's labels differ. The first of each
    pair in the part's grasp order is kept. Poses ``X_OG`` compare within ``tol`` [m] and ``tol`` (rotation).
    """
    kept: list[np.ndarray] = []
    duplicates: set[str] = set()
    for name, X_OG in grasps.items():
        X = np.asarray(X_OG, dtype=float)
        turned = X[:3, :3] @ _ROLL_PI
        if any(np.allclose(K[:3, 3], X[:3, 3], rtol=0.0, atol=tol)
               and np.allclose(K[:3, :3], turned, rtol=0.0, atol=tol) for K in kept):
            duplicates.add(name)
        else:
            kept.append(X)
    return frozenset(duplicates)


def grasp_poses(part, X_WO: np.ndarray, *, skip: frozenset[str] = frozenset()) -> list[tuple[str, np.ndarray]]:
    """Gripper poses ``X_WO · X_OG`` for the part's grasps whose closing axis is horizontal (§6.3 step 4).

    ``skip`` names grasps to leave out (e.g. :func:`roll_duplicate_grasps`).

    Returns
    -------
    list of (grasp name, X_WG (4, 4)), in the part's grasp order.
    """
    out: list[tuple[str, np.ndarray]] = []
    for name, X_OG in part.grasps.items():
        if name in skip:
            continue
        X_WG = X_WO @ np.asarray(X_OG, dtype=float)
        if closing_axis_horizontal(X_WG):
            out.append((name, X_WG))
    return out


def push_poses(
    part, X_WO: np.ndarray, cov_W: np.ndarray, rng: np.random.Generator, *, support_z: float = 0.0,
    pusher_half_width: float, n_candidates: int | None = 10, n_sigma: float = 4.0,
) -> list[tuple[int, np.ndarray]]:
    """End-of-push gripper poses along edges of the part's projected hull (§6.3 step 5).

    Only edges onto which the projected CoG falls are used (from a random subset of ``n_candidates`` edges; every
    edge for None). The pusher (the closed fingers' side face, at ``z_G = +pusher_half_width``) ends ``n_sigma``
    standard deviations of the edge's position inside the nominal edge. The gripper points down (x_G = -z_W) and
    pushes along z_G = -ν, where ν is the edge's outward normal.

    Parameters
    ----------
    cov_W : (6, 6) covariance of the world-frame left perturbation of ``X_WO``.
    pusher_half_width : half the finger width [m] (distance from G to the pushing face along z_G).
    """
    verts = np.asarray(part.hull_vertices, dtype=float)
    p_W = verts @ X_WO[:3, :3].T + X_WO[:3, 3]
    hull = p_W[convex_hull_2d(p_W[:, :2]), :2]
    c_W = X_WO[:3, :3] @ np.asarray(part.cog, dtype=float) + X_WO[:3, 3]
    c2 = c_W[:2]
    out: list[tuple[int, np.ndarray]] = []
    n = len(hull)
    if n < 3:
        return out
    for i in random_subset(n, n_candidates, rng):
        h_i, h_j = hull[i], hull[(i + 1) % n]
        length = float(np.linalg.norm(h_j - h_i))
        if not length > EPS:
            continue
        e = (h_j - h_i) / length
        if not (-EPS <= e @ (c2 - h_i) and e @ (c2 - h_j) <= EPS):
            continue
        nu = np.array([e[1], -e[0]])
        nu3 = np.append(nu, 0.0)
        # variance of the edge's position along nu at both end points: d(nu·p) = nu·rho + (p × nu)·phi
        variances = []
        for h in (h_i, h_j):
            J = np.concatenate([nu3, np.cross(np.append(h, c_W[2]), nu3)])
            variances.append(float(J @ cov_W @ J))
        sigma = n_sigma * np.sqrt(max(max(variances), 0.0))
        p_xy = (nu @ h_i - sigma + pusher_half_width) * nu + (e @ c2) * e
        yaw = np.arctan2(e[0], -e[1])
        R = _rot_z(yaw) @ se3.rotation_about_axis(np.array([0.0, 1.0, 0.0]), np.asarray(np.pi / 2))
        out.append((int(i), _pose(R, np.array([p_xy[0], p_xy[1], support_z]))))
    return out
