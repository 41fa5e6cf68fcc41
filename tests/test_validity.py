"""The shared validity rules of a belief update (uamp_drake.validity), in the planner and in the Drake estimator."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from uamp_drake.systems.actions import ActionRecord
from uamp_drake.systems.estimator import BeliefEstimator, EstimatorState

from uamp_drake import se3
from uamp_drake.actions.result import ActionResult
from uamp_drake.actions.touch import touch_candidates
from uamp_drake.belief import LikelihoodSumZeroError, PoseBelief
from uamp_drake.part import Part
from uamp_drake.planner import Action, Planner, PlannerState
from uamp_drake.planner_setup import SIGMA0, gripper_pointing_down
from uamp_drake.validity import (
    STARVED,
    covariance_rank,
    judge_update,
    update_with_retries,
)

FULL = np.diag([1e-6] * 3 + [1e-4] * 3)
R_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # x_G = -z_W, y_G = y_W


def _result(cov: np.ndarray, failed: int = 0, n: int = 10) -> ActionResult:
    mask = np.arange(n) < failed
    return ActionResult.from_failures(PoseBelief(np.eye(4), cov, "G"), mask, np.where(mask, "slipped", ""))


def test_rules_failing_particles_rank_loss_and_errors() -> None:
    prior = PoseBelief(np.eye(4), FULL, "G")
    ok = judge_update("touch", prior, lambda: _result(0.5 * FULL))
    assert ok.valid and ok.reasons == () and ok.belief is not None and ok.n_particles == 10
    some = judge_update("grasp", prior, lambda: _result(0.5 * FULL, failed=2))
    assert not some.valid and some.reasons == ("slipped",) and some.failure_fraction == pytest.approx(0.2)
    assert some.belief is None and not some.starved  # the survivors' fit is not offered
    rank4 = np.diag([1e-6, 1e-6, 0, 1e-4, 1e-4, 0])
    starved = judge_update("look", prior, lambda: _result(rank4))
    assert starved.reasons == (STARVED,) and starved.starved and starved.belief is None
    assert judge_update("place", prior, lambda: _result(rank4)).valid  # an extrinsic action may remove axes
    assert judge_update("touch", PoseBelief(np.eye(4), rank4, "G"), lambda: _result(rank4)).valid  # no loss

    def raises():
        raise LikelihoodSumZeroError()

    typed = judge_update("touch", prior, raises)
    assert typed.starved and typed.reasons == ("The sum of likelihoods is 0",) and typed.failure_fraction == 1.0
    assert not judge_update("grasp", prior, raises).starved  # starvation is a sensing notion

    def bug():
        raise KeyError("not an update error")

    with pytest.raises(KeyError):
        judge_update("grasp", prior, bug)
    assert covariance_rank(rank4) == 4 and covariance_rank(FULL) == 6


def test_retries_double_the_particles_until_the_fit_keeps_its_rank() -> None:
    prior = PoseBelief(np.eye(4), FULL, "G")
    calls: list[int] = []

    def run(n: int) -> ActionResult:  # starved below 40 particles
        calls.append(n)
        return _result(FULL if n >= 40 else np.diag([1e-6] * 3 + [0.0] * 3), n=n)

    v = update_with_retries("touch", prior, run, 10, 1280)
    assert calls == [10, 20, 40] and v.valid and v.attempts == 3 and v.n_particles == 40
    calls.clear()
    v = update_with_retries("touch", prior, run, 10, 39)
    assert calls == [10, 20] and v.reasons == (STARVED,) and v.attempts == 2
    calls.clear()
    v = update_with_retries("grasp", prior, lambda n: (calls.append(n), _result(FULL, failed=1, n=n))[1], 10, 1280)
    assert calls == [10] and v.reasons == ("slipped",)  # failing particles are not retried
    with pytest.raises(ValueError, match="n_particles <= max_particles"):
        update_with_retries("touch", prior, run, 20, 10)


def test_the_planner_rejects_what_the_rules_reject() -> None:
    """The planner's transitions follow `judge_update`: reasons and failure fraction of the same verdict."""
    part = Part.from_mesh(trimesh.creation.box((0.04, 0.02, 0.03)), units="m", name="box")
    outcomes = {"rank": _result(np.diag([1e-6] * 3 + [0.0] * 3)), "fail": _result(FULL, failed=3)}
    for name, result in outcomes.items():
        planner = Planner(part, {"touch": lambda b, X, rng, r=result: r})
        state = PlannerState(PoseBelief(np.eye(4), FULL, "G"), np.eye(4), True)
        tr = planner.apply(state, Action("touch", np.eye(4)))
        verdict = judge_update("touch", state.belief, lambda r=result: r)
        assert not tr.valid and tr.reasons == verdict.reasons and tr.failure_fraction == verdict.failure_fraction
        assert tr.reasons == ((STARVED,) if name == "rank" else ("slipped",))


