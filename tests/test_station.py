"""Station builder: scenario loading, building for test parts and built-in parts, stepping a Simulator."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from pydrake.systems.analysis import Simulator
from uamp_drake.systems import station as station_module
from uamp_drake.systems.scenario import PartSpec, Scenario, ScenarioError, load_scenario
from uamp_drake.systems.station import make_station


def l_plate() -> trimesh.Trimesh:
    """An L-shaped plate (m): 60 x 40 x 5 mm base with a 5 mm x 40 mm x 30 mm flange."""
    base = trimesh.creation.box([0.06, 0.04, 0.005], trimesh.transformations.translation_matrix([0, 0, 0.0025]))
    wall = trimesh.creation.box([0.005, 0.04, 0.03],
                                trimesh.transformations.translation_matrix([0.0275, 0, 0.015]))
    return trimesh.boolean.union([base, wall])


def test_load_scenario_rejects_bad_input() -> None:
    with pytest.raises(ScenarioError, match="unknown"):
        load_scenario("not_a_field: 1")
    with pytest.raises(ScenarioError, match="arm_kp"):
        load_scenario("arm_kp: [1, 2]")
    with pytest.raises(ScenarioError, match="exactly one"):
        load_scenario("part: {xyzrpy: [0.4, 0, 0, 0, 0, 0]}")
    scenario = load_scenario("time_step: 0.004\npart: {mesh_file: a.obj, contact: {mu: 0.3}}")
    assert scenario.time_step == 0.004 and scenario.part.contact.mu == 0.3


def test_station_holds_the_arm_and_the_part_rests() -> None:
    scenario = Scenario(part=PartSpec(mesh_file="(given)", xyzrpy=[0.45, 0.05, 0.0, 0.0, 0.0, 0.3]))
    diagram, station = make_station(scenario, part=l_plate())
    context = diagram.CreateDefaultContext()
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    q0 = plant.GetPositions(plant_context, station.arm)
    np.testing.assert_allclose(q0, scenario.q0)
    diagram.GetInputPort("arm.desired_state").FixValue(context, np.r_[q0, np.zeros(6)])
    diagram.GetInputPort("gripper.desired_state").FixValue(context, [0.04, 0.04, 0.0, 0.0])
    X_WO0 = plant.EvalBodyPoseInWorld(plant_context, station.part_body)
    assert X_WO0.translation()[2] == pytest.approx(0.0, abs=1e-12)  # dropped onto the table top
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.5)
    X_WO = plant.EvalBodyPoseInWorld(plant_context, station.part_body)
    assert np.abs(X_WO.translation() - X_WO0.translation()).max() < 1e-3  # rests (sinks < 1 mm)
    assert np.abs(plant.GetPositions(plant_context, station.arm) - q0).max() < 1e-4
    np.testing.assert_allclose(plant.GetPositions(plant_context, station.gripper), [0.04, 0.04], atol=1e-4)


def test_station_builds_for_every_built_in_part() -> None:
    parts = pytest.importorskip("uamp_drake.parts")
    if not hasattr(parts, "PART_NAMES"):
        pytest.skip("uamp_drake.parts has no PART_NAMES yet")
    for name in parts.PART_NAMES:
        diagram, station = make_station(Scenario(part=PartSpec(name=name)))
        context = diagram.CreateDefaultContext()
        mass = station.plant.CalcTotalMass(station.plant.GetMyContextFromRoot(context), [station.part])
        assert mass > 0, name
        diagram.GetInputPort("arm.desired_state").FixValue(context, np.r_[station.scenario.q0, np.zeros(6)])
        diagram.GetInputPort("gripper.desired_state").FixValue(context, [0.04, 0.04, 0.0, 0.0])
        Simulator(diagram, context).AdvanceTo(0.01)


def test_meshcat_camera_looks_at_the_workspace() -> None:
    """The camera pose is part of the recording (StaticHtml), pointing at the part's start position."""
    import base64
    import re

    from pydrake.geometry import Meshcat

    def camera_messages(meshcat: Meshcat) -> list[bytes]:
        blobs = (base64.b64decode(b) for b in re.findall(r"base64,([A-Za-z0-9+/=]+)", meshcat.StaticHtml()))
        return [b for b in blobs if b"/Cameras/default/rotated/<object>" in b and b"position" in b]

    meshcat = Meshcat()
    assert camera_messages(meshcat) == []  # Meshcat's default camera: far away, set by the browser
    scenario = Scenario(part=PartSpec(mesh_file="(given)", xyzrpy=[0.5, 0.1, 0.0, 0.0, 0.0, 0.0]))
    make_station(scenario, part=l_plate(), meshcat=meshcat)
    (message,) = camera_messages(meshcat)
    target = np.array([0.5, 0.1, 0.0]) + [0.0, 0.0, station_module.CAMERA_TARGET_HEIGHT]
    camera = target + station_module.CAMERA_OFFSET_W
    expected = np.array([camera[0], camera[2], -camera[1]])  # three.js is y-up: (x, z, -y) of the world position
    floats = np.array([np.frombuffer(message[i + 1:i + 9], ">f8")[0]
                       for i in range(len(message) - 8) if message[i] == 0xCB])
    assert any(np.allclose(floats[k:k + 3], expected, atol=1e-9) for k in range(len(floats) - 2)), floats
