"""The README's "Your own part" example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import trimesh

README = Path(__file__).resolve().parents[1] / "README.md"


def test_own_part_example_runs(tmp_path, monkeypatch, capsys):
    box = trimesh.creation.box([40.0, 20.0, 60.0])  # millimetres, as the example declares
    box.apply_translation([20.0, 10.0, 30.0])
    box.export(tmp_path / "bracket.stl")
    monkeypatch.chdir(tmp_path)
    code = re.search(r"## Your own part\n\n```python\n(.*?)```", README.read_text(), re.S).group(1)
    exec(compile(code, str(README), "exec"), {})
    valid, failure_fraction, score, *_ = capsys.readouterr().out.split()
    assert valid == "True" and float(failure_fraction) == 0.0
    assert 0.0 < float(score) < 1.0
