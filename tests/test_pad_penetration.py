"""Independent check of the grasp and push outcomes: the pads (the closed-finger pusher) do not enter the part.

For every built-in part (and every real-CAD part when ``../shared/wrs2020`` exists), random yaw up to ±1 rad about
the planner's candidate poses, the predicted particle poses are checked against the **full** part mesh: the pad
boxes are placed where the prediction puts them (grasp: the pad planes through the predicted contacts, symmetric
about the gripper centre; push: the closed fingers' face at z_G = +pad_width/2 at the end of the push), and the
deepest point of mesh ∩ box beyond the pad's contact face is computed exactly here, by clipping (mesh vertices in
the box, mesh edges through the box's faces, box edges through the mesh's triangles, box corners inside the mesh
by their winding number), with no code of the action models. It must stay below 0.1 mm, and the contact faces
must touch the part (within 0.1 mm).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

from uamp_drake import candidates, se3
from uamp_drake.actions import _geometry as geo
from uamp_drake.actions.grasp import NO_CONSISTENT_CONTACT, UNSTABLE, grasp_poses
from uamp_drake.actions.push import push_poses
from uamp_drake.belief import PoseBelief
from uamp_drake.benchmarks.actions import resting_pose, scenes
from uamp_drake.gripper import GripperModel
from uamp_drake.part import Part, load_wrs_parts
from uamp_drake.parts import PART_NAMES, get_part

PENETRATION_MAX = 1e-4  # m
#: The real CAD (``../shared/wrs2020`` next to the repository, as in the other tests; ``UAMP_WRS2020`` overrides).
CAD = Path(os.environ.get("UAMP_WRS2020", Path(__file__).resolve().parents[1].parent / "shared" / "wrs2020"))
GRIPPER = GripperModel()
SIGMA_YAW = 0.1  # rad: the particles turn by up to ~0.3 rad before an edge lies flat


def box_depth(V: np.ndarray, F: np.ndarray, lo: np.ndarray, hi: np.ndarray, axis: int, face: float,
              sign: float) -> float:
    """Deepest point of (solid mesh ``V (n, 3)``, ``F (m, 3)``) ∩ box ``[lo, hi]`` (axis-aligned, same frame),
    measured as ``sign · (face − p[axis])`` from the box's contact face; -inf if they do not meet.

    The depth is linear, so its maximum over mesh ∩ box is at a vertex of that set: a mesh vertex in the box, a
    mesh edge through a box face, a box edge through a mesh triangle, or a box corner inside the mesh. Of the
    corners, those on the back face (deepest) are tested: a shallower corner inside the mesh with no deeper
    vertex would need the surface to cross the box, which the other candidates see."""
    pad = 1e-12
    tri = V[F]
    keep = np.all(tri.max(axis=1) >= lo - pad, axis=1) & np.all(tri.min(axis=1) <= hi + pad, axis=1)
    tri = tri[keep]
    cand = [V[np.all((V >= lo - pad) & (V <= hi + pad), axis=1)]]
    corners = np.array([[(lo, hi)[(i >> k) & 1][k] for k in range(3)] for i in range(8)])
    if len(tri):
        a, b = np.concatenate([tri[:, 0], tri[:, 1], tri[:, 2]]), np.concatenate([tri[:, 1], tri[:, 2], tri[:, 0]])
        for k in range(3):
            for value in (lo[k], hi[k]):
                da, db = a[:, k] - value, b[:, k] - value
                cross = (da * db < 0.0)
                t = da[cross] / (da[cross] - db[cross])
                p = a[cross] + t[:, None] * (b[cross] - a[cross])
                cand.append(p[np.all((p >= lo - pad) & (p <= hi + pad), axis=1)])
        for k in range(3):  # box edges along axis k
            starts = corners[corners[:, k] == lo[k]]
            d = np.zeros(3)
            d[k] = hi[k] - lo[k]
            e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
            for s in starts:
                h = np.cross(d, e2)
                det = np.einsum("ij,ij->i", e1, h)
                ok = np.abs(det) > 1e-300
                inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
                sv = s - tri[:, 0]
                u = np.einsum("ij,ij->i", sv, h) * inv
                q = np.cross(sv, e1)
                v = (q @ d) * inv
                t = np.einsum("ij,ij->i", e2, q) * inv
                hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)
                cand.append(s + t[hit, None] * d)
    back = corners[np.argsort(sign * (face - corners[:, axis]))[4:]]
    cand.append(back[winding_numbers(back, V[F]) > 0.5])
    pts = np.concatenate(cand)
    return float(np.max(sign * (face - pts[:, axis]))) if len(pts) else -np.inf


def winding_numbers(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Generalised winding numbers ``(k,)`` of ``points (k, 3)`` w.r.t. the triangles ``tri (m, 3, 3)``
    (Van Oosterom–Strackee solid angles): 1 inside a closed outward mesh, 0 outside."""
    out = np.empty(len(points))
    for i, p in enumerate(points):
        a, b, c = tri[:, 0] - p, tri[:, 1] - p, tri[:, 2] - p
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
               + np.einsum("ij,ij->i", c, a) * lb)
        out[i] = np.sum(np.arctan2(num, den)) / (2.0 * np.pi)
    return out


