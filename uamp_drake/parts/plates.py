"""The three plates of the WRS2020 belt-drive assembly: ``base``, ``panel_motor``, ``panel_bearing``.

Modelled from their nominal dimensions (millimetres) in the same object frame as the real CAD: the
L-plates have their base plate in z in [0, t] and the wall in y in [0, t] with the outer edge at the
origin; the base plate lies in the x-z plane with its back face at y = 0.
"""

from __future__ import annotations

import numpy as np

from uamp_drake.parts._poses import PI, numbered, pose_mm, steps
from uamp_drake.parts._shapes import box, cylinder, prism_z, rounded_rectangle, slot, to_trimesh
from uamp_drake.se3 import inverse, xyzrpy_to_matrix

# ------------------------------------------------------------------------------------------------ base
BASE_W, BASE_T, BASE_H = 200.0, 8.0, 120.0  # x width, y thickness, z height
# terminal block on the front face: (x half-width, z range, y top) of its three tiers
_TERMINAL_CX = BASE_W / 2
_TERMINAL = ((11.5, 0.0, 38.5, 11.5), (11.1, 7.5, 31.0, 25.0), (6.2, 7.5, 31.0, 28.0))
_BASE_SLOTS = (((100.0, 48.0), (100.0, 72.0)), ((11.0, 34.0), (11.0, 54.0)), ((189.0, 34.0), (189.0, 54.0)))
_BASE_CORNER_HOLES = ((10.0, 10.0), (190.0, 10.0), (10.0, 110.0), (190.0, 110.0))  # radius 1.95
_BASE_PANEL_HOLES = {"panel1_1": (194.0, 90.0), "panel1_2": (90.0, 90.0),  # radius 1.85 (M3.5 clearance)
                     "panel2_1": (64.0, 92.0), "panel2_2": (6.0, 92.0)}


def _base_solid():
    solid = box((0, 0, 0), (BASE_W, BASE_T, BASE_H))
    y0 = BASE_T
    for half, z0, z1, y1 in _TERMINAL:
        solid += box((_TERMINAL_CX - half, y0 - 1e-3, z0), (_TERMINAL_CX + half, y1, z1))
        y0 = y1
    cuts = [slot("y", (a[0], 0, a[1]), (b[0], 0, b[1]), 4.0, -1, BASE_T + 1) for a, b in _BASE_SLOTS]
    cuts += [cylinder("y", (x, 0, z), 1.95, -1, BASE_T + 1) for x, z in _BASE_CORNER_HOLES]
    cuts += [cylinder("y", (x, 0, z), 1.85, -1, BASE_T + 1) for x, z in _BASE_PANEL_HOLES.values()]
    for c in cuts:
        solid -= c
    return solid


