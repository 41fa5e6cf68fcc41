"""Paper §VI: pick-and-place of four parts after an uncertainty-removing sequence, in simulation.

Setup per part. The set pose P rests the part on its most stable hull face (lowest CoG) on which one of its
grasps closes horizontally, with the CoG above ``SET_XY``. A trial starts at P moved by a uniform offset of ±10 mm
in x and y and rotated by a uniform ±15° about the vertical through the CoG (``trial_rng(seed, i)``). The planner
sees a Gaussian with the same variances (σ² = a²/3 per axis, world axes at the CoG) — the uniform start is *not*
Gaussian, which the calibration table then shows.

Sequence. The planner's uniform-cost search (grasp/place/push, ``depth`` actions) for the first state whose score is
below ``THRESHOLD`` (held or released, released in the start orientation). Then, open loop from the predicted
belief: if the part was released, pick it with the plan's first grasp (at the predicted mean); place it so that the
predicted part pose is the target ``T = Trans(TARGET_OFFSET) · P``. Everything runs closed loop in Drake.

Success: every key point of the part (screw holes for the plates, axis points for the bearing and shaft) within
1 mm of its position at the target (also reported: within 3 mm). Each failure is given with its cause: a failed
action (the station's reason), a raised exception, or the measured key-point error.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from uamp_drake import candidates as cand
from uamp_drake import se3
from uamp_drake.belief import PoseBelief
from uamp_drake.experiments import _trials
from uamp_drake.experiments.bearing_plate import (
    ExperimentError,
    PlannedSequence,
    extrinsic_planner,
    plan_sequence,
    prior_belief,
)
from uamp_drake.experiments.calibration import calibration_table, format_table
from uamp_drake.experiments.campaign import CampaignOptions, run_campaign
from uamp_drake.feasibility import MIN_PLACE_TIPPING_ANGLE
from uamp_drake.parts import get_part
from uamp_drake.planner import DEFAULT_MAX_EVALUATIONS, Action, PlannerState, pose_goal

PARTS: tuple[str, ...] = ("panel_motor", "panel_bearing", "bearing", "shaft")
KEY_POINTS: dict[str, tuple[str, ...]] = {
    "panel_motor": ("bottom_screw_hole_1", "bottom_screw_hole_2"),
    "panel_bearing": ("bottom_screw_hole_1", "bottom_screw_hole_2"),
    "bearing": ("front_hole", "back_hole"),
    "shaft": ("front_tip", "back_tip"),
}
SET_XY = (0.45, -0.05)
TARGET_OFFSET = np.array([0.0, 0.12, 0.0])
OFFSET_XY, OFFSET_YAW = 0.010, np.radians(15.0)
THRESHOLD = 1e-3
N_PUSH = None
"""Push candidates per state: every edge of the projected hull (the default random 10 can miss the good ones)."""
TOLERANCES = (1e-3, 3e-3)
PAPER_RESULT = {"panel_motor": 106 / 120, "panel_bearing": 114 / 117, "bearing": 115 / 118, "shaft": 120 / 120}


def set_pose(part, xy: tuple[float, float] = SET_XY) -> np.ndarray:
    """P = X_WO resting on z = 0 with the CoG above ``xy``, on the stable face with the lowest CoG among those
    where at least one of the part's grasps closes horizontally (else the planner has no grasp candidate)."""
    faces = sorted(cand.stable_faces(part), key=lambda f: float(np.dot(f.point - part.cog, f.normal)))
    for face in faces:
        R = cand.rotation_to_down(face.normal)
        X = np.eye(4)
        X[:3, :3] = R
        X[:2, 3] = np.asarray(xy, dtype=float) - (R @ part.cog)[:2]
        X[2, 3] = -float(np.min(part.vertices @ R.T, axis=0)[2])
        if cand.grasp_poses(part, X):
            return X
    raise ExperimentError(f"part {part.name!r} has no stable face on which one of its grasps closes horizontally")


def _about_cog(part, X_WO: np.ndarray, dx: float, dy: float, yaw: float) -> np.ndarray:
    c = X_WO[:3, :3] @ part.cog + X_WO[:3, 3]
    D = np.eye(4)
    D[:3, :3] = se3.rot_z(yaw)
    D[:3, 3] = c + np.array([dx, dy, 0.0]) - se3.rot_z(yaw) @ c
    return D @ X_WO


