"""``uamp simulate bearing-plate``: paper §V, planned grasp → place → push vs the control grasp → place."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from uamp_drake import argtypes as args_
from uamp_drake.experiments import bearing_plate
from uamp_drake.experiments._trials import SimOptions
from uamp_drake.experiments.campaign import BACKENDS, CampaignError, CampaignOptions


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "bearing-plate", help="paper §V: bearing plate, planned grasp → place → push vs control grasp → place",
        description="Sample start poses of the bearing plate from Σ = diag(1e-4, 1e-4, 0, 0, 0, 1e-4) (x, y, yaw "
                    "about its CoG), execute the planned sequence and the control closed loop in Drake, and count "
                    "trials with both bottom screw holes within 2 mm of the predicted position.")
    add_campaign_arguments(parser, trials=100)
    parser.add_argument("--sequence", choices=("planner", "paper"), default="planner",
                        help="planned sequence from the planner's search (default) or built the paper's way "
                             "(default grasp → place on the same face → best push; faster to plan)")
    parser.add_argument("--plot", metavar="FILE.png", help="write the Fig. 6-style scatter of hole positions")
    parser.set_defaults(func=run)


def add_campaign_arguments(parser: argparse.ArgumentParser, *, trials: int) -> None:
    """``--trials``, ``--seed``, ``--workers``, ``--backend``, ``--ray-address``, ``--json``, ``--results``,
    ``--resume``, ``--time-step``, ``--no-progress``."""
    parser.add_argument("--trials", type=args_.integer(1), default=trials,
                        help=f"number of start poses (default {trials})")
    parser.add_argument("--seed", type=args_.seed, default=0, help="campaign seed: trial i draws from rng([seed, i])")
    parser.add_argument("--workers", type=args_.integer(1), default=2,
                        help="local: worker processes, one pinned per core; ray: actors, one CPU each (default 2)")
    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help="run the trials in a local process pool (default) or on Ray (docs/CAMPAIGNS.md)")
    parser.add_argument("--ray-address", metavar="ADDR",
                        help="Ray cluster to join (e.g. auto, HOST:6379); default: start Ray on this machine")
    parser.add_argument("--json", metavar="FILE", help="write the full result as JSON")
    parser.add_argument("--results", metavar="FILE.jsonl",
                        help="append each finished trial to this JSON-lines file (default with --json: "
                             "FILE.trials.jsonl beside it)")
    parser.add_argument("--resume", metavar="FILE.jsonl",
                        help="continue the interrupted campaign kept in FILE: skip its finished trials")
    parser.add_argument("--time-step", type=args_.real(above=0.0), default=0.002,
                        help="plant time step in s (default 0.002)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def campaign_options(args: argparse.Namespace) -> CampaignOptions:
    """The backend and results file of ``uamp simulate`` arguments (`CampaignError` if they contradict)."""
    if args.ray_address and args.backend != "ray":
        raise CampaignError("--ray-address needs --backend ray")
    if args.resume and args.results and Path(args.resume) != Path(args.results):
        raise CampaignError("--resume FILE appends to FILE: drop --results or give it the same file")
    results = args.resume or args.results
    if results is None and args.json:
        results = str(Path(args.json).with_suffix(".trials.jsonl"))
    return CampaignOptions(args.backend, args.ray_address, results, resume=args.resume is not None)


def run(args: argparse.Namespace) -> int:
    try:
        result = bearing_plate.run(trials=args.trials, seed=args.seed, workers=args.workers, method=args.sequence,
                                   options=SimOptions(time_step=args.time_step), progress=not args.no_progress,
                                   campaign=campaign_options(args))
    except KeyboardInterrupt:  # the finished trials are in the results file (run_campaign said where)
        return 130
    print(bearing_plate.format_report(result))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    if args.plot:
        bearing_plate.plot(result, args.plot)
    return 0
