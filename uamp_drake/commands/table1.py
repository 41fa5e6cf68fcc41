"""``uamp table1``: reproduce the paper's Table I (13 parts × 3 action sets × 0–3 actions) and Fig. 4."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from uamp_drake import argtypes as args_
from uamp_drake.part import PartError
from uamp_drake.planner import DEFAULT_MAX_EVALUATIONS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "table1", help="reproduce Table I (and a Fig. 4 box plot) beside the paper's values",
        description="Best remaining uncertainty after 0..3 actions for each part and action set, from the "
                    "Table I initial grasp. Cells that differ qualitatively from the paper get a reason in the JSON.",
    )
    parser.add_argument("--cad", default=None, type=args_.directory,
                        help="WRS2020 folder with real CAD (default: built-in parts)")
    parser.add_argument("--seeds", type=args_.integer(1), default=1, help="number of seeds (0..K-1); mean and spread")
    parser.add_argument("--parts", nargs="+", default=None, help="subset of parts (default: all 13)")
    parser.add_argument("--depth", type=args_.integer(0), default=3, help="maximum number of actions (default 3)")
    parser.add_argument("--processes", type=args_.integer(1), default=None,
                        help="worker processes (default min(2, cpus))")
    args_.add_max_evaluations(parser, DEFAULT_MAX_EVALUATIONS)
    parser.add_argument("--no-collision-check", action="store_true",
                        help="do not reject gripper poses penetrating the table")
    parser.add_argument("--json", dest="json_path", default=None, metavar="FILE", help="write the JSON report")
    parser.add_argument("--plot", default=None, metavar="FILE.png", help="write a Fig. 4-style box plot")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from uamp_drake.experiments.table1 import PART_ORDER, aggregate, format_table, plot_fig4, run_table1

    parts = tuple(args.parts) if args.parts else PART_ORDER
    unknown = [p for p in parts if p not in PART_ORDER]
    if unknown:
        raise PartError(f"unknown part(s) {', '.join(unknown)} in --parts; Table I parts: {', '.join(PART_ORDER)}")
    seeds = list(range(args.seeds))
    t0 = time.perf_counter()
    with tqdm(total=len(parts) * len(seeds), desc="table1", unit="part", file=sys.stderr) as bar:
        def progress(r) -> None:
            bar.set_postfix_str(f"{r.part} seed {r.seed} {r.wall_time_s:.1f}s")
            bar.update(1)

        results = run_table1(cad=args.cad, seeds=seeds, parts=parts, depth=args.depth,
                             processes=args.processes, collision_check=not args.no_collision_check,
                             progress=progress, max_evaluations=args.max_evaluations)
    wall = time.perf_counter() - t0
    report = aggregate(results, wall, seeds)
    print(format_table(report))
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(report, indent=2))
        print(f"wrote {args.json_path}", file=sys.stderr)
    if args.plot:
        plot_fig4(report, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    print(f"table1: wall time {wall:.1f} s", file=sys.stderr)
    return 0
