"""Shared timing helper for the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def median_ms(
    fn: Callable[[], object], repeats: int = 20, warmup: int = 2, clock: Callable[[], float] = time.perf_counter
) -> float:
    """Median time of ``fn()`` over ``repeats`` calls, in milliseconds: wall time, or process CPU time with
    ``clock=time.process_time`` (less sensitive to other jobs on a shared machine)."""
    for _ in range(warmup):
        fn()
    times = np.empty(repeats)
    for i in range(repeats):
        start = clock()
        fn()
        times[i] = clock() - start
    return float(np.median(times) * 1e3)


def median_cpu_ms(fn: Callable[[], object], repeats: int = 20, warmup: int = 2) -> float:
    """Median process CPU time of ``fn()`` over ``repeats`` calls, in milliseconds."""
    return median_ms(fn, repeats, warmup, clock=time.process_time)
