"""The round parts of the WRS2020 assembly and the gear motor, modelled from nominal dimensions (mm).

Every part except the motor has its symmetry axis on the x axis of its frame, like the real CAD; the
motor's gearbox axis is parallel to z. Grasp sets follow the WRS metadata: rings of grasps every 30°
about the part axis.
"""

from __future__ import annotations

import numpy as np

from uamp_drake.parts._poses import PI, numbered, pose_mm, steps
from uamp_drake.parts._shapes import (
    box,
    cylinder,
    revolve_x,
    round_belt_groove,
    to_trimesh,
)


def _ring_about_x(x: float, yaw: float = 0.0, n: int = 12) -> list[np.ndarray]:
    """Grasps with the tip on the axis at ``x``, rolled about x in 30° steps (approach ⟂ axis)."""
    return [pose_mm(x, 0, 0, roll, 0, yaw) for roll in steps(n)]


def _ring_along_x(x: float, n: int = 12) -> list[np.ndarray]:
    """Grasps with the pads along the axis (z_G = x_O), tip on the axis at ``x``, approach turning about x."""
    return [pose_mm(x, 0, 0, PI / 2, pitch, PI / 2) for pitch in steps(n)]


def _part(solid, grasps, subframes) -> dict:
    return {"mesh": to_trimesh(solid), "grasps": grasps, "subframes": subframes, "symmetric_x": True}


# --------------------------------------------------------------------------------------------- pulleys
def build_motor_pulley() -> dict:
    """Round-belt pulley, P.D. 30: 10 wide on x in [-5, 5], outer radius 16, bore 6, one radial set screw."""
    half, r_out, r_bore = 5.0, 16.0, 3.0
    outer = [(half, r_out)] + round_belt_groove(0.0, r_out)[::-1] + [(-half, r_out)]
    solid = revolve_x([(-half, r_bore), (half, r_bore)] + outer)
    set_screw = cylinder("z", (0, 0, 0), 2.0, r_bore - 0.5, r_out + 1.0)  # M4 set screw bore, radial
    solid -= set_screw.rotate((-135.0, 0.0, 0.0))  # towards (0, +y, -z)/sqrt(2)
    grasps = numbered("grasp", _ring_about_x(0.0) + _ring_about_x(0.0, yaw=PI))
    return _part(solid, grasps, {"center": pose_mm(0, 0, 0, -PI / 2, 0, 0)})


def build_output_pulley() -> dict:
    """Clamping round-belt pulley, P.D. 60: disc x in [-5, 5] (radius 31), clamp hub x in [5, 15]."""
    half, r_out, r_bore, hub_len, r_hub = 5.0, 31.0, 5.0, 10.0, 12.5
    x_end = half + hub_len
    outer = [(x_end, r_hub), (half, r_hub), (half, r_out)] + round_belt_groove(0.0, r_out)[::-1]
    solid = revolve_x([(-half, r_bore), (x_end, r_bore)] + outer + [(-half, r_out)], segments=64)
    solid -= box((half, -0.5, -r_hub - 1), (x_end + 1, 0.5, r_hub + 1))  # clamp slit
    screw_x, screw_z, head_r = 10.0, 8.75, 2.75  # two M3 clamp screws, heads on the +y side
    for z in (-screw_z, screw_z):
        solid += cylinder("y", (screw_x, 0, z), head_r, 7.0, 10.0)
    sub = {
        "front_hole": pose_mm(x_end, 0, 0, PI / 2, 0, PI),
        "back_hole": pose_mm(-half, 0, 0, -PI / 2, 0, 0),
        "back_tip": pose_mm(-half, 0, 0, PI / 2, 0, PI),
        "screw_head_1": pose_mm(screw_x, 10.0, -screw_z, 0, 0, -PI / 2),
        "screw_head_2": pose_mm(screw_x, 10.0, screw_z, 0, 0, -PI / 2),
    }
    return _part(solid, numbered("grasp", _ring_about_x(-half, yaw=PI)), sub)


def build_idler_pulley() -> dict:
    """Wide round-belt idler, 12 wide on x in [0, 12], outer radius 16, with its 606 bearing (bore 6)."""
    width, r_out = 12.0, 16.0
    # inner profile: bearing seat r 9.45, retaining lip r 6, bearing bore r 3, shoulder r 8
    inner = [(width, 8.0), (9.0, 8.0), (9.0, 3.0), (3.0, 3.0), (3.0, 6.0), (2.0, 6.0), (2.0, 9.45),
             (0.0, 9.45)]
    outer = [(0.0, r_out)] + round_belt_groove(width / 2, r_out) + [(width, r_out)]
    solid = revolve_x(inner + outer)
    sub = {"center": pose_mm(0, 0, 0, -PI / 2, 0, 0), "screw_head": pose_mm(0, r_out, 0, -PI / 2, 0, -PI / 2)}
    return _part(solid, numbered("grasp", _ring_about_x(0.0, yaw=PI)), sub)


