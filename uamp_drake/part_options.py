"""The part options shared by the commands: a built-in name (``--part``) or one's own mesh (``--mesh``), and the
grasp set (``--grasps``).

``--mesh FILE --units mm|m [--symmetric-x] [--name NAME]`` loads the mesh with `uamp_drake.part.Part.from_mesh`
(units are never guessed; a mesh that is not closed is repaired with a warning, or its hull's mass properties are
used, also with a warning). ``--grasps metadata|auto|both`` selects the part's metadata grasps, the automatic
candidates of `uamp_drake.grasp_candidates` or both; the default takes the metadata grasps when the part has any
and the automatic ones otherwise.
"""

from __future__ import annotations

import argparse
import copy

from uamp_drake.grasp_candidates import auto_grasps
from uamp_drake.part import Part, PartError

GRASP_SETS = ("metadata", "auto", "both")


def add_part_arguments(parser: argparse.ArgumentParser, *, default_part: str | None = "panel_bearing",
                       grasps: bool = True) -> None:
    """Register ``--mesh``, ``--units``, ``--symmetric-x``, ``--name``, ``--grasps`` (if ``grasps``) and, unless
    ``default_part`` is None, ``--part``."""
    if default_part is not None:
        parser.add_argument("--part", default=None,
                            help=f"built-in part name (default {default_part}; see `uamp parts`)")
    parser.add_argument("--mesh", metavar="FILE", default=None,
                        help="your own part: a closed mesh (STL/OBJ/PLY/OFF); needs --units")
    parser.add_argument("--units", choices=("mm", "m"), default=None,
                        help="units of the --mesh coordinates (required with --mesh; never guessed)")
    parser.add_argument("--symmetric-x", action="store_true",
                        help="the --mesh part is symmetric about its own x axis (rotations about x do not count)")
    parser.add_argument("--name", default=None, help="name of the --mesh part (default: the file name)")
    if grasps:
        parser.add_argument("--grasps", choices=GRASP_SETS, default=None,
                            help="grasps to plan with: the part's metadata, automatic candidates from the mesh, "
                                 "or both (default: metadata if the part has any, else auto)")
    parser.set_defaults(_default_part=default_part)


def part_argument_error(args: argparse.Namespace) -> str | None:
    """A message for inconsistent part options, or None."""
    if args.mesh is not None and getattr(args, "part", None) is not None:
        return "--part and --mesh are exclusive: give a built-in name or a mesh file"
    if args.mesh is not None and args.units is None:
        return "--mesh needs --units mm or --units m (mesh units are never guessed)"
    if args.mesh is None and (args.units is not None or args.symmetric_x or args.name is not None):
        return "--units, --symmetric-x and --name apply to --mesh only"
    return None


def part_from_args(args: argparse.Namespace, builtin) -> Part:
    """The part the options name: ``Part.from_mesh`` for ``--mesh``, else ``builtin(name)``, with the grasp set
    of ``--grasps`` (a copy; a cached built-in part is not modified).

    Raises
    ------
    PartError
        For inconsistent options, an unreadable or invalid mesh, or a part left without grasps.
    """
    message = part_argument_error(args)
    if message is not None:
        raise PartError(message)
    if args.mesh is not None:
        part = Part.from_mesh(args.mesh, units=args.units, name=args.name, symmetric_x=args.symmetric_x)
    else:
        part = builtin(args.part or args._default_part)
    return with_grasp_set(part, getattr(args, "grasps", None))


def with_grasp_set(part: Part, which: str | None) -> Part:
    """``part`` with its metadata grasps, automatic candidates, or both (``None``: metadata if any, else auto)."""
    which = which or ("metadata" if part.grasps else "auto")
    if which == "metadata":
        if not part.grasps:
            raise PartError(f"part {part.name!r} has no grasp metadata; use --grasps auto")
        return part
    auto = auto_grasps(part)
    if not auto:
        raise PartError(f"part {part.name!r}: no automatic grasp candidate (no pair of opposite faces within the "
                        "gripper opening with enough pad contact)")
    out = copy.copy(part)
    out.grasps = auto if which == "auto" else {**part.grasps, **auto}
    return out


def part_command_line(args: argparse.Namespace) -> str:
    """The part options of ``args`` as a command line fragment (for reports)."""
    if args.mesh is None:
        text = f"--part {args.part or args._default_part}"
    else:
        text = f"--mesh {args.mesh} --units {args.units}" + (" --symmetric-x" if args.symmetric_x else "")
        text += f" --name {args.name}" if args.name else ""
    grasps = getattr(args, "grasps", None)
    return text + (f" --grasps {grasps}" if grasps else "")
