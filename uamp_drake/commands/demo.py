"""``uamp demo``: plan for a part, execute the plan in the Drake simulation, write a short report folder.

The scenario is the Table I set-up (paper §IV-A) moved over the table so that the UR5e can execute it: the gripper
points straight down at ``DEMO_GRIPPER_XYZ`` (world, metres) holding the part at its initial grasp with
``Σ₀ = diag(1e-5 ×3, 1e-3 ×3)`` in the gripper frame, followed by the grasp update (the part settles between the
pads). The planner searches the cheapest sequence (at most ``--depth`` actions) whose score is below
``--threshold`` and that ends with the part at rest on the table (``--end released``, default) or held
(``--end held``); candidate actions the simulation cannot reproduce are rejected by the station's execution
validity (`uamp_drake.systems.ik.make_reachability_validity` with the part: IK at the action's key poses, clear of
the table, no place on a rest that topples at less than `uamp_drake.systems.ik.MIN_PLACE_TIPPING_ANGLE`, no push
that tips the part).
Each trial draws a true part pose from the initial belief, executes the plan closed loop on the station
(:class:`uamp_drake.systems.plan_executor.PlanExecutor`) and compares the final true pose with the final belief.

Why this start and this goal. A held part with the Table I uncertainty is what the planner is for (the user sees
it pick the actions — for panel_bearing place flat → push → push, 0.44 → 0 predicted score); it is executed the
same way as the paper's §V (``uamp simulate bearing-plate``). The default goal is the part *at rest*: ending held
is not reproducible for a plate gripped by its wall — Drake's compliant pads let the cantilevered plate sag about
the wall (about 32 mrad for panel_bearing, the same in every trial) while the grasp model predicts a rigid grasp,
so a held final belief would be confidently wrong. Earlier versions placed the plate standing on its 25 mm edge
(tipping angle about 0.09 rad; it fell over on release) and then pushed the standing plate, which passed the
quasi-static tipping check by 0.9 µm and turned over; the place-stability validity and the push check's safety
margin (`uamp_drake.systems.actions.push_tips_part`) now each reject that plan. The §V start (plate flat on the
table, x/y/yaw uncertainty) is ``uamp simulate bearing-plate``; the demo shows the planner's harder case.

Report folder: ``plan.json``, ``belief_plan.png`` (predicted beliefs), ``belief_executed.png`` (the estimator's
beliefs in trial 0 with the true pose), ``uncertainty.png``, ``recording.html`` (Meshcat recording of trial 0),
``trials.json`` and ``summary.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uamp_drake import se3
from uamp_drake.commands._part_args import add_part_arguments, load_part, part_options, report_part_error
from uamp_drake.part import PartError

#: where the gripper holds the part at the start (world, metres): over the table, in the arm's workspace
DEMO_GRIPPER_XYZ = (0.45, 0.0, 0.25)
#: what the plan must end with (``--end``): the part at rest on the table (default) or held
END_STATES = ("released", "held")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo", help="plan for a part, execute the plan in simulation, write a report folder",
        description="Plans the shortest action sequence that removes the uncertainty of a held part, executes it "
                    "closed loop in the Drake simulation for a few trials and writes plan JSON, belief pictures, "
                    "a Meshcat HTML recording and success statistics.",
    )
    add_part_arguments(parser)
    parser.add_argument("--out", default="uamp_demo_report", help="report folder (default ./uamp_demo_report)")
    parser.add_argument("--trials", type=int, default=3, help="simulated executions of the plan (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the planner and the trials (default 0)")
    parser.add_argument("--actions", choices=("all", "extrinsic", "static"), default="extrinsic",
                        help="action set (default extrinsic; 'all' plans much longer because of Look rendering)")
    parser.add_argument("--depth", type=int, default=3, help="maximum number of actions (default 3)")
    parser.add_argument("--threshold", type=float, default=1e-3,
                        help="goal: predicted score below this (default 1e-3, 'uncertainty eliminated')")
    parser.add_argument("--end", choices=END_STATES, default="released",
                        help="the plan ends with the part at rest on the table (default) or held in the gripper")
    parser.add_argument("--no-record", action="store_true", help="skip the Meshcat HTML recording")
    parser.set_defaults(func=run)


# ----------------------------------------------------------------------------------------------------------------
# set-up: initial state, reachability, planning
# ----------------------------------------------------------------------------------------------------------------
def demo_gripper_pose() -> np.ndarray:
    """``X_WG₀``: the gripper pointing down (``Ry(π/2)``, x_G = −z_W) at :data:`DEMO_GRIPPER_XYZ`."""
    X = np.eye(4)
    X[:3, :3] = se3.rot_y(np.pi / 2)
    X[:3, 3] = DEMO_GRIPPER_XYZ
    return X


def demo_root_state(part, grasp_model, rng: np.random.Generator, X_WG0: np.ndarray | None = None):
    """Held planner state at ``X_WG0``: the Table I prior ``(X_OG⁻¹, Σ₀)`` after the grasp update.

    Returns the :class:`uamp_drake.planner.PlannerState` and the fraction of prior particles whose grasp failed.
    """
    from uamp_drake.experiments.table1 import initial_state

    X_WG0 = demo_gripper_pose() if X_WG0 is None else X_WG0
    return initial_state(part, grasp_model, rng, X_WG0=X_WG0)


def stability_cost(part, *, weight: float = 0.1) -> Callable:
    """Search cost: 1 per action, plus ``weight / tan(tipping angle)`` for a place (at the held mean).

    Placing a plate on its narrow edge is "stable" for the action model (the CoG projects inside the face) but
    topples in simulation at the slightest disturbance; this prefers low, wide rests.
    """
    from uamp_drake.systems.actions import resting_tipping_angle

    def cost(state, action) -> float:
        if action.kind != "place":
            return 1.0
        theta = resting_tipping_angle(part, action.X_WG @ state.belief.mean)
        return 1.0 + weight / max(np.tan(theta), 1e-3)

    return cost


def plan_demo(part, *, seed: int = 0, action_set: str = "extrinsic", depth: int = 3, threshold: float = 1e-3,
              n_push: int = 64, end: str = "released"):
    """Plan for the demo: (planner, root state, plan, how the plan was found).

    Uniform-cost search for the cheapest plan below ``threshold`` ending with the part ``end`` ("released": at
    rest on the table, "held": in the gripper); ``n_push`` push edges per state (64: every edge of the projected
    hull). If no such plan exists within ``depth`` actions: the lowest-score plan ending held (exhaustive, fewest
    actions on ties).
    """
    if end not in END_STATES:
        raise ValueError(f"end must be one of {END_STATES}, got {end!r}")
    from uamp_drake.experiments.table1 import standard_setup
    from uamp_drake.planner import Planner
    from uamp_drake.systems.ik import make_reachability_validity

    models, looked_point, half_width, table_check = standard_setup(part)
    reach = make_reachability_validity(part=part)

    def validity(state, action) -> bool:
        return table_check(state, action) and reach(state, action)

    root, _ = demo_root_state(part, models["grasp"], np.random.default_rng([seed, 7]))
    planner = Planner(part, models, seed=seed, looked_point=looked_point, validity=validity,
                      pusher_half_width=half_width, n_push=n_push)
    want_held = end == "held"
    plan = planner.search(root, action_set=action_set, max_depth=depth, threshold=threshold,
                          goal=lambda state, score: state.grasped == want_held, cost=stability_cost(part))
    how = (f"cheapest plan ending {end} with score < {threshold:g} (cost: 1 per action + 0.1 / tan(tipping angle) "
           "per place, preferring low, wide rests)")
    if plan is None:
        plan = lowest_score_plan(planner, root, depth, action_set, grasped=want_held)
        if plan is None:
            raise RuntimeError(f"{part.name}: no valid sequence of at most {depth} actions ends {end}")
        how = f"no plan reaches score < {threshold:g} within {depth} actions: lowest-score plan ending {end}"
    return planner, root, plan, how


def lowest_score_plan(planner, root, depth: int, action_set: str = "extrinsic", *, grasped: bool):
    """Exhaustive enumeration: the lowest-score plan of 1..``depth`` valid actions ending with ``grasped``.

    Fewest actions on ties; ``None`` if no such sequence exists. The planner's memo makes this cheap after a
    failed :meth:`uamp_drake.planner.Planner.search` (which has evaluated the same tree).
    """
    from uamp_drake.planner import Plan, PlanStep, resolve_action_set

    kinds = resolve_action_set(action_set)
    root_score = planner.score(root)
    best: list = []

    def visit(state, steps: tuple) -> None:
        if steps and steps[-1].state.grasped == grasped:
            key = (steps[-1].score, len(steps))
            if not best or key < best[0]:
                best[:] = [key, steps]
        if len(steps) == depth:
            return
        for action in planner.candidates(state, kinds):
            tr = planner.apply(state, action)
            if tr.valid:
                visit(tr.state, (*steps, PlanStep(action, tr.state, tr.score)))

    visit(root, ())
    return Plan(root, root_score, best[1], float(len(best[1]))) if best else None


# ----------------------------------------------------------------------------------------------------------------
# trials and report
# ----------------------------------------------------------------------------------------------------------------
@dataclass
class DemoReport:
    """What ``uamp demo`` produced: the plan, trial outcomes, timings and the files written."""

    part: str
    plan_kinds: list[str]
    initial_score: float
    predicted_score: float
    trials: list[dict]
    timings: dict[str, float]
    files: dict[str, str] = field(default_factory=dict)

    @property
    def n_success(self) -> int:
        return sum(t["success"] for t in self.trials)

    @property
    def n_completed(self) -> int:
        return sum(t["completed"] for t in self.trials)


def _step_json(step) -> dict:
    b = step.belief_W
    return {
        "action": step.kind, "label": step.label, "status": step.status, "reason": step.reason,
        "position_error_mm": 1e3 * step.position_error, "angle_error_mrad": 1e3 * step.angle_error,
        "sigma_t_mm": b.sigma_t_mm.tolist(), "sigma_r_mrad": b.sigma_r_mrad.tolist(),
        "sim_time_s": step.sim_time, "wall_time_s": step.wall_time,
    }


def trial_json(k: int, execution) -> dict:
    """One trial's outcome: completed / success flags, final errors, predicted σ and per-step details."""
    final = execution.belief_final_W
    err = se3.log(se3.inverse(final.mean) @ execution.X_WO_final_true)
    return {
        "trial": k,
        "completed": bool(execution.completed),
        "success": bool(execution.success),
        "final_position_error_mm": float(1e3 * np.linalg.norm(err[:3])),
        "final_angle_error_mrad": float(1e3 * np.linalg.norm(err[3:])),
        "final_sigma_t_mm": final.sigma_t_mm.tolist(),
        "final_sigma_r_mrad": final.sigma_r_mrad.tolist(),
        "real_time_factor": float(execution.real_time_factor),
        "sim_time_s": float(execution.sim_time),
        "wall_time_s": float(execution.wall_time),
        "steps": [_step_json(s) for s in execution.steps],
    }


