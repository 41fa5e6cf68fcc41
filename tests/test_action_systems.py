"""Each action system runs once, in one closed-loop sequence: grasp → look → touch → place → push."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from uamp_drake.systems.actions import ACTION_SYSTEMS, Segment
from uamp_drake.systems.executor import build_execution_diagram, run_action
from uamp_drake.systems.ik import as_transform
from uamp_drake.systems.scenario import PartSpec, Scenario

from uamp_drake.planner import Action

R_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # x_G = -z_W, z_G = x_W
BOX = (0.04, 0.02, 0.03)  # along x_W (= z_G), y_W (closing), z_W


def pose(p: list[float]) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R_DOWN, p
    return X


@pytest.fixture(scope="module")
def execution():
    scenario = Scenario(part=PartSpec(mesh_file="(given)", xyzrpy=[0.45, 0.0, 0.0, 0.0, 0.0, 0.0]))
    return build_execution_diagram(scenario, part=trimesh.creation.box(BOX), control_period=0.01)


def test_all_kinds_have_a_system() -> None:
    assert set(ACTION_SYSTEMS) == {"grasp", "place", "push", "touch", "look"}


def test_sequence_runs_each_action_system_once(execution) -> None:
    ex = execution
    # Grasp: pads 5 mm above the table, part centre 10 mm behind the tip along x_G.
    run = run_action(ex, Action("grasp", pose([0.45, 0.0, 0.005])))
    assert not run.failed, run.record.error
    X_GO = np.linalg.inv(ex.X_WG()) @ ex.X_WO()
    np.testing.assert_allclose(X_GO[:3, 3], [-0.010, 0.0, 0.0], atol=1.5e-3)
    np.testing.assert_allclose(X_GO[:3, :3], R_DOWN.T, atol=0.03)
    assert ex.X_WO()[2, 3] > 0.09  # lifted
    assert [name for _, name in run.record.phases][-3:] == ["close", "contact", "lift"]

    run = run_action(ex, Action("look", pose([0.40, 0.0, 0.25])))
    assert not run.failed, run.record.error
    np.testing.assert_allclose(ex.X_WG()[:3, 3], [0.40, 0.0, 0.25], atol=2e-3)

    # Touch: lower the held part onto the table; the contact is expected with G at z = 5 mm.
    run = run_action(ex, Action("touch", pose([0.45, -0.1, 0.005])))
    assert not run.failed, run.record.error
    assert np.isfinite(run.record.contact_time)
    assert run.record.X_WG_contact[2, 3] == pytest.approx(0.005, abs=2e-3)
    assert ex.X_WO()[2, 3] > 0.03  # retreated with the part still grasped

    X_WG_place = pose([0.50, 0.10, 0.005])
    run = run_action(ex, Action("place", X_WG_place))
    assert not run.failed, run.record.error
    np.testing.assert_allclose(ex.X_WO()[:3, 3], [0.50, 0.10, 0.015], atol=2e-3)

    # Push along +z_G = +x_W, ending with the closed fingers' side face (z_G = +8.5 mm) at x = 0.50.
    run = run_action(ex, Action("push", pose([0.50 - 0.0085, 0.10, 0.005])))
    assert not run.failed, run.record.error
    assert [name for _, name in run.record.phases][-3:] == ["contact", "back off", "up"]
    assert run.record.X_WG_measured[0, 3] == pytest.approx(0.50 - 0.0085, abs=1e-3)  # at the end of the stroke
    assert ex.X_WO()[0, 3] == pytest.approx(0.50 + BOX[0] / 2, abs=1e-3)  # not pushed on while going up
    assert abs(ex.X_WO()[1, 3] - 0.10) < 3e-3


def test_push_backs_off_before_going_up(execution) -> None:
    system = execution.systems["push"]
    X_end = pose([0.50, 0.10, 0.0])
    segs = {s.label: s for s in system.segments(as_transform(X_end), travel=0.03)}
    end, back, up = (segs[k].X_WG.GetAsMatrix4() for k in ("contact", "back off", "up"))
    z_G = X_end[:3, 2]
    np.testing.assert_allclose(back[:3, 3] - end[:3, 3], -system.back_off * z_G, atol=1e-12)
    np.testing.assert_allclose(up[:3, 3] - back[:3, 3], [0.0, 0.0, system.above], atol=1e-12)
    assert end[2, 3] == pytest.approx(system.pad_clearance)  # tip raised off the table
    with pytest.raises(ValueError, match="back_off"):
        type(system)(system.planner, np.zeros(6), back_off=-0.001)


def test_unreachable_action_reports_failure(execution) -> None:
    run = run_action(execution, Action("look", pose([2.0, 0.0, 0.3])))
    assert run.failed and "IK failed" in run.record.error


def test_segment_kinds_are_checked(execution) -> None:
    system = execution.systems["grasp"]
    with pytest.raises(ValueError, match="unknown segment"):
        system._plan_segments(np.asarray(execution.station.scenario.q0), [Segment("jump")], 0.0)
    with pytest.raises(ValueError, match="runs 'grasp'"):
        system.start(system.GetMyMutableContextFromRoot(execution.context), Action("place", pose([0.5, 0, 0.1])))


def test_grasp_on_nothing_fails(execution) -> None:
    run = run_action(execution, Action("grasp", pose([0.38, -0.15, 0.005])))
    assert run.failed and "grasp missed" in run.record.error


def test_points_inside_mesh_and_push_travel() -> None:
    from uamp_drake.belief import PoseBelief
    from uamp_drake.feasibility import points_inside_mesh, push_travel

    box = trimesh.creation.box((0.02, 0.04, 0.06))
    pts = np.random.default_rng(1).uniform(-0.04, 0.04, (500, 3))
    inside = points_inside_mesh(box.vertices, box.faces, pts)
    np.testing.assert_array_equal(inside, np.all(np.abs(pts) <= [0.01, 0.02, 0.03], axis=1))

    from uamp_drake.part import Part

    part = Part.from_mesh(trimesh.creation.box(BOX), units="m", name="box")
    X_WO = np.eye(4)
    X_WO[:3, 3] = [0.45, 0.0, BOX[2] / 2]
    X_end = pose([0.45 - BOX[0] / 2 + 0.004 - 0.0085, 0.0, 0.0])  # push along +x_W, face 4 mm into the part
    exact = PoseBelief(X_WO, np.eye(6) * 1e-16, "W")
    assert push_travel(part, exact, X_end, clearance=0.01, minimum=0.0) == pytest.approx(0.014, abs=1e-6)
    wide = PoseBelief(X_WO, np.diag([1e-6, 0, 0, 0, 0, 0]), "W")  # σ_x = 1 mm: 4 mm more behind the rear face
    assert push_travel(part, wide, X_end, clearance=0.01, minimum=0.0) == pytest.approx(0.018, abs=1e-6)


def _rest_pose(part, normal: np.ndarray) -> np.ndarray:
    """X_WO resting on the hull face with outward ``normal`` (object frame), lowest point on z = 0."""
    from uamp_drake import candidates

    X = np.eye(4)
    X[:3, :3] = candidates.rotation_to_down(np.asarray(normal, dtype=float))
    X[2, 3] = -float((np.asarray(part.hull_vertices) @ X[:3, :3].T)[:, 2].min())
    return X


def test_resting_tipping_angle_of_a_box() -> None:
    from uamp_drake.feasibility import resting_tipping_angle
    from uamp_drake.part import Part

    part = Part.from_mesh(trimesh.creation.box((0.02, 0.1, 0.06)), units="m", name="slab")
    # lying on the 0.02 x 0.1 face: CoG 3 cm high, nearest support edge 1 cm away
    assert resting_tipping_angle(part, _rest_pose(part, [0, 0, -1])) == pytest.approx(np.arctan2(0.01, 0.03))
    # standing on the 0.02 x 0.06 end: CoG 5 cm high, 1 cm margin
    assert resting_tipping_angle(part, _rest_pose(part, [0, 1, 0])) == pytest.approx(np.arctan2(0.01, 0.05))
    # lying on the 0.1 x 0.06 face: 3 cm margin, 1 cm high
    assert resting_tipping_angle(part, _rest_pose(part, [1, 0, 0])) == pytest.approx(np.arctan2(0.03, 0.01))
    tilted = _rest_pose(part, [0, 0, -1])
    tilted[:3, :3] = tilted[:3, :3] @ np.array([[1, 0, 0], [0, np.cos(0.3), -np.sin(0.3)],
                                                 [0, np.sin(0.3), np.cos(0.3)]])
    assert resting_tipping_angle(part, tilted) == 0.0  # on an edge: no support polygon
    with pytest.raises(ValueError, match="X_WO"):
        resting_tipping_angle(part, np.eye(3))


class _ReachAll:
    """Arm-planner double that reaches every pose (isolates the part checks of the validity)."""

    def __init__(self) -> None:
        self.scenario = Scenario()

    def reachable(self, *args, **kwargs) -> bool:
        return True


def test_validity_rejects_places_on_narrow_edges() -> None:
    from uamp_drake.systems.ik import make_reachability_validity

    from uamp_drake import se3
    from uamp_drake.belief import PoseBelief
    from uamp_drake.feasibility import MIN_PLACE_TIPPING_ANGLE, resting_tipping_angle
    from uamp_drake.parts import get_part
    from uamp_drake.planner import PlannerState

    part = get_part("panel_bearing")
    X_OG = part.grasps["default_grasp"]
    held = PlannerState(PoseBelief(se3.inverse(X_OG), np.eye(6) * 1e-8, "G"), np.eye(4), True)
    valid = make_reachability_validity(_ReachAll(), part=part)
    lenient = make_reachability_validity(_ReachAll(), part=part, min_tipping_angle=0.0)
    flat = _rest_pose(part, [0, 0, -1])  # base plate down
    edge = _rest_pose(part, [1, 0, 0])  # standing on the 25 mm end of the plate
    assert resting_tipping_angle(part, flat) > 1.0 and resting_tipping_angle(part, edge) < MIN_PLACE_TIPPING_ANGLE
    assert valid(held, Action("place", flat @ X_OG, "flat"))
    assert not valid(held, Action("place", edge @ X_OG, "edge"))
    assert lenient(held, Action("place", edge @ X_OG, "edge"))
    with pytest.raises(ValueError, match="min_tipping_angle"):
        make_reachability_validity(_ReachAll(), part=part, min_tipping_angle=-0.1)


def test_push_on_a_standing_plate_tips_it_with_the_safety_margin() -> None:
    from uamp_drake.feasibility import push_tips_part
    from uamp_drake.parts import get_part

    part = get_part("panel_bearing")
    X_WO = _rest_pose(part, [1, 0, 0])  # standing on the 25 mm end; the CoG 5 mm from one side of the footprint
    d = X_WO[:3, :3] @ [0.0, 0.0, 1.0]  # push along the part's +z: the leading edge is 20 mm from the CoG
    X_WG = np.eye(4)
    X_WG[:3, :3] = np.column_stack([[0.0, 0.0, -1.0], np.cross(d, [0.0, 0.0, -1.0]), d])
    X_WG[:3, 3] = X_WO[:3, :3] @ part.cog + X_WO[:3, 3] - 0.03 * d
    X_WG[2, 3] = 0.0
    assert push_tips_part(part, X_WO, X_WG)
    # the bare quasi-static balance (pads from the table up to 30 mm, no margin) calls it a slide: 20 mm ≥ 2/3 · 30 mm
    assert not push_tips_part(part, X_WO, X_WG, pad_clearance=0.0, safety=1.0)
    with pytest.raises(ValueError, match="safety"):
        push_tips_part(part, X_WO, X_WG, safety=0.5)


def test_place_release_and_grasp_close_take_their_durations(execution) -> None:
    place, grasp = execution.systems["place"], execution.systems["grasp"]
    X = as_transform(pose([0.50, 0.10, 0.005]))
    durations = {s.label: s.duration for s in place.segments(X)}
    assert durations["release"] == place.release_time
    assert {s.label: s.duration for s in grasp.segments(X)}["close"] == grasp.close_time
    with pytest.raises(ValueError, match="release_time"):
        type(place)(place.planner, np.zeros(6), release_time=0.0)
