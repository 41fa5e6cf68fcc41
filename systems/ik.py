"""Inverse kinematics and joint trajectories for the UR5e + flat-pad gripper (gripper tip frame G).

`ArmPlanner` owns a small planning plant (arm, gripper, table; no part): it solves pose IK for G, turns
Cartesian key poses into IK waypoints about every 2 cm, checks them against the table with a signed-distance
query, and times them into a `PiecewisePolynomial` (cubic, shape preserving). Free-space moves go through raised
waypoints above the start and the goal (15 cm, else lower), else through a joint-space interpolation.

Reachability for the planner: `ArmPlanner.reachable(X_WG)` (IK + table clearance; the gripper's 180° roll about
x_G, `FLIP_X`, is the same grasp) and `make_reachability_validity(arm_planner, part=part)`, a
``validity(state, action) -> bool`` for ``uamp_drake.planner.Planner(..., validity=...)``.

Frames: W world, G gripper tip. Units: metres, radians, seconds.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.solvers import Solve
from pydrake.systems.framework import DiagramBuilder
from pydrake.trajectories import PiecewisePolynomial
from scipy.spatial.transform import Rotation, Slerp
from uamp_drake.systems.models import (
    ARM_JOINTS,
    GRIPPER_URDF,
    Q_HOME,
    TABLE_URDF,
    UR5E_URDF,
    make_parser,
)
from uamp_drake.systems.scenario import Scenario
from uamp_drake.systems.station import xyzrpy_to_transform

from uamp_drake.feasibility import (
    MIN_PLACE_TIPPING_ANGLE,
    grasp_pads_clear,
    push_tips_part,
    resting_tipping_angle,
)


class PlanningError(RuntimeError):
    """IK or a trajectory could not be planned (unreachable pose, collision with the table)."""


def as_transform(X: RigidTransform | np.ndarray) -> RigidTransform:
    """A `RigidTransform` from a 4x4 matrix (checked) or a `RigidTransform`."""
    if isinstance(X, RigidTransform):
        return X
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        raise ValueError(f"a pose must be a finite 4x4 matrix, got shape {X.shape}")
    return RigidTransform(RotationMatrix.ProjectToRotationMatrix(X[:3, :3]), X[:3, 3])


def interpolate_poses(X_A: RigidTransform, X_B: RigidTransform, step: float = 0.02,
                      angle_step: float = 0.15) -> list[RigidTransform]:
    """Poses from X_A to X_B (both included): straight line in position, slerp in rotation.

    The number of segments keeps each one below ``step`` metres and ``angle_step`` radians.
    """
    dp = X_B.translation() - X_A.translation()
    angle = X_A.rotation().inverse().multiply(X_B.rotation()).ToAngleAxis().angle()
    n = max(1, int(np.ceil(max(np.linalg.norm(dp) / step, angle / angle_step))))
    rotations = Rotation.from_matrix(np.stack([X_A.rotation().matrix(), X_B.rotation().matrix()]))
    slerp = Slerp([0.0, 1.0], rotations)
    s = np.linspace(0.0, 1.0, n + 1)
    R = slerp(s).as_matrix()
    return [RigidTransform(RotationMatrix(R[i]), X_A.translation() + s[i] * dp) for i in range(n + 1)]


@dataclass
class IkStats:
    """Counts and wall time of the IK solves of an `ArmPlanner`."""

    solves: int = 0
    failures: int = 0
    seconds: float = 0.0
    restarts: int = 0

    @property
    def seconds_per_solve(self) -> float:
        return self.seconds / max(self.solves, 1)


@dataclass
class ArmPlanner:
    """Pose IK and Cartesian joint trajectories on a planning copy of the station's robot and table.

    Parameters
    ----------
    scenario
        Robot base and table poses are taken from it.
    position_tolerance, angle_tolerance
        IK tolerances on the tip frame G (m, rad).
    speed, angular_speed, joint_speed
        Timing limits of trajectories (m/s, rad/s of G, rad/s per joint).
    table_clearance
        Minimum signed distance (m) of the robot (fingers included) to the table along free-space moves.
    """

    scenario: Scenario = field(default_factory=Scenario)
    position_tolerance: float = 1e-5
    angle_tolerance: float = 1e-4
    speed: float = 0.15
    angular_speed: float = 1.0
    joint_speed: float = 1.5
    table_clearance: float = 0.003
    max_restarts: int = 8
    stats: IkStats = field(default_factory=IkStats)

    def __post_init__(self) -> None:
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        parser = make_parser(plant)
        self._arm = parser.AddModels(str(UR5E_URDF))[0]
        self._gripper = parser.AddModels(str(GRIPPER_URDF))[0]
        table = parser.AddModels(str(TABLE_URDF))[0]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", self._arm),
                         xyzrpy_to_transform(self.scenario.robot_base_xyzrpy))
        plant.WeldFrames(plant.GetFrameByName("tool0", self._arm),
                         plant.GetFrameByName("gripper_base", self._gripper))
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_top", table),
                         xyzrpy_to_transform(self.scenario.table_xyzrpy))
        plant.Finalize()
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self.plant = plant
        self._plant_context = plant.GetMyMutableContextFromRoot(self._context)
        self._scene_graph = scene_graph
        self._tip = plant.GetFrameByName("tip", self._gripper)
        self._arm_q_index = np.array([plant.GetJointByName(n, self._arm).position_start() for n in ARM_JOINTS])
        self._finger_q_index = np.array(
            [plant.GetJointByName(n, self._gripper).position_start()
             for n in ("left_finger_joint", "right_finger_joint")])
        robot_bodies = [plant.get_body(i) for inst in (self._arm, self._gripper) for i in plant.GetBodyIndices(inst)]
        robot_geoms = set()
        for b in robot_bodies:
            robot_geoms.update(plant.GetCollisionGeometriesForBody(b))
        table_geoms = set(plant.GetCollisionGeometriesForBody(plant.GetBodyByName("table_top", table)))
        # Base and shoulder sit on the table by design: exclude the links that never move over it.
        near_base = {g for n in ("base_link", "shoulder_link")
                     for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(n, self._arm))}
        self._pairs = [(a, b) for a in robot_geoms - near_base for b in table_geoms]
        self._lower = plant.GetPositionLowerLimits()[self._arm_q_index]
        self._upper = plant.GetPositionUpperLimits()[self._arm_q_index]

    # ----------------------------------------------------------------------------------------- kinematics
    def _full_q(self, q_arm: np.ndarray, finger: float) -> np.ndarray:
        q = np.zeros(self.plant.num_positions())
        q[self._arm_q_index] = q_arm
        q[self._finger_q_index] = finger
        return q

    def fk(self, q_arm: np.ndarray, finger: float = 0.04) -> RigidTransform:
        """Pose X_WG of the gripper tip frame for arm joints ``q_arm`` (6,)."""
        self.plant.SetPositions(self._plant_context, self._full_q(np.asarray(q_arm, float), finger))
        return self._tip.CalcPoseInWorld(self._plant_context)

    def table_distance(self, q_arm: np.ndarray, finger: float = 0.04) -> float:
        """Minimum signed distance (m) between the moving robot links and the table."""
        self.plant.SetPositions(self._plant_context, self._full_q(np.asarray(q_arm, float), finger))
        query = self._scene_graph.get_query_output_port().Eval(self._scene_graph.GetMyContextFromRoot(
            self._context))
        return min(query.ComputeSignedDistancePairClosestPoints(a, b).distance for a, b in self._pairs)

    def solve(self, X_WG: RigidTransform | np.ndarray, q_seed: np.ndarray | None = None,
              q_nominal: np.ndarray | None = None, finger: float = 0.04,
              rng: np.random.Generator | None = None) -> np.ndarray:
        """Arm joints (6,) placing G at ``X_WG``; cost ``|q - q_nominal|²``, seeded from ``q_seed``.

        Restarts from `Q_HOME` and then from random perturbations of the seed (``rng``) on failure.

        Raises
        ------
        PlanningError
            If no restart satisfies the constraints.
        """
        X_WG = as_transform(X_WG)
        q_seed = Q_HOME.copy() if q_seed is None else np.asarray(q_seed, dtype=float)
        q_nominal = q_seed if q_nominal is None else np.asarray(q_nominal, dtype=float)
        rng = np.random.default_rng(0) if rng is None else rng
        seeds = [q_seed, Q_HOME]
        t0 = time.perf_counter()
        try:
            for attempt in range(self.max_restarts + 2):
                seed = seeds[attempt] if attempt < 2 else q_seed + rng.normal(scale=0.5, size=6)
                q = self._solve_once(X_WG, seed, q_nominal, finger)
                if q is not None:
                    self.stats.restarts += attempt
                    return q
            self.stats.failures += 1
            p = np.round(X_WG.translation(), 4)
            raise PlanningError(f"IK failed for the gripper pose at p_WG = {p} after {self.max_restarts + 2} tries")
        finally:
            self.stats.solves += 1
            self.stats.seconds += time.perf_counter() - t0

    def _solve_once(self, X_WG: RigidTransform, seed: np.ndarray, q_nominal: np.ndarray,
                    finger: float) -> np.ndarray | None:
        ik = InverseKinematics(self.plant, with_joint_limits=True)
        q = ik.q()
        tol = self.position_tolerance
        p = X_WG.translation()
        ik.AddPositionConstraint(self._tip, np.zeros(3), self.plant.world_frame(), p - tol, p + tol)
        ik.AddOrientationConstraint(self.plant.world_frame(), X_WG.rotation(), self._tip, RotationMatrix(),
                                    self.angle_tolerance)
        prog = ik.get_mutable_prog()
        prog.AddBoundingBoxConstraint(finger, finger, q[self._finger_q_index])
        prog.AddQuadraticErrorCost(np.eye(6), q_nominal, q[self._arm_q_index])
        result = Solve(prog, self._full_q(seed, finger))
        if not result.is_success():
            return None
        return result.GetSolution(q)[self._arm_q_index]

    # ---------------------------------------------------------------------------------------- trajectories
    def cartesian_waypoints(self, q_start: np.ndarray, key_poses: Sequence[RigidTransform | np.ndarray],
                            finger: float = 0.04, step: float = 0.02) -> tuple[np.ndarray, list[RigidTransform]]:
        """IK waypoints (M,6) along straight Cartesian segments through ``key_poses`` from FK(q_start).

        Every waypoint is seeded with, and pulled towards, the previous one (joint-space continuity).
        Returns the joint waypoints (``q_start`` first) and their tip poses.
        """
        q_prev = np.asarray(q_start, dtype=float)
        X_prev = self.fk(q_prev, finger)
        Q, poses = [q_prev], [X_prev]
        for X_key in key_poses:
            X_key = as_transform(X_key)
            for X in interpolate_poses(X_prev, X_key, step)[1:]:
                q_prev = self.solve(X, q_seed=q_prev, q_nominal=q_prev, finger=finger)
                Q.append(q_prev)
                poses.append(X)
            X_prev = X_key
        Q = np.asarray(Q)
        jumps = np.abs(np.diff(Q, axis=0)).max(axis=1) if len(Q) > 1 else np.zeros(0)
        if jumps.size and jumps.max() > 0.5:
            raise PlanningError(f"IK branch switch along a Cartesian segment (joint jump {jumps.max():.2f} rad)")
        return Q, poses

    def time_waypoints(self, Q: np.ndarray, poses: Sequence[RigidTransform], t_start: float = 0.0) -> np.ndarray:
        """Break times (M,) from the Cartesian speed limits of G and the joint speed limit."""
        times = [t_start]
        for i in range(1, len(Q)):
            dp = np.linalg.norm(poses[i].translation() - poses[i - 1].translation())
            da = poses[i - 1].rotation().inverse().multiply(poses[i].rotation()).ToAngleAxis().angle()
            dq = np.abs(Q[i] - Q[i - 1]).max()
            dt = max(dp / self.speed, da / self.angular_speed, dq / self.joint_speed, 1e-3)
            times.append(times[-1] + dt)
        return np.asarray(times)

    def free_space_waypoints(self, q_start: np.ndarray, X_goal: RigidTransform | np.ndarray,
                             finger: float = 0.04, z_safe: float = 0.15) -> tuple[np.ndarray, list[RigidTransform]]:
        """A collision-free move to ``X_goal`` through raised waypoints.

        Tried in order, the first that works is returned:

        1. Cartesian: up from the current pose to a height ``z_top``, across at ``z_top`` (turning to the goal
           orientation), down to the goal, for ``z_top`` = ``z_safe`` and lower heights (never below either end);
        2. joint space: IK at a pose above the goal with the goal orientation (seeded along the way), then a
           joint-space interpolation up → above the goal → goal.

        Every waypoint keeps ``table_clearance`` from the table, else `PlanningError`.
        """
        X_goal = as_transform(X_goal)
        X_now = self.fk(q_start, finger)
        z_low = max(X_now.translation()[2], X_goal.translation()[2])
        errors = []
        for z in sorted({max(z_safe, z_low), max(0.12, z_low), max(0.09, z_low)}, reverse=True):
            up = RigidTransform(X_now.rotation(), np.r_[X_now.translation()[:2], z])
            over = RigidTransform(X_goal.rotation(), np.r_[X_goal.translation()[:2], z])
            try:
                Q, poses = self.cartesian_waypoints(q_start, [up, over, X_goal], finger=finger, step=0.04)
                self._check_clearance(Q, finger)
                return Q, poses
            except PlanningError as err:
                errors.append(str(err))
        try:
            return self._joint_space_move(q_start, X_now, X_goal, finger, max(0.09, z_low))
        except PlanningError as err:
            errors.append(str(err))
        raise PlanningError(f"no free-space move to p_WG = {np.round(X_goal.translation(), 4)}: {errors[-1]} "
                            f"(tried {len(errors)} paths)")

    def _check_clearance(self, Q: np.ndarray, finger: float) -> None:
        distances = np.array([self.table_distance(q, finger) for q in Q])
        if distances.min() < self.table_clearance:
            i = int(np.argmin(distances))
            raise PlanningError(f"free-space move hits the table at waypoint {i} (distance {distances[i]:.4f} m)")

    def _joint_space_move(self, q_start: np.ndarray, X_now: RigidTransform, X_goal: RigidTransform, finger: float,
                          z_over: float, max_step: float = 0.1) -> tuple[np.ndarray, list[RigidTransform]]:
        """Joint-space interpolation q_start → up → above the goal → goal; waypoints every ``max_step`` rad."""
        up = RigidTransform(X_now.rotation(), np.r_[X_now.translation()[:2], z_over])
        over = RigidTransform(X_goal.rotation(), np.r_[X_goal.translation()[:2], z_over])
        q_up = self.solve(up, q_seed=q_start)
        q_over = self.solve(over, q_seed=q_up)
        Q_goal, _ = self.cartesian_waypoints(q_over, [X_goal], finger=finger)
        keys = [np.asarray(q_start, float), q_up, q_over]
        Q = [keys[0]]
        for a, b in zip(keys[:-1], keys[1:], strict=True):
            n = max(1, int(np.ceil(np.abs(b - a).max() / max_step)))
            Q.extend(a + (b - a) * s for s in np.linspace(0, 1, n + 1)[1:])
        Q = np.vstack([np.asarray(Q), Q_goal[1:]])
        self._check_clearance(Q, finger)
        return Q, [self.fk(q, finger) for q in Q]

    # ----------------------------------------------------------------------------------------- reachability
    def reachable(self, X_WG: RigidTransform | np.ndarray, finger: float = 0.04, *, approach: float = 0.0,
                  flip_ok: bool = True) -> bool:
        """Whether IK reaches ``X_WG`` (and ``approach`` m back along x_G) with the robot clear of the table.

        With ``flip_ok`` the gripper's 180° roll about x_G counts as the same pose (symmetric parallel gripper).
        A necessary check for an action (a few ms): the free-space move itself is planned at execution.
        """
        X_WG = as_transform(X_WG)
        for X in (X_WG, X_WG @ FLIP_X) if flip_ok else (X_WG,):
            try:
                q = self.solve(X, finger=finger)
                if self.table_distance(q, finger) < 0.0:
                    continue
                if approach > 0:
                    q = self.solve(X @ RigidTransform([-approach, 0.0, 0.0]), q_seed=q, finger=finger)
                    if self.table_distance(q, finger) < self.table_clearance:
                        continue
                return True
            except PlanningError:
                continue
        return False


#: The gripper's roll symmetry: 180° about x_G (swaps the fingers and flips y_G, z_G).
FLIP_X = RigidTransform(RotationMatrix.MakeXRotation(np.pi))


def make_reachability_validity(arm_planner: ArmPlanner | None = None, *, scenario: Scenario | None = None,
                               push_travel: float = 0.05, part=None,
                               min_tipping_angle: float = MIN_PLACE_TIPPING_ANGLE):
    """Planner validity ``validity(state, action) -> bool``: the UR5e can execute the action's key poses.

    Checks (`ArmPlanner.reachable`, 180° roll about x_G allowed): grasp — the grasp pose with open fingers and
    the pre-grasp 8 cm back along x_G; place — the release pose with closed fingers and 8 cm above it; push — the
    end pose and the stroke start ``push_travel`` back along −z_G, closed fingers, pads 2 mm above the table;
    touch, look — the action pose. With ``part`` (and a released part's belief mean in ``state``) also: grasps
    whose open pads would enter the part on the approach (`uamp_drake.feasibility.grasp_pads_clear`) and
    pushes that would tip it over (`uamp_drake.feasibility.push_tips_part`) are invalid, and so are places
    (of a held part's belief mean) whose rest can tilt less than ``min_tipping_angle`` radians before it topples
    (`uamp_drake.feasibility.resting_tipping_angle`): the action model calls any rest with the CoG over the
    support stable, but releasing the pads disturbs the part and a narrow-edge rest falls over. Plug into
    ``uamp_drake.planner.Planner(..., validity=...)``.
    """
    if not np.isfinite(min_tipping_angle) or min_tipping_angle < 0:
        raise ValueError(f"min_tipping_angle must be a non-negative angle [rad], got {min_tipping_angle}")
    planner = arm_planner if arm_planner is not None else ArmPlanner(scenario or Scenario())
    z_table = float(planner.scenario.table_xyzrpy[2])
    def above(X: RigidTransform, dz: float) -> RigidTransform:
        return RigidTransform(X.rotation(), X.translation() + [0.0, 0.0, dz])

    def valid(state, action) -> bool:
        X = as_transform(np.asarray(action.X_WG, dtype=float))
        if part is not None and state is not None and not state.grasped:
            X_WO = np.asarray(state.belief.mean, dtype=float)
            if action.kind == "grasp" and not grasp_pads_clear(part, X_WO, X.GetAsMatrix4()):
                return False
            if action.kind == "push" and push_tips_part(part, X_WO, X.GetAsMatrix4(),
                                                        support_z=z_table):
                return False
        if part is not None and state is not None and state.grasped and action.kind == "place":
            X_WO = X.GetAsMatrix4() @ np.asarray(state.belief.mean, dtype=float)
            if resting_tipping_angle(part, X_WO) < min_tipping_angle:
                return False
        if action.kind == "grasp":
            return planner.reachable(X, 0.04, approach=0.08)
        if action.kind == "place":
            return planner.reachable(X, 0.0) and planner.reachable(above(X, 0.08), 0.0)
        if action.kind == "push":
            p = X.translation().copy()
            p[2] = max(p[2], z_table + 0.002)
            end = RigidTransform(X.rotation(), p)
            start = end @ RigidTransform([0.0, 0.0, -push_travel])
            return planner.reachable(end, 0.0) and planner.reachable(start, 0.0)
        return planner.reachable(X, 0.0)

    return valid


def joint_trajectory(times: np.ndarray, Q: np.ndarray) -> PiecewisePolynomial:
    """A C1 joint trajectory through ``Q`` (M,n) at ``times`` (M,), zero velocity at both ends."""
    times = np.asarray(times, dtype=float)
    Q = np.asarray(Q, dtype=float)
    if len(times) != len(Q) or len(times) < 2:
        raise ValueError("need at least two waypoints with one time each")
    if np.any(np.diff(times) <= 0):
        raise ValueError("waypoint times must increase strictly")
    if len(times) == 2:  # shape-preserving cubic needs 3 samples: add the midpoint
        times = np.array([times[0], times.mean(), times[1]])
        Q = np.vstack([Q[0], Q.mean(axis=0), Q[1]])
    return PiecewisePolynomial.CubicShapePreserving(times, Q.T, zero_end_point_derivatives=True)
