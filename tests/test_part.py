"""Part: units, mass properties, merged hull faces, repair warnings, errors, the pose parser."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from uamp_drake.part import (
    NON_SYMMETRIC_X_PARTS,
    SYMMETRIC_X_PARTS,
    WRS_PART_NAMES,
    HullFace,
    Part,
    PartError,
    load_wrs_parts,
    parse_pose_xyzrpy,
)
from uamp_drake.se3 import xyzrpy_to_matrix

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
WRS = SHARED / "wrs2020"
needs_wrs = pytest.mark.skipif(not (WRS / "parts_list.yaml").is_file(), reason="shared/wrs2020 not available")


def unit_cube(side: float = 1.0, origin=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=(side, side, side))
    box.apply_translation(np.asarray(origin) + side / 2)
    return box


# --------------------------------------------------------------------------------------- mass, hull
def test_unit_cube_mass_properties_and_six_faces():
    part = Part.from_mesh(unit_cube(0.1), units="m", name="cube", density=1000.0)
    assert part.volume == pytest.approx(1e-3, rel=1e-12)
    assert part.mass == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(part.cog, [0.05, 0.05, 0.05], atol=1e-15)
    np.testing.assert_allclose(part.inertia, np.eye(3) * (1.0 * 0.1**2 / 6), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(part.extents, [0.1, 0.1, 0.1])
    assert len(part.hull_vertices) == 8
    assert len(part.hull_faces) == 6  # 12 hull triangles merged pairwise
    normals = np.array([f.normal for f in part.hull_faces])
    np.testing.assert_allclose(np.sort(np.abs(normals).sum(axis=1)), np.ones(6), atol=1e-12)
    for face in part.hull_faces:
        assert isinstance(face, HullFace)
        assert len(face.vertex_indices) == 4
        pts = part.hull_vertices[list(face.vertex_indices)]
        np.testing.assert_allclose(pts @ face.normal, face.offset, atol=1e-12)
        # outward: every hull vertex is on the inner side, the CoG strictly inside
        assert np.all(part.hull_vertices @ face.normal <= face.offset + 1e-12)
        assert part.cog @ face.normal < face.offset - 0.04
        assert face.plane_d == -face.offset
        assert face.area == pytest.approx(0.01, rel=1e-9)
        # counter-clockwise seen from outside
        a, b, c = pts[0], pts[1], pts[2]
        assert np.cross(b - a, c - b) @ face.normal > 0
    np.testing.assert_allclose(part.hull_normals, normals)


def test_hull_faces_are_deterministic_and_merge_with_relative_tolerance():
    # a large flat box in millimetres scale: the merge must not depend on an absolute 1e-9 tolerance
    box = trimesh.creation.box(extents=(200.0, 8.0, 120.0))
    box = box.subdivide().subdivide()  # many coplanar triangles on each face
    a = Part.from_mesh(box, units="mm", name="plate")
    b = Part.from_mesh(box.copy(), units="mm", name="plate")
    assert len(a.hull_faces) == 6
    assert [f.vertex_indices for f in a.hull_faces] == [f.vertex_indices for f in b.hull_faces]
    np.testing.assert_array_equal(a.hull_normals, b.hull_normals)
    assert a.hull_faces[0].area >= a.hull_faces[-1].area  # largest faces first


def test_cylinder_hull_faces_keep_facets_separate():
    cyl = trimesh.creation.cylinder(radius=0.01, height=0.02, sections=32)
    part = Part.from_mesh(cyl, units="m", name="cyl")
    assert len(part.hull_faces) == 32 + 2


def test_millimetre_mesh_is_converted(tmp_path):
    path = tmp_path / "block.stl"
    mesh = trimesh.creation.box(extents=(20.0, 10.0, 5.0))
    mesh.apply_translation((10.0, 5.0, 2.5))
    mesh.export(path)
    part = Part.from_mesh(path, units="mm")
    assert part.name == "block"
    np.testing.assert_allclose(part.extents, [0.02, 0.01, 0.005], rtol=1e-6)
    np.testing.assert_allclose(part.cog, [0.01, 0.005, 0.0025], rtol=1e-6)
    assert part.volume == pytest.approx(1e-6, rel=1e-6)
    assert part.mass == pytest.approx(2.7e-3, rel=1e-6)  # default density 2700 kg/m^3
    np.testing.assert_allclose(part.vertices.max(axis=0), [0.02, 0.01, 0.005], rtol=1e-6)


def test_cog_of_l_shape_by_signed_tetrahedra():
    a = trimesh.creation.box(extents=(2.0, 1.0, 1.0))
    a.apply_translation((1.0, 0.5, 0.5))
    b = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b.apply_translation((0.5, 1.5, 0.5))
    l_shape = trimesh.boolean.union([a, b])
    part = Part.from_mesh(l_shape, units="m", name="L")
    # three unit cubes at (1.5, .5), (.5, .5), (.5, 1.5)
    np.testing.assert_allclose(part.cog, [2.5 / 3, 2.5 / 3, 0.5], atol=1e-12)
    assert part.volume == pytest.approx(3.0)


def test_grasps_and_subframes_are_validated_and_read_only():
    X = xyzrpy_to_matrix([0.01, 0, 0.02, 0, math.pi / 2, 0])
    part = Part.from_mesh(unit_cube(0.05), units="m", name="c", grasps={"g": X}, subframes={"f": np.eye(4)},
                          symmetric_x=True)
    np.testing.assert_array_equal(part.grasps["g"], X)
    assert part.symmetric_x is True
    with pytest.raises(ValueError):
        part.grasps["g"][0, 3] = 1.0
    with pytest.raises(ValueError):
        part.vertices[0, 0] = 1.0
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(PartError, match="grasp .g. rotation is not orthonormal"):
        Part.from_mesh(unit_cube(0.05), units="m", name="c", grasps={"g": bad})
    with pytest.raises(PartError, match="subframe .f. must be a 4x4"):
        Part.from_mesh(unit_cube(0.05), units="m", name="c", subframes={"f": np.eye(3)})


# ---------------------------------------------------------------------------------------- errors
def test_flat_mesh_is_rejected():
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0]],
                           faces=[[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]], process=False)
    with pytest.raises(PartError, match="degenerate"):
        Part.from_mesh(flat, units="m", name="flat")


def test_nan_vertices_are_rejected():
    cube = unit_cube(0.1)
    v = cube.vertices.copy()
    v[3, 1] = np.nan
    with pytest.raises(PartError, match="NaN"):
        Part.from_mesh(trimesh.Trimesh(v, cube.faces, process=False), units="m", name="nan")
    v[3, 1] = np.inf
    with pytest.raises(PartError, match="NaN or infinite"):
        Part.from_mesh(trimesh.Trimesh(v, cube.faces, process=False), units="m", name="inf")


def test_fewer_than_four_points_and_empty_are_rejected():
    tri = trimesh.Trimesh(vertices=[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], faces=[[0, 1, 2], [0, 2, 1]],
                          process=False)
    with pytest.raises(PartError, match="fewer than 4"):
        Part.from_mesh(tri, units="m", name="tri")
    with pytest.raises(PartError, match="empty"):
        Part.from_mesh(trimesh.Trimesh(), units="m", name="empty")


def test_unit_size_checks_suggest_the_other_unit():
    big = unit_cube(50.0)  # 50 "m": really 50 mm
    with pytest.raises(PartError, match="units='mm'"):
        Part.from_mesh(big, units="m", name="big")
    tiny = unit_cube(0.05)  # 0.05 "mm": really 5 cm
    with pytest.raises(PartError, match="units='m'"):
        Part.from_mesh(tiny, units="mm", name="tiny")
    with pytest.raises(PartError, match="units must be"):
        Part.from_mesh(tiny, units="cm", name="x")


def test_bad_paths_and_formats(tmp_path):
    with pytest.raises(PartError, match="does not exist"):
        Part.from_mesh(tmp_path / "missing.stl", units="mm")
    (tmp_path / "x.step").write_text("solid")
    with pytest.raises(PartError, match="unsupported format"):
        Part.from_mesh(tmp_path / "x.step", units="mm")


def test_missing_triangle_warns_and_is_repaired():
    cube = unit_cube(0.1).subdivide()
    open_mesh = trimesh.Trimesh(cube.vertices, cube.faces[1:], process=False)
    assert not open_mesh.is_watertight
    with pytest.warns(UserWarning, match="not watertight"):
        part = Part.from_mesh(open_mesh, units="m", name="open")
    assert part.mesh.is_watertight and not part.mass_from_hull
    assert part.volume == pytest.approx(1e-3, rel=1e-9)
    np.testing.assert_allclose(part.cog, [0.05] * 3, atol=1e-12)


def test_flipped_triangle_warns_and_is_repaired():
    cube = unit_cube(0.1)
    faces = cube.faces.copy()
    faces[5] = faces[5][::-1]
    with pytest.warns(UserWarning, match="inconsistent winding"):
        part = Part.from_mesh(trimesh.Trimesh(cube.vertices, faces, process=False), units="m", name="flip")
    assert part.volume == pytest.approx(1e-3, rel=1e-9)


def test_unrepairable_mesh_falls_back_to_hull_mass_properties():
    cube = unit_cube(0.1).subdivide().subdivide()
    # two triangles of one vertex fan that share only that vertex: two boundary loops through one
    # vertex, which the fan filler refuses (it is not a simple loop)
    degree = np.bincount(cube.faces.ravel())
    vertex = int(np.argmax(degree))
    fan = np.flatnonzero(np.any(cube.faces == vertex, axis=1))
    first = fan[0]
    other = next(f for f in fan[1:] if len(set(cube.faces[f]) & set(cube.faces[first])) == 1)
    keep = np.ones(len(cube.faces), dtype=bool)
    keep[[first, other]] = False
    holed = trimesh.Trimesh(cube.vertices, cube.faces[keep], process=False)
    with pytest.warns(UserWarning, match="convex hull"):
        part = Part.from_mesh(holed, units="m", name="holed")
    assert part.mass_from_hull
    assert part.volume == pytest.approx(1e-3, rel=1e-9)  # the hull of a cube is the cube
    np.testing.assert_allclose(part.cog, [0.05] * 3, atol=1e-12)


def test_bad_density_and_name():
    with pytest.raises(PartError, match="density"):
        Part.from_mesh(unit_cube(0.1), units="m", name="d", density=-1.0)
    with pytest.raises(PartError, match="name"):
        Part(unit_cube(0.1), name="")


# ------------------------------------------------------------------------------------- pose parser
@pytest.mark.parametrize(
    ("text", "value"),
    [("pi", math.pi), ("-pi/2", -math.pi / 2), ("pi/2 + pi/4", 0.75 * math.pi), ("2*pi/3", 2 * math.pi / 3),
     ("-(pi - 1)", 1 - math.pi), ("0.5", 0.5), (" 1e-3 ", 1e-3)],
)
def test_pose_parser_evaluates_pi_expressions(text, value):
    X = parse_pose_xyzrpy([0, 0, 0, text, 0, 0])
    np.testing.assert_allclose(X, xyzrpy_to_matrix([0, 0, 0, value, 0, 0]), atol=1e-15)


def test_pose_parser_convention_trans_rz_ry_rx():
    X = parse_pose_xyzrpy([0.1, -0.2, 0.3, "pi/2", 0, "pi/2"])
    # Rz(pi/2) Rx(pi/2): x -> y, y -> z, z -> x
    np.testing.assert_allclose(X[:3, :3], [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(X[:3, 3], [0.1, -0.2, 0.3])
    X = parse_pose_xyzrpy([0, 0, 0, 0, "pi/2", 0])  # Ry(pi/2): x -> -z
    np.testing.assert_allclose(X[:3, 0], [0, 0, -1], atol=1e-15)


@pytest.mark.parametrize(
    "text",
    ["__import__('os').system('true')", "pi**2", "open('x')", "e", "pi.real", "[1]", "1 if 1 else 2",
     "lambda: 1", "pi/0", "1e400", "True", ""],
)
def test_pose_parser_rejects_unsafe_or_invalid_expressions(text):
    with pytest.raises(PartError):
        parse_pose_xyzrpy([0, 0, 0, text, 0, 0])


def test_pose_parser_rejects_wrong_length_and_types():
    with pytest.raises(PartError, match="6 entries"):
        parse_pose_xyzrpy([0, 0, 0])
    with pytest.raises(PartError, match="6 entries"):
        parse_pose_xyzrpy("0 0 0 0 0 0")
    with pytest.raises(PartError, match="boolean"):
        parse_pose_xyzrpy([0, 0, 0, True, 0, 0])
    with pytest.raises(PartError, match="type"):
        parse_pose_xyzrpy([0, 0, 0, None, 0, 0])


# ---------------------------------------------------------------------------------- WRS metadata
def test_from_wrs_metadata_on_a_synthetic_folder(tmp_path):
    mesh = trimesh.creation.box(extents=(30.0, 10.0, 10.0))
    mesh.export(tmp_path / "s.stl")
    (tmp_path / "shaft.yaml").write_text(
        "grasp_points:\n- grasp_name: g1\n  pose_xyzrpy: [0.01, 0, 0, 'pi/2', 0, 0]\n"
        "- grasp_name: g0\n  pose_xyzrpy: [0, 0, 0, 0, 0, 0]\n"
        "subframes:\n- name: tip\n  pose_xyzrpy: [0.015, 0, 0, 0, 0, 'pi']\n"
    )
    part = Part.from_wrs_metadata(tmp_path / "s.stl", tmp_path / "shaft.yaml")
    assert part.name == "shaft" and part.symmetric_x
    assert list(part.grasps) == ["g1", "g0"]  # metadata order is kept
    np.testing.assert_allclose(part.subframes["tip"][:3, 3], [0.015, 0, 0])
    with pytest.raises(PartError, match="symmetric_x"):
        Part.from_wrs_metadata(tmp_path / "s.stl", tmp_path / "shaft.yaml", name="widget")
    (tmp_path / "bad.yaml").write_text("grasp_points:\n- grasp_name: g\n  pose_xyzrpy: [0, 0, 0, 'x', 0, 0]\n")
    with pytest.raises(PartError, match="'g'"):
        Part.from_wrs_metadata(tmp_path / "s.stl", tmp_path / "bad.yaml", symmetric_x=False)


def test_symmetry_lists_cover_the_13_parts():
    assert SYMMETRIC_X_PARTS | NON_SYMMETRIC_X_PARTS == set(WRS_PART_NAMES)
    assert not SYMMETRIC_X_PARTS & NON_SYMMETRIC_X_PARTS
    assert len(WRS_PART_NAMES) == 13


@needs_wrs
def test_all_13_real_parts_load_with_metadata():
    with pytest.warns(UserWarning) as record:
        parts = load_wrs_parts(WRS)
    messages = [str(w.message) for w in record]
    assert any("output_pulley" in m and "not watertight" in m for m in messages)
    assert list(parts) == list(WRS_PART_NAMES)
    counts = {"base": 2, "panel_motor": 13, "panel_bearing": 29, "motor": 12, "motor_pulley": 24,
              "bearing": 12, "shaft": 12, "end_cap": 24, "bearing_spacer": 12, "output_pulley": 12,
              "idler_spacer": 24, "idler_pulley": 12, "idler_pin": 12}  # ALGORITHMS.md §7.3
    for name, part in parts.items():
        assert len(part.grasps) == counts[name], name
        assert part.symmetric_x == (name in SYMMETRIC_X_PARTS)
        assert part.mesh.is_watertight and not part.mass_from_hull
        assert next(iter(part.grasps)) in ("default_grasp", "grasp_1")
        assert np.all(part.extents > 0.003) and np.all(part.extents < 0.21)
    assert "bottom_screw_hole_1" in parts["panel_bearing"].subframes
    np.testing.assert_allclose(parts["shaft"].extents, [0.075, 0.010, 0.010], atol=1e-6)
    np.testing.assert_allclose(parts["base"].grasps["default_grasp"][:3, 3], [0.1, -0.015, 0.06])