def grasp_depths(V_G: np.ndarray, F: np.ndarray, y_pads: tuple[float, float], size: float
                 ) -> tuple[float, float]:
    """(penetration, gap) of the pads at ``y_G = y_pads`` (left < right) into the mesh ``V_G`` (gripper frame)."""
    hw, th, x_lo = GRIPPER.half_width, GRIPPER.pad_thickness, GRIPPER.reach - size
    y_l, y_r = y_pads
    pen, gap = -np.inf, -np.inf
    for face, sign in ((y_l, 1.0), (y_r, -1.0)):
        y_lo, y_hi = (face - th, face) if sign > 0 else (face, face + th)
        pen = max(pen, box_depth(V_G, F, np.array([x_lo, y_lo, -hw]), np.array([GRIPPER.reach, y_hi, hw]), 1, face,
                                 sign))
        # touching: material within the tolerance in front of the face
        y_lo, y_hi = (face - th, face + PENETRATION_MAX) if sign > 0 else (face - PENETRATION_MAX, face + th)
        touch = box_depth(V_G, F, np.array([x_lo, y_lo, -hw]), np.array([GRIPPER.reach, y_hi, hw]), 1,
                          face + sign * PENETRATION_MAX, sign)
        gap = max(gap, 0.0 if touch > 0.0 else np.inf)
    return pen, gap


def push_depths(V_G: np.ndarray, F: np.ndarray, size: float) -> tuple[float, float]:
    """(penetration, gap) of the closed fingers' face (z_G = +pad_width/2, |y_G| <= pad_thickness) into the mesh."""
    hw, th = GRIPPER.half_width, GRIPPER.pad_thickness
    lo, hi = np.array([GRIPPER.reach - size, -th, -hw]), np.array([GRIPPER.reach, th, hw])
    pen = box_depth(V_G, F, lo, hi, 2, hw, 1.0)
    touch = box_depth(V_G, F, lo, hi + np.array([0.0, 0.0, PENETRATION_MAX]), 2, hw + PENETRATION_MAX, 1.0)
    return pen, (0.0 if touch > 0.0 else np.inf)


def _parts() -> list[tuple[str, Part]]:
    out = [(name, get_part(name)) for name in PART_NAMES]
    if CAD.is_dir():
        out += [(f"cad:{name}", part) for name, part in load_wrs_parts(CAD).items()]
    return out


def _final_contacts(rounds, n: int) -> np.ndarray:
    """(n, 2, 3) object-frame contacts t1, t3 of each particle's last round."""
    out = np.zeros((n, 2, 3))
    for rnd in rounds:
        out[rnd.rows] = rnd.contacts.points[:, [0, 2]]
    return out


def _yawed(X_WO: np.ndarray, cog: np.ndarray, yaw: float) -> np.ndarray:
    """``X_WO`` turned by ``yaw`` about the vertical through the part's CoG."""
    c_W = X_WO[:3, :3] @ cog + X_WO[:3, 3]
    R = se3.rot_z(yaw)
    return se3.make_pose(R @ X_WO[:3, :3], R @ (X_WO[:3, 3] - c_W) + c_W)


