"""Where uamp-drake finds the data it ships and where it writes the files it generates.

* Shipped data: the repository's top-level ``models/`` folder (robot, gripper and table models, ``package.xml`` of
  the ``uamp_models`` package) is installed as the package ``uamp_drake.models`` (``pyproject.toml`` maps it), so
  :data:`MODELS_DIR` is the checkout's ``models/`` in an editable install and ``site-packages/uamp_drake/models``
  in a wheel install.
* Generated data (part models exported for Drake): the user cache :func:`cache_dir`, never the installed package.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path


def _models_dir() -> Path:
    """The installed ``uamp_drake.models`` package folder as a file-system path (Drake parses files by path)."""
    return Path(str(files("uamp_drake.models")))


#: The robot, gripper and table models (``package://uamp_models/...``).
MODELS_DIR: Path = _models_dir()


def cache_dir() -> Path:
    """The user-writable folder for generated files: ``$UAMP_CACHE_DIR``, else ``$XDG_CACHE_HOME/uamp_drake``,
    else ``~/.cache/uamp_drake`` (read at each call, so a test or a CI job can redirect it)."""
    explicit = os.environ.get("UAMP_CACHE_DIR")
    if explicit:
        return Path(explicit)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "uamp_drake"
