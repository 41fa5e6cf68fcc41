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

The hot paths (the Newton fit, sampling, the body-frame covariance) are numba kernels built on the per-element
SE(3) helpers of :mod:`uamp_drake.se3`. Beliefs the library computes itself (a fit) skip the re-validation that
``PoseBelief(...)`` applies to user input (:meth:`PoseBelief._trusted`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from uamp_drake import se3
from uamp_drake.errors import UampError
from uamp_drake.se3 import (
    _IN1,
    _IN2,
    _IN3,
    _JIT,
    _OUT2,
    _OUT3,
    _adjoint_into,
    _exp_into,
    _inverse_into,
    _is_rotation_one,
    _left_jacobian_inv_into,
    _log_into,
)

#: Score coefficients of paper §IV-A, applied element-wise to the body-frame covariance [m⁻², rad⁻²].
SCORE_PRESETS: dict[str, np.ndarray] = {
    "full": np.diag([1e4, 1e4, 1e4, 1e2, 1e2, 1e2]),
    "symmetric_x": np.diag([1e4, 1e4, 1e4, 0.0, 1e2, 1e2]),
}

_PSD_TOL = 1e-9  # relative to the largest eigenvalue; smaller negative eigenvalues are clipped to zero
#: largest variance a belief may have (m², rad²): σ 1 km or 1000 rad is no pose belief (and larger ones overflow
#: the sampled poses); a bigger value is almost surely a unit mistake
MAX_VARIANCE = 1e6
_WEIGHT_EPS = 1e-9
_NEWTON_MAX_ITERATIONS, _NEWTON_TOL = 20, 1e-9  #: defaults of fit_belief's Newton iteration


class BeliefError(UampError):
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


def validate_pose(pose: np.ndarray, name: str = "pose", *, error: type[Exception] = BeliefError) -> np.ndarray:
    """Return ``pose`` as a float (4, 4) array or raise ``error`` naming ``name`` and the problem.

    A pose is a rigid transform: finite, last row [0, 0, 0, 1] and a rotation block in SO(3) within 1e-6. Every
    module checks its input poses here; ``error`` is the module's own exception type (e.g. ``PartError``).
    """
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4):
        raise error(f"{name} must be a 4x4 homogeneous transform, got shape {pose.shape}")
    defect = _pose_defect(np.ascontiguousarray(pose))
    if defect == _NOT_FINITE:
        raise error(f"{name} contains NaN or infinite entries")
    if defect == _BAD_LAST_ROW:
        raise error(f"{name} has a last row {pose[3]} instead of [0, 0, 0, 1]")
    if defect == _NOT_ROTATION:
        raise error(f"{name} rotation is not orthonormal with determinant +1")
    return pose