def _summary_md(report: DemoReport, plan, how: str, args: argparse.Namespace) -> str:
    lines = [
        f"# uamp demo: {report.part}",
        "",
        f"Command: `uamp demo {part_options(args)} --trials {args.trials} --seed {args.seed} "
        f"--actions {args.actions} --depth {args.depth} --end {args.end}`",
        "",
        "## Plan",
        "",
        f"Initial state: the part held at its initial grasp, gripper pointing down at {list(DEMO_GRIPPER_XYZ)} m, "
        f"predicted score {report.initial_score:.4f}. Planner: {how}.",
        "",
        "| step | action | candidate | predicted score | σt [mm] | σr [mrad] |",
        "|---|---|---|---|---|---|",
        f"| 0 | (initial) | | {report.initial_score:.4f} | "
        f"{np.round(plan.root.belief.sigma_t_mm, 2).tolist()} | "
        f"{np.round(plan.root.belief.sigma_r_mrad, 1).tolist()} |",
    ]
    for k, s in enumerate(plan.steps, start=1):
        b = s.state.belief
        lines.append(f"| {k} | {s.action.kind} | {s.action.label} | {s.score:.4f} | "
                     f"{np.round(b.sigma_t_mm, 2).tolist()} | {np.round(b.sigma_r_mrad, 1).tolist()} |")
    lines += ["", "## Simulated trials", ""]
    if report.trials:
        lines += [
            f"{report.n_completed}/{len(report.trials)} executions completed every action; "
            f"{report.n_success}/{len(report.trials)} ended with the true pose within 3σ (+1 mm, +20 mrad "
            "contact slack) of the final belief.",
            "",
            "| trial | completed | success | final position error [mm] | final angle error [mrad] | "
            "real-time factor | failed step |",
            "|---|---|---|---|---|---|---|",
        ]
        for t in report.trials:
            failed = next((f"{s['action']}: {s['status']} ({s['reason']})" for s in t["steps"]
                           if s["status"] != "ok"), "")
            lines.append(f"| {t['trial']} | {t['completed']} | {t['success']} | {t['final_position_error_mm']:.2f} "
                         f"| {t['final_angle_error_mrad']:.1f} | {t['real_time_factor']:.2f} | {failed} |")
    else:
        lines.append("No trials were run (--trials 0).")
    lines += ["", "## Files", ""]
    lines += [f"- `{name}`: {what}" for name, what in report.files.items()]
    lines += ["", "## Timings", ""]
    lines += [f"- {k}: {v:.1f} s" for k, v in report.timings.items()]
    return "\n".join(lines) + "\n"


