"""Paper §V: the bearing plate on the table, planned grasp → place → push vs the control grasp → place.

Setup. ``panel_bearing`` lies flat (base plate down, part frame axes = world axes) with its bounding-box centre at
``CENTRE_W``. Prior: ``Σ = diag(1e-4, 1e-4, 0, 0, 0, 1e-4)`` (x, y in m², yaw in rad²) of a perturbation in a frame
with world axes at the part's centre of mass (yaw about the vertical through the CoG), i.e. the world-frame belief
``(X̄_WO, Ad(X_WC) Σ Ad(X_WC)ᵀ)``. Trial starts are samples of that belief (seeded per trial).

Sequences. The planned sequence comes from the planner (``method="planner"``: uniform-cost search over
grasp/place/push, depth 3, goal = released in the start orientation with score < 1e-3) or is built the paper's
way (``method="paper"``: default grasp → place on the original face → the best push over every edge of the
projected hull — no random subset, so the sequence does not hinge on which edges a seeded draw happens to offer).
The control is the same grasp and place without the push. Both are planned open loop from the prior mean and
executed closed loop in the Drake station; because the control is exactly the first two actions of the planned
sequence, one simulation per start pose yields both arms (the state after the place *is* the control's outcome —
identical to running it separately, the simulation being deterministic).

Success (paper): both bottom screw holes within 2 mm of the position the sequence's final belief predicts.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from uamp_drake import se3
from uamp_drake.belief import PoseBelief
from uamp_drake.errors import UampError
from uamp_drake.experiments import _trials
from uamp_drake.experiments.calibration import calibration_table, format_table
from uamp_drake.experiments.campaign import CampaignOptions, run_campaign
from uamp_drake.feasibility import resting_tipping_angle
from uamp_drake.parts import get_part
from uamp_drake.planner import Action, Planner, PlannerState, pose_goal
from uamp_drake.planner_setup import standard_setup

PART = "panel_bearing"
PRIOR_COV = np.diag([1e-4, 1e-4, 0.0, 0.0, 0.0, 1e-4])
"""Paper §V prior (x, y [m²], yaw [rad²]) about the part's CoG, world axes."""
CENTRE_W = (0.45, 0.0)
"""World (x, y) of the plate's bounding-box centre at the nominal start [m]."""
HOLES = ("bottom_screw_hole_1", "bottom_screw_hole_2")
TOLERANCE = 2e-3
"""Success radius of each hole about its predicted position [m]."""
PAPER_RESULT = {"planned": 0.97, "control": 0.15}


class ExperimentError(UampError, RuntimeError):
    """The experiment cannot be set up (no plan, unexpected sequence)."""


def nominal_pose(part, centre_xy: tuple[float, float] = CENTRE_W) -> np.ndarray:
    """X̄_WO: part axes = world axes, bounding-box centre over ``centre_xy``, lowest vertex on z = 0."""
    lo, hi = np.asarray(part.mesh.bounds, dtype=float)
    X = np.eye(4)
    X[:2, 3] = np.asarray(centre_xy, dtype=float) - (lo[:2] + hi[:2]) / 2
    X[2, 3] = -lo[2]
    return X


def prior_belief(part, X_WO: np.ndarray, cov_C: np.ndarray = PRIOR_COV) -> PoseBelief:
    """World belief with covariance ``cov_C`` given in the frame C (world axes, origin at the part's CoG)."""
    X_WC = np.eye(4)
    X_WC[:3, 3] = X_WO[:3, :3] @ np.asarray(part.cog, dtype=float) + X_WO[:3, 3]
    A = se3.adjoint(X_WC)
    return PoseBelief(np.asarray(X_WO, dtype=float), A @ cov_C @ A.T, "W")


@dataclass(frozen=True)
class PlannedSequence:
    """Open-loop actions and the belief predicted after each (frame "G" while held, "W" after release)."""

    actions: tuple[Action, ...]
    predicted: tuple[PoseBelief, ...]
    method: str
    planning_time_s: float

    @property
    def kinds(self) -> list[str]:
        return [a.kind for a in self.actions]


