"""Uncertainty-aware action planning (paper §III-E, ALGORITHMS.md §6).

A planner state is the pose belief of the part, the gripper pose and whether the part is held. While held the
belief is ``X_GO`` (frame "G", relative to the gripper); once released it is ``X_WO`` (frame "W"). Actions are
gripper poses of one of five kinds; their effect on the belief comes from injected *action models* (by default
the ones in :mod:`uamp_drake.actions`), so the search can be tested with simple fakes.

Callers search through :meth:`Planner.best_plan` (the cheapest plan below a score threshold, else the lowest-score
plan, for a pluggable goal), which combines the two searches underneath:

* :meth:`Planner.best_per_depth` — exhaustive enumeration to a depth, returning the best score among *grasped*
  states for each number of actions (what Table I reports);
* :meth:`Planner.search` — uniform-cost search with a depth limit and pluggable cost and goal that stops at the
  first goal state.

An action is valid only when its update is (:mod:`uamp_drake.validity`, the rules the Drake estimator applies too):
it raised no action error, no particle failed, and a sensing update (Touch, Look; particle filters with few
particles) kept the prior's covariance rank — a lower rank is particle starvation, not information.

Before an exhaustive search starts, :meth:`Planner.estimate_evaluations` bounds its number of action evaluations
from the depth and the candidate counts, and a search above ``max_evaluations`` is refused.

Random numbers: the planner owns a seed. Every action evaluation and every candidate subset draws from a
generator seeded by (seed, digest of the state[, digest of the action]), so a result depends only on *what* is
evaluated, not on the order of the search. Identical evaluations are memoised (keyed by content digests, so equal
states reached by different paths hit), and the three action sets of Table I see common random numbers: "all" is
never worse than "extrinsic" or "static". Digests are bit for bit, and OpenBLAS picks its kernels by CPU: the
last-bit differences between kernels re-seed the draws, so another CPU can find another plan from the same input
(docs/ARCHITECTURE.md, "Random numbers across CPUs"); on one machine results are reproducible.

Cost cuts that keep the enumeration exhaustive: a grasp equal to an earlier one turned by π about the approach axis
is not a separate candidate (the gripper is symmetric under that turn, so the outcome is the same); branches that
cannot end held are not evaluated; the validity check runs before the action model; place/grasp/push are
:class:`ScreenedModel` s that stop after the first failing particle of a 10-particle screen (valid results are
bit-identical); :meth:`Planner.best_per_depth` can split the root's subtrees over forked processes.
"""

from __future__ import annotations

import hashlib
import heapq
import itertools
import time
import warnings
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from uamp_drake import candidates as cand
from uamp_drake import se3
from uamp_drake.actions.result import ActionResult
from uamp_drake.belief import BeliefError, PoseBelief, resolve_coefficients, validate_pose
from uamp_drake.errors import SearchTooLargeError, UampError
from uamp_drake.validity import judge_update

ACTION_KINDS: tuple[str, ...] = ("touch", "look", "place", "grasp", "push")
ACTION_SETS: dict[str, frozenset[str]] = {
    "all": frozenset(ACTION_KINDS),
    "extrinsic": frozenset({"place", "grasp", "push"}),
    "static": frozenset({"touch", "look"}),
}
#: whether the part is held after an action of each kind
HOLDS_AFTER: dict[str, bool] = {"touch": True, "look": True, "place": False, "grasp": True, "push": False}
#: whether an action of each kind needs the part to be held
NEEDS_HELD: dict[str, bool] = {"touch": True, "look": True, "place": True, "grasp": False, "push": False}

#: ``model(belief_GO, X_WG, rng) -> ActionResult``: an action model with its part and parameters bound.
ActionModel = Callable[[PoseBelief, np.ndarray, np.random.Generator], ActionResult]
#: particles of an extrinsic update evaluated first; if one fails the action is invalid without the rest
SCREEN_PARTICLES = 10
#: default limit of a search's estimated action evaluations (:meth:`Planner.estimate_evaluations`): minutes of
#: planning at about 0.5 ms per evaluation (``uamp plan --depth 4`` estimates 112 455, ``--depth 5`` 2.2 million)
DEFAULT_MAX_EVALUATIONS = 1_000_000


class PlannerError(UampError):
    """Bad planner input (unknown action kind or set, wrong frame, missing model)."""


def _digest(*arrays: np.ndarray | bytes) -> bytes:
    """Content digest of byte strings and finite float arrays (bit for bit)."""
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        if isinstance(a, bytes):
            h.update(a)
            continue
        a = np.ascontiguousarray(a, dtype=float)
        if not np.all(np.isfinite(a)):
            raise PlannerError("cannot digest non-finite planner content (NaN or inf in a belief or pose)")
        h.update(a.tobytes())
    return h.digest()


def _rigid_pose(X: np.ndarray, name: str) -> np.ndarray:
    """A read-only copy of ``X`` (4x4, a rigid transform) or :class:`PlannerError` naming its defect."""
    try:
        X = np.array(validate_pose(X, name), order="C")
    except BeliefError as err:
        raise PlannerError(str(err)) from None
    X.setflags(write=False)
    return X