def _particles(X_WO: np.ndarray, X_WG: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """``X_GO (n, 4, 4)`` around ``X_WO``: σ 1 mm horizontally and :data:`SIGMA_YAW` in yaw (world)."""
    belief = PoseBelief(X_WO, np.diag([1e-6, 1e-6, 1e-12, 1e-12, 1e-12, SIGMA_YAW**2]), "W")
    return se3.inverse(X_WG) @ belief.sample(n, rng)


@pytest.mark.parametrize("action", ["grasp", "push"])
def test_pads_do_not_enter_the_part(action):
    rng = np.random.default_rng(20)
    checked, worst = 0, []
    for name, part in _parts():
        geom = geo.part_geometry(part)
        tol = geo.Tolerances.for_size(geom.size)
        V, F = np.asarray(part.vertices), np.asarray(part.faces)
        X_WO = _yawed(resting_pose(part)[0], geom.cog, rng.uniform(-1.0, 1.0))
        if action == "grasp":
            poses = [X for _, X in candidates.grasp_poses(part, X_WO)]
        else:
            cov = np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, SIGMA_YAW**2])
            poses = [X for _, X in candidates.push_poses(part, X_WO, cov, rng, pusher_half_width=GRIPPER.half_width,
                                                        n_candidates=None)]
        for i in rng.permutation(len(poses))[:3]:
            X_WG = poses[i]
            X_GO = _particles(X_WO, X_WG, rng, 8)
            if action == "grasp":
                out, reasons, rounds = grasp_poses(geom, X_WG, X_GO, GRIPPER, tol)
                if rounds is None:
                    continue
                contacts = _final_contacts(rounds, len(X_GO))
            else:
                out, reasons, _ = push_poses(geom, X_WG, X_GO, GRIPPER, tol)
            for k in np.flatnonzero(reasons == ""):
                V_G = V @ out[k, :3, :3].T + out[k, :3, 3]
                if action == "grasp":
                    y = np.sort((contacts[k] @ out[k, :3, :3].T + out[k, :3, 3])[:, 1])
                    pen, gap = grasp_depths(V_G, F, (y[0], y[1]), geom.size)
                else:
                    pen, gap = push_depths(V_G, F, geom.size)
                checked += 1
                if pen > PENETRATION_MAX or gap > 0.0:
                    worst.append((name, int(i), int(k), pen, gap))
    assert checked > 100
    assert not worst, worst[:10]


def _box(extents: tuple[float, float, float]) -> Part:
    return Part.from_mesh(trimesh.creation.box(extents), units="m", name="box", grasps={}, symmetric_x=False)


def _held_clear(part: Part, out: np.ndarray, reasons: np.ndarray, rounds) -> list[tuple[int, float, float]]:
    """(particle, penetration, gap) of the valid grasped particles whose pads enter or miss the part."""
    contacts = _final_contacts(rounds, len(out))
    V, F = np.asarray(part.vertices), np.asarray(part.faces)
    size = geo.part_geometry(part).size
    bad = []
    for k in np.flatnonzero(reasons == ""):
        y = np.sort((contacts[k] @ out[k, :3, :3].T + out[k, :3, 3])[:, 1])
        pen, gap = grasp_depths(V @ out[k, :3, :3].T + out[k, :3, 3], F, (y[0], y[1]), size)
        if pen > PENETRATION_MAX or gap > 0.0:
            bad.append((int(k), pen, gap))
    return bad


@pytest.mark.parametrize(("extents", "yaw"), [((0.04, 0.03, 0.02), 0.64), ((0.04, 0.03, 0.02), 0.7),
                                              ((0.04, 0.03, 0.02), 1.0), ((0.02, 0.06, 0.02), 0.31),
                                              ((0.02, 0.06, 0.02), 0.5)])
def test_issue_boxes_give_a_consistent_grasp_or_the_named_failure(extents, yaw):
    # Issue 20: gripper pointing down, tip at z = 15 mm, box at (3, 4, 10) mm and the yaw: the rigid cut used to
    # turn by ~90° until the pad strip's own edges lay flat on the pads (box material reaching 6 mm past them).
    part = _box(extents)
    geom = geo.part_geometry(part)
    X_WG = se3.make_pose(se3.rot_y(np.pi / 2), np.array([0.0, 0.0, 0.015]))
    X_WO = se3.make_pose(se3.rot_z(yaw), np.array([0.003, 0.004, 0.010]))
    X_GO = (se3.inverse(X_WG) @ X_WO)[None]
    out, reasons, rounds = grasp_poses(geom, X_WG, X_GO, GRIPPER, geo.Tolerances.for_size(geom.size))
    assert reasons[0] in ("", NO_CONSISTENT_CONTACT, UNSTABLE)
    assert not _held_clear(part, out, reasons, rounds)
    if reasons[0] == "":  # held: the box's faces on the pads, squared to the closing axis
        R_W = (X_WG @ out[0])[:3, :3]
        assert min(abs(R_W[1, 0]), abs(R_W[1, 1])) < 1e-9


