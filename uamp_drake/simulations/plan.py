"""``uamp simulate plan``: plan for a part resting on the table, execute the best plan once in Drake.

The part rests on its most stable hull face (lowest centre of gravity) with its CoG above ``(0.45, 0.0)`` m, the
belief about it is that pose with σ = 2 mm in x, y and 50 mrad in yaw (world frame), and the true pose is drawn
from that belief (``--seed``). The planner (`uamp_drake.planner.Planner`, real action models) searches plans of up
to ``--depth`` actions that end with the part held and the lowest uncertainty score; candidates the UR5e cannot
reach, whose gripper would hit the table, whose open pads would enter the part, or pushes that would tip it, are
rejected (`uamp_drake.systems.ik.make_reachability_validity`). The best plan is executed by
`uamp_drake.systems.plan_executor.PlanExecutor`, and predicted vs simulated pose are printed per step;
``--place-at X Y YAW`` appends a place of the held part at that target (paper §VI) and prints the error.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from uamp_drake import argtypes as args_
from uamp_drake import candidates as cand
from uamp_drake import se3
from uamp_drake.belief import PoseBelief
from uamp_drake.camera import DEFAULT_LOOK_TARGET_W, default_camera
from uamp_drake.errors import NoPlanError
from uamp_drake.gripper import GripperModel
from uamp_drake.part_options import add_part_arguments, part_from_args
from uamp_drake.parts import get_part
from uamp_drake.planner import (
    ACTION_SETS,
    DEFAULT_MAX_EVALUATIONS,
    Action,
    Planner,
    PlannerState,
    default_action_models,
)
from uamp_drake.scene_query import Environment

#: Where the part rests (m, world): its CoG above this point.
REST_XY = np.array([0.45, 0.0])
#: Initial belief: σ in x, y (m) and yaw (rad), world frame.
SIGMA_XY, SIGMA_YAW = 0.001, 0.02


def resting_pose(part, xy: np.ndarray = REST_XY, rank: int = 0, support_z: float = 0.0) -> np.ndarray:
    """X_WO (4,4) with the part on its ``rank``-th most stable face (by CoG height) and its CoG above ``xy``."""
    faces = cand.stable_faces(part)
    if not faces:
        raise ValueError(f"part {part.name!r} has no stable face")
    heights = [float(np.dot(f.point - part.cog, f.normal)) for f in faces]  # CoG height above the face (> 0)
    face = faces[int(np.argsort(heights)[min(rank, len(faces) - 1)])]
    R = cand.rotation_to_down(face.normal)
    X = np.eye(4)
    X[:3, :3] = R
    X[:2, 3] = np.asarray(xy, float) - (R @ part.cog)[:2]
    X[2, 3] = support_z - float((R @ face.point)[2])
    return X


def initial_belief(X_WO: np.ndarray, cog: np.ndarray | None = None) -> PoseBelief:
    """World belief at ``X_WO``: σ ``SIGMA_XY`` in x, y and ``SIGMA_YAW`` about the vertical through ``cog``.

    ``cog`` (3,) is the part's centre of gravity in its frame O (default: the origin of O). The covariance is
    given in the frame C (world axes at the CoG) and re-expressed as a world-frame left perturbation.
    """
    cog = np.zeros(3) if cog is None else np.asarray(cog, dtype=float)
    X_WC = np.eye(4)
    X_WC[:3, 3] = X_WO[:3, 3] + X_WO[:3, :3] @ cog
    A = se3.adjoint(X_WC)
    cov_C = np.diag([SIGMA_XY**2, SIGMA_XY**2, 1e-10, 1e-10, 1e-10, SIGMA_YAW**2])
    return PoseBelief(X_WO, A @ cov_C @ A.T, "W")


def make_validity(part, arm_planner):
    """The execution validity of `uamp_drake.systems.ik.make_reachability_validity` with the part's checks."""
    from uamp_drake.systems.ik import make_reachability_validity  # Drake loads when a simulation runs (see run)

    return make_reachability_validity(arm_planner, part=part)


def make_planner(part, arm_planner, *, seed: int = 0) -> Planner:
    """A `Planner` with the real action models, the default camera and the table (z = 0) as touch environment."""
    gripper = GripperModel()
    models = default_action_models(part, gripper=gripper, support_z=0.0, environment=Environment.table(0.0),
                                   camera=default_camera().scaled(0.25), touch_options={"backend": "numpy"})
    return Planner(part, models, seed=seed, looked_point=DEFAULT_LOOK_TARGET_W,
                   validity=make_validity(part, arm_planner), pusher_half_width=float(gripper.half_width))


def place_at(X_GO: np.ndarray, X_WO_target: np.ndarray) -> Action:
    """The place action putting a part held at ``X_GO`` (belief mean, gripper frame) at ``X_WO_target``.

    ``X_WG = X_WO_target · X_GO⁻¹``: the gripper at release (the part rests on the face ``X_WO_target`` puts
    down; a target from `resting_pose` of the face the part was grasped from keeps the closing axis horizontal).
    """
    return Action("place", np.asarray(X_WO_target, float) @ se3.inverse(np.asarray(X_GO, float)), "target")


