"""Own parts from the command line (--mesh, --units, --grasps) and the package data an install carries."""

from __future__ import annotations

import argparse
import fnmatch
import json
import shutil
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from uamp_drake.cli import main
from uamp_drake.data_paths import MODELS_DIR, cache_dir
from uamp_drake.grasp_candidates import grasp_candidates
from uamp_drake.part import PartError
from uamp_drake.part_options import add_part_arguments, part_from_args, with_grasp_set
from uamp_drake.parts import get_part

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bracket_stl(tmp_path_factory) -> Path:
    base = trimesh.creation.box((60.0, 40.0, 5.0))
    base.apply_translation((30.0, 20.0, 2.5))
    wall = trimesh.creation.box((5.0, 40.0, 40.0))
    wall.apply_translation((2.5, 20.0, 20.0))
    path = tmp_path_factory.mktemp("mesh") / "bracket.stl"
    trimesh.boolean.union([base, wall]).export(path)
    return path


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_part_arguments(parser)
    return parser.parse_args(argv)


def test_parts_lists_an_own_mesh_with_its_automatic_grasps(bracket_stl, capsys):
    assert main(["parts", "--mesh", str(bracket_stl), "--units", "mm", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    part = part_from_args(_args("--mesh", str(bracket_stl), "--units", "mm"), get_part)
    assert row["name"] == "bracket"
    np.testing.assert_allclose(row["extents_m"], [0.06, 0.04, 0.04], atol=1e-12)
    assert row["n_grasps"] == len(grasp_candidates(part)) > 0


@pytest.mark.parametrize(("argv", "message"), [
    (["--units", "mm"], "apply to --mesh only"),
    (["--mesh", "x.stl"], "never guessed"),
    (["--mesh", "x.stl", "--units", "mm", "--part", "shaft"], "exclusive"),
])
def test_inconsistent_part_options_are_rejected(argv, message):
    with pytest.raises(PartError, match=message):
        part_from_args(_args(*argv), get_part)


def test_wrong_units_and_missing_file_are_named(bracket_stl, capsys):
    assert main(["parts", "--mesh", str(bracket_stl), "--units", "m"]) == 2
    assert "units='mm'" in capsys.readouterr().err
    assert main(["parts", "--mesh", str(bracket_stl.with_name("missing.stl")), "--units", "mm"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_grasp_sets(bracket_stl):
    own = part_from_args(_args("--mesh", str(bracket_stl), "--units", "mm"), get_part)
    assert own.grasps and all(name.startswith("auto_") for name in own.grasps)
    with pytest.raises(PartError, match="no grasp metadata"):
        part_from_args(_args("--mesh", str(bracket_stl), "--units", "mm", "--grasps", "metadata"), get_part)
    builtin = get_part("panel_bearing")
    metadata = dict(builtin.grasps)
    both = with_grasp_set(builtin, "both")
    assert list(both.grasps)[: len(metadata)] == list(metadata)
    assert len(both.grasps) > len(metadata)
    assert with_grasp_set(builtin, None) is builtin  # metadata by default
    assert builtin.grasps == metadata  # the cached built-in part is not modified


def test_models_are_package_data():
    """Every model file is shipped by pyproject's package-data (a wheel install has no checkout)."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"]["uamp_drake.models"] == "models"
    patterns = config["package-data"]
    assert MODELS_DIR.resolve() == (ROOT / "models").resolve()
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs the git checkout (its tracked model files)")
    tracked = subprocess.run(["git", "ls-files", "models"], cwd=ROOT, capture_output=True, text=True, check=True)
    files = [Path(line) for line in tracked.stdout.split() if not line.endswith(".py")]
    assert files
    for path in files:
        rel = path.relative_to("models")
        package = ".".join(("uamp_drake", "models", *rel.parts[:-1]))
        assert package in config["packages"], f"{package} is not installed"
        assert any(fnmatch.fnmatch(rel.name, p) for p in patterns.get(package, [])), f"{rel} is not shipped"


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("UAMP_CACHE_DIR", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    monkeypatch.delenv("UAMP_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "uamp_drake"
