"""Planner: candidate generation, search rules, action sets, determinism (fake and real action models)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from uamp_drake import se3
from uamp_drake.actions.result import ActionResult
from uamp_drake.belief import PoseBelief
from uamp_drake.part import Part
from uamp_drake.planner import (
    ACTION_KINDS,
    Action,
    Planner,
    PlannerError,
    PlannerState,
    pose_goal,
    resolve_action_set,
)

SIGMA0 = np.diag([1e-5] * 3 + [1e-3] * 3)
LOOK_AT = np.array([0.3, 0.0, 0.3])


def top_down(p_O) -> np.ndarray:
    """Gripper pose in the object frame pointing down (-z_O) at ``p_O``, closing along y_O."""
    return se3.make_pose(se3.rot_y(np.pi / 2), np.asarray(p_O, dtype=float))


def cube_part() -> Part:
    mesh = trimesh.creation.box([0.04, 0.04, 0.04])
    mesh.apply_translation([0.0, 0.0, 0.02])  # frame O at the centre of the bottom face
    side = se3.make_pose(se3.rot_x(np.pi / 2) @ se3.rot_y(np.pi / 2), [0.0, 0.0, 0.02])  # closing along z_O
    return Part.from_mesh(mesh, units="m", name="cube", grasps={"top": top_down([0, 0, 0.03]), "side": side})


def lplate_part() -> Part:
    """A 116 x 90 x 5 mm plate with a 25 mm high, 5 mm thick flange along its y = 0 edge (like the panels)."""
    plate = trimesh.creation.box([0.116, 0.09, 0.005])
    plate.apply_translation([0.058, 0.045, 0.0025])
    flange = trimesh.creation.box([0.116, 0.005, 0.025])
    flange.apply_translation([0.058, 0.0025, 0.0125])
    mesh = trimesh.boolean.union([plate, flange], engine="manifold")
    flange_grasp = se3.make_pose(se3.rot_y(np.pi / 2) @ se3.rot_x(0.0), [0.058, 0.0025, 0.02])
    grasps = {"plate": top_down([0.058, 0.06, 0.0025]), "flange": flange_grasp}
    return Part.from_mesh(mesh, units="m", name="lplate", grasps=grasps)


def held_root(part: Part, grasp: str) -> PlannerState:
    G0 = se3.make_pose(se3.rot_y(np.pi / 2), [0.0, 0.0, 0.2])
    return PlannerState(PoseBelief(se3.inverse(part.grasps[grasp]), SIGMA0, "G"), G0, True)


def released_root(part: Part) -> PlannerState:
    return PlannerState(PoseBelief(np.eye(4), SIGMA0, "W"), np.eye(4), False)


def fake_model(factor: float, *, fail_labels=(), jitter: float = 0.2):
    """A belief update shrinking Σ by ``factor`` (times a random jitter), failing for given gripper heights."""

    def model(belief: PoseBelief, X_WG: np.ndarray, rng: np.random.Generator) -> ActionResult:
        assert belief.frame == "G"
        f = factor * (1.0 + jitter * rng.random())
        failed = np.zeros(10, dtype=bool)
        if any(np.allclose(X_WG, X) for X in fail_labels):
            failed[3] = True
        return ActionResult(PoseBelief(belief.mean, belief.cov * f, "G"), failed, ("fake failure",) * int(failed.any()))

    return model


def fake_models(**overrides) -> dict:
    factors = {"touch": 0.9, "look": 0.8, "place": 0.3, "grasp": 0.5, "push": 0.2}
    return {k: overrides.get(k, fake_model(f)) for k, f in factors.items()}


def kinds_of(actions: list[Action]) -> dict[str, int]:
    return {k: sum(a.kind == k for a in actions) for k in ACTION_KINDS}


# ------------------------------------------------------------------------------------------ candidates
def test_cube_candidate_counts():
    part = cube_part()
    planner = Planner(part, fake_models(), looked_point=LOOK_AT)
    assert len(planner.faces) == 6
    held = kinds_of(planner.candidates(held_root(part, "top")))
    # the two faces touching the pads would need a vertical closing axis; 8 vertices <= 10; 4 rolls
    assert held == {"touch": 8, "look": 4, "place": 4, "grasp": 0, "push": 0}
    released = kinds_of(planner.candidates(released_root(part)))
    # "side" closes vertically; the CoG projects onto all 4 edges of the square outline
    assert released == {"touch": 0, "look": 0, "place": 0, "grasp": 1, "push": 4}


def test_lplate_candidate_counts_and_stable_faces():
    part = lplate_part()
    planner = Planner(part, fake_models(), looked_point=LOOK_AT)
    # 7 hull faces; the 5 mm wide top of the flange cannot hold the CoG (y_c = 37 mm)
    assert len(part.hull_faces) == 7
    assert len(planner.faces) == 6
    held = kinds_of(planner.candidates(held_root(part, "plate")))
    # held top-down: bottom and the two end faces keep the closing axis horizontal; 10 hull vertices
    assert held == {"touch": 10, "look": 4, "place": 3, "grasp": 0, "push": 0}
    released = kinds_of(planner.candidates(released_root(part)))
    assert released == {"touch": 0, "look": 0, "place": 0, "grasp": 2, "push": 4}


def test_a_grasp_turned_by_pi_about_the_approach_axis_is_not_a_second_candidate():
    part = cube_part()
    top = part.grasps["top"]
    turned = top @ se3.make_pose(se3.rot_x(np.pi), np.zeros(3))  # same pads, swapped
    shifted = top @ se3.make_pose(se3.rot_x(np.pi), [0.0, 0.0, 0.005])  # turned and moved along the pads: distinct
    part.grasps.update({"top_turned": turned, "top_turned_shifted": shifted})
    planner = Planner(part, fake_models(), looked_point=LOOK_AT)
    labels = [a.label for a in planner.candidates(released_root(part)) if a.kind == "grasp"]
    assert labels == ["top", "top_turned_shifted"]


def test_place_candidates_put_the_face_on_the_support_with_horizontal_closing_axis():
    part = lplate_part()
    planner = Planner(part, fake_models(), looked_point=LOOK_AT, support_z=0.01)
    root = held_root(part, "plate")
    for a in planner.candidates(root, ["place"]):
        assert abs(a.X_WG[2, 1]) <= 1e-3
        X_WO = a.X_WG @ root.belief.mean
        z = (part.hull_vertices @ X_WO[:3, :3].T + X_WO[:3, 3])[:, 2]
        assert z.min() == pytest.approx(0.01, abs=1e-9)
        assert np.sum(np.abs(z - 0.01) < 1e-9) >= 3  # a whole face, not a vertex


def test_push_candidates_end_four_sigma_inside_the_edge():
    part = cube_part()
    planner = Planner(part, fake_models(), looked_point=LOOK_AT, pusher_half_width=0.0085)
    state = released_root(part)
    for a in planner.candidates(state, ["push"]):
        face = a.X_WG[:3, 3] + 0.0085 * a.X_WG[:3, 2]  # pushing face centre, z_G = push direction
        assert abs(a.X_WG[2, 2]) < 1e-12 and a.X_WG[2, 0] == pytest.approx(-1.0)
        depth = 0.02 - np.abs(face[:2]).max()  # how far inside the 40 mm square outline
        assert depth == pytest.approx(4 * np.sqrt(1e-5 + 0.02**2 * 1e-3 + 0.02**2 * 1e-3), rel=0.3)


def test_candidates_are_deterministic_per_state_and_seed():
    part = lplate_part()
    a = Planner(part, fake_models(), looked_point=LOOK_AT, seed=3, n_touch=4)
    b = Planner(part, fake_models(), looked_point=LOOK_AT, seed=3, n_touch=4)
    root = held_root(part, "plate")
    ca, cb = a.candidates(root), b.candidates(root)
    assert [x.label for x in ca] == [x.label for x in cb]
    assert all(np.array_equal(x.X_WG, y.X_WG) for x, y in zip(ca, cb, strict=True))
    assert kinds_of(ca)["touch"] == 4


# ------------------------------------------------------------------------------------------ search rules
def test_plans_end_grasped_and_single_extrinsic_action_has_no_plan():
    part = lplate_part()
    planner = Planner(part, fake_models(), looked_point=LOOK_AT, n_touch=3)
    plans = planner.best_per_depth(held_root(part, "plate"), 3, "extrinsic")
    assert plans[0] is not None and plans[0].kinds == []
    assert plans[1] is None  # a place or a push leaves the part on the table
    for k in (2, 3):
        assert plans[k] is not None and len(plans[k].steps) == k
        assert plans[k].final_state.grasped and plans[k].kinds[-1] == "grasp"
    assert plans[2].kinds == ["place", "grasp"]
    assert plans[3].kinds == ["place", "push", "grasp"]  # push is the strongest fake
    # scores are those of the final states
    assert plans[3].score == pytest.approx(planner.score(plans[3].final_state))


def test_action_set_filters():
    part = lplate_part()
    planner = Planner(part, fake_models(), looked_point=LOOK_AT, n_touch=3)
    root = held_root(part, "plate")
    assert resolve_action_set("static") == {"touch", "look"}
    assert resolve_action_set("extrinsic") == {"place", "grasp", "push"}
    with pytest.raises(PlannerError, match="unknown action set"):
        resolve_action_set("some")
    for name, allowed in (("static", {"touch", "look"}), ("extrinsic", {"place", "grasp", "push"})):
        for p in planner.best_per_depth(root, 3, name):
            if p is not None:
                assert set(p.kinds) <= allowed
    assert {a.kind for a in planner.candidates(root, ["look"])} == {"look"}


def test_all_is_never_worse_than_either_subset():
    part = lplate_part()
    planner = Planner(part, fake_models(), looked_point=LOOK_AT, n_touch=3, seed=5)
    root = held_root(part, "plate")
    best = {s: planner.best_per_depth(root, 3, s) for s in ("extrinsic", "static", "all")}
    for k in range(4):
        subset = [best[s][k].score for s in ("extrinsic", "static") if best[s][k] is not None]
        assert best["all"][k] is not None
        assert best["all"][k].score <= min(subset) + 1e-15


def test_invalid_actions_are_never_chosen():
    part = lplate_part()
    probe = Planner(part, fake_models(), looked_point=LOOK_AT, n_touch=3)
    root = held_root(part, "plate")
    best_place = probe.best_per_depth(root, 2, "extrinsic")[2].actions[0]
    # make that place fail for one particle: the planner must pick another face
    models = fake_models(place=fake_model(0.3, fail_labels=[best_place.X_WG]))
    planner = Planner(part, models, looked_point=LOOK_AT, n_touch=3)
    plan = planner.best_per_depth(root, 2, "extrinsic")[2]
    assert plan is not None and not np.array_equal(plan.actions[0].X_WG, best_place.X_WG)
    assert planner.stats.invalid >= 1 and planner.stats.reasons["fake failure"] >= 1
    # a validity check rejecting every look removes look from all plans
    vetoed = Planner(part, fake_models(), looked_point=LOOK_AT, n_touch=3, validity=lambda s, a: a.kind != "look")
    for p in vetoed.best_per_depth(root, 2, "static"):
        assert p is not None and "look" not in p.kinds
    assert vetoed.stats.rejected_by_validity > 0


def test_model_errors_make_the_action_invalid():
    part = lplate_part()

    def broken(belief, X_WG, rng):
        raise ValueError("The object cannot be grasped")

    planner = Planner(part, fake_models(grasp=broken), looked_point=LOOK_AT, n_touch=3)
    plans = planner.best_per_depth(held_root(part, "plate"), 3, "extrinsic")
    assert plans[2] is None and plans[3] is None
    assert planner.stats.reasons["The object cannot be grasped"] > 0


def test_determinism_and_memoisation():
    part = lplate_part()
    root = held_root(part, "plate")

    def run(seed: int):
        planner = Planner(part, fake_models(), looked_point=LOOK_AT, n_touch=3, seed=seed)
        plans = planner.best_per_depth(root, 3, "all")
        return planner, [(p.score, [a.label for a in p.actions], [a.X_WG for a in p.actions]) for p in plans]

    p1, r1 = run(1)
    _, r2 = run(1)
    for (s1, l1, X1), (s2, l2, X2) in zip(r1, r2, strict=True):
        assert s1 == s2 and l1 == l2 and all(np.array_equal(a, b) for a, b in zip(X1, X2, strict=True))
    _, r3 = run(2)
    assert [s for s, _, _ in r3] != [s for s, _, _ in r1]  # the seed matters (jittered fakes)
    evaluations = p1.stats.evaluations
    p1.best_per_depth(root, 3, "all")
    assert p1.stats.evaluations == evaluations  # everything memoised



def test_a_non_finite_state_cannot_be_made():
    X = np.eye(4)
    X[0, 3] = np.nan
    with pytest.raises(PlannerError, match="PlannerState X_WG contains NaN or infinite entries"):
        PlannerState(PoseBelief(np.eye(4), SIGMA0, "W"), X, False)


def test_uniform_cost_search_goal_depth_limit_and_cost():
    part = lplate_part()
    planner = Planner(part, fake_models(), looked_point=LOOK_AT, n_touch=3)
    root = held_root(part, "plate")
    root_score = planner.score(root)
    assert planner.search(root, threshold=np.inf).kinds == []  # the root is already a goal
    plan = planner.search(root, threshold=0.4 * root_score)
    assert plan is not None and plan.final_state.grasped and plan.score < 0.4 * root_score
    assert len(plan.steps) == 2  # place→grasp (0.3·0.5) beats three looks (0.8³) and is shallower
    assert planner.search(root, threshold=1e-9, max_depth=3) is None
    # an expensive place steers the search to sensing only
    costly = planner.search(root, threshold=0.6 * root_score,
                            cost=lambda s, a: 100.0 if a.kind == "place" else 1.0)
    assert costly is not None and set(costly.kinds) <= {"touch", "look"}
    # a goal pose far away is unreachable
    far = se3.make_pose(np.eye(3), [1.0, 1.0, 1.0])
    assert planner.search(root, goal=pose_goal(far, 0.01, 0.1), max_depth=2) is None


def test_bad_input_raises():
    part = lplate_part()
    with pytest.raises(PlannerError, match="unknown action kind"):
        Action("wiggle", np.eye(4))
    with pytest.raises(PlannerError, match="4x4"):
        Action("look", np.eye(3))
    with pytest.raises(PlannerError, match="frame 'G'"):
        PlannerState(PoseBelief(np.eye(4), SIGMA0, "W"), np.eye(4), True)
    with pytest.raises(PlannerError, match="looked_point"):
        Planner(part, fake_models())
    planner = Planner(part, fake_models(), looked_point=LOOK_AT)
    with pytest.raises(PlannerError, match="needs the part held"):
        planner.apply(released_root(part), Action("look", np.eye(4)))


def test_screened_extrinsic_models_equal_the_action_updates():
    """The planner's early-exit models give the actions' own results: same belief when valid, invalid when the
    update has a failing particle; calling them is the plain update (failures dropped)."""
    from uamp_drake.actions.grasp import grasp_update
    from uamp_drake.actions.place import place_update
    from uamp_drake.actions.push import push_update
    from uamp_drake.gripper import GripperModel
    from uamp_drake.planner import screened_extrinsic_models

    part = lplate_part()
    gripper = GripperModel()
    screened = screened_extrinsic_models(part, gripper=gripper, n_particles=40, screen=5)
    plain = {
        "place": lambda b, X, rng: place_update(part, b, X, n_particles=40, rng=rng),
        "grasp": lambda b, X, rng: grasp_update(part, b, X, gripper=gripper, n_particles=40, rng=rng),
        "push": lambda b, X, rng: push_update(part, b, X, gripper=gripper, n_particles=40, rng=rng),
    }
    planner = Planner(part, screened, seed=1)
    root = held_root(part, "plate")
    seen = {True: 0, False: 0}
    for place in planner.candidates(root):
        nxt = planner.apply(root, place)
        pairs = [(root.belief, place)]
        if nxt.valid:
            world = nxt.state.belief
            pairs += [(world.transformed(se3.inverse(a.X_WG), "G"), a) for a in planner.candidates(nxt.state)]
        for belief, action in pairs:
            ref = plain[action.kind](belief, action.X_WG, np.random.default_rng(4))
            got = screened[action.kind].screened(belief, action.X_WG, np.random.default_rng(4))
            full = screened[action.kind](belief, action.X_WG, np.random.default_rng(4))
            assert got.valid == ref.valid
            assert np.array_equal(full.failed, ref.failed) and full.reasons == ref.reasons
            if ref.valid:
                assert np.array_equal(got.belief.mean, ref.belief.mean)
                assert np.array_equal(got.belief.cov, ref.belief.cov)
            seen[ref.valid] += 1
    assert seen[True] >= 3
    # a grasp 1 m away from the part closes on nothing: invalid after the screen, like the full update
    released = PlannerState(PoseBelief(np.eye(4), SIGMA0, "W"), np.eye(4), False)
    away = se3.make_pose(se3.rot_y(np.pi / 2), [1.0, 0.0, 0.003])
    belief = released.belief.transformed(se3.inverse(away), "G")
    got = screened["grasp"].screened(belief, away, np.random.default_rng(0))
    assert not got.valid and len(got.failed) == 5 and got.reasons == ("The object cannot be grasped",)
    assert not plain["grasp"](belief, away, np.random.default_rng(0)).valid


def test_parallel_enumeration_equals_serial():
    part = lplate_part()
    root = held_root(part, "plate")
    serial = Planner(part, fake_models(), looked_point=LOOK_AT, seed=5, n_touch=3)
    forked = Planner(part, fake_models(), looked_point=LOOK_AT, seed=5, n_touch=3)
    a = serial.best_per_depth(root, 3, "all")
    b = forked.best_per_depth(root, 3, "all", processes=2)
    for pa, pb in zip(a, b, strict=True):
        assert [x.label for x in pa.actions] == [x.label for x in pb.actions]
        assert pa.score == pb.score
    assert forked.stats.evaluations == serial.stats.evaluations > 0
    with pytest.raises(PlannerError):
        forked.best_per_depth(root, 2, processes=0)
