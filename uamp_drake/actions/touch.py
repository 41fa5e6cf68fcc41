"""Touch: Gaussian particle filter on a contact with a known environment body (ALGORITHMS.md §2.4).

The grasped part is moved until it touches an environment body; the gripper pose ``X_WG`` at the moment
of contact is the observation's geometry. Each particle ``X_GO,i`` of the gripper-frame belief is posed
at ``X_WG X_GO,i`` and weighted by the likelihood of "touching the observed body":

* ``"binary"`` (reference): 1 if ``0 <= d < threshold``, else 0, where d is the signed distance between
  the part and the touched body. Penetrating particles (d < -penetration_tolerance) are rejected
  explicitly (the reference's FCL 0.5 returned d = -1 for them; a modern signed distance would let them
  pass an ``|d| < threshold`` test).
* ``"smooth"``: ``exp(-d²/(2 threshold²))`` for non-penetrating particles, else 0.

Particles that penetrate any *other* environment body are rejected too. The weighted particles are
refitted (paper eq. 2–4). When all or all but one particle are rejected ("particle starvation") a typed
:class:`~uamp_drake.belief.LikelihoodSumZeroError` / :class:`~uamp_drake.belief.SingleParticleError` is
raised, optionally after retrying with twice as many fresh particles up to ``max_particles``.

Distances come from Drake (:class:`~uamp_drake.scene_query.SceneQuery`, ``backend="drake"``, default) or
from the vectorised numpy hull-vertex distance (``backend="numpy"``, exact against planes and box faces;
see :mod:`uamp_drake.scene_query`).

Deliberate difference from the reference (§10.1 item 5): :func:`touch_candidates` puts the chosen hull
vertex *on* the support plane, and the planner must touch ``Environment.table(support_z)``, whose top
face is at that same height, so the mean particle is in contact (d = 0) rather than 6 mm inside.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.spatial import ConvexHull

from uamp_drake import se3
from uamp_drake.actions._fit import validate_inputs
from uamp_drake.actions.result import ActionResult
from uamp_drake.belief import (
    LikelihoodSumZeroError,
    PoseBelief,
    SingleParticleError,
    fit_belief,
)
from uamp_drake.scene_query import (
    Environment,
    SceneQuery,
    box_vertex_signed_distance,
    slab_pieces,
)

__all__ = ["part_pieces", "scene_for", "touch_candidates", "touch_likelihood", "touch_update"]

_SCENES: dict[tuple, tuple[object, SceneQuery]] = {}
_MAX_CACHED_SCENES = 16


def part_pieces(part, n_slabs: int = 1) -> list[np.ndarray]:
    """Convex pieces (object frame) used for the part: its hull (``n_slabs=1``) or hull slabs."""
    if n_slabs == 1:
        return [np.asarray(part.hull_vertices, dtype=float)]
    return slab_pieces(part.vertices, part.faces, n_slabs)


def scene_for(part, environment: Environment, n_slabs: int = 1) -> SceneQuery:
    """A cached :class:`SceneQuery` for (part, environment, pieces); building one costs ~0.2 s."""
    key = (id(part), environment.key(), int(n_slabs))
    hit = _SCENES.get(key)
    if hit is not None and hit[0] is part:
        return hit[1]
    if len(_SCENES) >= _MAX_CACHED_SCENES:
        _SCENES.pop(next(iter(_SCENES)))
    scene = SceneQuery(part, environment, convex_pieces=part_pieces(part, n_slabs))
    _SCENES[key] = (part, scene)
    return scene


def _distances(
    part, environment: Environment, X_WO: np.ndarray, backend: str, n_slabs: int = 1
) -> np.ndarray:
    """(N, B) signed distances of the posed part to every environment box."""
    if backend == "drake":
        return scene_for(part, environment, n_slabs).signed_distances(X_WO)
    if backend == "numpy":
        hull = np.concatenate(part_pieces(part, n_slabs))
        return np.stack([box_vertex_signed_distance(hull, X_WO, b) for b in environment.boxes], axis=1)
    raise ValueError(f"backend must be 'drake' or 'numpy', got {backend!r}")


def touch_likelihood(
    distances: np.ndarray,
    touched: int,
    *,
    likelihood: Literal["binary", "smooth"] = "binary",
    threshold: float = 0.002,
    penetration_tolerance: float = 1e-6,
    reject_other_penetration: bool = True,
) -> np.ndarray:
    """Per-particle likelihood from (N, B) signed distances [m] when body index ``touched`` was touched."""
    if not threshold > 0:
        raise ValueError(f"threshold must be positive, got {threshold}")
    d = distances[:, touched]
    checked = distances if reject_other_penetration else distances[:, [touched]]
    no_penetration = np.all(checked >= -penetration_tolerance, axis=1)
    if likelihood == "binary":
        ell = (d < threshold).astype(float)
    elif likelihood == "smooth":
        ell = np.exp(-0.5 * (np.maximum(d, 0.0) / threshold) ** 2)
    else:
        raise ValueError(f"likelihood must be 'binary' or 'smooth', got {likelihood!r}")
    return np.where(no_penetration, ell, 0.0)


def touch_update(
    part,
    belief_GO: PoseBelief,
    X_WG: np.ndarray,
    *,
    environment: Environment,
    observation: str | None = None,
    n_particles: int = 10,
    rng: np.random.Generator,
    likelihood: Literal["binary", "smooth"] = "binary",
    threshold: float = 0.002,
    penetration_tolerance: float = 1e-6,
    backend: Literal["drake", "numpy"] = "drake",
    n_slabs: int = 1,
    reject_other_penetration: bool = True,
    max_particles: int | None = None,
) -> ActionResult:
    """Touch update of a gripper-frame belief.

    Parameters
    ----------
    part : object with ``hull_vertices`` (K,3) [m] in the object frame O.
    belief_GO : belief of the part pose relative to the gripper (frame "G").
    X_WG : (4,4) gripper pose in the world at the moment of contact.
    environment : the static bodies (world frame).
    observation : name of the touched body; ``None`` = the observation expected at the mean (the body
        nearest to the part at the mean pose; used in planning).
    n_particles : particles drawn from the belief (default 10, as the reference).
    rng : random generator for the particle draws.
    likelihood, threshold, penetration_tolerance : see the module notes [m].
    backend : "drake" (SceneGraph signed distance) or "numpy" (hull-vertex fast path).
    n_slabs : 1 = the part is its convex hull; k > 1 = k convex slabs along its longest axis
        (:func:`~uamp_drake.scene_query.slab_pieces`), closer to a non-convex part's surface.
    reject_other_penetration : also reject particles penetrating the bodies not touched (physical;
        the reference checks only the touched body, and its test vector needs ``False``).
    max_particles : if given, on starvation retry with 2x fresh particles while <= max_particles.

    Returns
    -------
    ActionResult with the belief relative to G; no particle "fails" (rejection is a zero likelihood).

    Raises
    ------
    LikelihoodSumZeroError, SingleParticleError
        Particle starvation (after the retries, if enabled).
    """
    X_WG = validate_inputs(belief_GO, X_WG, "particles", n_particles, rng)
    if not isinstance(environment, Environment):
        raise TypeError(f"environment must be an Environment, got {type(environment).__name__}")
    if observation is None:
        d_mean = _distances(part, environment, (X_WG @ belief_GO.mean)[None], backend, n_slabs)[0]
        touched = int(np.argmin(d_mean))
    else:
        if observation not in environment.names:
            raise KeyError(f"touched body {observation!r} is not in the environment {list(environment.names)}")
        touched = environment.names.index(observation)

    n = int(n_particles)
    while True:
        X_GO = belief_GO.sample(n, rng)
        dist = _distances(part, environment, X_WG @ X_GO, backend, n_slabs)
        ell = touch_likelihood(
            dist, touched, likelihood=likelihood, threshold=threshold,
            penetration_tolerance=penetration_tolerance,
            reject_other_penetration=reject_other_penetration,
        )
        try:
            belief = fit_belief(X_GO, ell, initial_mean=belief_GO.mean, frame="G")
        except (LikelihoodSumZeroError, SingleParticleError):
            if max_particles is not None and 2 * n <= max_particles:
                n *= 2
                continue
            raise
        return ActionResult(belief, np.zeros(n, dtype=bool), ())


def _vertex_down_directions(hull_vertices: np.ndarray) -> np.ndarray:
    """(K,3) unit directions, one per hull vertex, inside that vertex's normal cone (object frame).

    The mean of the distinct outward normals of the hull facets at a vertex lies in its normal cone,
    so turning that direction to -z_W makes the vertex the lowest point of the hull.
    """
    hull = ConvexHull(hull_vertices)
    normals = hull.equations[:, :3]
    acc = np.zeros((len(hull_vertices), 3))
    for v in range(len(hull_vertices)):
        facets = np.flatnonzero(np.any(hull.simplices == v, axis=1))
        if len(facets) == 0:
            continue
        n = normals[facets]
        distinct = n[np.unique(np.round(n, 6), axis=0, return_index=True)[1]]
        acc[v] = distinct.mean(axis=0)
    norm = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, norm, out=np.zeros_like(acc), where=norm > 1e-12)


def _rotation_to_down(d_W: np.ndarray) -> np.ndarray:
    """(3,3) minimal rotation taking the unit vector d_W to -z_W."""
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(d_W, down)
    s, c = np.linalg.norm(axis), float(d_W @ down)
    if s < 1e-12:
        return np.eye(3) if c > 0 else se3.rotation_about_axis(np.array([1.0, 0.0, 0.0]), np.pi)
    return se3.rotation_about_axis(axis / s, np.arctan2(s, c))


def touch_candidates(
    part,
    belief_GO: PoseBelief,
    X_WG: np.ndarray,
    *,
    support_z: float = 0.0,
    n_max: int = 10,
    rng: np.random.Generator,
) -> list[np.ndarray]:
    """Gripper poses that touch the support plane z = ``support_z`` with one hull vertex each.

    For a vertex v (a random subset of ``n_max`` hull vertices, all if there are fewer), the gripper is
    rotated about the part's CoG at the mean pose (in the world) so that a direction inside v's normal cone points
    down (v becomes the lowest hull point at the mean), then shifted vertically so that v is exactly at
    ``support_z``. Evaluate the candidate with ``touch_update(..., environment=Environment.table(support_z))``:
    the mean particle is then in contact with the touched top face (d = 0).

    Returns
    -------
    list of (4,4) gripper poses X_WG' (world).
    """
    X_WG = validate_inputs(belief_GO, X_WG, "particles", 2, rng)
    hull = np.asarray(part.hull_vertices, dtype=float)
    directions = _vertex_down_directions(hull)
    usable = np.flatnonzero(np.linalg.norm(directions, axis=1) > 0)
    if len(usable) > n_max:
        usable = np.sort(rng.choice(usable, size=n_max, replace=False))
    X_WO = X_WG @ belief_GO.mean
    cog_O = np.asarray(getattr(part, "cog", hull.mean(axis=0)), dtype=float)
    p_Wc = X_WO[:3, :3] @ cog_O + X_WO[:3, 3]
    out = []
    for k in usable:
        R = _rotation_to_down(X_WO[:3, :3] @ directions[k])
        X_new = np.eye(4)
        X_new[:3, :3] = R @ X_WG[:3, :3]
        X_new[:3, 3] = R @ (X_WG[:3, 3] - p_Wc) + p_Wc
        p_Wv = (X_new @ belief_GO.mean)[:3, :3] @ hull[k] + (X_new @ belief_GO.mean)[:3, 3]
        X_new[2, 3] += support_z - p_Wv[2]
        out.append(X_new)
    return out