FILE_NOTES = {
    "plan.json": "the plan (same shape as `uamp plan --json`, plus candidate labels and gripper poses)",
    "belief_plan.png": "predicted belief before and after each action (top and side views)",
    "belief_executed.png": "the estimator's belief after each simulated action of trial 0, true pose dashed",
    "uncertainty.png": "predicted σ and score per step",
    "recording.html": "Meshcat recording of trial 0 (self-contained HTML; open in a browser)",
    "trials.json": "per-trial outcome, final errors and per-step details",
    "summary.md": "this summary",
}


def run_demo(args: argparse.Namespace) -> DemoReport:
    """Do the work of ``uamp demo`` (see the module docstring); returns the report, files written to ``args.out``."""
    from tqdm import tqdm

    from uamp_drake import plotting
    from uamp_drake.commands.plan import plan_to_json
    from uamp_drake.parts import get_part
    from uamp_drake.systems.plan_executor import PlanExecutor

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    total = 3 + args.trials + (0 if args.trials == 0 else 1)
    with tqdm(total=total, desc="demo", unit="step", file=sys.stderr) as bar:
        bar.set_postfix_str(f"planning {args.mesh or args.part or args._default_part}")
        with warnings.catch_warnings():
            if args.mesh is None:  # built-in parts: their known repairs; an own mesh's are shown
                warnings.simplefilter("ignore", UserWarning)
            part = load_part(args, get_part)
        t0 = time.perf_counter()
        planner, root, plan, how = plan_demo(part, seed=args.seed, action_set=args.actions, depth=args.depth,
                                             threshold=args.threshold, end=args.end)
        timings["planning"] = time.perf_counter() - t0
        bar.update(1)

        bar.set_postfix_str("pictures")
        t0 = time.perf_counter()
        plan_json = {"part": part.name, "action_set": args.actions, "seed": args.seed, "how": how,
                     "initial_gripper_pose": se3.matrix_to_xyzrpy(root.X_WG).tolist(),
                     "initial_score": planner.score(root), "initial_sigma_t_mm": root.belief.sigma_t_mm.tolist(),
                     "initial_sigma_r_mrad": root.belief.sigma_r_mrad.tolist(),
                     "plan": plan_to_json(plan, len(plan.steps)),
                     "labels": [a.label for a in plan.actions],
                     "planner_stats": {"evaluations": planner.stats.evaluations,
                                       "invalid": planner.stats.invalid,
                                       "rejected_by_validity": planner.stats.rejected_by_validity}}
        (out / "plan.json").write_text(json.dumps(plan_json, indent=2))
        panels = plotting.plan_panels(plan, initial_title="0. initial (held)")
        rng_fig = np.random.default_rng(args.seed)
        plotting.save_figure(plotting.belief_figure(part, panels, rng_fig, exaggerate=3.0), out / "belief_plan.png")
        plotting.save_figure(plotting.uncertainty_figure(panels, coeffs=planner.coeffs), out / "uncertainty.png")
        timings["pictures"] = time.perf_counter() - t0
        bar.update(1)

        trials: list[dict] = []
        if args.trials > 0:
            bar.set_postfix_str("building the station")
            t0 = time.perf_counter()
            meshcat = None
            if not args.no_record:
                from pydrake.geometry import Meshcat

                meshcat = Meshcat(0)  # an ephemeral port: the demo only records, nobody needs to connect
            executor = PlanExecutor(part, meshcat=meshcat)
            timings["station build"] = time.perf_counter() - t0
            bar.update(1)
            rng = np.random.default_rng([args.seed, 11])
            t0 = time.perf_counter()
            first = None
            for k in range(args.trials):
                bar.set_postfix_str(f"trial {k + 1}/{args.trials}")
                X_GO_true = root.belief.sample(1, rng)[0]
                record = k == 0 and meshcat is not None
                execution = executor.run(plan.actions, root.belief, root.X_WG @ X_GO_true, initially_grasped=True,
                                         X_WG_initial=root.X_WG, seed=args.seed * 1000 + k, record=record,
                                         html_path=out / "recording.html" if record else None)
                trials.append(trial_json(k, execution))
                if first is None:
                    first = execution
                bar.update(1)
            timings["simulation"] = time.perf_counter() - t0
            executed = [plotting.BeliefPanel("0. initial (held)", first.belief_initial.transformed(root.X_WG, "W"),
                                             root.X_WG, first.X_WO_initial_true)]
            executed += [plotting.BeliefPanel(f"{s.index + 1}. {s.kind} ({s.status})", s.belief_W,
                                              s.X_WG_measured if s.X_WG_measured is not None else s.X_WG_commanded,
                                              s.X_WO_true) for s in first.steps]
            plotting.save_figure(plotting.belief_figure(part, executed, rng_fig, exaggerate=3.0),
                                 out / "belief_executed.png")
            (out / "trials.json").write_text(json.dumps(
                {"part": part.name, "plan": plan.kinds, "labels": [a.label for a in plan.actions],
                 "n_trials": len(trials), "n_completed": sum(t["completed"] for t in trials),
                 "n_success": sum(t["success"] for t in trials), "trials": trials}, indent=2))
        bar.update(1)
    timings["total"] = time.perf_counter() - t_start
    files = {name: note for name, note in FILE_NOTES.items() if (out / name).exists() or name == "summary.md"}
    report = DemoReport(part.name, plan.kinds, planner.score(root), float(plan.score), trials, timings, files)
    (out / "summary.md").write_text(_summary_md(report, plan, how, args))
    report.files = {name: str(out / name) for name in files}
    return report


def run(args: argparse.Namespace) -> int:
    if args.trials < 0:
        print("error: --trials must be >= 0", file=sys.stderr)
        return 2
    if args.depth < 1:
        print("error: --depth must be >= 1", file=sys.stderr)
        return 2
    try:
        report = run_demo(args)
    except PartError as exc:
        return report_part_error(exc)
    seq = " → ".join(report.plan_kinds) or "(no action)"
    trials = (f"{report.n_success}/{len(report.trials)} simulated trials succeeded"
              if report.trials else "no simulated trials")
    print(f"uamp demo: {report.part}: plan {seq}, predicted score {report.initial_score:.4f} → "
          f"{report.predicted_score:.4f}; {trials}; report in {args.out} ({report.timings['total']:.0f} s)")
    return 0