def validate_covariance(cov: np.ndarray, name: str = "covariance") -> np.ndarray:
    """Return ``cov`` as a symmetric PSD (6, 6) array or raise :class:`BeliefError`.

    Singular matrices are allowed; negative eigenvalues down to ``-1e-9 · λ_max`` are treated as rounding;
    entries above :data:`MAX_VARIANCE` are refused.
    """
    cov = np.asarray(cov, dtype=float)
    if cov.shape != (6, 6):
        raise BeliefError(f"{name} must be 6x6, got shape {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise BeliefError(f"{name} contains NaN or infinite entries")
    if np.abs(cov).max() > MAX_VARIANCE:
        raise BeliefError(f"{name} has entries up to {np.abs(cov).max():.3g}, above {MAX_VARIANCE:g} (σ of 1 km or "
                          "1000 rad); give variances in m² and rad²")
    scale = max(np.abs(cov).max(), 1e-300)
    asymmetry = np.abs(cov - cov.T).max()
    if asymmetry > 1e-9 * scale:
        raise BeliefError(f"{name} is not symmetric (max asymmetry {asymmetry:.3g})")
    sym = (cov + cov.T) / 2.0
    eig = np.linalg.eigvalsh(sym)
    if eig[0] < -_PSD_TOL * max(eig[-1], 0.0) - 1e-300:
        raise BeliefError(f"{name} is not positive semi-definite (smallest eigenvalue {eig[0]:.3g})")
    return sym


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
    _root: np.ndarray | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        mean = np.array(validate_pose(self.mean, "belief mean"), order="C")  # a copy: the caller's stays writeable
        cov = np.ascontiguousarray(validate_covariance(self.cov, "belief covariance"))
        self._freeze(mean, cov, self.frame)

    @classmethod
    def _trusted(cls, mean: np.ndarray, cov: np.ndarray, frame: str) -> PoseBelief:
        """Belief from values the library has just computed and guarantees, skipping the checks of ``__init__``.

        ``mean`` must be a C-contiguous float (4, 4) rigid transform (rotation orthonormal to rounding) and
        ``cov`` a C-contiguous, exactly symmetric (6, 6) matrix that is PSD up to rounding; both are taken
        over (frozen), not copied. Used by :func:`fit_belief`, whose Newton kernel produces exactly that.
        """
        belief = object.__new__(cls)
        belief._freeze(mean, cov, frame)
        return belief

    def _freeze(self, mean: np.ndarray, cov: np.ndarray, frame: str) -> None:
        """Store the (validated) fields read-only with the body-frame covariance; the sampling root is lazy."""
        body = _body_covariance(mean, cov)
        for array in (mean, cov, body):
            array.setflags(write=False)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", cov)
        object.__setattr__(self, "frame", frame)
        object.__setattr__(self, "_body_cov", body)
        object.__setattr__(self, "_root", None)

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
        return rng.standard_normal((n, 6)) @ self._sampling_root().T

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` particle poses ``exp(ξᵢ^) X̄`` in ``frame``, shape (n, 4, 4)."""
        return _perturbed_poses(self.sample_twists(n, rng), self.mean)

    def _sampling_root(self) -> np.ndarray:
        """``V Λ^½`` with ``cov = V Λ Vᵀ`` (negative rounding eigenvalues clipped), computed once per belief."""
        if self._root is None:
            eigval, eigvec = np.linalg.eigh(self.cov)
            root = eigvec * np.sqrt(np.clip(eigval, 0.0, None))
            root.setflags(write=False)
            object.__setattr__(self, "_root", root)
        return self._root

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
    max_iterations: int = _NEWTON_MAX_ITERATIONS,
    tol: float = _NEWTON_TOL,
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
        :class:`MeanNotFoundError` after ``max_iterations`` updates (or on a singular Newton Jacobian).

    Raises
    ------
    LikelihoodSumZeroError, SingleParticleError, MeanNotFoundError, BeliefError
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) == 0:
        raise BeliefError(f"poses must have shape (N, 4, 4) with N >= 1, got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise BeliefError("particle poses contain NaN or infinite entries")
    if int(max_iterations) != max_iterations or max_iterations < 0:
        raise BeliefError(f"max_iterations must be an integer >= 0, got {max_iterations}")
    w = _normalised_weights(len(poses), weights)
    if 1.0 - np.sum(w * w) <= _WEIGHT_EPS:
        raise SingleParticleError()
    active = w >= _WEIGHT_EPS
    if not active.all():
        poses, w = poses[active], w[active]
    mean = poses[np.argmax(w)] if initial_mean is None else validate_pose(initial_mean, "initial mean")
    mean, cov, iterations, residual, status = _newton_fit(
        _c_array(poses), _c_array(w), _c_array(mean), int(max_iterations), float(tol)
    )
    if status == _NO_CONVERGENCE:
        raise MeanNotFoundError(iterations, residual)
    if status == _NOT_ROTATION:  # particles that are not rigid transforms (e.g. reflections)
        validate_pose(mean, "fitted belief mean")
    return PoseBelief._trusted(mean, cov, frame)


def _c_array(x: np.ndarray) -> np.ndarray:
    """``x`` as a C-contiguous float array (the kernels' argument type), copied only if needed."""
    return np.ascontiguousarray(x, dtype=float)


# --- compiled kernels ----------------------------------------------------------------------------------------
# Explicit signatures compile (or load from the cache) at import, not inside the first (possibly timed) call.

_NOT_FINITE, _BAD_LAST_ROW, _NOT_ROTATION, _NO_CONVERGENCE = 1, 2, 3, 4  # kernel status codes (0: fine)


@numba.njit(numba.int64(_IN2), **_JIT)
def _pose_defect(pose: np.ndarray) -> int:
    """0 for a rigid transform; else the first defect: non-finite entries, a last row other than [0, 0, 0, 1]
    (``np.allclose`` tolerances), or a rotation block not in SO(3) within 1e-6 (:func:`se3.is_rotation`)."""
    for i in range(4):
        for j in range(4):
            if not np.isfinite(pose[i, j]):
                return _NOT_FINITE
    for j in range(3):
        if not abs(pose[3, j]) <= 1e-8:
            return _BAD_LAST_ROW
    if not abs(pose[3, 3] - 1.0) <= 1e-8 + 1e-5:
        return _BAD_LAST_ROW
    if not _is_rotation_one(pose[:3, :3], 1e-6):
        return _NOT_ROTATION
    return 0


@numba.njit(inline="always", **_JIT)
def _mul44(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b`` for rigid transforms (last rows [0, 0, 0, 1]); ``out`` must not alias ``a`` or ``b``."""
    for i in range(3):
        for j in range(4):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
        out[i, 3] += a[i, 3]
        out[3, i] = 0.0
    out[3, 3] = 1.0


@numba.njit(**_JIT)
def _solve6(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> bool:
    """Solve ``a x = b`` (6x6) by Gaussian elimination with partial pivoting; False if ``a`` is singular."""
    m = a.copy()
    r = b.copy()
    n = 6
    for col in range(n):
        pivot = col
        for row in range(col + 1, n):
            if abs(m[row, col]) > abs(m[pivot, col]):
                pivot = row
        if not abs(m[pivot, col]) > 1e-300:  # also catches NaN
            return False
        if pivot != col:
            for j in range(n):
                m[col, j], m[pivot, j] = m[pivot, j], m[col, j]
            r[col], r[pivot] = r[pivot], r[col]
        for row in range(col + 1, n):
            f = m[row, col] / m[col, col]
            for j in range(col, n):
                m[row, j] -= f * m[col, j]
            r[row] -= f * r[col]
    for row in range(n - 1, -1, -1):
        acc = r[row]
        for j in range(row + 1, n):
            acc -= m[row, j] * x[j]
        x[row] = acc / m[row, row]
    return True


@numba.njit(**_JIT)
def _orthonormalise(pose: np.ndarray) -> None:
    """Project the rotation block onto O(3) in place (removes accumulated rounding).

    Newton–Schulz iteration ``R ← R (3I − RᵀR) / 2`` for the polar factor (the nearest orthogonal matrix, as
    ``U Vᵀ`` of an SVD); it converges quadratically from any rotation that is orthonormal to ~1e-3.
    """
    rot = pose[:3, :3]
    gram = np.empty((3, 3))
    new = np.empty((3, 3))
    for _ in range(8):
        worst = 0.0
        for i in range(3):
            for j in range(3):
                gram[i, j] = rot[0, i] * rot[0, j] + rot[1, i] * rot[1, j] + rot[2, i] * rot[2, j]
                worst = max(worst, abs(gram[i, j] - (1.0 if i == j else 0.0)))
        if worst <= 1e-15:
            return
        for i in range(3):
            for j in range(3):
                new[i, j] = 1.5 * rot[i, j] - 0.5 * (
                    rot[i, 0] * gram[0, j] + rot[i, 1] * gram[1, j] + rot[i, 2] * gram[2, j]
                )
        rot[:, :] = new


@numba.njit(numba.types.Tuple((_OUT2, _OUT2, numba.int64, numba.float64, numba.int64))(
    _IN3, _IN1, _IN2, numba.int64, numba.float64), **_JIT)
def _newton_fit(
    poses: np.ndarray, w: np.ndarray, mean0: np.ndarray, max_iterations: int, tol: float
) -> tuple[np.ndarray, np.ndarray, int, float, int]:
    """Newton iteration for ``Σ wᵢ log(Xᵢ X̄⁻¹) = 0`` and the covariance ``Σ wᵢ ξᵢ ξᵢᵀ / (1 − Σ wᵢ²)``.

    Returns ``(mean, cov, iterations, residual, status)``; ``mean`` has its rotation projected back onto
    O(3); ``status`` is 0, ``_NO_CONVERGENCE`` or ``_NOT_ROTATION`` (the projected mean is not in SO(3),
    e.g. for reflected particles). Each step solves ``(Σ wᵢ J_r⁻¹(ξᵢ)) η = s`` (``J_r⁻¹(ξ) = J_l⁻¹(−ξ)``, the
    exact Jacobian of ``η ↦ Σ wᵢ log(exp(ξᵢ^) exp(−η^))``) and updates ``X̄ ← exp(η^) X̄``. Not converged:
    after ``max_iterations`` updates, or when the Jacobian is singular (or NaN).
    """
    k = poses.shape[0]
    mean = mean0.copy()
    inv = np.empty((4, 4))
    rel = np.empty((4, 4))
    step = np.empty((4, 4))
    xi = np.empty((k, 6))
    neg = np.empty(6)
    s = np.empty(6)
    eta = np.empty(6)
    jl = np.empty((6, 6))
    jac = np.empty((6, 6))
    work = np.empty((2, 3, 3))
    cov = np.empty((6, 6))
    residual = np.inf
    for iteration in range(max_iterations + 1):
        _inverse_into(mean, inv)
        s[:] = 0.0
        for i in range(k):
            _mul44(poses[i], inv, rel)
            _log_into(rel, xi[i])
            for a in range(6):
                s[a] += w[i] * xi[i, a]
        residual = np.sqrt(np.sum(s * s))
        if residual < tol:
            break
        if iteration == max_iterations:
            return mean, cov, iteration, residual, _NO_CONVERGENCE
        jac[:] = 0.0
        for i in range(k):
            for a in range(6):
                neg[a] = -xi[i, a]
            _left_jacobian_inv_into(neg, jl, work)
            for a in range(6):
                for b in range(6):
                    jac[a, b] += w[i] * jl[a, b]
        if not _solve6(jac, s, eta):
            return mean, cov, iteration, residual, _NO_CONVERGENCE
        _exp_into(eta, step)
        _mul44(step, mean, rel)
        mean[:] = rel
    bessel = 1.0 - np.sum(w * w)
    for a in range(6):
        for b in range(a, 6):
            acc = 0.0
            for i in range(k):
                acc += w[i] * xi[i, a] * xi[i, b]
            cov[a, b] = acc / bessel
            cov[b, a] = cov[a, b]
    _orthonormalise(mean)
    status = 0 if _is_rotation_one(mean[:3, :3], 1e-6) else _NOT_ROTATION
    return mean, cov, iteration, residual, status


@numba.njit(_OUT2(_IN2, _IN2), **_JIT)
def _body_covariance(mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``Ad(X̄⁻¹) Σ Ad(X̄⁻¹)ᵀ``, exactly symmetric (the covariance of the right perturbation, object frame)."""
    inv = np.empty((4, 4))
    ad_inv = np.empty((6, 6))
    _inverse_into(mean, inv)
    _adjoint_into(inv, ad_inv)
    tmp = ad_inv @ cov
    out = np.empty((6, 6))
    for a in range(6):
        for b in range(a, 6):
            acc = 0.0
            for c in range(6):
                acc += tmp[a, c] * ad_inv[b, c]
            out[a, b] = acc
    for a in range(6):
        for b in range(a):
            out[a, b] = out[b, a]
    return out


@numba.njit(_OUT3(_IN2, _IN2), **_JIT)
def _perturbed_poses(xi: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """``exp(ξᵢ^) X̄`` for twists ``ξ (n, 6)`` and a mean ``X̄ (4, 4)``, shape (n, 4, 4)."""
    out = np.empty((xi.shape[0], 4, 4))
    step = np.empty((4, 4))
    for i in range(xi.shape[0]):
        _exp_into(xi[i], step)
        _mul44(step, mean, out[i])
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
