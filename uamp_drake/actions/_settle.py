"""Re-cut and continue: the consistent contact of the grasp and push walks (issue 20; departs from ALGORITHMS.md
§4.3, §5.3).

Grasp and push cut the mesh by the gripper's region (:mod:`._cut`) once, at the particle's start pose, and their
contact walks then turn that cut as a rigid body. The region is fixed to the gripper, not to the part: when the
part turns, material enters and leaves it. Where the pads (the closed fingers) catch only part of a section, the
rigid walk can turn the cut by ~90° until the region's own boundary edges lie flat on the pads while real material,
which has turned into the region, reaches past them: a predicted pose with a pad inside the part.

:func:`settle` therefore accepts a predicted pose only where the contact is **consistent**: the cut of the whole
mesh by the region *at that pose* lies on the contact side of the pads (or the pushing face), to
``Tolerances.penetration`` (at most 0.05 mm), and still holds the part by the action's own rule (grasp: the pad contact
hulls intersect, phase 5; push: the CoG between the ends of the contact on the face). A particle whose pose is not
consistent continues from it: the action is evaluated again with the cut at that pose (re-cut → walk), at most
:data:`MAX_ROUNDS` times. A consistent pose is a fixed point of that iteration (the pads already at the extreme
points of its cut, an edge flat, nothing to turn). A particle that reaches none fails with the action's named
reason; a round's own failure ("Unstable after gripping", "gripper does not reach the object", …) is its reason.

The rounds of a batch are kept (:class:`Round`): the linearised mode chains the Jacobians of the rounds its single
pose went through, so it predicts the same pose as a particle at the mean.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

#: Re-cut rounds after the first evaluation; the boxes of issue 20 and the bench scenes settle in one.
MAX_ROUNDS = 4


class Round(NamedTuple):
    """One evaluation of the action on a batch: ``rows (K,)`` the indices of its poses in the original batch,
    ``X_GO (K, 4, 4)`` its start poses, ``contacts`` the action's contact record for them."""

    rows: np.ndarray
    X_GO: np.ndarray
    contacts: Any


def settle(
    step: Callable[[np.ndarray, np.ndarray | None, bool], tuple[np.ndarray, np.ndarray, Any]],
    consistent: Callable[[np.ndarray, Any, np.ndarray], np.ndarray],
    X_GO: np.ndarray,
    split_coins: np.ndarray | None,
    reason: str,
    max_rounds: int = MAX_ROUNDS,
) -> tuple[np.ndarray, np.ndarray, tuple[Round, ...]]:
    """Evaluate ``step`` until every particle's predicted pose is consistent (module docstring).

    Parameters
    ----------
    step : (X_GO (K, 4, 4), coins (K,) or None, again) -> (X_GO_new (K, 4, 4), reasons (K,) object, contacts)
        One evaluation of the action (cut at the given poses, walk; ``again`` for the continuations); failed rows
        keep their pose, except rows with ``reason``: a step of the walk (turned to the cut's first flat edge),
        continued from its new pose.
    consistent : (X_GO_new (J, 4, 4), contacts, local (J,)) -> (J,) bool
        Whether the predicted poses of the rows ``local`` of a round (indices into its batch) are consistent.
    X_GO : (N, 4, 4) start poses.
    split_coins : (N,) balance coins, or None (the first round then resolves balanced particles by parity, and so
        do the later rounds, by the particle's index in the original batch).
    reason : the failure of a particle with no consistent pose after ``max_rounds`` re-cuts.

    Returns
    -------
    X_GO_new (N, 4, 4) (failed rows: their start pose), reasons (N,) object ("" = ok), and the rounds.
    """
    n = len(X_GO)
    out, reasons, contacts = step(X_GO, split_coins, False)
    out, reasons = np.array(out), np.array(reasons, dtype=object)
    rounds = [Round(np.arange(n), X_GO, contacts)]
    coins = split_coins if split_coins is not None else np.arange(n) % 2 == 1
    batch = rounds[0].rows
    for r in range(max_rounds + 1):
        held = np.flatnonzero(reasons[batch] == "")
        redo = batch[np.sort(np.concatenate([held[~consistent(out[batch[held]], contacts, held)],
                                             np.flatnonzero(reasons[batch] == reason)]))]
        if redo.size == 0:
            break
        if r == max_rounds:
            reasons[redo] = reason
            break
        start = out[redo]
        new, new_reasons, contacts = step(start, coins[redo], True)
        out[redo], reasons[redo] = new, new_reasons
        batch = redo
        rounds.append(Round(redo, start, contacts))
    failed = reasons != ""
    out[failed] = X_GO[failed]
    return out, reasons, tuple(rounds)


def linear_chain(rounds: tuple[Round, ...], jacobian: Callable[[Round, np.ndarray], np.ndarray],
                 out: np.ndarray) -> np.ndarray:
    """``(6, 6)`` Jacobian of a single pose's settled outcome ``out (4, 4)`` w.r.t. a left perturbation of its
    start: the product of the rounds' Jacobians, ``jacobian(round, X_out (4, 4))`` each (its start pose is
    ``round.X_GO[0]``, its outcome the next round's start, the last one's ``out``)."""
    jac = np.eye(6)
    for k, rnd in enumerate(rounds):
        X_next = rounds[k + 1].X_GO[0] if k + 1 < len(rounds) else out
        jac = jacobian(rnd, X_next) @ jac
    return jac