def _fmt_pose(X: np.ndarray) -> str:
    v = se3.matrix_to_xyzrpy(X)
    return f"({1e3 * v[0]:7.1f} {1e3 * v[1]:7.1f} {1e3 * v[2]:6.1f}) mm  rpy ({v[3]:+.3f} {v[4]:+.3f} {v[5]:+.3f})"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "plan", help="plan for a part on the table and execute the best plan once",
        description=__doc__.split("\n\n")[1] if __doc__ else None)
    add_part_arguments(parser)
    parser.add_argument("--record", default=None, metavar="FILE.html", help="write a Meshcat animation (HTML)")
    parser.add_argument("--seed", type=args_.seed, default=0, help="seed of the true pose, planner and estimator")
    parser.add_argument("--depth", type=args_.integer(1), default=2, help="maximum number of actions (default 2)")
    args_.add_max_evaluations(parser, DEFAULT_MAX_EVALUATIONS)
    parser.add_argument("--actions", choices=sorted(ACTION_SETS), default="extrinsic", help="action set")
    parser.add_argument("--place-at", nargs=3, type=args_.real(), default=None, metavar=("X", "Y", "YAW"),
                        help="after the plan, place the held part at (X, Y) m with yaw YAW rad on the face it "
                             "started on, and report the error to that target (paper §VI)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Drake (pydrake) loads here, not at the top: every `uamp simulate` command registers this module, and its
    # parsing and --help need no Drake
    from uamp_drake.systems.ik import make_reachability_validity
    from uamp_drake.systems.plan_executor import PlanExecutor

    part = part_from_args(args, get_part)
    meshcat = None
    if args.record:
        from pydrake.geometry import StartMeshcat  # Drake loads when a simulation runs (see above)

        meshcat = StartMeshcat()
    t0 = time.perf_counter()
    executor = PlanExecutor(part, meshcat=meshcat)
    rng = np.random.default_rng([args.seed, 11])
    plan = None
    X_WG_home = executor.station.tip_frame.CalcPoseInWorld(executor.station.plant.CreateDefaultContext())
    reachable = make_reachability_validity(executor.execution.planner)
    for rank in range(len(cand.stable_faces(part))):  # the most stable face first whose grasps the robot reaches
        X_WO_mean = resting_pose(part, rank=rank)
        if not any(reachable(None, Action("grasp", X)) for _, X in cand.grasp_poses(part, X_WO_mean)):
            continue
        belief = initial_belief(X_WO_mean, part.cog)
        root = PlannerState(belief, X_WG_home.GetAsMatrix4(), False)
        planner = make_planner(part, executor.execution.planner, seed=args.seed)
        plan = planner.best_plan(root, args.depth, action_set=args.actions, max_evaluations=args.max_evaluations)
        if plan is not None:
            break
    if plan is None:
        raise NoPlanError(f"{part.name}: no plan of <= {args.depth} actions ends with the part held on any of its "
                          "rests the arm reaches; allow more actions (--depth) or another action set (--actions)")
    t_plan = time.perf_counter() - t0
    X_WO_true = se3.exp(belief.sample_twists(1, rng)[0]) @ belief.mean
    X_WO_true[2, 3] = X_WO_mean[2, 3]  # resting on the table
    print(f"{part.name}: plan {' → '.join(f'{a.kind}({a.label})' for a in plan.actions)}, "
          f"predicted score {plan.score:.4f} (planning {t_plan:.1f} s)")
    actions = list(plan.actions)
    X_target = None
    if args.place_at is not None:
        x, y, yaw = args.place_at
        X_target = se3.make_pose(se3.rot_z(yaw), np.array([x, y, 0.0])) @ resting_pose(part, np.zeros(2), rank)
        actions.append(place_at(plan.final_state.belief.mean, X_target))
    result = executor.run(actions, belief, X_WO_true, initially_grasped=False, seed=args.seed,
                          record=bool(args.record), html_path=args.record)
    print(f"  start   true {_fmt_pose(result.X_WO_initial_true)}")
    print(f"          mean {_fmt_pose(belief.mean)}")
    for step, planned in zip(result.steps, plan.steps, strict=False):
        b = step.belief_W
        print(f"  {step.index + 1}. {step.kind:<5} {step.status}{': ' + step.reason if step.reason else ''}")
        st = planned.state
        X_pred = (step.X_WG_after @ st.belief.mean) if st.grasped else st.belief.mean  # carried by the gripper
        print(f"     planner    {_fmt_pose(X_pred)}")
        print(f"     estimator  {_fmt_pose(b.mean)}  σ_t {np.round(b.sigma_t_mm, 2).tolist()} mm  "
              f"σ_r {np.round(b.sigma_r_mrad, 1).tolist()} mrad")
        print(f"     simulated  {_fmt_pose(step.X_WO_true)}  error {1e3 * step.position_error:.2f} mm, "
              f"{1e3 * step.angle_error:.1f} mrad")
    if X_target is not None:
        place = result.steps[-1] if len(result.steps) == len(actions) else None
        print(f"  {len(actions)}. place at target: {place.status if place else 'not reached'}")
        if place is not None:
            X = result.X_WO_final_true
            c_true, c_target = X[:3, :3] @ part.cog + X[:3, 3], X_target[:3, :3] @ part.cog + X_target[:3, 3]
            err = float(np.linalg.norm(c_true - c_target))
            angle = float(np.linalg.norm(se3.so3_log(X_target[:3, :3].T @ X[:3, :3])))
            print(f"     target     {_fmt_pose(X_target)}")
            print(f"     simulated  {_fmt_pose(X)}  CoG error {1e3 * err:.2f} mm, {1e3 * angle:.1f} mrad "
                  f"(within 1 mm: {err <= 1e-3}, within 3 mm: {err <= 3e-3})")
    print(f"  completed {result.completed}, final pose within belief {result.within()}, "
          f"real-time factor {result.real_time_factor:.2f} ({result.sim_time:.1f} s simulated)")
    if args.record:
        print(f"  recording: {Path(args.record).resolve()} ({len(result.html or '') / 1e6:.1f} MB)")
    return 0 if result.completed else 1
