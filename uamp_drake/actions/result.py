"""The outcome of a belief update by one action."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from uamp_drake.belief import PoseBelief


@dataclass(frozen=True)
class ActionResult:
    """New belief plus the per-particle failure record of one action.

    Attributes
    ----------
    belief : PoseBelief
        The belief after the action, relative to the action's gripper frame G (``X_GO``) unless the action
        documents otherwise. ``None`` when every particle failed.
    failed : (N,) bool array
        Particles whose outcome failed (unstable place, cannot be grasped, ...). Empty in linearised mode.
    reasons : tuple of str
        Distinct failure reasons, most frequent first.
    """

    belief: PoseBelief | None
    failed: np.ndarray
    reasons: tuple[str, ...] = ()

    @property
    def n_particles(self) -> int:
        return int(len(self.failed))

    @property
    def failure_fraction(self) -> float:
        """Fraction of particles that failed (0 in linearised mode unless the mean failed)."""
        return float(np.mean(self.failed)) if len(self.failed) else float(self.belief is None)

    @property
    def valid(self) -> bool:
        """True when no particle failed: only then may the planner choose the action."""
        return self.belief is not None and not bool(np.any(self.failed))

    @classmethod
    def from_failures(
        cls, belief: PoseBelief | None, failed: np.ndarray, reason_per_particle: np.ndarray
    ) -> ActionResult:
        """Build a result from a failure mask and an array of per-particle reason strings (distinct reasons of the
        failed particles, most frequent first, ties in string order)."""
        failed = np.asarray(failed, dtype=bool)
        if not failed.any():
            return cls(belief, failed, ())
        counts = Counter(str(r) for r in np.asarray(reason_per_particle, dtype=object)[failed].tolist())
        ordered = tuple(name for name, _ in sorted(counts.items(), key=lambda item: (-item[1], item[0])))
        return cls(belief, failed, ordered)
