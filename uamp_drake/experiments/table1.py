"""Table I of the paper (§IV): remaining uncertainty after 0–3 actions for 13 parts and 3 action sets.

Setup (paper §IV-A, ALGORITHMS.md §7.2): the gripper points straight down (``G₀ = Ry(π/2)`` at the origin), the
part is nominally held at its initial grasp (``default_grasp`` for base and both panels, ``grasp_1`` otherwise),
``Σ₀ = diag(1e-5 ×3, 1e-3 ×3)`` in the gripper frame, and the part is then grasped: the initial belief is the
grasp update of that prior, with failed particles dropped (not fatal). The planner then enumerates every sequence
of up to 3 actions and keeps, for each length, the best score among sequences that end with the part held.

The paper's table is one stochastic run of an unreleased configuration (ALGORITHMS.md §7.5), so the comparison is
qualitative: a dash vs a number, ≈0 (≤ 1e-3) vs not. Every such difference gets a reason string.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uamp_drake import se3
from uamp_drake.belief import PoseBelief
from uamp_drake.planner import Plan, Planner, PlannerState, default_action_models

PART_ORDER: tuple[str, ...] = (
    "base", "panel_motor", "panel_bearing", "motor", "motor_pulley", "bearing", "shaft", "end_cap",
    "bearing_spacer", "output_pulley", "idler_spacer", "idler_pulley", "idler_pin",
)
SET_ORDER: tuple[str, ...] = ("all", "extrinsic", "static")
#: paper's Table I (rows 0..3 actions); None is the paper's dash ("no plan")
PAPER_TABLE1: dict[str, dict[str, list[float | None]]] = {}
_PAPER_ROWS = {
    "all": [
        [0.4983, 1.1948, 2.2824, 1.6638, 0.3440, 0.3896, 0.3793, 0.3379, 0.3407, 2.1745, 0.3289, 0.3466, 0.3122],
        [0.2507, 0.7935, 1.4756, 1.2526, 0.2952, 0.3574, 0.2824, 0.2934, 0.3004, 0.6000, 0.2830, 0.3144, 0.3050],
        [0.0388, 0.0362, 0.0549, 0.9321, 0.0003, 0.0004, 0.2000, 0.0007, 0.0013, 0.0294, 0.0003, 0.0001, 0.0002],
        [0.0035, 0.0000, 0.0000, 0.6867, 0.0000, 0.0000, 0.1461, 0.0000, 0.0000, 0.0013, 0.0000, 0.0000, 0.0000],
    ],
    "extrinsic": [
        [0.4983, 1.1948, 2.2824, 1.6638, 0.3440, 0.3896, 0.3793, 0.3379, 0.3407, 2.1745, 0.3289, 0.3466, 0.3122],
        [None] * 13,
        [0.0388, 0.0362, 0.0549, None, 0.0003, 0.0004, None, 0.0007, 0.0013, 0.0294, 0.0003, 0.0001, 0.0002],
        [0.0216, 0.0000, 0.0000, None, 0.0000, 0.0000, None, 0.0000, 0.0000, 0.0013, 0.0000, 0.0000, 0.0000],
    ],
    "static": [
        [0.4983, 1.1948, 2.2824, 1.6638, 0.3440, 0.3896, 0.3793, 0.3379, 0.3407, 2.1745, 0.3289, 0.3466, 0.3122],
        [0.2507, 0.2812, 1.4756, 1.2526, 0.2952, 0.3574, 0.2824, 0.2934, 0.3004, 0.6000, 0.2830, 0.3144, 0.3050],
        [0.1544, 0.1899, 0.9638, 0.9321, 0.2976, 0.3380, 0.2000, 0.2696, 0.2588, 0.3979, 0.2220, 0.2778, 0.3259],
        [0.1104, 0.1294, 0.6532, 0.6867, 0.2802, 0.3419, 0.1461, 0.2168, 0.1944, 0.0796, 0.2008, 0.2678, 0.3260],
    ],
}
for _col, _name in enumerate(PART_ORDER):
    PAPER_TABLE1[_name] = {s: [_PAPER_ROWS[s][k][_col] for k in range(4)] for s in SET_ORDER}

ZERO = 1e-3
"""A score at or below this counts as "uncertainty eliminated" (the paper prints 0.0000 .. 0.0013)."""
SIGMA0 = np.diag([1e-5] * 3 + [1e-3] * 3)
"""Initial covariance in the gripper frame [m², rad²] (paper §IV-A)."""


def initial_grasp_name(part_name: str) -> str:
    """The grasp the part is initially held at (ALGORITHMS.md §7.3)."""
    return "default_grasp" if part_name in ("base", "panel_motor", "panel_bearing") else "grasp_1"


def gripper_pointing_down() -> np.ndarray:
    """``G₀ = Ry(π/2)`` at the world origin: x_G (approach) points down, y_G = +y_W, z_G = +x_W."""
    X = np.eye(4)
    X[:3, :3] = se3.rot_y(np.pi / 2)
    return X


def initial_state(
    part, grasp_model, rng: np.random.Generator, *, grasp_name: str | None = None, X_WG0: np.ndarray | None = None
) -> tuple[PlannerState, float]:
    """Held state after the initial grasp: prior ``(X_OG⁻¹, Σ₀)`` in G, grasped at ``X_WG0``, failures dropped.

    ``grasp_model(belief_GO, X_WG, rng) -> ActionResult`` is the grasp update with its parameters bound;
    ``X_WG0`` defaults to :func:`gripper_pointing_down` (``G₀``). Returns the state and the fraction of prior
    particles whose grasp failed.
    """
    if grasp_name is None:  # the WRS initial grasp; for other parts (own meshes) their first, best-ranked grasp
        grasp_name = initial_grasp_name(part.name)
        if grasp_name not in part.grasps and part.grasps:
            grasp_name = next(iter(part.grasps))
    if grasp_name not in part.grasps:
        raise KeyError(f"part {part.name!r} has no grasp {grasp_name!r}; grasps are {list(part.grasps)}")
    G0 = gripper_pointing_down() if X_WG0 is None else np.asarray(X_WG0, dtype=float)
    prior = PoseBelief(se3.inverse(part.grasps[grasp_name]), SIGMA0, "G")
    result = grasp_model(prior, G0, rng)
    if result.belief is None:
        raise RuntimeError(f"{part.name}: every particle of the initial grasp {grasp_name!r} failed "
                           f"({', '.join(result.reasons)})")
    return PlannerState(result.belief, G0, True), result.failure_fraction


@dataclass
class PartResult:
    """Table I columns of one part for one seed: per set, 4 scores (None = no plan) and 4 action sequences."""

    part: str
    seed: int
    scores: dict[str, list[float | None]]
    sequences: dict[str, list[list[str] | None]]
    labels: dict[str, list[list[str] | None]]
    root_failure_fraction: float
    diagnostics: dict = field(default_factory=dict)
    wall_time_s: float = 0.0


def _plans_to_lists(plans: Sequence[Plan | None]) -> tuple[list, list, list]:
    scores = [None if p is None else float(p.score) for p in plans]
    seqs = [None if p is None else p.kinds for p in plans]
    labels = [None if p is None else [f"{a.kind}:{a.label}" for a in p.actions] for p in plans]
    return scores, seqs, labels


def run_part(
    part,
    *,
    seed: int = 0,
    depth: int = 3,
    sets: Iterable[str] = SET_ORDER,
    models: dict | None = None,
    validity: Callable | None = None,
    looked_point: np.ndarray | None = None,
    pusher_half_width: float | None = None,
) -> PartResult:
    """Table I columns for one part: one planner (shared memo, common random numbers) for every action set."""
    t0 = time.perf_counter()
    if models is None:
        models, looked_point, pusher_half_width, validity = standard_setup(part, validity=validity,
                                                                           gripper=table1_gripper())
    try:
        root, root_failure = initial_state(part, models["grasp"], np.random.default_rng([seed, 7]))
    except RuntimeError as err:  # the initial grasp itself is impossible: no column at all
        none = {s: [None] * (depth + 1) for s in sets}
        return PartResult(part.name, seed, none, dict(none), dict(none), 1.0,
                          {"initial_grasp_error": str(err), "stable_faces": [], "root_candidates": {},
                           "invalid_reasons": {str(err): 1}, "rejected_by_validity": 0},
                          time.perf_counter() - t0)
    planner = Planner(part, models, seed=seed, looked_point=looked_point, validity=validity,
                      pusher_half_width=0.0085 if pusher_half_width is None else pusher_half_width)
    scores, seqs, labels = {}, {}, {}
    # extrinsic and static first: "all" then reuses their memoised evaluations
    for name in sorted(sets, key=lambda s: s == "all"):
        s, q, lab = _plans_to_lists(planner.best_per_depth(root, depth, name))
        scores[name], seqs[name], labels[name] = s, q, lab
    diag = {
        "stable_faces": [f.index for f in planner.faces],
        "root_candidates": {k: sum(a.kind == k for a in planner.candidates(root)) for k in models},
        "evaluations": planner.stats.evaluations,
        "memo_hits": planner.stats.memo_hits,
        "invalid": planner.stats.invalid,
        "rejected_by_validity": planner.stats.rejected_by_validity,
        "seconds_by_kind": {k: round(v, 3) for k, v in planner.stats.seconds_by_kind.items()},
        "evaluations_by_kind": dict(planner.stats.evaluations_by_kind),
        "invalid_reasons": dict(sorted(planner.stats.reasons.items(), key=lambda kv: -kv[1])[:6]),
    }
    return PartResult(part.name, seed, scores, seqs, labels, root_failure, diag, time.perf_counter() - t0)


class HullProxy:
    """The convex hull of a part as a triangle mesh (``vertices``, ``faces``, ``hull_vertices``, ``cog``), for
    rendering Look silhouettes quickly while planning."""

    def __init__(self, part) -> None:
        import trimesh

        hull = trimesh.convex.convex_hull(np.asarray(part.hull_vertices, dtype=float))
        self.name = part.name
        self.vertices = np.asarray(hull.vertices, dtype=float)
        self.faces = np.asarray(hull.faces, dtype=np.int64)
        self.hull_vertices = part.hull_vertices
        self.cog = part.cog


#: Touch particles while planning: with the reference's 10, a binary 2 mm contact band keeps ~2 particles, so the
#: refitted covariance is a starvation artefact (ALGORITHMS.md §10.1 item 5); 50 keep ~10.
TOUCH_PARTICLES = 50
#: Look renders at this fraction of the camera resolution while planning (1920x1080 -> 480x270)
LOOK_SCALE = 0.25


#: Largest pad opening of the Table I harness [m]. The reference has no opening limit; our physical default
#: (:class:`uamp_drake.gripper.GripperModel`, 85 mm) cannot close across the base's 120 mm ``default_grasp``, so
#: the harness admits the paper's grasps with a 150 mm opening (a deliberate setting of the experiment only).
TABLE1_MAX_OPENING = 0.15


def table1_gripper():
    """The gripper of the Table I harness: :class:`uamp_drake.gripper.GripperModel` with
    :data:`TABLE1_MAX_OPENING` (pads, reach and widths are the defaults)."""
    from uamp_drake.gripper import GripperModel

    return GripperModel(max_opening=TABLE1_MAX_OPENING)


def standard_setup(part, *, validity: Callable | None = None, collision_check: bool = True, gripper=None):
    """The action models, look point, pusher half width and validity check used for Table I.

    Gripper: ``gripper``, default :class:`uamp_drake.gripper.GripperModel` defaults (the physical 85 mm opening;
    :func:`run_table1` and ``uamp plan`` pass :func:`table1_gripper`). Touch: a table whose top is the support plane
    ``z = 0`` (exact numpy distance, the part's hull against the table), :data:`TOUCH_PARTICLES` particles. Look:
    :func:`uamp_drake.camera.default_camera` at a quarter of its resolution rendering the part's convex hull,
    parts presented at its look target. Validity: the gripper pads at the action pose must not penetrate the
    table (Drake SceneGraph query), unless ``collision_check`` is False.
    """
    from uamp_drake.camera import DEFAULT_LOOK_TARGET_W, default_camera
    from uamp_drake.gripper import GripperModel
    from uamp_drake.scene_query import Environment

    gripper = GripperModel() if gripper is None else gripper
    environment = Environment.table(0.0)
    models = default_action_models(
        part, gripper=gripper, support_z=0.0, environment=environment,
        camera=default_camera().scaled(LOOK_SCALE), touch_options={"backend": "numpy"}, n_touch=TOUCH_PARTICLES,
        look_part=HullProxy(part),
    )
    if validity is None and collision_check:
        validity = table_collision_check(part, gripper, environment)
    return models, DEFAULT_LOOK_TARGET_W, gripper_half_width(gripper), validity


def gripper_half_width(gripper) -> float:
    """Distance from the gripper frame to the pushing face along z_G: half the pad width [m]."""
    return float(gripper.half_width)


def table_collision_check(part, gripper, environment) -> Callable:
    """Validity check: False when the gripper pads at ``action.X_WG`` penetrate the table (Drake query)."""
    from uamp_drake.scene_query import SceneQuery, gripper_pad_boxes

    pad_width = 2.0 * gripper_half_width(gripper)
    query = SceneQuery(part, environment, pad_boxes=gripper_pad_boxes(0.0, pad_width=pad_width))

    def valid(state, action) -> bool:
        return not query.gripper_collides(action.X_WG, None)

    return valid


# ----------------------------------------------------------------------------------------------------------
# the whole table, in parallel
# ----------------------------------------------------------------------------------------------------------
_WORKER_PARTS: dict = {}


def _load_part(name: str, cad: str | None):
    key = (name, cad)
    if key not in _WORKER_PARTS:
        if cad is None:
            from uamp_drake.parts import get_part

            _WORKER_PARTS[key] = get_part(name)
        else:
            from uamp_drake.part import load_wrs_parts

            _WORKER_PARTS[key] = load_wrs_parts(cad, (name,))[name]
    return _WORKER_PARTS[key]


def _task(args: tuple[str, str | None, int, int, bool]) -> PartResult:
    import warnings

    name, cad, seed, depth, collision_check = args
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        part = _load_part(name, cad)
    models, looked_point, half_width, validity = standard_setup(part, collision_check=collision_check,
                                                                gripper=table1_gripper())
    return run_part(part, seed=seed, depth=depth, models=models, validity=validity, looked_point=looked_point,
                    pusher_half_width=half_width)


#: relative cost of each part (real-CAD timings of docs/table1_wrs2020_seeds5.json), for scheduling the biggest first
_COST_HINT = {"bearing": 10, "panel_bearing": 8, "shaft": 7, "output_pulley": 7, "idler_pin": 5, "panel_motor": 5,
              "motor": 4, "motor_pulley": 4, "idler_pulley": 4, "base": 3, "end_cap": 2, "idler_spacer": 1,
              "bearing_spacer": 1}


def run_table1(
    *,
    cad: str | Path | None = None,
    seeds: Sequence[int] = (0,),
    parts: Sequence[str] = PART_ORDER,
    depth: int = 3,
    processes: int | None = None,
    collision_check: bool = True,
    progress: Callable[[PartResult], None] | None = None,
) -> list[PartResult]:
    """Run every (part, seed) and return the results (any order); ``processes`` defaults to min(2, cpus)."""
    cad = None if cad is None else str(cad)
    tasks = [(p, cad, int(s), depth, collision_check) for s in seeds for p in parts]
    tasks.sort(key=lambda t: -_COST_HINT.get(t[0], 2))
    processes = processes or min(2, os.cpu_count() or 1)
    results: list[PartResult] = []
    if processes <= 1 or len(tasks) == 1:
        for t in tasks:
            results.append(_task(t))
            if progress:
                progress(results[-1])
        return results
    ctx = multiprocessing.get_context("forkserver")
    with ctx.Pool(processes) as pool:
        for r in pool.imap_unordered(_task, tasks):
            results.append(r)
            if progress:
                progress(r)
    return results


# ----------------------------------------------------------------------------------------------------------
# aggregation, comparison with the paper, JSON, plot
# ----------------------------------------------------------------------------------------------------------
def _category(v: float | None) -> str:
    return "none" if v is None else ("zero" if v <= ZERO else "positive")


def difference_reason(part: str, set_name: str, k: int, ours: list[float | None], result: PartResult) -> str:
    """Why our cell (k actions, aggregated over seeds ``ours``) differs qualitatively from the paper's."""
    paper = PAPER_TABLE1[part][set_name][k]
    d = result.diagnostics
    cats = {_category(v) for v in ours}
    head = f"{set_name}, {k} action(s): paper {'-' if paper is None else f'{paper:.4f}'}, ours " + (
        "/".join(sorted(cats)))
    if paper is None and "none" not in cats:
        if k == 1 and set_name == "extrinsic":
            return head + ": impossible with our models (a single extrinsic action cannot end with the part held)"
        return head + (f": we find a valid {k}-action plan ({result.sequences[set_name][k]}); "
                       f"stable hull faces {len(d['stable_faces'])}, root candidates {d['root_candidates']}")
    if paper is not None and "none" in cats:
        return head + (f": no valid {k}-action sequence ends held; stable hull faces {len(d['stable_faces'])}, "
                       f"root candidates {d['root_candidates']}, most frequent invalid-action reasons "
                       f"{d['invalid_reasons']}")
    if paper is not None and paper <= ZERO:
        return head + (f": the best {k}-action plan {result.sequences[set_name][k]} leaves uncertainty; "
                       f"invalid-action reasons {d['invalid_reasons']}, "
                       f"{d['rejected_by_validity']} candidates rejected by the collision check")
    if paper is None:  # the paper has no plan, some seed of ours has one
        return head + f": we find a valid {k}-action plan in some seeds (first seed: {result.sequences[set_name][k]})"
    return head + (f": the best plan {result.sequences[set_name][k]} eliminates the uncertainty "
                   "(extrinsic actions reach a deterministic pose)")


#: Why cells of a (part, set) differ qualitatively from the paper on the real CAD (ALGORITHMS.md §7.5: the paper's
#: table is one run of an unreleased setup). Found by inspecting the candidates and the failing particles; see
#: docs/TABLE1.md. Attached as ``note`` to the cells whose category differs.
CELL_NOTES: dict[tuple[str, str], str] = {
    ("base", "extrinsic"): (
        "every place from the initial grasp is invalid: on face 0 the pad tips, which stick out 15 mm beyond the "
        "held base (the part spans x_G in [-43, -15] mm), go into the table (Drake collision check; the reference "
        "has none); on faces 6 and 7 7-14 % of the particles tip over (30 mrad prior), and one failing particle "
        "makes an action invalid. Consequence of our stricter validity, not a bug."),
    ("panel_motor", "extrinsic"): (
        "3 actions must be place-push-grasp; every push fails because the part's CoG, spread by several mm along "
        "the pushed edge after the place, leaves the closed fingers' pushing face (|center_y| > 6 mm, 'The object "
        "cannot be pushed') for at least one of 100 particles. 2 actions (place-grasp) fail for some seeds when "
        "every grasp has a failing particle. Consequence of the any-particle-fails rule."),
    ("panel_bearing", "extrinsic"): (
        "as panel_motor: every push after a place has a particle whose CoG is outside the 12 mm pushing face "
        "('The object cannot be pushed'), so no place-push-grasp is valid."),
    ("panel_motor", "all"): (
        "the extrinsic place-push-grasp is invalid (see extrinsic), so the best 3-action plan is place-grasp-touch, "
        "which leaves ~1e-3..3e-2."),
    ("panel_bearing", "all"): (
        "the extrinsic place-push-grasp is invalid (see extrinsic); the best is place-grasp-touch at ~1.5e-3, just "
        "above the 1e-3 'zero' threshold."),
    ("bearing_spacer", "extrinsic"): (
        "the 4 mm spacer is held flush with the pad tips (x_G in [-4, 0] mm), so placing it on either end face puts "
        "the pads into the table (Drake collision check); the other stable faces turn the closing axis off "
        "horizontal. No place, hence no extrinsic plan. Consequence of the collision check (a thin part and the "
        "pads), not a bug."),
    ("bearing_spacer", "all"): (
        "extrinsic plans are blocked (see extrinsic); sensing first can shift the held mean so that a place "
        "becomes collision-free in some seeds (e.g. look-place-grasp), otherwise the best is static."),
    ("motor", "extrinsic"): (
        "like the paper there is no 2-action plan; in 2 of 5 seeds a place-push-grasp is valid but ends in a "
        "bimodal belief (score ~30), i.e. no useful plan (the paper's dash)."),
    ("motor", "all"): "no extrinsic sequence is useful (see extrinsic); the best plans are static.",
    ("idler_spacer", "extrinsic"): (
        "seed-dependent: in some seeds every grasp or push after the place has a failing particle."),
    ("idler_spacer", "all"): "seed-dependent (see extrinsic); the other seeds reach ~1e-4 with place-push-grasp.",
    ("idler_pulley", "extrinsic"): "seed-dependent: in some seeds every grasp after the place has a failing particle.",
    ("motor_pulley", "extrinsic"): "seed-dependent: the first seed has no valid place-push-grasp.",
    ("motor_pulley", "all"): "seed-dependent (see extrinsic): mean 1.3e-3, 4 of 5 seeds <= 1e-3.",
    ("bearing", "all"): "borderline: mean 1.0e-3 over seeds (4 of 5 seeds <= 1e-3).",
    ("shaft", "extrinsic"): (
        "we find place-(push-)grasp plans where the paper has none: the reference's released gripper height "
        "(-8.1 mm) makes every shaft grasp miss the cut (ALGORITHMS.md §7.4-7.5); our pads reach the tip frame."),
    ("shaft", "all"): "extrinsic plans exist (see extrinsic) and drive the shaft to ~1e-4; the paper had only static.",
    ("end_cap", "extrinsic"): (
        "2 actions: place-grasp leaves 2-7e-3 (the along-pad coordinate keeps part of its spread), the paper "
        "7e-4; 3 actions agree (~1e-4)."),
    ("end_cap", "all"): "as extrinsic: 2 actions just above 1e-3, 3 actions ~1e-4 as in the paper.",
    ("output_pulley", "all"): (
        "ours is lower than the paper (0.0294 / 0.0013): place-(push-)grasp reaches <= 1e-3 in most seeds."),
    ("output_pulley", "extrinsic"): (
        "seed-dependent at 2 actions; at 3 actions place-push-grasp reaches ~1e-4 where the paper has 0.0013."),
    ("idler_pulley", "all"): (
        "borderline and seed-dependent: place-grasp(-touch) leaves ~1e-3; in seeds without a valid push the best "
        "3-action plan is place-grasp-touch."),
    ("idler_pin", "extrinsic"): "2 actions: place-grasp is ~1e-3 (borderline, seed-dependent); 3 actions ~0.",
    ("idler_pin", "all"): "as extrinsic: borderline at 2 actions, ~0 at 3.",
    ("bearing", "extrinsic"): "borderline: mean 1.0e-3 over seeds (4 of 5 seeds <= 1e-3).",
}
STATIC_NOTE = ("static actions are stronger than in the paper (50 touch particles, exact table distance, "
               "1/4-resolution look on the hull) but never reach <= 1e-3.")


def refresh_differences(report: dict) -> dict:
    """Recompute every cell's ``differences`` and ``note`` of a saved ``uamp table1`` report (e.g. after the
    reason texts changed) from its per-seed scores, first-seed sequences and diagnostics."""
    for part, entry in report["parts"].items():
        if part not in PAPER_TABLE1:
            continue
        sets = [s for s in SET_ORDER if s in entry]
        first = PartResult(part, 0, {s: entry[s]["scores"] for s in sets}, {s: entry[s]["sequences"] for s in sets},
                           {}, 0.0, entry.get("_diagnostics", {}))
        for s in sets:
            cell = entry[s]
            per_seed = cell.get("per_seed", {}).get("scores") or [cell["scores"]]
            reasons = []
            for k in range(min(4, len(per_seed[0]))):
                vals = [v[k] for v in per_seed]
                cats = {_category(v) for v in vals}
                if _category(PAPER_TABLE1[part][s][k]) not in cats:
                    reasons.append(difference_reason(part, s, k, vals, first))
                elif len(cats) > 1:
                    reasons.append(difference_reason(part, s, k, vals, first) + " (varies with the seed)")
            cell["differences"] = reasons
    return annotate(report)


def annotate(report: dict) -> dict:
    """Attach :data:`CELL_NOTES` (or the static note) as ``note`` to every cell with qualitative differences."""
    for part, entry in report["parts"].items():
        for s in SET_ORDER:
            cell = entry.get(s)
            if not cell:
                continue
            cell.pop("note", None)
            if cell.get("differences"):
                note = CELL_NOTES.get((part, s), STATIC_NOTE if s == "static" else None)
                if note:
                    cell["note"] = note
    return report


def aggregate(results: Sequence[PartResult], wall_time_s: float, seeds: Sequence[int]) -> dict:
    """The ``uamp table1`` JSON: per part and set, scores (mean over seeds; None where no seed has a plan),
    sequences (first seed), per-seed values when several seeds, the paper's values and difference reasons."""
    by_part: dict[str, list[PartResult]] = {}
    for r in sorted(results, key=lambda r: r.seed):
        by_part.setdefault(r.part, []).append(r)
    out: dict = {"wall_time_s": wall_time_s, "seeds": list(seeds), "settings": {
        "gripper_max_opening_m": TABLE1_MAX_OPENING, "extrinsic_particles": 100, "touch_particles": TOUCH_PARTICLES,
        "look_particles": 10, "look_scale": LOOK_SCALE, "table_collision_check": "gripper pads vs table (Drake)",
        "depth": max((len(r.scores[s]) - 1 for r in results for s in r.scores), default=0)}, "parts": {}}
    for part in [p for p in PART_ORDER if p in by_part] + sorted(set(by_part) - set(PART_ORDER)):
        runs = by_part[part]
        entry: dict = {}
        for s in runs[0].scores:
            per_seed = [r.scores[s] for r in runs]
            mean, spread, reasons = [], [], []
            for k in range(len(per_seed[0])):
                vals = [v[k] for v in per_seed]
                present = [v for v in vals if v is not None]
                mean.append(float(np.mean(present)) if present else None)
                spread.append(float(np.std(present)) if len(present) > 1 else (0.0 if present else None))
                if part in PAPER_TABLE1 and k < 4:
                    cats = {_category(v) for v in vals}
                    if _category(PAPER_TABLE1[part][s][k]) not in cats:
                        reasons.append(difference_reason(part, s, k, vals, runs[0]))
                    elif len(cats) > 1:
                        reasons.append(difference_reason(part, s, k, vals, runs[0]) + " (varies with the seed)")
            cell = {"scores": mean, "sequences": runs[0].sequences[s], "actions": runs[0].labels[s]}
            if len(runs) > 1:
                cell["spread"] = spread
                cell["per_seed"] = {"scores": per_seed, "sequences": [r.sequences[s] for r in runs]}
            if part in PAPER_TABLE1:
                cell["paper"] = PAPER_TABLE1[part][s]
            cell["differences"] = reasons
            entry[s] = cell
        entry["_diagnostics"] = runs[0].diagnostics | {
            "initial_grasp": initial_grasp_name(part),
            "initial_grasp_failure_fraction": [r.root_failure_fraction for r in runs],
            "time_s": [r.wall_time_s for r in runs],
        }
        out["parts"][part] = entry
    return annotate(out)


def format_table(report: dict) -> str:
    """Text table: rows set × number of actions, columns parts; each cell ``ours (paper)``."""
    parts = list(report["parts"])
    letters = "abcdefghijklm"
    lines = ["Table I — remaining uncertainty (eq. 5); ours = mean over seeds ± spread, (paper)", ""]
    header = f"{'set':<10}{'#':>2} " + "".join(
        f"{'(' + letters[PART_ORDER.index(p)] + ') ' + p[:11] if p in PART_ORDER else p:>27}" for p in parts)
    lines.append(header)
    for s in SET_ORDER:
        if s not in report["parts"][parts[0]]:
            continue
        for k in range(len(report["parts"][parts[0]][s]["scores"])):
            row = f"{s if k == 0 else '':<10}{k:>2} "
            for p in parts:
                cell = report["parts"][p][s]
                v = cell["scores"][k]
                sp = cell.get("spread", [None] * 4)[k]
                ours = "-" if v is None else (f"{v:.4f}" + (f"±{sp:.3f}" if sp else ""))
                per_seed = cell.get("per_seed", {}).get("scores")
                if v is not None and per_seed:
                    n_ok = sum(x[k] is not None for x in per_seed)
                    ours += f"[{n_ok}/{len(per_seed)}]" if n_ok < len(per_seed) else ""
                pv = cell.get("paper", [None] * 4)[k] if k < 4 else None
                paper = "-" if pv is None else f"{pv:.4f}"
                row += f"{ours + ' (' + paper + ')':>27}"
            lines.append(row)
        lines.append("")
    lines.append(f"wall time {report['wall_time_s']:.1f} s, seeds {report['seeds']}; [k/n]: only k of n seeds "
                 "have a plan (the mean is over those)")
    return "\n".join(lines)


def plot_fig4(report: dict, path: str | Path) -> None:
    """Fig. 4-style box plot of the remaining uncertainty after 3 actions per action set, ours beside the paper."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    data, labels, colours = [], [], []
    for s in SET_ORDER:
        ours = [c[s]["scores"][-1] for c in report["parts"].values() if c[s]["scores"][-1] is not None]
        paper = [c[s]["paper"][3] for c in report["parts"].values() if c[s].get("paper", [None] * 4)[3] is not None]
        data += [ours, paper]
        labels += [f"{s}\nours", f"{s}\npaper"]
        colours += ["tab:blue", "tab:gray"]
    box = ax.boxplot(data, patch_artist=True)
    ax.set_xticks(range(1, len(labels) + 1), labels)
    for patch, c in zip(box["boxes"], colours, strict=True):
        patch.set_facecolor(c)
        patch.set_alpha(0.5)
    # Scores span 0 … tens (a two-peaked motor belief): a symmetric log axis keeps the zeros and the spread visible.
    ax.set_yscale("symlog", linthresh=1e-4)
    ax.set_ylim(bottom=0.0)
    ax.set_ylabel("remaining uncertainty after 3 actions (eq. 5, symlog)")
    ax.set_title("Fig. 4: uncertainty after 3 actions, 13 parts")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
