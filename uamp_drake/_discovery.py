"""Discovery of sub-command modules, so each command lives in its own module."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
from types import ModuleType


def submodule_names(package: ModuleType) -> list[str]:
    """Public module names of ``package``, in name order."""
    return sorted(i.name for i in pkgutil.iter_modules(package.__path__) if not i.name.startswith("_"))


def register_submodules(package: ModuleType, subparsers: argparse._SubParsersAction, only: str | None = None) -> None:
    """Call ``register(subparsers)`` of every public module in ``package``, in name order.

    ``only`` names the one module to register (the command being run), so a command does not import the others.
    """
    for name in submodule_names(package):
        if only is not None and name != only:
            continue
        module = importlib.import_module(f"{package.__name__}.{name}")
        module.register(subparsers)
