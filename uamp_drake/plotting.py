"""Matplotlib pictures of pose beliefs: a part's silhouette at the mean pose with particle ghosts.

A *view* projects world points onto two world axes: ``"top"`` looks down −z_W (x right, y up), ``"side"`` looks
along +y_W (x right, z up) and ``"front"`` along −x_W (y right, z up). For a belief the mean pose is drawn as
the projected part mesh (filled) with a line drawing (feature and silhouette edges), and ``n_ghosts`` particles
``exp(ξᵢ^) X̄`` as thin line drawings. Millimetre-sized uncertainty is invisible at part scale, so ``exaggerate`` scales
the sampled perturbations ``ξᵢ`` (the figure title says so when it is not 1).

Everything here works with the non-interactive Agg backend (figures are created with
:class:`matplotlib.figure.Figure`, never ``pyplot``), so it runs headless in CI, in the demo and in notebooks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure

from uamp_drake import se3
from uamp_drake.actions._geometry import transform_points
from uamp_drake.belief import PoseBelief
from uamp_drake.errors import UampError

#: world axes (horizontal, vertical) of each view and their labels
VIEWS: dict[str, tuple[int, int]] = {"top": (0, 1), "side": (0, 2), "front": (1, 2)}
_AXIS_NAMES = "xyz"


class PlottingError(UampError):
    """Bad input to a plotting function (unknown view, belief not in the world frame, empty list)."""


@dataclass(frozen=True)
class BeliefPanel:
    """One column of a belief figure: a title, a world belief ``X_WO``, optional gripper pose ``X_WG`` and true
    part pose ``X_WO_true`` (drawn as a black dashed outline, e.g. from a simulation)."""

    title: str
    belief: PoseBelief
    X_WG: np.ndarray | None = None
    X_WO_true: np.ndarray | None = None


def _view_axes(view: str) -> tuple[int, int]:
    if view not in VIEWS:
        raise PlottingError(f"unknown view {view!r}; expected one of {sorted(VIEWS)}")
    return VIEWS[view]


def world_belief(belief: PoseBelief, X_WF: np.ndarray | None = None) -> PoseBelief:
    """The belief in the world frame: unchanged if ``belief.frame == "W"``, else re-expressed with ``X_WF``.

    Raises :class:`PlottingError` for a non-world belief without ``X_WF`` (e.g. a grasped ``X_GO`` belief needs
    the gripper pose ``X_WG``).
    """
    if belief.frame == "W":
        return belief
    if X_WF is None:
        raise PlottingError(
            f"belief is in frame {belief.frame!r}; pass the pose of that frame in the world (e.g. X_WG) to plot it"
        )
    return belief.transformed(np.asarray(X_WF, dtype=float), "W")


def ghost_poses(belief: PoseBelief, n: int, rng: np.random.Generator, *, exaggerate: float = 1.0) -> np.ndarray:
    """``n`` particle poses ``exp((k ξᵢ)^) X̄`` with ``ξᵢ ~ N(0, Σ)`` and ``k = exaggerate``; shape (n, 4, 4)."""
    if not exaggerate > 0:
        raise PlottingError(f"exaggerate must be positive, got {exaggerate}")
    if n < 1:
        raise PlottingError(f"the number of ghosts must be >= 1, got {n}")
    return se3.exp(exaggerate * belief.sample_twists(n, rng)) @ belief.mean


#: mesh edges whose faces meet at more than this angle are drawn as feature lines [rad]
FEATURE_ANGLE = np.radians(20.0)


@dataclass(frozen=True)
class _EdgeSet:
    """Mesh edges for line drawings: vertex pairs (A, 2), their two faces (A, 2), and a sharp-edge mask (A,)."""

    edges: np.ndarray
    faces: np.ndarray
    sharp: np.ndarray


def _edge_set(part) -> _EdgeSet:
    mesh = part.mesh
    return _EdgeSet(np.asarray(mesh.face_adjacency_edges), np.asarray(mesh.face_adjacency),
                    np.asarray(mesh.face_adjacency_angles) > FEATURE_ANGLE)


def outline_segments(part, X_WO: np.ndarray, view: str = "top") -> np.ndarray:
    """Line drawing of the part at poses ``X_WO`` ((4,4) or (N,4,4)) in ``view``: segments (M, 2, 2) [m].

    The drawing is the union of the mesh's feature edges (faces meeting at more than :data:`FEATURE_ANGLE`) and
    its silhouette edges for the view direction (one adjacent face turned towards the viewer, the other away),
    so round parts keep their outline. Vectorised over poses.
    """
    a, b = _view_axes(view)
    X = np.asarray(X_WO, dtype=float).reshape(-1, 4, 4)
    es = _edge_set(part)
    normals_W = np.asarray(part.mesh.face_normals) @ np.swapaxes(X[:, :3, :3], -1, -2)  # (N, F, 3)
    facing = normals_W[..., 3 - a - b] > 0.0  # component along the viewing axis (the axis not drawn)
    silhouette = facing[:, es.faces[:, 0]] != facing[:, es.faces[:, 1]]  # (N, A)
    keep = silhouette | es.sharp[None, :]
    verts = transform_points(X, np.asarray(part.vertices))[..., [a, b]]  # (N, V, 2)
    segments = verts[:, es.edges]  # (N, A, 2, 2)
    return segments[keep]


def mesh_triangles(part, X_WO: np.ndarray, view: str = "top") -> np.ndarray:
    """Projected mesh triangles (F, 3, 2) of the part at ``X_WO`` in ``view`` [m]; their union is the silhouette."""
    a, b = _view_axes(view)
    verts = transform_points(np.asarray(X_WO, dtype=float), np.asarray(part.vertices))[:, [a, b]]
    return verts[np.asarray(part.faces)]


def _light(color: str, amount: float = 0.3) -> tuple[float, float, float]:
    """``color`` mixed with white (``amount`` of the colour), opaque, so overlapping triangles do not darken."""
    rgb = np.asarray(to_rgb(color))
    return tuple(amount * rgb + (1.0 - amount))


def draw_belief(
    ax,
    part,
    belief: PoseBelief,
    rng: np.random.Generator,
    *,
    view: str = "top",
    X_WG: np.ndarray | None = None,
    X_WO_true: np.ndarray | None = None,
    n_ghosts: int = 30,
    exaggerate: float = 1.0,
    color: str = "tab:blue",
    support_z: float | None = 0.0,
    units: str = "mm",
) -> None:
    """Draw a world belief on a matplotlib ``ax``: filled part at the mean, its outline and particle ghosts.

    ``X_WG`` (optional) marks the gripper tip and its approach axis x_G; ``X_WO_true`` (optional) draws the true
    part pose as a black dashed line drawing. ``support_z`` draws the table line in
    side and front views (None: no line). Coordinates are shown in ``units`` ("mm" or "m").
    """
    belief = world_belief(belief)
    scale = {"mm": 1e3, "m": 1.0}.get(units)
    if scale is None:
        raise PlottingError(f"units must be 'mm' or 'm', got {units!r}")
    a, b = _view_axes(view)
    tris = mesh_triangles(part, belief.mean, view) * scale
    ax.add_collection(PolyCollection(tris, facecolors=[_light(color)], edgecolors="none", zorder=2))
    ghosts = ghost_poses(belief, n_ghosts, rng, exaggerate=exaggerate)
    ghost_lines = outline_segments(part, ghosts, view) * scale
    ax.add_collection(LineCollection(ghost_lines, colors=color, linewidths=0.4, alpha=0.25, zorder=3))
    mean_lines = outline_segments(part, belief.mean, view) * scale
    ax.add_collection(LineCollection(mean_lines, colors=color, linewidths=1.2, zorder=4))
    origins = ghosts[:, [a, b], 3] * scale
    ax.scatter(origins[:, 0], origins[:, 1], s=4, color="k", alpha=0.5, zorder=5)
    cog = transform_points(belief.mean, np.asarray(part.cog)[None])[0, [a, b]] * scale
    ax.plot(*cog, marker="+", color="k", markersize=8, zorder=6)
    everything = np.concatenate([tris.reshape(-1, 2), ghost_lines.reshape(-1, 2)])
    if X_WO_true is not None:
        true_lines = outline_segments(part, np.asarray(X_WO_true, dtype=float), view) * scale
        ax.add_collection(LineCollection(true_lines, colors="k", linewidths=0.8, linestyles="--", zorder=6))
        everything = np.concatenate([everything, true_lines.reshape(-1, 2)])
    if X_WG is not None:
        X_WG = np.asarray(X_WG, dtype=float)
        tip = X_WG[[a, b], 3] * scale
        start = tip - X_WG[[a, b], 0] * 0.04 * scale
        ax.annotate("", xy=tip, xytext=start, zorder=7,
                    arrowprops={"arrowstyle": "-|>", "color": "tab:red", "linewidth": 1.5})
        ax.plot(*tip, marker="o", color="tab:red", markersize=4, zorder=7)
        everything = np.concatenate([everything, tip[None], start[None]])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    if support_z is not None and view in ("side", "front"):
        ax.axhline(support_z * scale, color="0.4", linewidth=1.0, linestyle="--", zorder=1)
        lo[1], hi[1] = min(lo[1], support_z * scale), max(hi[1], support_z * scale)
    pad = 0.08 * max(float(np.max(hi - lo)), 1e-3 * scale)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"{_AXIS_NAMES[a]}_W [{units}]")
    ax.set_ylabel(f"{_AXIS_NAMES[b]}_W [{units}]")
    ax.grid(True, linewidth=0.3, alpha=0.5)


def _subtitle(panel: BeliefPanel, coeffs: str | np.ndarray) -> str:
    b = panel.belief
    return (f"{panel.title}\nscore {b.score(coeffs):.4f}\n"
            f"σt {np.array2string(b.sigma_t_mm, precision=2, suppress_small=True)} mm\n"
            f"σr {np.array2string(b.sigma_r_mrad, precision=1, suppress_small=True)} mrad")


def belief_figure(
    part,
    panels: Sequence[BeliefPanel],
    rng: np.random.Generator,
    *,
    views: Sequence[str] = ("top", "side"),
    n_ghosts: int = 30,
    exaggerate: float = 1.0,
    coeffs: str | np.ndarray | None = None,
    support_z: float | None = 0.0,
    panel_size: float = 3.2,
) -> Figure:
    """A grid of belief pictures: one column per panel (e.g. before/after each action), one row per view.

    Every panel's belief must be in the world frame ("W"); use :func:`world_belief` first. Column titles give
    the score (``coeffs``, default from ``part.symmetric_x``) and body-frame σ of each belief.
    """
    if not panels:
        raise PlottingError("belief_figure needs at least one panel")
    for v in views:
        _view_axes(v)
    if coeffs is None:
        coeffs = "symmetric_x" if getattr(part, "symmetric_x", False) else "full"
    fig = Figure(figsize=(panel_size * len(panels), panel_size * len(views) + 0.9), layout="constrained")
    axes = fig.subplots(len(views), len(panels), squeeze=False)
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink"]
    for j, panel in enumerate(panels):
        belief = world_belief(panel.belief)
        for i, view in enumerate(views):
            draw_belief(axes[i, j], part, belief, rng, view=view, X_WG=panel.X_WG, X_WO_true=panel.X_WO_true,
                        n_ghosts=n_ghosts,
                        exaggerate=exaggerate, color=colours[j % len(colours)], support_z=support_z)
            if j > 0:
                axes[i, j].set_ylabel("")
        axes[0, j].set_title(_subtitle(BeliefPanel(panel.title, belief, panel.X_WG), coeffs), fontsize=8)
    title = f"{part.name}: belief mean (filled), {n_ghosts} particles (thin lines)"
    if any(p.X_WO_true is not None for p in panels):
        title += ", true pose (dashed)"
    if exaggerate != 1.0:
        title += f", perturbations ×{exaggerate:g}"
    fig.suptitle(title, fontsize=10)
    return fig


def plan_panels(plan, *, initial_title: str = "initial") -> list[BeliefPanel]:
    """Panels for a :class:`uamp_drake.planner.Plan`: the root belief and the belief after each step (world).

    Each step's panel shows the action's gripper pose ``X_WG``.
    """
    root = plan.root
    panels = [BeliefPanel(initial_title, root.belief_W, root.X_WG if root.grasped else None)]
    for k, step in enumerate(plan.steps, start=1):
        label = f"{k}. {step.action.kind}" + (f" ({step.action.label})" if step.action.label else "")
        panels.append(BeliefPanel(label, step.state.belief_W, step.action.X_WG))
    return panels


def uncertainty_figure(panels: Sequence[BeliefPanel], *, coeffs: str | np.ndarray = "full") -> Figure:
    """Bar chart of the body-frame σ (translation mm, rotation mrad) and the score of each panel's belief."""
    if not panels:
        raise PlottingError("uncertainty_figure needs at least one panel")
    fig = Figure(figsize=(max(6.0, 1.4 * len(panels) + 2.0), 3.4), layout="constrained")
    ax_t, ax_r, ax_s = fig.subplots(1, 3)
    x = np.arange(len(panels))
    width = 0.27
    for k, name in enumerate("xyz"):
        ax_t.bar(x + (k - 1) * width, [p.belief.sigma_t_mm[k] for p in panels], width, label=f"σ{name}")
        ax_r.bar(x + (k - 1) * width, [p.belief.sigma_r_mrad[k] for p in panels], width, label=f"σ{name}")
    ax_s.bar(x, [p.belief.score(coeffs) for p in panels], 0.6, color="tab:gray")
    for ax, title in ((ax_t, "translation σ [mm]"), (ax_r, "rotation σ [mrad]"), (ax_s, "score (eq. 6)")):
        ax.set_xticks(x, [p.title.split(" (")[0] for p in panels], rotation=30, ha="right", fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.grid(True, axis="y", linewidth=0.3)
    ax_t.legend(fontsize=7)
    ax_r.legend(fontsize=7)
    return fig


def save_figure(fig: Figure, path: str | Path, *, dpi: int = 100) -> Path:
    """Write ``fig`` to ``path`` (PNG by extension), creating the folder; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path
