"""Geometric feasibility of planned actions against the part mesh, and the push stroke (world frame W, metres).

The action models (`uamp_drake.actions`) treat the part as a rigid hull between rigid pads; these checks catch
what they leave out and what the closed-loop station would get wrong: `grasp_pads_clear` (the open pads do not
enter the part on the approach), `push_tips_part` (a push would tip the part over instead of sliding it),
`resting_tipping_angle` (how far a placed part can tilt before it topples: places on narrow edges fall when the
pads open) and `push_travel` (a push stroke that starts clear of the part under the belief).
`points_inside_mesh` is the ray-parity test behind the pad check. Frames: W world, O part, G gripper tip (x_G
approach, y_G closing, z_G along the pads).
"""

from __future__ import annotations

import numpy as np

from uamp_drake.belief import PoseBelief, validate_pose
from uamp_drake.candidates import convex_hull_2d
from uamp_drake.gripper import DEFAULT_GRIPPER, GripperModel
from uamp_drake.part import Part

#: Minimum tipping angle [rad] of an executable place (`uamp_drake.systems.ik.make_reachability_validity`): a plate
#: standing on its 25 mm edge (about 0.09 rad) topples in simulation when the pads open; flat rests and rolled
#: cylinders are above.
MIN_PLACE_TIPPING_ANGLE = 0.2


def push_travel(part: Part, belief_W: PoseBelief, X_WG: np.ndarray, *,
                pusher_half_width: float = DEFAULT_GRIPPER.half_width,
                n_sigma: float = 4.0, clearance: float = 0.01, minimum: float = 0.02) -> float:
    """Stroke length (m) of a push ending at ``X_WG`` so that it starts clear of the part under ``belief_W``.

    The pushing face (``pusher_half_width`` ahead of G along the push direction z_G) must start behind the
    part's rearmost hull vertex (along z_G) at the belief mean, minus ``n_sigma`` standard deviations of that
    vertex's position along z_G (world-frame left perturbation, lever arm about the world origin), minus
    ``clearance``. At least ``minimum``.

    Parameters
    ----------
    belief_W
        `PoseBelief` of ``X_WO`` (frame "W") before the push.
    X_WG
        Planned end-of-push gripper pose (4,4, world).
    """
    if getattr(belief_W, "frame", "W") != "W":
        raise ValueError(f"push_travel needs a world belief (frame 'W'), got frame {belief_W.frame!r}")
    # pydrake is imported here, not at the top: this core module loads without Drake. The end pose is projected
    # onto SO(3) as the push system executing the stroke projects it (`uamp_drake.systems.ik.as_transform`).
    from pydrake.math import RigidTransform, RotationMatrix

    X_WG = validate_pose(X_WG, "X_WG", error=ValueError)
    X_WG = RigidTransform(RotationMatrix.ProjectToRotationMatrix(X_WG[:3, :3]), X_WG[:3, 3]).GetAsMatrix4()
    d = X_WG[:3, 2]
    if abs(d[2]) > 1e-3:
        raise ValueError("a push direction z_G must be horizontal")
    X = np.asarray(belief_W.mean, dtype=float)
    p_W = np.asarray(part.hull_vertices, dtype=float) @ X[:3, :3].T + X[:3, 3]
    s = p_W @ d
    J = np.concatenate([np.broadcast_to(d, p_W.shape), np.cross(p_W, d)], axis=1)  # d(d·p) = d·ρ + (p×d)·φ
    sigma = np.sqrt(np.clip(np.einsum("ni,ij,nj->n", J, np.asarray(belief_W.cov, dtype=float), J), 0.0, None))
    rear = float(np.min(s - n_sigma * sigma))
    face_end = float(X_WG[:3, 3] @ d) + pusher_half_width
    return max(face_end - rear + clearance, minimum)


