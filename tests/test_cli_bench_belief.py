"""The ``uamp`` dispatcher and ``uamp bench belief``."""

from __future__ import annotations

import json

from uamp_drake.cli import build_parser, main


def test_bench_belief_prints_json_figures(capsys):
    assert main(["bench", "belief", "--batch", "50", "--particles", "20", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert set(figures) == {"exp_50_ms", "log_50_ms", "adjoint_50_ms", "fit_20_ms", "sample_20_ms"}
    assert all(value > 0 for value in figures.values())


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "usage: uamp" in capsys.readouterr().out
    assert "bench" in build_parser().format_help()
