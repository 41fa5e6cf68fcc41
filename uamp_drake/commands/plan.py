"""``uamp plan``: the best action sequence of each length for one part (paper §III-E, Table I setup)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

import numpy as np

from uamp_drake import argtypes as args_
from uamp_drake.part import PartError
from uamp_drake.part_options import add_part_arguments, part_from_args
from uamp_drake.planner import ACTION_SETS, DEFAULT_MAX_EVALUATIONS, Plan, Planner


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "plan", help="plan the best 0..depth action sequences for one part (Table I setup)",
        description="Exhaustive search over action sequences ending with the part held, from the Table I "
                    "initial grasp (gripper pointing down, Σ₀ = diag(1e-5 ×3, 1e-3 ×3) in the gripper frame).",
    )
    add_part_arguments(parser)
    parser.add_argument("--cad", default=None, type=args_.directory,
                        help="WRS2020 folder with real CAD (default: built-in parts)")
    parser.add_argument("--actions", choices=sorted(ACTION_SETS), default="all", help="action set")
    parser.add_argument("--depth", type=args_.integer(0), default=3, help="maximum number of actions (default 3)")
    parser.add_argument("--seed", type=args_.seed, default=0, help="planner seed (>= 0)")
    parser.add_argument("--no-collision-check", action="store_true",
                        help="do not reject gripper poses penetrating the table")
    parser.add_argument("--processes", type=args_.integer(1), default=None,
                        help="worker processes for the search (default min(2, cpus); results are identical)")
    args_.add_max_evaluations(parser, DEFAULT_MAX_EVALUATIONS)
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.set_defaults(func=run)


def plan_to_json(plan: Plan | None, depth: int) -> dict:
    """One entry of the ``plans`` list: depth, score (None if no plan), action kinds and per-step details."""
    if plan is None:
        return {"depth": depth, "score": None, "actions": [], "steps": []}
    return {"depth": depth, **plan.to_json()}


def run(args: argparse.Namespace) -> int:
    from uamp_drake.planner_setup import initial_state, load_part, standard_setup, start_grasp_name, table1_gripper

    processes = args.processes or min(2, os.cpu_count() or 1)
    t0 = time.perf_counter()
    if args.mesh is not None and args.cad is not None:
        raise PartError("--cad and --mesh are exclusive: give a CAD folder with --part, or one mesh")
    with warnings.catch_warnings():
        if args.mesh is None:  # built-in and WRS parts: their known repairs; an own mesh's are shown
            warnings.simplefilter("ignore", UserWarning)
        part = part_from_args(args, lambda name: load_part(name, args.cad))
    start_grasp_name(part)  # a part without its start grasp fails here, before the set-up
    models, looked_point, half_width, validity = standard_setup(part, collision_check=not args.no_collision_check,
                                                                gripper=table1_gripper())
    root, _ = initial_state(part, models["grasp"], np.random.default_rng([args.seed, 7]))
    planner = Planner(part, models, seed=args.seed, looked_point=looked_point, validity=validity,
                      pusher_half_width=half_width)
    t_setup = time.perf_counter() - t0
    plans = planner.best_per_depth(root, args.depth, args.actions, processes=processes,
                                   max_evaluations=args.max_evaluations)
    t_total = time.perf_counter() - t0
    out = {
        "part": part.name,
        "action_set": args.actions,
        "plans": [plan_to_json(p, k) for k, p in enumerate(plans)],
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{part.name}, action set {args.actions!r}, depth {args.depth}, seed {args.seed}")
        root_b = root.belief
        print(f"  initial: score {planner.score(root):.4f}, sigma_t {np.round(root_b.sigma_t_mm, 3).tolist()} mm, "
              f"sigma_r {np.round(root_b.sigma_r_mrad, 2).tolist()} mrad")
        for entry, p in zip(out["plans"], plans, strict=True):
            if entry["score"] is None:
                print(f"  {entry['depth']} action(s): no plan")
                continue
            print(f"  {entry['depth']} action(s): score {entry['score']:.4f}")
            for s, a in zip(entry["steps"], p.actions, strict=True):
                print(f"    {s['action']:<6} {a.label:<18} score {s['score']:.4f}  "
                      f"sigma_t {np.round(s['sigma_t_mm'], 3).tolist()} mm  "
                      f"sigma_r {np.round(s['sigma_r_mrad'], 2).tolist()} mrad")
        st = planner.stats
        print(f"  {st.evaluations} action evaluations, {st.memo_hits} memo hits, {st.invalid} invalid "
              f"({st.rejected_by_validity} by the collision check)")
    print(f"plan: set-up {t_setup:.2f} s, total {t_total:.2f} s", file=sys.stderr)
    return 0
