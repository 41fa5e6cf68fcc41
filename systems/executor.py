"""Execution diagram: station + the five action systems behind port switches; runs actions closed loop.

`ExecutionDiagram` wires every action system's ``arm_desired_state`` / ``gripper_desired_state`` into a
`PortSwitch` per robot instance, whose selector (a constant source) picks the active action. `run_action`
starts one action on the live simulator and advances until its system reports done.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.multibody.plant import ContactResults
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, InputPortIndex, LeafSystem
from pydrake.systems.primitives import PortSwitch
from uamp_drake.systems.actions import (
    ACTION_SYSTEMS,
    ActionRecord,
    ActionSystem,
    TouchSystem,
)
from uamp_drake.systems.ik import ArmPlanner
from uamp_drake.systems.scenario import Scenario
from uamp_drake.systems.station import Station, add_station

from uamp_drake.errors import SimulationDiverged

#: the box (world, metres) the part's origin stays in while a trial runs: around the arm and the table, down to
#: 0.5 m below the table top (a part that falls off the table passes it within a third of a second)
WORKSPACE_MIN_W = np.array([-1.5, -1.5, -0.5])
WORKSPACE_MAX_W = np.array([1.5, 1.5, 2.0])


def divergence(state: np.ndarray, p_WO: np.ndarray | None) -> str:
    """Why a simulation has diverged ("" if it has not): a NaN or infinite plant state (positions and velocities)
    or the part's origin ``p_WO`` (world, m; None: no part) outside the workspace box."""
    if not np.all(np.isfinite(state)):
        return "the simulated state became NaN or infinite (a numerical blow-up; try a smaller plant time step)"
    if p_WO is not None and (np.any(p_WO < WORKSPACE_MIN_W) or np.any(p_WO > WORKSPACE_MAX_W)):
        return (f"the part left the workspace (origin at {np.round(p_WO, 3).tolist()} m; it fell off the table "
                "or was thrown)")
    return ""


def check_divergence(execution: ExecutionDiagram, kind: str) -> None:
    """Stop a trial whose simulation diverged: :class:`~uamp_drake.errors.SimulationDiverged` with the reason."""
    station = execution.station
    state = station.plant.GetPositionsAndVelocities(execution.plant_context)
    p_WO = execution.X_WO()[:3, 3] if station.part_body is not None else None
    reason = divergence(state, p_WO)
    if reason:
        raise SimulationDiverged(f"{kind} action at t = {execution.context.get_time():.2f} s: {reason}")


class Selector(LeafSystem):
    """Outputs the `InputPortIndex` held in its abstract state (set between simulator advances)."""

    def __init__(self) -> None:
        super().__init__()
        self._index = self.DeclareAbstractState(AbstractValue.Make(InputPortIndex(1)))
        self.DeclareStateOutputPort("index", self._index)

    def set(self, context, index: int) -> None:
        """Select input ``index`` (this system's context)."""
        context.get_mutable_abstract_state(int(self._index)).set_value(InputPortIndex(index))


def part_environment_force(station: Station):
    """``f(ContactResults) -> float``: summed contact force magnitude (N) between the part and non-robot bodies."""
    plant, inspector = station.plant, station.scene_graph.model_inspector()
    part_geoms = set(plant.GetCollisionGeometriesForBody(station.part_body)) if station.part_body else set()
    robot = {plant.get_body(i).index() for inst in (station.arm, station.gripper) for i in plant.GetBodyIndices(inst)}
    robot_geoms = {g for b in robot for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))}
    part_body = station.part_body.index() if station.part_body else None
    del inspector

    def force(results: ContactResults) -> float:
        total = 0.0
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            ids = {info.contact_surface().id_M(), info.contact_surface().id_N()}
            if ids & part_geoms and not ids & robot_geoms:
                total += float(np.linalg.norm(info.F_Ac_W().translational()))
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            bodies = {info.bodyA_index(), info.bodyB_index()}
            if part_body in bodies and not bodies & robot:
                total += float(np.linalg.norm(info.contact_force()))
        return total

    return force


