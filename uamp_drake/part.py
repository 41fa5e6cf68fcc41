"""A rigid part: mesh in metres, uniform-density mass properties, convex hull with merged faces, grasps.

Frames and units: everything is expressed in the part (object) frame O, in metres and radians. Grasp poses
are ``X_OG`` (the gripper-tip frame G in O, the WRS ``grasp_points`` convention: x_G approach, y_G closing,
z_G along the pads); subframes are ``X_OF``.

Mass properties use uniform density and the signed-tetrahedron integrals of a closed, consistently
oriented triangle mesh (ALGORITHMS.md §1.8). A mesh that is not closed or not consistently wound is
repaired (winding made consistent by a breadth-first walk over shared edges, holes closed by fans) with a
warning. If the repair fails, the mass properties of the **convex hull** are used instead, again with a
warning; this over-estimates the volume and moves the CoG towards the hull's centroid.
"""

from __future__ import annotations

import ast
import math
import operator
import warnings
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
import yaml
from scipy.spatial import ConvexHull, QhullError

from uamp_drake.belief import validate_pose
from uamp_drake.errors import UampError
from uamp_drake.se3 import inverse, xyzrpy_to_matrix

__all__ = [
    "DEFAULT_DENSITY",
    "NON_SYMMETRIC_X_PARTS",
    "SYMMETRIC_X_PARTS",
    "WRS_PART_NAMES",
    "HullFace",
    "Part",
    "PartError",
    "load_wrs_parts",
    "parse_pose_xyzrpy",
]

DEFAULT_DENSITY = 2700.0  # kg/m^3, aluminium
#: The 13 parts of Table I, in the paper's column order (ALGORITHMS.md §7.3).
WRS_PART_NAMES: tuple[str, ...] = (
    "base", "panel_motor", "panel_bearing", "motor", "motor_pulley", "bearing", "shaft", "end_cap",
    "bearing_spacer", "output_pulley", "idler_spacer", "idler_pulley", "idler_pin",
)
#: Parts scored without rotation about their own x axis (ALGORITHMS.md §1.7).
SYMMETRIC_X_PARTS = frozenset({
    "motor_pulley", "bearing", "shaft", "end_cap", "bearing_spacer", "output_pulley", "idler_spacer",
    "idler_pulley", "idler_pin",
})
NON_SYMMETRIC_X_PARTS = frozenset({"base", "panel_motor", "panel_bearing", "motor"})

_UNIT_SCALE = {"m": 1.0, "mm": 1e-3}
_MAX_EXTENT_M = 2.0  # a part larger than this in metres is almost surely a millimetre mesh
_MIN_EXTENT_MM = 1.0  # a "millimetre" mesh smaller than 1 mm is almost surely in metres
_REL_PLANE_TOL = 1e-6  # coplanarity tolerance relative to the bounding-box diagonal
_NORMAL_COS_TOL = 1.0 - 1e-6  # facets whose normals differ by more than ~1.4 mrad are different faces
#: most triangles a part's mesh may have (the WRS2020 CAD has at most 9 872)
MAX_FACES = 200_000
#: most triangles of a part's convex hull (the WRS2020 CAD has at most 536): the planner's candidates and the
#: action models grow with the hull, and merging its coplanar triangles is quadratic in their number
MAX_HULL_TRIANGLES = 5_000


class PartError(UampError):
    """Invalid part geometry, units, poses or metadata."""


# --------------------------------------------------------------------------------------------- poses
_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv}
_UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg}


def _eval_node(node: ast.AST, text: str) -> float:
    if isinstance(node, ast.Expression):
        return _eval_node(node.body, text)
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id == "pi":
        return math.pi
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        left, right = _eval_node(node.left, text), _eval_node(node.right, text)
        if isinstance(node.op, ast.Div) and right == 0.0:
            raise PartError(f"division by zero in pose expression {text!r}")
        return _BINOPS[type(node.op)](left, right)
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
        return _UNARY[type(node.op)](_eval_node(node.operand, text))
    raise PartError(
        f"unsupported pose expression {text!r}: only numbers, 'pi', + - * / and parentheses are allowed"
    )


