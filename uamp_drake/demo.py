"""The demo behind ``uamp demo``: plan for a held part, execute the plan in the Drake simulation, write a report.

:func:`run_demo` (keyword arguments) does the work and returns a :class:`DemoReport`; ``uamp demo`` only parses
its arguments and prints the report's line.

The scenario is the Table I set-up (paper §IV-A) moved over the table so that the UR5e can execute it: the gripper
points straight down at ``DEMO_GRIPPER_XYZ`` (world, metres) holding the part at its initial grasp with
``Σ₀ = diag(1e-5 ×3, 1e-3 ×3)`` in the gripper frame, followed by the grasp update (the part settles between the
pads). The planner searches the cheapest sequence (at most ``depth`` actions) whose score is below
``threshold`` and that ends with the part at rest on the table (``end="released"``, default) or held
(``end="held"``); candidate actions the simulation cannot reproduce are rejected by the station's execution
validity (`uamp_drake.systems.ik.make_reachability_validity` with the part: IK at the action's key poses, clear of
the table, no place on a rest that topples at less than `uamp_drake.feasibility.MIN_PLACE_TIPPING_ANGLE`, no push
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
margin (`uamp_drake.feasibility.push_tips_part`) now each reject that plan. The §V start (plate flat on the
table, x/y/yaw uncertainty) is ``uamp simulate bearing-plate``; the demo shows the planner's harder case.

Report folder: ``plan.json``, ``belief_plan.png`` (predicted beliefs), ``belief_executed.png`` (the estimator's
beliefs in trial 0 with the true pose), ``uncertainty.png``, ``recording.html`` (Meshcat recording of trial 0),
``trials.json`` and ``summary.md``.
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from tqdm import tqdm

from uamp_drake import plotting, se3
from uamp_drake.errors import NoPlanError, UampError
from uamp_drake.feasibility import resting_tipping_angle
from uamp_drake.part import Part
from uamp_drake.parts import get_part
from uamp_drake.planner import DEFAULT_MAX_EVALUATIONS, Plan, Planner, PlannerState
from uamp_drake.planner_setup import initial_state, standard_setup
from uamp_drake.systems.ik import make_reachability_validity
from uamp_drake.systems.plan_executor import PlanExecutor

#: where the gripper holds the part at the start (world, metres): over the table, in the arm's workspace
DEMO_GRIPPER_XYZ = (0.45, 0.0, 0.25)
#: what the plan must end with (``end``): the part at rest on the table (default) or held
END_STATES = ("released", "held")


# ----------------------------------------------------------------------------------------------------------------
# set-up: initial state, reachability, planning
# ----------------------------------------------------------------------------------------------------------------
def demo_gripper_pose() -> np.ndarray:
    """``X_WG₀``: the gripper pointing down (``Ry(π/2)``, x_G = −z_W) at :data:`DEMO_GRIPPER_XYZ`."""
    X = np.eye(4)
    X[:3, :3] = se3.rot_y(np.pi / 2)
    X[:3, 3] = DEMO_GRIPPER_XYZ
    return X


def demo_root_state(part, grasp_model, rng: np.random.Generator,
                    X_WG0: np.ndarray | None = None) -> tuple[PlannerState, float]:
    """Held planner state at ``X_WG0``: the Table I prior ``(X_OG⁻¹, Σ₀)`` after the grasp update.

    Returns the :class:`uamp_drake.planner.PlannerState` and the fraction of prior particles whose grasp failed.
    """
    X_WG0 = demo_gripper_pose() if X_WG0 is None else X_WG0
    return initial_state(part, grasp_model, rng, X_WG0=X_WG0)


def stability_cost(part, *, weight: float = 0.1) -> Callable:
    """Search cost: 1 per action, plus ``weight / tan(tipping angle)`` for a place (at the held mean).

    Placing a plate on its narrow edge is "stable" for the action model (the CoG projects inside the face) but
    topples in simulation at the slightest disturbance; this prefers low, wide rests.
    """

    def cost(state, action) -> float:
        if action.kind != "place":
            return 1.0
        theta = resting_tipping_angle(part, action.X_WG @ state.belief.mean)
        return 1.0 + weight / max(np.tan(theta), 1e-3)

    return cost


def plan_demo(part, *, seed: int = 0, action_set: str = "extrinsic", depth: int = 3, threshold: float = 1e-3,
              n_push: int = 64, end: str = "released",
              max_evaluations: int | None = DEFAULT_MAX_EVALUATIONS) -> tuple[Planner, PlannerState, Plan, str]:
    """Plan for the demo: (planner, root state, plan, how the plan was found).

    :meth:`uamp_drake.planner.Planner.best_plan`: the cheapest plan below ``threshold`` ending with the part
    ``end`` ("released": at rest on the table, "held": in the gripper); ``n_push`` push edges per state (64:
    every edge of the projected hull). If no such plan exists within ``depth`` actions: the lowest-score plan
    ending ``end`` (exhaustive, fewest actions on ties).
    """
    if end not in END_STATES:
        raise UampError(f"end must be one of {END_STATES}, got {end!r}")
    models, looked_point, half_width, table_check = standard_setup(part)
    reach = make_reachability_validity(part=part)

    def validity(state, action) -> bool:
        return table_check(state, action) and reach(state, action)

    root, _ = demo_root_state(part, models["grasp"], np.random.default_rng([seed, 7]))
    planner = Planner(part, models, seed=seed, looked_point=looked_point, validity=validity,
                      pusher_half_width=half_width, n_push=n_push)
    want_held = end == "held"
    plan = planner.best_plan(root, depth, action_set=action_set, goal=lambda state, score: state.grasped == want_held,
                             threshold=threshold, cost=stability_cost(part), max_evaluations=max_evaluations)
    if plan is None:
        raise NoPlanError(f"{part.name}: no valid sequence of at most {depth} actions ends {end}; allow more actions "
                          "(depth) or another action set")
    if plan.score < threshold:
        how = (f"cheapest plan ending {end} with score < {threshold:g} (cost: 1 per action + 0.1 / tan(tipping "
               "angle) per place, preferring low, wide rests)")
    else:
        how = f"no plan reaches score < {threshold:g} within {depth} actions: lowest-score plan ending {end}"
    return planner, root, plan, how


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
    out_dir: str = ""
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


def _summary_md(report: DemoReport, plan, how: str, command: str) -> str:
    lines = [
        f"# uamp demo: {report.part}",
        "",
        f"Command: `{command}`",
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


def run_demo(*, part: str | Part = "panel_bearing", command: str | None = None,
             out_dir: str | Path = "uamp_demo_report", trials: int = 3, seed: int = 0,
             action_set: str = "extrinsic", depth: int = 3, threshold: float = 1e-3,
             end: str = "released", record: bool = True, progress: bool = True,
             max_evaluations: int | None = DEFAULT_MAX_EVALUATIONS) -> DemoReport:
    """Plan for ``part`` (a built-in name or a `Part`) held by the gripper, execute the plan ``trials`` times,
    write ``out_dir``; ``command``: the command line the summary quotes (default: the equivalent ``uamp demo``).

    See the module docstring; ``record``: the Meshcat HTML recording of trial 0; ``progress``: a progress bar on
    stderr. Bad values are a :class:`~uamp_drake.errors.UampError`.
    """
    if trials < 0:
        raise UampError(f"trials must be >= 0, got {trials}")
    if depth < 1:
        raise UampError(f"depth must be >= 1, got {depth}")
    if not threshold > 0:
        raise UampError(f"threshold must be > 0, got {threshold}")
    if end not in END_STATES:
        raise UampError(f"end must be one of {END_STATES}, got {end!r}")
    out = Path(out_dir)
    name = part.name if isinstance(part, Part) else part
    command = command or (f"uamp demo --part {name} --trials {trials} --seed {seed} --actions {action_set} "
                          f"--depth {depth} --end {end}")
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    total = 3 + trials + (0 if trials == 0 else 1)
    with tqdm(total=total, desc="demo", unit="step", file=sys.stderr, disable=not progress) as bar:
        bar.set_postfix_str(f"planning {name}")
        if isinstance(part, Part):
            the_part = part
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                the_part = get_part(part)
        t0 = time.perf_counter()
        planner, root, plan, how = plan_demo(the_part, seed=seed, action_set=action_set, depth=depth,
                                             threshold=threshold, end=end, max_evaluations=max_evaluations)
        timings["planning"] = time.perf_counter() - t0
        bar.update(1)
        out.mkdir(parents=True, exist_ok=True)

        bar.set_postfix_str("pictures")
        t0 = time.perf_counter()
        plan_json = {"part": the_part.name, "action_set": action_set, "seed": seed, "how": how,
                     "initial_gripper_pose": se3.matrix_to_xyzrpy(root.X_WG).tolist(),
                     "initial_score": planner.score(root), "initial_sigma_t_mm": root.belief.sigma_t_mm.tolist(),
                     "initial_sigma_r_mrad": root.belief.sigma_r_mrad.tolist(),
                     "plan": {"depth": len(plan.steps), **plan.to_json()},
                     "labels": [a.label for a in plan.actions],
                     "planner_stats": {"evaluations": planner.stats.evaluations,
                                       "invalid": planner.stats.invalid,
                                       "rejected_by_validity": planner.stats.rejected_by_validity}}
        (out / "plan.json").write_text(json.dumps(plan_json, indent=2))
        panels = plotting.plan_panels(plan, initial_title="0. initial (held)")
        rng_fig = np.random.default_rng(seed)
        plotting.save_figure(plotting.belief_figure(the_part, panels, rng_fig, exaggerate=3.0),
                             out / "belief_plan.png")
        plotting.save_figure(plotting.uncertainty_figure(panels, coeffs=planner.coeffs), out / "uncertainty.png")
        timings["pictures"] = time.perf_counter() - t0
        bar.update(1)

        trial_rows: list[dict] = []
        if trials > 0:
            bar.set_postfix_str("building the station")
            t0 = time.perf_counter()
            meshcat = Meshcat(0) if record else None  # an ephemeral port: the demo only records, nobody connects
            executor = PlanExecutor(the_part, meshcat=meshcat)
            timings["station build"] = time.perf_counter() - t0
            bar.update(1)
            rng = np.random.default_rng([seed, 11])
            t0 = time.perf_counter()
            first = None
            for k in range(trials):
                bar.set_postfix_str(f"trial {k + 1}/{trials}")
                X_GO_true = root.belief.sample(1, rng)[0]
                recording = k == 0 and meshcat is not None
                execution = executor.run(plan.actions, root.belief, root.X_WG @ X_GO_true, initially_grasped=True,
                                         X_WG_initial=root.X_WG, seed=seed * 1000 + k, record=recording,
                                         html_path=out / "recording.html" if recording else None)
                trial_rows.append(trial_json(k, execution))
                if first is None:
                    first = execution
                bar.update(1)
            timings["simulation"] = time.perf_counter() - t0
            executed = [plotting.BeliefPanel("0. initial (held)", first.belief_initial.transformed(root.X_WG, "W"),
                                             root.X_WG, first.X_WO_initial_true)]
            executed += [plotting.BeliefPanel(f"{s.index + 1}. {s.kind} ({s.status})", s.belief_W,
                                              s.X_WG_measured if s.X_WG_measured is not None else s.X_WG_commanded,
                                              s.X_WO_true) for s in first.steps]
            plotting.save_figure(plotting.belief_figure(the_part, executed, rng_fig, exaggerate=3.0),
                                 out / "belief_executed.png")
            (out / "trials.json").write_text(json.dumps(
                {"part": the_part.name, "plan": plan.kinds, "labels": [a.label for a in plan.actions],
                 "n_trials": len(trial_rows), "n_completed": sum(t["completed"] for t in trial_rows),
                 "n_success": sum(t["success"] for t in trial_rows), "trials": trial_rows}, indent=2))
        bar.update(1)
    timings["total"] = time.perf_counter() - t_start
    files = {name: note for name, note in FILE_NOTES.items() if (out / name).exists() or name == "summary.md"}
    report = DemoReport(the_part.name, plan.kinds, planner.score(root), float(plan.score), trial_rows, timings,
                        str(out), files)
    (out / "summary.md").write_text(_summary_md(report, plan, how, command))
    report.files = {name: str(out / name) for name in files}
    return report
