"""PoseBelief: validation, sampling, the Newton fit, frame changes, score, RPY conversions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from uamp_drake import se3
from uamp_drake.belief import (
    SCORE_PRESETS,
    BeliefError,
    LikelihoodSumZeroError,
    MeanNotFoundError,
    PoseBelief,
    SingleParticleError,
    belief_lie_to_rpy,
    belief_rpy_to_lie,
    fit_belief,
    validate_pose,
)


def _random_spd(rng: np.random.Generator, std_t: float = 2e-3, std_r: float = 3e-2) -> np.ndarray:
    a = rng.normal(size=(6, 6)) * np.r_[std_t, std_t, std_t, std_r, std_r, std_r][:, None]
    return a @ a.T / 6.0


MEAN = se3.xyzrpy_to_matrix([0.05, -0.02, 0.1, 0.3, -0.2, 1.0])


def test_sample_then_fit_recovers_mean_and_covariance():
    rng = np.random.default_rng(42)
    cov = _random_spd(rng)
    belief = PoseBelief(MEAN, cov, "G")
    fitted = fit_belief(belief.sample(10_000, rng), initial_mean=np.eye(4), frame="G")
    err = se3.log(fitted.mean @ se3.inverse(MEAN))
    std = np.sqrt(np.diag(cov))
    # Mean of 1e4 samples: standard error std/100; allow 5 standard errors.
    assert np.all(np.abs(err) < 5 * std / 100)
    # Covariance: relative error of a 1e4-sample estimate is ~sqrt(2/1e4) = 1.4 %.
    rel = np.abs(fitted.cov - cov) / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    assert rel.max() < 0.06
    assert fitted.frame == "G"


def test_unweighted_covariance_is_unbiased_one_over_n_minus_one():
    rng = np.random.default_rng(3)
    xi = rng.normal(size=(5, 6)) * 1e-3
    xi -= xi.mean(axis=0)  # mean of log-map is ~0 at identity for tiny twists
    poses = se3.exp(xi)
    fitted = fit_belief(poses, initial_mean=np.eye(4))
    resid = se3.log(poses @ se3.inverse(fitted.mean))
    assert np.allclose(fitted.cov, resid.T @ resid / 4.0, rtol=1e-10, atol=1e-20)


def test_weighted_fit_matches_duplicated_particles():
    rng = np.random.default_rng(5)
    poses = PoseBelief(MEAN, _random_spd(rng)).sample(6, rng)
    weights = np.array([2.0, 1.0, 1.0, 3.0, 0.0, 1.0])
    weighted = fit_belief(poses, weights, initial_mean=MEAN)
    expanded = np.repeat(poses, weights.astype(int), axis=0)
    equal = fit_belief(expanded, initial_mean=MEAN)
    assert np.allclose(weighted.mean, equal.mean, atol=1e-9)
    # Same mean; the Bessel factors differ (1 - Σw² vs 1 - 1/K), so compare the biased second moments.
    w = weights / weights.sum()
    k = len(expanded)
    assert np.allclose(weighted.cov * (1 - np.sum(w**2)), equal.cov * (k - 1) / k, atol=1e-16)


def test_fit_converges_from_far_start_and_satisfies_eq2():
    rng = np.random.default_rng(7)
    poses = PoseBelief(MEAN, _random_spd(rng, 1e-2, 2e-1)).sample(200, rng)
    fitted = fit_belief(poses, initial_mean=np.eye(4))
    s = se3.log(poses @ se3.inverse(fitted.mean)).mean(axis=0)
    assert np.linalg.norm(s) < 1e-9


def test_fit_failures_are_typed():
    poses = se3.exp(np.random.default_rng(0).normal(size=(4, 6)) * 1e-2)
    with pytest.raises(LikelihoodSumZeroError, match="The sum of likelihoods is 0"):
        fit_belief(poses, np.zeros(4))
    with pytest.raises(SingleParticleError, match="Only single particle"):
        fit_belief(poses, np.array([0.0, 1.0, 0.0, 0.0]))
    with pytest.raises(MeanNotFoundError, match="the updated mean cannot be found"):
        fit_belief(poses, initial_mean=se3.exp(np.array([1, 2, 3, 1.0, 0.5, 0.2])), max_iterations=1)
    with pytest.raises(BeliefError, match="NaN"):
        bad = poses.copy()
        bad[0, 0, 3] = np.nan
        fit_belief(bad)
    with pytest.raises(BeliefError, match="non-negative"):
        fit_belief(poses, np.array([1.0, -1.0, 1.0, 1.0]))


@pytest.mark.parametrize(
    ("mean", "cov", "message"),
    [
        (np.eye(3), np.eye(6), "4x4"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), np.eye(6), "determinant"),
        (np.full((4, 4), np.nan), np.eye(6), "NaN"),
        (np.eye(4), -np.eye(6), "positive semi-definite"),
        (np.eye(4), np.triu(np.ones((6, 6))), "not symmetric"),
        (np.eye(4), np.full((6, 6), np.inf), "NaN or infinite"),
        (np.eye(4), np.eye(5), "6x6"),
    ],
)
def test_invalid_beliefs_are_rejected_with_a_named_problem(mean, cov, message):
    with pytest.raises(BeliefError, match=message):
        PoseBelief(mean, cov)


def test_singular_covariance_is_allowed_and_sampled_exactly():
    cov = np.diag([1e-4, 1e-4, 0.0, 0.0, 0.0, 1e-4])
    belief = PoseBelief(np.eye(4), cov)
    xi = se3.log(belief.sample(500, np.random.default_rng(1)))
    assert np.allclose(xi[:, [2, 3, 4]], 0.0, atol=1e-15)
    assert xi[:, 0].std() > 5e-3


def test_sampling_is_deterministic_for_a_seed():
    belief = PoseBelief(MEAN, _random_spd(np.random.default_rng(0)))
    a = belief.sample(10, np.random.default_rng(11))
    b = belief.sample(10, np.random.default_rng(11))
    assert np.array_equal(a, b)


@settings(max_examples=30)
@given(arrays(np.float64, (6,), elements=st.floats(-1.0, 1.0)))
def test_transformed_round_trip_and_score_invariance(a):
    rng = np.random.default_rng(2)
    belief = PoseBelief(MEAN, _random_spd(rng), "G")
    X_WG = se3.exp(a)
    world = belief.transformed(X_WG, "W")
    back = world.transformed(se3.inverse(X_WG), "G")
    assert np.allclose(back.mean, belief.mean, atol=1e-12)
    assert np.allclose(back.cov, belief.cov, atol=1e-12)
    assert world.score() == pytest.approx(belief.score(), rel=1e-9)
    assert np.allclose(world.body_cov, belief.body_cov, atol=1e-12)


def test_transformed_matches_transformed_particles():
    rng = np.random.default_rng(8)
    belief = PoseBelief(MEAN, _random_spd(rng), "G")
    X_WG = se3.xyzrpy_to_matrix([0.4, 0.1, 0.3, np.pi, 0.2, 0.5])
    particles_W = X_WG @ belief.sample(20_000, rng)
    fitted = fit_belief(particles_W, initial_mean=X_WG @ MEAN)
    expected = belief.transformed(X_WG, "W")
    rel = np.abs(fitted.cov - expected.cov) / np.sqrt(np.outer(np.diag(expected.cov), np.diag(expected.cov)))
    assert rel.max() < 0.06


def test_score_presets_and_body_frame():
    cov = np.diag([1e-6, 4e-6, 9e-6, 1e-4, 4e-4, 9e-4])
    belief = PoseBelief(np.eye(4), cov)
    assert belief.score("full") == pytest.approx(1e4 * 14e-6 + 1e2 * 14e-4)
    assert belief.score("symmetric_x") == pytest.approx(1e4 * 14e-6 + 1e2 * 13e-4)
    assert np.allclose(belief.sigma_t_mm, [1, 2, 3])
    assert np.allclose(belief.sigma_r_mrad, [10, 20, 30])
    # A pure world-frame yaw uncertainty of a part 1 m from the origin is, in its own frame, yaw plus
    # a lateral translation: the score sees the body-frame covariance.
    offset = se3.make_pose(translation=[1.0, 0.0, 0.0])
    yaw_only = PoseBelief(offset, np.diag([0, 0, 0, 0, 0, 1e-4]))
    assert np.allclose(np.diag(yaw_only.body_cov), [0, 1e-4, 0, 0, 0, 1e-4], atol=1e-15)
    with pytest.raises(BeliefError, match="unknown score preset"):
        belief.score("nope")
    assert set(SCORE_PRESETS) == {"full", "symmetric_x"}


def test_rpy_conversion_round_trip_and_first_order_agreement():
    rng = np.random.default_rng(4)
    p = np.array([0.1, -0.2, 0.3, 0.2, -0.3, 0.4])
    cov_rpy = _random_spd(rng, 1e-3, 1e-3)
    belief = belief_rpy_to_lie(p, cov_rpy)
    p_back, cov_back = belief_lie_to_rpy(belief)
    assert np.allclose(p_back, p)
    assert np.allclose(cov_back, cov_rpy, rtol=1e-6, atol=1e-14)
    # First order: push RPY samples through the pose map and compare with the Lie covariance.
    samples = rng.multivariate_normal(p, cov_rpy, size=20_000)
    fitted = fit_belief(se3.xyzrpy_to_matrix(samples), initial_mean=belief.mean)
    rel = np.abs(fitted.cov - belief.cov) / np.sqrt(np.outer(np.diag(belief.cov), np.diag(belief.cov)))
    assert rel.max() < 0.06


# --- the compiled fit, the trusted construction path, sampling ---------------------------------------------


def _reference_fit(poses, w, mean, tol=1e-9, max_iterations=20):
    """Plain numpy Newton of eq. (2)-(4) on the public se3 functions (the specification of the kernel)."""
    for _ in range(max_iterations + 1):
        xi = se3.log(poses @ se3.inverse(mean))
        s = w @ xi
        if np.linalg.norm(s) < tol:
            return mean, np.einsum("i,ij,ik->jk", w, xi, xi) / (1.0 - w @ w)
        jac = np.einsum("i,ijk->jk", w, se3.left_jacobian_inv(-xi))
        mean = se3.exp(np.linalg.solve(jac, s)) @ mean
    raise AssertionError("reference Newton did not converge")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_fit_matches_the_numpy_specification(seed):
    rng = np.random.default_rng(seed)
    poses = PoseBelief(MEAN, _random_spd(rng, 1e-2, 3e-1)).sample(50, rng)
    weights = rng.uniform(0.0, 1.0, 50)
    start = se3.exp(rng.normal(size=6) * 0.1) @ MEAN
    fitted = fit_belief(poses, weights, initial_mean=start, frame="G")
    mean, cov = _reference_fit(poses, weights / weights.sum(), start)
    assert np.allclose(fitted.mean, mean, rtol=0, atol=1e-12)
    assert np.allclose(fitted.cov, cov, rtol=1e-9, atol=1e-18)


def test_fitted_belief_is_as_valid_as_a_user_built_one():
    rng = np.random.default_rng(9)
    fitted = fit_belief(PoseBelief(MEAN, _random_spd(rng)).sample(100, rng), initial_mean=MEAN, frame="G")
    rot = fitted.mean[:3, :3]
    assert np.abs(rot.T @ rot - np.eye(3)).max() < 1e-15
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-15)
    assert np.array_equal(fitted.mean[3], [0.0, 0.0, 0.0, 1.0])
    assert np.array_equal(fitted.cov, fitted.cov.T)
    assert np.linalg.eigvalsh(fitted.cov)[0] > -1e-9 * np.linalg.eigvalsh(fitted.cov)[-1]
    rebuilt = PoseBelief(fitted.mean, fitted.cov, "G")  # the validated path accepts it unchanged
    assert np.array_equal(rebuilt.mean, fitted.mean) and np.array_equal(rebuilt.cov, fitted.cov)
    assert np.allclose(rebuilt.body_cov, fitted.body_cov, rtol=0, atol=1e-18)
    assert fitted.frame == "G"
    for array in (fitted.mean, fitted.cov, fitted.body_cov):
        assert not array.flags.writeable


def test_body_cov_is_ad_inverse_congruence():
    rng = np.random.default_rng(12)
    cov = _random_spd(rng)
    belief = PoseBelief(MEAN, cov)
    ad_inv = se3.adjoint(se3.inverse(MEAN))
    assert np.allclose(belief.body_cov, ad_inv @ cov @ ad_inv.T, rtol=0, atol=1e-15)
    assert np.array_equal(belief.body_cov, belief.body_cov.T)


def test_user_arrays_are_copied_not_frozen():
    mean, cov = MEAN.copy(), np.eye(6) * 1e-4
    belief = PoseBelief(mean, cov)
    assert mean.flags.writeable and cov.flags.writeable
    mean[0, 3] += 1.0
    assert belief.mean[0, 3] == MEAN[0, 3]
    assert not belief.mean.flags.writeable
    again = PoseBelief(belief.mean, belief.cov)  # read-only arrays are valid input
    assert np.array_equal(again.mean, belief.mean)


def test_sample_is_exp_of_eigen_root_twists_times_mean():
    cov = _random_spd(np.random.default_rng(6))
    belief = PoseBelief(MEAN, cov)
    eigval, eigvec = np.linalg.eigh(cov)
    z = np.random.default_rng(21).standard_normal((7, 6))
    expected = se3.exp(z @ (eigvec * np.sqrt(np.clip(eigval, 0.0, None))).T) @ MEAN
    for _ in range(2):  # the eigen-root is computed once and reused
        assert np.allclose(belief.sample(7, np.random.default_rng(21)), expected, rtol=0, atol=1e-15)
    with pytest.raises(BeliefError, match=">= 1"):
        belief.sample(0, np.random.default_rng(0))


def test_fit_rejects_bad_iteration_bounds_and_reflections():
    poses = se3.exp(np.random.default_rng(0).normal(size=(4, 6)) * 1e-2)
    with pytest.raises(BeliefError, match="max_iterations"):
        fit_belief(poses, max_iterations=-1)
    with pytest.raises(BeliefError, match="N >= 1"):
        fit_belief(np.zeros((0, 4, 4)))
    mirrored = poses @ np.diag([1.0, 1.0, -1.0, 1.0])  # rotations with determinant -1
    with pytest.raises(BeliefError, match="initial mean rotation is not orthonormal with determinant"):
        fit_belief(mirrored, initial_mean=mirrored[0])
    with pytest.raises(BeliefError, match="fitted belief mean rotation is not orthonormal with determinant"):
        fit_belief(mirrored)  # starts at a particle: the fit itself must not return a reflection


def test_validate_pose_names_the_argument_and_raises_the_callers_error():
    class CallerError(RuntimeError):
        pass

    X = se3.xyzrpy_to_matrix([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    assert validate_pose(X, "X_WG", error=CallerError) is X
    skewed = X.copy()
    skewed[0, 1] += 1e-3
    for bad, problem in ((np.eye(3), "X_WG must be a 4x4 homogeneous transform"),
                         (np.full((4, 4), np.nan), "X_WG contains NaN"),
                         (skewed, "X_WG rotation is not orthonormal")):
        with pytest.raises(CallerError, match=problem):
            validate_pose(bad, "X_WG", error=CallerError)
    with pytest.raises(BeliefError, match="pose rotation"):
        validate_pose(skewed)


def test_invalid_last_row_is_named():
    bad = np.eye(4)
    bad[3, 0] = 0.1
    with pytest.raises(BeliefError, match="last row"):
        PoseBelief(bad, np.eye(6))
