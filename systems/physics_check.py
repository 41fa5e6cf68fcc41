"""Physics cross-check of the quasi-static frictionless Place / Grasp / Push models in Drake (issue 3, item 2).

A small self-contained Drake scene, no robot: a table (compliant hydroelastic box, top at z = 0), the part as a
free body and, for Grasp, two flat pads on a coupled pair of prismatic joints (a symmetric parallel gripper) or,
for Push, one pusher box (the closed fingers) on a prismatic joint. The actuated joints follow a
:class:`~pydrake.trajectories.PiecewisePolynomial` through Drake's built-in joint PD controllers (implicit in SAP)
with an effort limit, so no Python callback runs per step.

Contact modelling choice (measured, see the module tests). The environment (table, pads, pusher) is **rigid**
hydroelastic and the part is **compliant**: a set of convex pieces (``Convex``, passed to Drake in memory as OBJ),
by default its convex hull. In Drake's rigid–compliant hydroelastic contact the contact surface is the *rigid*
surface inside the compliant volume, so the contact normal is the table's (vertical) or the pad face's normal, as
in the frictionless model. The opposite choice (DRAKE_NOTES.md's rigid part mesh on a compliant table) puts the
contact surface on the part's own faces: a part landing on an edge or corner then gets a force along its tilted
faces' normals, a tangential push that acts like friction ≈ 0.3 even with μ = 0.02 (a 20 mm box tilted 27° slid
30 mm), which would make the cross-check meaningless. Against a flat table only the convex hull of the part can
be touched, so the hull is exact for Place; for Grasp and Push the pad slab may cross a concavity, so pass exact
convex pieces (:func:`split_pieces`, e.g. plate and wall of an L-panel). Point contact was not used: it gives
one point per pair, and resting face contact rocks (DRAKE_NOTES.md). The discrete solver is SAP
(``discrete_contact_approximation="lagged"``, solved by SAP) at a 1 ms step by default.

Friction. Drake combines a pair's coefficients as μ = 2 μ₁μ₂ / (μ₁ + μ₂). The part gets μ = 1, so a pair value
μ_pair is obtained exactly by giving the partner μ_pair / (2 − μ_pair) (:func:`partner_friction`). Place and Grasp
use near-zero friction on every pair (the model is frictionless). Push needs friction between part and table:
on a frictionless table a pushed part is not quasi-static at all (it is struck and slides away), and the model's
final state (pushed edge flush with the pusher face) is that of quasi-static pushing; the *pusher* face is kept
near-frictionless as in the model.

Frames: world W (z up, table top z = 0), object O (the part's mesh frame, ``part.mesh``), gripper tip G with
x_G = approach, y_G = closing, z_G = along the pads (``../shared/design/README.md``). Units SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh
from pydrake.common import MemoryFile
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    CollisionFilterDeclaration,
    Convex,
    GeometrySet,
    InMemoryMesh,
    ProximityProperties,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    PdControllerGains,
    PrismaticJoint,
    RotationalInertia,
    SpatialInertia,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from uamp_drake.actions import _geometry as geo
from uamp_drake.actions.grasp import grasp_poses
from uamp_drake.actions.place import place_poses
from uamp_drake.actions.push import push_poses
from uamp_drake.belief import PoseBelief, validate_pose
from uamp_drake.candidates import grasp_poses as grasp_candidates
from uamp_drake.candidates import push_poses as push_candidates
from uamp_drake.candidates import rotation_to_down, stable_faces
from uamp_drake.errors import UampError
from uamp_drake.gripper import GripperModel
from uamp_drake.part import PartError
from uamp_drake.parts.collision import default_pieces  # noqa: F401  (re-exported)
from uamp_drake.parts.collision import split_pieces as _split_pieces
from uamp_drake.se3 import inverse

TABLE_SIZE = (1.0, 1.0, 0.1)  # m; top face at z = 0
PART_FRICTION = 1.0  # the part's own coefficient; pair values are set through the partner


class PhysicsCheckError(UampError):
    """Invalid input to the physics cross-check."""


def partner_friction(mu_pair: float) -> float:
    """Coefficient to give a geometry so that its pair with the part (μ = 1) has friction ``mu_pair``."""
    if not 0.0 <= mu_pair < 2.0:
        raise PhysicsCheckError(f"pair friction must be in [0, 2), got {mu_pair}")
    return mu_pair / (2.0 - mu_pair)


@dataclass(frozen=True)
class PhysicsConfig:
    """Parameters of the cross-check scene.

    Attributes
    ----------
    time_step : float
        Discrete plant step [s].
    approximation : str
        Drake ``discrete_contact_approximation`` ("lagged" or "sap"; both solved by SAP).
    part_modulus : float
        Hydroelastic modulus of the compliant part pieces [Pa] (table, pads and pusher are rigid).
    dissipation : float
        Hunt–Crossley dissipation of every contact [s/m].
    mu_table, mu_pad : float
        Friction of the part–table and part–pad (or part–pusher) pairs. SAP needs μ > 0.
    grip_force : float
        Effort limit of each pad's actuator = squeeze force per pad [N].
    close_speed, push_speed : float
        Speed of each pad while closing, of the pusher while pushing [m/s].
    settle_speed, settle_rate : float
        The part counts as settled when its CoG speed is below ``settle_speed`` [m/s] and the horizontal part
        of its angular velocity (rocking) below ``settle_rate`` [rad/s] at ``settle_checks`` consecutive checks
        ``check_interval`` [s] apart. A spin about the vertical is not required to stop: without friction
        nothing stops it, and the model does not predict it (it is reported as ``TrialResult.spin``).
    max_time : float
        Simulated time limit of one trial [s]; a trial that has not settled by then is reported unsettled.
    """

    time_step: float = 1e-3
    approximation: str = "lagged"
    part_modulus: float = 1e7
    dissipation: float = 5.0
    mu_table: float = 0.02
    mu_pad: float = 0.02
    grip_force: float = 10.0
    close_speed: float = 0.05
    push_speed: float = 0.04
    settle_speed: float = 1e-3
    settle_rate: float = 1e-2
    settle_checks: int = 5
    check_interval: float = 0.02
    max_time: float = 4.0

    def __post_init__(self) -> None:
        if self.approximation not in ("lagged", "sap", "similar"):
            raise PhysicsCheckError(f"approximation must be 'lagged', 'sap' or 'similar', got {self.approximation!r}")
        for name in ("time_step", "part_modulus", "grip_force", "close_speed", "push_speed",
                     "settle_speed", "settle_rate", "check_interval", "max_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise PhysicsCheckError(f"PhysicsConfig.{name} must be positive and finite, got {value}")
        if self.settle_checks < 1:
            raise PhysicsCheckError(f"PhysicsConfig.settle_checks must be >= 1, got {self.settle_checks}")
        for name in ("mu_table", "mu_pad"):
            partner_friction(getattr(self, name))

    @classmethod
    def for_push(cls, **overrides: float) -> PhysicsConfig:
        """Push scene: part–table friction 0.3 (quasi-static pushing needs it), frictionless pusher face."""
        return cls(**{"mu_table": 0.3, **overrides})


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one simulated trial.

    Attributes
    ----------
    X_WO : (4, 4) array
        Final pose of the part in the world.
    settled : bool
        True when the part came to rest before ``PhysicsConfig.max_time``.
    time : float
        Simulated time at the end of the trial [s].
    max_speed : float
        Largest CoG speed seen at the checks [m/s] (a measure of how dynamic the motion was).
    spin : float
        Angular speed about the vertical at the end [rad/s].
    """

    X_WO: np.ndarray
    settled: bool
    time: float
    max_speed: float = 0.0
    spin: float = 0.0


