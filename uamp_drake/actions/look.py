"""Look: Gaussian particle filter on a camera silhouette (ALGORITHMS.md §2.5).

The grasped part is shown to a calibrated :class:`~uamp_drake.camera.PinholeCamera` at the gripper pose
``X_WG``. The observation is a binary silhouette inside a region of interest (ROI, ``(top, bottom,
left, right)`` pixels, rows top..bottom-1, columns left..right-1); :func:`silhouette_from_image` makes
one from a BGR/RGB/grey photo (grey <= 100 is the dark object, as in the reference). Each particle
``X_GO,i`` is rendered at ``X_WG X_GO,i`` and weighted by the IoU of its silhouette with the
observation (soft weights in [0, 1], the reference's choice; ``sharpness`` > 1 raises them to a power),
then the Gaussian is refitted (paper eq. 2–4).

Rendering: :func:`render_silhouettes` is a compiled (numba) scanline rasteriser of the camera-facing
triangles of each particle (a pixel is set when its centre lies in a triangle; no depth test is needed
for a silhouette). :func:`look_update` uses the same row fill but counts each particle's intersection and
union with the observation directly, without building the (N,H,W) masks. :class:`DrakeSilhouetteRenderer`
renders the same silhouettes with Drake's ``RenderEngineVtk`` label images and validates ours in the tests.

Deliberate difference from the reference (§10.1 item 6): look candidates present the part *in front of*
the camera (the reference put it 10 cm behind and relied on the mirrored projection). Particles with a
vertex closer than ``min_depth`` to the camera plane get likelihood 0; an expected observation at a
mean pose that is not in front of the camera is an error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from uamp_drake import se3
from uamp_drake.actions._fit import validate_inputs
from uamp_drake.actions.result import ActionResult
from uamp_drake.belief import LikelihoodSumZeroError, PoseBelief, SingleParticleError, fit_belief
from uamp_drake.camera import PinholeCamera

__all__ = [
    "DrakeSilhouetteRenderer",
    "Silhouette",
    "auto_roi",
    "iou",
    "look_candidates",
    "look_update",
    "render_silhouettes",
    "silhouette_from_image",
]

Roi = tuple[int, int, int, int]


def _check_roi(roi: Roi, camera: PinholeCamera) -> Roi:
    top, bottom, left, right = (int(v) for v in roi)
    if not (0 <= top < bottom <= camera.height and 0 <= left < right <= camera.width):
        raise ValueError(
            f"ROI (top, bottom, left, right) = {roi} must satisfy 0 <= top < bottom <= {camera.height} "
            f"and 0 <= left < right <= {camera.width}"
        )
    return top, bottom, left, right


@dataclass(frozen=True)
class Silhouette:
    """A binary observation: ``mask`` (bottom-top, right-left) bool, True = object, inside ``roi``."""

    mask: np.ndarray
    roi: Roi

    def __post_init__(self) -> None:
        mask = np.asarray(self.mask, dtype=bool)
        top, bottom, left, right = (int(v) for v in self.roi)
        if mask.shape != (bottom - top, right - left):
            raise ValueError(f"silhouette mask shape {mask.shape} does not match ROI {self.roi}")
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "roi", (top, bottom, left, right))


def silhouette_from_image(
    image: np.ndarray,
    roi: Roi | None = None,
    *,
    threshold: float = 100,
    channel_order: str = "bgr",
) -> Silhouette:
    """Threshold a photo into a silhouette: grey <= ``threshold`` (dark) is the object.

    Parameters
    ----------
    image : (H, W) grey or (H, W, 3) colour image, uint8 (0..255) or float in [0, 1].
    roi : (top, bottom, left, right); ``None`` = the whole image.
    channel_order : "bgr" (OpenCV) or "rgb" (matplotlib/Pillow) for colour images.
    """
    img = np.asarray(image)
    if img.dtype.kind == "f":
        img = img * 255.0 if img.max() <= 1.0 else img
    img = img.astype(float)
    if img.ndim == 3:
        if img.shape[2] not in (3, 4):
            raise ValueError(f"colour image must have 3 channels, got shape {img.shape}")
        if channel_order not in ("bgr", "rgb"):
            raise ValueError(f"channel_order must be 'bgr' or 'rgb', got {channel_order!r}")
        b, g, r = (0, 1, 2) if channel_order == "bgr" else (2, 1, 0)
        grey = 0.114 * img[..., b] + 0.587 * img[..., g] + 0.299 * img[..., r]
    elif img.ndim == 2:
        grey = img
    else:
        raise ValueError(f"image must be (H,W) or (H,W,3), got shape {img.shape}")
    h, w = grey.shape
    roi = (0, h, 0, w) if roi is None else roi
    top, bottom, left, right = (int(v) for v in roi)
    if not (0 <= top < bottom <= h and 0 <= left < right <= w):
        raise ValueError(f"ROI {roi} is outside the {w}x{h} image")
    return Silhouette(np.round(grey[top:bottom, left:right]) <= threshold, (top, bottom, left, right))


@numba.njit(cache=True)
def _transform_kernel(X_CO, p_O):  # pragma: no cover - compiled
    """(N, V, 3) points p_C = R_CO p_O + p_CO for poses ``X_CO`` (N,4,4) and points ``p_O`` (V,3)."""
    p_C = np.empty((X_CO.shape[0], p_O.shape[0], 3))
    for n in range(X_CO.shape[0]):
        for v in range(p_O.shape[0]):
            x, y, z = p_O[v, 0], p_O[v, 1], p_O[v, 2]
            for i in range(3):
                p_C[n, v, i] = X_CO[n, i, 0] * x + X_CO[n, i, 1] * y + X_CO[n, i, 2] * z + X_CO[n, i, 3]
    return p_C


def _camera_points(part, X_WO: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """(N, V, 3) mesh vertices in the camera frame [m] for part poses ``X_WO`` (N,4,4) or (4,4)."""
    p_O = np.ascontiguousarray(part.vertices, dtype=float)
    if p_O.ndim != 2 or p_O.shape[1] != 3:
        raise ValueError(f"part.vertices must be (V,3) points, got shape {p_O.shape}")
    X_CO = camera.X_CW @ np.asarray(X_WO, dtype=float).reshape(-1, 4, 4)
    return _transform_kernel(X_CO, p_O)


def _mesh_faces(part) -> np.ndarray:
    """(F, 3) int64 triangle indices of ``part``, checked against its vertex count (the kernels do not)."""
    faces = np.ascontiguousarray(part.faces, dtype=np.int64)
    n_vertices = len(part.vertices)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"part.faces must be (F,3) triangle indices, got shape {faces.shape}")
    if faces.size and (faces.min() < 0 or faces.max() >= n_vertices):
        raise ValueError(f"part.faces index outside 0..{n_vertices - 1} (the part has {n_vertices} vertices)")
    return faces


def _pixels(part, X_WO: np.ndarray, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Mesh vertices in the camera frame (N,V,3) [m] and their image pixels (column, row) (N,V,2) [px],
    contiguous float64 as the kernels take them."""
    p_C = _camera_points(part, X_WO, camera)
    uv, _ = camera.project_camera_frame(p_C)
    return p_C, np.ascontiguousarray(uv, dtype=float)


