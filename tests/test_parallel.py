"""Threaded batch kernels (uamp_drake.actions._parallel): same results as serial, and the thread policy."""

from __future__ import annotations

import multiprocessing
import os

import numba
import numpy as np
import pytest

from uamp_drake.actions import _parallel
from uamp_drake.actions._geometry import _transform_chunks
from uamp_drake.actions._hull import _hull_chunks
from uamp_drake.benchmarks.actions import scenes
from uamp_drake.parts import get_part

THREADED = _parallel.row_chunks(100) > 1
needs_threads = pytest.mark.skipif(not THREADED, reason="batch kernels run serially here (one CPU or thread layer)")


def _update(part, action: str, threads: int):
    """One 100-particle update of the bench scene with the batch kernels on ``threads`` threads."""
    update, belief, X_WG, kwargs = scenes(part)[action]
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        assert _parallel.row_chunks(100) == threads
        return update(part, belief, X_WG, mode="particles", n_particles=100, rng=np.random.default_rng(3), **kwargs)
    finally:
        numba.set_num_threads(before)


@needs_threads
@pytest.mark.parametrize("name", ["shaft", "panel_bearing", "end_cap"])
@pytest.mark.parametrize("action", ["place", "grasp", "push"])
def test_threaded_update_is_bit_identical_to_serial(name, action):
    part = get_part(name)
    serial, threaded = _update(part, action, 1), _update(part, action, 2)
    np.testing.assert_array_equal(threaded.belief.mean, serial.belief.mean)
    np.testing.assert_array_equal(threaded.belief.cov, serial.belief.cov)
    np.testing.assert_array_equal(threaded.failed, serial.failed)
    assert threaded.reasons == serial.reasons


@pytest.mark.parametrize("chunks", [2, 3, 7])
def test_hull_blocks_match_one_block_and_report_the_first_bad_row(chunks):
    rng = np.random.default_rng(0)
    xy = rng.normal(size=(40, 30, 2))
    xy[:, 10:20] = np.round(xy[:, 10:20], 1)  # copies and collinear runs
    mask = rng.random((40, 30)) < 0.8
    index = [np.zeros((40, 30), dtype=np.int64) for _ in range(2)]
    count = [np.zeros(40, dtype=np.int64) for _ in range(2)]
    assert _hull_chunks(xy, mask, 1e-3, index[0], count[0], 1) == -1
    assert _hull_chunks(xy, mask, 1e-3, index[1], count[1], chunks) == -1
    np.testing.assert_array_equal(index[1], index[0])
    np.testing.assert_array_equal(count[1], count[0])
    xy[31, :, 0] = np.nan
    xy[35, :, 1] = np.nan
    assert _hull_chunks(xy, np.ones((40, 30), dtype=bool), 1e-3, index[1], count[1], chunks) == 31


def test_transform_blocks_match_one_block():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(37, 4, 4))
    p = rng.normal(size=(37, 11, 3))
    out = [np.empty_like(p) for _ in range(2)]
    _transform_chunks(X, p, out[0], 1)
    _transform_chunks(X, p, out[1], 4)
    np.testing.assert_array_equal(out[1], out[0])
    np.testing.assert_allclose(out[0][5, 3], X[5, :3, :3] @ p[5, 3] + X[5, :3, 3], rtol=0, atol=1e-15)


def test_blocks_cover_the_rows_contiguously():
    for n in (0, 1, 5, 32, 100):
        for chunks in (1, 2, 3, 8):
            bounds = [_parallel.block(n, chunks, c) for c in range(chunks)]
            assert bounds[0][0] == 0 and bounds[-1][1] == n
            assert all(hi == lo for (_, hi), (lo, _) in zip(bounds, bounds[1:], strict=False))
            assert max(hi - lo for lo, hi in bounds) - min(hi - lo for lo, hi in bounds) <= 1


def test_small_batches_and_one_thread_run_serially():
    assert _parallel.row_chunks(2 * _parallel.MIN_ROWS - 1) == 1
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        assert _parallel.row_chunks(1000) == 1
    finally:
        numba.set_num_threads(before)


def _chunks_in_child(_: int) -> int:
    return _parallel.row_chunks(100)


def _grasp_in_child(_: int):
    part = get_part("shaft")
    update, belief, X_WG, kwargs = scenes(part)["grasp"]
    return update(part, belief, X_WG, mode="particles", n_particles=100, rng=np.random.default_rng(3), **kwargs)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
@pytest.mark.filterwarnings("ignore:.*multi-threaded, use of fork:DeprecationWarning")
def test_worker_processes_run_serially_and_survive_a_threaded_parent():
    # The parent has launched threads (GNU OpenMP aborts a forked child that launches them again).
    parent = _update(get_part("shaft"), "grasp", 2 if THREADED else 1).belief.mean
    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.map_async(_chunks_in_child, [0]).get(timeout=120) == [1]
        child = pool.map_async(_grasp_in_child, [0]).get(timeout=300)[0]
    np.testing.assert_array_equal(child.belief.mean, parent)
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # a bare fork (not multiprocessing): the at-fork hook marks it
        os.write(write, bytes([_parallel.row_chunks(100)]))
        os._exit(0)
    os.close(write)
    assert os.read(read, 1) == bytes([1])
    os.close(read)
    os.waitpid(pid, 0)
