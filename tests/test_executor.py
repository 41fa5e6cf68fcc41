"""Closed-loop grasp → place of one part: the simulated final pose lies within the belief's prediction."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from uamp_drake.systems.executor import build_execution_diagram, run_action
from uamp_drake.systems.scenario import PartSpec, Scenario

from uamp_drake import se3
from uamp_drake.belief import PoseBelief
from uamp_drake.planner import Action

grasp_mod = pytest.importorskip("uamp_drake.actions.grasp")
place_mod = pytest.importorskip("uamp_drake.actions.place")
part_mod = pytest.importorskip("uamp_drake.part")

R_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # x_G = -z_W, y_G = y_W


def pose(R: np.ndarray, p: list[float]) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, p
    return X


def test_grasp_then_place_ends_within_predicted_tolerance() -> None:
    mesh = trimesh.creation.box([0.04, 0.02, 0.03])
    part = part_mod.Part.from_mesh(mesh, units="m", name="box")
    scenario = Scenario(part=PartSpec(mesh_file="(given)", xyzrpy=[0.45, 0.0, 0.0, 0.0, 0.0, 0.0]))
    execution = build_execution_diagram(scenario, part=part, control_period=0.01)
    X_WO0 = execution.X_WO()

    X_WG_grasp = pose(R_DOWN, [0.45, 0.0, 0.005])
    X_WG_place = pose(se3.rotation_about_axis(np.array([0.0, 0.0, 1.0]), 0.6) @ R_DOWN, [0.52, 0.08, 0.005])

    # Prediction: a world belief of the true initial pose (1 mm, 10 mrad), through grasp and place.
    rng = np.random.default_rng(0)
    belief_W = PoseBelief(X_WO0, np.diag([1e-6, 1e-6, 1e-8, 1e-4, 1e-4, 1e-4]), frame="W")
    belief_G = belief_W.transformed(np.linalg.inv(X_WG_grasp), "G")
    grasped = grasp_mod.grasp_update(part, belief_G, X_WG_grasp, n_particles=100, rng=rng)
    assert grasped.valid
    placed = place_mod.place_update(part, grasped.belief, X_WG_place, n_particles=100, rng=rng)
    assert placed.valid
    predicted_W = placed.belief.transformed(X_WG_place, "W")

    for action in (Action("grasp", X_WG_grasp), Action("place", X_WG_place)):
        run = run_action(execution, action)
        assert not run.failed, run.record.error

    X_WO = execution.X_WO()
    mean = predicted_W.mean
    # Position: within 3σ of the predicted world belief plus 1 mm of contact-model slack.
    sigma_p = np.sqrt(np.diag(predicted_W.cov)[:3])
    assert np.all(np.abs(X_WO[:3, 3] - mean[:3, 3]) <= 3 * sigma_p + 1e-3), (X_WO[:3, 3], mean[:3, 3], sigma_p)
    # Rotation in the object frame: yaw within 3σ + 10 mrad. The place model collapses roll and pitch (σ = 0);
    # the simulated box rests tilted by ~14 mrad after release (measured; compliant table, see the issue
    # report), so the tilt bound is 20 mrad rather than the belief's zero.
    phi = se3.so3_log(mean[:3, :3].T @ X_WO[:3, :3])
    sigma_yaw = np.sqrt(predicted_W.body_cov[5, 5])
    assert abs(phi[2]) <= 3 * sigma_yaw + 1e-2, (phi, sigma_yaw)
    assert np.linalg.norm(phi[:2]) <= 2e-2, phi
    assert abs(X_WO[2, 3] - X_WO0[2, 3]) < 1e-3  # back on the table