@numba.njit(cache=True)
def _edge_crossing(px, py, qx, qy, y, x_lo, x_hi):  # pragma: no cover - compiled
    """Widen the span [x_lo, x_hi] of row ``y`` by the edge p -> q where the row meets it (a horizontal
    edge on the row contributes both of its ends)."""
    if min(py, qy) <= y <= max(py, qy):
        dy = qy - py
        if dy == 0.0:
            return min(x_lo, px, qx), max(x_hi, px, qx)
        x = px + (y - py) * (qx - px) / dy
        return min(x_lo, x), max(x_hi, x)
    return x_lo, x_hi


@numba.njit(cache=True)
def _fill_silhouette(p_C, uv, faces, top, left, mask, row_lo, row_hi):  # pragma: no cover - compiled
    """Scan-convert the camera-facing triangles of one particle into ``mask`` (H, W) bool (ROI pixels).

    ``p_C`` (V,3) vertices in the camera frame [m], ``uv`` (V,2) their image pixels (column, row), ``top``,
    ``left`` the ROI origin [px]. A pixel (r, c) is set when its centre (c, r) lies in a triangle (edges
    included): rows ceil(min v)..floor(max v) and, per row, columns ceil(x_lo)..floor(x_hi) of the span
    between the triangle's edge crossings, all clipped to the ROI. Triangles with a NaN pixel are skipped.
    ``row_lo``, ``row_hi`` (H,) int64 are widened to the columns set in each row (start them at W and -1).
    """
    H, W = mask.shape
    for f in range(faces.shape[0]):
        i, j, k = faces[f, 0], faces[f, 1], faces[f, 2]
        ax, ay, az = p_C[j, 0] - p_C[i, 0], p_C[j, 1] - p_C[i, 1], p_C[j, 2] - p_C[i, 2]
        bx, by, bz = p_C[k, 0] - p_C[i, 0], p_C[k, 1] - p_C[i, 1], p_C[k, 2] - p_C[i, 2]
        nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        # The silhouette of a closed mesh is the union of its camera-facing triangles.
        if not nx * p_C[i, 0] + ny * p_C[i, 1] + nz * p_C[i, 2] <= 0.0:
            continue
        u0, v0 = uv[i, 0] - left, uv[i, 1] - top
        u1, v1 = uv[j, 0] - left, uv[j, 1] - top
        u2, v2 = uv[k, 0] - left, uv[k, 1] - top
        if np.isnan(u0 + v0 + u1 + v1 + u2 + v2):
            continue
        y_lo = min(max(np.ceil(min(v0, v1, v2)), 0.0), float(H))
        y_hi = min(max(np.floor(max(v0, v1, v2)), -1.0), float(H - 1))
        for r in range(int(y_lo), int(y_hi) + 1):
            y = float(r)
            x_lo, x_hi = _edge_crossing(u0, v0, u1, v1, y, np.inf, -np.inf)
            x_lo, x_hi = _edge_crossing(u1, v1, u2, v2, y, x_lo, x_hi)
            x_lo, x_hi = _edge_crossing(u2, v2, u0, v0, y, x_lo, x_hi)
            c0 = int(min(max(np.ceil(x_lo), 0.0), float(W)))
            c1 = int(min(max(np.floor(x_hi), -1.0), float(W - 1)))
            if c0 > c1:
                continue
            for c in range(c0, c1 + 1):
                mask[r, c] = True
            row_lo[r] = min(row_lo[r], c0)
            row_hi[r] = max(row_hi[r], c1)


