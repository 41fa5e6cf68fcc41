"""Gaussian pose beliefs on SE(3) (paper §III-A, III-B, III-D).

A belief is a mean pose ``X̄`` and a 6x6 covariance ``Σ`` of a *left* perturbation, ``X = exp(ξ^) X̄`` with
``ξ = [ρ; φ] ~ N(0, Σ)`` (paper eq. 1). ``Σ`` therefore lives in the frame the mean is expressed in (the world
``W`` for a released part, the gripper ``G`` while grasped), not in the object frame. The frame is carried as a
label (``frame``) so that functions can check what they are given.

Deliberate choices (see ``../shared/design/README.md``):

* The covariance of a fit is ``Σ wᵢ ξᵢ ξᵢᵀ / (1 − Σ wᵢ²)`` with normalised weights; for K equal weights this is
  the unbiased ``1/(K−1) Σ ξᵢ ξᵢᵀ``. The paper's eq. (4) prints a spurious factor ``N`` (a typo).
* The mean is the fixed point of ``Σ wᵢ log(Xᵢ X̄⁻¹) = 0`` (eq. 2), found by Newton's method with the exact
  Jacobian ``Σ wᵢ J_r⁻¹(ξᵢ)`` of eq. (3); the update is ``X̄ ← exp(η^) X̄``.
* Sampling uses an eigen-decomposition, so singular covariances (collapsed dimensions) are allowed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uamp_drake import se3

#: Score coefficients of paper §IV-A, applied element-wise to the body-frame covariance [m⁻², rad⁻²].
SCORE_PRESETS: dict[str, np.ndarray] = {
    "full": np.diag([1e4, 1e4, 1e4, 1e2, 1e2, 1e2]),
    "symmetric_x": np.diag([1e4, 1e4, 1e4, 0.0, 1e2, 1e2]),
}

_PSD_TOL = 1e-9  # relative to the largest eigenvalue; smaller negative eigenvalues are clipped to zero
_WEIGHT_EPS = 1e-9


class BeliefError(ValueError):
    """Invalid belief input or a failed belief update."""


class LikelihoodSumZeroError(BeliefError):
    """No particle has a non-zero likelihood."""

    def __init__(self) -> None:
        super().__init__("The sum of likelihoods is 0")


class SingleParticleError(BeliefError):
    """Only one particle carries weight, so no covariance can be estimated."""

    def __init__(self) -> None:
        super().__init__("Only single particle has non-zero likelihood")


class MeanNotFoundError(BeliefError):
    """The Newton iteration for the mean did not converge."""

    def __init__(self, iterations: int, residual: float) -> None:
        super().__init__(
            f"the updated mean cannot be found (no convergence after {iterations} Newton "
            f"iterations, residual {residual:.3g})"
        )


def validate_pose(pose: np.ndarray, name: str = "pose") -> np.ndarray:
    """Return ``pose`` as a float (4, 4) array or raise :class:`BeliefError` naming the problem."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4):
        raise BeliefError(f"{name} must be a 4x4 homogeneous transform, got shape {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise BeliefError(f"{name} contains NaN or infinite entries")
    if not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0]):
        raise BeliefError(f"{name} has a last row {pose[3]} instead of [0, 0, 0, 1]")
    if not se3.is_rotation(pose[:3, :3]):
        raise BeliefError(f"{name} rotation is not orthonormal with determinant +1")
    return pose


