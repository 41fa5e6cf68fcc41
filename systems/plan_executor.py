"""Whole-plan execution: a planner's action sequence run closed loop on the station, with the belief estimator.

Build once, run many trials (the experiments run hundreds)::

    from uamp_drake.systems.plan_executor import PlanExecutor, execute_plan

    executor = PlanExecutor(part)                      # diagram, IK planner, estimator: built once (~1-2 s)
    for k, X_WO_true in enumerate(true_poses):          # e.g. sampled from the initial belief
        result = executor.run(plan.actions, initial_belief, X_WO_true, initially_grasped=False, seed=k)
        result.X_WO_final_true, result.belief_final_W, result.steps[i].belief_W, result.success, ...

    result = execute_plan(part, plan.actions, belief, X_WO_true, initially_grasped=False)   # one-shot

`PlanExecutor.run` resets the diagram context to its defaults (time 0), puts the part's free body at
``X_WO_true`` (``initially_grasped=False``: resting on the table; ``True``: held by the gripper at
``X_WG_initial``, fingers closed on it), lets it settle for ``settle_time`` seconds, and then runs each action on
its action system until done; the `BeliefEstimator` applies the action's belief update with the simulated
observation. Execution stops at the first failed step unless ``stop_on_failure=False``.

Invalid updates (:mod:`uamp_drake.validity`: failed particles, starvation, an error of the action model) never
replace the belief: the estimator keeps the prior and the step is logged with status "update invalid" and the
reason. ``on_invalid`` is the policy after such a step: ``"stop"`` (default) ends the run there; ``"keep_prior"``
continues with the prior belief (right for a sensing step, which leaves the hold state alone; after an invalid grasp
or place the estimator's hold state lags the station's, so the next held / released action is refused too).
Either way the run is not `PlanExecution.completed`.

Execution options (`uamp_drake.systems.actions.ExecutableAction`): a push's stroke length comes from the
estimator's belief before it (`push_travel`); a grasp executed rolled 180° about x_G (its fallback when the planned
pose is not plannable) makes the following held actions roll too, and `PlanExecutor.X_WG` (used for the carried
beliefs in the logs) is then the un-rolled, planned gripper frame.

Beliefs: ``initial_belief`` is ``X_WO`` (frame "W") for a part on the table and ``X_GO`` (frame "G", relative to the
gripper tip frame G) for a held part, as `uamp_drake.planner.PlannerState`. Every `StepLog` carries the estimator's
belief after the step in the world (``belief_W``) and the true part pose ``X_WO_true`` at the same moment.

Meshcat: with ``meshcat=`` the station is drawn (illustration role) and a `BeliefVisualizer` shows the belief next
to the true part — the mean as a translucent orange copy of the part with a triad, ``n_ghosts`` particle ghosts
sampled from the belief as faint copies — refreshed after every action and carried by the gripper while the part
is held. ``record=True`` records the run into a Meshcat animation; `PlanExecution.html` is then the
self-contained HTML page (``Meshcat.StaticHtml``), also written to ``html_path`` if given.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from uamp_drake.systems.actions import FINGER_CLOSED, ExecutableAction
from uamp_drake.systems.estimator import (
    KINDS,
    MAX_SENSING_PARTICLES,
    NEEDS_HELD,
    BeliefEstimator,
    BeliefUpdate,
    SensingSetup,
)
from uamp_drake.systems.executor import ExecutionDiagram, build_execution_diagram, run_action
from uamp_drake.systems.ik import FLIP_X, PlanningError
from uamp_drake.systems.models import ARM_JOINTS, FINGER_JOINTS
from uamp_drake.systems.scenario import PartSpec, Scenario
from uamp_drake.systems.station import Station
from uamp_drake.systems.visualization import BeliefVisualizer

from uamp_drake import se3
from uamp_drake.belief import PoseBelief, validate_pose
from uamp_drake.feasibility import push_travel
from uamp_drake.gripper import DEFAULT_GRIPPER

#: Policies after an invalid update (`PlanExecutor.run`'s ``on_invalid``) and the status of such a step.
ON_INVALID: tuple[str, ...] = ("stop", "keep_prior")
INVALID = "update invalid"

#: Area-weighted surface samples for the initial finger opening of a held part.
SURFACE_SAMPLES = 20000


def surface_points(part, n: int, rng: np.random.Generator) -> np.ndarray:
    """The part's vertices and ``n`` area-weighted uniform samples of its surface, (V + n, 3) in O, metres."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    tri = np.asarray(part.vertices, float)[np.asarray(part.faces)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    idx = rng.choice(len(tri), n, p=area / area.sum())
    u = rng.random((n, 2))
    outside = u.sum(axis=1) > 1.0
    u[outside] = 1.0 - u[outside]  # fold into the triangle
    t = tri[idx]
    samples = t[:, 0] + u[:, :1] * (t[:, 1] - t[:, 0]) + u[:, 1:] * (t[:, 2] - t[:, 0])
    return np.vstack([np.asarray(part.vertices, float), samples])


