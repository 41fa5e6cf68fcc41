"""``uamp bench actions``: time Place / Grasp / Push belief updates per part (issue 3, evidence 4).

For each part the scene is fixed, valid and representative of what the planner asks:

* the part rests on its **most stable** hull face (largest tipping angle atan(margin / CoG height)) on the table
  (z = 0), the CoG above the world origin; the gripper is top-down (x_G down);
* Place releases it 2 cm above the table, tilted about world x by min(0.1 rad, half its tipping angle) — a tall
  part on a narrow face (the motor) would otherwise topple onto another face, which the model rightly flags as
  "Unstable after placing";
* Grasp closes along world y at the CoG, tip at half the part's height;
* Push is the planner's push candidate (:func:`uamp_drake.candidates.push_poses`: an edge of the projected hull
  that the CoG projects onto, ending 4σ inside it) on the longest such edge. A fixed push depth (e.g. 5 mm past
  the nearest point) cannot square a long edge turned by the yaw noise, and a short edge far from the CoG (the
  base's 12 mm end) lets particles turned by more than ~0.08 rad swing round to a long side; the model rightly
  flags both as "gripper does not reach the object".

Beliefs: σ = 1 mm in x, y and 0.05 rad in yaw (world); place adds 1 mm in z and 0.02 rad in roll/pitch. Reported:
median wall time over ``--repeats`` of one update with 100 particles and in linearised mode (``*_ms``; also the
median process CPU time, ``*_cpu_ms``, summed over the threads), plus the failing particle fraction (a failing
action is still timed: the planner pays for it too) and ``threads``, how many threads a 100-particle batch kernel
ran on (:func:`uamp_drake.actions._parallel.row_chunks`; ``--threads 1`` times the serial kernels).

Target (issue 3): each particle-mode update at most 1/5 of the authors' C++ time for the same mesh. The issue gives
that time at two meshes per action (:data:`CPP_MS`); between them it is interpolated linearly in the vertex count,
and below the smaller mesh it is the smaller mesh's time (:func:`target_ms`). Each row also carries
``{action}_target_ms``, and the table marks the updates over it. The target is wall time on the authors' machine:
on a slower CPU the same code misses more cells, so the table's header names the CPU.

The machine's speed drifts from minute to minute: ``--runs K`` takes each figure as the median over K rounds through
all the parts, and ``--compare FILE.json`` prints, per action, the geometric mean ratio of the particle-mode times to
an earlier ``--json`` output and the cells more than 10 % slower or faster (:func:`comparison`).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numba
import numpy as np
from scipy.spatial import ConvexHull

from uamp_drake import argtypes as args_
from uamp_drake import se3
from uamp_drake.actions import _allocator as allocator
from uamp_drake.actions._parallel import row_chunks
from uamp_drake.actions.grasp import grasp_update
from uamp_drake.actions.place import place_update
from uamp_drake.actions.push import push_update
from uamp_drake.belief import PoseBelief
from uamp_drake.candidates import convex_hull_2d, push_poses, stable_faces
from uamp_drake.errors import UampError
from uamp_drake.gripper import GripperModel
from uamp_drake.part import load_wrs_parts
from uamp_drake.parts import PART_NAMES, get_part

#: The authors' C++ time per update with 100 particles [ms] at two meshes, ``{action: ((vertices, ms), ...)}``
#: (issue 3: place shaft 2.9 to motor 42, grasp shaft 4.4 to motor 83, push idler pin 3.1 to motor 69).
CPP_MS = {
    "place": ((174, 2.9), (4934, 42.0)),
    "grasp": ((174, 4.4), (4934, 83.0)),
    "push": ((180, 3.1), (4934, 69.0)),
}
#: The target is this fraction of the C++ time.
TARGET_FRACTION = 0.2


def target_ms(action: str, vertices: int) -> float:
    """Target wall time [ms] of a 100-particle ``action`` update of a mesh of ``vertices`` vertices: 1/5 of the
    C++ time, interpolated linearly in the vertex count between the two meshes of :data:`CPP_MS` (and clamped to
    their range)."""
    if action not in CPP_MS:
        raise ValueError(f"no target for action {action!r}; known: {sorted(CPP_MS)}")
    (v0, t0), (v1, t1) = CPP_MS[action]
    v = min(max(float(vertices), v0), v1)
    return TARGET_FRACTION * (t0 + (v - v0) / (v1 - v0) * (t1 - t0))


def cpu_name(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU's model name, family / model numbers and clock (Linux ``/proc/cpuinfo``; else
    :func:`platform.processor`), for the figures' header: a VM's model name alone ("AMD EPYC") does not tell its CPU
    generation."""
    try:
        info = dict(line.split(":", 1) for line in cpuinfo.read_text().splitlines() if ":" in line)
        info = {k.strip(): v.strip() for k, v in info.items()}
    except OSError:
        info = {}
    name = info.get("model name") or platform.processor() or "unknown CPU"
    if "cpu family" in info and "model" in info:
        name += f" (family {info['cpu family']}, model {info['model']})"
    return f"{name} at {float(info['cpu MHz']):.0f} MHz" if "cpu MHz" in info else name