def points_inside_mesh(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(P,) bool: which ``points`` (P,3) lie inside the closed triangle mesh (ray-parity test, vectorised).

    Rays go along a fixed skewed direction (no axis-aligned degeneracies with flat part faces).
    """
    vertices = np.asarray(vertices, dtype=float)
    points = np.asarray(points, dtype=float)
    inside = np.zeros(len(points), dtype=bool)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    candidates = np.flatnonzero(np.all((points >= lo) & (points <= hi), axis=1))  # outside the box: outside
    if len(candidates) == 0:
        return inside
    tri = vertices[np.asarray(faces, dtype=int)]  # (F,3,3)
    d = np.array([0.1233, 0.2147, 0.9690])
    d /= np.linalg.norm(d)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(d, e2)  # (F,3)
    a = np.einsum("fi,fi->f", e1, h)
    ok = np.abs(a) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, a, 1.0), 0.0)
    s = points[candidates][:, None, :] - tri[None, :, 0]  # (P,F,3)
    u = np.einsum("pfi,fi->pf", s, h) * inv
    q = np.cross(s, e1[None])
    v = (q @ d) * inv
    t = np.einsum("pfi,fi->pf", q, e2) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    inside[candidates] = (hit.sum(axis=1) % 2) == 1
    return inside


def grasp_pads_clear(part: Part, X_WO: np.ndarray, X_WG: np.ndarray, *, opening: float = 0.04,
                     approach: float = 0.08, gripper: GripperModel = DEFAULT_GRIPPER,
                     n: tuple[int, int, int] = (12, 2, 4)) -> bool:
    """Whether the open pads can approach ``X_WG`` along x_G (from ``approach`` m back) without entering the part.

    The volume swept by both pads (the ``gripper``'s physical pads: ``physical_pad_length`` along x_G,
    ``pad_thickness`` along y_G, ``pad_width`` along z_G; inner faces at ±``opening``) is sampled on an ``n`` grid
    and tested against the part mesh at ``X_WO``. A tilted grasp whose lower pad cuts through a plate beside the
    grasped wall fails here (the grasp model would then squeeze the plate instead of the wall).
    """
    length, thick, width = gripper.physical_pad_length, gripper.pad_thickness, gripper.pad_width
    xs = np.linspace(-length - approach, 0.0, n[0])
    ys = np.linspace(opening, opening + thick, n[1])
    zs = np.linspace(-width / 2, width / 2, n[2])
    g = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    p_G = np.vstack([g, g * [1.0, -1.0, 1.0]])
    X_OG = np.linalg.inv(np.asarray(X_WO, dtype=float)) @ np.asarray(X_WG, dtype=float)
    p_O = p_G @ X_OG[:3, :3].T + X_OG[:3, 3]
    return not bool(np.any(points_inside_mesh(part.vertices, part.faces, p_O)))


def push_tips_part(part: Part, X_WO: np.ndarray, X_WG: np.ndarray, *, mu: float = 2 / 3,
                   gripper: GripperModel = DEFAULT_GRIPPER, pad_clearance: float = 0.002, safety: float = 1.5,
                   support_z: float = 0.0) -> bool:
    """Whether a push ending at ``X_WG`` (push direction z_G) would tip the part resting at ``X_WO`` over.

    Quasi-static: the sliding part resists with friction ``mu · m g`` at the support (Drake's combined μ of the
    part's 0.5 and the table's 1.0); the pusher acts at most ``h = min(part height, pad_clearance + pad length)``
    above the support (the executed pads, ``gripper.physical_pad_length`` long, end ``pad_clearance`` above the
    table). The part tips about the leading
    edge of its support polygon when ``safety · mu · h`` reaches the horizontal distance ``lead`` from the CoG to
    that edge along the push. ``safety`` > 1 keeps a margin for what the quasi-static balance leaves out (the
    part accelerated from rest, a contact force off the pads' centre): a plate standing on its 25 mm edge with
    ``lead`` = 20.0009 mm against ``mu · h`` = 20 mm passed without it and turned over in simulation. (The
    planner's push model assumes the part slides.)
    """
    if not safety >= 1.0:
        raise ValueError(f"safety must be a factor >= 1, got {safety}")
    d = np.asarray(X_WG, float)[:3, 2]
    p_W = np.asarray(part.hull_vertices, float) @ X_WO[:3, :3].T + X_WO[:3, 3]
    c_W = X_WO[:3, :3] @ np.asarray(part.cog, float) + X_WO[:3, 3]
    base = p_W[p_W[:, 2] <= support_z + 1e-3]
    if len(base) == 0:
        return True
    lead = float(np.max((base - c_W) @ d))
    height = min(float(p_W[:, 2].max()) - support_z, pad_clearance + gripper.physical_pad_length)
    return safety * mu * height >= lead


def resting_tipping_angle(part: Part, X_WO: np.ndarray, *, tol: float = 1e-3) -> float:
    """Angle [rad] the part resting at ``X_WO`` (world, lowest point on its support) must tilt to topple.

    ``atan(margin / height)``: ``margin`` is the distance from the CoG's vertical projection to the nearest edge of
    the support polygon (hull vertices within ``tol`` metres of the lowest one), ``height`` the CoG height above
    that support. 0 when the CoG projects outside (or onto the edge of) the support polygon. For a part symmetric
    about its x axis (``part.symmetric_x``) lying with x_O horizontal, edges parallel to x_O are ignored: tipping
    over them is a roll about the symmetry axis onto the next facet, not a topple.
    """
    X_WO = validate_pose(X_WO, "X_WO", error=ValueError)
    p = np.asarray(part.hull_vertices, dtype=float) @ X_WO[:3, :3].T + X_WO[:3, 3]
    cog = X_WO[:3, :3] @ np.asarray(part.cog, dtype=float) + X_WO[:3, 3]
    z0 = p[:, 2].min()
    support = p[p[:, 2] <= z0 + tol, :2]
    idx = convex_hull_2d(support)
    if len(idx) < 3:
        return 0.0
    poly = support[idx]
    edges = np.roll(poly, -1, axis=0) - poly
    normal = np.c_[edges[:, 1], -edges[:, 0]] / np.linalg.norm(edges, axis=1, keepdims=True)  # outward (CCW)
    margins = np.einsum("ij,ij->i", poly - cog[:2], normal)
    axis = X_WO[:3, 0]
    if getattr(part, "symmetric_x", False) and abs(axis[2]) < 1e-6:
        # a round part lying on its side: tipping about an edge parallel to its own x axis is a roll onto the
        # next facet of the (faceted) cylinder, which leaves the part in an equivalent rest; only tipping over
        # the ends counts
        a = axis[:2] / np.linalg.norm(axis[:2])
        along = np.abs(edges @ a) / np.linalg.norm(edges, axis=1)
        if np.any(along < 1 - 1e-6):
            margins = margins[along < 1 - 1e-6]
    margin = float(np.min(margins))
    return float(np.arctan2(max(margin, 0.0), max(cog[2] - z0, 1e-9)))