class ExecutionError(RuntimeError):
    """A plan cannot be started (bad initial state, unreachable initial gripper pose)."""


@dataclass(frozen=True)
class StepLog:
    """One executed action.

    Poses are (4,4) in the world, metres; ``X_WG_measured`` is the gripper pose at the action's key moment
    (None if it never got there). ``belief_W`` is the estimator's belief ``X_WO`` after the step and
    ``X_WO_true`` the simulated part pose at that moment. ``status`` is "ok", "action failed", "update failed" (the
    update could not be applied: wrong hold state, no contact) or "update invalid" (it ran and failed the validity
    rules; the belief is the prior); ``reason`` says why. ``sim_time`` and ``wall_time`` are seconds spent on this
    step.
    """

    index: int
    kind: str
    label: str
    X_WG_commanded: np.ndarray
    X_WG_measured: np.ndarray | None
    belief: PoseBelief
    belief_W: PoseBelief
    grasped: bool
    X_WO_true: np.ndarray
    X_WG_after: np.ndarray  # gripper pose when the step was logged (carries a held belief)
    status: str
    reason: str
    failure_fraction: float
    sim_time: float
    wall_time: float

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def error_twist(self) -> np.ndarray:
        """``log(X_WO_true X̄⁻¹)`` (6,): world-frame error of the predicted mean [m, rad]."""
        return self.belief_W.error_twist(self.X_WO_true)

    @property
    def position_error(self) -> float:
        """|p_true - p_mean| (m)."""
        return float(np.linalg.norm(self.X_WO_true[:3, 3] - self.belief_W.mean[:3, 3]))

    @property
    def angle_error(self) -> float:
        """Rotation angle (rad) between the true and the predicted orientation."""
        return float(np.linalg.norm(se3.so3_log(self.belief_W.mean[:3, :3].T @ self.X_WO_true[:3, :3])))


