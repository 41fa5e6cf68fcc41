"""``uamp simulate plan``: plans for a built-in part, executes the plan once, prints predicted vs simulated poses."""

from __future__ import annotations

import re

from uamp_drake.cli import build_parser, main


def test_simulate_has_discovered_sub_commands() -> None:
    args = build_parser().parse_args(["simulate", "plan", "--part", "shaft", "--seed", "3"])
    assert args.simulation == "plan" and args.part == "shaft" and args.seed == 3 and args.record is None


def test_simulate_plan_prints_predicted_and_simulated_pose_per_step(capsys) -> None:
    code = main(["simulate", "plan", "--part", "panel_bearing", "--depth", "1", "--seed", "0"])
    out = capsys.readouterr().out
    assert re.search(r"^panel_bearing: plan grasp\(", out, re.M), out
    for row in ("planner", "estimator", "simulated"):
        assert re.search(rf"^\s+{row}\s+\(", out, re.M), (row, out)
    completed = "completed True" in out
    assert code == (0 if completed else 1), out


def test_simulate_plan_rejects_unknown_part(capsys) -> None:
    assert main(["simulate", "plan", "--part", "no_such_part"]) == 2
    assert "unknown part" in capsys.readouterr().err