# ------------------------------------------------------------------------------------------ estimator
@pytest.fixture(scope="module")
def box() -> Part:
    return Part.from_mesh(trimesh.creation.box((0.04, 0.02, 0.03)), units="m", name="box")


def _record(action: Action, X_measured: np.ndarray | None = None) -> ActionRecord:
    return ActionRecord(action=action, t_start=1.0, t_end=2.0, X_WG_measured=X_measured)


def test_estimator_flags_a_grasp_with_failing_particles_and_keeps_the_prior(box) -> None:
    """A ±0.3 rad yaw prior: about a sixth of the particles cannot be grasped. The survivors' fit used to be
    accepted (the failure fraction only logged); now the update is invalid, with its reasons, and the prior stays."""
    X_WO0 = se3.make_pose(np.eye(3), [0.45, 0.0, 0.015])
    X_grasp = se3.make_pose(R_DOWN, [0.45, 0.0, 0.005])
    prior = EstimatorState(PoseBelief(X_WO0, np.diag([1e-6, 1e-6, 1e-8, 1e-4, 1e-4, 0.09]), "W"), np.eye(4),
                           False, seed=3)
    est = BeliefEstimator(box, 0, n_particles=100)
    after = est.apply(prior, "grasp", _record(Action("grasp", X_grasp), X_grasp), X_WO0)
    log = after.updates[-1]
    assert log.invalid and after.belief is prior.belief and not after.grasped
    assert 0.05 < log.failure_fraction < 0.5 and "The object cannot be grasped" in log.reasons
    assert log.error.startswith("grasp update invalid: ") and " of 100 particles failed (" in log.error
    assert log.belief is prior.belief and log.n_particles == 100 and log.attempts == 1
    # The same prior with a small yaw spread is a valid grasp.
    fine = EstimatorState(PoseBelief(X_WO0, np.diag([1e-6, 1e-6, 1e-8, 1e-4, 1e-4, 1e-4]), "W"), np.eye(4), False)
    ok = est.apply(fine, "grasp", _record(Action("grasp", X_grasp), X_grasp), X_WO0)
    assert not ok.updates[-1].error and not ok.updates[-1].invalid and ok.grasped


def test_estimator_retries_a_starved_touch_to_full_rank(box) -> None:
    """The issue's case: a box held at the Table I prior (σ 3.2 mm, 32 mrad, full rank) touches the table; with
    10 particles most draws leave fewer weighted particles than dimensions (a singular fit or a typed error)."""
    G0 = gripper_pointing_down()
    G0[2, 3] = 0.2
    belief = PoseBelief(se3.make_pose(se3.rot_y(-np.pi / 2), [-0.01, 0.0, 0.0]), SIGMA0, "G")
    X_touch = touch_candidates(box, belief, G0, support_z=0.0, n_max=10, rng=np.random.default_rng(0))[0]
    record = _record(Action("touch", X_touch), X_touch)
    X_true = X_touch @ belief.mean
    one_shot = BeliefEstimator(box, 0, n_sensing=10, max_sensing=10)
    retried = BeliefEstimator(box, 0, n_sensing=10)
    starved = 0
    for seed in range(6):
        state = EstimatorState(belief, X_touch, True, seed=seed)
        log = one_shot.apply(state, "touch", record, X_true).updates[-1]
        if log.invalid:
            starved += 1
            assert "particle starvation" in log.error or "likelihood" in log.error, log.error
            assert one_shot.apply(state, "touch", record, X_true).belief is belief
        new = retried.apply(state, "touch", record, X_true)
        u = new.updates[-1]
        assert not u.error and covariance_rank(new.belief.cov) == 6, u.error
        assert u.attempts >= 1 and u.n_particles == 10 * 2 ** (u.attempts - 1)
    assert starved >= 4  # measured: 6 of 6 with this box and candidate
