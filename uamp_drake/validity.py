"""Validity of a belief update: the one rule set of the planner and the closed-loop estimator.

An update of :mod:`uamp_drake.actions` (an `ActionResult`, beliefs relative to the gripper frame G) is **valid**
only when all of these hold:

1. **it ran**: the action model raised none of `UPDATE_ERRORS` (bad geometry, a failed fit; the typed starvation
   errors `LikelihoodSumZeroError` / `SingleParticleError` are value errors too);
2. **no particle failed** (`ActionResult.valid`): a fit to the survivors would describe only the part of the
   belief for which the action works, not the outcome of the action on the whole belief;
3. **no starvation** (Touch and Look): the fitted covariance keeps the prior's numerical rank (`covariance_rank`).
   With fewer weighted particles than dimensions the fit is singular and claims to know some axes exactly, which is
   an artefact of too few particles, not information.

`judge_update` applies the rules to one attempt; `update_with_retries` re-runs a starved sensing update with twice
as many fresh particles (same generator) while that stays within ``max_particles``. The planner judges each
candidate once (a starved candidate is simply not chosen); the Drake estimator retries, because the action has
happened and only its observation is left to use.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from uamp_drake.actions.result import ActionResult
from uamp_drake.belief import LikelihoodSumZeroError, PoseBelief, SingleParticleError

#: action kinds whose update is a particle filter on an observation (rule 3 applies)
SENSING = frozenset({"touch", "look"})
#: exceptions of an action model that make an update invalid instead of aborting the caller
UPDATE_ERRORS: tuple[type[BaseException], ...] = (ValueError, ArithmeticError, np.linalg.LinAlgError)
#: reason of rule 3
STARVED = "particle starvation: the fitted covariance lost rank"
#: relative eigenvalue tolerance of `covariance_rank`
RANK_TOLERANCE = 1e-9


def covariance_rank(cov: np.ndarray, rel_tol: float = RANK_TOLERANCE) -> int:
    """Numerical rank of a covariance: eigenvalues above ``rel_tol`` times the largest."""
    eig = np.linalg.eigvalsh(np.asarray(cov, dtype=float))
    return int(np.sum(eig > rel_tol * max(float(eig[-1]), 1e-300)))


@dataclass(frozen=True)
class UpdateVerdict:
    """The judged outcome of a belief update.

    ``result`` is the update's `ActionResult` (``None`` if it raised); ``reasons`` is empty exactly when the update
    is valid, else the failed particles' reasons, the error text or `STARVED`. ``failure_fraction`` is the
    fraction of failed particles (1 for a raised or starved update). ``starved`` marks a sensing update that rule 3
    or a typed starvation error rejected (a retry with more particles may help). ``n_particles`` and
    ``attempts`` describe the last attempt and how many were made.
    """

    result: ActionResult | None
    reasons: tuple[str, ...]
    failure_fraction: float
    starved: bool = False
    n_particles: int = 0
    attempts: int = 1

    @property
    def valid(self) -> bool:
        return not self.reasons

    @property
    def belief(self) -> PoseBelief | None:
        """The updated belief (frame "G") of a valid update, else ``None``."""
        return self.result.belief if self.valid else None

    @property
    def reason(self) -> str:
        """The reasons as one string ("" when valid)."""
        return "; ".join(self.reasons)


def judge_update(kind: str, belief_in: PoseBelief, run: Callable[[], ActionResult]) -> UpdateVerdict:
    """Run one update (``run()``, the action model with its arguments bound) and apply the rules of the module.

    ``belief_in`` is the belief the update started from (its rank is the reference of rule 3); ``kind`` is the
    action kind. Exceptions other than `UPDATE_ERRORS` propagate.
    """
    try:
        result = run()
    except (LikelihoodSumZeroError, SingleParticleError) as err:
        return UpdateVerdict(None, (str(err),), 1.0, starved=kind in SENSING)
    except UPDATE_ERRORS as err:
        return UpdateVerdict(None, (str(err),), 1.0)
    n = result.n_particles
    if not result.valid:
        return UpdateVerdict(result, result.reasons, result.failure_fraction, n_particles=n)
    if kind in SENSING and covariance_rank(result.belief.cov) < covariance_rank(belief_in.cov):
        return UpdateVerdict(result, (STARVED,), 1.0, starved=True, n_particles=n)
    return UpdateVerdict(result, (), 0.0, n_particles=n)


def update_with_retries(kind: str, belief_in: PoseBelief, run: Callable[[int], ActionResult], n_particles: int,
                        max_particles: int) -> UpdateVerdict:
    """`judge_update` of ``run(n)`` for ``n = n_particles``, doubled after each starved attempt while
    ``n <= max_particles``: the first valid verdict, or the last invalid one (a verdict that is invalid for another
    reason than starvation is returned at once). ``run(n)`` must draw fresh particles on every call."""
    if n_particles < 1 or max_particles < n_particles:
        raise ValueError(f"need 1 <= n_particles <= max_particles, got {n_particles} and {max_particles}")
    n, attempts = int(n_particles), 1
    while True:
        verdict = judge_update(kind, belief_in, functools.partial(run, n))
        if not verdict.starved or 2 * n > max_particles:
            return replace(verdict, n_particles=verdict.n_particles or n, attempts=attempts)
        n, attempts = 2 * n, attempts + 1
