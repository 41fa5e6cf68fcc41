"""``uamp simulate <what>``: closed-loop Drake simulations.

Each module in :mod:`uamp_drake.simulations` (not starting with ``_``) defines ``register(subparsers)`` and adds its
own sub-command there with ``set_defaults(func=...)``, exactly like the top-level commands: ``plan`` lives in
``simulations/plan.py``; experiments add e.g. ``simulations/bearing_plate.py`` and ``simulations/pick_place.py``.
"""

from __future__ import annotations

import argparse

from uamp_drake import simulations
from uamp_drake._discovery import register_submodules


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("simulate", help="run closed-loop Drake simulations (plan execution, experiments)")
    inner = parser.add_subparsers(dest="simulation", metavar="SIMULATION", required=True)
    register_submodules(simulations, inner)