def _eval_number(value: Any) -> float:
    """A float from a number or an arithmetic string such as ``"-pi/2"`` (no code is executed)."""
    if isinstance(value, bool):
        raise PartError(f"pose entry {value!r} is a boolean, expected a number")
    if isinstance(value, (int, float, np.integer, np.floating)):
        out = float(value)
    elif isinstance(value, str):
        if len(value) > 200:
            raise PartError(f"pose expression too long ({len(value)} characters)")
        try:
            tree = ast.parse(value.strip(), mode="eval")
        except SyntaxError as exc:
            raise PartError(f"cannot parse pose expression {value!r}: {exc.msg}") from None
        out = _eval_node(tree, value)
    else:
        raise PartError(f"pose entry {value!r} has type {type(value).__name__}, expected number or str")
    if not math.isfinite(out):
        raise PartError(f"pose entry {value!r} is not finite")
    return out


def parse_pose_xyzrpy(values: Any) -> np.ndarray:
    """``[x, y, z, roll, pitch, yaw]`` (numbers or strings with ``pi``) -> 4x4 pose.

    The pose is ``Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)`` (metres, radians), the WRS/o2ac
    ``pose_xyzrpy`` convention. Strings are evaluated by a restricted arithmetic parser.
    """
    if isinstance(values, (str, bytes)) or not hasattr(values, "__len__") or len(values) != 6:
        raise PartError(f"pose_xyzrpy must be a list of 6 entries, got {values!r}")
    return xyzrpy_to_matrix(np.array([_eval_number(v) for v in values]))


def _frozen_pose(name: str, kind: str, pose: Any) -> np.ndarray:
    """A read-only copy of the ``kind`` (grasp, subframe) pose ``name``, checked by `validate_pose`."""
    arr = np.array(validate_pose(pose, f"{kind} {name!r}", error=PartError))
    arr.setflags(write=False)
    return arr


