"""The ``uamp`` command line: one sub-command per module in :mod:`uamp_drake.commands`."""

from __future__ import annotations

import argparse
import sys

from uamp_drake import commands
from uamp_drake._discovery import register_submodules, submodule_names


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``uamp`` parser; ``only`` registers just that sub-command (faster start, same parsing)."""
    parser = argparse.ArgumentParser(
        prog="uamp",
        description="Uncertainty-aware manipulation planning on Drake (von Drigalski et al., RA-L 2022).",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    register_submodules(commands, subparsers, only)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    first = argv[0] if argv else None  # the sub-command, when it comes first (it must precede its options)
    parser = build_parser(first if first in submodule_names(commands) else None)
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
