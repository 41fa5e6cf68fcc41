"""Robot models: UR5e forward kinematics against a plain DH implementation, gripper frames and limits."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import Box, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from uamp_drake.systems.models import (
    ARM_JOINTS,
    GRIPPER_URDF,
    TABLE_URDF,
    TIP_OFFSET,
    UR5E_URDF,
    make_parser,
)

from uamp_drake.gripper import GripperModel

DH_UR5E = [  # (d, a, alpha), the published UR5e table
    (0.1625, 0.0, np.pi / 2),
    (0.0, -0.425, 0.0),
    (0.0, -0.3922, 0.0),
    (0.1333, 0.0, np.pi / 2),
    (0.0997, 0.0, -np.pi / 2),
    (0.0996, 0.0, 0.0),
]


def dh_fk(q: np.ndarray) -> np.ndarray:
    """Standard DH forward kinematics, T = prod_i Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    T = np.eye(4)
    for qi, (d, a, alpha) in zip(q, DH_UR5E, strict=True):
        c, s, ca, sa = np.cos(qi), np.sin(qi), np.cos(alpha), np.sin(alpha)
        T = T @ np.array([[c, -s * ca, s * sa, a * c], [s, c * ca, -c * sa, a * s], [0, sa, ca, d], [0, 0, 0, 1]])
    return T


@pytest.fixture(scope="module")
def robot():
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = make_parser(plant)
    arm = parser.AddModels(str(UR5E_URDF))[0]
    gripper = parser.AddModels(str(GRIPPER_URDF))[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", arm))
    plant.WeldFrames(plant.GetFrameByName("tool0", arm), plant.GetFrameByName("gripper_base", gripper))
    plant.Finalize()
    return plant, arm, gripper, scene_graph.model_inspector()


def test_fk_matches_dh(robot) -> None:
    plant, arm, _, _ = robot
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    tool0 = plant.GetFrameByName("tool0", arm)
    for q in np.vstack([np.zeros(6), rng.uniform(-np.pi, np.pi, size=(20, 6))]):
        plant.SetPositions(context, arm, q)
        X = tool0.CalcPoseInWorld(context).GetAsMatrix4()
        T = dh_fk(q)
        assert np.abs(X[:3, 3] - T[:3, 3]).max() <= 1e-6
        assert np.abs(X[:3, :3] - T[:3, :3]).max() <= 1e-6


def test_fk_zero_configuration_is_the_known_ur5e_pose(robot) -> None:
    # At q = 0 the UR5e flange is at (a2 + a3, -(d4 + d6), d1 - d5) with z pointing along -y.
    plant, arm, _, _ = robot
    context = plant.CreateDefaultContext()
    X = plant.GetFrameByName("tool0", arm).CalcPoseInWorld(context)
    np.testing.assert_allclose(X.translation(), [-0.8172, -0.2329, 0.0628], atol=1e-9)
    np.testing.assert_allclose(X.rotation().matrix()[:, 2], [0, -1, 0], atol=1e-9)


def test_masses_and_actuators(robot) -> None:
    plant, arm, gripper, _ = robot
    masses = [plant.GetBodyByName(n, arm).default_mass() for n in
              ("base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
               "wrist_3_link")]
    np.testing.assert_allclose(masses, [4.0, 3.761, 8.058, 2.846, 1.37, 1.3, 0.365])
    assert [plant.get_joint_actuator(i).joint().name() for i in plant.GetJointActuatorIndices(arm)] == list(
        ARM_JOINTS)
    fingers = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices(gripper)]
    assert len(fingers) == 2
    assert all(a.effort_limit() == pytest.approx(40.0) for a in fingers)


def test_tip_frame_is_gripper_frame_g(robot) -> None:
    plant, arm, gripper, _ = robot
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, arm, [0.3, -1.2, 1.1, -0.4, 0.7, 0.2])
    X_WF = plant.GetFrameByName("tool0", arm).CalcPoseInWorld(context).GetAsMatrix4()
    X_WG = plant.GetFrameByName("tip", gripper).CalcPoseInWorld(context).GetAsMatrix4()
    X_FG = np.linalg.inv(X_WF) @ X_WG
    np.testing.assert_allclose(X_FG[:3, 3], [0, 0, TIP_OFFSET], atol=1e-12)
    # x_G = z_flange (approach), y_G = y_flange (closing), z_G = -x_flange (pad width).
    np.testing.assert_allclose(X_FG[:3, :3], [[0, 0, -1], [0, 1, 0], [1, 0, 0]], atol=1e-12)


def test_pads_are_17mm_by_6mm_and_end_at_the_tip(robot) -> None:
    plant, _, gripper, inspector = robot
    context = plant.CreateDefaultContext()
    opening = 0.02
    plant.SetPositions(context, gripper, [opening, opening])
    X_WG = plant.GetFrameByName("tip", gripper).CalcPoseInWorld(context)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        body = plant.GetBodyByName(f"{side}_finger", gripper)
        (gid,) = plant.GetCollisionGeometriesForBody(body)
        box = inspector.GetShape(gid)
        assert isinstance(box, Box)
        X_GP = X_WG.inverse() @ body.EvalPoseInWorld(context) @ inspector.GetPoseInFrame(gid)
        p, R = X_GP.translation(), X_GP.rotation().matrix()
        half = np.abs(R) @ (0.5 * np.array([box.width(), box.depth(), box.height()]))  # extents along G axes
        g = GripperModel()  # the gripper model's pad constants are the station's
        np.testing.assert_allclose(2 * half, [g.physical_pad_length, g.pad_thickness, g.pad_width], atol=1e-12)
        np.testing.assert_allclose(2 * half, [0.030, 0.006, 0.017], atol=1e-12)  # x_G, y_G, z_G
        assert p[0] + half[0] == pytest.approx(0.0, abs=1e-12)  # the pad ends at the tip plane x_G = 0
        assert sign * p[1] - half[1] == pytest.approx(opening, abs=1e-12)  # inner face at y_G = ±q
        assert p[2] == pytest.approx(0.0, abs=1e-12)


def test_table_top_is_the_plane_z0() -> None:
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    table = make_parser(plant).AddModels(str(TABLE_URDF))[0]
    plant.Finalize()
    body = plant.GetBodyByName("table_top", table)
    (gid,) = plant.GetCollisionGeometriesForBody(body)
    inspector = scene_graph.model_inspector()
    box = inspector.GetShape(gid)
    z_top = inspector.GetPoseInFrame(gid).translation()[2] + box.height() / 2
    assert z_top == pytest.approx(0.0, abs=1e-12)
