"""Data package ``uamp_drake.models``: the offline robot, gripper and table models (URDF + ``package.xml``).

Installed from the repository's top-level ``models/`` folder (see ``pyproject.toml``); located at run time by
`uamp_drake.data_paths.MODELS_DIR`.
"""
