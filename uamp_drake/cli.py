"""The ``uamp`` command line: one sub-command per module in :mod:`uamp_drake.commands`."""

from __future__ import annotations

import argparse
import sys

from uamp_drake import commands
from uamp_drake._discovery import register_submodules


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uamp",
        description="Uncertainty-aware manipulation planning on Drake (von Drigalski et al., RA-L 2022).",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    register_submodules(commands, subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
