"""Experiments: calibration statistics on synthetic data with known answers, the trial pool, and seeded small-N
campaigns of ``uamp simulate bearing-plate`` (§V) and ``uamp simulate pick-place`` (§VI, panel_motor) whose
thresholds follow the measured N = 100 rates, so a regression fails them."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from uamp_drake import se3
from uamp_drake.belief import PoseBelief
from uamp_drake.experiments import _trials
from uamp_drake.experiments.calibration import (
    TWO_SIGMA_GAUSSIAN,
    Outcome,
    axis_coverage,
    body_errors,
    calibration_table,
    format_table,
    nees,
)


def _mean_pose() -> np.ndarray:
    return se3.xyzrpy_to_matrix(np.array([0.4, -0.1, 0.02, 0.3, -0.2, 1.0]))


def _outcomes(cov_pred: np.ndarray, cov_true: np.ndarray, n: int, seed: int, kind: str = "grasp") -> list[Outcome]:
    """Truths drawn (right perturbation, body frame) from ``cov_true``; predictions claim ``cov_pred`` (body)."""
    rng = np.random.default_rng(seed)
    X = _mean_pose()
    A = se3.adjoint(X)
    predicted = PoseBelief(X, A @ cov_pred @ A.T, "W")  # world cov whose body_cov is cov_pred
    L = np.linalg.cholesky(cov_true + 1e-30 * np.eye(6))
    xi = rng.standard_normal((n, 6)) @ L.T
    truths = X @ se3.exp(xi)
    return [Outcome(kind, predicted, T) for T in truths]


FULL = np.diag([1e-6, 4e-6, 2.5e-7, 1e-4, 4e-4, 9e-4])  # 1, 2, 0.5 mm; 10, 20, 30 mrad


def test_honest_gaussian_is_calibrated() -> None:
    table = calibration_table(_outcomes(FULL, FULL, 4000, 0))
    row = table["kinds"]["grasp"]
    for axis, frac in row["within_2sigma"].items():
        assert abs(frac - TWO_SIGMA_GAUSSIAN) < 0.015, (axis, frac)
    assert row["nees_n"] == 4000
    assert row["nees_mean"] == pytest.approx(6.0, abs=0.25)
    np.testing.assert_allclose(list(row["predicted_sigma"].values()), np.sqrt(np.diag(FULL)) * 1e3, rtol=1e-6)


def test_overconfident_belief_is_detected() -> None:
    row = calibration_table(_outcomes(FULL, 4 * FULL, 4000, 1))["kinds"]["grasp"]  # true σ twice the claim
    expected = math.erf(1 / math.sqrt(2))  # P(|z| <= 1)
    for frac in row["within_2sigma"].values():
        assert abs(frac - expected) < 0.03  # 4 standard errors at n = 4000
    assert row["nees_mean"] == pytest.approx(24.0, rel=0.06)


def test_collapsed_axes_use_the_floor_and_skip_nees() -> None:
    pred = np.diag([1e-6, 0.0, 0.0, 1e-4, 0.0, 0.0])
    true = np.diag([1e-6, (0.05e-3) ** 2, (0.5e-3) ** 2, 1e-4, (0.05e-3) ** 2, 0.0])
    row = calibration_table(_outcomes(pred, true, 3000, 2))["kinds"]["grasp"]
    w = row["within_2sigma"]
    assert w["y"] > 0.999 and w["pitch"] > 0.999  # 0.05 mm / mrad errors: inside the 2 × 0.1 floor
    assert w["z"] == pytest.approx(math.erf(0.4 / math.sqrt(2)), abs=0.03)  # 0.5 mm errors vs a 0.2 mm bound
    assert w["yaw"] == 1.0
    assert row["nees_mean"] is None and row["nees_n"] == 0
    assert row["collapsed"]["y"] == 1.0 and row["collapsed"]["x"] == 0.0


def test_body_errors_and_helpers() -> None:
    X = _mean_pose()
    xi = np.array([1e-3, -2.5e-3, 3e-3, 0.01, -0.025, 0.03])
    np.testing.assert_allclose(body_errors(X[None], (X @ se3.exp(xi))[None])[0], xi, atol=1e-12)
    with pytest.raises(ValueError, match="both be"):
        body_errors(X[None], np.stack([X, X]))
    cov = np.diag([1e-6] * 3 + [1e-4] * 3)
    assert axis_coverage(xi[None], cov[None]).tolist() == [[True, False, False, True, False, False]]
    assert nees(xi[None], cov[None])[0] == pytest.approx(float(xi @ np.linalg.solve(cov, xi)))
    with pytest.raises(ValueError, match="floors"):
        calibration_table([], floors=np.zeros(6))
    text = format_table(calibration_table(_outcomes(FULL, FULL, 50, 3, "push")))
    assert "push" in text and "NEES" in text


def test_campaign_step_logs_give_the_known_calibration_and_skip_invalid_steps() -> None:
    """The campaigns' path (`_trials.step_outcomes` on per-step logs, then `calibration_table`): honest Gaussian
    outcomes with a known correlated body covariance give ≈ 95.4 % within ±2σ per axis and mean NEES ≈ 6 (the dof).
    Steps after one that is not "ok" (e.g. an invalid, over-confident update) never reach the table."""
    rng = np.random.default_rng(5)
    X = _mean_pose()
    L = np.linalg.cholesky(FULL)
    corr = np.eye(6)
    corr[0, 4] = corr[4, 0] = corr[1, 3] = corr[3, 1] = 0.6  # x with pitch, y with roll
    cov_body = L @ corr @ L.T
    cov_W = se3.adjoint(X) @ cov_body @ se3.adjoint(X).T
    truths = X @ se3.exp(rng.multivariate_normal(np.zeros(6), cov_body, size=3000))
    tiny = (1e-6 * cov_W).tolist()  # claims 1000 times less spread: would ruin coverage if counted

    def steps(T: np.ndarray) -> list[dict]:
        ok = {"kind": "grasp", "status": "ok", "mean_W": X.tolist(), "cov_W": cov_W.tolist(), "X_WO": T.tolist()}
        bad = {"kind": "touch", "status": "update invalid", "mean_W": X.tolist(), "cov_W": tiny, "X_WO": T.tolist()}
        after = {**ok, "kind": "place", "cov_W": tiny}
        return [ok, bad, after]

    results = [_trials.TrialResult(i, True, {"steps": steps(T)}) for i, T in enumerate(truths)]
    results.append(_trials.TrialResult(len(truths), False, None, "RuntimeError: raised"))
    outcomes = _trials.step_outcomes(results)
    assert len(outcomes) == len(truths) and {o.kind for o in outcomes} == {"grasp"}
    row = calibration_table(outcomes)["kinds"]["grasp"]
    se = math.sqrt(TWO_SIGMA_GAUSSIAN * (1 - TWO_SIGMA_GAUSSIAN) / len(truths))  # 0.0038
    for axis, frac in row["within_2sigma"].items():
        assert abs(frac - TWO_SIGMA_GAUSSIAN) < 4 * se, (axis, frac)
    assert row["nees_n"] == len(truths)
    assert row["nees_mean"] == pytest.approx(6.0, abs=4 * math.sqrt(12 / len(truths)))  # χ²₆: variance 12
    np.testing.assert_allclose(list(row["predicted_sigma"].values()), np.sqrt(np.diag(cov_body)) * 1e3, rtol=1e-9)


# ---------------------------------------------------------------------------------------------------- pool
def _fail_on_odd(x: int) -> int:
    if x % 2:
        raise RuntimeError(f"odd {x}")
    return x * x


def test_trial_rng_is_reproducible_and_independent() -> None:
    a = _trials.trial_rng(3, 5).standard_normal(4)
    np.testing.assert_array_equal(a, _trials.trial_rng(3, 5).standard_normal(4))
    assert not np.allclose(a, _trials.trial_rng(3, 6).standard_normal(4))
    with pytest.raises(ValueError):
        _trials.trial_rng(0, -1)


@pytest.mark.parametrize("workers", [1, 2])
def test_run_trials_reports_every_failure(workers: int) -> None:
    if workers > 1 and len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs two cores")
    results, info = _trials.run_trials(_fail_on_odd, [(i, i) for i in range(6)], workers=workers, progress=False)
    assert [r.trial for r in results] == list(range(6))
    assert [r.value for r in results if r.ok] == [0, 4, 16]
    failures = _trials.failure_records(results)
    assert [f["trial"] for f in failures] == [1, 3, 5]
    assert all("RuntimeError: odd" in f["reason"] for f in failures)
    assert info.workers == workers
    if workers > 1:
        assert {r.core for r in results} <= set(info.cores)  # each worker pinned to one core
        assert all(r.core is not None for r in results)
    with pytest.raises(ValueError):
        _trials.run_trials(_fail_on_odd, [], workers=0)


# ------------------------------------------------------------------------------------------- smoke runs
def test_bearing_plate_prior_and_sequence() -> None:
    from uamp_drake.experiments import bearing_plate as bp
    from uamp_drake.parts import get_part

    part = get_part(bp.PART)
    X = bp.nominal_pose(part)
    lo, hi = part.mesh.bounds
    assert np.allclose((X[:3, :3] @ lo + X[:3, 3])[2], 0.0)
    prior = bp.prior_belief(part, X)
    np.testing.assert_allclose(prior.transformed(np.eye(4), "W").cov[:3, :3].diagonal()[2], 0.0, atol=1e-15)
    seq = bp.plan_sequence(part, prior, method="paper")
    assert seq.kinds == ["grasp", "place", "push"]
    assert seq.predicted[-1].score() < 1e-3 < seq.predicted[1].score()  # only the push removes x
    with pytest.raises(ValueError, match="method"):
        bp.plan_sequence(part, prior, method="guess")


#: §V at N = 100 (docs/EXPERIMENTS.md): planned 100/100, control 18/100. Seeded small-N thresholds that a
#: regression breaks: every planned trial succeeds, the control (the same grasp and place, no push) at most half.
BEARING_PLATE_TRIALS = 6
#: §VI panel_motor at N = 100: 100/100 within 1 mm. Small N: every trial within 1 mm.
PICK_PLACE_TRIALS = 4


def test_bearing_plate_planned_sequence_beats_the_control(tmp_path) -> None:
    """Seeded §V campaign through the CLI (planner's sequence, two workers); breaking the planned sequence (e.g.
    running the control's grasp → place as the plan) fails the planned-arm threshold."""
    from uamp_drake.cli import main

    out, png = tmp_path / "bp.json", tmp_path / "bp.png"
    code = main(["simulate", "bearing-plate", "--trials", str(BEARING_PLATE_TRIALS), "--workers", "2",
                 "--json", str(out), "--plot", str(png), "--no-progress"])
    assert code == 0
    r = json.loads(out.read_text())
    assert r["trials"] == BEARING_PLATE_TRIALS and r["method"] == "planner"
    assert [s["kind"] for s in r["sequence"]] == ["grasp", "place", "push"] and r["control_sequence"] == ["grasp",
                                                                                                        "place"]
    assert r["success_rate"] == 1.0 and r["failures"] == [], r["failures"]
    assert r["control_success_rate"] <= 0.5, r["control_failures"]
    assert len(r["control_failures"]) == round((1 - r["control_success_rate"]) * BEARING_PLATE_TRIALS)
    assert all("exceed" in f["reason"] for f in r["control_failures"])  # the holes missed; no step failed
    # every closed-loop step passed the estimator's validity rules and feeds the calibration table
    assert {k: v["n"] for k, v in r["calibration"]["kinds"].items()} == dict.fromkeys(
        ("grasp", "place", "push"), BEARING_PLATE_TRIALS)
    assert r["wall_time_s"] > 0 and r["trials_per_minute"] > 0 and r["real_time_factor"] > 0
    assert png.stat().st_size > 1000


def test_pick_place_panel_motor_lands_every_trial_within_1_mm(tmp_path) -> None:
    """Seeded §VI campaign of panel_motor through the CLI: planned grasp → place → push, pick, place at the target."""
    from uamp_drake.cli import main

    out = tmp_path / "pp.json"
    code = main(["simulate", "pick-place", "--part", "panel_motor", "--trials", str(PICK_PLACE_TRIALS),
                 "--workers", "2", "--json", str(out), "--no-progress"])
    assert code == 0
    r = json.loads(out.read_text())
    p = r["per_part"]["panel_motor"]
    assert p["trials"] == PICK_PLACE_TRIALS and p["threshold_met"]
    assert [s["kind"] for s in p["sequence"]] == ["grasp", "place", "push", "grasp", "place"]
    assert p["success_rate"] == 1.0 and p["failures"] == [], p["failures"]
    assert p["error_mm"]["max"] < 1.0
    assert r["trials"] == PICK_PLACE_TRIALS and r["wall_time_s"] > 0
    steps = {"grasp": 2, "place": 2, "push": 1}  # per trial; every step passed the validity rules
    assert {k: v["n"] for k, v in r["calibration"]["kinds"].items()} == {
        k: m * PICK_PLACE_TRIALS for k, m in steps.items()}


# ------------------------------------------------------------------------------------- place stability
def test_round_part_on_its_side_rolls_rather_than_topples() -> None:
    """A 48-gon rod lying on a facet: as a plain part it tips onto the next facet at π/48; as a part symmetric
    about x that is a roll about its own axis, and only tipping over the ends (atan(L/2 / apothem)) counts."""
    import trimesh

    from uamp_drake.feasibility import resting_tipping_angle
    from uamp_drake.part import Part

    n, r, length = 48, 0.005, 0.075
    mesh = trimesh.creation.cylinder(radius=r, height=length, sections=n)
    mesh.apply_transform(se3.xyzrpy_to_matrix(np.array([0, 0, 0, 0, np.pi / 2, 0])))  # axis along x
    apothem = r * np.cos(np.pi / n)
    plain = Part.from_mesh(mesh, units="m", name="rod")
    round_ = Part.from_mesh(mesh, units="m", name="rod", symmetric_x=True)
    verts = np.asarray(plain.hull_vertices)
    rim = verts[np.hypot(verts[:, 1], verts[:, 2]) > r / 2]
    phi = np.unique(np.round(np.arctan2(rim[:, 2], rim[:, 1]), 9))  # vertex directions about x
    X_side = np.eye(4)
    X_side[:3, :3] = se3.rot_x(-np.pi / 2 - (phi[0] + phi[1]) / 2)  # the facet between two of them faces -z
    X_side[2, 3] = -float((verts @ X_side[:3, :3].T)[:, 2].min())
    # support = the facet alone (the default 1 mm tolerance would take in the neighbouring facets)
    assert resting_tipping_angle(plain, X_side, tol=1e-6) == pytest.approx(np.pi / n, rel=1e-3)
    assert resting_tipping_angle(round_, X_side, tol=1e-6) == pytest.approx(np.arctan2(length / 2, apothem),
                                                                             rel=1e-3)
    X_end = np.eye(4)
    X_end[:3, :3] = se3.rot_y(np.pi / 2)  # standing on its end, x_O vertical: the rule does not apply
    X_end[2, 3] = -float((verts @ X_end[:3, :3].T)[:, 2].min())
    assert resting_tipping_angle(round_, X_end) == pytest.approx(resting_tipping_angle(plain, X_end))
    assert resting_tipping_angle(round_, X_end) < 0.2


def test_shaft_plan_ends_with_a_valid_place_at_the_target() -> None:
    """Regression: the shaft's plan used to end held from the top (shaft standing on its 10 mm end, which topples)
    and the target place (lying down) then put the pads into the table."""
    from uamp_drake.experiments import pick_place as pp
    from uamp_drake.feasibility import MIN_PLACE_TIPPING_ANGLE, resting_tipping_angle
    from uamp_drake.parts import get_part

    part = get_part("shaft")
    P = pp.set_pose(part)
    target = se3.xyzrpy_to_matrix(np.r_[pp.TARGET_OFFSET, 0, 0, 0]) @ P
    seq, n_planned, score = pp.plan_pick_place(part, pp.planning_prior(part, P), target)
    assert score < pp.THRESHOLD and 1 <= n_planned < len(seq.actions)
    assert seq.kinds[-2:] == ["grasp", "place"] and seq.actions[-1].label == "target"
    held = [None, *seq.predicted[:-1]]
    for a, before in zip(seq.actions, held, strict=True):
        if a.kind == "place":
            assert resting_tipping_angle(part, a.X_WG @ before.mean) >= MIN_PLACE_TIPPING_ANGLE
    np.testing.assert_allclose(seq.actions[-1].X_WG @ seq.predicted[-2].mean, target, atol=1e-9)