def _words(digest: bytes) -> list[int]:
    return [int.from_bytes(digest[i : i + 4], "little") for i in range(0, len(digest), 4)]


@dataclass(frozen=True, eq=False)
class Action:
    """One action: its kind and the gripper pose ``X_WG`` (4x4, world, metres) that defines it.

    For place ``X_WG`` is the gripper at release, for push the gripper at the end of the push, for grasp the
    gripper when the fingers close, for touch the gripper at contact, for look the gripper in front of the camera.
    ``label`` names the candidate (face, grasp, vertex, edge or roll) for people; it does not change the action.
    """

    kind: str
    X_WG: np.ndarray
    label: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ACTION_KINDS:
            raise PlannerError(f"unknown action kind {self.kind!r}; expected one of {ACTION_KINDS}")
        X = _rigid_pose(self.X_WG, f"{self.kind} action X_WG")
        object.__setattr__(self, "X_WG", X)

    @property
    def key(self) -> bytes:
        """Digest identifying the action (kind and pose)."""
        return _digest(self.kind.encode(), self.X_WG)


@dataclass(frozen=True, eq=False)
class PlannerState:
    """Belief of the part, gripper pose ``X_WG`` and whether the part is held.

    ``belief`` is ``X_GO`` (frame "G") while ``grasped`` and ``X_WO`` (frame "W") otherwise.
    """

    belief: PoseBelief
    X_WG: np.ndarray
    grasped: bool

    def __post_init__(self) -> None:
        expected = "G" if self.grasped else "W"
        if self.belief.frame != expected:
            raise PlannerError(
                f"a {'grasped' if self.grasped else 'released'} state needs a belief in frame {expected!r}, "
                f"got {self.belief.frame!r}"
            )
        X = _rigid_pose(self.X_WG, "PlannerState X_WG")
        object.__setattr__(self, "X_WG", X)

    @property
    def key(self) -> bytes:
        """Digest of the state's content (mean, covariance, gripper pose, grasped flag)."""
        return _digest(bytes([self.grasped]), self.belief.mean, self.belief.cov, self.X_WG)

    @property
    def belief_W(self) -> PoseBelief:
        """The belief ``X_WO`` in the world."""
        return self.belief.transformed(self.X_WG, "W") if self.grasped else self.belief


@dataclass(frozen=True)
class Transition:
    """Outcome of applying an action: the next state (``None`` if the action is invalid) and why."""

    state: PlannerState | None
    score: float
    failure_fraction: float = 0.0
    reasons: tuple[str, ...] = ()

    @property
    def valid(self) -> bool:
        return self.state is not None


@dataclass(frozen=True)
class PlanStep:
    """One step of a plan: the action and the predicted state and score after it."""

    action: Action
    state: PlannerState
    score: float


@dataclass(frozen=True)
class Plan:
    """A sequence of actions from a root state with its predicted final score and cost."""

    root: PlannerState
    root_score: float
    steps: tuple[PlanStep, ...] = ()
    cost: float = 0.0

    @property
    def actions(self) -> tuple[Action, ...]:
        return tuple(s.action for s in self.steps)

    @property
    def kinds(self) -> list[str]:
        return [s.action.kind for s in self.steps]

    @property
    def score(self) -> float:
        return self.steps[-1].score if self.steps else self.root_score

    @property
    def final_state(self) -> PlannerState:
        return self.steps[-1].state if self.steps else self.root

    def to_json(self) -> dict:
        """JSON-ready ``score``, action ``kinds`` and per-step gripper pose ``[x y z roll pitch yaw]`` (m, rad),
        score and σ (mm, mrad)."""
        steps = [{"action": s.action.kind,
                  "gripper_pose": [float(v) for v in se3.matrix_to_xyzrpy(s.action.X_WG)],
                  "score": float(s.score),
                  "sigma_t_mm": [float(v) for v in s.state.belief.sigma_t_mm],
                  "sigma_r_mrad": [float(v) for v in s.state.belief.sigma_r_mrad]} for s in self.steps]
        return {"score": float(self.score), "actions": self.kinds, "steps": steps}


@dataclass
class PlannerStats:
    """Counters of one planner: action evaluations, memo hits, invalid actions."""

    evaluations: int = 0
    memo_hits: int = 0
    invalid: int = 0
    rejected_by_validity: int = 0
    reasons: dict[str, int] = field(default_factory=dict)
    seconds_by_kind: dict[str, float] = field(default_factory=dict)
    evaluations_by_kind: dict[str, int] = field(default_factory=dict)

    def merge(self, other: PlannerStats) -> None:
        """Add another planner's counters (e.g. of a worker process) to these."""
        self.evaluations += other.evaluations
        self.memo_hits += other.memo_hits
        self.invalid += other.invalid
        self.rejected_by_validity += other.rejected_by_validity
        for mine, theirs in ((self.reasons, other.reasons), (self.seconds_by_kind, other.seconds_by_kind),
                             (self.evaluations_by_kind, other.evaluations_by_kind)):
            for k, v in theirs.items():
                mine[k] = mine.get(k, 0) + v


