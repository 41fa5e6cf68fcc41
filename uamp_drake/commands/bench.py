"""``uamp bench <name>``: timing benchmarks (speed targets live here, not in unit tests)."""

from __future__ import annotations

import argparse

from uamp_drake import benchmarks
from uamp_drake._discovery import register_submodules


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bench", help="print timing figures of the library")
    inner = parser.add_subparsers(dest="benchmark", metavar="BENCHMARK", required=True)
    register_submodules(benchmarks, inner)
