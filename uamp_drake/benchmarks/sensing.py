"""``uamp bench sensing``: per-update time of Touch and Look, and the uncertainty reduction of one planner
touch and one planner look on panel_bearing (issue 4's closing figures)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from uamp_drake import argtypes as args_
from uamp_drake import se3
from uamp_drake.actions.look import look_candidates, look_update
from uamp_drake.actions.touch import touch_candidates, touch_update
from uamp_drake.belief import BeliefError, PoseBelief
from uamp_drake.camera import default_camera
from uamp_drake.part import Part
from uamp_drake.parts import get_part
from uamp_drake.scene_query import Environment

SHARED = Path(__file__).resolve().parents[2].parent / "shared"


def _gearmotor():
    return Part.from_mesh(SHARED / "reference_vectors" / "CAD" / "gearmotor.stl", units="mm", name="gearmotor")


def initial_grasp_belief(part) -> tuple[PoseBelief, np.ndarray]:
    """Table-I start: gripper G0 = Ry(π/2) (top-down), part at the first grasp, Σ = diag(1e-5·I, 1e-3·I)."""
    X_OG = next(iter(part.grasps.values())) if part.grasps else np.eye(4)
    X_GO = se3.inverse(X_OG)
    X_WG = se3.make_pose(se3.rot_y(np.pi / 2), [0.3, 0.0, 0.3])
    return PoseBelief(X_GO, np.diag([1e-5] * 3 + [1e-3] * 3), "G"), X_WG


def _time(fn, repeats: int) -> tuple[float, int]:
    fn()  # warm-up (scene construction, caches)
    fails = 0
    t0 = time.perf_counter()
    for _ in range(repeats):
        try:
            fn()
        except BeliefError:
            fails += 1
    return (time.perf_counter() - t0) / repeats * 1e3, fails


def run(args: argparse.Namespace) -> None:
    rng = np.random.default_rng(args.seed)
    gear = _gearmotor()
    env = Environment.reference()
    rows = np.loadtxt(SHARED / "reference_vectors" / "touch_input_gearmotor_1.txt", skiprows=1)
    X_WG = se3.make_pose(Rotation.from_quat(rows[0, 4:8]).as_matrix(), rows[0, 1:4])
    belief = PoseBelief(se3.xyzrpy_to_matrix(np.array([0.005, -0.005, 0, 0.01, -0.01, 0])),
                        np.diag([1e-6] * 3 + [1e-4] * 3), "G")
    print(f"Touch / Look per-update time, gearmotor ({len(gear.faces)} triangles), {args.n} particles,"
          f" mean of {args.repeats} updates:")
    for backend in ("drake", "numpy"):
        ms, fails = _time(lambda b=backend: touch_update(
            gear, belief, X_WG, environment=env, observation="box", n_particles=args.n, rng=rng,
            backend=b, reject_other_penetration=False), args.repeats)
        print(f"  touch ({backend:5s}): {ms:7.2f} ms   ({fails} starved)")
    cam = default_camera()
    X_WG_look = se3.make_pose(translation=cam.point_in_front(0.35) - gear.cog)
    for scale in (1.0, 0.5):
        c = cam.scaled(scale)
        ms, fails = _time(lambda c=c: look_update(
            gear, belief, X_WG_look, camera=c, n_particles=args.n, rng=rng), args.repeats)
        print(f"  look  ({c.width}x{c.height}): {ms:7.2f} ms   ({fails} starved)")

    part = get_part("panel_bearing")
    b0, X_WG0 = initial_grasp_belief(part)
    coeffs = "symmetric_x" if part.symmetric_x else "full"
    s0 = b0.score(coeffs)
    print(f"\nUncertainty reduction on {part.name} (score '{coeffs}', start {s0:.4f}; "
          f"{args.trials} trials per candidate):")
    touches = touch_candidates(part, b0, X_WG0, support_z=0.0, n_max=10, rng=rng)
    table = Environment.table(0.0)
    looks = look_candidates(part, b0, X_WG0, camera=cam)
    for n in (args.n, 100):
        for kind, cands, update in (
            ("touch", touches, lambda X, n=n: touch_update(part, b0, X, environment=table, n_particles=n, rng=rng)),
            ("look", looks, lambda X, n=n: look_update(part, b0, X, camera=cam, n_particles=n, rng=rng)),
        ):
            per_cand = []
            for X in cands:
                scores = []
                for _ in range(args.trials):
                    try:
                        scores.append(update(X).belief.score(coeffs))
                    except BeliefError:
                        pass
                per_cand.append((np.median(scores) if scores else np.nan, len(scores)))
            med = np.array([m for m, _ in per_cand])
            ok = sum(k for _, k in per_cand)
            best = np.nanargmin(med)
            print(f"  {kind:5s} n={n:3d}: {len(cands)} candidates, best median score {med[best]:.4f} "
                  f"({100 * (1 - med[best] / s0):+.1f} % reduction), median over candidates "
                  f"{np.nanmedian(med):.4f}; {ok}/{len(cands) * args.trials} updates without starvation")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sensing", help="Touch/Look update times and uncertainty reduction")
    parser.add_argument("--n", type=args_.integer(2), default=10, help="particles per update (default 10)")
    parser.add_argument("--repeats", type=args_.integer(1), default=30)
    parser.add_argument("--trials", type=args_.integer(1), default=10, help="updates per planner candidate")
    parser.add_argument("--seed", type=args_.seed, default=0)
    parser.set_defaults(func=run)
