"""``uamp bench grasps``: automatic grasp candidates (`uamp_drake.grasp_candidates`) on meshes of 5,000 vertices
and more (target: at most 1 s for 5,000 vertices).

The meshes: a 2,500-section cylinder (5,002 vertices: thousands of narrow side strips), an L-bracket subdivided to
2.5 mm edges (4,873 vertices: flat faces split into small triangles) and a five-times subdivided icosphere (10,242
vertices, no flat face at all: no candidate). Figures are
medians in milliseconds of wall time, or with ``--cpu`` of process CPU time.
"""

from __future__ import annotations

import argparse
import json

import trimesh

from uamp_drake.benchmarks._timing import median_cpu_ms, median_ms
from uamp_drake.grasp_candidates import grasp_candidates
from uamp_drake.part import Part

TARGET_MS = 1000.0


def _bracket(max_edge: float) -> trimesh.Trimesh:
    base = trimesh.creation.box((0.06, 0.04, 0.005))
    base.apply_translation((0.03, 0.02, 0.0025))
    wall = trimesh.creation.box((0.005, 0.04, 0.04))
    wall.apply_translation((0.0025, 0.02, 0.02))
    solid = trimesh.boolean.union([base, wall])
    vertices, faces = trimesh.remesh.subdivide_to_size(solid.vertices, solid.faces, max_edge)
    return trimesh.Trimesh(vertices, faces)


def meshes() -> dict[str, trimesh.Trimesh]:
    """The benchmark meshes (metres)."""
    return {
        "cylinder_2500": trimesh.creation.cylinder(radius=0.01, height=0.04, sections=2500),
        "bracket_fine": _bracket(0.0025),
        "icosphere_5": trimesh.creation.icosphere(subdivisions=5, radius=0.02),
    }


def run(repeats: int = 5, cpu: bool = False) -> list[dict]:
    """One row per mesh: vertex count, number of candidates, median time [ms]."""
    rows = []
    for name, mesh in meshes().items():
        part = Part(mesh, name=name)
        n = len(grasp_candidates(part))
        timer = median_cpu_ms if cpu else median_ms
        ms = timer(lambda part=part: grasp_candidates(part), repeats=repeats, warmup=1)
        rows.append({"mesh": name, "vertices": len(part.vertices), "candidates": n, "ms": ms,
                     "within_target": bool(ms <= TARGET_MS)})
    return rows


def _main(args: argparse.Namespace) -> int:
    rows = run(args.repeats, cpu=args.cpu)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'mesh':<16} {'vertices':>8} {'candidates':>10} {'ms':>8}")
    for r in rows:
        flag = "" if r["within_target"] else "  * over the 1 s target"
        print(f"{r['mesh']:<16} {r['vertices']:>8} {r['candidates']:>10} {r['ms']:>8.0f}{flag}")
    print(f"{sum(r['within_target'] for r in rows)} of {len(rows)} within {TARGET_MS:.0f} ms "
          f"(median of {args.repeats}{', CPU time' if args.cpu else ''}; vertex count range "
          f"{min(r['vertices'] for r in rows)}-{max(r['vertices'] for r in rows)})")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("grasps", help="time the automatic grasp candidates on ~5,000-vertex meshes")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per mesh (median)")
    parser.add_argument("--cpu", action="store_true", help="median process CPU time instead of wall time")
    parser.add_argument("--json", action="store_true", help="print rows as JSON")
    parser.set_defaults(func=_main)
