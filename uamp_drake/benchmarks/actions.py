"""``uamp bench actions``: time Place / Grasp / Push belief updates per part (issue 3, evidence 4).

For each part the scene is fixed and simple: the part rests on its largest convex-hull face on the table
(z = 0), the gripper is top-down (x_G down). Place releases it 2 cm above the table tilted by 0.1 rad; Grasp
closes along world y at the CoG, tip at half the part height; Push moves along world +x and ends 5 mm into the
part. Beliefs: σ = 1 mm in x, y and 0.05 rad in yaw (world). Reported: median wall time over ``--repeats`` of one
update with 100 particles and in linearised mode, plus the failing particle fraction (a failing action is still
timed: the planner pays for it too).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from uamp_drake import se3
from uamp_drake.actions.grasp import grasp_update
from uamp_drake.actions.place import place_update
from uamp_drake.actions.push import push_update
from uamp_drake.belief import PoseBelief

#: Top-down gripper: x_G = −z_W (approach), y_G = +y_W (closing), z_G = +x_W (pad width / push direction).
R_TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def resting_pose(part) -> np.ndarray:
    """``X_WO`` of the part lying on its largest hull face, CoG above the world origin."""
    face = max(part.hull_faces, key=lambda f: f.area)
    n = np.asarray(face.normal, dtype=float)
    axis = np.cross(n, [0.0, 0.0, -1.0])
    s, c = np.linalg.norm(axis), float(np.dot(n, [0.0, 0.0, -1.0]))
    rot = np.eye(3) if s < 1e-12 else se3.so3_exp(axis / s * np.arctan2(s, c))
    if s < 1e-12 and c < 0:
        rot = se3.rot_x(np.pi)
    p = part.hull_vertices @ rot.T
    cog = rot @ part.cog
    return se3.make_pose(rot, np.array([-cog[0], -cog[1], -p[:, 2].min()]))


def scenes(part) -> dict[str, tuple]:
    """``{action: (update, belief_GO, X_WG, kwargs)}`` for one part."""
    X_WO = resting_pose(part)
    world = se3.make_pose(None, np.zeros(3))
    height = float((part.hull_vertices @ X_WO[:3, :3].T)[:, 2].max() + X_WO[2, 3])
    xmin = float((part.hull_vertices @ X_WO[:3, :3].T)[:, 0].min() + X_WO[0, 3])
    cov_w = np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.05**2])
    out = {}
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([0.0, 0.0, 0.5 * height]))
    out["grasp"] = (grasp_update, PoseBelief(X_WO, cov_w, "W"), X_WG, {})
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([xmin + 0.005 - 0.0085, 0.0, min(0.5 * height, 0.002)]))
    out["push"] = (push_update, PoseBelief(X_WO, cov_w, "W"), X_WG, {})
    tilt = se3.make_pose(se3.rot_x(0.1), np.array([0.0, 0.0, 0.02]))
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([0.0, 0.0, height + 0.02]))
    cov_place = np.diag([1e-6, 1e-6, 1e-6, 0.02**2, 0.02**2, 0.05**2])
    out["place"] = (place_update, PoseBelief(tilt @ X_WO, cov_place, "W"), X_WG, {"support_z": 0.0})
    del world
    return {
        k: (f, b.transformed(se3.inverse(g), "G"), g, kw) for k, (f, b, g, kw) in out.items()
    }


def time_part(part, repeats: int, seed: int = 0) -> dict[str, float]:
    """Median milliseconds per update and failure fractions for one part."""
    row: dict[str, float] = {}
    rng = np.random.default_rng(seed)
    for action, (update, belief, X_WG, kwargs) in scenes(part).items():
        for mode, key in (("particles", f"{action}_ms"), ("linear", f"{action}_linear_ms")):
            times, result = [], None
            for _ in range(repeats):
                t0 = time.perf_counter()
                result = update(part, belief, X_WG, mode=mode, n_particles=100, rng=rng, **kwargs)
                times.append(time.perf_counter() - t0)
            row[key] = 1e3 * float(np.median(times))
            if mode == "particles":
                row[f"{action}_failed"] = result.failure_fraction
    return row


def _run(args: argparse.Namespace) -> int:
    from uamp_drake.parts import PART_NAMES, get_part

    sets = {"built-in": {name: get_part(name) for name in PART_NAMES}}
    if args.cad is not None:
        from uamp_drake.part import load_wrs_parts

        sets["cad"] = load_wrs_parts(Path(args.cad))
    results: dict[str, dict[str, float]] = {}
    for label, parts in sets.items():
        for name, part in parts.items():
            key = name if label == "built-in" else f"cad:{name}"
            results[key] = time_part(part, args.repeats) | {"vertices": len(part.vertices)}
    if args.json:
        print(json.dumps(results, indent=1))
        return 0
    cols = ["place_ms", "grasp_ms", "push_ms", "place_linear_ms", "grasp_linear_ms", "push_linear_ms"]
    print(f"{'part':24s} {'V':>6s} " + " ".join(f"{c:>15s}" for c in cols) + "  failed(pl/gr/pu)")
    for key, row in results.items():
        fails = "/".join(f"{row[f'{a}_failed']:.2f}" for a in ("place", "grasp", "push"))
        print(f"{key:24s} {row['vertices']:6d} " + " ".join(f"{row[c]:15.2f}" for c in cols) + f"  {fails}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("actions", help="time Place/Grasp/Push updates per part")
    parser.add_argument("--cad", type=str, default=None, help="WRS2020 CAD folder (e.g. ../shared/wrs2020)")
    parser.add_argument("--json", action="store_true", help="print {part: {place_ms, ...}} as JSON")
    parser.add_argument("--repeats", type=int, default=7, help="repeats per figure (median)")
    parser.set_defaults(func=_run)
