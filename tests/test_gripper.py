"""GripperModel: defaults of the paper's gripper, validation, reference parameters."""

import math

import pytest

from uamp_drake.gripper import GripperModel


def test_defaults_are_the_papers_pads():
    g = GripperModel()
    assert g.pad_width == pytest.approx(0.017) and g.pad_thickness == pytest.approx(0.006)
    assert g.reach == 0.0 and g.half_width == pytest.approx(0.0085) and g.x_min == -math.inf


def test_reference_parameters():
    g = GripperModel.reference()
    assert g.reach == pytest.approx(-0.0081) and g.pad_width == pytest.approx(0.017999)


@pytest.mark.parametrize("field", ["pad_width", "pad_thickness", "max_opening", "pad_length", "physical_pad_length"])
def test_rejects_non_positive(field):
    with pytest.raises(ValueError, match=field):
        GripperModel(**{field: 0.0})


def test_rejects_non_finite_reach():
    with pytest.raises(ValueError, match="reach"):
        GripperModel(reach=math.nan)


def test_finite_pad_length_bounds_region():
    assert GripperModel(reach=0.001, pad_length=0.03).x_min == pytest.approx(-0.029)
