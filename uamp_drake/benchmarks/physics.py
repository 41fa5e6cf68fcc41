"""``uamp bench physics``: agreement of the frictionless quasi-static Place / Grasp / Push models with Drake.

For each part and action it runs seeded trials of :mod:`uamp_drake.systems.physics_check` and prints the distribution
of the disagreement between the model's prediction and the simulated outcome: median and 95th percentile of the
rotation error (mrad; about the symmetry axis ignored for ``symmetric_x`` parts), of the CoG position error
(mm) and, for Grasp/Push, of its components in the gripper frame (y_G closing axis / push-lateral, z_G along
the pads / push direction); the fraction of trials that ended on the predicted resting face; how many particles
the model itself rejected (e.g. "Unstable after placing"), and how many trials had not settled.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from uamp_drake import argtypes as args_
from uamp_drake.parts import get_part
from uamp_drake.systems import physics_check as pc

DEFAULT_PARTS = ("panel_bearing", "panel_motor", "bearing", "end_cap", "motor")
ACTIONS = ("place", "grasp", "push")


def _stats(values: list[float], scale: float) -> dict[str, float]:
    if not values:
        return {"median": float("nan"), "p95": float("nan"), "max": float("nan")}
    a = np.abs(np.asarray(values)) * scale
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def summarise(records: list[pc.TrialRecord]) -> dict:
    """Agreement figures of a list of trials (errors only over the trials the model accepted)."""
    ok = [r for r in records if not r.model_reason and r.comparison is not None]
    out = {
        "trials": len(records),
        "model_rejected": len(records) - len(ok),
        "rejected_reasons": sorted({r.model_reason for r in records if r.model_reason}),
        "unsettled": sum(1 for r in ok if not r.result.settled),
        "same_face": float(np.mean([r.comparison.same_face for r in ok])) if ok else float("nan"),
        "rotation_mrad": _stats([r.comparison.rotation_error for r in ok], 1e3),
        "tilt_mrad": _stats([r.comparison.tilt_error for r in ok], 1e3),
        "position_mm": _stats([r.comparison.position_error for r in ok], 1e3),
        "closing_y_mm": _stats([r.cog_error_G[1] for r in ok], 1e3),
        "along_z_mm": _stats([r.cog_error_G[2] for r in ok], 1e3),
        "max_speed_m_s": float(max((r.result.max_speed for r in ok), default=0.0)),
    }
    rejected = [r for r in records if r.model_reason and r.comparison is not None]
    if rejected:  # place: particles the model calls unstable were still dropped; where did they go?
        out["rejected_same_face"] = float(np.mean([r.comparison.same_face for r in rejected]))
    return out


def run(
    parts: tuple[str, ...] = DEFAULT_PARTS,
    actions: tuple[str, ...] = ACTIONS,
    trials: int = 10,
    seed: int = 0,
    mu: float = 0.02,
    mu_push_table: float = 0.3,
    tilt_std: float = 0.1,
) -> dict[str, dict[str, dict]]:
    """``{part: {action: summary}}`` over ``trials`` seeded trials per part and action."""
    figures: dict[str, dict[str, dict]] = {}
    for name in parts:
        part = get_part(name)
        figures[name] = {}
        for k, action in enumerate(actions):
            rng = np.random.default_rng([seed, k])
            start = time.perf_counter()
            try:
                if action == "place":
                    recs = pc.place_trials(part, trials, rng, tilt_std=tilt_std,
                                           config=pc.PhysicsConfig(mu_table=mu, mu_pad=mu))
                elif action == "grasp":
                    recs = pc.grasp_trials(part, trials, rng, pieces=pc.default_pieces(part),
                                           config=pc.PhysicsConfig(mu_table=mu, mu_pad=mu))
                elif action == "push":
                    recs = pc.push_trials(part, trials, rng, pieces=pc.default_pieces(part),
                                          config=pc.PhysicsConfig.for_push(mu_table=mu_push_table, mu_pad=mu))
                else:
                    raise ValueError(f"unknown action {action!r}; choose from {ACTIONS}")
            except pc.PhysicsCheckError as err:
                figures[name][action] = {"error": str(err)}
                continue
            summary = summarise(recs)
            summary["wall_s"] = time.perf_counter() - start
            figures[name][action] = summary
    return figures


def _print_table(figures: dict[str, dict[str, dict]]) -> None:
    head = (f"{'part':<14}{'action':<7}{'n':>4}{'rej':>4}{'uns':>4}{'face':>6}"
            f"{'rot med/p95 mrad':>19}{'pos med/p95 mm':>17}{'y_G med/p95':>14}{'z_G med/p95':>14}{'s':>6}")
    print(head)
    for name, per_action in figures.items():
        for action, s in per_action.items():
            if "error" in s:
                print(f"{name:<14}{action:<7}  {s['error']}")
                continue
            r, p, y, z = s["rotation_mrad"], s["position_mm"], s["closing_y_mm"], s["along_z_mm"]
            print(f"{name:<14}{action:<7}{s['trials']:>4}{s['model_rejected']:>4}{s['unsettled']:>4}"
                  f"{s['same_face']:>6.2f}{r['median']:>9.1f}/{r['p95']:<9.1f}{p['median']:>7.2f}/{p['p95']:<9.2f}"
                  f"{y['median']:>6.2f}/{y['p95']:<7.2f}{z['median']:>6.2f}/{z['p95']:<7.2f}{s['wall_s']:>6.1f}")
            if s["rejected_reasons"]:
                extra = (f", physics same face as the model's pose in {s['rejected_same_face']:.0%}"
                         if "rejected_same_face" in s else "")
                print(f"{'':<21}model rejected: {'; '.join(s['rejected_reasons'])}{extra}")


def _main(args: argparse.Namespace) -> int:
    parts = tuple(args.parts.split(",")) if args.parts else DEFAULT_PARTS
    actions = tuple(args.actions.split(",")) if args.actions else ACTIONS
    figures = run(parts, actions, args.trials, args.seed, args.mu, args.mu_push_table, args.tilt_std)
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        print(f"# {args.trials} trials per part and action, seed {args.seed}, friction {args.mu} "
              f"(push: part-table {args.mu_push_table}), place tilt std {args.tilt_std} rad")
        _print_table(figures)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("physics", help="agreement of Place/Grasp/Push models with Drake simulation")
    parser.add_argument("--trials", type=args_.integer(1), default=10, help="trials per part and action")
    parser.add_argument("--parts", default="", help=f"comma-separated part names (default {','.join(DEFAULT_PARTS)})")
    parser.add_argument("--actions", default="", help="comma-separated subset of place,grasp,push")
    parser.add_argument("--seed", type=args_.seed, default=0)
    parser.add_argument("--mu", type=args_.real(0.0), default=0.02, help="friction of part-table and part-pad pairs")
    parser.add_argument("--mu-push-table", type=args_.real(0.0), default=0.3, help="part-table friction while pushing")
    parser.add_argument("--tilt-std", type=args_.real(0.0), default=0.1, help="rotation std of the place belief [rad]")
    parser.add_argument("--json", action="store_true", help="print figures as JSON")
    parser.set_defaults(func=_main)