# ------------------------------------------------------------------------------------------ mesh repair
def _fix_winding(faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Make the winding consistent across shared edges (breadth-first); returns (faces, number flipped)."""
    faces = faces.copy()
    edge_faces: dict[tuple[int, int], list[int]] = {}
    for f, tri in enumerate(faces):
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            edge_faces.setdefault((min(a, b), max(a, b)), []).append(f)
    visited = np.zeros(len(faces), dtype=bool)
    flipped = 0

    def directed(tri: np.ndarray) -> set[tuple[int, int]]:
        return {(int(tri[k]), int(tri[(k + 1) % 3])) for k in range(3)}

    for seed in range(len(faces)):
        if visited[seed]:
            continue
        visited[seed] = True
        queue = deque([seed])
        while queue:
            f = queue.popleft()
            own = directed(faces[f])
            for a, b in own:
                for g in edge_faces[(min(a, b), max(a, b))]:
                    if visited[g]:
                        continue
                    visited[g] = True
                    if (a, b) in directed(faces[g]):  # same direction: g is wound the other way
                        faces[g] = faces[g][::-1]
                        flipped += 1
                    queue.append(g)
    return faces, flipped


def _fill_holes(faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Close simple boundary loops with triangle fans; returns (faces, number of loops closed)."""
    directed = {(int(t[k]), int(t[(k + 1) % 3])) for t in faces for k in range(3)}
    boundary = [(a, b) for a, b in directed if (b, a) not in directed]
    if not boundary:  # not watertight because of non-manifold edges: nothing a fan can close
        return faces, 0
    nxt: dict[int, int] = {}
    for a, b in sorted(boundary):
        if a in nxt:  # a vertex with two outgoing boundary edges: not a simple loop, give up
            return faces, 0
        nxt[a] = b
    new, loops = [], 0
    while nxt:
        start = min(nxt)
        loop = [start]
        while True:
            b = nxt.pop(loop[-1], None)
            if b is None:
                return faces, 0  # open chain
            if b == start:
                break
            loop.append(b)
        if len(loop) < 3:
            return faces, 0
        # existing faces use v_i -> v_{i+1}; the patch must use the reverse direction
        new.extend([loop[0], loop[i + 1], loop[i]] for i in range(1, len(loop) - 1))
        loops += 1
    return np.vstack([faces, np.array(new, dtype=faces.dtype)]), loops


def _clean_mesh(mesh: trimesh.Trimesh, label: str) -> tuple[trimesh.Trimesh, bool]:
    """Merge vertices, drop degenerate faces, repair; returns (mesh, closed_ok)."""
    mesh = mesh.copy()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < 4:
        raise PartError(f"{label}: fewer than 4 non-degenerate triangles")
    problems = []
    faces = np.asarray(mesh.faces)
    if not mesh.is_winding_consistent:
        faces, flipped = _fix_winding(faces)
        problems.append(f"inconsistent winding ({flipped} triangles flipped)")
    if not mesh.is_watertight:
        faces, loops = _fill_holes(faces)
        problems.append(f"not watertight ({loops} boundary loops closed)" if loops else "not watertight")
    if problems:
        mesh = trimesh.Trimesh(vertices=mesh.vertices, faces=faces, process=False)
    closed = bool(mesh.is_watertight and mesh.is_winding_consistent)
    if closed and _signed_volume(mesh.vertices, mesh.faces) < 0:
        mesh = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces[:, ::-1], process=False)
        if not problems:
            warnings.warn(f"{label}: mesh normals point inwards; every triangle flipped", stacklevel=3)
    if problems:
        result = "repaired" if closed else "repair failed; using the convex hull's mass properties"
        warnings.warn(f"{label}: mesh {' and '.join(problems)}; {result}", stacklevel=3)
    return mesh, closed


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    tri = vertices[faces]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def _volume_and_cog(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray]:
    """Signed-tetrahedron volume and centroid (ALGORITHMS.md §1.8) of a closed oriented mesh."""
    centre = vertices.mean(axis=0)  # reference point near the mesh improves the conditioning
    tri = vertices[faces] - centre
    vol6 = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))
    total = vol6.sum()
    cog = (vol6[:, None] * tri.sum(axis=1)).sum(axis=0) / (4.0 * total) + centre
    return float(total / 6.0), cog


# ------------------------------------------------------------------------------------------------- hull
@dataclass(frozen=True)
class HullFace:
    """A planar face of the convex hull (coplanar hull triangles merged), in the part frame.

    ``normal`` is the outward unit normal; ``offset`` is the support distance, so points p on the face
    satisfy ``normal @ p == offset`` and the whole part satisfies ``normal @ p <= offset``. (The
    reference's plane form ``n.p + d = 0`` has ``d = -offset``.) ``vertex_indices`` index
    ``Part.hull_vertices`` and go counter-clockwise seen from outside; ``area`` is in m².
    """

    normal: np.ndarray
    offset: float
    vertex_indices: tuple[int, ...]
    area: float

    @property
    def plane_d(self) -> float:
        """``d`` of the plane written as ``normal @ p + d = 0``."""
        return -self.offset


