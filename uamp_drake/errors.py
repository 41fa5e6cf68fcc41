"""The package's user-error base class: bad input the user can fix, as opposed to a bug.

Every error the package raises for bad input (an unknown part, malformed YAML or metadata, a mesh in the wrong
units, a number out of range, a search too large to run, an unreachable target) is a :class:`UampError`: the
part module's ``PartError``, the belief's ``BeliefError``, the planner's ``PlannerError``, the scenario's
``ScenarioError`` and the others subclass it. ``uamp`` (:func:`uamp_drake.cli.main`) prints such an error as one
line ``uamp: error: …`` and exits with status 2; any other exception is an internal error and keeps its
traceback (exit status 1). The message names the problem and, where there is one, the fix.

``UampError`` is a ``ValueError``, so code that catches ``ValueError`` (e.g. the planner, which turns an action
model's ``ValueError`` into an invalid candidate) keeps working.
"""

from __future__ import annotations

__all__ = ["NoPlanError", "SearchTooLargeError", "SimulationDiverged", "UampError"]


class UampError(ValueError):
    """Bad input the user can fix; the message names the problem and the fix."""


class SearchTooLargeError(UampError):
    """A planner search whose estimated number of action evaluations is above the allowed maximum."""


class NoPlanError(UampError):
    """No sequence of valid actions within the allowed number reaches the goal (e.g. an unreachable target)."""


class SimulationDiverged(UampError):
    """A simulated trial whose state became NaN or whose part left the workspace (e.g. too large a time step)."""