# ---------------------------------------------------------------------------------- spacers, cap, pin
def _chamfered_ring(length: float, r_in: float, r_out: float, chamfer: float):
    """Tube x in [0, length] with both outer edges chamfered."""
    c = chamfer
    return revolve_x([(0, r_in), (length, r_in), (length, r_out - c), (length - c, r_out), (c, r_out),
                      (0, r_out - c)])


def build_bearing_spacer() -> dict:
    """Inner-ring spacer 10 x 17 x 4 on x in [0, 4]."""
    length = 4.0
    solid = _chamfered_ring(length, 5.0, 8.5, 0.4)
    sub = {"center": pose_mm(length / 2, 0, 0, -PI / 2, 0, 0)}
    return _part(solid, numbered("grasp", _ring_about_x(length)), sub)


def build_idler_spacer() -> dict:
    """Inner-ring spacer 6 x 9 x 9.5 on x in [0, 9.5]."""
    length = 9.5
    solid = _chamfered_ring(length, 3.0, 4.5, 0.3)
    grasps = numbered("grasp", _ring_about_x(length) + _ring_along_x(length / 2))
    return _part(solid, grasps, {"center": pose_mm(length / 2, 0, 0, -PI / 2, 0, 0)})


def build_end_cap() -> dict:
    """Shaft end cap, outer radius 7, 5 thick on x in [0, 5]: screw hole r 2.2, counterbore r 5 x 2."""
    length, r_out, r_hole, r_cbore, cbore_depth = 5.0, 7.0, 2.2, 5.0, 2.0
    x_cb = length - cbore_depth
    solid = revolve_x([(0, r_hole), (0, r_out - 0.5), (0.5, r_out), (length - 0.3, r_out),
                       (length, r_out - 0.3), (length, r_cbore), (x_cb, r_cbore), (x_cb, r_hole)])
    grasps = numbered("grasp", _ring_about_x(length - 1.0) + _ring_about_x(0.0, yaw=PI))
    sub = {"inner_surface": pose_mm(x_cb - 1.0, 0, 0, -PI / 2, 0, 0),
           "screw_hole": pose_mm(0, 0, 0, PI / 2, 0, PI)}
    return _part(solid, grasps, sub)


def build_idler_pin() -> dict:
    """Shoulder screw for the idler: head r 4.5 on x in [-2, 0] with a 3 mm hex socket, shank r 3 to x = 30."""
    head, r_head, length, r_shank, chamfer = 2.0, 4.5, 30.0, 3.0, 0.5
    solid = revolve_x([(-head, 0), (-head, r_head), (0, r_head), (0, r_shank), (length - chamfer, r_shank),
                       (length, r_shank - chamfer), (length, 0)])
    solid -= cylinder("x", (0, 0, 0), 1.5 / np.cos(np.pi / 6), -head - 1, -head + 1.5, segments=6)
    sub = {"screw_tip": pose_mm(length, 0, 0, -PI / 2, 0, 0),
           "screw_inserted": pose_mm(0, 0, 0, -PI / 2, 0, 0),
           "screw_head": pose_mm(-head, 0, 0, -PI / 2, 0, 0)}
    return _part(solid, numbered("grasp", _ring_along_x(length / 2)), sub)


def build_shaft() -> dict:
    """Drive shaft D10 x 75 on x in [0, 75]: M4 tapped hole at x = 0, 1 mm deep flat (D cut) on x > 55."""
    length, r, c, r_tap, tap_depth = 75.0, 5.0, 0.5, 1.6, 11.0
    flat_start, flat_y = 55.0, 4.0
    solid = revolve_x([(0, r_tap), (0, r - c), (c, r), (length - c, r), (length, r - c), (length, 0),
                       (tap_depth + r_tap, 0), (tap_depth, r_tap)])
    solid -= box((flat_start, flat_y, -r - 1), (length + 1, r + 1, r + 1))
    sub = {"screw_hole": pose_mm(0, 0, 0), "front_tip": pose_mm(length, 0, 0, -PI / 2, 0, 0),
           "inserted": pose_mm(26.0, 0, 0, PI / 2, 0, PI), "back_tip": pose_mm(0, 0, 0, PI / 2, 0, PI)}
    return _part(solid, numbered("grasp", _ring_along_x(60.0)), sub)


