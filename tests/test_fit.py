"""Input checks and result assembly shared by the extrinsic actions (uamp_drake.actions._fit)."""

import numpy as np
import pytest

from uamp_drake import se3
from uamp_drake.actions import _fit
from uamp_drake.actions._fit import chordal_mean, fit_result, linear_result, validate_inputs
from uamp_drake.belief import BeliefError, MeanNotFoundError, PoseBelief, fit_belief

UNSTABLE = "Unstable after placing"
X0 = se3.xyzrpy_to_matrix(np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6]))


def _turned(axis, angle, X=X0, shift=(0.0, 0.0, 0.0)):
    """``Rot(axis, angle) X`` (world-frame turn), translated by ``shift`` [m]."""
    turn = se3.rotation_about_axis(np.asarray(axis, float), np.asarray(angle, float))
    return se3.make_pose(turn, np.asarray(shift, float)) @ X


def _reasons(n, failing=()):
    r = np.full(n, "", dtype=object)
    r[list(failing)] = UNSTABLE
    return r


def _spread(n=12, seed=0, scale=0.05):
    xi = np.random.default_rng(seed).normal(size=(n, 6)) * np.r_[[0.002] * 3, [scale] * 3]
    return se3.exp(xi) @ X0


# --- chordal_mean ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 7])
def test_chordal_mean_of_identical_poses_is_that_pose(n):
    assert np.allclose(chordal_mean(np.repeat(X0[None], n, axis=0)), X0, atol=1e-14)


@pytest.mark.parametrize("angle", [0.3, 1.2])
def test_chordal_mean_of_a_symmetric_pair_is_the_middle(angle):
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    shift = np.array([0.01, -0.02, 0.005])
    poses = np.stack([_turned(axis, angle, shift=shift), _turned(axis, -angle, shift=-shift)])
    mean = chordal_mean(poses)
    assert np.allclose(mean[:3, :3], X0[:3, :3], atol=1e-12)
    assert np.allclose(mean[:3, 3], poses[:, :3, 3].mean(axis=0), atol=1e-15)
    assert np.array_equal(mean[3], [0.0, 0.0, 0.0, 1.0])


def test_chordal_mean_of_a_pair_more_than_90_degrees_apart_is_the_far_middle():
    # ±100° about a: the mean matrix is cos(100°) I + (1 − cos) a aᵀ; its nearest rotation is the half turn about a
    # (the middle 80° from either, not the one 100° away).
    axis = np.array([0.0, 0.6, 0.8])
    poses = np.stack([_turned(axis, np.deg2rad(100)), _turned(axis, -np.deg2rad(100))])
    assert np.allclose(chordal_mean(poses)[:3, :3], _turned(axis, np.pi)[:3, :3], atol=1e-12)


def test_chordal_mean_is_a_rotation_when_the_mean_matrix_is_nearest_a_reflection():
    # Half turns about x, y and z average to −I/3, whose nearest orthogonal matrix −I is a reflection: the
    # weakest direction is flipped, giving a proper rotation (a half turn, trace −1) at the same distance class.
    poses = np.stack([se3.make_pose(se3.rotation_about_axis(np.eye(3)[i], np.asarray(np.pi)), np.zeros(3))
                      for i in range(3)])
    rot = chordal_mean(poses)[:3, :3]
    assert se3.is_rotation(rot) and np.isclose(np.linalg.det(rot), 1.0)
    assert np.trace(rot) == pytest.approx(-1.0, abs=1e-12)


def test_chordal_mean_is_near_the_lie_mean_for_a_tight_cloud():
    poses = _spread(40, seed=3, scale=0.02)
    lie, chordal = fit_belief(poses, initial_mean=X0).mean, chordal_mean(poses)
    # the same rotation to second order in the spread; the Lie mean's translation differs by O(σ²·|t|) ≈ 1e-4 m
    assert np.allclose(chordal[:3, :3], lie[:3, :3], atol=1e-5)
    assert np.allclose(chordal[:3, 3], lie[:3, 3], atol=3e-4)
    assert not np.allclose(chordal[:3, 3], lie[:3, 3], atol=1e-6)


