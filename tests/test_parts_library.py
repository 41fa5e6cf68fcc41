"""The 13 built-in parts: validity, grasps/subframes, agreement with the real CAD, Drake export, CLI."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from uamp_drake.part import SYMMETRIC_X_PARTS, Part, PartError, load_wrs_parts, parse_pose_xyzrpy
from uamp_drake.parts import PART_NAMES, ensure_part_models, export_part_models, get_part
from uamp_drake.se3 import inverse

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
WRS = SHARED / "wrs2020"
needs_wrs = pytest.mark.skipif(not (WRS / "parts_list.yaml").is_file(), reason="shared/wrs2020 not available")


@pytest.fixture(scope="module")
def real_parts() -> dict[str, Part]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # output_pulley / motor repairs are tested in test_part.py
        parts = load_wrs_parts(WRS)
        # the base's metadata is written in its mesh_pose frame; ours is the mesh frame
        parts["base_in_mesh_frame"] = Part.from_wrs_metadata(WRS / "meshes" / "01-BASE.stl", WRS / "object_metadata"
                                                             / "base.yaml", "base", apply_mesh_pose=True)
    return parts


def test_part_names_in_table_order():
    assert PART_NAMES == ("base", "panel_motor", "panel_bearing", "motor", "motor_pulley", "bearing", "shaft",
                          "end_cap", "bearing_spacer", "output_pulley", "idler_spacer", "idler_pulley",
                          "idler_pin")


def test_unknown_part_lists_valid_names():
    with pytest.raises(PartError, match="panel_bearing"):
        get_part("gear")


def test_get_part_is_cached():
    assert get_part("shaft") is get_part("shaft")


@pytest.mark.parametrize("name", PART_NAMES)
def test_every_part_is_a_valid_closed_solid(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # our own parts must not need any repair
        part = get_part(name)
    assert part.name == name
    assert part.mesh.is_watertight and part.mesh.is_winding_consistent and not part.mass_from_hull
    assert part.volume > 0 and part.mass > 0
    assert part.symmetric_x == (name in SYMMETRIC_X_PARTS)
    assert len(part.grasps) >= 2 and len(part.subframes) >= 1
    assert len(part.hull_vertices) <= 300 and len(part.vertices) <= 2000  # action models run on the hull
    assert np.all(np.linalg.eigvalsh(part.inertia) > 0)
    # the CoG is inside the hull and every hull face supports the part
    assert np.all(part.hull_normals @ part.cog < part.hull_offsets)
    assert np.all(part.vertices @ part.hull_normals.T <= part.hull_offsets + 1e-9)


def test_panel_bearing_has_the_screw_hole_subframes_of_the_bearing_plate_experiment():
    part = get_part("panel_bearing")
    for k in (1, 2):
        X = part.subframes[f"bottom_screw_hole_{k}"]
        # on the wall's front face (y = 5 mm), 15 mm up, 6 mm from each end
        np.testing.assert_allclose(X[:3, 3], [0.006 if k == 1 else 0.110, 0.005, 0.015], atol=1e-12)
        np.testing.assert_allclose(X[:3, 0], [0, -1, 0], atol=1e-12)  # x = screw axis, into the wall
    # the hole exists: no mesh vertex inside the hole's cylinder through the wall
    p = part.vertices
    for x in (0.006, 0.110):
        in_wall = (p[:, 1] > 1e-4) & (p[:, 1] < 0.005 - 1e-4)
        r = np.hypot(p[:, 0] - x, p[:, 2] - 0.015)
        assert not np.any(in_wall & (r < 0.002))


@needs_wrs
@pytest.mark.parametrize("name", PART_NAMES)
def test_matches_the_real_cad_in_the_same_frame(name, real_parts):
    ours, real = get_part(name), real_parts[name]
    np.testing.assert_allclose(ours.bounds, real.bounds, atol=0.5e-3)  # same frame: min/max corners agree
    assert ours.volume == pytest.approx(real.volume, rel=0.10)
    assert np.linalg.norm(ours.cog - real.cog) < 1e-3


@needs_wrs
@pytest.mark.parametrize("name", PART_NAMES)
def test_grasps_and_subframes_match_the_metadata(name, real_parts):
    ours, real = get_part(name), real_parts["base_in_mesh_frame" if name == "base" else name]
    assert list(ours.grasps) == list(real.grasps)  # names and order (the planner's candidate order)
    assert set(ours.subframes) == set(real.subframes)
    for kind, tol in (("grasps", 1e-3), ("subframes", 4e-3)):
        for key, X in getattr(ours, kind).items():
            ref = getattr(real, kind)[key]
            np.testing.assert_allclose(X[:3, :3], ref[:3, :3], atol=1e-9, err_msg=f"{name} {key}")
            assert np.linalg.norm(X[:3, 3] - ref[:3, 3]) < tol, (name, key)


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("models")
    return {n: export_part_models(get_part(n), out) for n in PART_NAMES}


@pytest.mark.parametrize("name", PART_NAMES)
def test_sdf_parses_in_drake_with_the_right_mass_and_inertia(name, exported):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    part = get_part(name)
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(exported[name]))
    plant.Finalize()
    M = plant.GetBodyByName(name).default_spatial_inertia()
    assert M.get_mass() == pytest.approx(part.mass, rel=1e-6)
    np.testing.assert_allclose(M.get_com(), part.cog, atol=1e-9)
    c = part.cog
    I_origin = part.inertia + part.mass * ((c @ c) * np.eye(3) - np.outer(c, c))
    np.testing.assert_allclose(M.CalcRotationalInertia().CopyToFullMatrix3(), I_origin,
                               rtol=1e-6, atol=1e-6 * np.abs(I_origin).max())


def test_obj_files_have_normals_and_hydroelastic_mesh_registers(exported):
    from pydrake.geometry import Role
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    sdf = exported["panel_bearing"]
    for obj in (sdf.with_suffix(".obj"), sdf.with_name("panel_bearing_visual.obj")):
        text = obj.read_text()
        assert "\nvn " in text and "//" in text
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.001)
    Parser(plant).AddModels(str(sdf))
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    ids = plant.GetCollisionGeometriesForBody(plant.GetBodyByName("panel_bearing"))
    assert len(ids) == 2  # plate and wall
    for gid in ids:
        assert inspector.GetShape(gid).__class__.__name__ == "Convex"
        assert inspector.GetProximityProperties(gid).HasProperty("hydroelastic", "compliance_type")
    builder.Build()  # the hydroelastic rigid representation of the mesh is computed here
    assert inspector.GetPerceptionProperties(inspector.GetGeometries(
        plant.GetBodyFrameIdOrThrow(plant.GetBodyByName("panel_bearing").index()), Role.kPerception)[0]) is not None


def test_export_is_deterministic_and_atomic(tmp_path):
    first = ensure_part_models(("end_cap",), tmp_path)["end_cap"]
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in tmp_path.iterdir()}
    ensure_part_models(("end_cap",), tmp_path)
    after = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in tmp_path.iterdir()}
    assert before == after  # identical content is not rewritten
    assert sorted(before) == ["end_cap.obj", "end_cap.sdf"] + [f"end_cap_collision_{k}.obj" for k in range(6)] + [
        "end_cap_visual.obj"]  # no temp files left
    assert first == tmp_path / "end_cap.sdf"


def test_cli_parts_json(capsys):
    from uamp_drake.cli import main

    assert main(["parts", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list(PART_NAMES)
    shaft = rows[PART_NAMES.index("shaft")]
    d = 0.01 * np.cos(np.pi / 48)  # 48-gon phased so that its faces (not vertices) point along y and z
    np.testing.assert_allclose(shaft["extents_m"], [0.075, d, d], atol=1e-9)
    assert shaft["symmetric_x"] is True and shaft["n_grasps"] == 12
    for key in ("volume_m3", "cog_m", "n_hull_faces", "mass_kg", "n_vertices"):
        assert key in shaft
    assert main(["parts"]) == 0
    table = capsys.readouterr().out
    assert "panel_bearing" in table and "hull faces" in table


@needs_wrs
def test_apply_mesh_pose_maps_base_metadata_into_the_mesh_frame(real_parts):
    raw, mapped = real_parts["base"], real_parts["base_in_mesh_frame"]
    X_MO = inverse(parse_pose_xyzrpy([0.2, 0, 0.12, 0, "pi", 0]))
    np.testing.assert_allclose(mapped.subframes["corner_1"], X_MO @ raw.subframes["corner_1"])
    np.testing.assert_allclose(mapped.subframes["corner_1"][:3, 3], [0.2, 0.01, 0.12], atol=1e-12)


@needs_wrs
def test_cli_parts_cad_json(capsys):
    from uamp_drake.cli import main

    assert main(["parts", "--json", "--cad", str(WRS)]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 13
    assert rows[0]["name"] == "base"
    np.testing.assert_allclose(rows[0]["extents_m"], [0.2, 0.028, 0.12], atol=1e-9)


def test_collision_pieces_are_simple_convex_plate_and_wall():
    from uamp_drake.parts.collision import collision_hulls

    part = get_part("panel_bearing")
    hulls = collision_hulls(part)
    assert len(hulls) == 2 and all(h.is_convex for h in hulls)
    assert sum(len(h.faces) for h in hulls) < 0.2 * len(part.faces)  # no screw holes, few facets
    lo = np.min([h.bounds[0] for h in hulls], axis=0)
    hi = np.max([h.bounds[1] for h in hulls], axis=0)
    np.testing.assert_allclose(lo, part.vertices.min(axis=0), atol=1e-9)  # same outer extents as the part
    np.testing.assert_allclose(hi, part.vertices.max(axis=0), atol=1e-9)
    # plate + wall of an L (not its hull): close to the solid's volume plus the filled holes
    assert part.volume < sum(h.volume for h in hulls) < 1.15 * part.volume  # the hull alone is 2.8x
    with pytest.raises(PartError, match="cuts"):
        from uamp_drake.parts.collision import split_pieces

        split_pieces(part, 1, [1.0])


@pytest.mark.parametrize("name", ["shaft", "idler_pin", "idler_spacer"])
def test_round_part_lying_flat_has_a_horizontal_grasp(name):
    """Every grasp closing axis y_G (⟂ the part axis) is the normal of a side face: a part lying on any
    side face has grasps whose pads close horizontally on two flat faces."""
    part = get_part(name)
    n = part.mesh.face_normals
    side = n[np.abs(n[:, 0]) < 1e-9]
    closing = np.array([X[:3, 1] for X in part.grasps.values()])
    assert np.all(np.abs(closing[:, 0]) < 1e-9)
    assert np.all(np.max(closing @ side.T, axis=1) > 1 - 1e-9)  # +y_G is a face normal
    assert np.all(np.min(closing @ side.T, axis=1) < -1 + 1e-9)  # and so is -y_G
    # resting on a side face (normal -z_W): some grasp closes horizontally
    rest = side[np.argmax(side[:, 1])]
    assert np.any(np.abs(closing @ rest) < 1e-9)
