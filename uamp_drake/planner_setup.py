"""The standard planner set-up of ``uamp plan``, ``uamp table1``, the demo and the experiments (paper §IV-A).

The start (ALGORITHMS.md §7.2): the gripper points straight down (``G₀ = Ry(π/2)`` at the origin), the part is
nominally held at its initial grasp (``default_grasp`` for base and both panels, ``grasp_1`` otherwise) with
``Σ₀ = diag(1e-5 ×3, 1e-3 ×3)`` in the gripper frame G, and is then grasped: :func:`initial_state` is the grasp
update of that prior. :func:`standard_setup` binds the five action models to the table (support ``z = 0``), the
default camera and a gripper, with the table-collision validity check; :func:`load_part` loads a built-in or a
real-CAD part. Metres, radians.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from uamp_drake import se3
from uamp_drake.belief import PoseBelief
from uamp_drake.camera import DEFAULT_LOOK_TARGET_W, default_camera
from uamp_drake.gripper import GripperModel
from uamp_drake.part import WRS_PART_NAMES, Part, PartError, load_wrs_parts
from uamp_drake.parts import get_part
from uamp_drake.planner import PlannerState, default_action_models
from uamp_drake.scene_query import Environment, SceneQuery, gripper_pad_boxes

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


def start_grasp_name(part: Part) -> str:
    """The grasp a part is held at when planning starts: a WRS part's initial grasp (ALGORITHMS.md §7.3), any
    other part's (an own mesh's) first, best-ranked grasp. A `PartError` names what is missing."""
    name = initial_grasp_name(part.name)
    if name in part.grasps:
        return name
    if part.name in WRS_PART_NAMES:
        raise PartError(f"part {part.name!r} has no grasp {name!r} to start from (its grasps: "
                        f"{', '.join(part.grasps) or 'none'}); add it to the part's grasp_points")
    if not part.grasps:
        raise PartError(f"part {part.name!r} has no grasp to start from; add grasp_points or use --grasps auto")
    return next(iter(part.grasps))


def initial_state(part: Part, grasp_model: Callable, rng: np.random.Generator, *, grasp_name: str | None = None,
                  X_WG0: np.ndarray | None = None) -> tuple[PlannerState, float]:
    """Held state after the initial grasp: prior ``(X_OG⁻¹, Σ₀)`` in G, grasped at ``X_WG0``, failures dropped.

    ``grasp_model(belief_GO, X_WG, rng) -> ActionResult`` is the grasp update with its parameters bound;
    ``grasp_name`` defaults to :func:`start_grasp_name`, ``X_WG0`` to :func:`gripper_pointing_down` (``G₀``).
    Returns the state and the fraction of prior particles whose grasp failed.
    """
    grasp_name = start_grasp_name(part) if grasp_name is None else grasp_name
    if grasp_name not in part.grasps:
        raise KeyError(f"part {part.name!r} has no grasp {grasp_name!r}; grasps are {list(part.grasps)}")
    G0 = gripper_pointing_down() if X_WG0 is None else np.asarray(X_WG0, dtype=float)
    prior = PoseBelief(se3.inverse(part.grasps[grasp_name]), SIGMA0, "G")
    result = grasp_model(prior, G0, rng)
    if result.belief is None:
        raise RuntimeError(f"{part.name}: every particle of the initial grasp {grasp_name!r} failed "
                           f"({', '.join(result.reasons)})")
    return PlannerState(result.belief, G0, True), result.failure_fraction


class HullProxy:
    """The convex hull of a part as a triangle mesh (``vertices``, ``faces``, ``hull_vertices``, ``cog``), for
    rendering Look silhouettes quickly while planning."""

    def __init__(self, part: Part) -> None:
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


def table1_gripper() -> GripperModel:
    """The gripper of the Table I harness: :class:`uamp_drake.gripper.GripperModel` with
    :data:`TABLE1_MAX_OPENING` (pads, reach and widths are the defaults)."""
    return GripperModel(max_opening=TABLE1_MAX_OPENING)


def standard_setup(part: Part, *, validity: Callable | None = None, collision_check: bool = True,
                   gripper: GripperModel | None = None,
                   ) -> tuple[dict[str, Callable], np.ndarray, float, Callable | None]:
    """The action models, look point, pusher half width and validity check used for Table I.

    Gripper: ``gripper``, default :class:`uamp_drake.gripper.GripperModel` defaults (the physical 85 mm opening;
    :func:`uamp_drake.experiments.table1.run_table1` and ``uamp plan`` pass :func:`table1_gripper`). Touch: a table
    whose top is the support plane ``z = 0`` (exact numpy distance, the part's hull against the table),
    :data:`TOUCH_PARTICLES` particles. Look: :func:`uamp_drake.camera.default_camera` at a quarter of its resolution
    rendering the part's convex hull, parts presented at its look target. Validity: the gripper pads at the action
    pose must not penetrate the table (Drake SceneGraph query), unless ``collision_check`` is False.
    """
    gripper = GripperModel() if gripper is None else gripper
    environment = Environment.table(0.0)
    models = default_action_models(
        part, gripper=gripper, support_z=0.0, environment=environment,
        camera=default_camera().scaled(LOOK_SCALE), touch_options={"backend": "numpy"}, n_touch=TOUCH_PARTICLES,
        look_part=HullProxy(part),
    )
    if validity is None and collision_check:
        validity = table_collision_check(part, gripper, environment)
    return models, DEFAULT_LOOK_TARGET_W, float(gripper.half_width), validity


def table_collision_check(part: Part, gripper: GripperModel, environment: Environment) -> Callable:
    """Validity check: False when the gripper pads at ``action.X_WG`` penetrate the table (Drake query)."""
    query = SceneQuery(part, environment, pad_boxes=gripper_pad_boxes(0.0, gripper=gripper))

    def valid(state, action) -> bool:
        return not query.gripper_collides(action.X_WG, None)

    return valid


_LOADED_PARTS: dict[tuple[str, str | None], Part] = {}


def load_part(name: str, cad: str | None = None) -> Part:
    """The built-in part ``name`` (``cad`` None) or the real-CAD part ``name`` of the WRS-style folder ``cad``;
    loaded once per process (the Table I workers load each part once for all its seeds)."""
    key = (name, cad)
    if key not in _LOADED_PARTS:
        _LOADED_PARTS[key] = get_part(name) if cad is None else load_wrs_parts(cad, (name,))[name]
    return _LOADED_PARTS[key]
