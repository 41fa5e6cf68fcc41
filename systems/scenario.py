"""Station scenario: a dataclass tree loaded from YAML (in the style of Drake's hardware-station scenarios).

(No ``from __future__ import annotations`` here: Drake's typed YAML loader needs real type objects.)

Example YAML::

    time_step: 0.002
    part: {name: panel_bearing, xyzrpy: [0.45, 0.0, 0.0, 0, 0, 0], contact: {mu: 0.5}}
    arm_kp: [4000, 4000, 3000, 800, 800, 400]

Poses are ``[x, y, z, roll, pitch, yaw]`` in metres and radians, ``Trans(x,y,z) Rz(yaw) Ry(pitch) Rx(roll)``.
"""


import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed
from uamp_drake.systems.models import Q_HOME

from uamp_drake.errors import UampError


class ScenarioError(UampError):
    """A scenario value is invalid."""


@dataclass
class ContactSpec:
    """Hydroelastic contact parameters of one body (Pa, m, s/m, friction coefficient)."""

    hydroelastic_modulus: float | None = None  # None: rigid hydroelastic
    resolution_hint: float = 0.01
    dissipation: float = 5.0
    mu: float = 1.0


@dataclass
class PartSpec:
    """The manipulated part: a built-in part by ``name`` or a mesh file (``mesh_file`` + ``units``)."""

    name: str = ""
    mesh_file: str = ""
    units: str = "m"
    xyzrpy: list[float] = field(default_factory=lambda: [0.45, 0.0, 0.0, 0.0, 0.0, 0.0])
    density: float = 2700.0  # kg/m^3 (aluminium), used when the part gives no mass
    drop_to_table: bool = True  # shift z so that the lowest vertex rests on the table (z = 0)
    contact: ContactSpec = field(
        default_factory=lambda: ContactSpec(hydroelastic_modulus=None, resolution_hint=0.005, mu=0.5)
    )


@dataclass
class Scenario:
    """Everything the station builder needs."""

    time_step: float = 0.002
    contact_model: str = "hydroelastic_with_fallback"
    discrete_contact_approximation: str = "sap"
    robot_base_xyzrpy: list[float] = field(default_factory=lambda: [0.0] * 6)
    table_xyzrpy: list[float] = field(default_factory=lambda: [0.35, 0.0, 0.0, 0.0, 0.0, 0.0])
    q0: list[float] = field(default_factory=lambda: [float(v) for v in Q_HOME])
    finger_q0: float = 0.04
    arm_kp: list[float] = field(default_factory=lambda: [4000.0, 4000.0, 3000.0, 800.0, 800.0, 400.0])
    arm_kd: list[float] = field(default_factory=list)  # empty: kd = 3 sqrt(kp)
    finger_kp: float = 3000.0  # N/m; stiffer finger PD made SAP slow with a held part (RTF 0.9 at 1e4)
    finger_kd: float = 30.0
    # Pads 1e7 Pa (hard rubber): at 1e6 Pa a 10 mm shaft sank 1.3 mm into each pad, sat up to 65 mrad skewed
    # between them (the grasp model assumes the pads align it) and, held 25 mm off its CoG, pivoted out (3 % of
    # the shaft's grasps missed); the plates' flat faces did not notice.
    pads: ContactSpec = field(
        default_factory=lambda: ContactSpec(hydroelastic_modulus=1e7, resolution_hint=0.01, mu=1.0)
    )
    table: ContactSpec = field(
        default_factory=lambda: ContactSpec(hydroelastic_modulus=1e7, resolution_hint=0.05, mu=1.0)
    )
    part: PartSpec | None = None
    camera: bool = False  # add a wrist RGB-D camera (VTK renderer) for the Look action

    def validate(self) -> "Scenario":
        """Check ranges and shapes; return ``self``. Raises `ScenarioError`."""
        for name, value in _numbers(self):
            if not math.isfinite(value):
                raise ScenarioError(f"{name} must be a finite number, got {value}")
        if not self.time_step > 0:
            raise ScenarioError(f"time_step must be > 0 (discrete plant for SAP and PD), got {self.time_step}")
        for name in ("robot_base_xyzrpy", "table_xyzrpy"):
            if len(getattr(self, name)) != 6:
                raise ScenarioError(f"{name} needs 6 numbers [x y z roll pitch yaw]")
        for name in ("q0", "arm_kp"):
            if len(getattr(self, name)) != 6:
                raise ScenarioError(f"{name} needs 6 numbers (one per UR5e joint)")
        if self.arm_kd and len(self.arm_kd) != 6:
            raise ScenarioError("arm_kd needs 6 numbers or none")
        if min(self.arm_kp) < 0 or (self.arm_kd and min(self.arm_kd) < 0):
            raise ScenarioError("PD gains must be non-negative")
        if self.part is not None:
            if bool(self.part.name) == bool(self.part.mesh_file):
                raise ScenarioError("part needs exactly one of 'name' and 'mesh_file'")
            if self.part.units not in ("m", "mm"):
                raise ScenarioError(f"part.units must be 'm' or 'mm', got {self.part.units!r}")
            if len(self.part.xyzrpy) != 6:
                raise ScenarioError("part.xyzrpy needs 6 numbers [x y z roll pitch yaw]")
        return self


def _numbers(spec, prefix: str = ""):
    """``(dotted name, value)`` of every number in a scenario dataclass tree (list entries included)."""
    for f in dataclasses.fields(spec):
        value = getattr(spec, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            yield from _numbers(value, f"{name}.")
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            yield name, float(value)
        elif isinstance(value, list):
            yield from ((f"{name}[{i}]", float(v)) for i, v in enumerate(value) if isinstance(v, (int, float)))


def load_scenario(source: str | Path) -> Scenario:
    """Load a `Scenario` from a YAML file path or a YAML string; unknown keys are an error."""
    text = Path(source).read_text() if isinstance(source, Path) or str(source).endswith(".yaml") else source
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as err:
        raise ScenarioError(f"a scenario is not valid YAML ({' '.join(str(err).split())}); fix the file") from err
    if not isinstance(data, dict):
        raise ScenarioError(f"a scenario YAML must be a mapping (time_step: ..., part: {{...}}), got "
                            f"{type(data).__name__}")
    part = data.pop("part", None)
    if part is not None and not isinstance(part, dict):
        raise ScenarioError(f"scenario 'part' must be a mapping (name: ..., xyzrpy: [...]), got {type(part).__name__}")
    try:
        scenario = yaml_load_typed(schema=Scenario, data=yaml.safe_dump(data))
        if part is not None:  # Optional[dataclass] fields need their own typed load
            scenario.part = yaml_load_typed(schema=PartSpec, data=yaml.safe_dump(part))
    except (RuntimeError, KeyError, TypeError, ValueError) as err:
        raise ScenarioError(f"invalid scenario YAML: {err}") from err
    return scenario.validate()


def replace(scenario: Scenario, **changes) -> Scenario:
    """A validated copy of ``scenario`` with ``changes`` applied."""
    return dataclasses.replace(scenario, **changes).validate()
