"""Station builder: UR5e + flat-pad gripper + table + part in one MultibodyPlant (SAP, hydroelastic).

Control is the plant's built-in actuator PD (implicit in SAP): each robot model instance has a
``desired_state`` input (q, v); gravity is disabled on the robot instances, so the PD needs no gravity
compensation. The fingers are force limited by their 40 N effort limit: command them past contact.
Frames: W world (table top is z = 0 for the default scenario), G the gripper tip frame ``tip``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    CollisionFilterDeclaration,
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    ProximityProperties,
    Role,
    RoleAssign,
    SceneGraph,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import (
    ModelInstanceIndex,
    PdControllerGains,
    RigidBody,
)
from pydrake.systems.framework import Diagram, DiagramBuilder
from uamp_drake.systems.models import (
    ARM_JOINTS,
    FINGER_JOINTS,
    GRIPPER_URDF,
    TABLE_URDF,
    UR5E_URDF,
    make_parser,
)
from uamp_drake.systems.scenario import ContactSpec, PartSpec, Scenario, ScenarioError

from uamp_drake.data_paths import cache_dir
from uamp_drake.part import Part
from uamp_drake.parts import export_part_models, get_part


@dataclass
class Station:
    """Handles into a station added to a `DiagramBuilder` (the plant is finalized)."""

    plant: MultibodyPlant
    scene_graph: SceneGraph
    arm: ModelInstanceIndex
    gripper: ModelInstanceIndex
    table: ModelInstanceIndex
    part: ModelInstanceIndex | None
    part_body: RigidBody | None
    part_mesh: trimesh.Trimesh | None  # in the part frame O, metres
    scenario: Scenario
    meshcat: Meshcat | None = None
    part_visual_file: Path | None = None  # OBJ (facet normals) of the part, for extra Meshcat copies
    visualizer: MeshcatVisualizer | None = None

    @property
    def tip_frame(self):
        """The gripper tip frame G."""
        return self.plant.GetFrameByName("tip", self.gripper)


def xyzrpy_to_transform(xyzrpy: list[float] | np.ndarray) -> RigidTransform:
    """``[x, y, z, roll, pitch, yaw]`` (m, rad) → ``Trans(x,y,z) Rz(yaw) Ry(pitch) Rx(roll)``."""
    v = np.asarray(xyzrpy, dtype=float)
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise ScenarioError(f"a pose needs 6 finite numbers [x y z roll pitch yaw], got {xyzrpy!r}")
    return RigidTransform(RollPitchYaw(v[3:]), v[:3])


def _as_part(part: Any, spec: PartSpec) -> Any:
    """A `uamp_drake.part.Part` from a Part (returned as is) or a trimesh in metres (``spec.density``)."""
    if isinstance(part, Part):
        return part
    if isinstance(part, trimesh.Trimesh):
        return Part.from_mesh(part, units="m", name="part", density=spec.density)
    raise TypeError(f"part must be a uamp_drake.part.Part or a trimesh.Trimesh, got {type(part).__name__}")


def _load_part(spec: PartSpec) -> Any:
    if spec.name:
        return get_part(spec.name)
    return Part.from_mesh(spec.mesh_file, units=spec.units, density=spec.density)


def part_model_dir(part: Any) -> Path:
    """Cache folder of a part's Drake model files, keyed by its name and mesh (distinct parts never share one)."""
    digest = hashlib.sha1(
        np.ascontiguousarray(part.vertices, dtype=np.float64).tobytes()
        + np.ascontiguousarray(part.faces, dtype=np.int64).tobytes()
        + np.float64(part.mass).tobytes()
    ).hexdigest()[:16]
    return cache_dir() / "part_meshes" / f"{part.name}-{digest}"


def _contact_properties(spec: ContactSpec) -> ProximityProperties:
    props = ProximityProperties()
    if spec.hydroelastic_modulus is None:
        AddRigidHydroelasticProperties(spec.resolution_hint, props)
    else:
        AddCompliantHydroelasticProperties(spec.resolution_hint, spec.hydroelastic_modulus, props)
    AddContactMaterial(spec.dissipation, None, CoulombFriction(spec.mu, spec.mu), props)
    return props


