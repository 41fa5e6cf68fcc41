"""IK and Cartesian trajectories of the UR5e + gripper tip frame G."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from uamp_drake.systems.ik import ArmPlanner, PlanningError, interpolate_poses, joint_trajectory
from uamp_drake.systems.models import Q_HOME

#: Top-down gripper orientation: x_G = -z_W, y_G = y_W, z_G = x_W.
R_DOWN = RotationMatrix(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))


@pytest.fixture(scope="module")
def planner() -> ArmPlanner:
    return ArmPlanner()


def grasp_poses() -> list[RigidTransform]:
    poses = []
    for x, y, z, yaw in [(0.45, 0.0, 0.005, 0.0), (0.5, 0.12, 0.02, 0.7), (0.38, -0.15, 0.01, -1.2),
                         (0.6, 0.05, 0.03, 1.57), (0.42, 0.2, 0.0025, 2.5)]:
        poses.append(RigidTransform(RotationMatrix.MakeZRotation(yaw) @ R_DOWN, [x, y, z]))
    # A side grasp: approach horizontal along +x_W, closing along y_W.
    R_side = RotationMatrix(RollPitchYaw(0.0, 0.0, 0.0))
    poses.append(RigidTransform(R_side, [0.5, 0.0, 0.04]))
    return poses


def test_ik_reaches_grasp_poses(planner: ArmPlanner) -> None:
    for X_WG in grasp_poses():
        q = planner.solve(X_WG, q_seed=Q_HOME)
        X = planner.fk(q)
        assert np.linalg.norm(X.translation() - X_WG.translation()) < 2e-5
        assert X.rotation().inverse().multiply(X_WG.rotation()).ToAngleAxis().angle() < 2e-4


def test_unreachable_pose_raises(planner: ArmPlanner) -> None:
    with pytest.raises(PlanningError, match="IK failed"):
        planner.solve(RigidTransform(R_DOWN, [2.0, 0.0, 0.1]), q_seed=Q_HOME)


def test_interpolate_poses_spacing() -> None:
    X_A = RigidTransform(R_DOWN, [0.4, 0.0, 0.1])
    X_B = RigidTransform(RotationMatrix.MakeZRotation(0.5) @ R_DOWN, [0.5, 0.0, 0.1])
    poses = interpolate_poses(X_A, X_B, step=0.02)
    steps = np.linalg.norm(np.diff([X.translation() for X in poses], axis=0), axis=1)
    assert len(poses) == 6 and np.all(steps <= 0.02 + 1e-12)
    assert poses[-1].IsNearlyEqualTo(X_B, 1e-12)


def test_cartesian_trajectory_stays_on_the_line(planner: ArmPlanner) -> None:
    q0 = planner.solve(RigidTransform(R_DOWN, [0.4, -0.05, 0.12]), q_seed=Q_HOME)
    X_end = RigidTransform(R_DOWN, [0.5, 0.05, 0.02])
    Q, poses = planner.cartesian_waypoints(q0, [X_end])
    assert len(Q) >= 8  # about every 2 cm over 17 cm
    traj = joint_trajectory(planner.time_waypoints(Q, poses), Q)
    p0, p1 = poses[0].translation(), X_end.translation()
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    deviation = []
    for t in np.linspace(traj.start_time(), traj.end_time(), 60):
        p = planner.fk(traj.value(t).ravel()).translation()
        deviation.append(np.linalg.norm((p - p0) - np.dot(p - p0, u) * u))
    assert max(deviation) < 1e-3
    assert np.linalg.norm(traj.EvalDerivative(traj.end_time()).ravel()) < 1e-9  # comes to rest


def test_free_space_move_clears_the_table(planner: ArmPlanner) -> None:
    q0 = planner.solve(RigidTransform(R_DOWN, [0.35, -0.15, 0.05]), q_seed=Q_HOME)
    X_goal = RigidTransform(RotationMatrix.MakeZRotation(1.0) @ R_DOWN, [0.55, 0.15, 0.06])
    Q, poses = planner.free_space_waypoints(q0, X_goal)
    assert min(planner.table_distance(q) for q in Q) >= planner.table_clearance
    assert max(X.translation()[2] for X in poses) >= 0.15 - 1e-9
    assert planner.fk(Q[-1]).IsNearlyEqualTo(X_goal, 1e-4)


def test_reachable_and_the_roll_symmetry(planner: ArmPlanner) -> None:
    from uamp_drake.systems.ik import FLIP_X

    X = RigidTransform(RotationMatrix.MakeZRotation(0.4) @ R_DOWN, [0.45, 0.02, 0.01])
    assert planner.reachable(X, approach=0.08)
    assert planner.reachable(X @ FLIP_X, flip_ok=False)
    assert not planner.reachable(RigidTransform(R_DOWN, [1.5, 0.0, 0.05]))
    # tip 1 cm below the table top: IK reaches it, the table check refuses it
    assert not planner.reachable(RigidTransform(R_DOWN, [0.45, 0.0, -0.01]))


def test_reachability_validity_for_the_planner(planner: ArmPlanner) -> None:
    from uamp_drake.systems.ik import make_reachability_validity

    from uamp_drake.planner import Action

    valid = make_reachability_validity(planner)
    down = np.eye(4)
    down[:3, :3] = R_DOWN.matrix()
    near, far = down.copy(), down.copy()
    near[:3, 3], far[:3, 3] = [0.45, 0.0, 0.01], [1.3, 0.0, 0.01]
    push_end = down.copy()
    push_end[:3, 3] = [0.45, 0.0, 0.0]  # planner convention: pad tips on the table (executed 2 mm above)
    assert valid(None, Action("grasp", near)) and valid(None, Action("place", near))
    assert valid(None, Action("push", push_end))
    assert not valid(None, Action("grasp", far)) and not valid(None, Action("push", far))


def test_free_space_move_falls_back_to_lower_raised_waypoints(planner: ArmPlanner) -> None:
    # At 0.9 m the arm cannot hold a top-down gripper 15 cm (or 12 cm) above the goal; 9 cm works.
    q0 = planner.solve(RigidTransform(R_DOWN, [0.45, 0.0, 0.10]), q_seed=Q_HOME)
    X_goal = RigidTransform(R_DOWN, [0.90, 0.0, 0.03])
    with pytest.raises(PlanningError):
        planner.solve(RigidTransform(R_DOWN, [0.90, 0.0, 0.15]), q_seed=Q_HOME)
    Q, poses = planner.free_space_waypoints(q0, X_goal)
    assert planner.fk(Q[-1]).IsNearlyEqualTo(X_goal, 1e-4)
    assert max(X.translation()[2] for X in poses) < 0.12
    assert min(planner.table_distance(q) for q in Q) >= planner.table_clearance