# --------------------------------------------------------------------------------------------- scene


def _obj_text(vertices: np.ndarray, faces: np.ndarray) -> str:
    """Wavefront OBJ text of a triangle mesh (1-based indices)."""
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def _rigid(mu: float, dissipation: float) -> ProximityProperties:
    props = ProximityProperties()
    AddRigidHydroelasticProperties(props)
    AddContactMaterial(dissipation=dissipation, friction=CoulombFriction(mu, mu), properties=props)
    return props


def split_pieces(part: object, axis: int, cuts: list[float] | np.ndarray) -> list[np.ndarray]:
    """`uamp_drake.parts.collision.split_pieces` with bad cuts reported as `PhysicsCheckError`."""
    try:
        return _split_pieces(part, axis, cuts)
    except PartError as err:
        raise PhysicsCheckError(str(err)) from err


def _hull_obj(points: np.ndarray, label: str) -> str:
    hull = trimesh.convex.convex_hull(np.asarray(points, dtype=float))
    if not hull.volume > 0.0:
        raise PhysicsCheckError(f"convex piece {label} spans no volume")
    return _obj_text(np.asarray(hull.vertices), np.asarray(hull.faces))


@dataclass
class _Scene:
    simulator: Simulator
    plant: MultibodyPlant
    part_body: object
    diagram: object
    end_time: float = 0.0  # time at which the actuated bodies reach their final target
    extra: dict = field(default_factory=dict)


def _start(config: PhysicsConfig) -> tuple[DiagramBuilder, MultibodyPlant, object]:
    builder = DiagramBuilder()
    plant_config = MultibodyPlantConfig(
        time_step=config.time_step,
        discrete_contact_approximation=config.approximation,
        contact_model="hydroelastic_with_fallback",
    )
    plant, scene_graph = AddMultibodyPlant(plant_config, builder)
    return builder, plant, scene_graph


def _add_table(plant: MultibodyPlant, config: PhysicsConfig):
    size = TABLE_SIZE
    return plant.RegisterCollisionGeometry(
        plant.world_body(),
        RigidTransform([0.0, 0.0, -size[2] / 2.0]),
        Box(*size),
        "table",
        _rigid(partner_friction(config.mu_table), config.dissipation),
    )


