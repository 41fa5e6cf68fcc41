"""Belief pictures: line drawings, frame checks, figures written headless (Agg)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
import trimesh

from uamp_drake import plotting, se3
from uamp_drake.belief import PoseBelief
from uamp_drake.part import Part


@pytest.fixture(scope="module")
def box() -> Part:
    return Part.from_mesh(trimesh.creation.box([0.04, 0.02, 0.01]), units="m", name="box")


def pose(p, yaw=0.0) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = se3.rot_z(yaw)
    X[:3, 3] = p
    return X


def test_outline_of_a_box_is_its_rectangle(box: Part) -> None:
    X = pose([0.1, 0.2, 0.005])
    top = plotting.outline_segments(box, X, "top")
    assert top.shape[1:] == (2, 2)
    pts = top.reshape(-1, 2)
    np.testing.assert_allclose(pts.min(axis=0), [0.08, 0.19], atol=1e-12)
    np.testing.assert_allclose(pts.max(axis=0), [0.12, 0.21], atol=1e-12)
    side = plotting.outline_segments(box, X, "side").reshape(-1, 2)
    np.testing.assert_allclose(side.min(axis=0), [0.08, 0.0], atol=1e-12)
    np.testing.assert_allclose(side.max(axis=0), [0.12, 0.01], atol=1e-12)
    # the box's 12 edges are all feature edges; a face diagonal (flat) never is
    assert len(top) == 12


def test_outline_is_vectorised_over_poses(box: Part) -> None:
    X = np.stack([pose([0.0, 0.0, 0.0]), pose([0.5, 0.0, 0.0], yaw=0.3)])
    both = plotting.outline_segments(box, X, "top")
    one = plotting.outline_segments(box, X[1], "top")
    assert len(both) == 2 * len(one)
    np.testing.assert_allclose(both[len(one):], one)


def test_ghosts_exaggerate_the_perturbation(box: Part) -> None:
    b = PoseBelief.from_std(pose([0.0, 0.0, 0.0]), 1e-3, 1e-2)
    small = plotting.ghost_poses(b, 200, np.random.default_rng(1))
    big = plotting.ghost_poses(b, 200, np.random.default_rng(1), exaggerate=5.0)
    spread = np.std(small[:, :3, 3], axis=0)
    np.testing.assert_allclose(np.std(big[:, :3, 3], axis=0), 5.0 * spread, rtol=0.05)
    with pytest.raises(plotting.PlottingError, match="exaggerate"):
        plotting.ghost_poses(b, 10, np.random.default_rng(0), exaggerate=0.0)


def test_tilted_box_side_view_shows_the_tilt(box: Part) -> None:
    X = np.eye(4)
    X[:3, :3] = se3.rot_y(0.5)
    pts = plotting.outline_segments(box, X, "side").reshape(-1, 2)
    # a box tilted about y spans more height than its 10 mm
    assert pts[:, 1].max() - pts[:, 1].min() > 0.02


def test_grasped_belief_needs_the_gripper_pose(box: Part) -> None:
    b_G = PoseBelief.from_std(np.eye(4), 1e-3, 1e-2, frame="G")
    with pytest.raises(plotting.PlottingError, match="frame 'G'"):
        plotting.world_belief(b_G)
    X_WG = pose([0.3, 0.0, 0.2])
    b_W = plotting.world_belief(b_G, X_WG)
    assert b_W.frame == "W"
    np.testing.assert_allclose(b_W.mean, X_WG)


def test_unknown_view_and_empty_figure_are_rejected(box: Part) -> None:
    with pytest.raises(plotting.PlottingError, match="unknown view"):
        plotting.outline_segments(box, np.eye(4), "bottom")
    with pytest.raises(plotting.PlottingError, match="at least one panel"):
        plotting.belief_figure(box, [], np.random.default_rng(0))


def test_belief_figure_writes_a_png(box: Part, tmp_path) -> None:
    before = PoseBelief.from_std(pose([0.4, 0.0, 0.005]), 5e-3, 5e-2)
    after = PoseBelief.from_std(pose([0.4, 0.0, 0.005], 0.2), 1e-4, 1e-3)
    panels = [plotting.BeliefPanel("before", before),
              plotting.BeliefPanel("after", after, X_WG=pose([0.4, 0.0, 0.05]),
                                   X_WO_true=pose([0.401, 0.0, 0.005], 0.21))]
    fig = plotting.belief_figure(box, panels, np.random.default_rng(0), views=("top", "side", "front"),
                                 n_ghosts=10, exaggerate=2.0)
    assert len(fig.axes) == 6
    assert "×2" in fig._suptitle.get_text()
    assert "score" in fig.axes[0].get_title()
    path = plotting.save_figure(fig, tmp_path / "sub" / "belief.png")
    assert path.stat().st_size > 5000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    unc = plotting.save_figure(plotting.uncertainty_figure(panels), tmp_path / "unc.png")
    assert unc.stat().st_size > 2000


def test_plan_panels_put_every_step_in_the_world() -> None:
    from uamp_drake.planner import Action, Plan, PlannerState, PlanStep

    X_WG = pose([0.3, 0.0, 0.2])
    held = PlannerState(PoseBelief.from_std(pose([0.0, 0.0, -0.05]), 1e-3, 1e-2, frame="G"), X_WG, True)
    placed_W = PoseBelief.from_std(pose([0.3, 0.0, 0.005]), 1e-4, 1e-3)
    released = PlannerState(placed_W, X_WG, False)
    plan = Plan(held, 1.0, (PlanStep(Action("place", X_WG, "face 0"), released, 0.1),))
    panels = plotting.plan_panels(plan)
    assert [p.title for p in panels] == ["initial", "1. place (face 0)"]
    np.testing.assert_allclose(panels[0].belief.mean, X_WG @ held.belief.mean)
    assert panels[1].belief is placed_W
    np.testing.assert_allclose(panels[1].X_WG, X_WG)