def validate_covariance(cov: np.ndarray, name: str = "covariance") -> np.ndarray:
    """Return ``cov`` as a symmetric PSD (6, 6) array or raise :class:`BeliefError`.

    Singular matrices are allowed; negative eigenvalues down to ``-1e-9 · λ_max`` are treated as rounding.
    """
    cov = np.asarray(cov, dtype=float)
    if cov.shape != (6, 6):
        raise BeliefError(f"{name} must be 6x6, got shape {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise BeliefError(f"{name} contains NaN or infinite entries")
    scale = max(np.abs(cov).max(), 1e-300)
    if np.abs(cov - cov.T).max() > 1e-9 * scale:
        raise BeliefError(f"{name} is not symmetric (max asymmetry {np.abs(cov - cov.T).max():.3g})")
    eig = np.linalg.eigvalsh((cov + cov.T) / 2.0)
    if eig[0] < -_PSD_TOL * max(eig[-1], 0.0) - 1e-300:
        raise BeliefError(f"{name} is not positive semi-definite (smallest eigenvalue {eig[0]:.3g})")
    return (cov + cov.T) / 2.0


@dataclass(frozen=True)
class PoseBelief:
    """Gaussian belief ``X = exp(ξ^) X̄``, ``ξ ~ N(0, cov)``.

    Parameters
    ----------
    mean : (4, 4) array
        Mean pose ``X̄`` of the object in ``frame`` (e.g. ``X_WO`` or ``X_GO``), metres.
    cov : (6, 6) array
        Covariance of the left perturbation ``ξ = [ρ; φ]`` in ``frame`` [m², m·rad, rad²].
    frame : str
        Label of the frame the mean and covariance are expressed in ("W" world, "G" gripper).
    """

    mean: np.ndarray
    cov: np.ndarray
    frame: str = "W"
    _body_cov: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        mean = validate_pose(self.mean, "belief mean")
        cov = validate_covariance(self.cov, "belief covariance")
        mean.setflags(write=False)
        cov.setflags(write=False)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", cov)
        ad_inv = se3.adjoint(se3.inverse(mean))
        body = ad_inv @ cov @ ad_inv.T
        body = (body + body.T) / 2.0
        body.setflags(write=False)
        object.__setattr__(self, "_body_cov", body)

    @classmethod
    def from_std(
        cls, mean: np.ndarray, std_t: float | np.ndarray, std_r: float | np.ndarray, frame: str = "W"
    ) -> PoseBelief:
        """Diagonal belief from standard deviations (metres, radians; scalars or 3-vectors)."""
        std = np.concatenate([np.broadcast_to(std_t, 3), np.broadcast_to(std_r, 3)]).astype(float)
        return cls(mean, np.diag(std**2), frame)

    # --- sampling ---------------------------------------------------------------------------
    def sample_twists(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` perturbations ``ξ ~ N(0, cov)``, shape (n, 6), via ``cov = V Λ Vᵀ``."""
        if n < 1:
            raise BeliefError(f"number of particles must be >= 1, got {n}")
        eigval, eigvec = np.linalg.eigh(self.cov)
        root = eigvec * np.sqrt(np.clip(eigval, 0.0, None))
        return rng.standard_normal((n, 6)) @ root.T

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` particle poses ``exp(ξᵢ^) X̄`` in ``frame``, shape (n, 4, 4)."""
        return se3.exp(self.sample_twists(n, rng)) @ self.mean

    # --- frames -----------------------------------------------------------------------------
    def transformed(self, X_AF: np.ndarray, frame: str) -> PoseBelief:
        """Re-express the belief from frame F to frame A: ``(X_AF X̄, Ad(X_AF) Σ Ad(X_AF)ᵀ)``.

        Example: ``belief_GO.transformed(X_WG, "W")`` gives the world belief ``X_WO``, and
        ``belief_WO.transformed(se3.inverse(X_WG), "G")`` the gripper-frame belief ``X_GO``.
        """
        X_AF = validate_pose(X_AF, "frame change")
        ad_a = se3.adjoint(X_AF)
        return PoseBelief(X_AF @ self.mean, ad_a @ self.cov @ ad_a.T, frame)

    @property
    def body_cov(self) -> np.ndarray:
        """Covariance of the right perturbation ``X = X̄ exp(ξ'^)`` (object frame): ``Ad(X̄⁻¹) Σ Ad(X̄⁻¹)ᵀ``."""
        return self._body_cov

    # --- scalar summaries -------------------------------------------------------------------
    def score(self, coeffs: str | np.ndarray = "full") -> float:
        """Uncertainty score of eq. (6), ``Σᵢⱼ cᵢⱼ Σ'ᵢⱼ`` on the body-frame covariance (frame independent)."""
        return float(np.sum(resolve_coefficients(coeffs) * self._body_cov))

    @property
    def sigma_t_mm(self) -> np.ndarray:
        """Body-frame translation standard deviations along the object's x, y, z [mm]."""
        return 1e3 * np.sqrt(np.clip(np.diag(self._body_cov)[:3], 0.0, None))

    @property
    def sigma_r_mrad(self) -> np.ndarray:
        """Body-frame rotation standard deviations about the object's x, y, z [mrad]."""
        return 1e3 * np.sqrt(np.clip(np.diag(self._body_cov)[3:], 0.0, None))

    def error_twist(self, X_true: np.ndarray) -> np.ndarray:
        """Left-perturbation error ``log(X_true X̄⁻¹)`` of a true pose (same frame), shape (6,)."""
        return se3.log(np.asarray(X_true, dtype=float) @ se3.inverse(self.mean))


def resolve_coefficients(coeffs: str | np.ndarray) -> np.ndarray:
    """Score coefficients from a preset name or a (6, 6) array."""
    if isinstance(coeffs, str):
        try:
            return SCORE_PRESETS[coeffs]
        except KeyError:
            raise BeliefError(
                f"unknown score preset {coeffs!r}; choose one of {sorted(SCORE_PRESETS)}"
            ) from None
    c = np.asarray(coeffs, dtype=float)
    if c.shape != (6, 6) or not np.all(np.isfinite(c)):
        raise BeliefError(f"score coefficients must be a finite 6x6 array, got shape {c.shape}")
    return c


def _normalised_weights(n: int, weights: np.ndarray | None) -> np.ndarray:
    if weights is None:
        return np.full(n, 1.0 / n)
    w = np.asarray(weights, dtype=float)
    if w.shape != (n,):
        raise BeliefError(f"weights must have shape ({n},), got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise BeliefError("weights must be finite and non-negative")
    total = w.sum()
    if total <= _WEIGHT_EPS:
        raise LikelihoodSumZeroError()
    return w / total


def fit_belief(
    poses: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    initial_mean: np.ndarray | None = None,
    frame: str = "W",
    max_iterations: int = 20,
    tol: float = 1e-9,
) -> PoseBelief:
    """Fit a Gaussian belief to weighted particle poses (paper eq. 2–4).

    Parameters
    ----------
    poses : (N, 4, 4) array
        Particle poses, all in ``frame``.
    weights : (N,) array, optional
        Non-negative likelihoods (normalised here); ``None`` means equal weights.
    initial_mean : (4, 4) array, optional
        Start of the Newton iteration (the belief mean before the action); defaults to the first
        particle with the largest weight.
    frame : str
        Frame label of the result.
    max_iterations, tol
        Newton stops when ``‖s‖ < tol`` with ``s = Σ wᵢ log(Xᵢ X̄⁻¹)``; raises
        :class:`MeanNotFoundError` after ``max_iterations`` updates.

    Raises
    ------
    LikelihoodSumZeroError, SingleParticleError, MeanNotFoundError, BeliefError
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise BeliefError(f"poses must have shape (N, 4, 4), got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise BeliefError("particle poses contain NaN or infinite entries")
    w = _normalised_weights(len(poses), weights)
    if 1.0 - np.sum(w * w) <= _WEIGHT_EPS:
        raise SingleParticleError()
    active = w >= _WEIGHT_EPS
    poses, w = poses[active], w[active]
    mean = poses[np.argmax(w)] if initial_mean is None else validate_pose(initial_mean, "initial mean")

    for iteration in range(max_iterations + 1):
        xi = se3.log(poses @ se3.inverse(mean))
        s = w @ xi
        residual = float(np.linalg.norm(s))
        if residual < tol:
            break
        if iteration == max_iterations:
            raise MeanNotFoundError(max_iterations, residual)
        # d/dη Σ wᵢ log(exp(ξᵢ^) exp(-η^)) = -Σ wᵢ J_r⁻¹(ξᵢ), with J_r⁻¹(ξ) = J_l⁻¹(-ξ).
        jac = np.einsum("i,ijk->jk", w, se3.left_jacobian_inv(-xi))
        eta = np.linalg.solve(jac, s)
        mean = se3.exp(eta) @ mean
    cov = np.einsum("i,ij,ik->jk", w, xi, xi) / (1.0 - float(np.sum(w * w)))
    mean = _orthonormalise(mean)
    return PoseBelief(mean, (cov + cov.T) / 2.0, frame)


def _orthonormalise(pose: np.ndarray) -> np.ndarray:
    """Project the rotation block back onto SO(3) (removes accumulated rounding)."""
    u, _, vt = np.linalg.svd(pose[:3, :3])
    out = pose.copy()
    out[:3, :3] = u @ vt
    return out


# --- RPY representation (first-order conversions, ALGORITHMS.md §1.6) ---------------------------


def _rpy_jacobian_to_lie(p: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """∂/∂p vee(log(T(p) T(p̄)⁻¹)) at p̄ by central differences (Richardson, 4th order)."""
    p = np.asarray(p, dtype=float)
    inv_mean = se3.inverse(se3.xyzrpy_to_matrix(p))
    eye = np.eye(6)

    def f(step: float) -> np.ndarray:
        plus = se3.xyzrpy_to_matrix(p + step * eye) @ inv_mean
        minus = se3.xyzrpy_to_matrix(p - step * eye) @ inv_mean
        return (se3.log(plus) - se3.log(minus)).T / (2.0 * step)

    return (4.0 * f(h) - f(2.0 * h)) / 3.0


def belief_rpy_to_lie(p_mean: np.ndarray, cov_rpy: np.ndarray, frame: str = "W") -> PoseBelief:
    """Belief from an RPY mean ``(x, y, z, roll, pitch, yaw)`` and its Euclidean covariance (first order)."""
    p_mean = np.asarray(p_mean, dtype=float)
    if p_mean.shape != (6,) or not np.all(np.isfinite(p_mean)):
        raise BeliefError(f"RPY mean must be 6 finite numbers, got {p_mean}")
    cov_rpy = validate_covariance(cov_rpy, "RPY covariance")
    jac = _rpy_jacobian_to_lie(p_mean)
    return PoseBelief(se3.xyzrpy_to_matrix(p_mean), jac @ cov_rpy @ jac.T, frame)


def belief_lie_to_rpy(belief: PoseBelief) -> tuple[np.ndarray, np.ndarray]:
    """``(p̄, Σ_rpy)``: the RPY mean and the first-order Euclidean covariance of a belief."""
    p_mean = se3.matrix_to_xyzrpy(belief.mean)
    jac = np.linalg.inv(_rpy_jacobian_to_lie(p_mean))
    return p_mean, jac @ belief.cov @ jac.T