@dataclass(frozen=True)
class PlanExecution:
    """Outcome of one executed plan.

    ``completed``: every action ran and updated the belief; ``success`` additionally requires the final true pose
    to be within the final belief (see :meth:`within`). ``real_time_factor`` = simulated / wall time of the steps.
    """

    X_WO_initial_true: np.ndarray
    X_WO_final_true: np.ndarray
    belief_initial: PoseBelief
    belief_final: PoseBelief  # X_GO if grasped_final else X_WO
    belief_final_W: PoseBelief
    grasped_final: bool
    steps: tuple[StepLog, ...]
    n_actions: int
    sim_time: float
    wall_time: float
    html: str | None = None
    symmetric_x: bool = False  # the part is symmetric about its x axis (`within` ignores rolls about it)

    @property
    def completed(self) -> bool:
        return len(self.steps) == self.n_actions and all(s.ok for s in self.steps)

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else np.inf

    @property
    def success(self) -> bool:
        return self.completed and self.within()

    def within(self, n_sigma: float = 3.0, slack_t: float = 1e-3, slack_r: float = 2e-2, *,
               symmetric_x: bool = False) -> bool:
        """Final true pose within ``n_sigma`` of the final belief, per component of the object-frame error.

        The object-frame error ``log(X̄⁻¹ X_true)`` is compared with ``n_sigma`` times the body-frame standard
        deviations plus a contact-model slack (``slack_t`` m, ``slack_r`` rad): the place model collapses some
        rotations to σ = 0 while a simulated part rests a few mrad off. With ``symmetric_x`` (default: the
        executed part's ``symmetric_x``) the true pose counts modulo rotation about the part's x axis
        (`roll_free_error`): a shaft that rolled about its own axis is where the belief says.
        """
        b = self.belief_final_W
        if symmetric_x or self.symmetric_x:
            xi = roll_free_error(b.mean, self.X_WO_final_true)
        else:
            xi = se3.log(se3.inverse(b.mean) @ self.X_WO_final_true)
        sigma = np.sqrt(np.clip(np.diag(b.body_cov), 0.0, None))
        slack = np.r_[np.full(3, slack_t), np.full(3, slack_r)]
        return bool(np.all(np.abs(xi) <= n_sigma * sigma + slack))


def roll_free_error(X_mean: np.ndarray, X_true: np.ndarray) -> np.ndarray:
    """Object-frame error ``log(X̄⁻¹ X_true Rx(-θ))`` (6,) [m, rad] with the roll θ about the part's x axis removed.

    θ is the twist about x of the rotation ``R̄ᵀ R_true`` (swing-twist decomposition, twist applied first), so the
    remaining rotation error has no x component. For parts symmetric about the x axis of their frame.
    """
    X_err = se3.inverse(np.asarray(X_mean, float)) @ np.asarray(X_true, float)
    R = X_err[:3, :3]
    theta = 2.0 * np.arctan2(R[2, 1] - R[1, 2], 1.0 + np.trace(R))  # 2 atan2(q_x, q_w) up to a common factor
    untwist = np.eye(4)
    untwist[:3, :3] = se3.rot_x(-theta)
    return se3.log(X_err @ untwist)