def _add_part(plant: MultibodyPlant, part: object, config: PhysicsConfig, pieces: list[np.ndarray] | None):
    """The part as a free body (mass properties of ``part``) with compliant convex ``pieces`` (default: hull)."""
    if pieces is None:
        pieces = [np.asarray(part.hull_vertices, dtype=float)]
    if len(pieces) == 0:
        raise PhysicsCheckError("at least one convex piece is needed")
    inertia = np.asarray(part.inertia, dtype=float)
    M = SpatialInertia.MakeFromCentralInertia(
        float(part.mass), np.asarray(part.cog, dtype=float), RotationalInertia(
            inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]
        ),
    )
    instance = plant.AddModelInstance("part")
    body = plant.AddRigidBody("part", instance, M)
    props = ProximityProperties()
    AddCompliantHydroelasticProperties(1.0, config.part_modulus, props)
    AddContactMaterial(
        dissipation=config.dissipation, friction=CoulombFriction(PART_FRICTION, PART_FRICTION), properties=props
    )
    for k, points in enumerate(pieces):
        label = f"{part.name}_{k}"
        shape = Convex(InMemoryMesh(mesh_file=MemoryFile(_hull_obj(points, label), ".obj", f"{label}.obj")))
        plant.RegisterCollisionGeometry(body, RigidTransform(), shape, label, props)
    return body


def _add_slider(
    plant: MultibodyPlant,
    name: str,
    X_WJ: np.ndarray,
    axis_J: np.ndarray,
    size: np.ndarray,
    p_JBox: np.ndarray,
    config: PhysicsConfig,
    effort: float,
    kp: float,
    mass: float = 0.05,
):
    """A box body on a world prismatic joint along ``axis_J`` (joint frame J at ``X_WJ``), PD-actuated."""
    instance = plant.AddModelInstance(name)
    body = plant.AddRigidBody(name, instance, SpatialInertia.SolidBoxWithMass(mass, *size))
    frame_J = plant.AddFrame(FixedOffsetFrame(f"{name}_J", plant.world_frame(), RigidTransform(X_WJ)))
    joint = plant.AddJoint(PrismaticJoint(f"{name}_joint", frame_J, body.body_frame(), axis_J, damping=0.0))
    actuator = plant.AddJointActuator(f"{name}_actuator", joint, effort)
    actuator.set_controller_gains(PdControllerGains(p=kp, d=2.0 * math.sqrt(kp * mass) * 2.0))
    geom = plant.RegisterCollisionGeometry(
        body, RigidTransform(p_JBox), Box(*size), name,
        _rigid(partner_friction(config.mu_pad), config.dissipation),
    )
    plant.set_gravity_enabled(instance, False)
    return instance, body, joint, geom


def _filter(plant: MultibodyPlant, scene_graph, table_id, geometry_ids: list) -> None:
    """No collisions among the actuated bodies nor between them and the table (they are guided by joints)."""
    ids = [table_id, *geometry_ids]
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids))
    )


def _finish(builder, plant, part_body, sources: list[tuple[object, PiecewisePolynomial]]) -> _Scene:
    plant.Finalize()
    for instance, traj in sources:
        src = builder.AddSystem(TrajectorySource(traj, output_derivative_order=1))
        builder.Connect(src.get_output_port(), plant.get_desired_state_input_port(instance))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    return _Scene(simulator, plant, part_body, diagram)


# --------------------------------------------------------------------------------------------- runs