@numba.njit(cache=True)
def _render_kernel(p_C, uv, faces, top, left, masks):  # pragma: no cover - compiled
    """Fill ``masks`` (N, H, W) with the silhouette of each particle (see :func:`_fill_silhouette`)."""
    H, W = masks.shape[1], masks.shape[2]
    row_lo = np.empty(H, dtype=np.int64)
    row_hi = np.empty(H, dtype=np.int64)
    for n in range(masks.shape[0]):
        row_lo[:] = W
        row_hi[:] = -1
        _fill_silhouette(p_C[n], uv[n], faces, top, left, masks[n], row_lo, row_hi)


@numba.njit(cache=True)
def _overlap_kernel(p_C, uv, faces, top, left, observed):  # pragma: no cover - compiled
    """(N, 2) int64 (intersection, union) pixel counts of each particle's silhouette with ``observed``
    (H, W) bool, rendered one at a time into a scratch mask that is counted and cleared row span by row span."""
    H, W = observed.shape
    n_observed = 0
    for r in range(H):
        for c in range(W):
            n_observed += observed[r, c]
    scratch = np.zeros((H, W), dtype=np.bool_)
    row_lo = np.full(H, W, dtype=np.int64)
    row_hi = np.full(H, -1, dtype=np.int64)
    counts = np.zeros((p_C.shape[0], 2), dtype=np.int64)
    for n in range(p_C.shape[0]):
        _fill_silhouette(p_C[n], uv[n], faces, top, left, scratch, row_lo, row_hi)
        inter, area = 0, 0
        for r in range(H):
            for c in range(row_lo[r], row_hi[r] + 1):
                s = scratch[r, c]
                area += s
                inter += s & observed[r, c]
                scratch[r, c] = False
            row_lo[r] = W
            row_hi[r] = -1
        counts[n, 0] = inter
        counts[n, 1] = n_observed + area - inter
    return counts