def _base_frames() -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Grasps and subframes of the base, in the mesh frame.

    The WRS metadata of the base is written in a frame rotated by its ``mesh_pose`` (Trans(W, 0, H) Ry(pi):
    x_O = W - x_M, z_O = H - z_M); the poses below are that metadata's meaning, mapped into our mesh frame.
    Hole subframes sit on our holes, on the front face (y = plate thickness).
    """
    X_MO = inverse(xyzrpy_to_matrix(np.array([BASE_W * 1e-3, 0, BASE_H * 1e-3, 0, PI, 0])))

    def wrs(x_m: float, y: float, z_m: float, roll: float, pitch: float, yaw: float) -> np.ndarray:
        """A pose given by its mesh-frame position and its metadata-frame orientation."""
        return X_MO @ pose_mm(BASE_W - x_m, y, BASE_H - z_m, roll, pitch, yaw)

    t, tc_z = BASE_T, (_TERMINAL[1][1] + _TERMINAL[1][2]) / 2
    top = _TERMINAL[-1][3]
    hx, hz = _BASE_CORNER_HOLES[3]
    sub = {"under_outer_hole": wrs(hx, 0.0, hz, -PI / 2, 0, 0)}
    corners = ((BASE_W, BASE_H), (0.0, BASE_H), (0.0, 0.0), (BASE_W, 0.0))  # metadata corners 1-4
    sub |= {f"corner_{i + 1}": wrs(x, t, z, -PI / 2, 0, -PI / 2) for i, (x, z) in enumerate(corners)}
    sub |= {f"screw_hole_{k}": wrs(x, t, z, -PI / 2, 0, -PI / 2) for k, (x, z) in _BASE_PANEL_HOLES.items()}
    sub["terminal_top"] = wrs(_TERMINAL_CX, top + 2.0, tc_z, 0, PI, PI / 2)
    pin_yaw = (1.8325953, 1.8325953, 1.308997326, 1.308997326)  # 105° and 75°: the pins' cable directions
    pins = ((-8.0, 8.0), (-8.0, -8.0), (8.0, -8.0), (8.0, 8.0))  # (dx, dz) in the metadata frame
    for i, ((dx, dz), yaw) in enumerate(zip(pins, pin_yaw, strict=True)):
        sub[f"cable_pin{i + 1}"] = wrs(_TERMINAL_CX - dx, top, tc_z - dz, 0, PI, yaw)
    grasps = {
        "default_grasp": wrs(BASE_W / 2, -15.0, BASE_H / 2, -PI / 2, PI, PI / 2),
        "terminal_grasp": wrs(_TERMINAL_CX, t, tc_z, PI, PI, PI / 2),
    }
    return grasps, sub


def build_base() -> dict:
    grasps, subframes = _base_frames()
    return {"mesh": to_trimesh(_base_solid()), "grasps": grasps, "subframes": subframes, "symmetric_x": False}


# -------------------------------------------------------------------------------------------- L-plates
PLATE_T = 5.0  # thickness of base plate and wall
WALL_HOLE_X_INSET, WALL_HOLE_Z, WALL_HOLE_R = 6.0, 15.0, 2.25  # M4 clearance holes in the wall
CORNER_R = 4.0


def _l_plate(width: float, depth: float, height: float):
    """Base plate [0, W] x [0, D] x [0, t] (far corners rounded) + wall [0, W] x [0, t] x [0, H] + 2 holes."""
    solid = prism_z(rounded_rectangle(width, depth, CORNER_R), 0.0, PLATE_T)
    solid += box((0, 0, PLATE_T - 1e-3), (width, PLATE_T, height))
    for x in (WALL_HOLE_X_INSET, width - WALL_HOLE_X_INSET):
        solid -= cylinder("y", (x, 0, WALL_HOLE_Z), WALL_HOLE_R, -1, PLATE_T + 1)
    return solid


def _wall_frames(width: float) -> dict[str, np.ndarray]:
    """Corner and wall-screw-hole subframes shared by both L-plates (screw axes along the wall normal)."""
    sub = {"bottom_corner_1": pose_mm(0, 0, 0, -PI / 2, 0, -PI / 2),
           "bottom_corner_2": pose_mm(width, 0, 0, -PI / 2, 0, -PI / 2)}
    xs = (WALL_HOLE_X_INSET, width - WALL_HOLE_X_INSET)
    sub |= {f"bottom_screw_hole_aligner_{i + 1}": pose_mm(x, 0, WALL_HOLE_Z, -PI / 2, 0, -PI / 2)
            for i, x in enumerate(xs)}
    sub |= {f"bottom_screw_hole_{i + 1}": pose_mm(x, PLATE_T, WALL_HOLE_Z, -PI / 2, 0, -PI / 2)
            for i, x in enumerate(xs)}
    return sub


def _wall_grasps(x: float, pitches: list[float]) -> list[np.ndarray]:
    """Grasps on the wall at height 10 mm, approach tilted by ``pitch`` in the wall plane."""
    return [pose_mm(x, PLATE_T / 2, 10.0, 0, p, 0) for p in pitches]


def _plate_grasps(x: float, y: float, yaws: list[float]) -> list[np.ndarray]:
    """Grasps on the base plate's far edge region, closing across its thickness (roll pi/2)."""
    return [pose_mm(x, y, PLATE_T / 2, PI / 2, 0, yaw) for yaw in yaws]


PANEL_MOTOR_W, PANEL_MOTOR_D, PANEL_MOTOR_H = 70.0, 60.0, 20.0
_MOTOR_HOLE_CENTRE = (35.0, 33.0)  # motor flange centre; 6 M3 holes on a 31 mm circle
_MOTOR_HOLE_PCD_R, _MOTOR_HOLE_R = 15.5, 1.7
_MOTOR_BOSS_HOLE = ((35.0, 40.0), 6.0)  # shaft-boss hole (centre, radius)
# metadata order of the six motor screw holes: 60°, 0°, -60°, -120°, 180°, 120°
_MOTOR_HOLE_ANGLES = np.radians([60.0, 0.0, -60.0, -120.0, 180.0, 120.0])


def _motor_hole_xy() -> list[tuple[float, float]]:
    cx, cy = _MOTOR_HOLE_CENTRE
    return [(cx + _MOTOR_HOLE_PCD_R * np.cos(a), cy + _MOTOR_HOLE_PCD_R * np.sin(a)) for a in _MOTOR_HOLE_ANGLES]