#: Top-down gripper: x_G = −z_W (approach), y_G = +y_W (closing), z_G = +x_W (pad width / push direction).
R_TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def _down_rotation(normal: np.ndarray) -> np.ndarray:
    """Rotation taking the object-frame direction ``normal`` to −z_W."""
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    axis = np.cross(n, [0.0, 0.0, -1.0])
    s, c = np.linalg.norm(axis), float(np.dot(n, [0.0, 0.0, -1.0]))
    if s < 1e-12:
        return np.eye(3) if c > 0 else se3.rot_x(np.pi)
    return se3.so3_exp(axis / s * np.arctan2(s, c))


def tipping_angle(part, normal: np.ndarray) -> float:
    """Tilt [rad] at which the part resting on the hull face of outward ``normal`` topples over its nearest edge."""
    rot = _down_rotation(normal)
    p = part.hull_vertices @ rot.T
    c = rot @ part.cog
    on = p[p[:, 2] <= p[:, 2].min() + 1e-6 * np.ptp(p)]
    if len(on) < 3:
        return 0.0
    try:
        eq = ConvexHull(on[:, :2]).equations
    except Exception:  # degenerate face
        return 0.0
    margin = float(np.min(-(eq[:, :2] @ c[:2] + eq[:, 2])))
    return float(np.arctan2(max(margin, 0.0), c[2] - p[:, 2].min()))


def resting_pose(part) -> tuple[np.ndarray, float]:
    """``X_WO`` of the part on its most stable hull face, CoG above the world origin, and that face's tipping
    angle [rad]."""
    normals = [f.normal for f in stable_faces(part)] or [max(part.hull_faces, key=lambda f: f.area).normal]
    angles = [tipping_angle(part, n) for n in normals]
    best = int(np.argmax(angles))
    rot = _down_rotation(normals[best])
    p = part.hull_vertices @ rot.T
    cog = rot @ part.cog
    return se3.make_pose(rot, np.array([-cog[0], -cog[1], -p[:, 2].min()])), angles[best]