def _orthonormal(X: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(X[:3, :3])
    out = X.copy()
    out[:3, :3] = u @ vt
    return out


def _run(scene: _Scene, X_WO0: np.ndarray, config: PhysicsConfig, min_time: float) -> TrialResult:
    """Simulate from rest at ``X_WO0`` until the part settles after ``min_time`` (or ``max_time``)."""
    sim = scene.simulator
    context = sim.get_mutable_context()
    context.SetTime(0.0)
    scene.diagram.SetDefaultContext(context)
    plant_context = scene.plant.GetMyMutableContextFromRoot(context)
    scene.plant.SetFreeBodyPose(plant_context, scene.part_body, RigidTransform(_orthonormal(X_WO0)))
    sim.Initialize()
    p_BC = np.asarray(scene.part_body.default_com(), dtype=float)
    quiet, t, max_speed = 0, 0.0, 0.0
    limit = max(config.max_time, min_time + config.settle_checks * config.check_interval)
    while t < limit - 1e-12:
        t = min(t + config.check_interval, limit)
        sim.AdvanceTo(t)
        V = scene.plant.EvalBodySpatialVelocityInWorld(plant_context, scene.part_body)
        X = scene.plant.EvalBodyPoseInWorld(plant_context, scene.part_body)
        w = V.rotational()
        v_C = V.translational() + np.cross(w, X.rotation().multiply(p_BC))
        speed = float(np.linalg.norm(v_C))
        max_speed = max(max_speed, speed)
        calm = speed < config.settle_speed and float(np.linalg.norm(w[:2])) < config.settle_rate
        quiet = quiet + 1 if (calm and t >= min_time) else 0
        if quiet >= config.settle_checks:
            break
    X_WO = scene.plant.EvalBodyPoseInWorld(plant_context, scene.part_body).GetAsMatrix4()
    return TrialResult(X_WO, quiet >= config.settle_checks, float(t), max_speed, abs(float(w[2])))


def lowest_height(part: object, X_WO: np.ndarray) -> float:
    """Height of the lowest mesh vertex of the part at ``X_WO`` [m]."""
    v = np.asarray(part.mesh.vertices, dtype=float)
    return float((v @ X_WO[:3, :3].T + X_WO[:3, 3])[:, 2].min())


class PlaceScene:
    """Table + free part: release the part at rest and let it settle (the Place cross-check).

    Parameters
    ----------
    part : Part
        Uses ``mesh`` (O frame, metres), ``mass``, ``cog`` and ``inertia`` (about the CoG, O axes).
    config : PhysicsConfig
    """

    def __init__(
        self, part: object, config: PhysicsConfig | None = None, pieces: list[np.ndarray] | None = None
    ) -> None:
        self.part = part
        self.config = config or PhysicsConfig()
        builder, plant, _ = _start(self.config)
        _add_table(plant, self.config)
        body = _add_part(plant, part, self.config, pieces)
        self._scene = _finish(builder, plant, body, [])

    def run(self, X_WO: np.ndarray, drop_height: float = 0.002) -> TrialResult:
        """Release the part from rest at ``X_WO`` lifted so that its lowest vertex is ``drop_height`` [m] above
        the table (a vertical shift leaves the place model's outcome unchanged) and simulate until settled."""
        X = validate_pose(X_WO, "X_WO", error=PhysicsCheckError).copy()
        if not (math.isfinite(drop_height) and drop_height >= 0.0):
            raise PhysicsCheckError(f"drop_height must be >= 0, got {drop_height}")
        X[2, 3] += drop_height - lowest_height(self.part, X)
        return _run(self._scene, X, self.config, min_time=0.05)


class GraspScene:
    """Table + part + two flat pads closing along y_G of a fixed gripper pose ``X_WG`` (the Grasp cross-check).

    The pads are ``gripper.pad_thickness`` thick (along y_G), ``gripper.pad_width`` wide (along z_G) and span
    x_G ∈ [reach − ``pad_length``, reach]. Each is on a prismatic joint; a coupler constraint keeps them
    symmetric about the tip frame (a parallel gripper's linkage centres the part). Both actuators follow a
    closing ramp at ``config.close_speed`` to a target past the centre, so the effort limit ``grip_force`` caps
    the squeeze. Pads do not collide with the table or with each other.
    """

    def __init__(
        self,
        part: object,
        X_WG: np.ndarray,
        gripper: GripperModel | None = None,
        config: PhysicsConfig | None = None,
        *,
        opening: float | None = None,
        pad_length: float = 0.08,
        pieces: list[np.ndarray] | None = None,
    ) -> None:
        self.part = part
        self.gripper = gripper or GripperModel()
        self.config = config or PhysicsConfig()
        self.X_WG = validate_pose(X_WG, "X_WG", error=PhysicsCheckError)
        g = self.gripper
        self.opening = float(g.max_opening if opening is None else opening)
        if not 0.0 < self.opening <= g.max_opening + 1e-12:
            raise PhysicsCheckError(f"opening must be in (0, {g.max_opening}], got {self.opening}")
        length = float(min(pad_length, g.pad_length))
        builder, plant, scene_graph = _start(self.config)
        table_id = _add_table(plant, self.config)
        body = _add_part(plant, part, self.config, pieces)
        size = np.array([length, g.pad_thickness, g.pad_width])
        x_c = g.reach - length / 2.0
        half = self.opening / 2.0
        kp = 4.0 * self.config.grip_force / 0.005  # saturates 5 mm/4 past contact
        pads = []
        for name, sign in (("pad_left", -1.0), ("pad_right", 1.0)):
            # q = 0: inner face at y_G = sign * opening/2; q > 0 closes (axis points to the centre).
            pads.append(_add_slider(
                plant, name, self.X_WG, np.array([0.0, -sign, 0.0]), size,
                np.array([x_c, sign * (half + g.pad_thickness / 2.0), 0.0]),
                self.config, self.config.grip_force, kp,
            ))
        plant.AddCouplerConstraint(pads[0][2], pads[1][2], 1.0, 0.0)
        _filter(plant, scene_graph, table_id, [p[3] for p in pads])
        t_close = (half + 0.004) / self.config.close_speed
        traj = PiecewisePolynomial.FirstOrderHold(
            [0.0, t_close, t_close + 1.0], np.array([[0.0, half + 0.004, half + 0.004]])
        )
        sources = [(p[0], traj) for p in pads]
        self._scene = _finish(builder, plant, body, sources)
        self._scene.end_time = t_close
        self._joints = [p[2] for p in pads]

    def run(self, X_WO: np.ndarray) -> TrialResult:
        """Start with the part at rest at ``X_WO`` (it should rest on the table), close the pads, settle.

        Returns the final ``X_WO``; the pose in the gripper frame is ``inverse(X_WG) @ X_WO``.
        """
        X = validate_pose(X_WO, "X_WO", error=PhysicsCheckError)
        return _run(self._scene, X, self.config, min_time=self._scene.end_time)

    def pad_gap(self) -> float:
        """Distance between the inner pad faces at the end of the last run [m]."""
        ctx = self._scene.plant.GetMyContextFromRoot(self._scene.simulator.get_context())
        q = self._joints[0].get_translation(ctx)
        return float(self.opening - 2.0 * q)


class PushScene:
    """Table + part + the closed fingers (one box) pushing along +z_G to the end pose ``X_WG`` (Push check).

    The pusher spans y_G ∈ [−t, t] (t = ``pad_thickness``), z_G ∈ [−w/2, w/2] (w = ``pad_width``; the pushing
    face is z_G = +w/2 at the end pose) and x_G ∈ [reach − ``pad_length``, reach]. It starts ``travel`` metres
    back along −z_G and moves at ``config.push_speed`` (stiff PD, kinematic in effect).
    """

    def __init__(
        self,
        part: object,
        X_WG: np.ndarray,
        travel: float,
        gripper: GripperModel | None = None,
        config: PhysicsConfig | None = None,
        *,
        pad_length: float = 0.08,
        pieces: list[np.ndarray] | None = None,
    ) -> None:
        self.part = part
        self.gripper = gripper or GripperModel()
        self.config = config or PhysicsConfig.for_push()
        self.X_WG = validate_pose(X_WG, "X_WG", error=PhysicsCheckError)
        if not (math.isfinite(travel) and travel > 0.0):
            raise PhysicsCheckError(f"push travel must be positive, got {travel}")
        self.travel = float(travel)
        g = self.gripper
        length = float(min(pad_length, g.pad_length))
        builder, plant, scene_graph = _start(self.config)
        table_id = _add_table(plant, self.config)
        body = _add_part(plant, part, self.config, pieces)
        size = np.array([length, 2.0 * g.pad_thickness, g.pad_width])
        instance, _, joint, geom = _add_slider(
            plant, "pusher", self.X_WG, np.array([0.0, 0.0, 1.0]), size,
            np.array([g.reach - length / 2.0, 0.0, 0.0]), self.config, effort=500.0, kp=2e5, mass=0.5,
        )
        joint.set_default_translation(-self.travel)
        _filter(plant, scene_graph, table_id, [geom])
        t_push = self.travel / self.config.push_speed
        ramp = 0.1  # s of smooth start and stop
        breaks = [0.0, ramp, t_push, t_push + ramp, t_push + ramp + 1.0]
        traj = PiecewisePolynomial.CubicShapePreserving(
            breaks,
            np.array([[-self.travel, -self.travel + 0.5 * ramp * self.config.push_speed,
                       -0.5 * ramp * self.config.push_speed, 0.0, 0.0]]),
            zero_end_point_derivatives=True,
        )
        self._scene = _finish(builder, plant, body, [(instance, traj)])
        self._scene.end_time = t_push + ramp

    def run(self, X_WO: np.ndarray) -> TrialResult:
        """Start with the part at rest at ``X_WO`` on the table, push, settle; returns the final ``X_WO``."""
        X = validate_pose(X_WO, "X_WO", error=PhysicsCheckError)
        return _run(self._scene, X, self.config, min_time=self._scene.end_time)


# --------------------------------------------------------------------------------------------- comparison


def _angle(R: np.ndarray) -> np.ndarray:
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def face_index(part: object, X_WO: np.ndarray) -> int:
    """Index into ``part.hull_normals`` of the hull face whose outward normal points most nearly down."""
    down_O = X_WO[:3, :3].T @ np.array([0.0, 0.0, -1.0])
    return int(np.argmax(np.asarray(part.hull_normals) @ down_O))


def same_face(part: object, face_a: int, face_b: int, tol: float = 1e-3) -> bool:
    """Whether two hull faces are the same resting face; for ``symmetric_x`` parts, faces that map onto each
    other by a rotation about x_O (equal x-component of the normal and equal offset) count as the same."""
    if face_a == face_b:
        return True
    if not part.symmetric_x:
        return False
    n, d = np.asarray(part.hull_normals), np.asarray(part.hull_offsets)
    scale = float(np.linalg.norm(part.extents))
    return abs(n[face_a, 0] - n[face_b, 0]) < tol and abs(d[face_a] - d[face_b]) < tol * scale


@dataclass(frozen=True)
class PoseComparison:
    """Agreement between a predicted and a simulated part pose (both ``X_WO``, or both ``X_GO``).

    Attributes
    ----------
    rotation_error : float
        Angle of ``R_predᵀ R_sim`` [rad]. For ``symmetric_x`` parts, the angle between the two x_O axes
        (rotation about the symmetry axis is not observable).
    tilt_error : float
        Angle between the world up direction seen in the two object frames [rad] (yaw-free part of the error).
    position_error : float
        Distance between the predicted and simulated CoG [m].
    horizontal_error, height_error : float
        Horizontal distance and signed height difference (sim − pred) of the CoG [m].
    face_pred, face_sim : int
        Resting hull faces (:func:`face_index`), and ``same_face`` whether they agree.
    """

    rotation_error: float
    tilt_error: float
    position_error: float
    horizontal_error: float
    height_error: float
    face_pred: int
    face_sim: int
    same_face: bool


def compare_poses(part: object, X_pred: np.ndarray, X_sim: np.ndarray) -> PoseComparison:
    """Compare a predicted and a simulated world pose ``X_WO`` of ``part`` (faces use world z up)."""
    X_pred, X_sim = np.asarray(X_pred, dtype=float), np.asarray(X_sim, dtype=float)
    R_p, R_s = X_pred[:3, :3], X_sim[:3, :3]
    if part.symmetric_x:
        rot = float(np.arccos(np.clip(R_p[:, 0] @ R_s[:, 0], -1.0, 1.0)))
    else:
        rot = float(_angle(R_p.T @ R_s))
    up = np.array([0.0, 0.0, 1.0])
    tilt = float(np.arccos(np.clip((R_p.T @ up) @ (R_s.T @ up), -1.0, 1.0)))
    cog = np.asarray(part.cog, dtype=float)
    c_p, c_s = X_pred[:3, :3] @ cog + X_pred[:3, 3], X_sim[:3, :3] @ cog + X_sim[:3, 3]
    d = c_s - c_p
    fp, fs = face_index(part, X_pred), face_index(part, X_sim)
    return PoseComparison(rot, tilt, float(np.linalg.norm(d)), float(np.linalg.norm(d[:2])), float(d[2]),
                          fp, fs, same_face(part, fp, fs))


# --------------------------------------------------------------------------------------------- trials


@dataclass(frozen=True)
class TrialRecord:
    """One cross-check trial: the model's prediction against the simulated outcome.

    Attributes
    ----------
    action : str
        "place", "grasp" or "push".
    model_reason : str
        "" when the model accepts the particle, else its failure string (then ``comparison`` is None).
    result : TrialResult or None
        Simulated outcome (None when the model failed and the trial was not simulated).
    comparison : PoseComparison or None
        World-frame comparison of predicted and simulated ``X_WO``.
    cog_error_G : (3,) array or None
        Simulated minus predicted CoG in the action's gripper frame G [m]: along x_G (approach), y_G (closing
        axis), z_G (along the pads, the push direction for Push).
    """

    action: str
    model_reason: str
    result: TrialResult | None
    comparison: PoseComparison | None
    cog_error_G: np.ndarray | None


def _tolerances(part: object):
    geom = geo.part_geometry(part)
    return geom, geo.Tolerances.for_size(geom.size)


def resting_pose(part: object, normal_O: np.ndarray, yaw: float, p_xy: np.ndarray) -> np.ndarray:
    """``X_WO`` with the hull face of outward normal ``normal_O`` on the table (z = 0), yawed by ``yaw`` about
    the vertical and the CoG above ``p_xy`` [m]."""
    R = _rot_z(yaw) @ rotation_to_down(np.asarray(normal_O, dtype=float))
    X = np.eye(4)
    X[:3, :3] = R
    v = np.asarray(part.hull_vertices, dtype=float) @ R.T
    c = R @ np.asarray(part.cog, dtype=float)
    X[:3, 3] = [p_xy[0] - c[0], p_xy[1] - c[1], -v[:, 2].min()]
    return X


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def largest_stable_faces(part: object, k: int) -> list[np.ndarray]:
    """Outward normals (object frame) of the ``k`` largest-area stable hull faces."""
    faces = sorted(stable_faces(part), key=lambda f: -part.hull_faces[f.index].area)
    return [np.asarray(f.normal, dtype=float) for f in faces[:k]]


def planar_jitter(X_WO: np.ndarray, cog: np.ndarray, std_xy: float, std_yaw: float,
                  rng: np.random.Generator) -> np.ndarray:
    """A resting pose perturbed in the table plane: yaw about the vertical through the CoG, then a shift."""
    c = X_WO[:3, :3] @ cog + X_WO[:3, 3]
    X = np.eye(4)
    X[:3, :3] = _rot_z(float(rng.normal(0.0, std_yaw)))
    X[:3, 3] = c - X[:3, :3] @ c + np.r_[rng.normal(0.0, std_xy, 2), 0.0]
    return X @ X_WO


def _cog_error_G(part: object, X_WG: np.ndarray, X_pred: np.ndarray, X_sim: np.ndarray) -> np.ndarray:
    cog = np.asarray(part.cog, dtype=float)
    d = (X_sim[:3, :3] - X_pred[:3, :3]) @ cog + X_sim[:3, 3] - X_pred[:3, 3]
    return X_WG[:3, :3].T @ d


def place_trials(
    part: object,
    n: int,
    rng: np.random.Generator,
    *,
    tilt_std: float = 0.1,
    n_faces: int = 2,
    config: PhysicsConfig | None = None,
    drop_height: float = 0.002,
) -> list[TrialRecord]:
    """Place cross-check: the part held by a gripper frame G at its CoG, resting-face-down on average, with a
    gripper-frame belief of rotation std ``tilt_std`` [rad] (about G = the CoG); each sampled ``X_GO`` is placed
    by the model and dropped in Drake. Trials cycle over the ``n_faces`` largest stable faces with random yaw."""
    geom, tol = _tolerances(part)
    scene = PlaceScene(part, config)
    normals = largest_stable_faces(part, n_faces)
    records = []
    for i in range(n):
        X_WO = resting_pose(part, normals[i % len(normals)], float(rng.uniform(-math.pi, math.pi)), np.zeros(2))
        X_WG = np.eye(4)
        X_WG[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # x_G down
        X_WG[:3, 3] = X_WO[:3, :3] @ part.cog + X_WO[:3, 3]  # G at the CoG: belief rotations turn about it
        belief = PoseBelief.from_std(inverse(X_WG) @ X_WO, 0.0, tilt_std, frame="G")
        X_GO = belief.sample(1, rng)
        pred, reason = place_poses(geom.hull_vertices, geom.cog, X_WG, X_GO, tolerances=tol)
        X_pred = X_WG @ pred[0]
        result = scene.run(X_WG @ X_GO[0], drop_height=drop_height)
        records.append(TrialRecord("place", str(reason[0]), result,
                                   compare_poses(part, X_pred, result.X_WO),
                                   _cog_error_G(part, X_WG, X_pred, result.X_WO)))
    return records


def _grasp_candidate(part: object, gripper: GripperModel, n_faces: int):
    """(X_WO resting, X_WG) of the first top-down-ish grasp (approach within 60° of straight down) that the
    model accepts, on one of the ``n_faces`` largest stable faces; None if there is none."""
    geom, tol = _tolerances(part)
    for normal in largest_stable_faces(part, n_faces):
        X_WO = resting_pose(part, normal, 0.0, np.zeros(2))
        for _, X_WG in grasp_candidates(part, X_WO):
            if X_WG[2, 0] > -0.5:
                continue
            _, reason, _ = grasp_poses(geom, X_WG, (inverse(X_WG) @ X_WO)[None], gripper, tol)
            if not reason[0]:
                return X_WO, X_WG
    return None


def _extreme(pieces: list[np.ndarray], X_GO: np.ndarray, lo: np.ndarray, hi: np.ndarray, axis: int,
             sign: float) -> float | None:
    """max of ``sign · p[axis]`` over the convex pieces (posed by ``X_GO``) inside the box ``lo ≤ p ≤ hi`` (an
    LP per piece; None when no piece reaches into the box)."""
    bounds = list(zip(np.where(np.isfinite(lo), lo, None), np.where(np.isfinite(hi), hi, None), strict=True))
    c = np.zeros(3)
    c[axis] = -sign
    best = None
    for piece in pieces:
        eq = ConvexHull(np.asarray(piece) @ X_GO[:3, :3].T + X_GO[:3, 3]).equations  # a·p + b <= 0
        res = linprog(c, A_ub=eq[:, :3], b_ub=-eq[:, 3], bounds=bounds, method="highs")
        if res.status == 0:
            value = sign * float(res.x[axis])
            best = value if best is None else max(best, value)
    return best


def _opening(
    part: object, X_WG: np.ndarray, X_WOs: list[np.ndarray], gripper: GripperModel, pieces: list[np.ndarray],
    pad_length: float = 0.08,
) -> float:
    """Pad opening that clears the convex pieces at every start pose: the largest |y_G| of the pieces inside the
    pads' sweep (x_G ∈ [reach − pad_length, reach], |z_G| ≤ w/2, 1 mm margin) + 5 mm a side."""
    m = 1e-3
    lo = np.array([gripper.reach - pad_length - m, -np.inf, -gripper.half_width - m])
    hi = np.array([gripper.reach + m, np.inf, gripper.half_width + m])
    X_GW = np.linalg.inv(X_WG)
    y = 0.0
    for X in X_WOs:
        for sign in (1.0, -1.0):
            e = _extreme(pieces, X_GW @ X, lo, hi, 1, sign)
            y = max(y, e or 0.0)
    opening = 2.0 * y + 0.01
    if opening > gripper.max_opening:
        raise PhysicsCheckError(f"{part.name}: needs a {opening * 1e3:.1f} mm opening, more than the gripper's "
                                f"{gripper.max_opening * 1e3:.1f} mm")
    return opening


def _trial_records(kind: str, part: object, scene: GraspScene | PushScene, X_WG: np.ndarray,
                   starts: list[np.ndarray], pred: np.ndarray, reasons: np.ndarray) -> list[TrialRecord]:
    """One record per start pose ``X_WO``: the model's reason, or the simulated outcome beside the prediction."""
    records = []
    for X, P, r in zip(starts, pred, reasons, strict=True):
        if r:
            records.append(TrialRecord(kind, str(r), None, None, None))
            continue
        result = scene.run(X)
        X_pred = X_WG @ P
        records.append(TrialRecord(kind, "", result, compare_poses(part, X_pred, result.X_WO),
                                   _cog_error_G(part, X_WG, X_pred, result.X_WO)))
    return records


def grasp_trials(
    part: object,
    n: int,
    rng: np.random.Generator,
    *,
    std_xy: float = 0.002,
    std_yaw: float = 0.1,
    gripper: GripperModel | None = None,
    config: PhysicsConfig | None = None,
    pieces: list[np.ndarray] | None = None,
    n_faces: int = 3,
) -> list[TrialRecord]:
    """Grasp cross-check: the part resting on a stable face, jittered in the table plane (``std_xy`` [m],
    ``std_yaw`` [rad]); a fixed top-down grasp of the part's metadata closes two pads on it."""
    gripper = gripper or GripperModel()
    found = _grasp_candidate(part, gripper, n_faces)
    if found is None:
        raise PhysicsCheckError(f"{part.name}: no top-down grasp with a horizontal closing axis is valid")
    X_WO0, X_WG = found
    geom, tol = _tolerances(part)
    starts = [planar_jitter(X_WO0, np.asarray(part.cog), std_xy, std_yaw, rng) for _ in range(n)]
    if pieces is None:
        pieces = [np.asarray(part.hull_vertices, dtype=float)]
    opening = _opening(part, X_WG, starts, gripper, pieces)
    scene = GraspScene(part, X_WG, gripper, config, opening=opening, pieces=pieces)
    X_GO = np.stack([inverse(X_WG) @ X for X in starts])
    pred, reasons, _ = grasp_poses(geom, X_WG, X_GO, gripper, tol)
    return _trial_records("grasp", part, scene, X_WG, starts, pred, reasons)


def push_trials(
    part: object,
    n: int,
    rng: np.random.Generator,
    *,
    std_xy: float = 0.002,
    std_yaw: float = 0.1,
    gripper: GripperModel | None = None,
    config: PhysicsConfig | None = None,
    pieces: list[np.ndarray] | None = None,
) -> list[TrialRecord]:
    """Push cross-check: the part resting on its largest stable face, jittered in the table plane; the closed
    fingers push it along a planner push candidate (an edge of its projected hull that the CoG projects onto,
    ending 4σ inside the nominal edge)."""
    gripper = gripper or GripperModel()
    X_WO0 = resting_pose(part, largest_stable_faces(part, 1)[0], 0.0, np.zeros(2))
    cov = np.diag([std_xy**2, std_xy**2, 0.0, 0.0, 0.0, std_yaw**2])
    options = push_candidates(part, X_WO0, cov, np.random.default_rng(0), pusher_half_width=gripper.half_width,
                              n_candidates=64)
    if not options:
        raise PhysicsCheckError(f"{part.name}: no push candidate")
    X_WG = options[0][1]
    geom, tol = _tolerances(part)
    starts = [planar_jitter(X_WO0, np.asarray(part.cog), std_xy, std_yaw, rng) for _ in range(n)]
    X_GO = np.stack([inverse(X_WG) @ X for X in starts])
    if pieces is None:
        pieces = [np.asarray(part.hull_vertices, dtype=float)]
    m = 2e-3  # the pusher's sweep: |y_G| <= t, x_G in [reach - 8 cm, reach], with a margin
    lo = np.array([gripper.reach - 0.08 - m, -gripper.pad_thickness - m, -np.inf])
    hi = np.array([gripper.reach + m, gripper.pad_thickness + m, np.inf])
    near = [_extreme(pieces, X, lo, hi, 2, -1.0) for X in X_GO]
    if any(e is None for e in near):
        raise PhysicsCheckError(f"{part.name}: the pusher's sweep misses the part")
    travel = gripper.half_width + max(near) + 0.005  # start 5 mm clear of the nearest piece
    scene = PushScene(part, X_WG, travel, gripper, config, pieces=pieces)
    pred, reasons, _ = push_poses(geom, X_WG, X_GO, gripper, tol)
    return _trial_records("push", part, scene, X_WG, starts, pred, reasons)