class PlanExecutor:
    """The execution diagram with a belief estimator (and optional Meshcat belief display), reusable over trials.

    Parameters
    ----------
    part
        `uamp_drake.part.Part` to manipulate.
    scenario
        Station scenario; default: `Scenario` with this part (its pose is set per trial).
    meshcat
        Optional `Meshcat` for the station and belief display (needed for ``record=True``).
    n_particles, n_sensing, max_sensing
        Particles of the estimator's extrinsic and sensing updates; most particles of a retried starved sensing
        update.
    sensing
        Touch environment / Look camera (`SensingSetup`; default: table top, default camera at 1/4 resolution).
    control_period
        Period (s) of the action systems' command events.
    n_ghosts
        Particle ghosts shown in Meshcat.
    """

    def __init__(self, part, scenario: Scenario | None = None, *, meshcat: Meshcat | None = None,
                 n_particles: int = 100, n_sensing: int = 10, max_sensing: int = MAX_SENSING_PARTICLES,
                 sensing: SensingSetup | None = None, control_period: float = 0.01, estimator_period: float = 0.02,
                 n_ghosts: int = 8) -> None:
        self.part = part
        scenario = scenario or Scenario(part=PartSpec(mesh_file="(given)"))
        if scenario.part is None:
            scenario.part = PartSpec(mesh_file="(given)")
        self.scenario = scenario
        self.meshcat = meshcat
        self.estimator_period = estimator_period
        self.pusher_half_width = DEFAULT_GRIPPER.half_width
        self._flip = False  # the held part's grasp was executed rolled by FLIP_X
        self.visualizer: BeliefVisualizer | None = None
        self._surface: np.ndarray | None = None  # (S,3) surface points of the part (O, m), made on first use
        holder: dict[str, Any] = {}

        def extra(builder, station: Station, systems) -> None:
            plant = station.plant
            est = builder.AddSystem(BeliefEstimator(
                part, int(station.part_body.index()), support_z=float(scenario.table_xyzrpy[2]),
                n_particles=n_particles, n_sensing=n_sensing, max_sensing=max_sensing, sensing=sensing,
                period=estimator_period))
            for kind in KINDS:
                builder.Connect(systems[kind].GetOutputPort("record"), est.GetInputPort(f"{kind}_record"))
            builder.Connect(plant.get_body_poses_output_port(), est.GetInputPort("body_poses"))
            holder["estimator"] = est
            if meshcat is not None:
                vis = builder.AddSystem(BeliefVisualizer(meshcat, station.part_visual_file, station,
                                                         n_ghosts=n_ghosts))
                builder.Connect(est.GetOutputPort("estimate"), vis.GetInputPort("estimate"))
                builder.Connect(plant.get_body_poses_output_port(), vis.GetInputPort("body_poses"))
                holder["visualizer"] = vis

        self.execution: ExecutionDiagram = build_execution_diagram(scenario, part=part, meshcat=meshcat,
                                                                   control_period=control_period, extra=extra)
        self.estimator: BeliefEstimator = holder["estimator"]
        self.visualizer = holder.get("visualizer")
        self.station = self.execution.station

    # -------------------------------------------------------------------------------------------- reset
    def reset(self, initial_belief: PoseBelief, X_WO_true: np.ndarray, *, initially_grasped: bool,
              X_WG_initial: np.ndarray | None = None, seed: int = 0) -> None:
        """Default context at time 0, part at ``X_WO_true``, robot home (or holding the part), estimator reset."""
        X_WO_true = validate_pose(X_WO_true, "X_WO_true", error=ExecutionError)
        if not isinstance(initial_belief, PoseBelief):
            raise TypeError(f"initial_belief must be a PoseBelief, got {type(initial_belief).__name__}")
        expected = "G" if initially_grasped else "W"
        if initial_belief.frame != expected:
            raise ExecutionError(f"a {'held' if initially_grasped else 'resting'} part needs an initial belief in "
                                 f"frame {expected!r}, got {initial_belief.frame!r}")
        ex = self.execution
        context = ex.simulator.get_mutable_context()
        ex.diagram.SetDefaultContext(context)
        context.SetTime(0.0)
        plant, station = self.station.plant, self.station
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetFreeBodyPose(plant_context, station.part_body, RigidTransform(X_WO_true))
        ex.select(ex._kinds[0])
        self._flip = False
        if initially_grasped:
            if X_WG_initial is None:
                raise ExecutionError("initially_grasped=True needs X_WG_initial (the gripper pose holding the part)")
            X_WG_initial = validate_pose(X_WG_initial, "X_WG_initial", error=ExecutionError)
            try:
                q = ex.planner.solve(X_WG_initial, q_seed=np.asarray(self.scenario.q0), finger=FINGER_CLOSED)
            except PlanningError as err:
                try:  # the same grasp rolled 180° about x_G
                    q = ex.planner.solve(RigidTransform(X_WG_initial) @ FLIP_X, q_seed=np.asarray(self.scenario.q0),
                                         finger=FINGER_CLOSED)
                    self._flip = True
                except PlanningError:
                    raise ExecutionError(f"initial gripper pose unreachable: {err}") from err
            finger = self._finger_contact(X_WG_initial, X_WO_true)
            for name, value in zip(ARM_JOINTS, q, strict=True):
                plant.GetJointByName(name, station.arm).set_angle(plant_context, float(value))
            for name in FINGER_JOINTS:
                plant.GetJointByName(name, station.gripper).set_translation(plant_context, finger)
            for system in ex.systems.values():
                system.start_commands(system.GetMyMutableContextFromRoot(context), q, FINGER_CLOSED)
        else:
            X_WG_initial = station.tip_frame.CalcPoseInWorld(plant_context).GetAsMatrix4()
        self.estimator.reset(self.estimator.GetMyMutableContextFromRoot(context), initial_belief, X_WG_initial,
                             initially_grasped, seed)
        if self.visualizer is not None:
            self.visualizer.flip = self._flip
        ex.simulator.Initialize()

    def _finger_contact(self, X_WG: np.ndarray, X_WO: np.ndarray) -> float:
        """Finger opening (m) just outside the part between the pads at the true pose (fingers then close).

        The part's extent ``max |y_G|`` over its surface points (`surface_points`: vertices plus area-weighted
        samples) inside the region of the station's pads (`DEFAULT_GRIPPER`) ``x_G ∈ [-physical_pad_length, 0]``,
        ``|z_G| ≤ half_width``, plus 0.5 mm; a plate gripped mid-face has no mesh vertex between the pads, but
        samples of the gripped faces. All points if none lies between the pads; at most the fully open 45 mm.
        """
        if self._surface is None:
            self._surface = surface_points(self.part, SURFACE_SAMPLES, np.random.default_rng(0))
        X_GO = se3.inverse(np.asarray(X_WG, float)) @ np.asarray(X_WO, float)
        p_G = self._surface @ X_GO[:3, :3].T + X_GO[:3, 3]
        between = ((p_G[:, 0] >= -DEFAULT_GRIPPER.physical_pad_length) & (p_G[:, 0] <= 0.0)
                   & (np.abs(p_G[:, 2]) <= DEFAULT_GRIPPER.half_width))
        pts = p_G[between] if np.any(between) else p_G
        return float(min(np.abs(pts[:, 1]).max() + 5e-4, 0.045))

    # ---------------------------------------------------------------------------------------------- run
    def run(self, actions, initial_belief: PoseBelief, X_WO_true: np.ndarray, *, initially_grasped: bool,
            X_WG_initial: np.ndarray | None = None, seed: int = 0, record: bool = False,
            html_path: str | Path | None = None, settle_time: float = 0.3, timeout: float = 30.0,
            stop_on_failure: bool = True, on_invalid: str = "stop") -> PlanExecution:
        """Execute ``actions`` (planner `Action`\\ s: ``kind``, ``X_WG``, ``label``) from a reset state.

        ``seed`` seeds the estimator's particle draws. ``record`` needs the executor's Meshcat. A failed action or
        an update that could not be applied stops the run if ``stop_on_failure``; after an invalid update the run
        stops (``on_invalid="stop"``) or goes on with the prior belief (``"keep_prior"``; see the module notes).
        """
        if on_invalid not in ON_INVALID:
            raise ExecutionError(f"on_invalid must be one of {ON_INVALID}, got {on_invalid!r}")
        actions = list(actions)
        for a in actions:
            if getattr(a, "kind", None) not in KINDS:
                raise ExecutionError(f"not an action: {a!r}")
        if record and self.meshcat is None:
            raise ExecutionError("record=True needs a PlanExecutor built with meshcat=")
        self.reset(initial_belief, X_WO_true, initially_grasped=initially_grasped, X_WG_initial=X_WG_initial,
                   seed=seed)
        ex = self.execution
        visualizer = self.station.visualizer
        if record:
            self.meshcat.DeleteRecording()
            visualizer.StartRecording()
            self.visualizer.set_recording(True)
        try:
            if settle_time > 0:
                ex.simulator.AdvanceTo(settle_time)
            X_WO0 = ex.X_WO()
            steps: list[StepLog] = []
            sim_total = wall_total = 0.0
            for i, action in enumerate(actions):
                step = self._run_step(i, action, timeout)
                steps.append(step)
                sim_total += step.sim_time
                wall_total += step.wall_time
                invalid = step.status == INVALID
                if (invalid and on_invalid == "stop") or (not step.ok and not invalid and stop_on_failure):
                    break
            if self.visualizer is not None:
                self.visualizer.ForcedPublish(self.visualizer.GetMyContextFromRoot(ex.context))
        finally:
            html = None
            if record:
                visualizer.StopRecording()
                visualizer.PublishRecording()
                self.visualizer.set_recording(False)
                html = self.meshcat.StaticHtml()
                if html_path is not None:
                    Path(html_path).write_text(html)
        estimate = self.estimator.estimate(self.estimator.GetMyContextFromRoot(ex.context))
        final_W = estimate.belief.transformed(self.X_WG(), "W") if estimate.grasped else estimate.belief
        return PlanExecution(X_WO0, ex.X_WO(), initial_belief, estimate.belief, final_W, estimate.grasped,
                             tuple(steps), len(actions), sim_total, wall_total, html,
                             bool(getattr(self.part, "symmetric_x", False)))

    def X_WG(self) -> np.ndarray:
        """Gripper pose (4,4, world) in the planner's convention: the tip frame, un-rolled if the grasp was flipped."""
        X = self.execution.X_WG()
        return X @ FLIP_X.GetAsMatrix4() if self._flip else X

    def executable(self, action) -> ExecutableAction:
        """``action`` with its execution options; a push gets the stroke `push_travel` computes from the belief."""
        travel = getattr(action, "travel", None)
        flip = self._flip if NEEDS_HELD[action.kind] else getattr(action, "flip", None)
        if action.kind == "push" and travel is None:
            estimate = self.estimator.estimate(self.estimator.GetMyContextFromRoot(self.execution.context))
            if not estimate.grasped:  # a push while holding the part fails in the estimator with its reason
                travel = push_travel(self.part, estimate.belief, action.X_WG, pusher_half_width=self.pusher_half_width)
        return ExecutableAction.from_action(action, travel, flip)

    def _run_step(self, index: int, action, timeout: float) -> StepLog:
        ex = self.execution
        est_context = self.estimator.GetMyContextFromRoot(ex.context)
        n_before = len(self.estimator.estimate(est_context).updates)
        w0, t0 = time.perf_counter(), ex.context.get_time()
        run = run_action(ex, self.executable(action), timeout=timeout)
        deadline = ex.context.get_time() + 10 * self.estimator_period
        while len(self.estimator.estimate(est_context).updates) == n_before:
            if ex.context.get_time() > deadline:
                raise RuntimeError("the belief estimator did not process the finished action")
            ex.simulator.AdvanceTo(ex.context.get_time() + self.estimator_period)
        update: BeliefUpdate = self.estimator.estimate(est_context).updates[-1]
        if action.kind == "grasp" and not run.failed:
            self._flip = bool(run.record.flipped)
        if self.visualizer is not None:
            self.visualizer.flip = self._flip
        # A held belief X_GO is carried by the gripper's pose now (the part moved with it since the key moment).
        belief_W = update.belief.transformed(self.X_WG(), "W") if update.grasped else update.belief
        if run.failed:
            status, reason = "action failed", run.record.error
        elif update.error:
            status, reason = (INVALID if update.invalid else "update failed"), update.error
        else:
            status, reason = "ok", ""
        return StepLog(index, action.kind, getattr(action, "label", ""), np.asarray(action.X_WG, float),
                       update.X_WG_measured, update.belief, belief_W, update.grasped, ex.X_WO(), self.X_WG(), status,
                       reason, update.failure_fraction, ex.context.get_time() - t0, time.perf_counter() - w0)


def execute_plan(part, plan_actions, initial_belief: PoseBelief, X_WO_true: np.ndarray, *, initially_grasped: bool,
                 X_WG_initial: np.ndarray | None = None, scenario: Scenario | None = None,
                 meshcat: Meshcat | None = None, record: bool = False, html_path: str | Path | None = None,
                 seed: int = 0, **kwargs) -> PlanExecution:
    """Build a `PlanExecutor` and run one plan (see the module notes; reuse a `PlanExecutor` for many trials).

    ``kwargs`` go to `PlanExecutor` (``n_particles``, ``sensing``, ...).
    """
    executor = PlanExecutor(part, scenario, meshcat=meshcat, **kwargs)
    return executor.run(plan_actions, initial_belief, X_WO_true, initially_grasped=initially_grasped,
                        X_WG_initial=X_WG_initial, seed=seed, record=record, html_path=html_path)