def _hull_faces(points: np.ndarray, label: str) -> tuple[np.ndarray, list[HullFace]]:
    """Convex hull vertices (sorted by input index) and merged planar faces in deterministic order."""
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PartError(f"{label}: degenerate geometry, the points span no volume ({first})") from None
    if len(hull.simplices) > MAX_HULL_TRIANGLES:
        raise PartError(f"{label}: its convex hull has {len(hull.simplices)} triangles, more than "
                        f"{MAX_HULL_TRIANGLES} (a finely tessellated curved surface); simplify the mesh, e.g. with "
                        "trimesh's simplify_quadric_decimation or MeshLab")
    diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    dist_tol = _REL_PLANE_TOL * diag
    order = np.sort(hull.vertices)
    remap = {int(v): i for i, v in enumerate(order)}
    hull_pts = points[order]
    tri = points[hull.simplices]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    areas = 0.5 * np.linalg.norm(cross, axis=1)
    normals, d = hull.equations[:, :3], hull.equations[:, 3]
    unassigned = np.ones(len(tri), dtype=bool)
    faces = []
    for seed in np.argsort(-areas, kind="stable"):
        if not unassigned[seed]:
            continue
        members = unassigned & (normals @ normals[seed] > _NORMAL_COS_TOL) & (np.abs(d - d[seed]) < dist_tol)
        members[seed] = True
        unassigned &= ~members
        n = (normals[members] * areas[members, None]).sum(axis=0)
        n /= np.linalg.norm(n)
        idx = sorted({remap[int(v)] for v in hull.simplices[members].ravel()})
        pts = hull_pts[idx]
        offset = float((pts @ n).max())
        faces.append((n, offset, _ccw(pts, n, idx), float(areas[members].sum())))
    faces.sort(key=lambda f: (-round(f[3] / diag**2, 9), *np.round(-f[0], 6)))
    out = []
    for n, offset, idx, area in faces:
        n = n.copy()
        n.setflags(write=False)
        out.append(HullFace(normal=n, offset=offset, vertex_indices=tuple(idx), area=area))
    return hull_pts, out


def _ccw(pts: np.ndarray, normal: np.ndarray, idx: list[int]) -> list[int]:
    """Indices ordered counter-clockwise about ``normal``, starting at the smallest index."""
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    rel = pts - pts.mean(axis=0)
    ang = np.arctan2(rel @ v, rel @ u)
    ordered = [idx[i] for i in np.argsort(ang, kind="stable")]
    k = ordered.index(min(ordered))
    return ordered[k:] + ordered[:k]


# ------------------------------------------------------------------------------------------------- Part
def _check_face_count(n_faces: int, label: str) -> None:
    if n_faces > MAX_FACES:
        raise PartError(f"{label}: the mesh has {n_faces} triangles, more than {MAX_FACES}; simplify it, e.g. "
                        "with trimesh's simplify_quadric_decimation or MeshLab")


def _load_mesh(mesh_or_path: trimesh.Trimesh | str | Path) -> tuple[trimesh.Trimesh, str]:
    if isinstance(mesh_or_path, trimesh.Trimesh):
        return mesh_or_path, "mesh"
    path = Path(mesh_or_path)
    if not path.exists():
        raise PartError(f"mesh file {path} does not exist; check the path")
    if not path.is_file():
        raise PartError(f"mesh file {path} is not a file; give the path of an STL, OBJ, PLY or OFF file")
    if path.suffix.lower() not in (".stl", ".obj", ".ply", ".off"):
        raise PartError(f"mesh file {path}: unsupported format {path.suffix!r} (use STL, OBJ, PLY or OFF)")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as err:  # noqa: BLE001 - trimesh's readers raise anything on a corrupt file
        raise PartError(f"mesh file {path} cannot be read as {path.suffix[1:].upper()} "
                        f"({type(err).__name__}: {err}); export the mesh again") from err
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise PartError(f"mesh file {path} contains no triangles; is it a mesh?")
    return loaded, path.name


