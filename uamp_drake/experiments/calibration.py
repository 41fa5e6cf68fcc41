"""Belief calibration: do the predicted beliefs contain the outcomes the simulation actually produced?

For each executed action the planner predicted a belief (mean ``X̄``, covariance Σ; frame "G" while the part is
held, "W" once released) and the simulation produced a true pose ``X`` in the same frame. The error is expressed
in the part's own frame O (right perturbation, ``ξ = log(X̄⁻¹ X)``, ξ = [ρ; φ]) and compared with the predicted
body-frame covariance ``Σ' = Ad(X̄⁻¹) Σ Ad(X̄⁻¹)ᵀ`` (`PoseBelief.body_cov`):

* per action kind and per part-frame axis, the fraction of outcomes with ``|ξᵢ| <= 2 σᵢ`` (≈ 95.4 % for an honest
  Gaussian, much lower for an over-confident one), where ``σᵢ = max(√Σ'ᵢᵢ, floorᵢ)``: a collapsed axis
  (predicted σ = 0) gets the stated floor (default 0.1 mm, 0.1 mrad), so "zero uncertainty" is tested as
  "within 0.2 mm / 0.2 mrad";
* the mean NEES ``ξᵀ Σ'⁻¹ ξ`` (χ² with 6 degrees of freedom, mean 6 when honest) over the outcomes whose predicted
  covariance is full rank above the floors (every eigenvalue of ``F⁻¹ Σ' F⁻¹`` above 1, F = diag(floors)).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from uamp_drake import se3
from uamp_drake.belief import PoseBelief, validate_pose

AXES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
"""Part-frame axes of ξ = [ρ; φ]: translations along x_O, y_O, z_O, then rotations about them."""
DEFAULT_FLOORS: np.ndarray = np.array([1e-4] * 3 + [1e-4] * 3)
"""σ floors per axis: 0.1 mm (translation, metres) and 0.1 mrad (rotation, radians)."""
TWO_SIGMA_GAUSSIAN = 0.9544997361036416
"""P(|z| <= 2) for a standard normal z."""


@dataclass(frozen=True)
class Outcome:
    """One predicted belief and the pose the simulation produced after an action (same frame as the belief)."""

    kind: str
    predicted: PoseBelief
    X_true: np.ndarray
    trial: int = -1
    step: int = -1


def body_errors(means: np.ndarray, X_true: np.ndarray) -> np.ndarray:
    """Part-frame errors ``log(X̄⁻¹ X)`` (N, 6) [m, rad] of true poses (N,4,4) about predicted means (N,4,4)."""
    means = np.asarray(means, dtype=float)
    X_true = np.asarray(X_true, dtype=float)
    if means.shape != X_true.shape or means.shape[-2:] != (4, 4):
        raise ValueError(f"means and true poses must both be (N,4,4), got {means.shape} and {X_true.shape}")
    return se3.log(se3.inverse(means) @ X_true)


def axis_coverage(errors: np.ndarray, body_covs: np.ndarray, floors: np.ndarray = DEFAULT_FLOORS,
                  n_sigma: float = 2.0) -> np.ndarray:
    """(N, 6) bool: ``|ξᵢ| <= n_sigma · max(√Σ'ᵢᵢ, floorᵢ)`` per outcome and axis."""
    errors = np.asarray(errors, dtype=float)
    sigma = np.sqrt(np.clip(np.diagonal(np.asarray(body_covs, dtype=float), axis1=-2, axis2=-1), 0.0, None))
    sigma = np.maximum(sigma, np.asarray(floors, dtype=float))
    return np.abs(errors) <= n_sigma * sigma


def nees(errors: np.ndarray, body_covs: np.ndarray, floors: np.ndarray = DEFAULT_FLOORS) -> np.ndarray:
    """(N,) normalised estimation error squared ``ξᵀ Σ'⁻¹ ξ``; NaN where Σ' is not full rank above the floors."""
    errors = np.asarray(errors, dtype=float)
    covs = np.asarray(body_covs, dtype=float)
    f = np.asarray(floors, dtype=float)
    scaled = covs / np.multiply.outer(f, f)  # F⁻¹ Σ' F⁻¹
    full = np.linalg.eigvalsh(scaled)[..., 0] > 1.0
    out = np.full(len(errors), np.nan)
    if np.any(full):
        z = errors[full] / f
        out[full] = np.einsum("ni,ni->n", z, np.linalg.solve(scaled[full], z[..., None])[..., 0])
    return out


def calibration_table(outcomes: Iterable[Outcome], floors: np.ndarray = DEFAULT_FLOORS) -> dict:
    """Per action kind: coverage within ±2σ per part-frame axis, RMS error, mean predicted σ, and mean NEES.

    Returns a JSON-ready dict ``{kind: {"n", "within_2sigma": {axis: fraction}, "rms_error": {axis: value},
    "predicted_sigma": {axis: mean σ (unfloored)}, "collapsed": {axis: fraction of outcomes with σ below the
    floor}, "nees_mean", "nees_n"}}`` plus ``"floors"`` and ``"units"``. Translations in mm, rotations in mrad.
    """
    floors = np.asarray(floors, dtype=float)
    if floors.shape != (6,) or not np.all(floors > 0):
        raise ValueError(f"floors must be 6 positive numbers, got {floors!r}")
    by_kind: dict[str, list[Outcome]] = {}
    for o in outcomes:
        by_kind.setdefault(o.kind, []).append(o)
    scale = np.array([1e3] * 6)  # m → mm, rad → mrad
    table: dict = {"floors": dict(zip(AXES, (floors * scale).tolist(), strict=True)),
                   "units": "translation mm, rotation mrad (part frame)", "kinds": {}}
    for kind, items in by_kind.items():
        means = np.stack([validate_pose(o.predicted.mean, "predicted mean") for o in items])
        truths = np.stack([validate_pose(o.X_true, "true pose") for o in items])
        covs = np.stack([o.predicted.body_cov for o in items])
        err = body_errors(means, truths)
        within = axis_coverage(err, covs, floors)
        sigma = np.sqrt(np.clip(np.diagonal(covs, axis1=-2, axis2=-1), 0.0, None))
        n = nees(err, covs, floors)
        ok = np.isfinite(n)
        table["kinds"][kind] = {
            "n": len(items),
            "within_2sigma": dict(zip(AXES, within.mean(axis=0).tolist(), strict=True)),
            "rms_error": dict(zip(AXES, (np.sqrt((err**2).mean(axis=0)) * scale).tolist(), strict=True)),
            "predicted_sigma": dict(zip(AXES, (sigma.mean(axis=0) * scale).tolist(), strict=True)),
            "collapsed": dict(zip(AXES, (sigma < floors).mean(axis=0).tolist(), strict=True)),
            "nees_mean": float(n[ok].mean()) if np.any(ok) else None,
            "nees_n": int(ok.sum()),
        }
    return table


def format_table(table: dict) -> str:
    """Plain-text rendering of :func:`calibration_table` (fraction within ±2σ per axis; σ floors stated)."""
    f = table["floors"]
    lines = [f"belief calibration: fraction of outcomes within ±2σ per part-frame axis "
             f"(σ floors {f['x']:.2g} mm / {f['roll']:.2g} mrad; honest ≈ 0.95)",
             f"  {'action':<8}{'n':>5} " + " ".join(f"{a:>7}" for a in AXES) + "   NEES (n)"]
    for kind, row in table["kinds"].items():
        cov = " ".join(f"{row['within_2sigma'][a]:7.2f}" for a in AXES)
        ne = "   -" if row["nees_mean"] is None else f"{row['nees_mean']:7.2f} ({row['nees_n']})"
        lines.append(f"  {kind:<8}{row['n']:>5} {cov}  {ne}")
        lines.append(f"  {'':<8}{'σ':>5} " + " ".join(f"{row['predicted_sigma'][a]:7.3f}" for a in AXES)
                     + "   predicted σ (mean)")
        lines.append(f"  {'':<8}{'rms':>5} " + " ".join(f"{row['rms_error'][a]:7.3f}" for a in AXES)
                     + "   RMS error")
    return "\n".join(lines)


def outcomes_from_steps(kinds: Sequence[str], predicted: Sequence[PoseBelief],
                        true_poses: Sequence[np.ndarray | None], trial: int) -> list[Outcome]:
    """`Outcome` per executed step of one trial (steps with a ``None`` true pose were not executed)."""
    return [Outcome(k, b, np.asarray(X, dtype=float), trial, i)
            for i, (k, b, X) in enumerate(zip(kinds, predicted, true_poses, strict=True)) if X is not None]
