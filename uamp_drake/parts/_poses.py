"""Pose helpers for the built-in parts: positions in millimetres, angles in radians, output X_OF in metres."""

from __future__ import annotations

import math

import numpy as np

from uamp_drake.se3 import xyzrpy_to_matrix

PI = math.pi


def pose_mm(x: float, y: float, z: float, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """``Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)`` with the translation given in millimetres."""
    return xyzrpy_to_matrix(np.array([x * 1e-3, y * 1e-3, z * 1e-3, roll, pitch, yaw]))


def numbered(prefix: str, poses: list[np.ndarray], start: int = 1) -> dict[str, np.ndarray]:
    """``{prefix_<start>: poses[0], prefix_<start+1>: poses[1], ...}``."""
    return {f"{prefix}_{start + i}": p for i, p in enumerate(poses)}


def steps(n: int, step: float = PI / 6, first: float = 0.0) -> list[float]:
    """``n`` angles ``first, first + step, ...`` (default: multiples of 30°)."""
    return [first + k * step for k in range(n)]
