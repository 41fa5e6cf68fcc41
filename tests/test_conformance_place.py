"""Conformance of the linearised Place with the reference's test vectors (ALGORITHMS.md §3.4, §3.5, §8.1).

Every block of ``../shared/reference_vectors/place_test_*.txt`` is checked at the files' tolerance
|a − e| < 1e-6·max(1, e). RPY files go through :func:`place_linear_rpy` (§3.5), ``_Lie_`` files through
``place_update(mode="linear")`` (§3.4). The geometry is read straight from the STL with the reference's vertex
order (first-appearance de-duplication, §1.8) because tie-breaks depend on it, and run with the reference's
absolute tolerances (:meth:`Tolerances.reference`): the five blocks the authors' own code fails are ``xfail``.
The same blocks run again with our default, size-relative tolerances (:meth:`Tolerances.for_size`): the two
gearmotor blocks then pass (their bottom face is one contact face at 1e-4·size), and only the three
ill-conditioned cone blocks remain ``xfail``.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from uamp_drake.actions._geometry import ActionFailed, PartGeometry, Tolerances, matrix_rpy, rpy_matrix
from uamp_drake.actions.place import place_linear_rpy, place_update
from uamp_drake.belief import PoseBelief

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
VECTORS = SHARED / "reference_vectors"
CAD = VECTORS / "CAD"

GEOMETRY_BAD = ("place_test_cones_1.txt", "place_test_cones_Lie_1.txt")
KNOWN_BAD = {
    ("place_test_gearmotor.txt", 5): "bottom face coplanar only to 1e-7…1e-6 m; 1e-9 contact threshold",
    ("place_test_gearmotor.txt", 9): "bottom face coplanar only to 1e-7…1e-6 m; 1e-9 contact threshold",
    ("place_test_cones_1.txt", 1): "expected a different resting face (input pitch ≈ 1.418, near gimbal lock)",
    ("place_test_cones_Lie_1.txt", 3): "first contact ill-conditioned (lowest vertices differ by 1.7e-7 m)",
    ("place_test_cones_Lie_1.txt", 4): "first contact ill-conditioned (lowest vertices differ by 1e-6 m)",
}


def read_reference_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (metres, first-appearance order) and faces of an STL, as the reference reads it (§1.8)."""
    data = path.read_bytes()
    index: dict[object, int] = {}
    coords: list[tuple[float, float, float]] = []
    faces: list[list[int]] = []

    def vertex(key: object, xyz: tuple[float, float, float]) -> int:
        if key not in index:
            index[key] = len(coords)
            coords.append(xyz)
        return index[key]

    n = struct.unpack("<I", data[80:84])[0] if len(data) >= 84 else -1
    if len(data) == 84 + 50 * n:
        raw = np.frombuffer(data[84:], dtype=np.dtype([("n", "<3f4"), ("v", "<9f4"), ("a", "<u2")]))
        for tri in raw["v"]:
            xyz = tri.reshape(3, 3).astype(float)
            faces.append([vertex(tuple(tri[3 * j : 3 * j + 3].tolist()), tuple(xyz[j])) for j in range(3)])
    else:
        tri: list[int] = []
        for line in data.decode().splitlines()[1:]:
            words = line.split()
            if words and words[0] == "vertex":
                tri.append(vertex(tuple(words[1:4]), tuple(float(x) for x in words[1:4])))
                if len(tri) == 3:
                    faces.append(tri)
                    tri = []
            elif words and words[0] == "endsolid":
                break
    return np.asarray(coords) / 1000.0, np.asarray(faces, dtype=np.int64)