def build_panel_motor() -> dict:
    w, d, h = PANEL_MOTOR_W, PANEL_MOTOR_D, PANEL_MOTOR_H
    solid = _l_plate(w, d, h)
    (bx, by), br = _MOTOR_BOSS_HOLE
    solid -= cylinder("z", (bx, by, 0), br, -1, PLATE_T + 1)
    for x, y in _motor_hole_xy():
        solid -= cylinder("z", (x, y, 0), _MOTOR_HOLE_R, -1, PLATE_T + 1)
    sub = _wall_frames(w)
    sub["back_hole"] = pose_mm(bx, by, PLATE_T, -PI / 2, PI / 2, 0)
    sub["center"] = pose_mm(30.0, d / 2, 0, -PI / 2, -PI / 2, 0)
    sub |= {f"motor_screw_hole_{i + 1}": pose_mm(x, y, 0, PI / 2, -PI / 2, 0)
            for i, (x, y) in enumerate(_motor_hole_xy())}
    yaws = steps(7, first=-PI)
    plate = _plate_grasps(33.0, 40.0, yaws)
    plate[3] = pose_mm(33.0, 40.0, PLATE_T / 2, -PI / 2, 0, yaws[3])  # the metadata flips this one
    grasps = {"default_grasp": pose_mm(32.0, PLATE_T / 2, 10.0, PI, PI / 2, 0)}
    grasps |= numbered("grasp", _wall_grasps(32.0, steps(5, first=PI / 6)) + plate)
    return {"mesh": to_trimesh(solid), "grasps": grasps, "subframes": sub, "symmetric_x": False}


PANEL_BEARING_W, PANEL_BEARING_D, PANEL_BEARING_H = 116.0, 90.0, 25.0
_BEARING_HOLE = ((35.0, 40.0), 18.0)  # bearing housing hole; 4 M4 holes 22 mm off its centre
_BEARING_SCREW_OFFSET, _BEARING_SCREW_R = 22.0, 2.0
_PULLEY_SLOT = ((95.0, 50.0), (95.0, 80.0), 6.0)  # idler pulley slot: end centres, width


def build_panel_bearing() -> dict:
    w, d, h = PANEL_BEARING_W, PANEL_BEARING_D, PANEL_BEARING_H
    solid = _l_plate(w, d, h)
    (cx, cy), r = _BEARING_HOLE
    solid -= cylinder("z", (cx, cy, 0), r, -1, PLATE_T + 1, segments=64)
    o = _BEARING_SCREW_OFFSET
    for dx, dy in ((0, -o), (o, 0), (0, o), (-o, 0)):
        solid -= cylinder("z", (cx + dx, cy + dy, 0), _BEARING_SCREW_R, -1, PLATE_T + 1)
    (sx, sy0), (_, sy1), sw = _PULLEY_SLOT
    solid -= slot("z", (sx, sy0, 0), (sx, sy1, 0), sw, -1, PLATE_T + 1)
    sub = _wall_frames(w)
    sub["front_hole"] = pose_mm(cx, cy, 0, -PI / 2, -PI / 2, 0)
    sub["center"] = pose_mm(w / 2, d / 2, 0, -PI / 2, -PI / 2, 0)
    for label, y in (("bottom", sy0), ("middle", (sy0 + sy1) / 2), ("top", sy1)):
        sub[f"pulley_ridge_{label}"] = pose_mm(sx, y, 0, PI / 2, -PI / 2, 0)
    y_edge = 60.0  # plate grasps across the base plate at y = 60 mm
    plate = _plate_grasps(35.0, y_edge, steps(5, first=-2 * PI / 3))
    plate += _plate_grasps(58.0, y_edge, steps(3, first=-2 * PI / 3))
    plate[6] = pose_mm(58.0, y_edge, PLATE_T / 2, -PI / 2, 0, -PI / 2)  # the metadata flips this one
    plate += _plate_grasps(81.0, y_edge, steps(5, first=-PI))
    wall = [g for x in (81.0, 58.0, 35.0) for g in _wall_grasps(x, steps(5, first=PI / 6))]
    grasps = {"default_grasp": pose_mm(w / 2, PLATE_T / 2, 10.0, PI, PI / 2, 0)}
    grasps |= numbered("grasp", plate + wall)
    return {"mesh": to_trimesh(solid), "grasps": grasps, "subframes": sub, "symmetric_x": False}