def render_silhouettes(
    part, X_WO: np.ndarray, camera: PinholeCamera, roi: Roi | None = None
) -> np.ndarray:
    """Silhouettes of the part at each pose (compiled scanline fill, one particle at a time).

    Parameters
    ----------
    part : object with ``vertices`` (V,3) [m] and ``faces`` (F,3).
    X_WO : (N,4,4) or (4,4) part poses in the world.
    camera : the camera; ``roi`` (top, bottom, left, right) crops the image (default: all of it).

    Returns
    -------
    (N, bottom-top, right-left) bool; a pixel is set when its centre is inside a projected triangle
    facing the camera (for a closed mesh their union is the silhouette).
    Poses with a vertex behind the camera plane are not meaningful (see :func:`look_update`).
    """
    roi = _check_roi(camera.full_roi if roi is None else roi, camera)
    faces = _mesh_faces(part)
    return _render_masks(*_pixels(part, X_WO, camera), faces, roi)


def _render_masks(p_C: np.ndarray, uv: np.ndarray, faces: np.ndarray, roi: Roi) -> np.ndarray:
    """(N, H, W) silhouettes from :func:`_pixels` output inside a checked ``roi``."""
    top, bottom, left, right = roi
    masks = np.zeros((len(p_C), bottom - top, right - left), dtype=bool)
    _render_kernel(p_C, uv, faces, top, left, masks)
    return masks


def _iou_from_counts(inter: np.ndarray, union: np.ndarray) -> np.ndarray:
    """Intersection over union from pixel counts; 1 where both masks are empty (union 0)."""
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


