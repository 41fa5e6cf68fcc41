"""``uamp demo``: a fast variant (one sensing action, one simulated trial) writes a sensible report folder."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uamp_drake import demo
from uamp_drake.cli import main
from uamp_drake.parts import get_part


def test_demo_fast_variant_writes_the_report(tmp_path, capsys) -> None:
    out = tmp_path / "report"
    rc = main(["demo", "--trials", "1", "--actions", "static", "--depth", "1", "--end", "held", "--out", str(out),
               "--seed", "0"])
    assert rc == 0
    captured = capsys.readouterr()
    line = captured.out.strip().splitlines()
    assert len(line) == 1 and line[0].startswith("uamp demo: panel_bearing: plan ")
    assert "/1 simulated trials succeeded" in line[0]
    assert "demo" in captured.err  # the tqdm bar goes to stderr

    for name in ("plan.json", "belief_plan.png", "belief_executed.png", "uncertainty.png", "recording.html",
                 "trials.json", "summary.md"):
        assert (out / name).is_file(), name
    plan = json.loads((out / "plan.json").read_text())
    assert plan["part"] == "panel_bearing" and plan["action_set"] == "static"
    steps = plan["plan"]["steps"]
    assert len(steps) == 1 and steps[0]["action"] in ("touch", "look")
    assert plan["plan"]["score"] < plan["initial_score"]  # the sensing action reduces the predicted uncertainty
    trials = json.loads((out / "trials.json").read_text())
    assert trials["n_trials"] == 1 and len(trials["trials"]) == 1
    t = trials["trials"][0]
    assert t["steps"][0]["action"] == steps[0]["action"]
    assert np.isfinite(t["final_position_error_mm"]) and t["real_time_factor"] > 0
    assert trials["n_success"] == int(t["success"])
    for png in ("belief_plan.png", "belief_executed.png", "uncertainty.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    html = (out / "recording.html").read_text()
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:500].lower()
    assert len(html) > 100_000  # the recording carries the meshes and the animation
    summary = (out / "summary.md").read_text()
    assert "# uamp demo: panel_bearing" in summary and "| 1 | " in summary


def test_demo_rejects_bad_arguments(capsys) -> None:
    assert main(["demo", "--trials", "-1"]) == 2
    assert main(["demo", "--part", "no_such_part"]) == 2
    assert "unknown part" in capsys.readouterr().err


def test_tipping_angle_prefers_the_flat_rest() -> None:
    from uamp_drake import candidates
    from uamp_drake.feasibility import resting_tipping_angle

    part = get_part("panel_bearing")
    angles = []
    for face in candidates.stable_faces(part):
        X = np.eye(4)
        X[:3, :3] = candidates.rotation_to_down(face.normal)
        X[2, 3] = -(X[:3, :3] @ face.point)[2]
        angles.append(resting_tipping_angle(part, X))
    assert max(angles) > np.radians(45)  # lying on the plate
    assert min(angles) < np.radians(10)  # standing on a 5 mm edge
    cost = demo.stability_cost(part)
    assert cost(None, type("A", (), {"kind": "push"})()) == 1.0


def test_default_plan_places_only_on_stable_rests_and_ends_released() -> None:
    """The default demo plan must be executable: no place on a narrow edge (it topples in simulation)."""
    from uamp_drake.feasibility import MIN_PLACE_TIPPING_ANGLE, resting_tipping_angle

    part = get_part("panel_bearing")
    planner, root, plan, how = demo.plan_demo(part)
    assert how.startswith("cheapest plan ending released")
    assert plan.score < 1e-3 and not plan.steps[-1].state.grasped
    state = root
    for step in plan.steps:
        if step.action.kind == "place":
            assert resting_tipping_angle(part, step.action.X_WG @ state.belief.mean) >= MIN_PLACE_TIPPING_ANGLE
        state = step.state
    assert "place" in plan.kinds

    # the fallback when no plan reaches the threshold: exhaustive, lowest score with the requested end
    one = planner.best_plan(root, 1, action_set="extrinsic", goal=lambda state, score: not state.grasped)
    places = [planner.apply(root, a) for a in planner.candidates(root, ["place"])]
    assert one.kinds == ["place"] and one.score == min(t.score for t in places if t.valid)
    held = planner.best_plan(root, 1, action_set="extrinsic", goal=lambda state, score: state.grasped)
    assert held is None  # held → held takes a grasp after a place
    with pytest.raises(ValueError, match="end"):
        demo.plan_demo(part, end="sideways")