_FORKED: tuple | None = None
"""(planner, root, root score, root actions, depth, kinds) inherited by forked workers of best_per_depth."""


def _subtree_in_worker(index: int) -> tuple[list[Plan | None], PlannerStats]:
    planner, root, root_score, actions, depth, kinds = _FORKED
    planner.stats = PlannerStats()
    best: list[Plan | None] = [None] * (depth + 1)
    planner._visit_action(root, root_score, root, (), actions[index], depth, kinds, best)
    return best, planner.stats


def resolve_action_set(action_set: str | Iterable[str]) -> frozenset[str]:
    """Action kinds of a named set ("all", "extrinsic", "static") or of an explicit collection of kinds."""
    if isinstance(action_set, str):
        if action_set not in ACTION_SETS:
            raise PlannerError(f"unknown action set {action_set!r}; expected one of {sorted(ACTION_SETS)}")
        return ACTION_SETS[action_set]
    kinds = frozenset(action_set)
    unknown = kinds - set(ACTION_KINDS)
    if unknown:
        raise PlannerError(f"unknown action kinds {sorted(unknown)}")
    return kinds


def unit_cost(state: PlannerState, action: Action) -> float:
    """Default cost: one per action (uniform-cost search is then breadth-first)."""
    return 1.0


def pose_goal(
    X_WO_goal: np.ndarray, tol_t: float, tol_r: float, *, grasped: bool | None = None
) -> Callable[[PlannerState, float], bool]:
    """Goal check accepting states whose world mean is within ``tol_t`` [m] and ``tol_r`` [rad] of ``X_WO_goal``.

    ``grasped`` optionally requires the part to be held (True) or released (False).
    """
    goal_inv = se3.inverse(np.asarray(X_WO_goal, dtype=float))

    def check(state: PlannerState, score: float) -> bool:
        if grasped is not None and state.grasped != grasped:
            return False
        D = state.belief_W.mean @ goal_inv
        angle = np.arccos(np.clip((np.trace(D[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
        return bool(np.linalg.norm(D[:3, 3]) < tol_t and angle < tol_r)

    return check


class Planner:
    """Candidate generation, memoised action application and search for one part.

    Parameters
    ----------
    part : uamp_drake.part.Part
        Provides ``hull_vertices``, ``hull_faces``, ``cog``, ``grasps`` and ``symmetric_x``.
    models : mapping kind -> ActionModel
        Belief updates, gripper-frame in and out (see :data:`ActionModel`). Kinds without a model are never
        candidates. :func:`default_action_models` builds the real ones.
    coeffs : score coefficients ("full", "symmetric_x" or (6,6)); default from ``part.symmetric_x``.
    support_z : height of the support plane [m].
    pusher_half_width : distance from the gripper frame to the pushing face along z_G [m] (half the finger width).
    looked_point : (3,) world point at which Look presents the part's CoG to the camera [m].
    validity : optional ``validity(state, action) -> bool`` (e.g. a Drake collision check); False ⇒ never chosen.
    seed : seed of the planner's random numbers.
    n_touch, n_push, n_look : candidate counts (random subsets for touch vertices and push edges; ``n_push=None``:
        every edge of the projected hull, no draw).
    """

    def __init__(
        self,
        part,
        models: Mapping[str, ActionModel],
        *,
        coeffs: str | np.ndarray | None = None,
        support_z: float = 0.0,
        pusher_half_width: float = 0.0085,
        looked_point: np.ndarray | None = None,
        validity: Callable[[PlannerState, Action], bool] | None = None,
        seed: int = 0,
        n_touch: int = 10,
        n_push: int | None = 10,
        n_look: int = 4,
    ) -> None:
        unknown = set(models) - set(ACTION_KINDS)
        if unknown:
            raise PlannerError(f"models for unknown action kinds {sorted(unknown)}")
        if "look" in models and looked_point is None:
            raise PlannerError("a look model needs a looked_point (where the camera sees the part)")
        self.part = part
        self.models = dict(models)
        if coeffs is None:
            coeffs = "symmetric_x" if getattr(part, "symmetric_x", False) else "full"
        self.coeffs = resolve_coefficients(coeffs)
        self.support_z = float(support_z)
        self.pusher_half_width = float(pusher_half_width)
        self.looked_point = None if looked_point is None else np.asarray(looked_point, dtype=float)
        self.validity = validity
        self.seed = int(seed)
        self.n_touch, self.n_look = int(n_touch), int(n_look)
        self.n_push = None if n_push is None else int(n_push)
        self.faces = cand.stable_faces(part)
        self._roll_duplicates = cand.roll_duplicate_grasps(part.grasps)
        self._down = cand.vertex_down_directions(part)
        self.stats = PlannerStats()
        self._memo: dict[tuple[bytes, bytes], Transition] = {}
        self._candidate_memo: dict[bytes, list[Action]] = {}

    # ----------------------------------------------------------------------------------------------------
    # random numbers
    # ----------------------------------------------------------------------------------------------------
    def rng_for(self, *digests: bytes, stream: int = 0) -> np.random.Generator:
        """Generator seeded by the planner seed, a stream id and content digests (common random numbers)."""
        words = [self.seed, stream]
        for d in digests:
            words.extend(_words(d))
        return np.random.default_rng(words)

    # ----------------------------------------------------------------------------------------------------
    # scoring, candidates, application
    # ----------------------------------------------------------------------------------------------------
    def score(self, state: PlannerState) -> float:
        """Uncertainty score (paper eq. 6) of a state's belief."""
        return state.belief.score(self.coeffs)

    def candidates(self, state: PlannerState, kinds: Iterable[str] = ACTION_KINDS) -> list[Action]:
        """Candidate actions at ``state`` restricted to ``kinds`` (ALGORITHMS.md §6.3 order).

        Held: place (stable faces), touch (hull vertices), look (rolls). Released: grasp, push. The random
        subsets come from a generator seeded by the state, so they are the same for every action set.
        """
        kinds = set(kinds)
        everything = self._all_candidates(state)
        return [a for a in everything if a.kind in kinds]

    def _all_candidates(self, state: PlannerState) -> list[Action]:
        key = state.key
        cached = self._candidate_memo.get(key)
        if cached is not None:
            return cached
        rng = self.rng_for(key, stream=1)
        mean = state.belief.mean
        out: list[Action] = []
        if state.grasped:
            if "place" in self.models:
                for face, X in cand.place_poses(self.faces, mean, state.X_WG, support_z=self.support_z):
                    out.append(Action("place", X, f"face {face}"))
            if "touch" in self.models:
                for v, X in cand.touch_poses(self.part, self._down, mean, state.X_WG, rng,
                                             support_z=self.support_z, n_candidates=self.n_touch):
                    out.append(Action("touch", X, f"vertex {v}"))
            if "look" in self.models:
                for k, X in cand.look_poses(self.part, mean, state.X_WG, self.looked_point, n_rolls=self.n_look):
                    out.append(Action("look", X, f"roll {k}"))
        else:
            if "grasp" in self.models:
                for name, X in cand.grasp_poses(self.part, mean, skip=self._roll_duplicates):
                    out.append(Action("grasp", X, name))
            if "push" in self.models:
                for edge, X in cand.push_poses(
                    self.part, mean, state.belief.cov, rng, support_z=self.support_z,
                    pusher_half_width=self.pusher_half_width, n_candidates=self.n_push,
                ):
                    out.append(Action("push", X, f"edge {edge}"))
        self._candidate_memo[key] = out
        return out

    def apply(self, state: PlannerState, action: Action) -> Transition:
        """Apply ``action`` at ``state`` (memoised): the next state, or an invalid transition with reasons.

        Frames: place/touch/look keep the held belief ``X_GO`` (the gripper moves with the part); grasp and push
        first re-express the world belief in the action's gripper frame. Place and push return a world belief.
        """
        if NEEDS_HELD[action.kind] != state.grasped:
            raise PlannerError(
                f"{action.kind} needs the part {'held' if NEEDS_HELD[action.kind] else 'released'}"
            )
        memo_key = (state.key, action.key)
        hit = self._memo.get(memo_key)
        if hit is not None:
            self.stats.memo_hits += 1
            return hit
        transition = self._evaluate(state, action, memo_key)
        self._memo[memo_key] = transition
        if not transition.valid:
            self.stats.invalid += 1
            for r in transition.reasons:
                self.stats.reasons[r] = self.stats.reasons.get(r, 0) + 1
        return transition

    def _evaluate(self, state: PlannerState, action: Action, memo_key: tuple[bytes, bytes]) -> Transition:
        if self.validity is not None and not self.validity(state, action):
            self.stats.rejected_by_validity += 1
            return Transition(None, np.inf, 1.0, ("rejected by the validity check",))
        model = self.models.get(action.kind)
        if model is None:
            raise PlannerError(f"no model for action kind {action.kind!r}")
        belief_in = state.belief if state.grasped else state.belief.transformed(se3.inverse(action.X_WG), "G")
        rng = self.rng_for(*memo_key, stream=2)
        self.stats.evaluations += 1
        kind = action.kind
        t0 = time.perf_counter()
        call = getattr(model, "screened", model)
        try:
            verdict = judge_update(kind, belief_in, lambda: call(belief_in, action.X_WG, rng))
        finally:
            st = self.stats
            st.seconds_by_kind[kind] = st.seconds_by_kind.get(kind, 0.0) + time.perf_counter() - t0
            st.evaluations_by_kind[kind] = st.evaluations_by_kind.get(kind, 0) + 1
        if not verdict.valid:
            return Transition(None, np.inf, verdict.failure_fraction, verdict.reasons)
        belief = verdict.belief
        held = HOLDS_AFTER[action.kind]
        if belief.frame != "G":
            raise PlannerError(f"{action.kind} model returned a belief in frame {belief.frame!r}, expected 'G'")
        if not held:
            belief = belief.transformed(action.X_WG, "W")
        nxt = PlannerState(belief, action.X_WG, held)
        return Transition(nxt, self.score(nxt), 0.0, ())

    # ----------------------------------------------------------------------------------------------------
    # searches
    # ----------------------------------------------------------------------------------------------------
    def root_plan(self, root: PlannerState) -> Plan:
        return Plan(root, self.score(root))

    def best_per_depth(
        self, root: PlannerState, depth: int = 3, action_set: str | Iterable[str] = "all", *, processes: int = 1,
        max_evaluations: int | None = DEFAULT_MAX_EVALUATIONS,
    ) -> list[Plan | None]:
        """Exhaustive enumeration: the lowest-score plan ending grasped for each number of actions 0..depth.

        Only valid actions are expanded. Ties keep the first plan in candidate order (the reference's
        breadth-first creation order). Entry k is ``None`` when no sequence of k actions ends with the part held.
        Branches that cannot end held within the depth (a place or push as the last action, or no grasp in the
        set) are not evaluated.

        ``processes`` > 1 explores the subtrees of the root's actions in that many forked worker processes (POSIX
        only). The result is identical (random numbers depend on the evaluated content only, ties go to the
        earlier root action); the workers' counters are added to :attr:`stats`, their memos are not kept.
        A search whose :meth:`estimate_evaluations` is above ``max_evaluations`` is refused before it starts.
        """
        if depth < 0:
            raise PlannerError(f"depth must be >= 0, got {depth}")
        if processes < 1:
            raise PlannerError(f"processes must be >= 1, got {processes}")
        kinds = resolve_action_set(action_set)
        self.check_search_size(root, depth, kinds, max_evaluations, end_held=True)
        root_score = self.score(root)
        best: list[Plan | None] = [None] * (depth + 1)
        if root.grasped:
            best[0] = Plan(root, root_score)
        if depth == 0:
            return best
        actions = self._expandable(root, 0, depth, kinds)
        if processes == 1 or len(actions) < 2:
            for action in actions:
                self._visit_action(root, root_score, root, (), action, depth, kinds, best)
            return best
        return self._best_in_workers(root, root_score, actions, depth, kinds, best, processes)

    def _expandable(self, state: PlannerState, d: int, depth: int, kinds: frozenset[str]) -> list[Action]:
        """Candidates at ``state`` (d actions done) after which the part can still end held within ``depth``."""
        left_after = depth - d - 1
        return [a for a in self.candidates(state, kinds)
                if HOLDS_AFTER[a.kind] or (left_after >= 1 and "grasp" in kinds)]

    def _visit_action(self, root: PlannerState, root_score: float, state: PlannerState,
                      steps: tuple[PlanStep, ...], action: Action, depth: int, kinds: frozenset[str],
                      best: list[Plan | None]) -> None:
        """Apply ``action`` at ``state`` and enumerate the subtree below it, updating ``best`` in place."""
        tr = self.apply(state, action)
        if not tr.valid:
            return
        steps = (*steps, PlanStep(action, tr.state, tr.score))
        d = len(steps)
        if tr.state.grasped and (best[d] is None or tr.score < best[d].score):
            best[d] = Plan(root, root_score, steps, float(d))
        if d == depth:
            return
        for nxt in self._expandable(tr.state, d, depth, kinds):
            self._visit_action(root, root_score, tr.state, steps, nxt, depth, kinds, best)

    def _best_in_workers(self, root, root_score, actions, depth, kinds, best, processes):
        import multiprocessing

        global _FORKED
        _FORKED = (self, root, root_score, actions, depth, kinds)
        try:
            ctx = multiprocessing.get_context("fork")
            with warnings.catch_warnings():
                # The batch kernels' idle threads make this process multi-threaded; the forked workers never use
                # them (uamp_drake.actions._parallel runs worker processes serially), so fork is safe here.
                warnings.filterwarnings("ignore", r".*multi-threaded, use of fork\(\)", DeprecationWarning)
                pool = ctx.Pool(min(processes, len(actions)))
            with pool:
                parts = pool.map(_subtree_in_worker, range(len(actions)), chunksize=1)
        finally:
            _FORKED = None
        for sub, stats in parts:  # in root-action order: strict < keeps the earlier action on ties
            for k, plan in enumerate(sub):
                if plan is not None and (best[k] is None or plan.score < best[k].score):
                    best[k] = plan
            self.stats.merge(stats)
        return best

    def search(
        self,
        root: PlannerState,
        *,
        action_set: str | Iterable[str] = "all",
        max_depth: int = 3,
        threshold: float = np.inf,
        goal: Callable[[PlannerState, float], bool] | None = None,
        cost: Callable[[PlannerState, Action], float] = unit_cost,
    ) -> Plan | None:
        """Uniform-cost search for the cheapest plan reaching a goal within ``max_depth`` actions.

        A state is a goal when its score is below ``threshold`` and ``goal(state, score)`` holds (default: the
        part is held). The goal test runs when a state is popped; ties go to the earlier-generated state. Returns
        ``None`` when no goal is reachable within the depth limit.
        """
        kinds = resolve_action_set(action_set)
        if goal is None:
            def goal(state: PlannerState, score: float) -> bool:
                return state.grasped
        counter = itertools.count()
        root_score = self.score(root)
        queue: list[tuple[float, int, PlannerState, tuple[PlanStep, ...], float]] = [
            (0.0, next(counter), root, (), root_score)
        ]
        while queue:
            c, _, state, steps, score = heapq.heappop(queue)
            if score < threshold and goal(state, score):
                return Plan(root, root_score, steps, c)
            if len(steps) >= max_depth:
                continue
            for action in self.candidates(state, kinds):
                tr = self.apply(state, action)
                if not tr.valid:
                    continue
                step_cost = float(cost(state, action))
                if not step_cost >= 0.0:
                    raise PlannerError(f"cost must be non-negative, got {step_cost} for {action.kind}")
                heapq.heappush(
                    queue,
                    (c + step_cost, next(counter), tr.state, (*steps, PlanStep(action, tr.state, tr.score)), tr.score),
                )
        return None

    def best_plan(
        self,
        root: PlannerState,
        depth: int = 3,
        *,
        action_set: str | Iterable[str] = "all",
        goal: Callable[[PlannerState, float], bool] | None = None,
        threshold: float | None = None,
        cost: Callable[[PlannerState, Action], float] = unit_cost,
        processes: int = 1,
        max_evaluations: int | None = DEFAULT_MAX_EVALUATIONS,
    ) -> Plan | None:
        """The plan of at most ``depth`` actions for a goal: the one search API of the planner's callers.

        ``goal(state, score)`` says which final states count (default: the part held). With a ``threshold``,
        the cheapest plan (by ``cost``, :meth:`search`) whose final score is below it, the root included; if no
        plan reaches the threshold, or without one, the lowest-score plan of 1..``depth`` actions ending in a
        goal state (exhaustive; fewest actions, then the first in candidate order, on ties; with the default
        goal this is :meth:`best_per_depth`, in ``processes`` processes). A caller tells the two apart by
        ``plan.score < threshold``. ``None`` when no sequence of 1..``depth`` valid actions ends in a goal
        state. Refuses (:class:`~uamp_drake.errors.SearchTooLargeError`) a search whose
        :meth:`estimate_evaluations` is above ``max_evaluations`` (``None``: no limit).
        """
        if depth < 0:
            raise PlannerError(f"depth must be >= 0, got {depth}")
        kinds = resolve_action_set(action_set)
        self.check_search_size(root, depth, kinds, max_evaluations, end_held=goal is None and threshold is None)
        if threshold is not None:
            plan = self.search(root, action_set=kinds, max_depth=depth, threshold=threshold, goal=goal, cost=cost)
            if plan is not None:
                return plan
        if goal is None:
            plans = [p for p in self.best_per_depth(root, depth, kinds, processes=processes,
                                                    max_evaluations=None)[1:] if p is not None]
            return min(plans, key=lambda p: p.score) if plans else None
        return self._lowest_score_plan(root, depth, kinds, goal, cost)

    def _lowest_score_plan(self, root: PlannerState, depth: int, kinds: frozenset[str],
                           goal: Callable[[PlannerState, float], bool],
                           cost: Callable[[PlannerState, Action], float]) -> Plan | None:
        """Exhaustive: the lowest-score plan of 1..``depth`` valid actions whose final state satisfies ``goal``
        (fewest actions, then the first in depth-first candidate order, on ties). Cheap after a failed
        :meth:`search`, whose transitions are memoised."""
        best: list = []  # [(score, number of actions), steps, cost]

        def visit(state: PlannerState, steps: tuple[PlanStep, ...], c: float) -> None:
            if steps and goal(state, steps[-1].score):
                key = (steps[-1].score, len(steps))
                if not best or key < best[0]:
                    best[:] = [key, steps, c]
            if len(steps) == depth:
                return
            for action in self.candidates(state, kinds):
                tr = self.apply(state, action)
                if tr.valid:
                    visit(tr.state, (*steps, PlanStep(action, tr.state, tr.score)), c + float(cost(state, action)))

        visit(root, (), 0.0)
        return Plan(root, self.score(root), best[1], best[2]) if best else None

    # ----------------------------------------------------------------------------------------------------
    # search size
    # ----------------------------------------------------------------------------------------------------
    def candidate_counts(self, root: PlannerState, action_set: str | Iterable[str] = "all") -> dict[str, int]:
        """Candidate actions per kind of a state like ``root`` and of the states its first actions lead to.

        The held counts (place, touch, look) and the released ones (grasp, push) are the most at ``root`` and at
        the states after its first place or grasp candidates (their means moved by the action, nothing
        evaluated).
        """
        kinds = resolve_action_set(action_set)
        first = self.candidates(root, kinds)
        counts = dict.fromkeys((k for k in ACTION_KINDS if k in kinds), 0)
        counts.update(Counter(a.kind for a in first))
        for action in first:
            if HOLDS_AFTER[action.kind] == root.grasped:
                continue
            if root.grasped:  # a place: the part at rest where the gripper releases it
                moved = PlannerState(root.belief.transformed(action.X_WG, "W"), action.X_WG, False)
            else:  # a grasp: the part in the closed gripper
                moved = PlannerState(root.belief.transformed(se3.inverse(action.X_WG), "G"), action.X_WG, True)
            for kind, m in Counter(a.kind for a in self.candidates(moved, kinds)).items():
                counts[kind] = max(counts[kind], m)
        return counts

    def estimate_evaluations(self, root: PlannerState, depth: int, action_set: str | Iterable[str] = "all", *,
                             end_held: bool = False) -> int:
        """Action evaluations of an exhaustive search of ``depth`` actions from ``root``, before it starts.

        Every state is taken to have :meth:`candidate_counts` candidates and every action to be valid, so this is
        an upper estimate (invalid actions and memo hits make real searches smaller: ``uamp plan``'s default
        search, 3 actions for panel_bearing, estimates 5 783 and evaluates 3 239). ``end_held``: the search
        skips branches that cannot end held (:meth:`best_per_depth`).
        """
        kinds = resolve_action_set(action_set)
        n = self.candidate_counts(root, kinds)
        held_held = n.get("touch", 0) + n.get("look", 0)
        held_released, released_held, released_released = n.get("place", 0), n.get("grasp", 0), n.get("push", 0)
        held, released = (1, 0) if root.grasped else (0, 1)
        total = 0
        for d in range(depth):
            to_released = not (end_held and (d == depth - 1 or "grasp" not in kinds))
            hr = held_released if to_released else 0
            rr = released_released if to_released else 0
            total += held * (held_held + hr) + released * (released_held + rr)
            held, released = held * held_held + released * released_held, held * hr + released * rr
        return total

    def check_search_size(self, root: PlannerState, depth: int, action_set: str | Iterable[str] = "all",
                          max_evaluations: int | None = DEFAULT_MAX_EVALUATIONS, *, end_held: bool = False) -> int:
        """:meth:`estimate_evaluations`, or :class:`~uamp_drake.errors.SearchTooLargeError` above the limit."""
        estimate = self.estimate_evaluations(root, depth, action_set, end_held=end_held)
        if max_evaluations is not None and estimate > max_evaluations:
            counts = ", ".join(f"{k} {v}" for k, v in self.candidate_counts(root, action_set).items() if v)
            raise SearchTooLargeError(
                f"a search of {depth} actions could take up to {estimate:.3g} action evaluations ({counts} "
                f"candidates per state), above the limit of {max_evaluations:,}; lower the depth, or raise the "
                "limit with --max-evaluations N (max_evaluations= in Python) if you can wait that long")
        return estimate


def default_action_models(
    part,
    *,
    gripper=None,
    support_z: float = 0.0,
    environment=None,
    camera=None,
    n_extrinsic: int = 100,
    n_sensing: int = 10,
    n_touch: int | None = None,
    mode: str = "particles",
    kinds: Iterable[str] = ACTION_KINDS,
    touch_options: Mapping | None = None,
    look_options: Mapping | None = None,
    look_part=None,
    screen: int = SCREEN_PARTICLES,
) -> dict[str, ActionModel]:
    """The real action models of :mod:`uamp_drake.actions` with ``part`` and parameters bound.

    ``environment`` (an :class:`uamp_drake.scene_query.Environment`) is what Touch touches and ``camera`` (a
    :class:`uamp_drake.camera.PinholeCamera`) what Look renders with; ``touch_options`` / ``look_options`` are
    extra keyword arguments of ``touch_update`` / ``look_update``. ``n_touch`` overrides ``n_sensing`` for Touch.
    ``look_part`` optionally replaces the part's mesh for rendering (e.g. its convex hull, to plan faster).
    Only the requested ``kinds`` are built. In particle mode the extrinsic models are :class:`ScreenedModel` s
    (``screen`` = 0: plain closures over the ``*_update`` functions); they give the same results, the planner
    just finds invalid actions sooner.
    """
    kinds = set(kinds)
    models: dict[str, ActionModel] = {}
    if kinds & {"place", "grasp", "push"}:
        from uamp_drake.gripper import GripperModel

        gripper = GripperModel() if gripper is None else gripper
        if mode == "particles" and screen > 0:
            models.update(screened_extrinsic_models(part, gripper=gripper, support_z=support_z,
                                                    n_particles=n_extrinsic, screen=screen))
        else:
            from uamp_drake.actions.grasp import grasp_update
            from uamp_drake.actions.place import place_update
            from uamp_drake.actions.push import push_update

            def place(b: PoseBelief, X: np.ndarray, rng: np.random.Generator) -> ActionResult:
                return place_update(part, b, X, support_z=support_z, gripper=gripper, mode=mode,
                                    n_particles=n_extrinsic, rng=rng)

            def grasp(b: PoseBelief, X: np.ndarray, rng: np.random.Generator) -> ActionResult:
                return grasp_update(part, b, X, gripper=gripper, mode=mode, n_particles=n_extrinsic, rng=rng)

            def push(b: PoseBelief, X: np.ndarray, rng: np.random.Generator) -> ActionResult:
                return push_update(part, b, X, gripper=gripper, mode=mode, n_particles=n_extrinsic, rng=rng)

            models.update({"place": place, "grasp": grasp, "push": push})
    if "touch" in kinds:
        from uamp_drake.actions.touch import touch_update

        if environment is None:
            raise PlannerError("a touch model needs an environment")
        t_opts = dict(touch_options or {})
        n_t = n_sensing if n_touch is None else int(n_touch)

        def touch(b: PoseBelief, X: np.ndarray, rng: np.random.Generator) -> ActionResult:
            return touch_update(part, b, X, environment=environment, n_particles=n_t, rng=rng, **t_opts)

        models["touch"] = touch
    if "look" in kinds:
        from uamp_drake.actions.look import look_update

        if camera is None:
            raise PlannerError("a look model needs a camera")
        l_opts = dict(look_options or {})
        shown = part if look_part is None else look_part

        def look(b: PoseBelief, X: np.ndarray, rng: np.random.Generator) -> ActionResult:
            return look_update(shown, b, X, camera=camera, n_particles=n_sensing, rng=rng, **l_opts)

        models["look"] = look
    return {k: v for k, v in models.items() if k in kinds}



@dataclass(frozen=True)
class ScreenedModel:
    """A particle action model (place, grasp or push) that the planner can evaluate with an early exit.

    Calling it is the action's own ``*_update`` in particle mode: the particles and their balance coins
    (:func:`~uamp_drake.actions._fit.sample_particles`), the batched ``*_poses`` function, then
    the belief fit (failed particles dropped). :meth:`screened` evaluates the same particles with the same coins,
    the first ``screen`` of them first; particle outcomes are independent, so a valid result is identical, and an
    action with a failing particle among the first ``screen`` is invalid either way (its result then carries only
    the screened particles' failures). :meth:`Planner.apply` uses :meth:`screened`.

    ``poses(X_WG, X_GO (N,4,4), coins (N,)) -> (X_GO_new (N,4,4), reasons (N,))``; beliefs are gripper-frame in
    and out.
    """

    poses: Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    n_particles: int
    screen: int = SCREEN_PARTICLES

    def __post_init__(self) -> None:
        if self.screen < 1 or self.n_particles < 1:
            raise PlannerError(f"screen and n_particles must be >= 1, got {self.screen}, {self.n_particles}")

    def _particles(self, belief: PoseBelief, X_WG: np.ndarray, rng: np.random.Generator):
        from uamp_drake.actions._fit import sample_particles, validate_inputs

        X_WG = validate_inputs(belief, X_WG, "particles", self.n_particles, rng)
        return (X_WG, *sample_particles(belief, self.n_particles, rng))

    def __call__(self, belief: PoseBelief, X_WG: np.ndarray, rng: np.random.Generator) -> ActionResult:
        from uamp_drake.actions._fit import fit_result

        X_WG, particles, coins = self._particles(belief, X_WG, rng)
        out, reasons = self.poses(X_WG, particles, coins)
        return fit_result(out, reasons, belief.mean)

    def screened(self, belief: PoseBelief, X_WG: np.ndarray, rng: np.random.Generator) -> ActionResult:
        from uamp_drake.actions._fit import fit_result

        X_WG, particles, coins = self._particles(belief, X_WG, rng)
        k = min(self.screen, self.n_particles)
        out_a, reasons_a = self.poses(X_WG, particles[:k], coins[:k])
        reasons_a = np.asarray(reasons_a, dtype=object)
        failed_a = reasons_a != ""
        if failed_a.any():
            return ActionResult.from_failures(None, failed_a, reasons_a)
        if k == self.n_particles:
            return fit_result(out_a, reasons_a, belief.mean)
        out_b, reasons_b = self.poses(X_WG, particles[k:], coins[k:])
        return fit_result(np.concatenate([out_a, out_b]),
                          np.concatenate([reasons_a, np.asarray(reasons_b, dtype=object)]), belief.mean)


def screened_extrinsic_models(part, *, gripper, support_z: float = 0.0, n_particles: int = 100,
                              screen: int = SCREEN_PARTICLES) -> dict[str, ScreenedModel]:
    """Place, grasp and push :class:`ScreenedModel` s equal to ``place_update`` / ``grasp_update`` /
    ``push_update`` in particle mode (same particles, same fitted belief) for ``part`` and ``gripper``."""
    from uamp_drake.actions import _geometry as geo
    from uamp_drake.actions import grasp as grasp_mod
    from uamp_drake.actions import place as place_mod
    from uamp_drake.actions import push as push_mod

    geom = geo.part_geometry(part)
    tol = geo.Tolerances.for_size(geom.size)

    def place(X: np.ndarray, P: np.ndarray, coins: np.ndarray):
        return place_mod.place_poses(geom.hull_vertices, geom.cog, X, P, support_z=support_z, tolerances=tol,
                                     geometry=geom, split_coins=coins)[:2]

    def grasp(X: np.ndarray, P: np.ndarray, coins: np.ndarray):
        return grasp_mod.grasp_poses(geom, X, P, gripper, tol, split_coins=coins)[:2]

    def push(X: np.ndarray, P: np.ndarray, coins: np.ndarray):
        return push_mod.push_poses(geom, X, P, gripper, tol, split_coins=coins)[:2]

    return {k: ScreenedModel(f, n_particles, screen) for k, f in (("place", place), ("grasp", grasp), ("push", push))}
