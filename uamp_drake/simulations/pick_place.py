"""``uamp simulate pick-place``: paper §VI, remove the uncertainty, then pick the part and place it at a target."""

from __future__ import annotations

import argparse
import json

from uamp_drake import argtypes as args_
from uamp_drake.experiments import pick_place
from uamp_drake.experiments._trials import SimOptions
from uamp_drake.experiments.pick_place import PARTS
from uamp_drake.planner import DEFAULT_MAX_EVALUATIONS
from uamp_drake.simulations.bearing_plate import add_campaign_arguments, campaign_options


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "pick-place", help="paper §VI: planned sequence, then pick and place at a target (±10 mm, ±15° starts)",
        description="Start each part at its set pose plus a uniform ±10 mm (x, y) and ±15° (yaw) offset, execute "
                    "the planned uncertainty-removing sequence, pick the part and place it at a target, closed "
                    "loop in Drake; success = key points within 1 mm of the target (3 mm also reported).")
    parser.add_argument("--part", action="append", choices=PARTS,
                        help="part to run (repeatable; default: all four)")
    parser.add_argument("--depth", type=args_.integer(1), default=3, help="planner search depth (default 3)")
    args_.add_max_evaluations(parser, DEFAULT_MAX_EVALUATIONS)
    parser.add_argument("--sequence", choices=("planner", "paper"), default="planner",
                        help="planner search (default) or, for the plates, default grasp → place → best push")
    add_campaign_arguments(parser, trials=100)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:

    parts = tuple(dict.fromkeys(args.part)) if args.part else pick_place.PARTS
    try:
        result = pick_place.run(parts, trials=args.trials, seed=args.seed, workers=args.workers, depth=args.depth,
                                max_evaluations=args.max_evaluations, method=args.sequence,
                                options=SimOptions(time_step=args.time_step), progress=not args.no_progress,
                                campaign=campaign_options(args))
    except KeyboardInterrupt:  # the finished trials are in the results file (run_campaign said where)
        return 130
    print(pick_place.format_report(result))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0
