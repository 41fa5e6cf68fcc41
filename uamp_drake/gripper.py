"""Flat-pad parallel gripper geometry (paper §III-C, §V; ALGORITHMS.md §4.1, §5.1, §10.2).

Frame G is the gripper tip frame of ``../shared/design/README.md`` (the o2ac ``*_gripper_tip_link``):
**x_G = approach axis** (out of the fingers, towards the part), **y_G = closing direction** (normal to the pads),
**z_G = along the pad width**. The pads are rectangles ``pad_width`` wide along z_G; each finger is
``pad_thickness`` thick along y_G.

Finger region along x_G: a point can touch the pads iff ``x_G <= reach`` (and ``x_G >= reach - pad_length``).
``reach`` is the reference's ``gripper_height``. Its released value, −8.1 mm, means that only material at least
8.1 mm *behind* the tip frame counts. The WRS grasp poses put the tip frame at the centre of the gripped
feature, so for thin or round parts (shaft, end cap, spacers, pins, pulleys: radius < 8.1 mm) nothing is
between the pads and every grasp fails with "The object cannot be grasped". For the same reason, a push cannot
touch a part lower than 8.1 mm (e.g. the 5 mm plate of the L-panels). The Table-I reproduction therefore uses
``reach = 0`` (the value in the o2ac history before the release), and so does our default: the pads reach
exactly to the tip frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class GripperModel:
    """Parallel gripper with two flat pads.

    Parameters
    ----------
    pad_width : float
        Pad width along z_G [m] (paper §V: 17 mm).
    pad_thickness : float
        Thickness of one finger along y_G [m] (paper §V: 6 mm). A closed gripper pushes with a face
        ``2 * pad_thickness`` wide along y_G.
    reach : float
        x_G coordinate of the pad tips [m]; points with ``x_G <= reach`` are between the pads. Default 0
        (the tip frame); the reference's released −0.0081 breaks small parts (module docstring).
    pad_length : float
        Length of the pads along −x_G from the tips [m]; ``inf`` (default) keeps the reference's one-sided
        region.
    max_opening : float
        Largest distance between the open pads [m]; a part wider than this along y_G cannot be grasped.
    physical_pad_length : float
        Length along −x_G from the tips of the Drake station's pads [m] (models/gripper: 17 × 6 × 30 mm pads).
        The checks of executed actions (`uamp_drake.feasibility`, the plan executor) use it; the action models
        use ``pad_length``.
    """

    pad_width: float = 0.017
    pad_thickness: float = 0.006
    reach: float = 0.0
    pad_length: float = math.inf
    max_opening: float = 0.085
    physical_pad_length: float = 0.03

    def __post_init__(self) -> None:
        for name in ("pad_width", "pad_thickness", "pad_length", "max_opening", "physical_pad_length"):
            value = getattr(self, name)
            if not (value > 0.0) or math.isnan(value):
                raise ValueError(f"GripperModel.{name} must be positive, got {value}")
            if name != "pad_length" and not math.isfinite(value):
                raise ValueError(f"GripperModel.{name} must be finite, got {value}")
        if not math.isfinite(self.reach):
            raise ValueError(f"GripperModel.reach must be finite, got {self.reach}")

    @property
    def half_width(self) -> float:
        """Half the pad width along z_G [m]."""
        return 0.5 * self.pad_width

    @property
    def x_min(self) -> float:
        """Lower bound of the finger region along x_G [m] (``-inf`` for unbounded pads)."""
        return self.reach - self.pad_length

    @classmethod
    def reference(cls) -> GripperModel:
        """The released reference parameters (gripper_height −8.1 mm, width 17.999 mm, thickness 6 mm)."""
        return cls(pad_width=0.017999, pad_thickness=0.006, reach=-0.0081)


#: The default gripper (frozen, so one instance serves every action that is given none).
DEFAULT_GRIPPER = GripperModel()