def extrinsic_planner(part, seed: int = 0, n_push: int | None = 10, *,
                      min_tipping_angle: float | None = None) -> Planner:
    """A planner with the real grasp/place/push models, the Table I table-collision check, ``n_push`` push edges
    (None: every edge).

    ``min_tipping_angle`` [rad]: if given, places whose predicted rest (held belief mean) topples at a smaller tilt
    (`uamp_drake.feasibility.resting_tipping_angle`) are invalid too — a narrow rest falls when the pads open.
    """
    models, _, half_width, validity = standard_setup(part)
    models = {k: v for k, v in models.items() if k in ("grasp", "place", "push")}
    if min_tipping_angle is not None:
        collision_free = validity

        def validity(state, action) -> bool:
            if state is not None and state.grasped and action.kind == "place":
                X_WO = np.asarray(action.X_WG, dtype=float) @ np.asarray(state.belief.mean, dtype=float)
                if resting_tipping_angle(part, X_WO) < min_tipping_angle:
                    return False
            return collision_free(state, action)
    return Planner(part, models, seed=seed, pusher_half_width=half_width, validity=validity, n_push=n_push)


def _same_orientation_index(states: list[PlannerState], R_ref: np.ndarray) -> int:
    angles = [np.linalg.norm(se3.so3_log(R_ref.T @ s.belief_W.mean[:3, :3])) for s in states]
    return int(np.argmin(angles))


def plan_sequence(part, prior: PoseBelief, *, method: str = "planner", seed: int = 0,
                  n_push: int | None = 10) -> PlannedSequence:
    """The planned grasp → place → push for ``prior`` (world belief of the released part); see the module doc.

    ``n_push``: push candidates per state of the planner's search (a seeded random subset of the projected hull's
    edges; None: every edge). The paper method always considers every edge.
    """
    t0 = time.perf_counter()
    planner = extrinsic_planner(part, seed, n_push if method == "planner" else None)
    root = PlannerState(prior, np.eye(4), False)
    if method == "planner":
        goal = pose_goal(prior.mean, 0.1, 0.1, grasped=False)
        plan = planner.best_plan(root, 3, action_set="extrinsic", goal=goal, threshold=1e-3)
        if plan is None or not plan.score < 1e-3:
            raise ExperimentError("the planner found no sequence of <= 3 actions that removes the uncertainty")
        actions = plan.actions
        predicted = tuple(s.state.belief for s in plan.steps)
    elif method == "paper":
        grasps = [a for a in planner.candidates(root, ["grasp"]) if a.label == "default_grasp"]
        if not grasps:
            raise ExperimentError(f"{part.name}: no top-down default_grasp candidate")
        grasp = planner.apply(root, grasps[0])
        if not grasp.valid:
            raise ExperimentError(f"default grasp invalid: {grasp.reasons}")
        places = [(a, planner.apply(grasp.state, a)) for a in planner.candidates(grasp.state, ["place"])]
        places = [(a, t) for a, t in places if t.valid]
        if not places:
            raise ExperimentError("no valid place after the default grasp")
        a_place, place = places[_same_orientation_index([t.state for _, t in places], prior.mean[:3, :3])]
        pushes = [(a, planner.apply(place.state, a)) for a in planner.candidates(place.state, ["push"])]
        pushes = [(a, t) for a, t in pushes if t.valid]
        if not pushes:
            raise ExperimentError("no valid push after the place")
        a_push, push = min(pushes, key=lambda at: at[1].score)
        actions = (grasps[0], a_place, a_push)
        predicted = (grasp.state.belief, place.state.belief, push.state.belief)
    else:
        raise ValueError(f"method must be 'planner' or 'paper', got {method!r}")
    if [a.kind for a in actions[:2]] != ["grasp", "place"]:
        raise ExperimentError(f"the control needs a plan starting grasp → place, got {[a.kind for a in actions]}")
    return PlannedSequence(tuple(actions), predicted, method, time.perf_counter() - t0)


