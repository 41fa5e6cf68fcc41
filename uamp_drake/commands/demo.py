"""``uamp demo``: plan for a part, execute the plan in the Drake simulation, write a short report folder.

The work is :func:`uamp_drake.demo.run_demo`; this module parses the arguments and prints the report's line.
"""

from __future__ import annotations

import argparse
import warnings

from uamp_drake import argtypes as args_
from uamp_drake.part_options import add_part_arguments, part_command_line, part_from_args
from uamp_drake.planner import DEFAULT_MAX_EVALUATIONS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo", help="plan for a part, execute the plan in simulation, write a report folder",
        description="Plans the shortest action sequence that removes the uncertainty of a held part, executes it "
                    "closed loop in the Drake simulation for a few trials and writes plan JSON, belief pictures, "
                    "a Meshcat HTML recording and success statistics.",
    )
    add_part_arguments(parser)
    parser.add_argument("--out", default="uamp_demo_report", help="report folder (default ./uamp_demo_report)")
    parser.add_argument("--trials", type=args_.integer(0), default=3,
                        help="simulated executions of the plan (default 3)")
    parser.add_argument("--seed", type=args_.seed, default=0, help="seed of the planner and the trials (default 0)")
    parser.add_argument("--actions", choices=("all", "extrinsic", "static"), default="extrinsic",
                        help="action set (default extrinsic; 'all' plans much longer because of Look rendering)")
    parser.add_argument("--depth", type=args_.integer(1), default=3, help="maximum number of actions (default 3)")
    parser.add_argument("--threshold", type=args_.real(above=0.0), default=1e-3,
                        help="goal: predicted score below this (default 1e-3, 'uncertainty eliminated')")
    parser.add_argument("--end", default="released", metavar="{released,held}",
                        help="the plan ends with the part at rest on the table (released, default) or held in the "
                             "gripper (held)")
    parser.add_argument("--no-record", action="store_true", help="skip the Meshcat HTML recording")
    args_.add_max_evaluations(parser, DEFAULT_MAX_EVALUATIONS)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # deliberately lazy: the demo imports Drake and matplotlib, and `uamp --help` registers every command
    from uamp_drake.demo import run_demo
    from uamp_drake.parts import get_part

    with warnings.catch_warnings():
        if args.mesh is None:  # built-in parts: their known repairs; an own mesh's are shown
            warnings.simplefilter("ignore", UserWarning)
        part = part_from_args(args, get_part)
    command = (f"uamp demo {part_command_line(args)} --trials {args.trials} --seed {args.seed} "
               f"--actions {args.actions} --depth {args.depth} --end {args.end}")
    report = run_demo(part=part, command=command, out_dir=args.out, trials=args.trials, seed=args.seed,
                      action_set=args.actions, depth=args.depth, threshold=args.threshold, end=args.end,
                      record=not args.no_record, max_evaluations=args.max_evaluations)
    seq = " → ".join(report.plan_kinds) or "(no action)"
    trials = (f"{report.n_success}/{len(report.trials)} simulated trials succeeded"
              if report.trials else "no simulated trials")
    print(f"uamp demo: {report.part}: plan {seq}, predicted score {report.initial_score:.4f} → "
          f"{report.predicted_score:.4f}; {trials}; report in {report.out_dir} ({report.timings['total']:.0f} s)")
    return 0