def reference_cog(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Uniform-density centre of gravity by signed tetrahedra (§1.8)."""
    v0, v1, v2 = (vertices[faces[:, j]] for j in range(3))
    vol = np.einsum("ij,ij->i", v0, np.cross(v1, v2))
    return (vol[:, None] * (v0 + v1 + v2)).sum(axis=0) / (4.0 * vol.sum())


def reference_geometry(name: str) -> PartGeometry:
    """All mesh vertices in reference order (used as the 'hull' so tie-breaks match the reference)."""
    vertices, faces = read_reference_stl(CAD / name)
    cog = reference_cog(vertices, faces)
    size = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    return PartGeometry(vertices, faces, cog, vertices, size)


def _blocks(path: Path):
    """Parse a place vector file into (gripper, mean, cov, support, message, mean_out, cov_out) blocks."""
    # Numbers are whitespace separated; an error message is the rest of the next non-blank line (§8).
    lines = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
    pos = 0
    blocks = []
    while pos < len(lines):
        stream = []
        while len(stream) < 6 + 6 + 36 + 1 + 1:
            stream.extend(float(x) for x in lines[pos].split())
            pos += 1
        gripper, mean = np.array(stream[:6]), np.array(stream[6:12])
        cov = np.array(stream[12:48]).reshape(6, 6)
        support, flag = stream[48], int(stream[49])
        if flag == 0:
            blocks.append((gripper, mean, cov, support, lines[pos], None, None))
            pos += 1
        else:
            out: list[float] = []
            while len(out) < 42:
                out.extend(float(x) for x in lines[pos].split())
                pos += 1
            blocks.append((gripper, mean, cov, support, None, np.array(out[:6]), np.array(out[6:]).reshape(6, 6)))
    return blocks


MESH = {"cones": "cones.stl", "gearmotor": "gearmotor.stl", "tetrahedron_1": "test_tetrahedron_1.stl",
        "tetrahedron_2": "test_tetrahedron_2.stl"}  # fmt: skip


def _cases():
    if not VECTORS.is_dir():
        return [pytest.param(None, None, None, marks=pytest.mark.skip(reason="../shared is absent"))]
    cases = []
    for tolerances in ("reference", "default"):
        for path in sorted(VECTORS.glob("place_test_*.txt")):
            for k in range(len(_blocks(path))):
                marks = []
                bad = KNOWN_BAD.get((path.name, k + 1))
                if bad and (tolerances == "reference" or path.name in GEOMETRY_BAD):
                    marks.append(pytest.mark.xfail(reason=bad, strict=True))
                case_id = f"{tolerances}-{path.stem}-{k + 1}"
                cases.append(pytest.param(path.name, k, tolerances, marks=marks, id=case_id))
    return cases


def _mesh_for(filename: str) -> str:
    stem = filename.removeprefix("place_test_").removesuffix(".txt")
    for key, mesh in MESH.items():
        if stem.startswith(key):
            return mesh
    raise KeyError(filename)


_GEOMETRY: dict[str, PartGeometry] = {}


def _geometry(mesh: str) -> PartGeometry:
    if mesh not in _GEOMETRY:
        _GEOMETRY[mesh] = reference_geometry(mesh)
    return _GEOMETRY[mesh]


def assert_close(actual: np.ndarray, expected: np.ndarray) -> None:
    """The reference tests' tolerance: |a − e| < 1e-6·max(1, e) with the signed expected value."""
    bound = 1e-6 * np.maximum(1.0, expected)
    bad = ~(np.abs(actual - expected) < bound)
    assert not bad.any(), f"max |a-e| = {np.abs(actual - expected).max():.3e}\nactual\n{actual}\nexpected\n{expected}"


@pytest.mark.parametrize(("filename", "k", "tolerances"), _cases())
def test_place_vector(filename: str, k: int, tolerances: str) -> None:
    gripper, mean, cov, support, message, mean_out, cov_out = _blocks(VECTORS / filename)[k]
    geom = _geometry(_mesh_for(filename))
    X_WG = rpy_matrix(gripper)
    tol = Tolerances.reference() if tolerances == "reference" else None
    if "_Lie_" in filename:
        belief = PoseBelief(rpy_matrix(mean), cov, "G")
        result = place_update(geom, belief, X_WG, support_z=support, mode="linear", tolerances=tol)
        if message is not None:
            assert result.belief is None and result.reasons == (message,)
            return
        assert result.belief is not None, result.reasons
        assert_close(matrix_rpy(result.belief.mean), mean_out)
        assert_close(result.belief.cov, cov_out)
    else:
        if message is not None:
            with pytest.raises(ActionFailed) as err:
                place_linear_rpy(geom, mean, cov, X_WG, support_z=support, tolerances=tol)
            assert err.value.reason == message
            return
        p_new, cov_new = place_linear_rpy(geom, mean, cov, X_WG, support_z=support, tolerances=tol)
        assert_close(p_new, mean_out)
        assert_close(cov_new, cov_out)
