"""How many threads the compiled batch kernels split their particles (rows) over.

The per-particle kernels of the cut, the projected hull, the grasp walk, the batch transform and the place model
are independent from row to row, so each has a ``…_chunks`` variant that runs contiguous blocks of rows in numba
``prange`` threads and gives bit-identical results. :func:`row_chunks` decides the number of blocks for a batch:

* 1 (serial) in a process started by :mod:`multiprocessing` or forked (``os.fork``) after this module was imported:
  worker pools already spread their work over the cores, and GNU OpenMP, numba's usual threading layer, aborts a
  forked child that launches threads;
* 1 unless numba's threading layer is ``omp`` or ``tbb`` (its ``workqueue`` fallback costs ~50 µs a launch, about
  what a 100-particle kernel would save);
* else the number of threads numba may use (``NUMBA_NUM_THREADS`` / :func:`numba.set_num_threads`), at most the
  CPUs this process may run on, and at most one block per :data:`MIN_ROWS` rows.
"""

from __future__ import annotations

import multiprocessing
import os

import numba
import numpy as np

#: Fewest rows per block: below this, starting the threads costs more than it saves.
MIN_ROWS = 16

_forked = False
_fast_layer: bool | None = None


def _after_fork_in_child() -> None:
    global _forked
    _forked = True


os.register_at_fork(after_in_child=_after_fork_in_child)


@numba.njit(parallel=True, cache=True)
def _probe(out: np.ndarray) -> None:
    """A trivial parallel loop: its first call starts numba's threading layer."""
    for i in numba.prange(out.shape[0]):
        out[i] = i


def _layer_is_fast() -> bool:
    """Whether numba's threading layer (started here if needed) launches threads cheaply (omp, tbb)."""
    global _fast_layer
    if _fast_layer is None:
        _probe(np.zeros(2))
        _fast_layer = numba.threading_layer() in ("omp", "tbb")
    return _fast_layer


def row_chunks(n_rows: int) -> int:
    """Number of contiguous blocks of rows (>= 1) to run a batch kernel of ``n_rows`` particles in."""
    if n_rows < 2 * MIN_ROWS or _forked or multiprocessing.parent_process() is not None:
        return 1
    if not _layer_is_fast():
        return 1
    threads = min(_num_threads(), _cpus())
    return max(1, min(threads, n_rows // MIN_ROWS))


@numba.njit  # not cached: numba cannot cache a call into the threading layer
def _num_threads() -> int:
    """``numba.get_num_threads()`` from compiled code: the same value, without the Python-level launch locks
    (the threading layer is started by :func:`_layer_is_fast` first)."""
    return numba.get_num_threads()


def _cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


@numba.njit(cache=True, inline="always")
def block(n_rows: int, chunks: int, c: int) -> tuple[int, int]:
    """Rows ``[lo, hi)`` of block ``c`` of ``chunks`` (contiguous, sizes differing by at most one)."""
    return c * n_rows // chunks, (c + 1) * n_rows // chunks