def _set_proximity(plant: MultibodyPlant, scene_graph: SceneGraph, bodies, spec: ContactSpec,
                   only: str | None = None) -> None:
    """Replace the proximity properties of the collision geometries of ``bodies`` (names containing ``only``)."""
    inspector = scene_graph.model_inspector()
    for body in bodies:
        for gid in plant.GetCollisionGeometriesForBody(body):
            if only is not None and only not in inspector.GetName(gid):
                continue
            scene_graph.AssignRole(plant.get_source_id(), gid, _contact_properties(spec), RoleAssign.kReplace)


def _add_part(plant: MultibodyPlant, parser, spec: PartSpec, part: Any) -> tuple:
    """Parse the part's SDF (`uamp_drake.parts.export_part_models`: OBJ with normals, mass and inertia)."""
    part = _as_part(part, spec)
    if not part.mesh.is_watertight or part.mesh.volume <= 0:
        raise ScenarioError(f"part mesh {part.name!r} must be watertight with positive volume")
    sdf = export_part_models(part, part_model_dir(part), friction=spec.contact.mu)
    instance = parser.AddModels(str(sdf))[0]
    body = plant.GetBodyByName(part.name, instance)
    return instance, body, part.mesh, sdf.with_name(f"{part.name}_visual.obj")


def add_station(builder: DiagramBuilder, scenario: Scenario, *, part: Any = None,
                meshcat: Meshcat | None = None) -> Station:
    """Add plant + scene graph (+ Meshcat) for ``scenario`` to ``builder``.

    Parameters
    ----------
    part
        A `uamp_drake.part.Part` or a ``trimesh.Trimesh`` in metres (made a Part of density ``scenario.part.density``);
        overrides the mesh source of ``scenario.part`` (whose pose and contact are used). Its model files come from
        `uamp_drake.parts.export_part_models` in a per-part cache folder (`part_model_dir`).
    meshcat
        If given, a `MeshcatVisualizer` (illustration) is added.
    """
    scenario.validate()
    config = MultibodyPlantConfig(
        time_step=scenario.time_step,
        contact_model=scenario.contact_model,
        discrete_contact_approximation=scenario.discrete_contact_approximation,
    )
    plant, scene_graph = AddMultibodyPlant(config, builder)
    parser = make_parser(plant)
    arm = parser.AddModels(str(UR5E_URDF))[0]
    gripper = parser.AddModels(str(GRIPPER_URDF))[0]
    table = parser.AddModels(str(TABLE_URDF))[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", arm),
                     xyzrpy_to_transform(scenario.robot_base_xyzrpy))
    plant.WeldFrames(plant.GetFrameByName("tool0", arm), plant.GetFrameByName("gripper_base", gripper))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_top", table),
                     xyzrpy_to_transform(scenario.table_xyzrpy))
    plant.set_gravity_enabled(arm, False)
    plant.set_gravity_enabled(gripper, False)

    part_instance = part_body = part_mesh = part_visual = None
    spec = scenario.part
    if part is not None and spec is None:
        spec = PartSpec(mesh_file="(given)")
    if spec is not None:
        part_instance, part_body, part_mesh, part_visual = _add_part(
            plant, parser, spec, part if part is not None else _load_part(spec))

    # Mechanically coupled fingers (as a real parallel gripper): without the coupler, two saturated
    # force-limited fingers let the squeezed part slide freely along the closing axis y_G.
    plant.AddCouplerConstraint(plant.GetJointByName(FINGER_JOINTS[0], gripper),
                               plant.GetJointByName(FINGER_JOINTS[1], gripper), 1.0, 0.0)
    finger_bodies = [plant.GetBodyByName(n, gripper) for n in ("left_finger", "right_finger")]
    _set_proximity(plant, scene_graph, finger_bodies, scenario.pads, only="pad")
    _set_proximity(plant, scene_graph, [plant.GetBodyByName("table_top", table)], scenario.table)
    if part_body is not None:
        _set_proximity(plant, scene_graph, [part_body], spec.contact)
    plant.Finalize()

    # PD gains only after Finalize (GetJointActuatorIndices is [] before, silently).
    kp = np.asarray(scenario.arm_kp, dtype=float)
    kd = np.asarray(scenario.arm_kd, dtype=float) if scenario.arm_kd else 3.0 * np.sqrt(kp)
    for name, p, d in zip(ARM_JOINTS, kp, kd, strict=True):
        plant.GetJointActuatorByName(f"{name}_motor", arm).set_controller_gains(PdControllerGains(p=p, d=d))
    for name in FINGER_JOINTS:
        plant.GetJointActuatorByName(name.replace("_joint", "_motor"), gripper).set_controller_gains(
            PdControllerGains(p=scenario.finger_kp, d=scenario.finger_kd))

    # Robot-internal collisions (closed fingers touch each other; links overlap at joints) are filtered.
    robot_bodies = [plant.get_body(i) for inst in (arm, gripper) for i in plant.GetBodyIndices(inst)]
    robot_set = plant.CollectRegisteredGeometries(robot_bodies)
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(robot_set))

    for joint_name, q in zip(ARM_JOINTS, scenario.q0, strict=True):
        plant.GetJointByName(joint_name, arm).set_default_angle(q)
    for joint_name in FINGER_JOINTS:
        plant.GetJointByName(joint_name, gripper).set_default_translation(scenario.finger_q0)
    if part_body is not None:
        X_WO = xyzrpy_to_transform(spec.xyzrpy)
        if spec.drop_to_table:
            z_low = float(np.min((X_WO.rotation().matrix() @ part_mesh.vertices.T)[2]))
            p_WO = X_WO.translation().copy()
            p_WO[2] = scenario.table_xyzrpy[2] - z_low
            X_WO = RigidTransform(X_WO.rotation(), p_WO)
        plant.SetDefaultFloatingBaseBodyPose(part_body, X_WO)

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                                    MeshcatVisualizerParams(role=Role.kIllustration,
                                                                            prefix="station"))
        workspace = scenario.part.xyzrpy if scenario.part is not None else scenario.table_xyzrpy
        look_at_workspace(meshcat, np.asarray(workspace[:3], dtype=float))
    return Station(plant, scene_graph, arm, gripper, table, part_instance, part_body, part_mesh, scenario, meshcat,
                   part_visual, visualizer)


