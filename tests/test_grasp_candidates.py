"""Automatic grasp candidates (uamp_drake.grasp_candidates) on shapes with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from uamp_drake.grasp_candidates import (
    FINGER_LENGTH,
    PALM_HALF_Y,
    PALM_HALF_Z,
    auto_grasps,
    clipped_areas,
    grasp_candidates,
)
from uamp_drake.gripper import DEFAULT_GRIPPER, GripperModel
from uamp_drake.part import Part

BOX = (0.04, 0.03, 0.02)


@pytest.fixture(scope="module")
def box() -> Part:
    return Part(trimesh.creation.box(BOX), name="box")


@pytest.fixture(scope="module")
def cylinder() -> Part:
    return Part(trimesh.creation.cylinder(radius=0.01, height=0.04, sections=64), name="cylinder")


@pytest.fixture(scope="module")
def bracket() -> Part:
    """L-bracket: base plate 60 x 40 x 5 mm on z = 0, wall 5 mm thick and 40 mm high at x in [0, 5] mm."""
    base = trimesh.creation.box((0.06, 0.04, 0.005))
    base.apply_translation((0.03, 0.02, 0.0025))
    wall = trimesh.creation.box((0.005, 0.04, 0.04))
    wall.apply_translation((0.0025, 0.02, 0.02))
    return Part(trimesh.boolean.union([base, wall]), name="bracket")


def _axis(v: np.ndarray) -> int | None:
    """Index of the coordinate axis ``v`` is parallel to, or None."""
    k = int(np.argmax(np.abs(v)))
    return k if abs(abs(v[k]) - 1.0) < 1e-9 else None


def test_clipped_areas_exact():
    tri = np.array([[[0, 0], [2, 0], [0, 2]], [[0, 0], [0, 2], [2, 0]], [[5, 5], [6, 5], [5, 6]],
                    [[-1, -1], [3, -1], [-1, 3]], [[-0.5, 0], [1.5, 0], [-0.5, 2]]], float)
    got = clipped_areas(tri, np.array([0.0, 0.0]), np.array([1.0, 1.0]))
    # the last cuts the square along x + z = 1.5: the square minus a corner triangle of legs 0.5
    np.testing.assert_allclose(got, [1.0, 1.0, 0.0, 1.0, 1.0 - 0.5 * 0.5**2], atol=1e-12)


def test_box_axes_widths_centre_and_pad_areas(box):
    cands = grasp_candidates(box)
    assert cands
    closing_axes = set()
    for g in cands:
        R, p = g.X_OG[:3, :3], g.X_OG[:3, 3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        k = _axis(R[:, 1])
        assert k is not None, "a box is held across two opposite faces"
        closing_axes.add(k)
        assert g.width == pytest.approx(BOX[k], abs=1e-12)
        np.testing.assert_allclose(p, 0.0, atol=1e-12)  # the tip at the centre of the opposite faces
        ax, az = _axis(R[:, 0]), _axis(R[:, 2])
        if ax is not None:  # approach along a box axis: the pads cover half the face along it, 17 mm across
            expected = min(BOX[ax] / 2, FINGER_LENGTH) * min(DEFAULT_GRIPPER.pad_width, BOX[az])
            assert g.area_pos == pytest.approx(expected, rel=1e-9)
            assert g.area_neg == pytest.approx(expected, rel=1e-9)
    assert closing_axes == {0, 1, 2}
    scores = [g.score for g in cands]
    assert scores == sorted(scores, reverse=True)


def test_box_wider_than_the_opening_is_not_held_across_that_side():
    long_box = Part(trimesh.creation.box((0.1, 0.03, 0.02)), name="long_box")
    axes = {_axis(g.X_OG[:3, 1]) for g in grasp_candidates(long_box)}
    assert axes == {1, 2}
    narrow = GripperModel(max_opening=0.025)
    assert {_axis(g.X_OG[:3, 1]) for g in grasp_candidates(long_box, narrow)} == {2}


def test_approach_from_below_the_most_stable_rest_is_flagged(bracket):
    # The bracket rests most stably on its base (z = 0, CoG 9.9 mm high); fingers coming from below (x_G up)
    # would go through the table, fingers from above can clear it.
    cands = grasp_candidates(bracket)
    from_below = [g for g in cands if g.X_OG[2, 0] > 0.5]
    from_above = [g for g in cands if g.X_OG[2, 0] < -0.5]
    assert from_below and from_above
    assert not any(g.clear_on_most_stable for g in from_below)
    assert any(g.clear_on_most_stable for g in from_above)
    for g in from_above:  # clear iff the finger tips (x_G = 0, the tip height) stay 1 mm above the table
        half_open = 0.5 * g.width + DEFAULT_GRIPPER.pad_thickness
        corners = [g.X_OG[:3, 3] + g.X_OG[:3, 1] * sy * half_open + g.X_OG[:3, 2] * sz * DEFAULT_GRIPPER.half_width
                   for sy in (-1, 1) for sz in (-1, 1)]
        assert g.clear_on_most_stable == (min(c[2] for c in corners) >= 1e-3 - 1e-12)


def test_no_duplicates_under_the_finger_swap(box, bracket):
    flip = np.diag([1.0, -1.0, -1.0])
    for part in (box, bracket):
        cands = grasp_candidates(part)
        for i, a in enumerate(cands):
            for b in cands[i + 1:]:
                same_tip = np.linalg.norm(a.X_OG[:3, 3] - b.X_OG[:3, 3]) < 1e-6
                assert not (same_tip and np.allclose(a.X_OG[:3, :3] @ flip, b.X_OG[:3, :3], atol=1e-9))
                assert not (same_tip and np.allclose(a.X_OG[:3, :3], b.X_OG[:3, :3], atol=1e-9))


def test_cylinder_held_across_its_caps_or_its_axis(cylinder):
    cands = grasp_candidates(cylinder)
    kinds = set()
    for g in cands:
        y, p = g.X_OG[:3, 1], g.X_OG[:3, 3]
        if _axis(y) == 2:
            kinds.add("caps")
            assert g.width == pytest.approx(0.04, abs=1e-9)
        else:
            kinds.add("side")
            assert abs(y[2]) < 1e-6, "a side grasp closes perpendicular to the axis"
            # The closing line meets the cylinder axis within the contact strips: the faces within the angle
            # tolerance (10 degrees) of the pad normal span r sin(10 deg) either side of it.
            assert abs(p[0] * y[1] - p[1] * y[0]) <= 0.01 * np.sin(np.radians(10.0))
            assert abs(p @ y) < 1e-9  # and mid-way between the pads
            assert 2 * 0.01 * np.cos(np.pi / 64) - 1e-9 <= g.width <= 0.02 + 1e-9
    assert kinds == {"caps", "side"}


def test_bracket_wall_grasps(bracket):
    wall = [g for g in grasp_candidates(bracket)
            if _axis(g.X_OG[:3, 1]) == 0 and g.width == pytest.approx(0.005, abs=1e-9)]
    assert wall, "the wall is held across its 5 mm thickness"
    for g in wall:
        assert g.X_OG[0, 3] == pytest.approx(0.0025, abs=1e-9)
        assert g.X_OG[2, 3] > 0.005, "above the base plate"


@pytest.mark.parametrize("shape", ["bracket", "bar"])
def test_no_finger_or_palm_inside_the_part(shape, bracket):
    # bar: 150 mm long, so that approaching along its length would put the palm into it
    part = bracket if shape == "bracket" else Part(trimesh.creation.box((0.15, 0.03, 0.02)), name="bar")
    cands = grasp_candidates(part)
    assert cands
    surface, _ = trimesh.sample.sample_surface_even(part.mesh, 20000, seed=0)
    surface = np.concatenate([surface, part.vertices])
    tol = 1e-6
    for g in cands:
        x, y, z = ((surface - g.X_OG[:3, 3]) @ g.X_OG[:3, :3]).T
        along = (x >= -FINGER_LENGTH + tol) & (x <= -tol) & (np.abs(z) <= DEFAULT_GRIPPER.half_width - tol)
        half = 0.5 * g.width
        in_finger = along & (np.abs(y) > half + tol) & (np.abs(y) < half + DEFAULT_GRIPPER.pad_thickness)
        in_palm = (x < -FINGER_LENGTH - tol) & (np.abs(y) < PALM_HALF_Y) & (np.abs(z) < PALM_HALF_Z)
        assert not in_finger.any(), "a finger inside the part"
        assert not in_palm.any(), "the palm inside the part"
    if shape == "bar":
        assert not any(_axis(g.X_OG[:3, 0]) == 0 for g in cands), "no approach along the bar's length"


def test_auto_grasps_names_and_order(box):
    grasps = auto_grasps(box)
    cands = grasp_candidates(box)
    assert list(grasps) == [f"auto_{k}" for k in range(len(cands))]
    np.testing.assert_array_equal(grasps["auto_0"], cands[0].X_OG)


def test_sphere_has_no_flat_contact():
    sphere = Part(trimesh.creation.icosphere(subdivisions=3, radius=0.02), name="ball")
    assert grasp_candidates(sphere) == []
