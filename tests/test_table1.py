"""Table I harness: paper data, initial state, aggregation/reasons, JSON shape, plot and the CLI commands."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_planner import LOOK_AT, fake_models, lplate_part  # noqa: I001

from uamp_drake import planner_setup, se3
from uamp_drake.cli import main
from uamp_drake.experiments import table1 as t1
from uamp_drake.planner import Planner

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def test_paper_table_is_complete_and_consistent():
    assert len(t1.PAPER_TABLE1) == 13 and tuple(t1.PAPER_TABLE1) == t1.PART_ORDER
    for sets in t1.PAPER_TABLE1.values():
        # row 0 (no action) is the same for every set; one extrinsic action never ends grasped
        assert sets["all"][0] == sets["extrinsic"][0] == sets["static"][0]
        assert sets["extrinsic"][1] is None
    assert t1.PAPER_TABLE1["motor"]["extrinsic"][2:] == [None, None]
    assert t1.PAPER_TABLE1["base"]["all"][3] == pytest.approx(0.0035)
    assert planner_setup.initial_grasp_name("panel_motor") == "default_grasp"
    assert planner_setup.initial_grasp_name("shaft") == "grasp_1"


def test_initial_state_is_the_grasp_of_the_prior_in_the_gripper_frame():
    part = lplate_part()
    seen = {}

    def grasp(belief, X_WG, rng):
        seen["belief"], seen["X_WG"] = belief, X_WG
        return fake_models()["grasp"](belief, X_WG, rng)

    state, failed = planner_setup.initial_state(part, grasp, np.random.default_rng(0), grasp_name="plate")
    assert state.grasped and state.belief.frame == "G" and failed == 0.0
    np.testing.assert_allclose(seen["belief"].mean, se3.inverse(part.grasps["plate"]))
    np.testing.assert_allclose(seen["belief"].cov, planner_setup.SIGMA0)
    np.testing.assert_allclose(seen["X_WG"][:3, 0], [0, 0, -1], atol=1e-12)  # pointing down
    with pytest.raises(KeyError, match="no grasp"):
        planner_setup.initial_state(part, grasp, np.random.default_rng(0), grasp_name="default_grasp")


def test_load_part_loads_each_part_once():
    from uamp_drake.part import PartError
    from uamp_drake.parts import get_part

    assert planner_setup.load_part("shaft") is planner_setup.load_part("shaft", None) is get_part("shaft")
    with pytest.raises(PartError, match="unknown part 'nothing'"):
        planner_setup.load_part("nothing")


def _fake_result(part, seed: int) -> t1.PartResult:
    planner_models = fake_models()
    return t1.run_part(part, seed=seed, models=planner_models, looked_point=LOOK_AT, pusher_half_width=0.0085)


def test_run_part_and_aggregate_json_shape_and_reasons():
    part = lplate_part()
    part.name = "panel_bearing"  # compare against the paper's column (c)
    part.grasps["default_grasp"] = part.grasps["plate"]
    results = [_fake_result(part, s) for s in (0, 1)]
    report = t1.aggregate(results, 1.5, [0, 1])
    assert report["wall_time_s"] == 1.5 and report["seeds"] == [0, 1]
    cell = report["parts"]["panel_bearing"]["extrinsic"]
    assert len(cell["scores"]) == 4 and cell["scores"][1] is None
    assert cell["sequences"][2] == ["place", "grasp"]
    assert len(cell["per_seed"]["scores"]) == 2 and len(cell["spread"]) == 4
    assert cell["paper"] == t1.PAPER_TABLE1["panel_bearing"]["extrinsic"]
    # the fakes never reach zero: the extrinsic rows 2-3 (paper 0.0549 / 0.0000) differ at row 3 only
    assert any("extrinsic, 3 action(s): paper 0.0000" in r for r in cell["differences"])
    assert not any("1 action(s)" in r for r in cell["differences"])
    # the static fakes never reach zero, like the paper: no reason for the static column
    assert report["parts"]["panel_bearing"]["static"]["differences"] == []
    assert cell["note"] == t1.CELL_NOTES[("panel_bearing", "extrinsic")]
    assert "note" not in report["parts"]["panel_bearing"]["static"]
    # a saved report gets the same differences and notes back
    saved = json.loads(json.dumps(report))
    for c in saved["parts"]["panel_bearing"].values():
        if isinstance(c, dict):
            c.pop("differences", None)
            c.pop("note", None)
    refreshed = t1.refresh_differences(saved)["parts"]["panel_bearing"]["extrinsic"]
    assert refreshed["differences"] == cell["differences"] and refreshed["note"] == cell["note"]
    text = t1.format_table(report)
    assert "panel_beari" in text and "(0.0549)" in text


def test_all_never_worse_than_subsets_in_run_part():
    part = lplate_part()
    part.grasps["grasp_1"] = part.grasps["plate"]
    r = _fake_result(part, 3)
    for k in range(4):
        subset = [r.scores[s][k] for s in ("extrinsic", "static") if r.scores[s][k] is not None]
        assert r.scores["all"][k] <= min(subset)


def test_plot_writes_a_png(tmp_path):
    part = lplate_part()
    part.name = "panel_bearing"
    part.grasps["default_grasp"] = part.grasps["plate"]
    report = t1.aggregate([_fake_result(part, 0)], 0.1, [0])
    out = tmp_path / "fig4.png"
    t1.plot_fig4(report, out)
    assert out.stat().st_size > 1000 and out.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.skipif(not (SHARED / "wrs2020").is_dir(), reason="needs ../shared/wrs2020")
def test_plan_command_json_on_real_cad(capsys):
    code = main(["plan", "--part", "idler_pin", "--cad", str(SHARED / "wrs2020"), "--actions", "static",
                 "--depth", "2", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["part"] == "idler_pin" and out["action_set"] == "static"
    assert [p["depth"] for p in out["plans"]] == [0, 1, 2]
    assert out["plans"][0]["actions"] == [] and out["plans"][0]["steps"] == []
    two = out["plans"][2]
    assert len(two["actions"]) == 2 and set(two["actions"]) <= {"touch", "look"} and len(two["steps"]) == 2
    step = two["steps"][-1]
    assert set(step) == {"action", "gripper_pose", "score", "sigma_t_mm", "sigma_r_mrad"}
    assert len(step["gripper_pose"]) == 6 and len(step["sigma_t_mm"]) == 3
    assert step["score"] == pytest.approx(two["score"])
    # static actions reduce but never eliminate
    assert 1e-3 < two["score"] <= out["plans"][1]["score"] <= out["plans"][0]["score"]


@pytest.mark.skipif(not (SHARED / "wrs2020").is_dir(), reason="needs ../shared/wrs2020")
def test_table1_command_on_one_part(tmp_path, capsys):
    path = tmp_path / "t1.json"
    code = main(["table1", "--cad", str(SHARED / "wrs2020"), "--parts", "idler_pin", "--depth", "1",
                 "--processes", "1", "--json", str(path)])
    assert code == 0
    report = json.loads(path.read_text())
    assert set(report) >= {"wall_time_s", "seeds", "parts"} and report["seeds"] == [0]
    for s in ("all", "extrinsic", "static"):
        cell = report["parts"]["idler_pin"][s]
        assert len(cell["scores"]) == 2 and len(cell["sequences"]) == 2
        for k, seq in enumerate(cell["sequences"]):
            assert (seq is None) == (cell["scores"][k] is None)
            if seq is not None:
                assert len(seq) == k
    assert report["parts"]["idler_pin"]["extrinsic"]["scores"][1] is None
    assert "Table I" in capsys.readouterr().out


def test_lplate_known_good_sequence_is_found_with_real_models():
    """A released L-plate (planar uncertainty): grasp → place → push → grasp removes all uncertainty (paper §V)."""
    from test_planner import top_down, trimesh

    from uamp_drake.belief import PoseBelief
    from uamp_drake.part import Part
    from uamp_drake.planner import PlannerState

    plate = trimesh.creation.box([0.116, 0.09, 0.005])
    plate.apply_translation([0.058, 0.045, 0.0025])
    flange = trimesh.creation.box([0.116, 0.005, 0.025])
    flange.apply_translation([0.058, 0.0025, 0.0125])
    mesh = trimesh.boolean.union([plate, flange], engine="manifold")
    part = Part.from_mesh(mesh, units="m", name="lplate", grasps={"flange": top_down([0.058, 0.0025, 0.015])})
    models, _, half_width, validity = planner_setup.standard_setup(part)
    extrinsic = {k: v for k, v in models.items() if k in ("place", "grasp", "push")}
    planner = Planner(part, extrinsic, seed=0, pusher_half_width=half_width, validity=validity)
    # resting on its plate: 2 mm in x and y, 32 mrad in yaw
    root = PlannerState(PoseBelief(np.eye(4), np.diag([4e-6, 4e-6, 0, 0, 0, 1e-3]), "W"), np.eye(4), False)
    plans = planner.best_per_depth(root, 4, "extrinsic")
    assert plans[0] is None and plans[2] is None  # released at the root; grasp→push/place never ends held
    assert plans[1].kinds == ["grasp"] and plans[1].score > 0.04  # the grasp keeps the along-pad uncertainty
    assert plans[4] is not None and plans[4].kinds == ["grasp", "place", "push", "grasp"]
    assert plans[4].score <= 1e-3 and plans[4].final_state.grasped
    # the uniform-cost search stops at the first (shallowest) plan under the threshold
    found = planner.search(root, action_set="extrinsic", max_depth=4, threshold=1e-3)
    assert found is not None and found.score <= 1e-3 and len(found.steps) <= 4


@pytest.mark.skipif(not (SHARED / "wrs2020").is_dir(), reason="needs ../shared/wrs2020")
def test_harness_gripper_admits_the_base_default_grasp_and_round_parts_get_end_face_places():
    """The physical 85 mm opening cannot close across the base; the harness's 150 mm can. A held bearing gets
    its end-face place candidates whatever the few-mrad tilt of its noisy grasp mean."""
    from uamp_drake.gripper import GripperModel
    from uamp_drake.part import load_wrs_parts

    parts = load_wrs_parts(SHARED / "wrs2020", ("base", "bearing"))
    from uamp_drake.planner import default_action_models

    grasp_of = {name: default_action_models(parts["base"], gripper=g, kinds=("grasp",))["grasp"]
                for name, g in (("physical", GripperModel()), ("harness", planner_setup.table1_gripper()))}
    with pytest.raises(RuntimeError, match="every particle"):
        planner_setup.initial_state(parts["base"], grasp_of["physical"], np.random.default_rng(0))
    root, failed = planner_setup.initial_state(parts["base"], grasp_of["harness"], np.random.default_rng(0))
    assert root.grasped and failed < 0.5
    assert planner_setup.table1_gripper().max_opening == planner_setup.TABLE1_MAX_OPENING > GripperModel().max_opening

    bearing = parts["bearing"]
    models, looked_point, half_width, validity = planner_setup.standard_setup(
        bearing, gripper=planner_setup.table1_gripper())
    planner = Planner(bearing, models, looked_point=looked_point, validity=validity, pusher_half_width=half_width)
    for seed in range(3):
        root, _ = planner_setup.initial_state(bearing, models["grasp"], np.random.default_rng([seed, 7]))
        places = [a for a in planner.candidates(root) if a.kind == "place"]
        assert len(places) >= 1
        assert all(abs(a.X_WG[2, 1]) <= 0.02 for a in places)