def sample_starts(part, P: np.ndarray, n: int, seed: int) -> list[np.ndarray]:
    """Trial starts: P moved by U(±10 mm) in x, y and U(±15°) yaw about the CoG, trial i from rng([seed, i])."""
    out = []
    for i in range(n):
        rng = _trials.trial_rng(seed, i)
        dx, dy = rng.uniform(-OFFSET_XY, OFFSET_XY, size=2)
        out.append(_about_cog(part, P, dx, dy, rng.uniform(-OFFSET_YAW, OFFSET_YAW)))
    return out


def planning_prior(part, P: np.ndarray) -> PoseBelief:
    """Gaussian with the uniform start's variances (x, y, yaw about the CoG, world axes).

    For a rotationally symmetric part (``symmetric_x``) standing on its axis (x_O vertical) the yaw is a rotation
    about the symmetry axis: it changes nothing the task measures and is left out of the prior.
    """
    yaw_var = OFFSET_YAW**2 / 3
    if getattr(part, "symmetric_x", False) and abs(P[2, 0]) > 1 - 1e-9:
        yaw_var = 0.0
    return prior_belief(part, P, np.diag([OFFSET_XY**2 / 3, OFFSET_XY**2 / 3, 0, 0, 0, yaw_var]))


def plan_pick_place(part, prior: PoseBelief, target: np.ndarray, *, depth: int = 3, seed: int = 0,
                    max_evaluations: int | None = DEFAULT_MAX_EVALUATIONS,
                    method: str = "planner") -> tuple[PlannedSequence, int, float]:
    """Planned sequence + pick + place at ``target``.

    Returns the sequence, the number of actions of the planned part and the planner's score after it. Places
    whose rest topples at < ``MIN_PLACE_TIPPING_ANGLE`` are invalid, and a held goal state must be able to place
    at ``target``. When no sequence of <= ``depth`` actions reaches ``THRESHOLD`` the lowest-score one that
    satisfies the goal is used (its score is above ``THRESHOLD``; the campaign reports it).

    ``method="paper"`` (plates only) builds default grasp → place → best push as `bearing_plate.plan_sequence`.
    """
    t0 = time.perf_counter()
    planner = extrinsic_planner(part, seed, N_PUSH, min_tipping_angle=MIN_PLACE_TIPPING_ANGLE)
    root = PlannerState(prior, np.eye(4), False)

    def place_at_target(state: PlannerState) -> Action:
        return Action("place", np.asarray(target) @ se3.inverse(state.belief.mean), "target")

    def can_place(state: PlannerState) -> bool:
        return planner.apply(state, place_at_target(state)).valid

    if method == "paper":
        seq = plan_sequence(part, prior, method="paper", seed=seed)  # every push edge, like N_PUSH
        actions, state = list(seq.actions), root
        states = []
        for a in actions:
            tr = planner.apply(state, a)
            states.append(tr.state)
            state = tr.state
    elif method == "planner":
        same = pose_goal(prior.mean, np.inf, 0.2, grasped=False)

        def goal(state: PlannerState, score: float) -> bool:
            return (state.grasped and can_place(state)) or same(state, score)

        plan = planner.best_plan(root, depth, action_set="extrinsic", goal=goal, threshold=THRESHOLD,
                                 max_evaluations=max_evaluations)
        if plan is None:
            raise ExperimentError(f"{part.name}: no valid sequence of <= {depth} actions ends held (and "
                                  "placeable at the target) or released in the start orientation")
        steps = plan.steps
        actions = [s.action for s in steps]
        states = [s.state for s in steps]
        state = states[-1]
    else:
        raise ValueError(f"method must be 'planner' or 'paper', got {method!r}")
    n_planned = len(actions)
    planned_score = planner.score(state)
    if not state.grasped:
        grasp_labels = [a.label for a in actions if a.kind == "grasp"]
        grasps = planner.candidates(state, ["grasp"])
        ordered = sorted(grasps, key=lambda a: a.label not in grasp_labels[:1])
        picked = None
        for a in ordered:
            tr = planner.apply(state, a)
            if tr.valid and can_place(tr.state):
                picked = (a, tr)
                break
        if picked is None:
            raise ExperimentError(f"{part.name}: no valid pick grasp after the planned sequence from which "
                                  "placing at the target is valid")
        actions.append(picked[0])
        states.append(picked[1].state)
        state = picked[1].state
    place = place_at_target(state)
    tr = planner.apply(state, place)
    if not tr.valid:
        raise ExperimentError(f"{part.name}: placing at the target is invalid: {tr.reasons}")
    actions.append(place)
    states.append(tr.state)
    predicted = tuple(s.belief for s in states)
    return PlannedSequence(tuple(actions), predicted, method, time.perf_counter() - t0), n_planned, planned_score


