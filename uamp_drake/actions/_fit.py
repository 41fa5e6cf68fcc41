"""Input validation and result assembly shared by the extrinsic actions (ALGORITHMS.md §2.3)."""

from __future__ import annotations

import numba
import numpy as np

from uamp_drake.actions._geometry import balance_coins
from uamp_drake.actions.result import ActionResult
from uamp_drake.belief import (
    _NEWTON_MAX_ITERATIONS,
    _NEWTON_TOL,
    BeliefError,
    MeanNotFoundError,
    PoseBelief,
    _newton_fit,
    fit_belief,
    validate_pose,
)
from uamp_drake.se3 import _IN3, _JIT, _OUT2, _det3

MODES = ("particles", "linear")


def validate_inputs(
    belief_GO: PoseBelief,
    X_WG: np.ndarray,
    mode: str,
    n_particles: int,
    rng: np.random.Generator | None,
) -> np.ndarray:
    """Check the common arguments of an action update; returns ``X_WG`` as a float (4, 4) array."""
    if not isinstance(belief_GO, PoseBelief):
        raise TypeError(f"belief_GO must be a PoseBelief, got {type(belief_GO).__name__}")
    if belief_GO.frame != "G":
        raise ValueError(
            f"belief_GO must be relative to the gripper frame (frame 'G'), got frame {belief_GO.frame!r}; "
            "convert with belief.transformed(inverse(X_WG), 'G')"
        )
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "particles":
        if not isinstance(rng, np.random.Generator):
            raise TypeError("particle mode needs rng: a numpy.random.Generator")
        if int(n_particles) != n_particles or n_particles < 2:
            raise ValueError(f"n_particles must be an integer >= 2, got {n_particles}")
    return validate_pose(X_WG, "X_WG")


def sample_particles(
    belief_GO: PoseBelief, n_particles: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The particles of a particle-mode update: ``X_GO (N, 4, 4)`` drawn from the belief, then one balance coin per
    particle (:func:`~uamp_drake.actions._geometry.balance_coins`), always in this order, so the ``*_update``
    functions and the planner's screened models see the same particles and coins."""
    particles = belief_GO.sample(n_particles, rng)
    return particles, balance_coins(n_particles, rng)


def chordal_mean(poses: np.ndarray) -> np.ndarray:
    """Mean translation and the rotation nearest (Frobenius) to the mean rotation matrix of ``poses (N, 4, 4)``."""
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) == 0:
        raise ValueError(f"poses must have shape (N, 4, 4) with N >= 1, got {poses.shape}")
    if not np.isfinite(poses).all():
        raise ValueError("poses contain NaN or inf")
    return _chordal_mean(np.ascontiguousarray(poses))


@numba.njit(_OUT2(_IN3), **_JIT)
def _chordal_mean(poses: np.ndarray) -> np.ndarray:
    """``[[U diag(1, 1, det(U Vᵀ)) Vᵀ, mean t], [0, 1]]`` with ``U S Vᵀ`` the SVD of the mean rotation matrix."""
    n = poses.shape[0]
    m = np.zeros((3, 3))
    out = np.zeros((4, 4))
    for k in range(n):
        for i in range(3):
            for j in range(3):
                m[i, j] += poses[k, i, j]
            out[i, 3] += poses[k, i, 3]
    m /= n
    u, _, vt = np.linalg.svd(m)
    rot = u @ vt
    if _det3(rot) < 0.0:  # the nearest orthogonal matrix is a reflection: flip the weakest direction
        for i in range(3):
            u[i, 2] = -u[i, 2]
        rot = u @ vt
    out[:3, :3] = rot
    out[:3, 3] /= n
    out[3, 3] = 1.0
    return out


def fit_result(poses_GO: np.ndarray, reasons: np.ndarray, initial_mean: np.ndarray) -> ActionResult:
    """Fit the belief to the particles whose reason is "" (ALGORITHMS.md §1.4–1.5, §2.3).

    The Newton iteration of the Lie mean starts at the chordal mean of the particles rather than at the belief
    mean before the action (the reference's start, ``initial_mean``, used if the chordal start does not
    converge): it is the same fixed point, reached in fewer iterations (a place moves the part by centimetres).
    The common case (finite particles, converged from the chordal start) is one compiled call,
    :func:`_fit_from_chordal`, with the arithmetic of :func:`~uamp_drake.belief.fit_belief`; anything else takes
    the checked path through ``fit_belief``.
    """
    reasons = np.asarray(reasons, dtype=object)
    failed = reasons.astype(bool)
    belief = None
    if len(failed) - np.count_nonzero(failed) >= 2:
        kept = np.ascontiguousarray(poses_GO if not failed.any() else poses_GO[~failed], dtype=float)
        mean, cov, status = _fit_from_chordal(kept)
        try:
            if status == 0:
                belief = PoseBelief._trusted(mean, cov, "G")
            else:
                try:
                    belief = fit_belief(kept, initial_mean=chordal_mean(kept), frame="G")
                except MeanNotFoundError:
                    belief = fit_belief(kept, initial_mean=initial_mean, frame="G")
        except BeliefError as err:
            result = ActionResult.from_failures(None, failed, reasons)
            return ActionResult(None, failed, result.reasons + (str(err),))
    return ActionResult.from_failures(belief, failed, reasons)


@numba.njit(numba.types.Tuple((_OUT2, _OUT2, numba.int64))(_IN3), **_JIT)
def _fit_from_chordal(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Equal-weight Lie mean and covariance of ``poses (N, 4, 4)`` (N >= 2) by the Newton kernel of
    :func:`~uamp_drake.belief.fit_belief` started at the chordal mean; ``(mean, cov, status)``, status 0 when it
    converged to a rotation, else nonzero (also for non-finite poses): the caller then takes the checked path."""
    n = poses.shape[0]
    for k in range(n):
        for i in range(4):
            for j in range(4):
                if not np.isfinite(poses[k, i, j]):
                    return np.eye(4), np.zeros((6, 6)), -1
    w = np.full(n, 1.0 / n)
    mean, cov, _, _, status = _newton_fit(poses, w, _chordal_mean(poses), _NEWTON_MAX_ITERATIONS, _NEWTON_TOL)
    return mean, cov, status


def linear_result(mean: np.ndarray | None, cov: np.ndarray | None, reason: str) -> ActionResult:
    """Result of a linearised update; a failure at the mean gives ``belief=None`` and the reason."""
    if reason:
        return ActionResult(None, np.zeros(0, dtype=bool), (reason,))
    cov = (cov + cov.T) / 2.0
    return ActionResult(PoseBelief(mean, cov, "G"), np.zeros(0, dtype=bool), ())