# ------------------------------------------------------------------------------------------------ workers


def hole_positions(part, X_WO: np.ndarray, holes: tuple[str, ...] = HOLES) -> np.ndarray:
    """World positions (H, 3) of the named subframes of ``part`` at pose ``X_WO``."""
    return np.stack([(X_WO @ part.subframes[h])[:3, 3] for h in holes])


@dataclass
class ArmResult:
    """Per-trial hole offsets from the prediction (N, H, 3) [m] (NaN when not reached) and success flags."""

    offsets: np.ndarray
    success: np.ndarray
    reasons: list[str | None]


def _evaluate_arm(part, results: list[_trials.TrialResult], step: int, predicted: PoseBelief) -> ArmResult:
    expected = hole_positions(part, predicted.mean)
    n = len(results)
    offsets = np.full((n, len(HOLES), 3), np.nan)
    success = np.zeros(n, dtype=bool)
    reasons: list[str | None] = []
    for i, r in enumerate(results):
        if not r.ok:
            reasons.append(f"trial raised: {r.reason}")
            continue
        steps = r.value["steps"]
        failed = next((s for s in steps[: step + 1] if s["status"] != "ok"), None)
        if failed is not None or len(steps) <= step:
            reasons.append(f"{failed['kind']}: {failed['status']}: {failed['reason']}" if failed else "not executed")
            continue
        offsets[i] = hole_positions(part, np.asarray(steps[step]["X_WO"])) - expected
        dist = np.linalg.norm(offsets[i], axis=1)
        success[i] = bool(np.all(dist <= TOLERANCE))
        reasons.append(None if success[i] else
                       "hole offsets " + ", ".join(f"{d * 1e3:.2f}" for d in dist)
                       + f" mm exceed {TOLERANCE * 1e3:g} mm")
    return ArmResult(offsets, success, reasons)


