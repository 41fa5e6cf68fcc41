"""``uamp bench belief``: batched SE(3) exp/log and the Newton fit of a belief.

Figures are medians over repeated calls after a warm-up (the compiled kernels load or compile on import), in
milliseconds of wall time, or with ``--cpu`` of process CPU time (less sensitive to other jobs on a shared
machine).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable

import numpy as np

from uamp_drake import argtypes as args_
from uamp_drake import se3
from uamp_drake.belief import PoseBelief, fit_belief
from uamp_drake.benchmarks._timing import median_cpu_ms, median_ms


def run(n_batch: int = 1000, n_fit: int = 100, seed: int = 0, cpu: bool = False) -> dict[str, float]:
    """Median times [ms] of exp/log over ``n_batch`` twists and of one ``n_fit``-particle fit and sample."""
    rng = np.random.default_rng(seed)
    xi = rng.normal(size=(n_batch, 6)) * np.r_[1e-2, 1e-2, 1e-2, 0.3, 0.3, 0.3]
    poses = se3.exp(xi)
    belief = PoseBelief(se3.xyzrpy_to_matrix([0.1, 0.0, 0.2, 0.1, 0.2, 0.3]), np.diag([1e-5] * 3 + [1e-3] * 3))
    particles = belief.sample(n_fit, rng)
    def timer(fn: Callable[[], object]) -> float:
        return median_cpu_ms(fn, repeats=200) if cpu else median_ms(fn)

    return {
        f"exp_{n_batch}_ms": timer(lambda: se3.exp(xi)),
        f"log_{n_batch}_ms": timer(lambda: se3.log(poses)),
        f"adjoint_{n_batch}_ms": timer(lambda: se3.adjoint(poses)),
        f"fit_{n_fit}_ms": timer(lambda: fit_belief(particles, initial_mean=belief.mean)),
        f"sample_{n_fit}_ms": timer(lambda: belief.sample(n_fit, rng)),
    }


def _main(args: argparse.Namespace) -> int:
    figures = run(args.batch, args.particles, cpu=args.cpu)
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        for name, value in figures.items():
            print(f"{name:<20} {value:8.3f}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("belief", help="time batched exp/log and a particle fit")
    parser.add_argument("--batch", type=args_.integer(1), default=1000, help="number of twists for exp/log")
    parser.add_argument("--particles", type=args_.integer(2), default=100, help="particles in the fit")
    parser.add_argument("--cpu", action="store_true", help="median process CPU time instead of wall time")
    parser.add_argument("--json", action="store_true", help="print figures as JSON")
    parser.set_defaults(func=_main)
