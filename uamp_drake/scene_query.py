"""Query-only Drake scene for the sensing actions and the planner's validity checks.

A small :class:`pydrake.multibody.plant.MultibodyPlant` + ``SceneGraph`` holds

* the part as one free body with its convex hull as a Drake ``Convex`` (or several convex pieces),
* the environment: axis-aligned or posed boxes welded to the world (table/ground, obstacles),
* optionally the gripper pads: boxes on a second free body, posed by the gripper tip frame G.

Signed distances are evaluated per particle through a ``QueryObject`` (measured ≈ 17 µs per particle
and pair, DRAKE_NOTES.md). :func:`box_vertex_signed_distance` is the compiled (numba) fast path for the
same environment: the minimum over the part's hull vertices of the exact point–box signed distance.
It equals the Drake distance whenever the closest feature of the part is a hull vertex (always
against a plane or a box face; e.g. a part resting on or lifted above a table top). It is an upper
bound otherwise (a box edge closest to a part face), and it misses penetrations in which no part
vertex is inside the box.

Frames: W world, O part (object), G gripper tip frame, B box centre. Units: metres.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numba
import numpy as np

from uamp_drake.belief import validate_pose
from uamp_drake.gripper import DEFAULT_GRIPPER, GripperModel
from uamp_drake.parts.collision import split_mesh

__all__ = [
    "Environment",
    "EnvironmentBox",
    "SceneQuery",
    "box_vertex_signed_distance",
    "gripper_pad_boxes",
    "slab_pieces",
]


def _pose(X: np.ndarray | None, name: str) -> np.ndarray:
    """``X`` checked by `validate_pose`; None is the identity."""
    return np.eye(4) if X is None else validate_pose(X, name, error=ValueError)


@dataclass(frozen=True)
class EnvironmentBox:
    """A box of full ``size`` (3,) [m] whose centre frame B is at ``X_WB`` (in its parent frame)."""

    name: str
    size: np.ndarray
    X_WB: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        size = np.asarray(self.size, dtype=float).reshape(-1)
        if size.shape != (3,) or not np.all(size > 0):
            raise ValueError(f"box {self.name!r}: size must be 3 positive lengths, got {self.size}")
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "X_WB", _pose(self.X_WB, f"box {self.name!r} pose"))

    @classmethod
    def axis_aligned(cls, name: str, size: Sequence[float], center: Sequence[float]) -> EnvironmentBox:
        """Axis-aligned box from its full size and centre position (world) [m]."""
        X = np.eye(4)
        X[:3, 3] = np.asarray(center, dtype=float)
        return cls(name, np.asarray(size, dtype=float), X)

    @property
    def top_z(self) -> float:
        """Highest world z of the box [m]."""
        corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * self.size / 2
        return float(np.max(corners @ self.X_WB[:3, :3].T[:, 2] + self.X_WB[2, 3]))

    def signed_distance(self, p_W: np.ndarray) -> np.ndarray:
        """Exact signed distance [m] of points (..., 3) to the box (negative inside)."""
        p = np.asarray(p_W, dtype=float)
        if p.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., 3), got {p.shape}")
        flat = np.ascontiguousarray(p.reshape(-1, 3))
        out = _points_box_distance(flat, self.X_WB[:3, :3].copy(), self.X_WB[:3, 3].copy(), self.size / 2)
        return out.reshape(p.shape[:-1])

    def key(self) -> tuple:
        return (self.name, tuple(self.size.round(12)), tuple(self.X_WB.ravel().round(12)))


@dataclass(frozen=True)
class Environment:
    """Static bodies a part can touch: a tuple of named boxes (world frame)."""

    boxes: tuple[EnvironmentBox, ...]

    def __post_init__(self) -> None:
        boxes = tuple(self.boxes)
        if not boxes:
            raise ValueError("an environment needs at least one box")
        names = [b.name for b in boxes]
        if len(set(names)) != len(names):
            raise ValueError(f"environment box names must be unique, got {names}")
        object.__setattr__(self, "boxes", boxes)

    @classmethod
    def table(cls, support_z: float = 0.0, *, half_extent: float = 1.0) -> Environment:
        """A single "ground" box (2·half_extent square, 2 m thick) whose top face is at ``support_z``."""
        return cls(
            (
                EnvironmentBox.axis_aligned(
                    "ground", (2 * half_extent, 2 * half_extent, 2.0), (0.0, 0.0, support_z - 1.0)
                ),
            )
        )

    @classmethod
    def reference(cls) -> Environment:
        """The released estimator_config.yaml environment (ALGORITHMS.md §9.1): "ground" is a (2,2,2) box
        centred at (0,0,-0.994) (top at z = +0.006), "box" is (0.4,0.2,0.097) at (-0.2,-0.485,0.0485)."""
        return cls(
            (
                EnvironmentBox.axis_aligned("ground", (2.0, 2.0, 2.0), (0.0, 0.0, -0.994)),
                EnvironmentBox.axis_aligned("box", (0.4, 0.2, 0.097), (-0.20, -0.485, 0.0485)),
            )
        )

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.boxes)

    def box(self, name: str) -> EnvironmentBox:
        for b in self.boxes:
            if b.name == name:
                return b
        raise KeyError(f"no environment body {name!r}; bodies are {list(self.names)}")

    def key(self) -> tuple:
        return tuple(b.key() for b in self.boxes)


def gripper_pad_boxes(
    opening: float,
    *,
    gripper: GripperModel = DEFAULT_GRIPPER,
    finger_length: float = 0.04,
) -> tuple[EnvironmentBox, EnvironmentBox]:
    """The two flat pads of the parallel gripper as boxes posed in the gripper tip frame G.

    x_G is the approach axis (out of the fingers), y_G the closing direction, z_G along the pad width.
    The pads (``gripper.pad_thickness`` along y_G, ``gripper.pad_width`` along z_G) reach from the tip (x_G = 0)
    back to x_G = -finger_length; their inner faces are at y_G = ±opening/2.
    """
    if not opening >= 0:
        raise ValueError(f"gripper opening must be >= 0, got {opening}")
    size = (finger_length, gripper.pad_thickness, gripper.pad_width)
    y = opening / 2 + gripper.pad_thickness / 2
    return (
        EnvironmentBox.axis_aligned("pad_left", size, (-finger_length / 2, y, 0.0)),
        EnvironmentBox.axis_aligned("pad_right", size, (-finger_length / 2, -y, 0.0)),
    )


def box_vertex_signed_distance(
    vertices_O: np.ndarray, X_WO: np.ndarray, box: EnvironmentBox
) -> np.ndarray:
    """Compiled distance of a posed convex part to a box (see the module notes).

    Parameters
    ----------
    vertices_O : (K,3) part hull vertices in the object frame [m].
    X_WO : (N,4,4) part poses.
    box : the environment box.

    Returns
    -------
    (N,) minimum over vertices of the vertex–box signed distance [m].
    """
    X_WO = np.ascontiguousarray(np.asarray(X_WO, dtype=float).reshape(-1, 4, 4))
    v_O = np.ascontiguousarray(np.asarray(vertices_O, dtype=float))
    if v_O.ndim != 2 or v_O.shape[1] != 3 or not len(v_O):
        raise ValueError(f"vertices_O must have shape (K, 3) with K >= 1, got {v_O.shape}")
    return _posed_min_box_distance(v_O, X_WO, box.X_WB[:3, :3].copy(), box.X_WB[:3, 3].copy(), box.size / 2)


@numba.njit(cache=True)
def _box_distance(x: float, y: float, z: float, R_WB: np.ndarray, p_WB: np.ndarray, half: np.ndarray) -> float:
    """Signed distance [m] of the world point (x, y, z) to the box (centre frame B at (R_WB, p_WB), half sizes)."""
    dx, dy, dz = x - p_WB[0], y - p_WB[1], z - p_WB[2]
    outside = 0.0
    inside = -np.inf
    for k in range(3):  # q_k = |(p − t)·R[:, k]| − half_k
        q = abs(dx * R_WB[0, k] + dy * R_WB[1, k] + dz * R_WB[2, k]) - half[k]
        if q > 0.0:
            outside += q * q
        inside = max(inside, q)
    return np.sqrt(outside) + min(inside, 0.0)


@numba.njit(cache=True)
def _points_box_distance(p_W: np.ndarray, R_WB: np.ndarray, p_WB: np.ndarray, half: np.ndarray) -> np.ndarray:
    out = np.empty(len(p_W))
    for i in range(len(p_W)):
        out[i] = _box_distance(p_W[i, 0], p_W[i, 1], p_W[i, 2], R_WB, p_WB, half)
    return out


@numba.njit(cache=True)
def _posed_min_box_distance(v_O: np.ndarray, X_WO: np.ndarray, R_WB: np.ndarray, p_WB: np.ndarray,
                            half: np.ndarray) -> np.ndarray:
    """(N,) minimum over the vertices ``v_O (K, 3)`` posed at each ``X_WO (N, 4, 4)`` of the box distance."""
    out = np.empty(len(X_WO))
    for n in range(len(X_WO)):
        X = X_WO[n]
        best = np.inf
        for k in range(len(v_O)):
            a, b, c = v_O[k, 0], v_O[k, 1], v_O[k, 2]
            best = min(best, _box_distance(X[0, 0] * a + X[0, 1] * b + X[0, 2] * c + X[0, 3],
                                           X[1, 0] * a + X[1, 1] * b + X[1, 2] * c + X[1, 3],
                                           X[2, 0] * a + X[2, 1] * b + X[2, 2] * c + X[2, 3], R_WB, p_WB, half))
        out[n] = best
    return out


class SceneQuery:
    """Drake MultibodyPlant + SceneGraph holding a part, environment boxes and optional gripper pads.

    Parameters
    ----------
    part : object with ``hull_vertices`` (K,3) [m] (e.g. :class:`uamp_drake.part.Part`); used when
        ``convex_pieces`` is not given.
    environment : the static boxes.
    convex_pieces : optional list of (k_i,3) vertex arrays (object frame); each becomes one ``Convex``.
    pad_boxes : optional gripper pad boxes in the gripper frame G (see :func:`gripper_pad_boxes`).
    """

    def __init__(
        self,
        part,
        environment: Environment,
        *,
        convex_pieces: Iterable[np.ndarray] | None = None,
        pad_boxes: Sequence[EnvironmentBox] = (),
    ) -> None:
        # pydrake is imported here, not at the top: the numpy distance functions above run without Drake
        from pydrake.geometry import Box, Convex, SceneGraph
        from pydrake.math import RigidTransform
        from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
        from pydrake.multibody.tree import SpatialInertia
        from pydrake.systems.framework import DiagramBuilder

        if convex_pieces is None:
            pieces = [np.asarray(part.hull_vertices, dtype=float)]
        else:
            pieces = [np.asarray(p, dtype=float) for p in convex_pieces]
        for i, p in enumerate(pieces):
            if p.ndim != 2 or p.shape[1] != 3 or len(p) < 4:
                raise ValueError(f"convex piece {i} must be (k>=4, 3) vertices, got {p.shape}")
        self.environment = environment
        self.pieces = pieces
        self.pad_boxes = tuple(pad_boxes)

        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
        assert isinstance(scene_graph, SceneGraph)
        friction = CoulombFriction(0.5, 0.5)
        unit = SpatialInertia.SolidBoxWithMass(1.0, 0.05, 0.05, 0.05)
        self._part_body = plant.AddRigidBody("part", unit)
        self._part_ids = [
            plant.RegisterCollisionGeometry(
                self._part_body, RigidTransform(), Convex(np.asfortranarray(p.T), f"piece{i}"),
                f"part_piece{i}", friction,
            )
            for i, p in enumerate(pieces)
        ]
        world = plant.world_body()
        self._env_ids = {
            b.name: plant.RegisterCollisionGeometry(
                world, RigidTransform(b.X_WB), Box(*b.size), f"env_{b.name}", friction
            )
            for b in environment.boxes
        }
        self._gripper_body = None
        self._pad_ids: list = []
        if self.pad_boxes:
            self._gripper_body = plant.AddRigidBody("gripper", unit)
            self._pad_ids = [
                plant.RegisterCollisionGeometry(
                    self._gripper_body, RigidTransform(b.X_WB), Box(*b.size), f"pad_{b.name}", friction
                )
                for b in self.pad_boxes
            ]
        plant.Finalize()
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._plant = plant
        self._plant_context = plant.GetMyMutableContextFromRoot(self._context)
        self._RigidTransform = RigidTransform

    # ------------------------------------------------------------------ internals
    def _query(self):
        return self._plant.get_geometry_query_input_port().Eval(self._plant_context)

    def _set(self, body, X: np.ndarray) -> None:
        self._plant.SetFreeBodyPose(self._plant_context, body, self._RigidTransform(X))

    # ------------------------------------------------------------------ public API
    def signed_distances(self, X_WO: np.ndarray, body: str | None = None) -> np.ndarray:
        """Signed distance [m] of the part at each pose to one environment body, or to all.

        Parameters
        ----------
        X_WO : (N,4,4) or (4,4) part poses in the world.
        body : an environment box name, or ``None`` for every box.

        Returns
        -------
        (N,) distances to ``body`` or (N, B) distances to every box (``environment.names`` order);
        negative means penetration (its depth). With several convex pieces, the minimum over pieces.
        """
        X_WO = np.asarray(X_WO, dtype=float).reshape(-1, 4, 4)
        names = self.environment.names if body is None else (body,)
        if body is not None and body not in self._env_ids:
            raise KeyError(f"no environment body {body!r}; bodies are {list(self.environment.names)}")
        env_ids = [self._env_ids[n] for n in names]
        out = np.empty((len(X_WO), len(env_ids)))
        for i, X in enumerate(X_WO):
            self._set(self._part_body, X)
            q = self._query()
            for j, eid in enumerate(env_ids):
                out[i, j] = min(
                    q.ComputeSignedDistancePairClosestPoints(pid, eid).distance for pid in self._part_ids
                )
        return out[:, 0] if body is not None else out

    def pad_signed_distances(self, X_WG: np.ndarray, X_WO: np.ndarray | None = None) -> dict[str, float]:
        """Signed distances [m] of the gripper pads at ``X_WG`` to every environment box and to the part.

        Returns a dict keyed ``"<pad>/<box>"`` and, if ``X_WO`` is given, ``"<pad>/part"``.
        """
        if self._gripper_body is None:
            raise ValueError("this SceneQuery was built without pad_boxes")
        self._set(self._gripper_body, _pose(X_WG, "X_WG"))
        if X_WO is not None:
            self._set(self._part_body, _pose(X_WO, "X_WO"))
        else:  # park the part far away so it cannot interfere
            far = np.eye(4)
            far[:3, 3] = (1e3, 1e3, 1e3)
            self._set(self._part_body, far)
        q = self._query()
        out: dict[str, float] = {}
        for pad, pad_id in zip(self.pad_boxes, self._pad_ids, strict=True):
            for name, eid in self._env_ids.items():
                out[f"{pad.name}/{name}"] = q.ComputeSignedDistancePairClosestPoints(pad_id, eid).distance
            if X_WO is not None:
                out[f"{pad.name}/part"] = min(
                    q.ComputeSignedDistancePairClosestPoints(pad_id, pid).distance for pid in self._part_ids
                )
        return out

    def gripper_collides(
        self, X_WG: np.ndarray, X_WO: np.ndarray | None = None, *, tolerance: float = 1e-4
    ) -> bool:
        """Would the gripper pads at ``X_WG`` penetrate an environment box or the part (at ``X_WO``,
        typically its mean pose) by more than ``tolerance`` [m]? Touching is not a collision."""
        d = self.pad_signed_distances(X_WG, X_WO)
        return bool(min(d.values()) < -tolerance)


def slab_pieces(
    vertices: np.ndarray, faces: np.ndarray, n_slabs: int, axis: int | None = None
) -> list[np.ndarray]:
    """Approximate convex decomposition: hull vertex sets of ``n_slabs`` equal slabs of a closed mesh.

    The mesh (object frame, metres) is cut by planes normal to ``axis`` (default: its longest extent);
    each slab's vertex set is the mesh vertices inside it plus the points where mesh edges cross its two
    planes. The union of the slab hulls contains the mesh and follows its concavities along ``axis``
    much closer than the single hull (steps between a motor and a gearbox, for example).
    """
    V = np.asarray(vertices, dtype=float)
    if n_slabs < 1:
        raise ValueError(f"n_slabs must be >= 1, got {n_slabs}")
    if axis is None:
        axis = int(np.argmax(np.ptp(V, axis=0)))
    cuts = np.linspace(V[:, axis].min(), V[:, axis].max(), n_slabs + 1)[1:-1]
    pieces = split_mesh(V, faces, axis, cuts)
    return [p for p in pieces if len(p) >= 4 and np.linalg.matrix_rank(p - p.mean(0), tol=1e-9) == 3]