def iou(masks: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """(N,) intersection over union of (N,H,W) masks with one (H,W) mask (1 where both are empty)."""
    masks = np.asarray(masks, dtype=bool)
    observed = np.asarray(observed, dtype=bool)
    inter = np.logical_and(masks, observed).sum(axis=(1, 2))
    union = np.logical_or(masks, observed).sum(axis=(1, 2))
    return _iou_from_counts(inter, union)


def _silhouette_iou(p_C: np.ndarray, uv: np.ndarray, faces: np.ndarray, observation: Silhouette) -> np.ndarray:
    """(N,) IoU with ``observation`` of the silhouettes given by :func:`_pixels` output, without
    materialising the (N,H,W) masks (same pixels as :func:`render_silhouettes`)."""
    top, _, left, _ = observation.roi
    counts = _overlap_kernel(p_C, uv, faces, top, left, np.ascontiguousarray(observation.mask))
    return _iou_from_counts(counts[:, 0], counts[:, 1])


def auto_roi(
    part, X_WO: np.ndarray, camera: PinholeCamera, *, margin: float = 0.5, min_margin_px: int = 16
) -> Roi:
    """ROI around the projected part at pose X_WO, grown by ``margin`` x its size, clipped to the image."""
    p_C, uv = _pixels(part, X_WO, camera)
    return _roi_around(p_C[0, :, 2], uv[0], camera, margin=margin, min_margin_px=min_margin_px)


def _roi_around(depth: np.ndarray, uv: np.ndarray, camera: PinholeCamera, *, margin: float = 0.5,
                min_margin_px: int = 16) -> Roi:
    """:func:`auto_roi` from the vertex depths (V,) [m] and pixels (V,2) [px] of one pose."""
    if np.any(depth <= 0):
        raise ValueError("the part is not in front of the camera: a vertex has depth <= 0")
    (u0, v0), (u1, v1) = uv.min(axis=0), uv.max(axis=0)
    mu = max(margin * (u1 - u0), min_margin_px)
    mv = max(margin * (v1 - v0), min_margin_px)
    top = _clip_int(np.floor(v0 - mv), 0, camera.height - 1)
    bottom = _clip_int(np.ceil(v1 + mv) + 1, top + 1, camera.height)
    left = _clip_int(np.floor(u0 - mu), 0, camera.width - 1)
    right = _clip_int(np.ceil(u1 + mu) + 1, left + 1, camera.width)
    return top, bottom, left, right


def _clip_int(value: float, lo: int, hi: int) -> int:
    """``value`` (an integral float) clipped to [lo, hi] as an int (scalar np.clip without its overhead)."""
    return int(min(max(value, lo), hi))


class DrakeSilhouetteRenderer:
    """Silhouettes from Drake's ``RenderEngineVtk`` (label image of the part), for validation.

    Builds a MultibodyPlant + SceneGraph with the part's mesh (OBJ with normals, in memory) as the
    visual geometry of a free body, and renders ``QueryObject.RenderLabelImage`` from ``camera``.
    """

    def __init__(self, part, camera: PinholeCamera) -> None:
        import trimesh
        from pydrake.common import MemoryFile
        from pydrake.geometry import (
            ClippingRange,
            ColorRenderCamera,
            InMemoryMesh,
            MakeRenderEngineVtk,
            Mesh,
            RenderCameraCore,
            RenderEngineVtkParams,
        )
        from pydrake.math import RigidTransform
        from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
        from pydrake.multibody.tree import SpatialInertia
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.sensors import CameraInfo

        mesh = trimesh.Trimesh(np.asarray(part.vertices), np.asarray(part.faces), process=False)
        obj = trimesh.exchange.obj.export_obj(mesh, include_normals=True)
        shape = Mesh(InMemoryMesh(mesh_file=MemoryFile(obj, ".obj", "part.obj")))
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
        scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
        self._body = plant.AddRigidBody("part", SpatialInertia.SolidBoxWithMass(1.0, 0.05, 0.05, 0.05))
        plant.RegisterVisualGeometry(self._body, RigidTransform(), shape, "part_visual", [0.2, 0.2, 0.2, 1.0])
        plant.Finalize()
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._plant = plant
        self._plant_context = plant.GetMyMutableContextFromRoot(self._context)
        self._scene_graph = scene_graph
        self._sg_context = scene_graph.GetMyContextFromRoot(self._context)
        # Drake puts pixel centres at half-integers, OpenCV (and our camera) at integers.
        info = CameraInfo(
            camera.width, camera.height, camera.fx, camera.fy, camera.cx + 0.5, camera.cy + 0.5
        )
        self._camera = ColorRenderCamera(
            RenderCameraCore("vtk", info, ClippingRange(0.01, 10.0), RigidTransform()), False
        )
        self._X_WC = RigidTransform(camera.X_WC)
        self._world = scene_graph.world_frame_id()
        self.camera = camera
        self._label = int(self._body.index())
        self._RigidTransform = RigidTransform

    def render(self, X_WO: np.ndarray, roi: Roi | None = None) -> np.ndarray:
        """(N, bottom-top, right-left) bool silhouettes of the part at each pose."""
        top, bottom, left, right = _check_roi(self.camera.full_roi if roi is None else roi, self.camera)
        X_WO = np.asarray(X_WO, dtype=float).reshape(-1, 4, 4)
        out = np.zeros((len(X_WO), bottom - top, right - left), dtype=bool)
        for i, X in enumerate(X_WO):
            self._plant.SetFreeBodyPose(self._plant_context, self._body, self._RigidTransform(X))
            query = self._scene_graph.get_query_output_port().Eval(self._sg_context)
            image = query.RenderLabelImage(self._camera, self._world, self._X_WC)
            labels = np.asarray(image.data)[..., 0]
            out[i] = labels[top:bottom, left:right] == self._label
        return out


def look_update(
    part,
    belief_GO: PoseBelief,
    X_WG: np.ndarray,
    *,
    camera: PinholeCamera,
    observation: Silhouette | None = None,
    n_particles: int = 10,
    rng: np.random.Generator,
    roi: Roi | None = None,
    sharpness: float = 1.0,
    min_depth: float = 0.01,
    max_particles: int | None = None,
) -> ActionResult:
    """Look update of a gripper-frame belief.

    Parameters
    ----------
    part : object with ``vertices`` (V,3) [m] and ``faces`` (F,3) in the object frame O.
    belief_GO : belief of the part relative to the gripper (frame "G").
    X_WG : (4,4) gripper pose in the world while the camera looks.
    camera : the calibrated camera.
    observation : the observed silhouette; ``None`` = the silhouette rendered at the mean (planning).
    n_particles : particles (default 10, as the reference).
    roi : ROI for a planning observation; default :func:`auto_roi` around the mean silhouette.
        With an observation the ROI is the observation's.
    sharpness : weights are IoU ** sharpness (1 = the reference).
    min_depth : [m] particles with a vertex closer than this to the camera plane get weight 0.
    max_particles : if given, on starvation retry with 2x fresh particles while <= max_particles.

    Returns
    -------
    ActionResult with the belief relative to G (no particle "fails").

    Raises
    ------
    ValueError if the mean pose is not in front of the camera (planning observation);
    LikelihoodSumZeroError, SingleParticleError on particle starvation.
    """
    X_WG = validate_inputs(belief_GO, X_WG, "particles", n_particles, rng)
    if not sharpness > 0:
        raise ValueError(f"sharpness must be positive, got {sharpness}")
    faces = _mesh_faces(part)
    if observation is None:
        p_C, uv = _pixels(part, X_WG @ belief_GO.mean, camera)
        depth = p_C[0, :, 2]
        if np.min(depth) < min_depth:
            raise ValueError(
                f"the part at the mean pose is not in front of the camera (nearest vertex depth "
                f"{np.min(depth):.3f} m < {min_depth} m)"
            )
        roi = _roi_around(depth, uv[0], camera) if roi is None else _check_roi(roi, camera)
        observation = Silhouette(_render_masks(p_C, uv, faces, roi)[0], roi)
    elif not isinstance(observation, Silhouette):
        raise TypeError(f"observation must be a Silhouette, got {type(observation).__name__}")
    else:
        _check_roi(observation.roi, camera)

    n = int(n_particles)
    while True:
        X_GO = belief_GO.sample(n, rng)
        p_C, uv = _pixels(part, X_WG @ X_GO, camera)
        in_front = p_C[..., 2].min(axis=1) >= min_depth
        weights = np.zeros(n)
        if in_front.all():
            weights = _silhouette_iou(p_C, uv, faces, observation) ** sharpness
        elif in_front.any():
            weights[in_front] = _silhouette_iou(p_C[in_front], uv[in_front], faces, observation) ** sharpness
        try:
            belief = fit_belief(X_GO, weights, initial_mean=belief_GO.mean, frame="G")
        except (LikelihoodSumZeroError, SingleParticleError):
            if max_particles is not None and 2 * n <= max_particles:
                n *= 2
                continue
            raise
        return ActionResult(belief, np.zeros(n, dtype=bool), ())


def look_candidates(
    part,
    belief_GO: PoseBelief,
    X_WG: np.ndarray,
    *,
    camera: PinholeCamera,
    looked_point: np.ndarray | None = None,
    look_distance: float = 0.35,
    n_rolls: int = 4,
) -> list[np.ndarray]:
    """Gripper poses that show the part to the camera: rolls k·2π/n_rolls about the gripper x axis,
    translated so that the part's CoG at the mean is at ``looked_point`` (default: ``look_distance``
    metres in front of the camera on its optical axis).

    Returns
    -------
    list of (4,4) gripper poses X_WG' (world), those whose mean pose is entirely in front of the camera.
    """
    X_WG = np.asarray(X_WG, dtype=float)
    if X_WG.shape != (4, 4):
        raise ValueError(f"X_WG must be a (4,4) pose, got shape {X_WG.shape}")
    target = camera.point_in_front(look_distance) if looked_point is None else np.asarray(looked_point, float)
    cog = np.asarray(getattr(part, "cog", np.mean(part.vertices, axis=0)), dtype=float)
    p_Gc = belief_GO.mean[:3, :3] @ cog + belief_GO.mean[:3, 3]
    out = []
    for k in range(int(n_rolls)):
        X = X_WG.copy()
        X[:3, :3] = X_WG[:3, :3] @ se3.rot_x(2 * np.pi * k / n_rolls)
        X[:3, 3] = target - X[:3, :3] @ p_Gc
        depth = _camera_points(part, X @ belief_GO.mean, camera)[0, :, 2]
        if np.min(depth) > 0.01:
            out.append(X)
    return out