@pytest.mark.parametrize("shape", [(4, 4), (0, 4, 4), (3, 3, 3), (2, 4, 3)])
def test_chordal_mean_rejects_bad_shapes(shape):
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        chordal_mean(np.zeros(shape))


def test_chordal_mean_rejects_non_finite_poses():
    poses = np.repeat(X0[None], 3, axis=0)
    poses[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match="poses contain NaN or inf"):
        chordal_mean(poses)


# --- fit_result --------------------------------------------------------------------------------------------------


def test_fit_result_of_identical_particles_is_that_pose_with_zero_covariance():
    result = fit_result(np.repeat(X0[None], 5, axis=0), _reasons(5), X0)
    assert result.valid and result.reasons == () and result.belief.frame == "G"
    assert np.allclose(result.belief.mean, X0, atol=1e-12) and np.allclose(result.belief.cov, 0.0, atol=1e-20)


def test_fit_result_fits_only_the_particles_that_did_not_fail():
    poses = _spread(12)
    far = [2, 7, 8]
    poses[far] = _turned([0.0, 0.0, 1.0], 2.5, X=poses[far], shift=np.array([0.3, 0.0, 0.0]))
    result = fit_result(poses, _reasons(12, far), X0)
    assert result.failed.tolist() == [i in far for i in range(12)]
    assert result.reasons == (UNSTABLE,) and not result.valid
    assert result.failure_fraction == pytest.approx(0.25)
    kept = np.delete(poses, far, axis=0)
    expected = fit_belief(kept, initial_mean=X0, frame="G")
    assert np.allclose(result.belief.mean, expected.mean, atol=1e-10)
    assert np.allclose(result.belief.cov, expected.cov, atol=1e-14)


def test_fit_result_orders_reasons_by_frequency():
    reasons = _reasons(6, [0, 1, 2])
    reasons[4] = "Balanced at the second rotation"
    result = fit_result(_spread(6), reasons, X0)
    assert result.reasons == (UNSTABLE, "Balanced at the second rotation")
    # Equally frequent reasons come in string order, whatever the particle order.
    tied = _reasons(6, [])
    tied[[0, 5]], tied[[1, 3]] = "b reason", "a reason"
    assert fit_result(_spread(6), tied, X0).reasons == ("a reason", "b reason")
    assert fit_result(_spread(6), _reasons(6), X0).reasons == ()


@pytest.mark.parametrize("failing", [range(6), range(1, 6)])
def test_fit_result_without_two_good_particles_has_no_belief(failing):
    result = fit_result(_spread(6), _reasons(6, failing), X0)
    assert result.belief is None and result.reasons == (UNSTABLE,)
    assert result.failed.sum() == len(failing)


def test_fit_result_is_the_checked_fit_from_the_chordal_mean():
    """The compiled fast path is fit_belief started at the chordal mean, bit for bit."""
    poses = _spread(10)
    result = fit_result(poses, _reasons(10), X0)
    expected = fit_belief(poses, initial_mean=chordal_mean(poses), frame="G")
    assert np.array_equal(result.belief.mean, expected.mean) and np.array_equal(result.belief.cov, expected.cov)


def _chordal_start_does_not_converge(monkeypatch):
    """Make the fast path report no convergence, so fit_result takes the checked path through fit_belief."""
    monkeypatch.setattr(_fit, "_fit_from_chordal", lambda poses: (np.eye(4), np.zeros((6, 6)), 4))


def test_fit_result_falls_back_to_the_initial_mean(monkeypatch):
    starts = []

    def chordal_start_fails(poses, weights=None, *, initial_mean=None, frame="W"):
        starts.append(initial_mean)
        if len(starts) == 1:
            raise MeanNotFoundError(20, 1.0)
        return fit_belief(poses, weights, initial_mean=initial_mean, frame=frame)

    _chordal_start_does_not_converge(monkeypatch)
    monkeypatch.setattr(_fit, "fit_belief", chordal_start_fails)
    poses = _spread(8)
    result = fit_result(poses, _reasons(8), X0)
    assert len(starts) == 2 and np.allclose(starts[0], chordal_mean(poses)) and np.array_equal(starts[1], X0)
    assert result.valid and np.allclose(result.belief.mean, fit_belief(poses, initial_mean=X0).mean, atol=1e-12)


