"""Belief estimator updates, whole-plan execution (grasp → place within the predicted tolerance), HTML recording."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from uamp_drake.systems.actions import ActionRecord
from uamp_drake.systems.estimator import BeliefEstimator, EstimatorState, SensingSetup
from uamp_drake.systems.plan_executor import (
    ExecutionError,
    PlanExecution,
    PlanExecutor,
    roll_free_error,
    surface_points,
)

from uamp_drake import se3
from uamp_drake.actions.grasp import grasp_update
from uamp_drake.actions.place import place_update
from uamp_drake.actions.touch import touch_update
from uamp_drake.belief import PoseBelief
from uamp_drake.part import Part
from uamp_drake.planner import Action
from uamp_drake.scene_query import Environment

R_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # x_G = -z_W, y_G = y_W
BOX = (0.04, 0.02, 0.03)


def pose(R: np.ndarray, p: list[float]) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, p
    return X


@pytest.fixture(scope="module")
def part() -> Part:
    return Part.from_mesh(trimesh.creation.box(BOX), units="m", name="box")


X_WO0 = pose(np.eye(3), [0.45, 0.0, BOX[2] / 2])
COV0 = np.diag([1e-6, 1e-6, 1e-8, 1e-4, 1e-4, 1e-4])
X_GRASP = pose(R_DOWN, [0.45, 0.0, 0.005])
X_PLACE = pose(se3.rotation_about_axis(np.array([0.0, 0.0, 1.0]), 0.6) @ R_DOWN, [0.52, 0.08, 0.005])


def record(action: Action, X_measured: np.ndarray | None = None, error: str = "") -> ActionRecord:
    return ActionRecord(action=action, t_start=1.0, t_end=2.0, X_WG_measured=X_measured, error=error)


def test_estimator_applies_the_matching_update_per_action(part) -> None:
    est = BeliefEstimator(part, 0, n_particles=50, n_sensing=20)
    state = EstimatorState(PoseBelief(X_WO0, COV0, "W"), np.eye(4), False, seed=3)

    grasped = est.apply(state, "grasp", record(Action("grasp", X_GRASP), X_GRASP), X_WO0)
    expected = grasp_update(part, state.belief.transformed(se3.inverse(X_GRASP), "G"), X_GRASP, n_particles=50,
                            rng=np.random.default_rng([3, 0]))
    assert grasped.grasped and grasped.belief.frame == "G" and not grasped.updates[-1].error
    np.testing.assert_allclose(grasped.belief.mean, expected.belief.mean)
    np.testing.assert_allclose(grasped.belief.cov, expected.belief.cov)

    # Touch: the measured contact pose (here 1 mm lower than the mean predicts) is the observation's geometry.
    X_touch = pose(R_DOWN, [0.45, -0.1, 0.0])
    X_WO_mean = X_touch @ grasped.belief.mean
    X_touch[2, 3] = 0.001 - float(np.min(part.vertices @ X_WO_mean[:3, :3].T[:, 2] + X_WO_mean[2, 3]))
    touched = est.apply(grasped, "touch", record(Action("touch", X_touch), X_touch), X_WO0)
    expected = touch_update(part, grasped.belief, X_touch, environment=Environment.table(0.0), observation="ground",
                            n_particles=20, rng=np.random.default_rng([3, 1]))
    assert not touched.updates[-1].error, touched.updates[-1].error
    np.testing.assert_allclose(touched.belief.mean, expected.belief.mean)

    placed = est.apply(touched, "place", record(Action("place", X_PLACE), X_PLACE), X_WO0)
    expected = place_update(part, touched.belief, X_PLACE, n_particles=50, rng=np.random.default_rng([3, 2]))
    assert not placed.grasped and placed.belief.frame == "W"
    np.testing.assert_allclose(placed.belief.mean, X_PLACE @ expected.belief.mean, atol=1e-12)
    assert [u.kind for u in placed.updates] == ["grasp", "touch", "place"]


def test_estimator_look_uses_the_rendered_true_pose(part) -> None:
    from uamp_drake.camera import DEFAULT_LOOK_TARGET_W

    # Sharp weights (IoU ** 50): a few pixels of shift must matter at the 1/4-resolution default camera.
    est = BeliefEstimator(part, 0, n_sensing=40, sensing=SensingSetup(look_options={"sharpness": 50.0}))
    X_GO = pose(R_DOWN.T, [-0.01, 0.0, 0.0])
    X_look = pose(R_DOWN, list(DEFAULT_LOOK_TARGET_W - R_DOWN @ X_GO[:3, 3]))
    prior = EstimatorState(PoseBelief(X_GO, np.diag([4e-6] * 3 + [1e-3] * 3), "G"), X_look, True, seed=1)
    # The true part is 3 mm off the mean along z_G (= x_W, across the camera's view): the belief must follow it.
    X_WO_true = X_look @ pose(R_DOWN.T, [-0.01, 0.0, 0.003])
    observed = est.observe_silhouette(X_look @ X_GO, X_WO_true)
    assert observed.mask.sum() > 1000 and not observed.mask[0].any()  # the whole part, inside the ROI
    looked = est.apply(prior, "look", record(Action("look", X_look), X_look), X_WO_true)
    assert not looked.updates[-1].error, looked.updates[-1].error
    assert looked.belief.mean[2, 3] > 0.001, looked.belief.mean[:3, 3]


def test_estimator_refuses_failed_actions(part) -> None:
    est = BeliefEstimator(part, 0)
    state = EstimatorState(PoseBelief(X_WO0, COV0, "W"), np.eye(4), False)
    failed = est.apply(state, "grasp", record(Action("grasp", X_GRASP), error="IK failed"), X_WO0)
    assert "IK failed" in failed.updates[-1].error and failed.belief is state.belief
    held = EstimatorState(PoseBelief(np.eye(4), COV0, "G"), X_GRASP, True)
    no_contact = est.apply(held, "touch", record(Action("touch", X_GRASP)), X_WO0)
    assert "no contact" in no_contact.updates[-1].error
    wrong = est.apply(state, "place", record(Action("place", X_PLACE), X_PLACE), X_WO0)
    assert "needs the part held" in wrong.updates[-1].error


@pytest.fixture(scope="module")
def executor(part) -> PlanExecutor:
    return PlanExecutor(part, n_particles=100)


def test_grasp_place_plan_ends_within_the_predicted_tolerance(executor) -> None:
    plan = [Action("grasp", X_GRASP), Action("place", X_PLACE)]
    belief = PoseBelief(X_WO0, COV0, "W")
    results = []
    for k, dx in enumerate((0.0, 0.002)):  # two trials on one diagram, different true poses
        X_true = X_WO0.copy()
        X_true[0, 3] += dx
        results.append(executor.run(plan, belief, X_true, initially_grasped=False, seed=k))
    for result in results:
        assert result.completed, [(s.kind, s.status, s.reason) for s in result.steps]
        assert result.within(), (result.X_WO_final_true, result.belief_final_W.mean)
        assert [s.kind for s in result.steps] == ["grasp", "place"]
        grasp = result.steps[0]
        assert grasp.grasped and grasp.X_WO_true[2, 3] > 0.09  # lifted, carried belief follows the gripper
        assert grasp.position_error < 3e-3
        assert result.real_time_factor > 0.2
    assert abs(results[1].X_WO_initial_true[0, 3] - results[0].X_WO_initial_true[0, 3] - 0.002) < 5e-4


def test_run_checks_its_inputs(executor) -> None:
    with pytest.raises(ExecutionError, match="frame 'G'"):
        executor.run([], PoseBelief(X_WO0, COV0, "W"), X_WO0, initially_grasped=True, X_WG_initial=X_GRASP)
    with pytest.raises(ExecutionError, match="needs X_WG_initial"):
        executor.run([], PoseBelief(np.eye(4), COV0, "G"), X_WO0, initially_grasped=True)
    with pytest.raises(ExecutionError, match="meshcat"):
        executor.run([], PoseBelief(X_WO0, COV0, "W"), X_WO0, initially_grasped=False, record=True)


def test_recording_writes_a_self_contained_html(part, tmp_path) -> None:
    from pydrake.geometry import Meshcat

    meshcat = Meshcat()
    executor = PlanExecutor(part, meshcat=meshcat, n_particles=50, n_ghosts=4)
    out = tmp_path / "run.html"
    result = executor.run([Action("grasp", X_GRASP)], PoseBelief(X_WO0, COV0, "W"), X_WO0,
                          initially_grasped=False, record=True, html_path=out, settle_time=0.1)
    assert result.completed
    html = out.read_text()
    assert html == result.html and html.lstrip().lower().startswith("<!doctype html")
    assert len(html) > 100_000  # the scene and the animation are embedded (no server needed)
    for path in ("belief/mean/part", "belief/mean/triad/x", "belief/ghosts/3/part", "station"):
        assert meshcat.HasPath(path), path


def test_grasp_rolled_by_pi_places_the_part_as_planned(executor) -> None:
    """A grasp executed rolled 180° about x_G (the symmetric pads' same grasp) keeps the held part's frame: the
    following place is executed rolled too and puts the part where the unrolled plan predicts."""
    from uamp_drake.systems.actions import ExecutableAction

    plan = [ExecutableAction("grasp", X_GRASP, flip=True), Action("place", X_PLACE)]
    result = executor.run(plan, PoseBelief(X_WO0, COV0, "W"), X_WO0, initially_grasped=False, seed=5)
    assert result.completed, [(s.kind, s.status, s.reason) for s in result.steps]
    grasp = result.steps[0]
    # the real tip is rolled: its y_G points the other way than the planned one
    assert np.dot(executor.execution.X_WG()[:3, 1], X_PLACE[:3, 1]) < -0.99
    assert grasp.position_error < 3e-3
    assert result.within(), (result.X_WO_final_true, result.belief_final_W.mean)


def _bearing_plate_sequence(part, prior: PoseBelief, validity):
    """Paper §V: default grasp → place on the start face → the best push, planned open loop from the prior."""
    from uamp_drake.planner import Planner, PlannerState, default_action_models

    models = default_action_models(part, kinds=("grasp", "place", "push"))
    planner = Planner(part, models, seed=0, validity=validity, pusher_half_width=0.0085, n_push=None)  # every edge
    root = PlannerState(prior, np.eye(4), False)
    grasp = next(a for a in planner.candidates(root, ["grasp"]) if a.label == "default_grasp")
    held = planner.apply(root, grasp)
    places = [(a, planner.apply(held.state, a)) for a in planner.candidates(held.state, ["place"])]
    angle = [np.linalg.norm(se3.so3_log(t.state.belief_W.mean[:3, :3])) if t.valid else np.inf for _, t in places]
    place, placed = places[int(np.argmin(angle))]
    pushes = [(a, planner.apply(placed.state, a)) for a in planner.candidates(placed.state, ["push"])]
    push, pushed = min(((a, t) for a, t in pushes if t.valid), key=lambda at: at[1].score)
    return [grasp, place, push], pushed.state.belief


def test_bearing_plate_grasp_place_push_repeatedly_ends_at_the_prediction() -> None:
    """§V: panel_bearing lying flat, Σ = diag(1e-4, 1e-4, 0, 0, 0, 1e-4) about its CoG; two trials on one diagram
    (the mean and a sampled start) end with both bottom screw holes within 2 mm of the predicted position."""
    from uamp_drake.systems.ik import make_reachability_validity
    from uamp_drake.systems.scenario import PartSpec, Scenario

    from uamp_drake.parts import get_part
    from uamp_drake.simulations.plan import resting_pose

    part = get_part("panel_bearing")
    X0 = resting_pose(part)
    X_WC = se3.make_pose(np.eye(3), X0[:3, :3] @ part.cog + X0[:3, 3])
    A = se3.adjoint(X_WC)
    prior = PoseBelief(X0, A @ np.diag([1e-4, 1e-4, 0, 0, 0, 1e-4]) @ A.T, "W")
    executor = PlanExecutor(part, Scenario(part=PartSpec(name=part.name)))
    actions, predicted = _bearing_plate_sequence(part, prior, make_reachability_validity(executor.execution.planner))
    assert [a.kind for a in actions] == ["grasp", "place", "push"]
    holes = [part.subframes[h] for h in ("bottom_screw_hole_1", "bottom_screw_hole_2")]
    rng = np.random.default_rng(7)
    for k, X_true in enumerate([X0, se3.exp(prior.sample_twists(1, rng)[0]) @ X0]):
        result = executor.run(actions, prior, X_true, initially_grasped=False, seed=k)
        assert result.completed, [(s.kind, s.status, s.reason) for s in result.steps]
        for X_OH in holes:
            error = np.linalg.norm((result.X_WO_final_true @ X_OH)[:3, 3] - (predicted.mean @ X_OH)[:3, 3])
            assert error < 2e-3, (k, error)
        assert result.X_WO_final_true[2, 2] > 0.999  # still lying flat: the push did not tip it


def test_surface_points_lie_on_the_surface() -> None:
    from uamp_drake.parts import get_part

    part = get_part("panel_bearing")
    pts = surface_points(part, 300, np.random.default_rng(0))
    assert pts.shape == (len(part.vertices) + 300, 3)
    tri = part.vertices[part.faces]  # (F, 3, 3)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    n = np.cross(e1, e2)
    d = pts[:, None, :] - tri[None, :, 0]  # (P, F, 3)
    on_plane = np.abs(np.einsum("pfi,fi->pf", d, n)) <= 1e-9 * np.linalg.norm(n, axis=1)
    # barycentric coordinates of each point in each triangle's plane
    g = np.stack([np.einsum("fi,fi->f", e1, e1), np.einsum("fi,fi->f", e1, e2), np.einsum("fi,fi->f", e2, e2)])
    a, b = np.einsum("pfi,fi->pf", d, e1), np.einsum("pfi,fi->pf", d, e2)
    det = g[0] * g[2] - g[1] ** 2
    u, v = (g[2] * a - g[1] * b) / det, (g[0] * b - g[1] * a) / det
    inside = (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1 + 1e-9)
    assert np.all(np.any(on_plane & inside, axis=1))


def test_finger_contact_closes_on_a_plate_gripped_mid_face() -> None:
    """A plate held across its 5 mm thickness with no mesh vertex between the pads: the opening is half the
    thickness plus 0.5 mm (mesh vertices alone gave the fully open 45 mm and the part dropped)."""
    from types import SimpleNamespace

    plate = Part.from_mesh(trimesh.creation.box((0.2, 0.005, 0.2)), units="m", name="plate")
    X_WG = pose(R_DOWN, [0.45, 0.0, 0.1])
    X_WO = X_WG.copy()  # plate centred on the tip: pads (30 x 17 mm) on its big faces, far from any vertex
    p_G = plate.vertices  # X_GO = I
    assert not np.any((p_G[:, 0] >= -0.03) & (p_G[:, 0] <= 0) & (np.abs(p_G[:, 2]) <= 0.0085))
    stub = SimpleNamespace(part=plate, _surface=None)
    assert PlanExecutor._finger_contact(stub, X_WG, X_WO) == pytest.approx(0.0025 + 5e-4, abs=1e-9)


def _execution(X_mean: np.ndarray, X_true: np.ndarray, symmetric_x: bool) -> PlanExecution:
    b = PoseBelief(X_mean, np.diag([1e-8] * 3 + [1e-6] * 3), "W")
    return PlanExecution(X_mean, X_true, b, b, b, False, (), 0, 1.0, 1.0, None, symmetric_x)


def test_within_ignores_rolls_about_the_axis_of_a_symmetric_part() -> None:
    X_mean = pose(se3.rot_z(0.4), [0.45, 0.02, 0.005])
    roll = pose(se3.rot_x(1.1), [0.0, 0.0, 0.0])
    X_true = X_mean @ roll
    assert not _execution(X_mean, X_true, False).within()
    assert _execution(X_mean, X_true, True).within()
    assert _execution(X_mean, X_true, False).within(symmetric_x=True)
    tilted = X_true @ pose(se3.rot_y(0.05), [0.0, 0.0, 0.0])  # a tilt of the axis still counts
    assert not _execution(X_mean, tilted, True).within()
    shifted = X_true.copy()
    shifted[:3, 3] += [0.002, 0.0, 0.0]
    assert not _execution(X_mean, shifted, True).within()
    xi = roll_free_error(X_mean, X_mean @ se3.exp(np.array([1e-3, 0, 0, 0, 0.01, 0.0])) @ roll)
    np.testing.assert_allclose(xi, [1e-3, 0, 0, 0, 0.01, 0.0], atol=1e-12)


WIDE_YAW = np.diag([1e-6, 1e-6, 1e-8, 1e-4, 1e-4, 0.09])  # σ_yaw 0.3 rad: ~1/6 of the particles cannot be grasped


@pytest.mark.parametrize("policy", ["stop", "keep_prior"])
def test_an_invalid_update_is_reported_and_the_policy_followed(executor, policy) -> None:
    """The box at the mean of a ±0.3 rad yaw belief is grasped in the station, but the estimator's grasp update has
    failing particles: the step is "update invalid" with the reasons and the belief stays the prior. "stop" ends
    the run there; "keep_prior" goes on (the place runs; the estimator, still holding the released prior, refuses
    it: the hold states no longer match)."""
    from uamp_drake.systems.plan_executor import INVALID

    prior = PoseBelief(X_WO0, WIDE_YAW, "W")
    plan = [Action("grasp", X_GRASP), Action("place", X_PLACE)]
    result = executor.run(plan, prior, X_WO0, initially_grasped=False, seed=3, on_invalid=policy)
    grasp = result.steps[0]
    assert grasp.status == INVALID and not grasp.ok and not result.completed
    assert "grasp update invalid" in grasp.reason and "particles failed" in grasp.reason
    assert grasp.belief is prior and not grasp.grasped and 0 < grasp.failure_fraction < 1
    assert grasp.X_WO_true[2, 3] > 0.09  # the station did grasp and lift the part
    if policy == "stop":
        assert len(result.steps) == 1 and result.belief_final is prior
    else:
        assert [s.kind for s in result.steps] == ["grasp", "place"]
        assert result.steps[1].status == "update failed" and "needs the part held" in result.steps[1].reason
        assert result.X_WO_final_true[2, 3] < 0.03  # placed back on the table
        assert result.belief_final is prior
    with pytest.raises(ExecutionError, match="on_invalid"):
        executor.run(plan, prior, X_WO0, initially_grasped=False, on_invalid="ignore")
