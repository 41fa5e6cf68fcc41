"""``uamp bench actions``: the issue-3 target per mesh and the command's output."""

from __future__ import annotations

import json
import re

import pytest

from uamp_drake.benchmarks.actions import CPP_MS, comparison, cpu_name, target_ms
from uamp_drake.cli import main


@pytest.mark.parametrize(
    "action, vertices, cpp_ms",
    [("place", 174, 2.9), ("place", 4934, 42.0), ("grasp", 174, 4.4), ("grasp", 4934, 83.0), ("push", 180, 3.1),
     ("push", 4934, 69.0)],
)
def test_target_is_a_fifth_of_the_issue_figures_at_their_meshes(action, vertices, cpp_ms):
    assert target_ms(action, vertices) == pytest.approx(cpp_ms / 5, rel=1e-12)


def test_target_interpolates_in_the_vertex_count_and_clamps_outside():
    (v0, t0), (v1, t1) = CPP_MS["grasp"]
    assert target_ms("grasp", (v0 + v1) / 2) == pytest.approx((t0 + t1) / 10, rel=1e-12)
    assert target_ms("grasp", 10) == target_ms("grasp", v0)
    assert target_ms("grasp", 10 * v1) == target_ms("grasp", v1)
    with pytest.raises(ValueError, match="no target for action 'touch'"):
        target_ms("touch", 100)


def test_cpu_name_gives_the_model_its_family_numbers_and_clock(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("cpu family\t: 26\nmodel\t\t: 2\nmodel name\t: AMD EPYC\ncpu MHz\t\t: 2596.124\n")
    assert cpu_name(cpuinfo) == "AMD EPYC (family 26, model 2) at 2596 MHz"
    cpuinfo.write_text("model name\t: Some CPU\n")
    assert cpu_name(cpuinfo) == "Some CPU"
    assert cpu_name(tmp_path / "missing")  # falls back to platform.processor() or "unknown CPU"


def test_bench_actions_json_for_one_part(capsys):
    assert main(["bench", "actions", "--parts", "shaft", "--repeats", "1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert list(rows) == ["shaft"]
    row = rows["shaft"]
    for action in CPP_MS:
        assert row[f"{action}_ms"] > 0 and row[f"{action}_linear_ms"] > 0
        assert 0.0 <= row[f"{action}_failed"] <= 1.0
        assert row[f"{action}_target_ms"] == target_ms(action, row["vertices"])


def test_bench_actions_table_counts_the_updates_within_the_target(capsys):
    assert main(["bench", "actions", "--parts", "idler_pin", "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    assert "batch kernels on" in out and "idler_pin" in out
    assert "of 3 particle-mode updates within the target" in out


def test_bench_actions_rejects_an_unknown_part(capsys):
    assert main(["bench", "actions", "--parts", "nope"]) == 2
    assert re.fullmatch(r"uamp: error: unknown part\(s\) nope; known: .*\n", capsys.readouterr().err)


def test_comparison_reports_the_geometric_mean_ratio_and_the_outliers():
    reference = {"a": {"place_ms": 1.0, "grasp_ms": 2.0}, "b": {"place_ms": 4.0, "grasp_ms": 1.0}}
    results = {"a": {"place_ms": 2.0, "grasp_ms": 2.0}, "b": {"place_ms": 2.0, "grasp_ms": 1.05},
               "c": {"place_ms": 1.0, "grasp_ms": 1.0}}
    place, grasp = comparison(results, reference)
    assert place.startswith("place: time / reference, geometric mean 1.000 over 2 cells")
    assert "> 1.1: a 2.00;" in place and "< 1/1.1: b 0.50" in place
    assert "geometric mean 1.025 over 2 cells" in grasp and "> 1.1: none; < 1/1.1: none" in grasp
    assert comparison(results, {"x": {"push_ms": 1.0}}) == ["no cell in common with the reference"]


def test_bench_actions_runs_and_compare(tmp_path, capsys):
    assert main(["bench", "actions", "--parts", "idler_pin", "--repeats", "1", "--runs", "2", "--json"]) == 0
    saved = tmp_path / "ref.json"
    saved.write_text(capsys.readouterr().out)
    assert main(["bench", "actions", "--parts", "idler_pin", "--repeats", "1", "--compare", str(saved)]) == 0
    out = capsys.readouterr().out
    assert f"against {saved}:" in out and "push: time / reference, geometric mean" in out
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    capsys.readouterr()
    assert main(["bench", "actions", "--parts", "idler_pin", "--compare", str(bad)]) == 2
    assert "not the output of `uamp bench actions --json`" in capsys.readouterr().err
    assert main(["bench", "actions", "--parts", "idler_pin", "--runs", "0"]) == 2
    assert "argument --runs: must be >= 1, got 0" in capsys.readouterr().err