def scenes(part) -> dict[str, tuple]:
    """``{action: (update, belief_GO, X_WG, kwargs)}`` for one part."""
    X_WO, tip = resting_pose(part)
    p_W = part.hull_vertices @ X_WO[:3, :3].T + X_WO[:3, 3]
    height = float(p_W[:, 2].max())
    cov_w = np.diag([1e-6, 1e-6, 0.0, 0.0, 0.0, 0.05**2])
    out = {}
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([0.0, 0.0, 0.5 * height]))
    out["grasp"] = (grasp_update, PoseBelief(X_WO, cov_w, "W"), X_WG, {})
    pushes = push_poses(part, X_WO, cov_w, np.random.default_rng(0), pusher_half_width=GripperModel().half_width,
                        n_candidates=64)
    if pushes:  # the candidate on the longest edge: a short edge far from the CoG turns away under yaw noise
        hull = p_W[convex_hull_2d(p_W[:, :2]), :2]
        lengths = [np.linalg.norm(hull[(i + 1) % len(hull)] - hull[i]) for i, _ in pushes]
        X_WG = pushes[int(np.argmax(lengths))][1]
    else:  # no edge with the CoG over it: push 5 mm past the nearest point
        x_end = float(p_W[:, 0].min()) + 0.005 - GripperModel().half_width
        X_WG = se3.make_pose(R_TOP_DOWN, np.array([x_end, 0.0, 0.0]))
    out["push"] = (push_update, PoseBelief(X_WO, cov_w, "W"), X_WG, {})
    tilt = se3.make_pose(se3.rot_x(min(0.1, 0.5 * tip)), np.array([0.0, 0.0, 0.02]))
    X_WG = se3.make_pose(R_TOP_DOWN, np.array([0.0, 0.0, height + 0.02]))
    cov_place = np.diag([1e-6, 1e-6, 1e-6, 0.02**2, 0.02**2, 0.05**2])
    out["place"] = (place_update, PoseBelief(tilt @ X_WO, cov_place, "W"), X_WG, {"support_z": 0.0})
    return {
        k: (f, b.transformed(se3.inverse(g), "G"), g, kw) for k, (f, b, g, kw) in out.items()
    }