def run(*, trials: int = 100, seed: int = 0, workers: int = 2, method: str = "planner",
        options: _trials.SimOptions | None = None, progress: bool = True,
        campaign: CampaignOptions | None = None) -> dict:
    """The whole §V campaign; returns the JSON-ready result dict (see :func:`format_report`).

    ``campaign``: backend (local pool or Ray) and results file (`uamp_drake.experiments.campaign`).
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    options = options or _trials.SimOptions()
    t0 = time.perf_counter()
    part = get_part(PART)
    X_nom = nominal_pose(part)
    prior = prior_belief(part, X_nom)
    sequence = plan_sequence(part, prior, method=method, seed=seed)
    starts = [prior.sample(1, _trials.trial_rng(seed, i))[0] for i in range(trials)]
    _trials.prepare_part_assets(PART)
    actions = tuple((a.kind, a.X_WG.tolist(), a.label) for a in sequence.actions)
    tasks = [(i, (seed * 100_003 + i, X.tolist())) for i, X in enumerate(starts)]
    prior_lists = (prior.mean.tolist(), prior.cov.tolist())
    campaign = campaign or CampaignOptions()
    results, pool = run_campaign("bearing-plate", _trials.run_sequence_trial, tasks, workers=workers,
                                 progress=progress, init=_trials.init_sequence_worker,
                                 initargs=(PART, actions, prior_lists, options), options=campaign)
    last = len(sequence.actions) - 1
    planned = _evaluate_arm(part, results, last, sequence.predicted[last])
    control = _evaluate_arm(part, results, 1, sequence.predicted[1])
    outcomes = _trials.step_outcomes(results)
    sim_t, wall_t = _trials.timing(results)
    wall = time.perf_counter() - t0
    return {
        "experiment": "bearing_plate",
        "trials": trials,
        "seed": seed,
        "method": method,
        "sequence": [{"kind": a.kind, "label": a.label, "X_WG_xyzrpy": se3.matrix_to_xyzrpy(a.X_WG).tolist()}
                     for a in sequence.actions],
        "control_sequence": sequence.kinds[:2],
        "success_rate": float(planned.success.mean()),
        "control_success_rate": float(control.success.mean()),
        "paper": PAPER_RESULT,
        "tolerance_mm": TOLERANCE * 1e3,
        "failures": [{"trial": i, "reason": why} for i, why in enumerate(planned.reasons) if why],
        "control_failures": [{"trial": i, "reason": why} for i, why in enumerate(control.reasons) if why],
        "hole_offsets_mm": {"planned": (planned.offsets * 1e3).tolist(), "control": (control.offsets * 1e3).tolist()},
        "calibration": calibration_table(outcomes),
        "planning_time_s": sequence.planning_time_s,
        "wall_time_s": wall,
        "pool_wall_time_s": pool.wall_time_s,
        "backend": campaign.backend,
        "workers": pool.workers,
        "cores": pool.cores,
        "trials_resumed": trials - pool.trials_run,
        "real_time_factor": sim_t / wall_t if wall_t > 0 else None,
        "trials_per_minute": 60.0 * pool.trials_run / pool.wall_time_s if pool.trials_run else None,
        "sim_options": {"time_step": options.time_step, "control_period": options.control_period},
    }


def format_report(result: dict) -> str:
    """Human-readable summary of :func:`run`'s result."""
    seq = " → ".join(f"{s['kind']}({s['label']})" for s in result["sequence"])
    lines = [
        f"bearing plate (paper §V), {result['trials']} trials, seed {result['seed']}, sequence from "
        f"{result['method']}: {seq}",
        f"  planned  success {result['success_rate']:6.1%}   (paper {result['paper']['planned']:.0%})",
        f"  control  success {result['control_success_rate']:6.1%}   (paper {result['paper']['control']:.0%}; "
        f"grasp → place)",
        f"  success = both bottom screw holes within {result['tolerance_mm']:g} mm of the predicted position",
    ]
    for f in result["failures"]:
        lines.append(f"  planned failure, trial {f['trial']}: {f['reason']}")
    lines.append(format_table(result["calibration"]))
    rate = "-" if result["trials_per_minute"] is None else f"{result['trials_per_minute']:.2f}"
    rtf = "-" if result["real_time_factor"] is None else f"{result['real_time_factor']:.2f}"
    where = f"on cores {result['cores']}" if result["backend"] == "local" else "on Ray"
    resumed = f", {result['trials_resumed']} trial(s) resumed from the results file" if result["trials_resumed"] else ""
    lines.append(f"  wall {result['wall_time_s']:.1f} s (planning {result['planning_time_s']:.1f} s), "
                 f"{result['workers']} worker(s) {where}, {rate} trials/min, real-time factor {rtf}{resumed}")
    return "\n".join(lines)


def plot(result: dict, path: str) -> None:
    """Fig. 6-style scatter: each hole's offset from its predicted position (mm), planned blue, control red."""
    import matplotlib  # imported for the plot only (seconds to load): the campaign runs without it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5))
    r = result["tolerance_mm"]
    for h, ax in enumerate(axes):
        for arm, colour in (("control", "tab:red"), ("planned", "tab:blue")):
            off = np.asarray(result["hole_offsets_mm"][arm], dtype=float).reshape(-1, len(HOLES), 3)[:, h]
            ax.scatter(off[:, 0], off[:, 1], s=10, c=colour, alpha=0.7, label=arm)
        ax.add_patch(plt.Circle((0, 0), r, fill=False, color="k", lw=1))
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{HOLES[h]}")
        ax.set_xlabel("x offset [mm]")
        ax.set_ylabel("y offset [mm]")
        ax.grid(True, lw=0.3)
    axes[0].legend(loc="upper right")
    fig.suptitle(f"bearing plate: hole offsets from prediction ({result['trials']} trials; circle {r:g} mm); "
                 f"planned {result['success_rate']:.0%}, control {result['control_success_rate']:.0%}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