def test_fit_result_reports_a_failed_fit(monkeypatch):
    def never_converges(poses, weights=None, *, initial_mean=None, frame="W"):
        raise MeanNotFoundError(20, 0.5)

    _chordal_start_does_not_converge(monkeypatch)
    monkeypatch.setattr(_fit, "fit_belief", never_converges)
    result = fit_result(_spread(8), _reasons(8, [3]), X0)
    assert result.belief is None and result.failed.tolist() == [i == 3 for i in range(8)]
    assert result.reasons == (UNSTABLE, str(MeanNotFoundError(20, 0.5)))


def test_fit_result_of_reflected_particles_names_the_problem():
    """Particles that are not rigid transforms fail the fast path's rotation check and the checked fit."""
    poses = _spread(6)
    poses[:, :3, 0] *= -1.0  # reflections
    result = fit_result(poses, _reasons(6), X0)
    assert result.belief is None and len(result.reasons) == 1


def test_fit_result_rejects_non_finite_particles():
    poses = _spread(6)
    poses[2, 0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_result(poses, _reasons(6), X0)


# --- linear_result -----------------------------------------------------------------------------------------------


def test_linear_result_failure_has_no_belief():
    result = linear_result(None, None, UNSTABLE)
    assert result.belief is None and result.reasons == (UNSTABLE,) and len(result.failed) == 0
    assert not result.valid and result.failure_fraction == 1.0


def test_linear_result_symmetrises_the_covariance():
    a = np.random.default_rng(0).normal(size=(6, 6)) * 1e-3
    cov = a @ a.T
    skewed = cov + np.triu(np.full((6, 6), 1e-12), 1)
    result = linear_result(X0, skewed, "")
    assert result.valid and result.reasons == () and result.belief.frame == "G"
    assert np.array_equal(result.belief.cov, result.belief.cov.T)
    assert np.allclose(result.belief.cov, cov + 0.5e-12 * (1 - np.eye(6)), atol=1e-18)
    assert np.array_equal(result.belief.mean, X0)


# --- validate_inputs ---------------------------------------------------------------------------------------------


def _belief(frame="G"):
    return PoseBelief(X0, np.eye(6) * 1e-6, frame)


def test_validate_inputs_returns_a_float_pose():
    X = validate_inputs(_belief(), np.eye(4, dtype=int), "particles", 100, np.random.default_rng(0))
    assert X.dtype == float and np.array_equal(X, np.eye(4))
    assert validate_inputs(_belief(), np.eye(4), "linear", 1, None).shape == (4, 4)  # no rng, no count needed


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"belief_GO": X0}, TypeError, "PoseBelief"),
        ({"belief_GO": _belief("W")}, ValueError, "gripper frame"),
        ({"mode": "fast"}, ValueError, "mode"),
        ({"rng": None}, TypeError, "Generator"),
        ({"rng": np.random.RandomState(0)}, TypeError, "Generator"),
        ({"n_particles": 1}, ValueError, "n_particles"),
        ({"n_particles": 2.5}, ValueError, "n_particles"),
        ({"X_WG": np.eye(3)}, BeliefError, "X_WG"),
        ({"X_WG": np.diag([1.0, 1.0, -1.0, 1.0])}, BeliefError, "X_WG"),
    ],
)
def test_validate_inputs_rejects(kwargs, error, match):
    args = {"belief_GO": _belief(), "X_WG": np.eye(4), "mode": "particles", "n_particles": 10,
            "rng": np.random.default_rng(0)} | kwargs
    with pytest.raises(error, match=match):
        validate_inputs(args["belief_GO"], args["X_WG"], args["mode"], args["n_particles"], args["rng"])