@dataclass
class PartCampaign:
    """Result of one part: JSON-ready summary and the calibration outcomes."""

    summary: dict
    outcomes: list


def run_part(part_name: str, *, trials: int, seed: int = 0, workers: int = 2, depth: int = 3,
             max_evaluations: int | None = DEFAULT_MAX_EVALUATIONS,
             options: _trials.SimOptions | None = None, progress: bool = True,
             method: str = "planner", campaign: CampaignOptions | None = None) -> PartCampaign:
    """The §VI campaign of one part (``campaign``: backend and results file, see `run_campaign`)."""
    if part_name not in PARTS:
        raise ValueError(f"part must be one of {PARTS}, got {part_name!r}")
    options = options or _trials.SimOptions()
    t0 = time.perf_counter()
    part = get_part(part_name)
    P = set_pose(part)
    target = np.eye(4)
    target[:3, 3] = TARGET_OFFSET
    target = target @ P
    prior = planning_prior(part, P)
    sequence, n_planned, planned_score = plan_pick_place(part, prior, target, depth=depth, seed=seed,
                                                         max_evaluations=max_evaluations,
                                                         method=method)
    starts = sample_starts(part, P, trials, seed)
    _trials.prepare_part_assets(part_name)
    actions = tuple((a.kind, a.X_WG.tolist(), a.label) for a in sequence.actions)
    tasks = [(i, (seed * 100_003 + i, X.tolist())) for i, X in enumerate(starts)]
    campaign = campaign or CampaignOptions()
    results, pool = run_campaign(f"pick-place {part_name}", _trials.run_sequence_trial, tasks, workers=workers,
                                 progress=progress, init=_trials.init_sequence_worker,
                                 initargs=(part_name, actions, (prior.mean.tolist(), prior.cov.tolist()), options),
                                 options=campaign)
    keys = KEY_POINTS[part_name]
    expected = np.stack([(target @ part.subframes[k])[:3, 3] for k in keys])
    errors = np.full(trials, np.nan)
    failures = []
    last = len(sequence.actions) - 1
    for r in results:
        if not r.ok:
            failures.append({"trial": r.trial, "reason": f"trial raised: {r.reason}"})
            continue
        steps = r.value["steps"]
        bad = next((s for s in steps if s["status"] != "ok"), None)
        if bad is not None or len(steps) <= last:
            why = f"{bad['kind']} ({bad['label']}): {bad['status']}: {bad['reason']}" if bad else "not executed"
            failures.append({"trial": r.trial, "reason": why})
            continue
        X = np.asarray(steps[last]["X_WO"])
        d = np.linalg.norm(np.stack([(X @ part.subframes[k])[:3, 3] for k in keys]) - expected, axis=1)
        errors[r.trial] = float(d.max())
        if errors[r.trial] > TOLERANCES[0]:
            failures.append({"trial": r.trial, "reason": f"key point error {errors[r.trial] * 1e3:.2f} mm > "
                                                           f"{TOLERANCES[0] * 1e3:g} mm ({', '.join(keys)}: "
                                                           + ", ".join(f"{v * 1e3:.2f}" for v in d) + " mm)"})
    ok = np.nan_to_num(errors, nan=np.inf)
    sim_t, wall_t = _trials.timing(results)
    summary = {
        "part": part_name,
        "trials": trials,
        "sequence": [{"kind": a.kind, "label": a.label, "X_WG_xyzrpy": se3.matrix_to_xyzrpy(a.X_WG).tolist()}
                     for a in sequence.actions],
        "planned_actions": n_planned,
        "planned_score": planned_score,
        "score_threshold": THRESHOLD,
        "threshold_met": bool(planned_score < THRESHOLD),
        "method": method,
        "success_rate": float(np.mean(ok <= TOLERANCES[0])),
        "within_3mm_rate": float(np.mean(ok <= TOLERANCES[1])),
        "paper_success_rate": PAPER_RESULT[part_name],
        "key_points": list(keys),
        "error_mm": {"median": float(np.nanmedian(errors) * 1e3) if np.any(np.isfinite(errors)) else None,
                     "max": float(np.nanmax(errors) * 1e3) if np.any(np.isfinite(errors)) else None,
                     "per_trial": [None if not np.isfinite(e) else float(e * 1e3) for e in errors]},
        "failures": failures,
        "planning_time_s": sequence.planning_time_s,
        "wall_time_s": time.perf_counter() - t0,
        "real_time_factor": sim_t / wall_t if wall_t > 0 else None,
        "trials_per_minute": 60.0 * pool.trials_run / pool.wall_time_s if pool.trials_run else None,
        "backend": campaign.backend,
        "workers": pool.workers,
        "trials_resumed": trials - pool.trials_run,
    }
    return PartCampaign(summary, _trials.step_outcomes(results))


