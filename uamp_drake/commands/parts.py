"""``uamp parts``: list the built-in parts (or the real CAD of a WRS-style folder) with their properties."""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

from uamp_drake import argtypes as args_
from uamp_drake.part import Part, PartError
from uamp_drake.part_options import add_part_arguments, part_from_args


def part_summary(part: Part) -> dict:
    """JSON-ready properties of a part (SI units, part frame)."""
    return {
        "name": part.name,
        "extents_m": [float(v) for v in part.extents],
        "volume_m3": float(part.volume),
        "mass_kg": float(part.mass),
        "cog_m": [float(v) for v in part.cog],
        "n_hull_faces": len(part.hull_faces),
        "n_hull_vertices": len(part.hull_vertices),
        "n_vertices": len(part.vertices),
        "n_grasps": len(part.grasps),
        "n_subframes": len(part.subframes),
        "symmetric_x": part.symmetric_x,
    }


def format_table(rows: list[dict]) -> str:
    """A fixed-width table in display units (mm, cm³, g)."""
    head = (f"{'name':<15} {'extents mm (x y z)':>22} {'vol cm3':>8} {'mass g':>8} "
            f"{'CoG mm (x y z)':>24} {'hull faces':>10} {'sym_x':>5} {'grasps':>6}")
    lines = [head, "-" * len(head)]
    for r in rows:
        ext = " ".join(f"{v * 1e3:6.1f}" for v in r["extents_m"])
        cog = " ".join(f"{v * 1e3:7.2f}" for v in r["cog_m"])
        lines.append(f"{r['name']:<15} {ext:>22} {r['volume_m3'] * 1e6:8.3f} {r['mass_kg'] * 1e3:8.1f} "
                     f"{cog:>24} {r['n_hull_faces']:>10} {str(r['symmetric_x']):>5} {r['n_grasps']:>6}")
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    if args.mesh is not None:
        if args.cad is not None:
            raise PartError("--cad and --mesh are exclusive: list a CAD folder or one mesh")
        parts = [part_from_args(args, builtin=None)]
    elif args.cad is not None:
        from uamp_drake.part import load_wrs_parts

        with warnings.catch_warnings():
            if args.json:
                warnings.simplefilter("ignore")  # keep stdout parseable; repairs are reported in text mode
            parts = list(load_wrs_parts(Path(args.cad)).values())
    else:
        from uamp_drake.parts import PART_NAMES, get_part

        parts = [get_part(n) for n in PART_NAMES]
    rows = [part_summary(p) for p in parts]
    print(json.dumps(rows, indent=2) if args.json else format_table(rows))
    if args.export is not None:
        from uamp_drake.parts import default_export_dir, export_part_models

        out_dir = Path(args.export) if args.export else default_export_dir()
        for p in parts:
            path = export_part_models(p, out_dir)
            if not args.json:
                print(f"wrote {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("parts", help="list the built-in parts (extents, volume, mass, CoG, hull)")
    parser.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    parser.add_argument("--cad", metavar="DIR", default=None, type=args_.directory,
                        help="list the real CAD of a WRS2020-style folder (parts_list.yaml, meshes/, "
                             "object_metadata/) instead of the built-in parts")
    add_part_arguments(parser, default_part=None)
    parser.add_argument("--export", metavar="DIR", nargs="?", const="", default=None,
                        help="also write OBJ+SDF models into DIR (default: parts/ in the user cache, "
                             "$UAMP_CACHE_DIR or ~/.cache/uamp_drake)")
    parser.set_defaults(func=_run)