def time_part(part, repeats: int, seed: int = 0) -> dict[str, float]:
    """Median milliseconds per update and failure fractions for one part."""
    row: dict[str, float] = {}
    rng = np.random.default_rng(seed)
    for action, (update, belief, X_WG, kwargs) in scenes(part).items():
        for mode, key in (("particles", f"{action}_ms"), ("linear", f"{action}_linear_ms")):
            times, cpu, result = [], [], None
            for _ in range(repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                result = update(part, belief, X_WG, mode=mode, n_particles=100, rng=rng, **kwargs)
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            row[key] = 1e3 * float(np.median(times))
            row[key.replace("_ms", "_cpu_ms")] = 1e3 * float(np.median(cpu))
            if mode == "particles":
                row[f"{action}_failed"] = result.failure_fraction
        row[f"{action}_target_ms"] = target_ms(action, len(part.vertices))
    return row


def measure(parts: dict[str, object], repeats: int, runs: int = 1) -> dict[str, dict[str, float]]:
    """``{key: row}`` of :func:`time_part` for ``parts`` (``{key: part}``), per figure the median over ``runs``
    rounds through all the parts (so that a slow phase of the machine touches every part alike)."""
    if repeats < 1 or runs < 1:
        raise ValueError(f"repeats and runs must be >= 1, got {repeats} and {runs}")
    rounds = [{key: time_part(part, repeats) for key, part in parts.items()} for _ in range(runs)]
    return {key: {field: float(np.median([r[key][field] for r in rounds])) for field in rounds[0][key]}
            for key in parts}


def comparison(results: dict[str, dict[str, float]], reference: dict[str, dict[str, float]]) -> list[str]:
    """Lines comparing the particle-mode times of ``results`` with a ``reference`` of the same form (an earlier
    ``--json`` output): per action, the geometric mean of the ratios over the cells in both, and the cells more than
    10 % slower or faster."""
    lines = []
    for action in CPP_MS:
        key = f"{action}_ms"
        ratios = {part: row[key] / reference[part][key] for part, row in results.items()
                  if key in reference.get(part, {}) and reference[part][key] > 0}
        if not ratios:
            continue
        geomean = float(np.exp(np.mean(np.log(list(ratios.values())))))
        slower = ", ".join(f"{p} {r:.2f}" for p, r in ratios.items() if r > 1.1) or "none"
        faster = ", ".join(f"{p} {r:.2f}" for p, r in ratios.items() if r < 1 / 1.1) or "none"
        lines.append(f"{action}: time / reference, geometric mean {geomean:.3f} over {len(ratios)} cells; "
                     f"> 1.1: {slower}; < 1/1.1: {faster}")
    return lines or ["no cell in common with the reference"]


def _load_reference(path: str) -> dict[str, dict[str, float]]:
    try:
        reference = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise UampError(f"--compare {path}: cannot read a bench JSON ({err})") from None
    if not isinstance(reference, dict) or not all(isinstance(row, dict) for row in reference.values()):
        raise UampError(f"--compare {path}: not the output of `uamp bench actions --json` ({{part: {{...}}}})")
    return reference


def _run(args: argparse.Namespace) -> int:
    names = PART_NAMES if args.parts is None else args.parts
    unknown = sorted(set(names) - set(PART_NAMES))
    if unknown:
        raise UampError(f"unknown part(s) {', '.join(unknown)}; known: {', '.join(PART_NAMES)}")
    reference = _load_reference(args.compare) if args.compare is not None else None
    parts = {name: get_part(name) for name in names}
    if args.cad is not None:
        parts |= {f"cad:{k}": v for k, v in load_wrs_parts(Path(args.cad)).items() if k in names}
    if args.threads is not None:
        numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    threads = row_chunks(100)
    results = {key: row | {"vertices": len(parts[key].vertices), "threads": threads}
               for key, row in measure(parts, args.repeats, args.runs).items()}
    if args.json:
        print(json.dumps(results, indent=1))
        return 0
    heap = "freed heap kept (glibc thresholds fixed)" if allocator.applied else "allocator defaults"
    print(f"{cpu_name()}; batch kernels on {threads} thread(s); {heap}")
    cols = ["place_ms", "grasp_ms", "push_ms", "place_linear_ms", "grasp_linear_ms", "push_linear_ms"]
    print(f"{'part':24s} {'V':>6s} " + " ".join(f"{c:>15s}" for c in cols) + "  failed(pl/gr/pu)")
    met = 0
    for key, row in results.items():
        fails = "/".join(f"{row[f'{a}_failed']:.2f}" for a in CPP_MS)
        cells = []
        for c in cols:
            targeted = c.removesuffix("_ms") in CPP_MS  # a particle-mode column
            over = targeted and row[c] > row[c.replace("_ms", "_target_ms")]
            met += targeted and not over
            cells.append(f"{row[c]:14.2f}" + ("*" if over else " "))
        print(f"{key:24s} {row['vertices']:6d} " + " ".join(cells) + f"  {fails}")
    print(f"{met} of {len(CPP_MS) * len(results)} particle-mode updates within the target (1/5 of the authors' C++ "
          "time, interpolated in the vertex count); * marks those over it")
    if reference is not None:
        print(f"against {args.compare}:")
        for line in comparison(results, reference):
            print(f"  {line}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("actions", help="time Place/Grasp/Push updates per part")
    parser.add_argument("--cad", type=args_.directory, default=None,
                        help="WRS2020 CAD folder (e.g. ../shared/wrs2020)")
    parser.add_argument("--json", action="store_true", help="print {part: {place_ms, ...}} as JSON")
    parser.add_argument("--parts", nargs="+", default=None, metavar="NAME",
                        help="only these parts (default: all 13; with --cad, their CAD meshes too)")
    parser.add_argument("--repeats", type=args_.integer(1), default=7, help="repeats per figure (median)")
    parser.add_argument("--runs", type=args_.integer(1), default=1,
                        help="rounds through all the parts; each figure is the median over the rounds")
    parser.add_argument("--compare", type=str, default=None, metavar="FILE.json",
                        help="compare the particle-mode times with an earlier --json output")
    parser.add_argument("--threads", type=args_.integer(1), default=None,
                        help="threads for the batch kernels (default: numba's, at most the usable CPUs)")
    parser.set_defaults(func=_run)
