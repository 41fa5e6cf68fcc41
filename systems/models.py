"""Locations of the offline robot models and a parser that resolves ``package://uamp_models/...``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from uamp_drake.data_paths import MODELS_DIR

UR5E_URDF: Path = MODELS_DIR / "ur5e" / "ur5e.urdf"
GRIPPER_URDF: Path = MODELS_DIR / "gripper" / "flat_pad_gripper.urdf"
TABLE_URDF: Path = MODELS_DIR / "table" / "table.urdf"

#: UR5e joint names in DH order.
ARM_JOINTS: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
FINGER_JOINTS: tuple[str, ...] = ("left_finger_joint", "right_finger_joint")
#: Finger opening per finger (m): distance of each pad's inner face from the gripper centre plane.
FINGER_OPEN: float = 0.04
FINGER_MAX: float = 0.045
#: Gripper tip frame G in the flange frame: 0.15 m out along the flange z, x_G = z_flange.
TIP_OFFSET: float = 0.15
#: A known-good arm configuration (rad): gripper pointing down (x_G = -z_W), tip at about
#: (0.35, 0.13, 0.32) m in the robot base frame, above the work area.
Q_HOME: np.ndarray = np.array([np.pi, -1.9, 1.9, -1.571, -1.571, 0.0])


def make_parser(plant: MultibodyPlant) -> Parser:
    """A ``Parser`` for ``plant`` that knows the ``uamp_models`` package (`uamp_drake.data_paths.MODELS_DIR`).

    Raises
    ------
    FileNotFoundError
        If the installed package lacks its model files (an install built without the package data).
    """
    package_xml = MODELS_DIR / "package.xml"
    if not package_xml.is_file():
        raise FileNotFoundError(
            f"robot models not found at {MODELS_DIR}: this uamp-drake install lacks its package data "
            "(models/); reinstall it from a wheel or the repository (pip install .)"
        )
    parser = Parser(plant)
    if not parser.package_map().Contains("uamp_models"):
        parser.package_map().AddPackageXml(str(package_xml))
    return parser