@dataclass
class ExecutionDiagram:
    """The built diagram, its station handles, action systems (by kind) and a simulator."""

    diagram: Diagram
    station: Station
    systems: dict[str, ActionSystem]
    planner: ArmPlanner
    simulator: Simulator
    _selectors: list = field(default_factory=list)
    _kinds: list[str] = field(default_factory=list)
    active: str = "grasp"  # kind of the system whose commands reach the robot

    @property
    def context(self):
        return self.simulator.get_context()

    @property
    def plant_context(self):
        return self.station.plant.GetMyContextFromRoot(self.context)

    def X_WO(self) -> np.ndarray:
        """True part pose (4,4) in the world."""
        return self.station.plant.EvalBodyPoseInWorld(self.plant_context, self.station.part_body).GetAsMatrix4()

    def X_WG(self) -> np.ndarray:
        """True gripper tip pose (4,4) in the world."""
        return self.station.tip_frame.CalcPoseInWorld(self.plant_context).GetAsMatrix4()

    def select(self, kind: str) -> None:
        """Route the commands of the ``kind`` action system to the robot."""
        if kind not in self._kinds:
            raise ValueError(f"no action system for kind {kind!r}; have {self._kinds}")
        index = self._kinds.index(kind) + 1  # input 0 of a PortSwitch is its selector
        for source in self._selectors:
            source.set(source.GetMyMutableContextFromRoot(self.context), index)
        self.active = kind


def build_execution_diagram(scenario: Scenario, *, part: Any = None, meshcat: Meshcat | None = None,
                            planner: ArmPlanner | None = None, control_period: float = 0.005,
                            extra: Any = None) -> ExecutionDiagram:
    """Station + Grasp/Place/Push/Touch/Look systems + port switches, with an initialised simulator.

    ``extra(builder, station, systems)`` may add more systems (estimator, visualisation) before the build.
    """
    builder = DiagramBuilder()
    station = add_station(builder, scenario, part=part, meshcat=meshcat)
    plant = station.plant
    planner = planner or ArmPlanner(scenario)
    q0 = np.asarray(scenario.q0, dtype=float)
    systems: dict[str, ActionSystem] = {}
    kinds = list(ACTION_SYSTEMS)
    arm_switch = builder.AddNamedSystem("arm_switch", PortSwitch(12))
    finger_switch = builder.AddNamedSystem("gripper_switch", PortSwitch(4))
    for kind in kinds:
        cls = ACTION_SYSTEMS[kind]
        kwargs = {"contact_force": part_environment_force(station)} if cls is TouchSystem else {}
        system = builder.AddSystem(cls(planner, q0, scenario.finger_q0, control_period=control_period, **kwargs))
        systems[kind] = system
        builder.Connect(plant.get_state_output_port(station.arm), system.GetInputPort("arm_state"))
        builder.Connect(plant.get_state_output_port(station.gripper), system.GetInputPort("gripper_state"))
        if cls is TouchSystem:
            builder.Connect(plant.get_contact_results_output_port(), system.GetInputPort("contact_results"))
        builder.Connect(system.GetOutputPort("arm_desired_state"), arm_switch.DeclareInputPort(kind))
        builder.Connect(system.GetOutputPort("gripper_desired_state"), finger_switch.DeclareInputPort(kind))
    selectors = []
    for switch in (arm_switch, finger_switch):
        source = builder.AddSystem(Selector())
        builder.Connect(source.get_output_port(0), switch.get_port_selector_input_port())
        selectors.append(source)
    builder.Connect(arm_switch.get_output_port(), plant.get_desired_state_input_port(station.arm))
    builder.Connect(finger_switch.get_output_port(), plant.get_desired_state_input_port(station.gripper))
    if extra is not None:
        extra(builder, station, systems)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    return ExecutionDiagram(diagram, station, systems, planner, simulator, selectors, kinds, kinds[0])


@dataclass(frozen=True)
class ActionRun:
    """Outcome of `run_action`: the system's record, wall time and simulated time (s)."""

    record: ActionRecord
    failed: bool
    wall_time: float
    sim_time: float


def run_action(execution: ExecutionDiagram, action, *, timeout: float = 30.0, chunk: float = 0.05) -> ActionRun:
    """Start ``action`` on its system, advance the simulator until it reports done (or ``timeout`` s).

    After every ``chunk`` s :func:`check_divergence` stops a diverged simulation (NaN state, the part out of the
    workspace) with :class:`~uamp_drake.errors.SimulationDiverged`; a campaign records it as the trial's reason.
    """
    system = execution.systems[action.kind]
    previous = execution.systems[execution.active]
    arm_cmd, gripper_cmd = previous.commands(previous.GetMyContextFromRoot(execution.context))
    context = system.GetMyMutableContextFromRoot(execution.context)
    system.start(context, action, arm_cmd, gripper_cmd)
    execution.select(action.kind)
    t0, w0 = execution.context.get_time(), time.perf_counter()
    while True:
        execution.simulator.AdvanceTo(execution.context.get_time() + chunk)
        check_divergence(execution, action.kind)
        _, done, failed = system.status(context)
        if done:
            break
        if execution.context.get_time() - t0 > timeout:
            raise TimeoutError(f"{action.kind} action did not finish within {timeout} s of simulated time")
    return ActionRun(system.record(context), failed, time.perf_counter() - w0, execution.context.get_time() - t0)