def test_motor_bench_scene_grasp_is_consistent():
    # Issue 20: at the bench scene's mean pose with σ_yaw 0.03 rad, 38 of 40 particles had a pad 1.6–24 mm inside
    # the motor.
    part = get_part("motor")
    geom = geo.part_geometry(part)
    _, belief, X_WG, _ = scenes(part)["grasp"]
    cov = belief.transformed(X_WG, "W").cov.copy()
    cov[5, 5] = 0.03**2
    X_GO = PoseBelief(belief.transformed(X_WG, "W").mean, cov, "W").transformed(se3.inverse(X_WG), "G").sample(
        40, np.random.default_rng(0))
    out, reasons, rounds = grasp_poses(geom, X_WG, X_GO, GRIPPER, geo.Tolerances.for_size(geom.size))
    assert set(reasons) <= {"", NO_CONSISTENT_CONTACT, UNSTABLE}
    assert np.count_nonzero(reasons == "") >= 30
    assert not _held_clear(part, out, reasons, rounds)


@pytest.mark.parametrize("action", ["grasp", "push"])
def test_linear_mode_chains_the_rounds(action):
    # The 40 × 30 box at 0.7 rad yaw takes two rounds (a turn to the box's first edge flat on the pads or the face,
    # then a new cut): the linearised mode predicts the settled pose, and its covariance is the finite-difference
    # Jacobian of the settled outcome (contacts fixed) applied to the belief.
    from uamp_drake.actions.grasp import grasp_update
    from uamp_drake.actions.push import push_update

    part = _box((0.04, 0.03, 0.02))
    geom = geo.part_geometry(part)
    tol = geo.Tolerances.for_size(geom.size)
    X_WO = se3.make_pose(se3.rot_z(0.7), np.array([0.003, 0.004, 0.010]))
    if action == "grasp":
        X_WG = se3.make_pose(se3.rot_y(np.pi / 2), np.array([0.0, 0.0, 0.015]))
        poses, update = grasp_poses, grasp_update
    else:  # pointing down, pushing along +x_W until the face is 9 mm past the box centre, in line with it
        R = se3.rotation_about_axis(np.array([0.0, 1.0, 0.0]), np.asarray(np.pi / 2))
        X_WG = se3.make_pose(R, np.array([0.012 - GRIPPER.half_width, 0.004, 0.001]))  # tip 1 mm above the table
        poses, update = push_poses, push_update
    X_GO = se3.inverse(X_WG) @ X_WO
    out, reasons, rounds = poses(geom, X_WG, X_GO[None], GRIPPER, tol, on_balance="fail")
    assert reasons[0] == "" and len(rounds) == 2
    # Push: a part lying on the table (no spread in height, roll or pitch: x_G is vertical, so about x_G is yaw).
    sigma = np.array([1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3] if action == "grasp" else [0, 1e-4, 1e-4, 1e-3, 0, 0])
    lin = update(part, PoseBelief(X_GO, np.diag(sigma**2), "G"), X_WG, mode="linear")
    np.testing.assert_allclose(lin.belief.mean, out[0], rtol=0, atol=1e-12)
    h = 1e-7
    xi = h * np.eye(6)[sigma > 0]
    moved, moved_reasons, _ = poses(geom, X_WG, se3.exp(xi) @ X_GO, GRIPPER, tol, on_balance="fail")
    assert not any(moved_reasons)
    jac = np.zeros((6, 6))
    jac[:, sigma > 0] = se3.log(moved @ se3.inverse(out[0])).T / h
    np.testing.assert_allclose(lin.belief.cov, jac @ np.diag(sigma**2) @ jac.T, rtol=1e-4, atol=1e-14)
