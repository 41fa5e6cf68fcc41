"""Discovery of sub-command modules, so each command lives in its own module."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
from types import ModuleType


def register_submodules(package: ModuleType, subparsers: argparse._SubParsersAction) -> None:
    """Call ``register(subparsers)`` of every public module in ``package``, in name order."""
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        module.register(subparsers)
