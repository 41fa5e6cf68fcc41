"""Belief estimator: a LeafSystem that applies the matching belief update when an action system finishes.

The updates are those of :mod:`uamp_drake.actions` (``grasp_update``, ``place_update``, ``push_update``,
``touch_update``, ``look_update``); nothing here re-implements their geometry. Frames follow the planner
(:meth:`uamp_drake.planner.Planner.apply`): while the part is held the belief is ``X_GO`` (frame "G", relative to
the gripper tip frame, which moves with the part); once released it is ``X_WO`` (frame "W"). Grasp and push first
re-express the world belief in the action's gripper frame, place and push return to the world.

Observations come from the simulation, not from the planner's assumption:

* grasp, place and push use the commanded gripper pose (the planner's, whose exact structure — a horizontal closing
  axis or push direction — the models check; the measured pose at the key moment, ``ActionRecord.X_WG_measured``,
  differs by the arm's tracking error and is logged);
* Touch: the measured gripper pose at the simulated contact (TouchSystem's guarded move) and the touched body (the
  table, the station's only environment body); no detected contact is a failed step;
* Look: the measured gripper pose while the camera looks, and a label image of the true simulated part pose
  rendered by Drake's VTK engine (:class:`uamp_drake.actions.look.DrakeSilhouetteRenderer`) from the look camera,
  cropped to the ROI around the predicted mean.

Validity: every update is judged by the planner's rules (:mod:`uamp_drake.validity`: no action error, no failed
particle, no starvation of Touch/Look). An invalid update never replaces the belief: the estimator keeps the prior,
and the step's `BeliefUpdate` is marked ``invalid`` with the reason (what the executor then does is its policy,
`uamp_drake.systems.plan_executor.PlanExecutor.run`'s ``on_invalid``). A starved Touch or Look is first retried
with twice as many fresh particles, from ``n_sensing`` up to ``max_sensing``.

Ports: inputs ``<kind>_record`` (abstract `ActionRecord`, one per action kind) and ``body_poses`` (the plant's);
output ``estimate`` (abstract `EstimatorState`, a state output port). The only event is a periodic unrestricted
update (``period``, default 20 ms) that does nothing until a record reports a new finished action.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, LeafSystem, State
from uamp_drake.systems.actions import ActionRecord

from uamp_drake import se3
from uamp_drake.belief import PoseBelief
from uamp_drake.planner import HOLDS_AFTER, NEEDS_HELD
from uamp_drake.validity import SENSING, UPDATE_ERRORS, UpdateVerdict, judge_update, update_with_retries

KINDS: tuple[str, ...] = ("grasp", "place", "push", "touch", "look")
#: default ``max_sensing``: a starved Touch/Look from 10 particles is retried with 20, 40, ..., 1280
MAX_SENSING_PARTICLES = 1280


@dataclass(frozen=True)
class BeliefUpdate:
    """One applied (or refused) update, in the order the actions finished.

    ``belief_W`` is the belief of the part in the world after the action (``X_WO``; a held belief is carried by
    the measured gripper pose). ``error`` is empty when the update succeeded; otherwise ``belief`` is the prior
    (kept) and ``invalid`` tells whether the update ran and failed the validity rules (True) or could not be
    applied at all (False: a failed action, the wrong hold state, no contact). ``n_particles`` and ``attempts``
    are those of the update's last attempt (0 when it did not run).
    """

    kind: str
    t_start: float
    t_end: float
    X_WG_commanded: np.ndarray
    X_WG_measured: np.ndarray | None
    belief: PoseBelief  # X_GO while held after the action, X_WO otherwise
    belief_W: PoseBelief
    grasped: bool
    X_WO_true: np.ndarray
    failure_fraction: float = 0.0
    reasons: tuple[str, ...] = ()
    error: str = ""
    invalid: bool = False
    n_particles: int = 0
    attempts: int = 0

    def __deepcopy__(self, memo: dict) -> BeliefUpdate:
        return self  # immutable, see EstimatorState.__deepcopy__


@dataclass(frozen=True)
class EstimatorState:
    """Abstract state of the estimator (replaced, never mutated).

    ``belief`` is ``X_GO`` (frame "G") while ``grasped``, else ``X_WO`` (frame "W"); ``X_WG`` is the gripper pose
    the held belief was last referred to (for display). ``seed`` and the number of updates seed each update's
    random numbers.
    """

    belief: PoseBelief
    X_WG: np.ndarray
    grasped: bool
    seed: int = 0
    updates: tuple[BeliefUpdate, ...] = ()
    seen: tuple[tuple[str, float], ...] = ()  # (kind, t_start) of the records already processed

    def __post_init__(self) -> None:
        expected = "G" if self.grasped else "W"
        if self.belief.frame != expected:
            raise ValueError(f"a {'held' if self.grasped else 'released'} part needs a belief in frame "
                             f"{expected!r}, got {self.belief.frame!r}")

    def __deepcopy__(self, memo: dict) -> EstimatorState:
        # Immutable (replaced, never mutated): Drake clones abstract state in every unrestricted update event.
        return self

    @property
    def belief_W(self) -> PoseBelief:
        """The belief ``X_WO`` in the world (a held belief carried by ``X_WG``)."""
        return self.belief.transformed(self.X_WG, "W") if self.grasped else self.belief


@dataclass(frozen=True)
class SensingSetup:
    """What Touch and Look need: the environment the part touches and the look camera.

    ``environment`` is a :class:`uamp_drake.scene_query.Environment` (default: the table top at ``support_z``),
    ``camera`` a :class:`uamp_drake.camera.PinholeCamera` (default: :func:`uamp_drake.camera.default_camera`
    at ``camera_scale`` of its resolution).
    """

    environment: Any = None
    camera: Any = None
    touch_options: dict | None = None
    look_options: dict | None = None


class BeliefEstimator(LeafSystem):
    """Applies the belief update of each finished action (see the module notes).

    Parameters
    ----------
    part
        The `uamp_drake.part.Part` being manipulated.
    part_body_index
        Index of the part's body in the plant (for its true pose in ``body_poses``).
    support_z
        Height of the table top (m, world).
    gripper
        `uamp_drake.gripper.GripperModel` of the action models (default: its defaults).
    n_particles, n_sensing
        Particles of the extrinsic (place, grasp, push) and sensing (touch, look) updates.
    max_sensing
        Most particles of a retried starved sensing update (`uamp_drake.validity.update_with_retries`).
    sensing
        `SensingSetup` for Touch and Look.
    period
        Period (s) of the polling event.
    """

    def __init__(self, part, part_body_index: int, *, support_z: float = 0.0, gripper=None,
                 n_particles: int = 100, n_sensing: int = 10, max_sensing: int = MAX_SENSING_PARTICLES,
                 sensing: SensingSetup | None = None, camera_scale: float = 0.25, period: float = 0.02) -> None:
        super().__init__()
        self.set_name("belief_estimator")
        from uamp_drake.gripper import GripperModel

        self.part = part
        self.support_z = float(support_z)
        self.gripper = GripperModel() if gripper is None else gripper
        self.n_particles, self.n_sensing, self.max_sensing = int(n_particles), int(n_sensing), int(max_sensing)
        if not 2 <= self.n_sensing <= self.max_sensing:
            raise ValueError(f"need 2 <= n_sensing <= max_sensing, got {n_sensing} and {max_sensing}")
        sensing = sensing or SensingSetup()
        if sensing.environment is None:
            from uamp_drake.scene_query import Environment

            sensing = replace(sensing, environment=Environment.table(self.support_z))
        if sensing.camera is None:
            from uamp_drake.camera import default_camera

            sensing = replace(sensing, camera=default_camera().scaled(camera_scale))
        self.sensing = sensing
        self._renderer = None  # built on the first Look (VTK set-up costs ~0.5 s)
        self._part_body_index = int(part_body_index)
        self._records = {k: self.DeclareAbstractInputPort(f"{k}_record", AbstractValue.Make(ActionRecord()))
                         for k in KINDS}
        self._body_poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        initial = EstimatorState(PoseBelief(np.eye(4), np.eye(6) * 1e-6, "W"), np.eye(4), False)
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclareStateOutputPort("estimate", self._state)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._poll)

    # ------------------------------------------------------------------------------------------ public API
    def reset(self, context: Context, belief: PoseBelief, X_WG: np.ndarray, grasped: bool, seed: int = 0) -> None:
        """Start from ``belief`` (``X_GO`` if ``grasped`` else ``X_WO``) in this system's ``context``.

        Records already finished in the context are marked as seen, so only later actions update the belief.
        """
        seen = tuple((k, float(r.t_start)) for k in KINDS
                     if (r := self._records[k].Eval(context)).done) if self._records_connected(context) else ()
        state = EstimatorState(belief, np.asarray(X_WG, dtype=float).copy(), bool(grasped), int(seed), (), seen)
        context.get_mutable_abstract_state(int(self._state)).set_value(state)

    def estimate(self, context: Context) -> EstimatorState:
        """The current `EstimatorState` (this system's context)."""
        return context.get_abstract_state(int(self._state)).get_value()

    def _records_connected(self, context: Context) -> bool:
        return all(self._records[k].HasValue(context) for k in KINDS)

    # --------------------------------------------------------------------------------------------- events
    def _poll(self, context: Context, state: State) -> None:
        current: EstimatorState = context.get_abstract_state(int(self._state)).get_value()
        new = current
        for kind in KINDS:
            record: ActionRecord = self._records[kind].Eval(context)
            if not record.done or record.action is None:
                continue
            key = (kind, float(record.t_start))
            if key in new.seen:
                continue
            X_WO_true = self._body_poses.Eval(context)[self._part_body_index].GetAsMatrix4()
            new = self.apply(new, kind, record, X_WO_true)
        if new is not current:
            state.get_mutable_abstract_state(int(self._state)).set_value(new)

    # -------------------------------------------------------------------------------------------- updates
    def apply(self, current: EstimatorState, kind: str, record: ActionRecord, X_WO_true: np.ndarray) -> EstimatorState:
        """The state after the finished action ``record`` of ``kind`` (true part pose ``X_WO_true`` for Look)."""
        X_cmd = np.asarray(record.action.X_WG, dtype=float)
        X_meas = None if record.X_WG_measured is None else np.asarray(record.X_WG_measured, dtype=float)
        rng = np.random.default_rng([current.seed, len(current.updates)])
        seen = (*current.seen, (kind, float(record.t_start)))

        def refused(error: str, verdict: UpdateVerdict | None = None) -> EstimatorState:
            v = verdict or UpdateVerdict(None, (), 1.0, attempts=0)
            log = BeliefUpdate(kind, record.t_start, record.t_end, X_cmd, X_meas, current.belief, current.belief_W,
                               current.grasped, X_WO_true, v.failure_fraction, v.reasons, error,
                               verdict is not None, v.n_particles, v.attempts)
            return replace(current, updates=(*current.updates, log), seen=seen)

        if record.error:
            return refused(f"action failed: {record.error}")
        if NEEDS_HELD[kind] != current.grasped:
            return refused(f"{kind} needs the part {'held' if NEEDS_HELD[kind] else 'released'}")
        sensing = kind in SENSING
        X_WG = X_meas if sensing and X_meas is not None else X_cmd
        if kind == "touch" and X_meas is None:
            return refused("touch: no contact detected along the guarded move")
        belief_in = current.belief if current.grasped else current.belief.transformed(se3.inverse(X_WG), "G")
        verdict = self._update(kind, belief_in, X_WG, X_WO_true, rng)
        if not verdict.valid:
            return refused(f"{kind} update invalid: {_explain(verdict)}", verdict)
        held = HOLDS_AFTER[kind]
        belief = verdict.belief if held else verdict.belief.transformed(X_WG, "W")
        nxt = EstimatorState(belief, X_WG.copy(), held, current.seed, current.updates, seen)
        log = BeliefUpdate(kind, record.t_start, record.t_end, X_cmd, X_meas, belief, nxt.belief_W, held, X_WO_true,
                           verdict.failure_fraction, verdict.reasons, n_particles=verdict.n_particles,
                           attempts=verdict.attempts)
        return replace(nxt, updates=(*current.updates, log))

    def _update(self, kind: str, belief_GO: PoseBelief, X_WG: np.ndarray, X_WO_true: np.ndarray,
                rng: np.random.Generator) -> UpdateVerdict:
        """The judged update of ``kind`` (`uamp_drake.validity`); Touch and Look retried when starved."""
        part, n = self.part, self.n_particles
        if kind == "grasp":
            from uamp_drake.actions.grasp import grasp_update

            return judge_update(kind, belief_GO, lambda: grasp_update(part, belief_GO, X_WG, gripper=self.gripper,
                                                                      n_particles=n, rng=rng))
        if kind == "place":
            from uamp_drake.actions.place import place_update

            return judge_update(kind, belief_GO, lambda: place_update(
                part, belief_GO, X_WG, support_z=self.support_z, gripper=self.gripper, n_particles=n, rng=rng))
        if kind == "push":
            from uamp_drake.actions.push import push_update

            return judge_update(kind, belief_GO, lambda: push_update(part, belief_GO, X_WG, gripper=self.gripper,
                                                                     n_particles=n, rng=rng))
        if kind == "touch":
            from uamp_drake.actions.touch import touch_update

            environment = self.sensing.environment
            touched = self._touched_body(environment, X_WO_true)
            options = self.sensing.touch_options or {}

            def touch(k: int):
                return touch_update(part, belief_GO, X_WG, environment=environment, observation=touched,
                                    n_particles=k, rng=rng, **options)

            return update_with_retries(kind, belief_GO, touch, self.n_sensing, self.max_sensing)
        if kind == "look":
            from uamp_drake.actions.look import look_update

            try:
                observation = self.observe_silhouette(X_WG @ belief_GO.mean, X_WO_true)
            except UPDATE_ERRORS as err:
                return UpdateVerdict(None, (f"no observation: {err}",), 1.0)
            options = self.sensing.look_options or {}

            def look(k: int):
                return look_update(part, belief_GO, X_WG, camera=self.sensing.camera, observation=observation,
                                   n_particles=k, rng=rng, **options)

            return update_with_retries(kind, belief_GO, look, self.n_sensing, self.max_sensing)
        raise ValueError(f"unknown action kind {kind!r}")

    @staticmethod
    def _touched_body(environment, X_WO_true: np.ndarray) -> str:
        """The environment body the part touched: the only one, or the box whose surface is nearest the part's
        true origin (the simulated contact is with the station's table)."""
        if len(environment.boxes) == 1:
            return environment.names[0]
        d = [float(np.min(b.signed_distance(X_WO_true[None, :3, 3]))) for b in environment.boxes]
        return environment.names[int(np.argmin(np.abs(d)))]

    def observe_silhouette(self, X_WO_predicted: np.ndarray, X_WO_true: np.ndarray):
        """The Look observation: Drake VTK label image of the part at its true pose, in the ROI of the prediction."""
        from uamp_drake.actions.look import DrakeSilhouetteRenderer, Silhouette, auto_roi

        camera = self.sensing.camera
        if self._renderer is None:
            self._renderer = DrakeSilhouetteRenderer(self.part, camera)
        roi = auto_roi(self.part, X_WO_predicted, camera)
        return Silhouette(self._renderer.render(X_WO_true, roi)[0], roi)


def _explain(verdict: UpdateVerdict) -> str:
    """One line on why ``verdict`` is invalid: the failed particles, the starvation, or the error."""
    if verdict.starved:
        tried = f"{verdict.attempts} attempt{'s' if verdict.attempts > 1 else ''}, last with {verdict.n_particles}"
        return f"{verdict.reason} ({tried} particles)"
    result = verdict.result
    if result is not None and np.any(result.failed):
        k = int(np.count_nonzero(result.failed))
        return f"{k} of {result.n_particles} particles failed ({verdict.reason})"
    return verdict.reason
