"""``uamp simulate plan``: plans for a built-in part, executes the plan once, prints predicted vs simulated poses."""

from __future__ import annotations

import re

import numpy as np
import pytest

from uamp_drake import candidates as cand
from uamp_drake import se3
from uamp_drake.cli import build_parser, main
from uamp_drake.feasibility import grasp_pads_clear, push_tips_part
from uamp_drake.parts import get_part
from uamp_drake.simulations.plan import (
    initial_belief,
    place_at,
    resting_pose,
)


def test_simulate_has_discovered_sub_commands() -> None:
    args = build_parser().parse_args(["simulate", "plan", "--part", "shaft", "--seed", "3"])
    assert args.simulation == "plan" and args.part == "shaft" and args.seed == 3 and args.record is None


def test_simulate_plan_prints_predicted_and_simulated_pose_per_step(capsys) -> None:
    code = main(["simulate", "plan", "--part", "panel_bearing", "--depth", "1", "--seed", "0"])
    out = capsys.readouterr().out
    assert re.search(r"^panel_bearing: plan grasp\(", out, re.M), out
    for row in ("planner", "estimator", "simulated"):
        assert re.search(rf"^\s+{row}\s+\(", out, re.M), (row, out)
    assert "completed True" in out and code == 0, out


def test_simulate_plan_places_the_shaft_at_a_target(capsys) -> None:
    code = main(["simulate", "plan", "--part", "shaft", "--seed", "0", "--place-at", "0.45", "0.12", "0.3"])
    out = capsys.readouterr().out
    assert code == 0 and "completed True" in out, out
    assert "place at target: ok" in out and "within 1 mm: True" in out, out


def test_resting_pose_lies_on_the_most_stable_face() -> None:
    part = get_part("panel_bearing")
    X = resting_pose(part)
    np.testing.assert_allclose(X[:3, :3], np.eye(3), atol=1e-9)  # the base plate down: lying flat
    assert float(np.min(part.vertices @ X[:3, :3].T[:, 2] + X[2, 3])) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose((X[:3, :3] @ part.cog + X[:3, 3])[:2], [0.45, 0.0], atol=1e-9)


def test_initial_belief_turns_about_the_cog() -> None:
    part = get_part("panel_bearing")
    X = resting_pose(part)
    b = initial_belief(X, part.cog)
    xi = np.zeros(6)
    xi[5] = 0.02
    c = X[:3, :3] @ part.cog + X[:3, 3]
    # a yaw perturbation in the covariance's frame at the CoG moves the CoG only by the uncertainty in x, y
    A = se3.adjoint(se3.make_pose(np.eye(3), c))
    sigma_c = np.sqrt(np.diag(np.linalg.inv(A) @ b.cov @ np.linalg.inv(A).T))
    np.testing.assert_allclose(sigma_c[[0, 1, 5]], [1e-3, 1e-3, 0.02], rtol=1e-9)


def test_push_tipping_check() -> None:
    shaft, panel = get_part("shaft"), get_part("panel_bearing")
    X_stand = resting_pose(shaft, rank=len(cand.stable_faces(shaft)) - 1)
    assert abs(X_stand[2, 0]) == pytest.approx(1.0)  # the shaft stands on an end face (x_O vertical)
    rng = np.random.default_rng(0)
    pushes = cand.push_poses(shaft, X_stand, np.eye(6) * 1e-8, rng, pusher_half_width=0.0085)
    assert pushes and all(push_tips_part(shaft, X_stand, G) for _, G in pushes)
    X_flat = resting_pose(panel)
    pushes = cand.push_poses(panel, X_flat, np.eye(6) * 1e-8, rng, pusher_half_width=0.0085)
    assert pushes and not any(push_tips_part(panel, X_flat, G) for _, G in pushes)


def test_grasp_pads_clear_rejects_a_tilted_grasp_through_the_plate() -> None:
    part = get_part("panel_motor")
    X = resting_pose(part)
    poses = dict(cand.grasp_poses(part, X))
    assert grasp_pads_clear(part, X, poses["default_grasp"])  # top-down on the wall: the pads stay clear
    assert not grasp_pads_clear(part, X, poses["grasp_5"])  # 30° tilted: the lower pad cuts the base plate


def test_lying_shaft_has_grasps_with_a_horizontal_closing_axis() -> None:
    shaft = get_part("shaft")
    X = resting_pose(shaft)
    poses = cand.grasp_poses(shaft, X)  # the 48-gon is phased so that the 30° grasps close on flat faces
    assert poses
    for _, X_WG in poses:
        assert abs(X_WG[2, 1]) < 1e-9  # closing axis y_G horizontal


def test_place_at_puts_the_held_mean_on_the_target() -> None:
    X_GO = se3.make_pose(se3.rot_y(np.pi / 2), np.array([-0.01, 0.0, 0.002]))
    X_target = se3.make_pose(se3.rot_z(0.3), np.array([0.45, 0.12, 0.0]))
    action = place_at(X_GO, X_target)
    assert action.kind == "place"
    np.testing.assert_allclose(action.X_WG @ X_GO, X_target, atol=1e-12)


def test_simulate_plan_rejects_unknown_part(capsys) -> None:
    assert main(["simulate", "plan", "--part", "no_such_part"]) == 2
    assert "unknown part" in capsys.readouterr().err
