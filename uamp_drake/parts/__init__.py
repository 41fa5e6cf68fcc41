"""The 13 parts of the WRS2020 belt-drive assembly (paper Table I), modelled parametrically.

Each part is built by our own code from nominal dimensions (trimesh/manifold3d solids) in the same object
frame as the real CAD in ``shared/wrs2020`` (origin, axes and symmetry axis match; the comparison is a
test). Grasps (``X_OG``) and subframes (``X_OF``) carry the names of the WRS metadata.

>>> from uamp_drake.parts import PART_NAMES, get_part
>>> get_part("panel_bearing").subframes["bottom_screw_hole_1"]  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from pathlib import Path

from uamp_drake.part import DEFAULT_DENSITY, WRS_PART_NAMES, Part, PartError
from uamp_drake.parts import plates, round_parts
from uamp_drake.parts.export import default_export_dir, export_part_models

__all__ = ["PART_NAMES", "default_export_dir", "ensure_part_models", "export_part_models", "get_part"]

#: Part names in Table I column order.
PART_NAMES: tuple[str, ...] = WRS_PART_NAMES

_BUILDERS: dict[str, Callable[[], dict]] = {
    "base": plates.build_base,
    "panel_motor": plates.build_panel_motor,
    "panel_bearing": plates.build_panel_bearing,
    "motor": round_parts.build_motor,
    "motor_pulley": round_parts.build_motor_pulley,
    "bearing": round_parts.build_bearing,
    "shaft": round_parts.build_shaft,
    "end_cap": round_parts.build_end_cap,
    "bearing_spacer": round_parts.build_bearing_spacer,
    "output_pulley": round_parts.build_output_pulley,
    "idler_spacer": round_parts.build_idler_spacer,
    "idler_pulley": round_parts.build_idler_pulley,
    "idler_pin": round_parts.build_idler_pin,
}
assert tuple(_BUILDERS) == PART_NAMES

#: Densities (kg/m^3): steel for the shaft, pin, spacers, end cap and the bearing unit; an aluminium-like
#: default elsewhere (the gear motor is mostly steel and copper but hollow: ~7850 would overstate it).
DENSITIES: dict[str, float] = {n: DEFAULT_DENSITY for n in PART_NAMES} | {
    "shaft": 7850.0, "idler_pin": 7850.0, "bearing_spacer": 7850.0, "idler_spacer": 7850.0,
    "end_cap": 7850.0, "bearing": 7850.0, "motor": 3500.0,
}


@cache
def get_part(name: str) -> Part:
    """The built-in part ``name`` (cached; parts are treated as immutable)."""
    if name not in _BUILDERS:
        raise PartError(f"unknown part {name!r}; valid names: {', '.join(PART_NAMES)}")
    spec = _BUILDERS[name]()
    return Part.from_mesh(spec["mesh"], units="m", name=name, grasps=spec["grasps"],
                          subframes=spec["subframes"], symmetric_x=spec["symmetric_x"],
                          density=DENSITIES[name])


def ensure_part_models(names: tuple[str, ...] | None = None, out_dir: str | Path | None = None) -> dict[str, Path]:
    """Generate the built-in parts' model files into ``out_dir`` (default `default_export_dir`, the user cache);
    deterministic, unchanged files are not rewritten."""
    out = default_export_dir() if out_dir is None else out_dir
    return {n: export_part_models(get_part(n), out) for n in (names or PART_NAMES)}