#: Camera of the Meshcat views relative to the part's start position (m, world): in front of the robot, to the
#: side and above, 0.45 m away, so that the part and the gripper above it fill a good share of the view.
CAMERA_OFFSET_W = np.array([0.25, -0.3, 0.22])
#: The camera looks at this point above the part's start position (m): between the part and the gripper.
CAMERA_TARGET_HEIGHT = 0.06


def look_at_workspace(meshcat: Meshcat, p_WP: np.ndarray) -> None:
    """Point the Meshcat camera (live viewer and recordings) at the workspace around ``p_WP`` (3,) [m, world]."""
    target = np.asarray(p_WP, dtype=float) + np.array([0.0, 0.0, CAMERA_TARGET_HEIGHT])
    meshcat.SetCameraPose(target + CAMERA_OFFSET_W, target)


def make_station(scenario: Scenario, *, part: Any = None, meshcat: Meshcat | None = None) -> tuple[Diagram, Station]:
    """A stand-alone station `Diagram` with exported ports.

    Ports: inputs ``arm.desired_state`` (12: q, v), ``gripper.desired_state`` (4: q_left, q_right, v...);
    outputs ``arm.state``, ``gripper.state``, ``body_poses``, ``contact_results``, ``query_object``.
    """
    builder = DiagramBuilder()
    station = add_station(builder, scenario, part=part, meshcat=meshcat)
    plant = station.plant
    builder.ExportInput(plant.get_desired_state_input_port(station.arm), "arm.desired_state")
    builder.ExportInput(plant.get_desired_state_input_port(station.gripper), "gripper.desired_state")
    builder.ExportOutput(plant.get_state_output_port(station.arm), "arm.state")
    builder.ExportOutput(plant.get_state_output_port(station.gripper), "gripper.state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(station.scene_graph.get_query_output_port(), "query_object")
    diagram = builder.Build()
    diagram.set_name("station")
    return diagram, station