def run(parts: tuple[str, ...] = PARTS, *, trials: int = 100, seed: int = 0, workers: int = 2, depth: int = 3,
        max_evaluations: int | None = DEFAULT_MAX_EVALUATIONS, options: _trials.SimOptions | None = None,
        progress: bool = True, method: str = "planner", campaign: CampaignOptions | None = None) -> dict:
    """The §VI campaign over ``parts``; JSON-ready result."""
    t0 = time.perf_counter()
    per_part, outcomes = {}, []
    for name in parts:
        c = run_part(name, trials=trials, seed=seed, workers=workers, depth=depth, max_evaluations=max_evaluations,
                     options=options, progress=progress, method=method, campaign=campaign)
        per_part[name] = c.summary
        outcomes += c.outcomes
    total = sum(p["trials"] for p in per_part.values())
    wall = time.perf_counter() - t0
    rtf = [p["real_time_factor"] for p in per_part.values() if p["real_time_factor"]]
    return {
        "experiment": "pick_place",
        "trials": total,
        "seed": seed,
        "success_rate": sum(p["success_rate"] * p["trials"] for p in per_part.values()) / total,
        "within_3mm_rate": sum(p["within_3mm_rate"] * p["trials"] for p in per_part.values()) / total,
        "per_part": per_part,
        "failures": [{"part": n, **f} for n, p in per_part.items() for f in p["failures"]],
        "calibration": calibration_table(outcomes),
        "wall_time_s": wall,
        "real_time_factor": float(np.mean(rtf)) if rtf else None,
        "trials_per_minute": 60.0 * sum(p["trials"] - p["trials_resumed"] for p in per_part.values()) / wall,
        "backend": (campaign or CampaignOptions()).backend,
        "trials_resumed": sum(p["trials_resumed"] for p in per_part.values()),
    }


def format_report(result: dict) -> str:
    """Human-readable summary of :func:`run`."""
    lines = [f"pick and place (paper §VI), seed {result['seed']}: success (≤ 1 mm) {result['success_rate']:.1%}, "
             f"≤ 3 mm {result['within_3mm_rate']:.1%} over {result['trials']} trials"]
    for name, p in result["per_part"].items():
        seq = " → ".join(f"{s['kind']}({s['label']})" for s in p["sequence"])
        med = "-" if p["error_mm"]["median"] is None else f"{p['error_mm']['median']:.2f}"
        lines.append(f"  {name:<14} {p['success_rate']:6.1%} ≤1 mm, {p['within_3mm_rate']:6.1%} ≤3 mm "
                     f"(paper {p['paper_success_rate']:.1%}), median error {med} mm, {p['trials']} trials; {seq}")
        if not p.get("threshold_met", True):
            lines.append(f"  {'':<14} no sequence reached the score threshold {p['score_threshold']:g}: ran the "
                         f"lowest-score one ({p['planned_score']:.3g})")
    for f in result["failures"]:
        lines.append(f"  failure {f['part']} trial {f['trial']}: {f['reason']}")
    lines.append(format_table(result["calibration"]))
    rtf = result["real_time_factor"]
    lines.append(f"  wall {result['wall_time_s']:.1f} s, {result['trials_per_minute']:.2f} trials/min, "
                 f"real-time factor {'-' if rtf is None else f'{rtf:.2f}'}")
    return "\n".join(lines)
