"""Action LeafSystems: Grasp, Place, Push, Touch, Look follow IK-planned trajectories and report when done.

Each system takes the planner's `Action` (``kind`` and the action's gripper pose ``X_WG``, world, metres) via
:meth:`ActionSystem.start`, plans approach → contact → retreat in its next periodic event (free-space move via
raised waypoints, then Cartesian segments with IK waypoints about every 2 cm), and then writes arm and finger
desired states into discrete state at ``control_period``. The output ports are state output ports (no Python
per plant step):

* ``arm_desired_state`` (12: q, v of the UR5e), ``gripper_desired_state`` (4: q_left, q_right, v_left, v_right)
* ``status`` (3: active, done, failed)
* ``record`` (abstract `ActionRecord`: plan, phase times, error, measured gripper pose ``X_WG_measured`` at the
  start of the system's ``key_phase``, the moment the action model refers to)

Actions may carry execution options (`ExecutableAction`): ``travel``, the push stroke
(`uamp_drake.feasibility.push_travel` computes it from the belief so that the stroke starts clear of the part),
and ``flip``, execution rolled 180° about x_G (`FLIP_X`; a system falls back to it when the planned pose cannot
be planned, and a held part keeps its grasp's flip). The feasibility checks of planned actions are in
`uamp_drake.feasibility`.

Inputs: ``arm_state`` (12), ``gripper_state`` (4) and, for Touch, ``contact_results``. Finger joint value =
distance of a pad's inner face from the gripper centre plane (0: closed; commanded past contact, the 40 N effort
limit caps the grip; with finger kp 3000 N/m a 10 mm opening gives 30 N). Frames: W world, G gripper tip (x_G
approach, y_G closing, z_G along the pads).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import Context, LeafSystem, State
from pydrake.trajectories import PiecewisePolynomial
from uamp_drake.systems.ik import FLIP_X, ArmPlanner, PlanningError, as_transform, joint_trajectory

try:  # the planner's action type; the systems only need ``kind`` and ``X_WG``
    from uamp_drake.planner import Action
except ImportError:  # pragma: no cover - the planner is part of the package
    Action = None  # type: ignore[assignment]

FINGER_OPEN = 0.04  # m per finger (80 mm between the pads)
FINGER_CLOSED = 0.0  # commanded past contact: grip force = finger_kp · opening, capped by the 40 N effort limit


def _translate_world(X: RigidTransform, dp: np.ndarray) -> RigidTransform:
    return RigidTransform(X.rotation(), X.translation() + np.asarray(dp, dtype=float))


def _along_gripper(X: RigidTransform, dp_G: np.ndarray) -> RigidTransform:
    """X · Trans(dp_G): X moved by ``dp_G`` expressed in its own frame."""
    return X @ RigidTransform(np.asarray(dp_G, dtype=float))


@dataclass(frozen=True, eq=False)
class ExecutableAction:
    """A planner action with execution options: ``kind``, ``X_WG`` (4,4, world, m), ``label``.

    ``travel`` (m, push only): stroke length back along −z_G from the end pose; None: the system's default.
    ``flip``: execute with the gripper rolled 180° about x_G (`FLIP_X`, the same grasp for the symmetric
    pads): True / False forces it (a held part must keep the flip of its grasp), None lets the system fall back
    to the flipped pose when the planned one cannot be planned.
    """

    kind: str
    X_WG: np.ndarray
    label: str = ""
    travel: float | None = None
    flip: bool | None = None

    def __post_init__(self) -> None:
        as_transform(self.X_WG)
        if self.travel is not None and not (np.isfinite(self.travel) and self.travel > 0):
            raise ValueError(f"travel must be a positive length (m), got {self.travel}")

    @classmethod
    def from_action(cls, action, travel: float | None = None, flip: bool | None = None) -> ExecutableAction:
        """Wrap a planner `Action` (anything with ``kind``, ``X_WG`` and optionally ``label``)."""
        return cls(action.kind, np.asarray(action.X_WG, dtype=float), getattr(action, "label", ""), travel, flip)


@dataclass(frozen=True)
class Segment:
    """One motion segment: ``free`` or ``line`` arm motion to ``X_WG``, or ``fingers`` / ``hold`` for ``duration``."""

    kind: str
    X_WG: RigidTransform | None = None
    finger: float = FINGER_OPEN
    duration: float = 0.0
    label: str = ""
    speed: float | None = None  # Cartesian speed override (m/s), for guarded moves
    guarded: bool = False  # stop at the first contact (Touch)


@dataclass(frozen=True)
class Plan:
    """A timed plan: arm trajectory (6 joints), finger trajectory (1: per-finger opening), phase start times."""

    arm: PiecewisePolynomial
    finger: PiecewisePolynomial
    phases: tuple[tuple[float, str], ...]
    t_end: float
    guarded_window: tuple[float, float] | None = None  # time window of a guarded segment


@dataclass(frozen=True)
class ActionRecord:
    """What happened in one action (abstract state; replaced, never mutated)."""

    action: object = None
    pending: bool = False
    plan: Plan | None = None
    t_start: float = np.nan
    t_end: float = np.nan
    error: str = ""
    contact_time: float = np.nan
    X_WG_contact: np.ndarray | None = None  # measured gripper pose at the detected contact (Touch)
    X_WG_measured: np.ndarray | None = None  # measured gripper pose (4,4) when the key phase starts
    flipped: bool = False  # executed rolled 180° about x_G; measured poses are given in the planned (unrolled) G

    @property
    def done(self) -> bool:
        """The action finished (successfully or not)."""
        return not np.isnan(self.t_end)

    def __deepcopy__(self, memo: dict) -> ActionRecord:
        # Immutable (replaced, never mutated): Drake clones abstract state in every unrestricted update event,
        # and a real deep copy of the plan's trajectories cost a third of the simulation's wall time.
        return self
    phases: tuple[tuple[float, str], ...] = field(default_factory=tuple)


class ActionSystem(LeafSystem):
    """Base class: plans the segments of :meth:`segments` and follows them.

    Parameters
    ----------
    planner
        Shared `ArmPlanner` (IK on a planning copy of the robot and table).
    q0
        Arm joints (6,) commanded before the first action.
    finger0
        Finger opening (m) commanded before the first action.
    control_period
        Period (s) of the event that plans and writes the desired state.
    settle_time
        Hold (s) at the end of the plan before reporting done.
    free_speed
        Cartesian speed limit (m/s) of G in free-space moves (Cartesian segments use the planner's ``speed``).
    """

    kind: str = ""
    #: phase at whose start the gripper is at the action's pose X_WG (grasp: fingers start closing,
    #: place: fingers start opening, push: end of the push, look: the camera looks)
    key_phase: str = "contact"

    def __init__(self, planner: ArmPlanner, q0: np.ndarray, finger0: float = FINGER_OPEN, *,
                 control_period: float = 0.005, settle_time: float = 0.2, free_speed: float = 0.3) -> None:
        super().__init__()
        self.set_name(f"{self.kind}_action")
        self.planner = planner
        self.control_period = control_period
        self.settle_time = settle_time
        self.free_speed = free_speed
        self._arm_state = self.DeclareVectorInputPort("arm_state", 12)
        self._gripper_state = self.DeclareVectorInputPort("gripper_state", 4)
        self._arm_cmd = self.DeclareDiscreteState(np.r_[np.asarray(q0, float), np.zeros(6)])
        self._finger_cmd = self.DeclareDiscreteState(np.array([finger0, finger0, 0.0, 0.0]))
        self._status = self.DeclareDiscreteState(np.zeros(3))
        self._record = self.DeclareAbstractState(AbstractValue.Make(ActionRecord()))
        self.DeclareStateOutputPort("arm_desired_state", self._arm_cmd)
        self.DeclareStateOutputPort("gripper_desired_state", self._finger_cmd)
        self.DeclareStateOutputPort("status", self._status)
        self.DeclareStateOutputPort("record", self._record)
        self.DeclarePeriodicUnrestrictedUpdateEvent(control_period, 0.0, self._update)

    # ------------------------------------------------------------------------------------------ public API
    def start(self, context: Context, action, arm_command: np.ndarray | None = None,
              gripper_command: np.ndarray | None = None) -> None:
        """Request ``action`` (planner `Action`: ``kind``, ``X_WG``); it is planned in the next event.

        ``context`` is this system's context (``system.GetMyMutableContextFromRoot(root_context)``).
        ``arm_command`` (12) / ``gripper_command`` (4): the commands the robot follows now (from the previously
        active system), held until the plan exists, so that switching systems does not jerk the robot.
        """
        if getattr(action, "kind", None) != self.kind:
            raise ValueError(f"{type(self).__name__} runs '{self.kind}' actions, got {getattr(action, 'kind', None)!r}")
        as_transform(action.X_WG)  # validates the pose
        if arm_command is not None:
            context.get_mutable_discrete_state(int(self._arm_cmd)).set_value(np.r_[np.asarray(arm_command)[:6],
                                                                                   np.zeros(6)])
        if gripper_command is not None:
            g = np.asarray(gripper_command, dtype=float)
            context.get_mutable_discrete_state(int(self._finger_cmd)).set_value(np.r_[g[:2], 0.0, 0.0])
        context.get_mutable_abstract_state(int(self._record)).set_value(ActionRecord(action=action, pending=True))
        context.get_mutable_discrete_state(int(self._status)).set_value(np.array([1.0, 0.0, 0.0]))

    def start_commands(self, context: Context, q: np.ndarray, finger: float) -> None:
        """Hold arm joints ``q`` (6,) and finger opening ``finger`` (m) until an action starts (this context)."""
        context.get_mutable_discrete_state(int(self._arm_cmd)).set_value(np.r_[np.asarray(q, float)[:6],
                                                                               np.zeros(6)])
        context.get_mutable_discrete_state(int(self._finger_cmd)).set_value(np.array([finger, finger, 0.0, 0.0]))

    def commands(self, context: Context) -> tuple[np.ndarray, np.ndarray]:
        """Current (arm 12, gripper 4) desired states of this system (its context)."""
        return (context.get_discrete_state(int(self._arm_cmd)).get_value().copy(),
                context.get_discrete_state(int(self._finger_cmd)).get_value().copy())

    def record(self, context: Context) -> ActionRecord:
        """The `ActionRecord` of the last action (this system's context)."""
        return context.get_abstract_state(int(self._record)).get_value()

    def status(self, context: Context) -> tuple[bool, bool, bool]:
        """(active, done, failed) of the last action."""
        s = context.get_discrete_state(int(self._status)).get_value()
        return bool(s[0]), bool(s[1]), bool(s[2])

    def segments(self, X_WG: RigidTransform) -> list[Segment]:
        """Motion segments for an action at gripper pose ``X_WG``; subclasses define them."""
        raise NotImplementedError

    def action_segments(self, action) -> list[Segment]:
        """Motion segments for ``action`` (``X_WG`` and any execution options it carries)."""
        return self.segments(as_transform(action.X_WG))

    # --------------------------------------------------------------------------------------------- events
    def _update(self, context: Context, state: State) -> None:
        record: ActionRecord = context.get_abstract_state(int(self._record)).get_value()
        t = context.get_time()
        if record.pending:
            q = self._arm_state.Eval(context)[:6]
            try:
                plan, flipped = self._plan_action(q, record.action, t)
            except PlanningError as err:
                record = replace(record, pending=False, t_start=t, t_end=t, error=str(err))
                state.get_mutable_abstract_state(int(self._record)).set_value(record)
                state.get_mutable_discrete_state(int(self._status)).set_value(np.array([0.0, 1.0, 1.0]))
                return
            record = replace(record, pending=False, plan=plan, t_start=t, phases=plan.phases, flipped=flipped)
            state.get_mutable_abstract_state(int(self._record)).set_value(record)
        plan = record.plan
        if plan is None or not np.isnan(record.t_end):
            return
        if record.X_WG_measured is None and self._key_time(plan) <= t:
            X = self.planner.fk(self._arm_state.Eval(context)[:6], self._gripper_state.Eval(context)[0])
            X = X @ FLIP_X if record.flipped else X
            record = replace(record, X_WG_measured=X.GetAsMatrix4())
            state.get_mutable_abstract_state(int(self._record)).set_value(record)
        if plan.guarded_window is not None and np.isnan(record.contact_time):
            t0, t1 = plan.guarded_window
            if t0 <= t <= t1 and self._contact(context):
                record = self._on_contact(context, record, t)
                state.get_mutable_abstract_state(int(self._record)).set_value(record)
                plan = record.plan
        tc = min(t, plan.arm.end_time())
        arm = np.r_[plan.arm.value(tc).ravel(), plan.arm.EvalDerivative(tc).ravel() if t < plan.arm.end_time()
                    else np.zeros(6)]
        tf = min(t, plan.finger.end_time())
        f = float(plan.finger.value(tf)[0, 0])
        fv = float(plan.finger.EvalDerivative(tf)[0, 0]) if t < plan.finger.end_time() else 0.0
        state.get_mutable_discrete_state(int(self._arm_cmd)).set_value(arm)
        state.get_mutable_discrete_state(int(self._finger_cmd)).set_value(np.array([f, f, fv, fv]))
        if t >= plan.t_end + self.settle_time:
            error = self._final_error(context)
            state.get_mutable_abstract_state(int(self._record)).set_value(replace(record, t_end=t, error=error))
            state.get_mutable_discrete_state(int(self._status)).set_value(np.array([0.0, 1.0, float(bool(error))]))

    def _final_error(self, context: Context) -> str:
        """Why the finished motion failed as an action (empty: it did not); checked once at the end."""
        return ""

    def _key_time(self, plan: Plan) -> float:
        times = [t for t, name in plan.phases if name == self.key_phase]
        return times[0] if times else np.inf

    def _contact(self, context: Context) -> bool:  # overridden by guarded actions
        return False

    def _on_contact(self, context: Context, record: ActionRecord, t: float) -> ActionRecord:
        return record

    # ------------------------------------------------------------------------------------------- planning
    def plan(self, q_start: np.ndarray, X_WG: RigidTransform, t_start: float,
             finger_start: float | None = None, flip: bool = False) -> Plan:
        """Time the segments of this action from arm joints ``q_start`` at time ``t_start``."""
        return self._plan_segments(q_start, self.segments(X_WG), t_start, finger_start, flip)

    def _plan_action(self, q_start: np.ndarray, action, t_start: float) -> tuple[Plan, bool]:
        """The plan of ``action`` and whether it is executed rolled by `FLIP_X` (see `ExecutableAction.flip`)."""
        flip = getattr(action, "flip", None)
        segments = self.action_segments(action)
        if flip is not None:
            return self._plan_segments(q_start, segments, t_start, flip=bool(flip)), bool(flip)
        try:
            return self._plan_segments(q_start, segments, t_start), False
        except PlanningError as err:
            try:
                return self._plan_segments(q_start, segments, t_start, flip=True), True
            except PlanningError as err_flipped:
                raise PlanningError(f"{err} (rolled 180° about x_G: {err_flipped})") from err

    def _plan_segments(self, q_start: np.ndarray, segments: list[Segment], t_start: float,
                       finger_start: float | None = None, flip: bool = False) -> Plan:
        """Time ``segments`` from ``q_start``; with ``flip`` every target pose is rolled by `FLIP_X`."""
        planner = self.planner
        q = np.asarray(q_start, dtype=float)
        t = t_start
        finger = self._finger0 if finger_start is None else finger_start
        arm_pieces: list[PiecewisePolynomial] = []
        f_times, f_values = [t], [finger]
        phases: list[tuple[float, str]] = []
        guarded = None
        for seg in segments:
            phases.append((t, seg.label or seg.kind))
            if seg.kind in ("free", "line"):
                target = as_transform(seg.X_WG) @ FLIP_X if flip else seg.X_WG
                if seg.kind == "free":
                    Q, poses = planner.free_space_waypoints(q, target, finger=seg.finger)
                else:
                    Q, poses = planner.cartesian_waypoints(q, [target], finger=seg.finger)
                if len(Q) < 2:
                    continue
                saved = planner.speed
                if seg.speed is not None:
                    planner.speed = seg.speed
                elif seg.kind == "free":
                    planner.speed = self.free_speed
                try:
                    times = planner.time_waypoints(Q, poses, t)
                finally:
                    planner.speed = saved
                arm_pieces.append(joint_trajectory(times, Q))
                if seg.guarded:
                    guarded = (t, times[-1])
                t, q = float(times[-1]), Q[-1]
            elif seg.kind in ("fingers", "hold"):
                duration = max(seg.duration, 1e-3)
                arm_pieces.append(PiecewisePolynomial.ZeroOrderHold([t, t + duration], np.c_[q, q]))
                if seg.kind == "fingers":
                    if t > f_times[-1]:  # hold the fingers until this segment starts
                        f_times.append(t)
                        f_values.append(finger)
                    f_times.append(t + duration)
                    f_values.append(seg.finger)
                    finger = seg.finger
                t += duration
            else:
                raise ValueError(f"unknown segment kind {seg.kind!r}")
        if not arm_pieces:
            arm_pieces.append(PiecewisePolynomial.ZeroOrderHold([t, t + 1e-3], np.c_[q, q]))
            t += 1e-3
        arm = arm_pieces[0]
        for piece in arm_pieces[1:]:
            arm.ConcatenateInTime(piece)
        if f_times[-1] < t:
            f_times.append(t)
            f_values.append(finger)
        finger_traj = PiecewisePolynomial.FirstOrderHold(f_times, np.asarray(f_values)[None, :])
        return Plan(arm, finger_traj, tuple(phases), t, guarded)

    @property
    def _finger0(self) -> float:
        return FINGER_OPEN


class GraspSystem(ActionSystem):
    """Grasp: open, free move to a pre-grasp ``retreat`` back along x_G, approach, close, lift ``lift`` up.

    Fails ("grasp missed") when after the lift the fingers are closed to less than ``min_opening`` (m per finger).
    The fingers close from fully open in ``close_time`` s (27 mm/s per finger at 1.5 s): closed in 0.6 s they hit a
    skewed 10 mm shaft lying on the table and locked it up to 30 mrad off the pads' alignment.
    """

    kind = "grasp"
    key_phase = "close"

    def __init__(self, *args, pre_distance: float = 0.08, lift: float = 0.10, close_time: float = 1.5,
                 min_opening: float = 5e-4, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.pre_distance, self.lift, self.close_time = pre_distance, lift, close_time
        self.min_opening = min_opening

    def _final_error(self, context: Context) -> str:
        opening = float(self._gripper_state.Eval(context)[0])
        if opening < self.min_opening:
            return (f"grasp missed: the fingers closed on nothing (opening {1e3 * opening:.2f} mm per finger after "
                    f"the lift)")
        return ""

    def segments(self, X_WG: RigidTransform) -> list[Segment]:
        pre = _along_gripper(X_WG, [-self.pre_distance, 0, 0])
        return [
            Segment("fingers", finger=FINGER_OPEN, duration=0.3, label="open"),
            Segment("free", pre, FINGER_OPEN, label="move to pre-grasp"),
            Segment("line", X_WG, FINGER_OPEN, label="approach"),
            Segment("fingers", finger=FINGER_CLOSED, duration=self.close_time, label="close"),
            Segment("hold", duration=0.2, finger=FINGER_CLOSED, label="contact"),
            Segment("line", _translate_world(X_WG, [0, 0, self.lift]), FINGER_CLOSED, label="lift"),
        ]

    @property
    def _finger0(self) -> float:
        return FINGER_OPEN


class PlaceSystem(ActionSystem):
    """Place: free move above the release pose, straight down to ``X_WG``, open, retreat back along x_G, up.

    The fingers open from the closed command to fully open in ``release_time`` s (20 mm/s per finger at 2 s):
    opened in 0.5 s, the 1e7 Pa pads let go of a gripped part abruptly enough to turn it by 5-14 mrad on the table.
    """

    kind = "place"
    key_phase = "release"

    def __init__(self, *args, above: float = 0.08, retreat: float = 0.06, release_time: float = 2.0,
                 **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if not (np.isfinite(release_time) and release_time > 0):
            raise ValueError(f"release_time must be > 0 (s), got {release_time}")
        self.above, self.retreat, self.release_time = above, retreat, release_time

    def segments(self, X_WG: RigidTransform) -> list[Segment]:
        back = _along_gripper(X_WG, [-self.retreat, 0, 0])
        return [
            Segment("free", _translate_world(X_WG, [0, 0, self.above]), FINGER_CLOSED, label="move above"),
            Segment("line", X_WG, FINGER_CLOSED, label="lower", speed=0.08),
            Segment("fingers", finger=FINGER_OPEN, duration=self.release_time, label="release"),
            Segment("hold", duration=0.2, finger=FINGER_OPEN, label="contact"),
            Segment("line", back, FINGER_OPEN, label="retreat"),
            Segment("line", _translate_world(back, [0, 0, self.above]), FINGER_OPEN, label="up"),
        ]

    @property
    def _finger0(self) -> float:
        return FINGER_CLOSED


class PushSystem(ActionSystem):
    """Push with closed fingers along +z_G, ending at the planned end pose; back off, then up.

    The planner's push pose ``X_WG`` is the gripper at the **end** of the push (what
    `uamp_drake.actions.push.push_update` expects), with the pad tips on the support (z_W = support). Executed: the
    tip is raised to ``pad_clearance`` above the table (the pads never touch it; the part's side is hit above that
    height), the stroke starts ``travel`` metres back along −z_G (`ExecutableAction.travel`, computed from the
    belief by `uamp_drake.feasibility.push_travel`; default ``distance``) and runs at ``push_speed`` to the end
    pose. The pusher then backs off ``back_off`` metres along −z_G before it goes up: lifting straight from the end
    pose dragged the pushed face along and the arm's transient at the turn pushed ~1 mm on (a 10 mm shaft end pushed
    1-2 mm past the pusher's end position, as much on stiff as on soft pads).
    """

    kind = "push"
    key_phase = "back off"

    def __init__(self, *args, distance: float = 0.05, above: float = 0.08, pad_clearance: float = 0.002,
                 push_speed: float = 0.04, back_off: float = 0.005, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if not (np.isfinite(back_off) and back_off >= 0):
            raise ValueError(f"back_off must be a length >= 0 (m), got {back_off}")
        self.distance, self.above, self.pad_clearance, self.push_speed = distance, above, pad_clearance, push_speed
        self.back_off = back_off

    def end_pose(self, X_WG: RigidTransform) -> RigidTransform:
        """The executed end pose: ``X_WG`` with the tip at least ``pad_clearance`` above the table top."""
        z_min = float(self.planner.scenario.table_xyzrpy[2]) + self.pad_clearance
        p = X_WG.translation().copy()
        p[2] = max(p[2], z_min)
        return RigidTransform(X_WG.rotation(), p)

    def stroke(self, X_WG: RigidTransform, travel: float | None = None) -> tuple[RigidTransform, RigidTransform]:
        """(start, end) poses of the stroke for a planned end pose ``X_WG`` and ``travel`` (m)."""
        travel = self.distance if travel is None else float(travel)
        if not np.isfinite(travel) or travel <= 0:
            raise ValueError(f"push travel must be a positive length, got {travel}")
        end = self.end_pose(X_WG)
        return _along_gripper(end, [0, 0, -travel]), end

    def segments(self, X_WG: RigidTransform, travel: float | None = None) -> list[Segment]:
        start, end = self.stroke(X_WG, travel)
        back = _along_gripper(end, [0, 0, -self.back_off])
        return [
            Segment("fingers", finger=FINGER_CLOSED, duration=0.3, label="close"),
            Segment("free", _translate_world(start, [0, 0, self.above]), FINGER_CLOSED, label="move above start"),
            Segment("line", start, FINGER_CLOSED, label="lower"),
            Segment("line", end, FINGER_CLOSED, label="contact", speed=self.push_speed),
            Segment("line", back, FINGER_CLOSED, label="back off", speed=self.push_speed),
            Segment("line", _translate_world(back, [0, 0, self.above]), FINGER_CLOSED, label="up"),
        ]

    def action_segments(self, action) -> list[Segment]:
        return self.segments(as_transform(action.X_WG), getattr(action, "travel", None))


class LookSystem(ActionSystem):
    """Look: free move of the grasped part to ``X_WG`` (in front of the camera), hold ``dwell`` seconds."""

    kind = "look"

    def __init__(self, *args, dwell: float = 0.5, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.dwell = dwell

    def segments(self, X_WG: RigidTransform) -> list[Segment]:
        return [
            Segment("free", X_WG, FINGER_CLOSED, label="move to view"),
            Segment("hold", duration=self.dwell, finger=FINGER_CLOSED, label="contact"),
        ]

    @property
    def _finger0(self) -> float:
        return FINGER_CLOSED


class TouchSystem(ActionSystem):
    """Touch: lower the grasped part along −z_W towards the contact expected at ``X_WG`` until it touches.

    Guarded move from ``above`` over ``X_WG`` to ``overshoot`` below it; the first contact whose force between
    the part and a non-robot body exceeds ``force_threshold`` (N) stops it and records the measured X_WG.

    Parameters
    ----------
    contact_force
        ``f(contact_results) -> float``: contact force magnitude (N) between the part and the environment
        (see `uamp_drake.systems.executor.part_environment_force`).
    """

    kind = "touch"
    key_phase = ""  # the measured pose is the one at the detected contact

    def __init__(self, *args, contact_force: Callable[[ContactResults], float], above: float = 0.04,
                 overshoot: float = 0.01, force_threshold: float = 2.0, speed: float = 0.02, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.above, self.overshoot, self.force_threshold, self.speed = above, overshoot, force_threshold, speed
        self._contact_force = contact_force
        self._contact_results = self.DeclareAbstractInputPort("contact_results",
                                                              AbstractValue.Make(ContactResults()))

    def segments(self, X_WG: RigidTransform) -> list[Segment]:
        return [
            Segment("free", _translate_world(X_WG, [0, 0, self.above]), FINGER_CLOSED, label="move above"),
            Segment("line", _translate_world(X_WG, [0, 0, -self.overshoot]), FINGER_CLOSED, label="contact",
                    speed=self.speed, guarded=True),
            Segment("line", _translate_world(X_WG, [0, 0, self.above]), FINGER_CLOSED, label="retreat"),
        ]

    def _contact(self, context: Context) -> bool:
        return self._contact_force(self._contact_results.Eval(context)) > self.force_threshold

    def _on_contact(self, context: Context, record: ActionRecord, t: float) -> ActionRecord:
        q = self._arm_state.Eval(context)[:6]
        X_WG_contact = self.planner.fk(q, FINGER_CLOSED)
        X_WG_contact = X_WG_contact @ FLIP_X if record.flipped else X_WG_contact
        X_up = _translate_world(as_transform(record.action.X_WG), [0, 0, self.above])
        retreat = self._plan_segments(q, [Segment("hold", duration=0.1, finger=FINGER_CLOSED, label="contact"),
                                          Segment("line", X_up, FINGER_CLOSED, label="retreat")], t,
                                      finger_start=FINGER_CLOSED, flip=record.flipped)
        phases = tuple(p for p in record.phases if p[0] < t) + retreat.phases
        plan = replace(retreat, phases=phases, guarded_window=None)
        X = X_WG_contact.GetAsMatrix4()
        return replace(record, plan=plan, phases=phases, contact_time=t, X_WG_contact=X, X_WG_measured=X)

    @property
    def _finger0(self) -> float:
        return FINGER_CLOSED


ACTION_SYSTEMS: dict[str, type[ActionSystem]] = {
    cls.kind: cls for cls in (GraspSystem, PlaceSystem, PushSystem, TouchSystem, LookSystem)
}