# -------------------------------------------------------------------------------------------- bearing
def build_bearing() -> dict:
    """Housing with two 6200ZZ bearings (10 x 30 x 9): tube r 18 on x in [-30, -8], flange r 27 on [-8, 0]."""
    x_back, x_flange, r_tube, r_flange, r_bore = -30.0, -8.0, 18.0, 27.0, 15.0
    housing = revolve_x([(x_back, r_bore), (-18.5, r_bore), (-18.5, 12.0), (-11.5, 12.0), (-11.5, r_bore),
                         (0, r_bore), (0, r_flange), (x_flange, r_flange), (x_flange, r_tube),
                         (x_back, r_tube)], segments=64)
    screw = 22.0  # four M4 counterbored holes in the flange
    for y, z in ((0, -screw), (0, screw), (screw, 0), (-screw, 0)):
        housing -= cylinder("x", (0, y, z), 2.25, x_flange - 1, 1.0)
        housing -= cylinder("x", (0, y, z), 4.0, -4.0, 1.0)
    solid = housing
    r_fit = r_bore + 0.05  # outer rings overlap the bore slightly so the union fuses into one solid
    for x0 in (-27.5, -11.5):  # the two bearings, modelled as solid rings r 5..15
        solid += revolve_x([(x0, 5.0), (x0 + 9.0, 5.0), (x0 + 9.0, r_fit), (x0, r_fit)], segments=64)
    sub = {"front_hole": pose_mm(0, 0, 0, PI / 2, 0, PI), "back_hole": pose_mm(x_back, 0, 0, -PI / 2, 0, 0),
           "back_tip": pose_mm(x_back, 0, 0, PI / 2, 0, PI), "inserted": pose_mm(x_flange, 0, 0, PI / 2, 0, PI)}
    for i, (y, z) in enumerate(((0, -screw), (0, screw), (screw, 0), (-screw, 0))):
        sub[f"screw_hole_{i + 1}"] = pose_mm(0, y, z, PI / 2, 0, PI)
    return _part(solid, numbered("grasp", _ring_about_x(-10.0)), sub)


# ---------------------------------------------------------------------------------------------- motor
MOTOR_AXIS_X = 19.925  # the CAD frame has the gearbox axis at (19.925, 0) mm, parallel to z
MOTOR_SHAFT_OFFSET_Y = -7.0  # output shaft axis offset from the gearbox axis


def build_motor() -> dict:
    """37D gear motor: can r 17.4 (z -34.8..-4.1), gearbox r 18.4 (to z 19.9), offset boss and D shaft."""
    ax, sy = MOTOR_AXIS_X, MOTOR_SHAFT_OFFSET_Y
    z_can0, z_gear0, z_gear1, z_boss1, z_tip = -34.8, -4.1, 19.9, 25.9, 41.925
    solid = cylinder("z", (ax, 0, 0), 17.4, -33.5, z_gear0 + 0.01)
    solid += cylinder("z", (ax, 0, 0), 17.4, z_can0, -33.49) - cylinder("z", (ax, 0, 0), 16.7, z_can0 - 1, -33.4)
    solid += cylinder("z", (ax, 0, 0), 3.9, -36.2, -33.4)  # rear bearing boss
    for dx, dy in ((-9.2, -6.45), (9.2, 6.45)):  # terminal tabs
        solid += box((ax + dx - 0.55, dy - 0.55, -39.775), (ax + dx + 0.55, dy + 0.55, -34.0))
    gearbox = cylinder("z", (ax, 0, 0), 18.4, z_gear0, z_gear1)
    for a in np.radians(np.arange(0.0, 360.0, 60.0)):  # six M2.5 mounting holes, 6.5 deep
        gearbox -= cylinder("z", (ax + 15.5 * np.cos(a), 15.5 * np.sin(a), 0), 1.25, z_gear1 - 6.5, z_gear1 + 1)
    solid += gearbox
    solid += cylinder("z", (ax, sy, 0), 6.0, z_gear1 - 0.01, z_boss1)
    shaft = cylinder("z", (ax, sy, 0), 3.0, z_boss1 - 0.01, z_tip, segments=24)
    solid += shaft - box((ax - 4, sy + 2.4, z_boss1 + 1.0), (ax + 4, sy + 4, z_tip + 1))  # D flat
    sub = {"center": pose_mm(ax, 0, 0, -PI / 2, -PI / 2, 0),
           "tip": pose_mm(ax, sy, z_tip, -PI / 2, -PI / 2, 0),
           "inserted_02": pose_mm(ax, sy, 21.0, -PI / 2, -PI / 2, 0)}
    grasps = numbered("grasp", [pose_mm(ax, 0, 0, 0, 0, yaw) for yaw in steps(12)])
    out = _part(solid, grasps, sub)
    out["symmetric_x"] = False
    return out