class Part:
    """A rigid part in its own frame O (metres). Build with :meth:`from_mesh` or :meth:`from_wrs_metadata`.

    Attributes
    ----------
    name : str
    mesh : trimesh.Trimesh
        Closed, consistently oriented surface in metres (after repair).
    vertices : (V, 3) ndarray, faces : (F, 3) ndarray
    volume : float (m³), mass : float (kg), density : float (kg/m³)
    cog : (3,) ndarray
        Centre of gravity in O (uniform density).
    inertia : (3, 3) ndarray
        Rotational inertia about the CoG, axes of O (kg m²).
    extents : (3,) ndarray
        Axis-aligned size in O; ``bounds`` is the (2, 3) min/max corner.
    hull_vertices : (K, 3) ndarray, hull_faces : list[HullFace]
        Convex hull and its planar faces (coplanar triangles merged); ``hull_normals`` (M, 3) and
        ``hull_offsets`` (M,) stack the faces for vectorised use.
    grasps : dict[str, (4, 4) ndarray]
        Gripper-tip poses ``X_OG``, in metadata order.
    subframes : dict[str, (4, 4) ndarray]
        Named frames ``X_OF``.
    symmetric_x : bool
        The part is symmetric about its own x axis (selects the ``symmetric_x`` score preset).
    mass_from_hull : bool
        True when the mesh could not be closed and the hull's mass properties were used.
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        *,
        name: str,
        grasps: dict[str, Any] | None = None,
        subframes: dict[str, Any] | None = None,
        symmetric_x: bool = False,
        density: float = DEFAULT_DENSITY,
    ) -> None:
        """``mesh`` must already be in metres; prefer :meth:`from_mesh`, which converts and checks units."""
        if not isinstance(name, str) or not name:
            raise PartError("a part needs a non-empty name")
        label = f"part {name!r}"
        if not (isinstance(density, (int, float)) and math.isfinite(density) and density > 0):
            raise PartError(f"{label}: density must be a positive finite number, got {density!r}")
        vertices = np.asarray(mesh.vertices, dtype=float)
        if vertices.size == 0 or len(mesh.faces) == 0:
            raise PartError(f"{label}: empty mesh")
        _check_face_count(len(mesh.faces), label)
        if not np.all(np.isfinite(vertices)):
            raise PartError(f"{label}: mesh has NaN or infinite vertex coordinates")
        if len(np.unique(vertices, axis=0)) < 4:
            raise PartError(f"{label}: fewer than 4 distinct vertices, a solid needs at least 4")
        merged = trimesh.Trimesh(vertices=vertices, faces=np.asarray(mesh.faces), process=True)
        self.hull_vertices, self.hull_faces = _hull_faces(np.asarray(merged.vertices, dtype=float), label)
        self.mesh, closed = _clean_mesh(merged, label)
        self.name = name
        self.density = float(density)
        self.vertices = np.asarray(self.mesh.vertices, dtype=float)
        self.faces = np.asarray(self.mesh.faces, dtype=np.int64)
        self.mass_from_hull = not closed
        source = trimesh.convex.convex_hull(self.vertices) if self.mass_from_hull else self.mesh
        self.volume, self.cog = _volume_and_cog(np.asarray(source.vertices), np.asarray(source.faces))
        if not self.volume > 0:
            raise PartError(f"{label}: mesh encloses no volume")
        self.mass = self.volume * self.density
        props = trimesh.Trimesh(source.vertices, source.faces, process=False)
        props.density = self.density
        self.inertia = np.asarray(props.moment_inertia, dtype=float)
        self.bounds = np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])
        self.extents = self.bounds[1] - self.bounds[0]
        self.hull_normals = np.array([f.normal for f in self.hull_faces])
        self.hull_offsets = np.array([f.offset for f in self.hull_faces])
        self.grasps = {str(k): _frozen_pose(k, "grasp", v) for k, v in (grasps or {}).items()}
        self.subframes = {str(k): _frozen_pose(k, "subframe", v) for k, v in (subframes or {}).items()}
        self.symmetric_x = bool(symmetric_x)
        for arr in (self.vertices, self.faces, self.cog, self.inertia, self.bounds, self.extents,
                    self.hull_vertices, self.hull_normals, self.hull_offsets):
            arr.setflags(write=False)

    def __repr__(self) -> str:
        e = np.round(self.extents * 1e3, 2).tolist()
        return (f"Part({self.name!r}, extents_mm={e}, mass={self.mass * 1e3:.1f} g, "
                f"{len(self.hull_faces)} hull faces, {len(self.grasps)} grasps)")

    # ------------------------------------------------------------------------------------ constructors
    @classmethod
    def from_mesh(
        cls,
        mesh_or_path: trimesh.Trimesh | str | Path,
        *,
        units: str,
        name: str | None = None,
        grasps: dict[str, Any] | None = None,
        subframes: dict[str, Any] | None = None,
        symmetric_x: bool = False,
        density: float = DEFAULT_DENSITY,
    ) -> Part:
        """A part from a mesh file (STL/OBJ/PLY/OFF) or a trimesh, with explicit ``units`` "m" or "mm".

        The size is sanity-checked: a mesh declared in metres larger than 2 m, or declared in millimetres
        smaller than 1 mm, raises :class:`PartError` suggesting the other unit.
        """
        if units not in _UNIT_SCALE:
            raise PartError(f"units must be 'm' or 'mm', got {units!r}")
        mesh, label = _load_mesh(mesh_or_path)
        name = name or (Path(label).stem if label != "mesh" else "part")
        raw = np.asarray(mesh.vertices, dtype=float)
        if raw.size == 0 or len(mesh.faces) == 0:
            raise PartError(f"part {name!r}: empty mesh")
        _check_face_count(len(mesh.faces), f"part {name!r}")
        if not np.all(np.isfinite(raw)):
            raise PartError(f"part {name!r}: mesh has NaN or infinite vertex coordinates")
        size = float((raw.max(axis=0) - raw.min(axis=0)).max())
        if units == "m" and size > _MAX_EXTENT_M:
            raise PartError(f"part {name!r}: {size:g} m across with units='m'; is the mesh in millimetres "
                            "(units='mm')?")
        if units == "mm" and size < _MIN_EXTENT_MM:
            raise PartError(f"part {name!r}: {size:g} mm across with units='mm'; is the mesh in metres "
                            "(units='m')?")
        scaled = trimesh.Trimesh(raw * _UNIT_SCALE[units], np.asarray(mesh.faces), process=False)
        return cls(scaled, name=name, grasps=grasps, subframes=subframes, symmetric_x=symmetric_x,
                   density=density)

    @classmethod
    def from_wrs_metadata(
        cls,
        mesh_path: str | Path,
        yaml_path: str | Path,
        name: str | None = None,
        *,
        symmetric_x: bool | None = None,
        density: float = DEFAULT_DENSITY,
        apply_mesh_pose: bool = False,
    ) -> Part:
        """A part from WRS2020 CAD (STL in millimetres) and its ``object_metadata`` YAML.

        Grasps come from ``grasp_points[*]`` (``grasp_name``, ``pose_xyzrpy``), subframes from
        ``subframes[*]`` (``name``, ``pose_xyzrpy``). Like the reference planner (ALGORITHMS.md §7.4), the
        raw mesh frame is the part frame and the YAML ``mesh_pose`` is ignored by default; with
        ``apply_mesh_pose=True`` grasps and subframes are mapped into the mesh frame,
        ``X_MF = mesh_pose^-1 X_OF`` (only the base has a ``mesh_pose``). ``symmetric_x`` defaults
        to the paper's list (ALGORITHMS.md §1.7) and must be given for parts not on it.
        """
        yaml_path = Path(yaml_path)
        name = name or yaml_path.stem
        if not yaml_path.is_file():
            raise PartError(f"metadata file {yaml_path} does not exist")
        meta = _read_yaml(yaml_path) or {}
        if not isinstance(meta, dict):
            raise PartError(f"{yaml_path}: expected a mapping at the top level (grasp_points:, subframes:), "
                            f"got {type(meta).__name__}")
        if symmetric_x is None:
            if name in SYMMETRIC_X_PARTS:
                symmetric_x = True
            elif name in NON_SYMMETRIC_X_PARTS:
                symmetric_x = False
            else:
                raise PartError(f"part {name!r} is not one of the 13 WRS parts; pass symmetric_x explicitly")
        grasps = _named_poses(meta.get("grasp_points") or [], "grasp_name", yaml_path)
        subframes = _named_poses(meta.get("subframes") or [], "name", yaml_path)
        mesh_pose = meta.get("mesh_pose")
        if apply_mesh_pose and mesh_pose:
            entry = mesh_pose[0] if isinstance(mesh_pose, list) else mesh_pose
            if not isinstance(entry, dict) or "pose_xyzrpy" not in entry:
                raise PartError(f"{yaml_path}: mesh_pose needs a 'pose_xyzrpy' entry")
            X_MO = inverse(parse_pose_xyzrpy(entry["pose_xyzrpy"]))
            grasps = {k: X_MO @ v for k, v in grasps.items()}
            subframes = {k: X_MO @ v for k, v in subframes.items()}
        return cls.from_mesh(mesh_path, units="mm", name=name, grasps=grasps, subframes=subframes,
                             symmetric_x=symmetric_x, density=density)


def _read_yaml(path: Path) -> Any:
    """The YAML document of ``path``; a syntax error or an unreadable file is a `PartError` naming the file."""
    try:
        with path.open() as fh:
            return yaml.safe_load(fh)
    except yaml.YAMLError as err:
        raise PartError(f"{path} is not valid YAML ({' '.join(str(err).split())}); fix the file") from err
    except (OSError, UnicodeDecodeError) as err:
        raise PartError(f"cannot read {path} ({err}); check the file") from err


def _named_poses(entries: Any, key: str, source: Path) -> dict[str, np.ndarray]:
    if not isinstance(entries, list):
        raise PartError(f"{source}: expected a list of poses, got {type(entries).__name__}")
    out: dict[str, np.ndarray] = {}
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict) or key not in entry or "pose_xyzrpy" not in entry:
            raise PartError(f"{source}: entry {i} needs '{key}' and 'pose_xyzrpy'")
        label = str(entry[key]).strip()
        if label in out:
            raise PartError(f"{source}: duplicate name {label!r}")
        try:
            out[label] = parse_pose_xyzrpy(entry["pose_xyzrpy"])
        except PartError as exc:
            raise PartError(f"{source}: {label!r}: {exc}") from None
    return out


def load_wrs_parts(cad_dir: str | Path, names: tuple[str, ...] = WRS_PART_NAMES) -> dict[str, Part]:
    """The real-CAD parts of a WRS2020-style folder (``parts_list.yaml``, ``meshes/``, ``object_metadata/``).

    Returns ``{name: Part}`` in ``names`` order (default: the 13 parts of Table I; the belt is ignored).
    """
    cad_dir = Path(cad_dir)
    listing = cad_dir / "parts_list.yaml"
    if not listing.is_file():
        raise PartError(f"{cad_dir} has no parts_list.yaml")
    listed = _read_yaml(listing) or {}
    entries = listed.get("parts_list") if isinstance(listed, dict) else None
    if not isinstance(entries, list):
        raise PartError(f"{listing}: expected a mapping with a 'parts_list' list of {{name, cad}} entries, got "
                        f"{type(listed).__name__ if not isinstance(listed, dict) else 'no parts_list list'}")
    cad = {str(e.get("name", "")).strip(): str(e.get("cad", "")).strip() for e in entries
           if isinstance(e, dict) and e.get("cad")}
    missing = [n for n in names if n not in cad]
    if missing:
        raise PartError(f"{listing} does not list {missing} (with a 'cad' mesh file); listed: "
                        f"{', '.join(cad) or 'nothing'}")
    return {n: Part.from_wrs_metadata(cad_dir / "meshes" / cad[n], cad_dir / "object_metadata" / f"{n}.yaml", n)
            for n in names}
